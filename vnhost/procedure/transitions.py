"""Which phase may follow which: the one table of every state-changing run, checked on each transition.

Each run that changes a device's registers is a ``transaction.Transaction`` stepped through phases;
its table maps each phase (``None``: not started) to the phases that may follow it, and
``Transaction._enter`` refuses any other (``TransitionError``: a bug in vnhost, never the device's
fault; the runner then puts the device back and exits 70, as for every bug). The tables say in one
place what the code of the phases does, and the README shows the calibration's (``markdown``),
checked against this one by a test.

Two edges follow from the transaction's rules rather than from a phase's own steps: a run may end
(``done``) from any phase, with nothing written yet, with the port gone or after the flash was
written; and from the first write on, any failure, abort or signal goes through ``rollback``, which
writes the backup back. A calibration rides out a reboot of the device (``Calibration.
device_rebooted``): before anything is written it starts again (``identify``); from ``prepare`` to
the first write of ``apply`` it writes again what the reboot undid and collects afresh
(``prepare``); the stream phase starts again after a reboot or the link's error 12.
"""

#: ``vnhost calibrate`` (``machine.Calibration``): AN012's procedure made safe.
CALIBRATE = {
    None: ("identify",),
    "identify": ("backup", "identify", "done"),
    "backup": ("stream", "identify", "done"),
    "stream": ("prepare", "collect", "stream", "identify", "rollback", "done"),   # collect: a dry run's
    "prepare": ("reset", "prepare", "rollback", "done"),
    "reset": ("collect", "prepare", "rollback", "done"),
    "collect": ("stop", "solve", "prepare", "identify", "rollback", "done"),     # solve, identify: a dry run's
    "stop": ("solve", "prepare", "rollback", "done"),
    "solve": ("apply", "rollback", "done"),
    "apply": ("verify", "prepare", "rollback", "done"),
    "verify": ("persist", "rollback", "done"),
    "persist": ("rollback", "done"),
    "rollback": ("done",),
    "done": (),
}

#: ``vnhost apply`` (``apply.Apply``).
APPLY = {
    None: ("backup",),
    "backup": ("apply", "done"),
    "apply": ("persist", "rollback", "done"),
    "persist": ("rollback", "done"),
    "rollback": ("done",),
    "done": (),
}

#: ``vnhost register write``, ``vnhost restore``, the journal's recovery (``writeback.Writeback``).
WRITEBACK = {
    None: ("backup",),
    "backup": ("write", "done"),
    "write": ("persist", "rollback", "done"),
    "persist": ("rollback", "done"),
    "rollback": ("done",),
    "done": (),
}

#: ``vnhost record`` (``record.Recording``): ``restore`` is its own end, writing back what it changed.
RECORD = {
    None: ("backup",),
    "backup": ("raw", "done"),
    "raw": ("record", "rollback", "done"),
    "record": ("restore", "rollback", "done"),
    "restore": ("rollback", "done"),
    "rollback": ("done",),
    "done": (),
}


class TransitionError(AssertionError):
    """A phase entered from one its table does not list: a bug in vnhost (not a ``VnhostError``, so
    the runner treats it as one: the device put back, exit 70)."""


def check(table, before, after):
    """Raise ``TransitionError`` unless ``table`` lets ``after`` follow ``before``."""
    allowed = table.get(before)
    if allowed is None or after not in allowed:
        raise TransitionError("phase {!r} may not follow {!r} (it may follow: {})".format(
            after, before, ", ".join(repr(p) for p, nexts in table.items() if after in nexts) or "nothing"))


def edges(table):
    """Every (before, after) the table allows."""
    return {(before, after) for before, nexts in table.items() for after in nexts}


def markdown(table):
    """The table as the README shows it: one row per phase, the phases that may follow it."""
    rows = ["| phase | may be followed by |", "|---|---|"]
    for before, nexts in table.items():
        rows.append("| {} | {} |".format("(start)" if before is None else "`{}`".format(before),
                                          ", ".join("`{}`".format(p) for p in nexts) or "(the end)"))
    return "\n".join(rows)
