"""Putting a device back from outside the run that changed it: ``vnhost restore`` of a backup file
(``restore_backup``), and the device recovered from the journal's unfinished entries of ended runs
(``recover``, each entry by ``recover_entry``), each a ``writeback`` transaction driven by
``runner.run_transaction``.

``recover(device, state_dir)`` recovers the device from the unfinished entries of ended runs for its
serial number, newest first (each undoes what its run began): the registers written back with the
backup's own rules (``writeback.restoring``, register 47 folded into 23 where it cannot be
written back), and flash with them (WNV) where the run had sent WNV. Entries written on another
host are left alone, with a warning. ``vnhost`` runs it for every command that opens a device;
``vnhost recover`` runs it on its own. ``restore_backup`` writes flash too where vnhost wrote it
since the backup was taken (the journal's record of its WNVs).

Light until there is something to put back: every command that opens a device looks for unfinished
entries first, so the transactions (numpy, the runner) are imported only by what writes.
"""

import os

from ..errors import ConfigError
from ..registers import MagCalControl, MagCompensation
from .backup import decode_registers, read_backup, same
from .journal import Journal, flash_changed_since, flash_written, in_process


def restore_backup(device, path, force=False, journal=None, port=None, flash=None):
    """Write a backup file's registers back (or their folded equivalent). Idempotent: registers that
    already hold the backed-up value are left alone. Flash is written too (WNV) where vnhost wrote
    it since the backup was taken (the journal's record of its WNVs, ``journal.flash_changed_since``),
    or with ``flash`` True; never with ``flash`` False. Returns a list of what was done."""
    from . import writeback
    from .runner import run_transaction
    saved, data = read_backup(path)
    info = device.info or device.identify()
    if data.get("serial_number") not in (None, info.serial_number) and not force:
        raise ConfigError("{} is a backup of serial number {}, this device is {} (--force to restore anyway)"
                          .format(path, data.get("serial_number"), info.serial_number))
    since = flash_changed_since(journal.state, info.serial_number, data.get("time")) if journal is not None else None
    wnv = bool(since) if flash is None else flash
    machine = run_transaction(device, writeback.restoring(info, saved, "restore", flash=wnv, port=port,
                                                          intent=["write back the registers of " + path]),
                              journal, port)
    done, note = machine.wrote, machine.plan_note
    folded = None
    if note:
        folded = ("the backup's output used the on-board solution (register 44 HSIOutput {}), and register 47, "
                  "read-only, no longer holds the backed-up one: so the device holds it folded into register 23, "
                  "with HSIOutput 1 (register 23 only), which gives the same output".format(
                      saved[MagCalControl].hsi_output))
    if wnv:
        flash_line = ("flash written too (WNV): {}; a reset now brings back the backup's values".format(
            "vnhost had written flash at {} (`vnhost {}`), after the backup was taken ({})".format(
                since.get("time"), since.get("command"), data.get("time")) if since else "as asked (--flash)"))
    elif journal is None and flash is None:
        flash_line = None   # no state directory: nothing known of vnhost's WNVs, nothing said
    else:
        flash_line = ("flash not written: {}".format(
            "as asked (--no-flash)" if flash is False else
            "vnhost has not written flash on serial number {} since the backup was taken ({}) (--flash writes it "
            "all the same)".format(info.serial_number, data.get("time"))))
    tail = [flash_line] if flash_line else []
    if not done:
        if folded:
            return ["the device's output already matches the backup's, in folded form (nothing written): "
                    + folded] + tail
        return ["the device already matches the backup (no register written)"] + tail
    return ([folded] if folded else []) + ["register {} restored".format(r) for r in done] + tail


def describe(entry):
    d = entry.data
    ended = "no longer running" if d.get("pid") != os.getpid() else "ended"
    return "an unfinished `vnhost {}` (process {}, started {}, {})".format(
        d.get("command"), d.get("pid"), d.get("time"), ended)


def recover_entry(device, entry, state=None):
    """Recover the device from one ended run's entry: returns the sentences that say what was done.

    Flash is put back too where the run had sent WNV (or was about to): the old values written
    back, then WNV; a run killed once verified, between WNV asked for and its end, has its WNV
    completed instead, since what the device holds is what it verified."""
    from . import writeback
    from .runner import run_transaction
    d = entry.data
    applied = d.get("applied")
    info = device.info or device.identify()
    if d.get("phase") == "persist" and applied:
        values = decode_registers(applied)
        if all(same(device.read_register(cls), value) for cls, value in values.items()):
            if not d.get("persisted"):
                flash_written(state, info, d.get("command"), d.get("backup"))
                run_transaction(device, writeback.Writeback(info, (), lambda current: ([], None), "recover",
                                                            flash=True))
            entry.clear()
            return ["{} had verified its calibration{}; the device holds it: recognised as finished".format(
                describe(entry), " and written it to flash" if d.get("persisted") else
                " (it may not have written it to flash: WNV sent now, so flash holds it too)")]
    saved = decode_registers(d.get("registers") or {})
    if d.get("wnv"):
        entry.update(phase="rollback")
        flash_written(state, info, "recover", d.get("backup"))
    machine = run_transaction(device, writeback.restoring(info, saved, "recover", flash=bool(d.get("wnv"))))
    done, note = machine.wrote, machine.plan_note
    lines = ["{} left serial number {} changed: completed its rollback from the journal ({}{})".format(
        describe(entry), d.get("serial_number"),
        "registers " + ", ".join(str(r) for r in done) + " written back" if done else "the device already matched",
        "; backup " + d["backup"] if d.get("backup") else "")]
    if note and MagCompensation in saved and MagCalControl in saved:
        lines.append(note)
    if d.get("wnv"):
        lines.append("it had sent WNV (flash may have held what it wrote): the old values were written to flash "
                     "again (WNV), so a reset brings back the device as found")
    entry.clear()
    return lines




def recover(device, state=None, port=None):
    """Recover the device from the unfinished entries of ended runs for its serial number.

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
        lines += recover_entry(device, entry, state)
    return lines
