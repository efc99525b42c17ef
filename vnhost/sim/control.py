"""Faults switched on from outside while ``vnhost sim`` serves: its ``--control`` lines on stdin.

A fault test that runs vnhost as a real process cannot reach into the simulated device the way an
in-process one does, and a fault's moment (a phase of the calibration, a register written) is known
only to whoever watches the run. So the watcher tells the simulator, one line at a time:

- ``fault NAME``: a scheduled fault (``noise_at``, ``reset_at``, ``silent_at``, ``close_at``,
  ``replug_at``, or ``replug_lost``: ``replug_at`` with the power lost) happens 10 ms of simulated
  time from now;
- ``fault NAME VALUE``: a random fault (``corrupt_rate``, ``drop_rate``, ``err_rate``, ``delay_ms``)
  from now on, at that rate;
- ``heal``: the device is itself again, its power kept: talking (after ``silent_at``), plugged in
  (after ``close_at``, or a replug not yet over), the random faults off;
- ``power``: the power is cut and comes back (registers from flash), as SIGUSR1 does;
- ``release``: input taken again after ``--hold-after``, as SIGUSR2 does.

Each line is answered on stdout (``control LINE``, or ``control error: ...``). The same fault
names and meanings as the ``vnsim://`` options (``faults.py``): one fault, one place.
"""

from .faults import SCHEDULED

RATES = ("corrupt_rate", "drop_rate", "err_rate", "delay_ms")
DELAY = 0.01          # simulated seconds from the line to the fault, as the in-process matrix strikes


def carry_out(engine, line, now):
    """Do what ``line`` says to ``engine`` (a SimulatedVN100) at simulated time ``now``; returns
    what to print. A line it cannot read changes nothing and says why."""
    words = line.split()
    if not words:
        return None
    verb, args = words[0], words[1:]
    if verb == "fault" and len(args) == 2 and args[0] in RATES:
        try:
            engine.options[args[0]] = float(args[1])
        except ValueError:
            return "control error: not a number: {!r}".format(args[1])
    elif verb == "fault" and len(args) == 1 and (args[0] in SCHEDULED or args[0] == "replug_lost"):
        name = args[0]
        if name.startswith("replug"):
            engine.options["replug_power"] = "lost" if name == "replug_lost" else "kept"
            name = "replug_at"
        engine._faults.append((now + DELAY, name))
        engine._faults.sort()
    elif verb == "heal" and not args:
        engine._silent = False
        engine.closed, engine._replug_until = False, None
        engine._faults = [f for f in engine._faults if f[1] not in ("silent_at", "close_at", "replug_at")]
        for name in RATES:
            engine.options[name] = 0.0
    elif verb == "power" and not args:
        engine.power_cycle(now)
    elif verb == "release" and not args:
        engine.release()
    else:
        return "control error: {!r} (fault NAME [VALUE], heal, power, release)".format(line.strip())
    return "control " + " ".join(words)
