"""The fault matrix of real processes: ``vnhost`` commands run as processes against a ``vnhost sim``
process (a pseudo-terminal, real time) that outlives them, stopped where a fault can hurt most.

Each cell starts a simulator, reads every register vnhost touches (``TOUCHED``: RAM, and flash as it
is at power-up), runs one command and strikes: ``SIGKILL`` as a phase begins (read from the
command's own ``phase ...`` lines), ``SIGKILL`` inside a write sequence (the simulator holds its input
after the n-th matching command line, ``vnhost sim --hold-after``, and says so), a power cut of the
device after WNV (``SIGUSR1`` to the simulator; with the host killed too, or not), a second vnhost on
the same device, a journal that cannot be written. Then the next command (``vnhost info --state-dir
D``, which completes the journal of a killed run), then every touched register is read again, in RAM
and, after a power cycle, in flash, and compared: a run that passed must hold its calibration in RAM
and flash and everything else as found; any other must have left RAM and flash as found. A WNV the
simulator received before the command said verification had passed (its ``phase persist`` line) is
counted against it.

``CELLS`` names every cell; ``run(cell)`` runs one. Used by ``scripts/fault_matrix.py`` (all of
them, for docs/faults.md) and by ``tests/test_fault_matrix.py`` (a few: each costs a process or
three, and a full calibration on a pty takes 30 s of wall time).
"""

import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from vnhost.device import Device
from vnhost.sim.pipeline import effective

#: Every register a vnhost command may write (44 is compared field by field: HSIMode and
#: ConvergeRate exactly, HSIOutput through the output it gives with 23 and 47).
TOUCHED = (5, 6, 7, 23, 30, 44, 47, 75, 76, 77)
SPEED = "10"
WAIT = 300        # seconds: how long a cell waits for its moment (a loaded machine makes a run slow)
KILLED = -signal.SIGKILL


def _env(state):
    env = {k: v for k, v in os.environ.items() if not k.startswith("VNHOST_") or k == "VNHOST_LOCK_DIR"}
    env["VNHOST_STATE_DIR"] = state
    return env


class Sim:
    """``vnhost sim`` in a process: ``path``, its stdout lines in ``lines`` (held ..., wnv, power cycled)."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([sys.executable, "-m", "vnhost", "sim", "--speed", SPEED, "--motion-start",
                                      "reset", "--events"] + list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.path = self.proc.stdout.readline().strip()
        self.lines = queue.Queue()
        self.seen = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.strip())

    def wait_for(self, prefix, seconds=90, client=None):
        """The next line starting with ``prefix``, or None after ``seconds`` or once ``client`` (a
        process) has ended without it."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if client is not None and client.poll() is not None:
                    return None
                continue
            self.seen.append(line)
            if line.startswith(prefix):
                return line
        return None

    def drain(self):
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                return self.seen

    def power_cycle(self):
        self.proc.send_signal(signal.SIGUSR1)
        assert self.wait_for("power cycled", 10), "the simulator did not power-cycle"
        time.sleep(2.0 / float(SPEED) + 0.3)    # its reboot, 1.5 s of its time

    def release(self):
        self.proc.send_signal(signal.SIGUSR2)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=10)


def registers(path):
    """Every touched register's wire numbers, as the device reads now."""
    with Device.open(path) as device:
        values = {}
        for reg in TOUCHED:
            value = device.read_optional(reg)
            values[reg] = None if value is None else list(value.flat())
        return values, device.generation


def _output(regs, generation):
    return effective(regs[23], regs[44], regs[47], generation)


def differences(before, after, generation, calibrated=False):
    """What differs between two readings (a list of words): the output of 23, 44 and 47, HSIMode
    and ConvergeRate, and every other register exactly. ``calibrated``: 23 and 44 may hold a new
    calibration (HSIMode off, HSIOutput register 23 only), the rest must not change."""
    said = []
    exact = np.allclose(before[23], after[23], atol=2e-6) and before[44] == after[44]
    if not calibrated and not exact:   # (47 is the estimator's: it moves while the device moves and HSIMode runs)
        (C0, B0), (C1, B1) = _output(before, generation), _output(after, generation)
        if not (np.allclose(C0, C1, atol=2e-5) and np.allclose(B0, B1, atol=2e-5)):
            said.append("the output (23, 44, 47)")
        if [before[44][0], before[44][2]] != [after[44][0], after[44][2]]:
            said.append("44 HSIMode/ConvergeRate {} -> {}".format(before[44], after[44]))
    for reg in TOUCHED:
        if reg in (23, 44, 47):
            continue
        if before[reg] != after[reg]:
            said.append("{} {} -> {}".format(reg, before[reg], after[reg]))
    return said


