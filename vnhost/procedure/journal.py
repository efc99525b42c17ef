"""The journal: what a state-changing command is about to do to a device, kept where a later
vnhost finds it if this one dies (``kill -9``, the OOM killer, a power cut of the host).

Before its first write, every command that changes a device (calibrate, apply, restore, record,
register write) writes ``STATE_DIR/journal/<serial number>-<pid>-<run>.json``, fsynced: one entry
per run (a host controller's runs in one process each have their own), with the device's serial
number and port, the registers to return to (the backup), the backup file, what it is about to
write, and who it is (host, PID, process start time, boot id, so that a reused PID is not taken for
the same process). It clears the entry once the device is back in a known state: restored, or
verified (and written to flash when asked). Before WNV is sent the entry says so (``wnv``), with
the phase ``persist`` and the values applied: a run killed after WNV, or between verification and
WNV, finds its registers holding them and is recognised as finished (and its WNV completed); a run
killed in its rollback (``rollback``) after WNV has its old values written to flash again.

The device is recovered from the unfinished entries of ended runs by ``recovery.recover``
(``vnhost`` runs it for every command that opens a device; ``vnhost recover`` runs it on its own).

Every WNV vnhost sends is also kept, per serial number, in ``STATE_DIR/flash/<serial>.json``
(``flash_written``): ``vnhost restore`` of a backup older than vnhost's last WNV on the device puts
flash back too (``flash_changed_since``).
"""

import itertools
import json
import logging
import os
import socket
import threading

from ..errors import JournalError
from ..files import atomic_json, fsync_dir, state_dir
from .backup import encode_registers, utc_time

log = logging.getLogger(__name__)

FORMAT = 1
_RUNS = itertools.count(1)
_ACTIVE = set()          # paths of the entries of runs under way in this process
_ACTIVE_LOCK = threading.Lock()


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
            atomic_json(self.path, self.data)
        except OSError as exc:
            raise JournalError("cannot write the journal {}: {}".format(self.path, exc.strerror or exc)) from None

    def clear(self):
        with _ACTIVE_LOCK:
            _ACTIVE.discard(self.path)
        try:
            os.unlink(self.path)
            fsync_dir(os.path.dirname(self.path))
        except FileNotFoundError:
            pass
        except OSError as exc:
            log.warning("could not remove the journal %s: %s", self.path, exc)

    def release(self):
        """The run that wrote this entry has ended without clearing it (the device could not be put
        back): from now on it is an unfinished entry for the next command to recover from."""
        with _ACTIVE_LOCK:
            _ACTIVE.discard(self.path)


class Journal:
    """The journal folder under a state directory."""

    def __init__(self, state=None):
        self.state = state_dir(state)
        self.dir = os.path.join(self.state, "journal")

    def begin(self, command, info, port, saved, generation, backup=None, intent=()):
        """Record the intent of ``command`` before its first write; returns the Entry."""
        try:
            os.makedirs(self.dir, exist_ok=True)
        except OSError as exc:
            raise JournalError("cannot write the journal in {}: {}".format(self.dir, exc.strerror or exc)) from None
        pid = os.getpid()
        run = "{}{}".format(utc_time(stamp=True), next(_RUNS))
        data = {
            "vnhost_journal": FORMAT, "command": command, "time": utc_time(),
            "pid": pid, "start": _start_time(pid)[0], "boot_id": _boot_id(), "host": socket.gethostname(),
            "serial_number": info.serial_number, "port": port, "model": info.model, "firmware": info.firmware,
            "generation": generation, "backup": backup, "registers": encode_registers(saved),
            "intent": list(intent), "phase": "begun", "applied": None, "wnv": False, "run": run,
        }
        entry = Entry(os.path.join(self.dir, "{}-{}-{}.json".format(_safe(info.serial_number), pid, run)), data)
        with _ACTIVE_LOCK:
            _ACTIVE.add(entry.path)
        try:
            entry._write()
        except BaseException:
            entry.release()
            raise
        return entry

    def unfinished(self, serial=None):
        """Entries of runs that ended without clearing them, newest first: [(Entry)], for one serial
        number or all. Entries written on another host are left alone, with a warning: its
        processes cannot be seen from here."""
        try:
            names = os.listdir(self.dir)
        except OSError:
            return []
        found = []
        for name in names:
            if name.startswith(".") and name.endswith(".tmp"):
                _drop_stale_temporary(self.dir, name)
                continue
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
            if data.get("host") not in (None, socket.gethostname()):
                log.warning("%s was written on the host %s, not this one (%s): left alone (run vnhost "
                            "recover there)", path, data.get("host"), socket.gethostname())
                continue
            if data.get("pid") == os.getpid():
                with _ACTIVE_LOCK:
                    if path in _ACTIVE:     # a run of this process under way
                        continue
            elif _alive(data):
                continue
            found.append((data.get("time") or "", os.path.getmtime(path), Entry(path, data)))
        found.sort(key=lambda item: (item[0], item[1]), reverse=True)
        return [entry for _, _, entry in found]


def _drop_stale_temporary(folder, name):
    """A temporary file a killed process left half written (``files.atomic_write``: ``.NAME.PID.tmp``):
    its entry was never made, so nothing had been written to the device after it; removed."""
    try:
        pid = int(name.rsplit(".", 2)[-2])
    except (IndexError, ValueError):
        return
    if pid == os.getpid() or _alive({"pid": pid}):
        return
    try:
        os.unlink(os.path.join(folder, name))
    except OSError:
        pass


def _safe(serial):
    text = str(serial if serial not in (None, "") else "unknown")
    return "".join(c if c.isalnum() or c in "_.-" else "_" for c in text)


# ---- vnhost's WNVs, per serial number ------------------------------------------------------------

def _flash_path(state, serial):
    return os.path.join(state_dir(state), "flash", "{}.json".format(_safe(serial)))


def flash_written(state, info, command, backup=None):
    """Record, before it is sent, that vnhost sends WNV to the device ``info`` names (JournalError
    when it cannot be recorded: then WNV is not sent)."""
    path = _flash_path(state, info.serial_number)
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        atomic_json(path, {"vnhost_flash": FORMAT, "serial_number": info.serial_number, "time": utc_time(),
                            "command": command, "backup": backup, "host": socket.gethostname()})
    except OSError as exc:
        raise JournalError("cannot record WNV in {}: {}".format(path, exc.strerror or exc)) from None


def flash_changed_since(state, serial, time_text):
    """The record of vnhost's last WNV on serial number ``serial`` if it was sent at or after
    ``time_text`` (a backup's time, in the same form), else None."""
    try:
        with open(_flash_path(state, serial)) as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not time_text or str(data.get("time") or "") < str(time_text):
        return None
    return data


def in_process(port):
    """A ``vnsim://`` port: a simulator inside the process, which ends with it."""
    return str(port or "").startswith("vnsim:")


