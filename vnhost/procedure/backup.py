"""Backups of the registers a calibration touches, and how to put them back.

A backup is a JSON file written whole and synced (``files.atomic_json``), then given a name that never
overwrites an earlier one. It holds registers 23, 44, 47, 6, 7 and 30 as wire numbers, and the
device's identity. ``restore_plan`` says what to write to get the backed-up output back: register
47 is read-only and a reset clears it, so where the device's output used its on-board solution
(HSIOutput = use on-board) and register 47 no longer holds what it did, the backed-up register 47 is
folded into register 23 (``frames.fold``) and HSIOutput set to register 23 only: the same output,
said so in the plan. Times, in the file and its name, are UTC like the reports' (older backups,
named in local time, read the same: nothing parses a name).
"""

import errno
import json
import os
import time

from ..errors import ConfigError, RejectedError, VnhostError
from ..files import atomic_json, file_type, fsync_dir, misfiled, state_dir
from ..registers import (AsyncDataOutputFrequency, AsyncDataOutputType, BinaryOutput1, BinaryOutput2,
                         BinaryOutput3, CalculatedMagCal,
                         CommunicationProtocolControl, HsiOutput, MagCalControl, MagCompensation, SerialNumber,
                         register_class)

#: What a calibration backs up, in the order a restore writes it back (47 is read-only: kept to fold).
#: The binary outputs come after the ASCII output, so that a link that carried only one at a time
#: is never asked to carry both; a device without them (error 8) has them left out (``OPTIONAL``).
BACKED_UP = (MagCompensation, MagCalControl, AsyncDataOutputType, AsyncDataOutputFrequency,
             BinaryOutput1, BinaryOutput2, BinaryOutput3, CommunicationProtocolControl, CalculatedMagCal)
#: Registers a model may lack, read as None rather than failing: the binary outputs (left out of a
#: backup) and register 3 (a calibration refuses without it, saying why: ``phases``).
OPTIONAL = (BinaryOutput1, BinaryOutput2, BinaryOutput3, SerialNumber)
FORMAT = 1
FOLD_NOTE = ("register 47 cannot be written back: the backed-up on-board solution was folded into "
             "register 23 and HSIOutput set to register 23 only, which gives the same output")


def default_backup_dir(state=None):
    """STATE_DIR/backups, the state directory honouring VNHOST_STATE_DIR: where backups go unless told."""
    return os.path.join(state_dir(state), "backups")


def backup_data(info, registers, port=None):
    """The JSON of a backup: ``registers`` maps register class -> value."""
    return {
        "vnhost_backup": FORMAT, "time": utc_time(), "port": port,
        "model": info.model, "firmware": info.firmware, "serial_number": info.serial_number,
        "generation": info.generation,
        "registers": encode_registers(registers),
        "restore": "vnhost restore THIS_FILE --port PORT",
    }


def utc_time(stamp=False):
    """Now, UTC: "2026-01-31T12:00:00+0000" (ISO 8601, the offset as before), or with ``stamp`` the
    file-name form "20260131T120000Z"."""
    return time.strftime("%Y%m%dT%H%M%SZ" if stamp else "%Y-%m-%dT%H:%M:%S+0000", time.gmtime())


def write_backup(directory, data):
    """Write ``data`` atomically to a new file in ``directory``; returns its path. A folder that
    cannot be written is a ConfigError naming it (exit 78), never a traceback."""
    try:
        return _write_backup(directory, data)
    except OSError as exc:
        raise ConfigError("cannot write the backup in {}: {}".format(directory, exc.strerror or exc)) from None


def _write_backup(directory, data):
    """The file is written whole and synced under a temporary name, then linked to its own new name
    (which fails rather than overwrite an earlier backup): a crash never leaves an empty backup."""
    os.makedirs(directory, exist_ok=True)
    base = "vnhost-backup-{}-{}".format(data.get("serial_number") or "unknown", utc_time(stamp=True))
    tmp = os.path.join(directory, ".{}.{}.tmp".format(base, os.getpid()))
    atomic_json(tmp, data)
    try:
        for n in range(1000):
            path = os.path.join(directory, base + ("" if n == 0 else "-%d" % n) + ".json")
            try:
                os.link(tmp, path)
            except FileExistsError:
                continue
            except OSError as exc:
                if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP) or os.path.exists(path):
                    raise
                os.rename(tmp, path)        # a file system without hard links (FAT)
            fsync_dir(directory)
            return path
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    raise ConfigError("cannot find a free backup file name in {}".format(directory))


def decode_registers(flat_by_id):
    """{"23": [wire numbers], ...} (a backup's or a journal's) as {class: typed value}."""
    registers = {}
    for key, flat in flat_by_id.items():
        cls = register_class(key)
        if hasattr(cls, "from_flat"):
            registers[cls] = cls.from_flat(flat)
        else:
            registers[cls] = cls.decode([repr(v) if isinstance(v, float) else str(v) for v in flat])
    return registers


def encode_registers(registers):
    return {str(cls.id): value.flat() for cls, value in registers.items()}


def read_backup(path):
    """The registers of a backup file as typed values: {class: value}, and the file's JSON."""
    try:
        with open(path) as f:
            data = json.load(f)
    except OSError as exc:
        raise RejectedError("cannot read backup {}: {}".format(path, exc.strerror or exc)) from None
    except ValueError as exc:
        raise RejectedError("{} is not a vnhost backup: it is not JSON ({})".format(path, exc)) from None
    if file_type(data) != "backup":
        raise RejectedError(misfiled(path, data, "backup"))
    try:
        registers = decode_registers(data["registers"])
    except (VnhostError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise RejectedError("{} is a damaged vnhost backup: its registers do not read ({})".format(
            path, exc)) from None
    return registers, data


def same(a, b, tolerance=1e-5):
    """Two register values equal within what a device prints (float32 and 6 decimals)."""
    fa, fb = a.flat(), b.flat()
    return len(fa) == len(fb) and all(abs(x - y) <= tolerance * max(1.0, abs(x)) for x, y in zip(fa, fb))


def restore_plan(saved, generation, current47=None):
    """The register values to write, in order, and a note when register 47 is folded into 23.

    ``saved`` maps classes to backed-up values; ``current47`` is register 47 now (None: unknown,
    which is taken as changed). A backup of single registers (``register write``) is written back
    as it is."""
    if MagCompensation not in saved or MagCalControl not in saved:
        return [v for cls, v in saved.items() if cls.writable], None
    reg23 = saved[MagCompensation]
    reg44 = saved[MagCalControl]
    note = None
    if reg44.output(generation) is HsiOutput.ONBOARD:
        reg47 = saved.get(CalculatedMagCal)
        if reg47 is not None and (current47 is None or not same(current47, reg47)):
            from .frames import fold   # (numpy: only when a fold is needed; vnhost restore's help stays light)
            reg23 = fold(reg23, reg47)
            reg44 = reg44.replace(generation, output=HsiOutput.REGISTER_23)
            note = FOLD_NOTE
    plan = [reg23, reg44]
    plan += [v for cls, v in saved.items() if cls.writable and cls not in (MagCompensation, MagCalControl)]
    return plan, note