def struck_words(struck, seen):
    """Whether the fault struck; if not, how the run ended first (its last line)."""
    if struck:
        return True
    last = [line for line in seen if line.strip()]
    return "not struck: the run ended first ({})".format(last[-1][:120] if last else "no output")


def _start(args, state):
    return subprocess.Popen([sys.executable, "-m", "vnhost"] + args, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env(state))


def _watch(proc, sink):
    def read():
        for line in proc.stderr:
            sink.put(line.rstrip())
        sink.put(None)
    threading.Thread(target=read, daemon=True).start()


def _until(lines, words, seen, seconds=120):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        if line is None:
            return False
        seen.append(line)
        if words in line:
            return True
    return False


#: name -> (the command's arguments after --port P, how it is struck, its argument)
CELLS = {}
for _phase in ("backup", "stream", "prepare", "reset", "collect", "stop", "solve", "apply", "verify", "persist",
               "done"):
    CELLS["kill at " + _phase] = (["calibrate", "--yes"], "kill_at_phase", _phase)
CELLS.update({
    "kill between the two writes of 44 (reset)": (["calibrate", "--yes"], "kill_held", "VNWRG,44#3"),
    "kill between the writes of 23 and 44 (apply)": (["calibrate", "--yes"], "kill_held", "VNWRG,23#1"),
    "kill as WNV is answered": (["calibrate", "--yes"], "kill_held", "VNWNV#1"),
    "kill in the rollback (SIGTERM in verify, then kill after its first write)":
        (["calibrate", "--yes"], "term_then_kill", "verify"),
    "power cut after WNV": (["calibrate", "--yes"], "power_held", "VNWNV#1"),
    "power cut after WNV, the host killed too": (["calibrate", "--yes"], "power_kill_held", "VNWNV#1"),
    "two vnhost processes on one device (the second refused, the first then stopped by SIGTERM)":
        (["calibrate", "--yes"], "second", "collect"),
    "a journal that cannot be written (the record of WNV)": (["calibrate", "--yes"], "journal_fails", None),
    "apply --persist, killed after its first write": (["apply", "SOLUTION", "--persist"], "kill_held", "VNWRG,23#1"),
    "apply --persist, killed as WNV is answered": (["apply", "SOLUTION", "--persist"], "kill_held", "VNWNV#1"),
    "register write 44, killed after it": (["register", "write", "44", "0", "1", "4"], "kill_held", "VNWRG,44#1"),
    "record, killed after its first write": (["record", "--seconds", "3", "-o", "OUT"], "kill_held", "VNWRG,44#1"),
    "record, killed while recording": (["record", "--seconds", "30", "-o", "OUT"], "kill_at_log", "recording"),
})

_SOLUTION = {"C": [[1.02, 0.01, 0.0], [0.01, 0.98, 0.0], [0.0, 0.0, 1.01]], "B": [0.05, -0.03, 0.02], "units": "G"}


def run(name, seed=3):
    """Run the cell ``name`` (see CELLS); returns a dict: the outcome (survived, failed cleanly or
    lost), the command's exit code, what differs, the WNVs the device received and whether the
    command had reached ``phase persist`` (verification passed) before the first of them."""
    args, how, where = CELLS[name]
    with tempfile.TemporaryDirectory(prefix="vnhost-procmatrix-") as scratch:
        state = os.path.join(scratch, "state")
        args = [os.path.join(scratch, "solution.json") if a == "SOLUTION" else
                os.path.join(scratch, "out.csv") if a == "OUT" else a for a in args]
        with open(os.path.join(scratch, "solution.json"), "w") as f:
            json.dump(_SOLUTION, f)
        hold = ["--hold-after", where] if how in ("kill_held", "power_held", "power_kill_held") else []
        if how == "term_then_kill":
            hold = ["--hold-after", "VNWRG,23#2"]      # the rollback's first write (23 is written once before)
        sim = Sim("--seed", str(seed), *hold)
        try:
            return _cell(name, sim, args, how, where, state)
        finally:
            sim.stop()


