"""The journal: what a state-changing command is about to do to a device, kept where a later
vnhost finds it if this one dies (``kill -9``, the OOM killer, a power cut of the host).

Before its first write, every command that changes a device (calibrate, apply, restore, record,
register write) writes ``STATE_DIR/journal/<serial number>-<pid>.json``, fsynced: the device's
serial number and port, the registers to return to (the backup), the backup file, what it is about
to write, and who it is (PID, process start time, boot id, so that a reused PID is not taken for
the same process). It clears the entry once the device is back in a known state: restored, or
verified (and written to flash when asked). Before that, the entry says ``persist`` and holds the
values applied: a run killed after WNV, or between verification and WNV, finds its registers
holding them and is recognised as finished.

``recover(device, state_dir)`` completes the unfinished entries of dead processes for the device's
serial number, newest first (each undoes what its run began): the registers written back with the
backup's own rules (``backup.restore_registers``, register 47 folded into 23 where it cannot be
written back). ``vnhost`` runs it for every command that opens a device; ``vnhost recover`` runs it
on its own.
"""

import json
import logging
import os
import socket

from ..errors import ConfigError
from .backup import atomic_write, decode_registers, encode_registers, fsync_dir, restore_registers, same, utc_time

log = logging.getLogger(__name__)

FORMAT = 1


def state_dir(explicit=None):
    """The state directory: ``explicit``, else ``VNHOST_STATE_DIR``, else the XDG default."""
    if explicit:
        return explicit
    if os.environ.get("VNHOST_STATE_DIR"):
        return os.environ["VNHOST_STATE_DIR"]
    from ..history import default_state_dir
    return default_state_dir()


def _boot_id():
    try:
        with open("/proc/sys/kernel/random/boot_id") as f:
            return f.read().strip()
    except OSError:
        return None


def _start_time(pid):
    """The process's start time in clock ticks since boot, and whether it is a zombie."""
    try:
        with open("/proc/{}/stat".format(pid)) as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return int(fields[19]), fields[0] == "Z"
    except (OSError, IndexError, ValueError):
        return None, False


def _alive(entry):
    if entry.get("host") != socket.gethostname():
        return False   # a state directory shared with another host: its processes are not ours to see
    if entry.get("boot_id") and entry.get("boot_id") != _boot_id():
        return False   # written before a reboot
    pid = entry.get("pid")
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    except (TypeError, ValueError):
        return False
    start, zombie = _start_time(pid)
    if zombie:
        return False
    return start is None or entry.get("start") is None or start == entry.get("start")


class Entry:
    """One command's journal entry, written on ``begin`` and removed on ``clear``."""

    def __init__(self, path, data):
        self.path, self.data = path, data

    def update(self, **fields):
        self.data.update(fields)
        self._write()

    def _write(self):
        try:
            atomic_write(self.path, self.data)
        except OSError as exc:
            raise ConfigError("cannot write the journal {}: {}".format(self.path, exc.strerror or exc)) from None

    def clear(self):
        try:
            os.unlink(self.path)
            fsync_dir(os.path.dirname(self.path))
        except FileNotFoundError:
            pass
        except OSError as exc:
            log.warning("could not remove the journal %s: %s", self.path, exc)


class Journal:
    """The journal folder under a state directory."""

    def __init__(self, state=None):
        self.dir = os.path.join(state_dir(state), "journal")

    def begin(self, command, info, port, saved, generation, backup=None, intent=()):
        """Record the intent of ``command`` before its first write; returns the Entry."""
        try:
            os.makedirs(self.dir, exist_ok=True)
        except OSError as exc:
            raise ConfigError("cannot write the journal in {}: {}".format(self.dir, exc.strerror or exc)) from None
        pid = os.getpid()
        data = {
            "vnhost_journal": FORMAT, "command": command, "time": utc_time(),
            "pid": pid, "start": _start_time(pid)[0], "boot_id": _boot_id(), "host": socket.gethostname(),
            "serial_number": info.serial_number, "port": port, "model": info.model, "firmware": info.firmware,
            "generation": generation, "backup": backup, "registers": encode_registers(saved),
            "intent": list(intent), "phase": "begun", "applied": None,
        }
        entry = Entry(os.path.join(self.dir, "{}-{}.json".format(_safe(info.serial_number), pid)), data)
        entry._write()
        return entry

    def unfinished(self, serial=None):
        """Entries of processes that are gone, newest first: [(Entry)], for one serial number or all."""
        try:
            names = os.listdir(self.dir)
        except OSError:
            return []
        found = []
        for name in names:
            if not name.endswith(".json"):
                continue
            path = os.path.join(self.dir, name)
            try:
                with open(path) as f:
                    data = json.load(f)
            except (OSError, ValueError):
                continue
            if not isinstance(data, dict) or data.get("vnhost_journal") != FORMAT:
                continue
            if serial is not None and str(data.get("serial_number")) != str(serial):
                continue
            if data.get("pid") == os.getpid() or _alive(data):
                continue
            found.append((data.get("time") or "", os.path.getmtime(path), Entry(path, data)))
        found.sort(key=lambda item: (item[0], item[1]), reverse=True)
        return [entry for _, _, entry in found]


def _safe(serial):
    text = str(serial if serial not in (None, "") else "unknown")
    return "".join(c if c.isalnum() or c in "_.-" else "_" for c in text)


def describe(entry):
    d = entry.data
    return "an unfinished `vnhost {}` (process {}, started {}, no longer running)".format(
        d.get("command"), d.get("pid"), d.get("time"))


def finish(device, entry):
    """Complete one dead process's entry on ``device``: returns the sentences that say what was done."""
    from ..registers import MagCalControl, MagCompensation
    d = entry.data
    generation = d.get("generation") or device.generation
    applied = d.get("applied")
    if d.get("phase") == "persist" and applied:
        values = decode_registers(applied)
        if all(same(device.read_register(cls), value) for cls, value in values.items()):
            entry.clear()
            return ["{} had verified its calibration{}; the device holds it: recognised as finished".format(
                describe(entry), " and written it to flash" if d.get("persisted") else
                " (it may not have written it to flash)")]
    saved = decode_registers(d.get("registers") or {})
    done, note = restore_registers(device, saved, generation)
    lines = ["{} left serial number {} changed: completed its rollback from the journal ({}{})".format(
        describe(entry), d.get("serial_number"),
        "registers " + ", ".join(str(r) for r in done) + " written back" if done else "the device already matched",
        "; backup " + d["backup"] if d.get("backup") else "")]
    if note and MagCompensation in saved and MagCalControl in saved:
        lines.append(note)
    entry.clear()
    return lines


def in_process(port):
    """A ``vnsim://`` port: a simulator inside the process, which ends with it."""
    return str(port or "").startswith("vnsim:")


def recover(device, state=None, port=None):
    """Complete the unfinished entries of dead processes for this device's serial number.

    ``port`` is what the device was opened as: a new in-process simulator holds nothing an earlier
    process left, and an entry written for one is dropped, since its device ended with it."""
    if in_process(port):
        return []
    info = device.info or device.identify()
    lines = []
    for entry in Journal(state).unfinished(info.serial_number):
        if port is not None and in_process(entry.data.get("port")):
            entry.clear()
            continue
        lines += finish(device, entry)
    return lines
