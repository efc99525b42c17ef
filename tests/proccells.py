"""The cells of the fault matrix of real processes (``procmatrix``): which command, struck how,
where, on which simulator. Every simulator fault in every phase of a calibration, a kill at every
phase boundary, kills and faults inside write sequences, power cuts after WNV, two processes, a
journal that fails, and the other state-changing commands under the same faults.

``CELLS``: name -> (the command's arguments after --port P, how it is struck, its argument, the
simulator's options). How: ``fault_at_phase`` ((phase, fault): the fault passed to the simulator's
control input as the command's ``phase ...`` line is read), ``kill_at_phase``, ``kill_at_log``
(SIGKILL a second after a line of its log), ``kill_held``/``power_held``/``power_kill_held``/
``fault_held`` (the simulator holds its input after the n-th matching command line: then SIGKILL,
a power cut, both, or a fault), ``term_then_kill``, ``second``, ``journal_fails``, ``none``.
"""

#: The phases of a calibration, in order (``done``: its end, after WNV, before its journal is cleared).
PHASES = ("backup", "stream", "prepare", "reset", "collect", "stop", "solve", "apply", "verify", "persist")
#: The simulator's faults (``vnhost.sim.control``): scheduled ones, and random ones at these rates.
TIMED = ("noise_at", "reset_at", "silent_at", "close_at", "replug_at", "replug_lost")
RATES = {"corrupt_rate": 0.05, "drop_rate": 0.2, "err_rate": 0.2, "delay_ms": 300.0}
FAULTS = TIMED + tuple(RATES)
COMMANDS = {"record": ["record", "--seconds", "10", "-o", "OUT"], "apply": ["apply", "SOLUTION"],
            "restore": ["restore", "BACKUP"], "dry run": ["calibrate", "--dry-run", "--yes"]}
COMMAND_FAULTS = ("none", "kill") + TIMED[1:]


def _fault_line(fault):
    return "fault {} {}".format(fault, RATES[fault]) if fault in RATES else "fault " + fault


CELLS = {}
for _fault in FAULTS:
    for _phase in PHASES:
        CELLS["{} at {}".format(_fault, _phase)] = (["calibrate", "--yes"], "fault_at_phase", (_phase, _fault), [])
for _phase in PHASES + ("done",):
    CELLS["kill at " + _phase] = (["calibrate", "--yes"], "kill_at_phase", _phase, [])
CELLS.update({
    "a device at another baud rate (57600)": (["calibrate", "--yes"], "none", None, ["--baud-mismatch", "57600"]),
    "kill between the two writes of 44 (reset)": (["calibrate", "--yes"], "kill_held", "VNWRG,44#3", []),
    "kill between the writes of 23 and 44 (apply)": (["calibrate", "--yes"], "kill_held", "VNWRG,23#1", []),
    "kill as WNV is answered": (["calibrate", "--yes"], "kill_held", "VNWNV#1", []),
    "kill in the rollback (SIGTERM in verify, then kill after its first write)":
        (["calibrate", "--yes"], "term_then_kill", "verify", []),
    "power cut after WNV": (["calibrate", "--yes"], "power_held", "VNWNV#1", []),
    "power cut after WNV, the host killed too": (["calibrate", "--yes"], "power_kill_held", "VNWNV#1", []),
    "two vnhost processes on one device (the second refused, the first then stopped by SIGTERM)":
        (["calibrate", "--yes"], "second", "collect", []),
    "a journal that cannot be written (the record of WNV)": (["calibrate", "--yes"], "journal_fails", None, []),
    "apply --persist, killed after its first write":
        (["apply", "SOLUTION", "--persist"], "kill_held", "VNWRG,23#1", []),
    "apply --persist, killed as WNV is answered": (["apply", "SOLUTION", "--persist"], "kill_held", "VNWNV#1", []),
    "register write 44, killed after it": (["register", "write", "44", "0", "1", "4"], "kill_held", "VNWRG,44#1", []),
    "record, killed while recording": (["record", "--seconds", "30", "-o", "OUT"], "kill_at_log", "recording", []),
})
for _command, _args in COMMANDS.items():
    # each fault right after the command's first register write (the dry run, which writes nothing, as
    # its collection begins: on firmware 3.x, whose estimator is off, the device turning from the start)
    _sim = ["--profile", "fw3", "--motion-start", "0"] if _command == "dry run" else []
    for _fault in COMMAND_FAULTS:
        _name = "{}: {}".format(_command, _fault if _fault == "none" else _fault + " after its first write"
                                if _command != "dry run" else _fault + " as collection begins")
        if _fault == "none":
            CELLS[_name] = (_args, "none", None, _sim)
        elif _command == "dry run":
            CELLS[_name] = (_args, "kill_at_phase" if _fault == "kill" else "fault_at_phase",
                            "collect" if _fault == "kill" else ("collect", _fault), _sim)
        else:     # (restore's setup writes register 23 once before it)
            _hold = "VNWRG#2" if _command == "restore" else "VNWRG#1"
            CELLS[_name] = (_args, "kill_held" if _fault == "kill" else "fault_held",
                            _hold if _fault == "kill" else (_hold, _fault), _sim)

_SOLUTION = {"C": [[1.02, 0.01, 0.0], [0.01, 0.98, 0.0], [0.0, 0.0, 1.01]], "B": [0.05, -0.03, 0.02], "units": "G"}
_HELD = ("kill_held", "power_held", "power_kill_held", "fault_held")