def _cell(name, sim, args, how, where, state):
    before, generation = registers(sim.path)
    if how == "journal_fails":
        os.makedirs(state)
        open(os.path.join(state, "flash"), "w").close()   # where the record of WNV goes: a file
    proc = _start(args + ["--port", sim.path], state)
    lines, seen = queue.Queue(), []
    _watch(proc, lines)
    second, struck = None, False
    if how == "kill_at_phase":
        if _until(lines, "phase " + where, seen, WAIT):
            proc.send_signal(signal.SIGKILL)
            struck = True
    elif how == "kill_at_log":
        if _until(lines, where, seen, WAIT):
            time.sleep(1.0)
            proc.send_signal(signal.SIGKILL)
            struck = True
    elif how in ("kill_held", "power_held", "power_kill_held"):
        if sim.wait_for("held", WAIT, proc):
            struck = True
            if how != "power_held":
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
            if how != "kill_held":
                sim.power_cycle()
        sim.release()
    elif how == "term_then_kill":
        if _until(lines, "phase " + where, seen, WAIT):
            time.sleep(1.0)
            proc.send_signal(signal.SIGTERM)
            if sim.wait_for("held", 60, proc):
                struck = True
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
        sim.release()
    elif how == "second":
        if _until(lines, "phase " + where, seen, WAIT):
            struck = True
            second = subprocess.run([sys.executable, "-m", "vnhost", "calibrate", "--yes", "--port", sim.path],
                                    capture_output=True, text=True, env=_env(state + "-2"), timeout=60)
            proc.send_signal(signal.SIGTERM)      # then the first stopped as systemd stops a unit: 143, restored
    out, err = proc.communicate(timeout=WAIT)
    while _until(lines, "\0", seen, 0.5):
        pass
    seen += (err or "").splitlines()
    struck = struck or how == "journal_fails" and "cannot record WNV" in "\n".join(seen)
    code = proc.returncode
    folder = os.path.join(state, "journal")
    journal_before = [n for n in os.listdir(folder) if n.endswith(".json")] if os.path.isdir(folder) else []
    after_cmd = subprocess.run([sys.executable, "-m", "vnhost", "info", "--port", sim.path, "--json", "--state-dir",
                                state], capture_output=True, text=True, env=_env(state), timeout=60)
    ram, _ = registers(sim.path)
    sim.power_cycle()
    flash, _ = registers(sim.path)
    passed = code == 0
    calibrate = args[0] == "calibrate"
    wnv_lines = [line for line in sim.drain() if line.startswith("wnv")]
    verified_first = any("phase persist" in line for line in seen) or not calibrate
    # killed once its run had ended (verified, WNV sent, the journal cleared): nothing left to complete
    # (one WNV: a rollback after WNV would have sent a second)
    ended = calibrate and len(wnv_lines) == 1 and verified_first and any("phase done" in line for line in seen) \
        and not journal_before
    finished = "recognised as finished" in after_cmd.stderr or ended
    changes = args[0] in ("apply", "register")      # their success leaves what they wrote
    if passed or finished:
        differ = differences(before, ram, generation, calibrated=calibrate or changes) + \
            ["flash: " + d for d in differences(ram, flash, generation)]
        if args[0] == "register":
            differ = [d for d in differ if not d.startswith("flash")]   # a register write is RAM only
        if calibrate and not finished and '"persisted": true' not in out and "written to flash" not in out:
            differ.append("passed without writing to flash")
    else:
        differ = differences(before, ram, generation) + ["flash: " + d for d in differences(before, flash, generation)]
    journal_left = os.listdir(os.path.join(state, "journal")) if os.path.isdir(os.path.join(state, "journal")) else []
    if journal_left:
        differ.append("journal left: {}".format(journal_left))
    if second is not None and second.returncode != 75:
        differ.append("the second vnhost exited {} (not 75): {}".format(second.returncode, second.stderr[-200:]))
    if how == "second" and code != 143:
        differ.append("SIGTERM gave {}, not 143".format(code))
    lost = bool(differ) or (wnv_lines and not verified_first) or after_cmd.returncode != 0
    outcome = "lost" if lost else "survived" if passed or finished else "failed cleanly"
    return {"cell": name, "outcome": outcome, "exit_code": code, "differences": differ, "wnv": len(wnv_lines),
            "struck": struck_words(struck, seen),
            "wnv_unverified": bool(wnv_lines and not verified_first), "next": after_cmd.stderr.strip()[-300:],
            "second": None if second is None else second.returncode}
