"""The fault matrix, every cell a real process: ``vnhost`` commands run as processes against a
``vnhost sim`` process (a pseudo-terminal under a stable symlink, real time) that outlives them,
struck where a fault can hurt most.

Each cell starts a simulator, reads every register vnhost touches (``TOUCHED``: RAM, and flash as it
is at power-up), runs one command and strikes: each simulator fault switched on as a calibration
phase begins (read from the command's own ``phase ...`` lines and passed to the simulator's
``--control`` input: ``vnhost sim``'s fault options, ``vnhost.sim.control``), ``SIGKILL`` as a phase
begins, ``SIGKILL`` or a fault inside a write sequence (the simulator holds its input after the
n-th matching command line, ``vnhost sim --hold-after``, and says so), a power cut of the device
after WNV (with the host killed too, or not), a second vnhost on the same device, a journal that
cannot be written. Then the device is itself again (``heal``: plugged in, talking, no random
faults), the next command runs (``vnhost info --state-dir D``, which completes the journal of a
killed run), then every touched register is read again, in RAM and, after a power cycle, in
flash, and compared: a run that passed must hold what it wrote in RAM (and in flash where it
persisted) and everything else as found; any other must have left RAM and flash as found. A WNV the
simulator received before the command said verification had passed (its ``phase persist`` line) is
counted against it.

``CELLS`` names every cell; ``run(cell)`` runs one. Used by ``scripts/fault_matrix.py`` (all of
them, for docs/faults.md) and by ``tests/test_fault_matrix.py`` (a sample: each costs a process or
three, and a full calibration on a pty takes 40 s of wall time).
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
from vnhost.procedure.backup import BACKED_UP, backup_data, write_backup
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
    """``vnhost sim`` in a process, served under the symlink ``path``; its stdout lines in ``lines``
    (held ..., wnv, power cycled, control ...)."""

    def __init__(self, link, *args):
        args = list(args)
        if "--motion-start" not in args:
            args += ["--motion-start", "reset"]
        self.proc = subprocess.Popen([sys.executable, "-m", "vnhost", "sim", "--speed", SPEED, "--events", "--control",
                                      "--link", link] + args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.path = self.proc.stdout.readline().strip()
        assert self.path == link, "the simulator did not start: {}".format(self.proc.stderr.read()[-300:])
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
        assert self.wait_for("power cycled", 60), "the simulator did not power-cycle"
        time.sleep(2.0 / float(SPEED) + 0.3)    # its reboot, 1.5 s of its time

    def release(self):
        self.proc.send_signal(signal.SIGUSR2)

    def control(self, line):
        """Tell the simulator ``line`` (``vnhost.sim.control``) and wait for its answer."""
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = self.wait_for("control", 60)      # (a loaded machine starves the simulator for seconds)
        assert answer == "control " + line, answer

    def stop(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:     # a starved simulator: never left behind (the cell is judged already)
            self.proc.kill()
            self.proc.wait(timeout=10)


def registers(path, attempts=4):
    """Every touched register's wire numbers, as the device reads now. The harness's own reads are
    tried again on a loaded machine (a read that timed out is no finding about the command judged)."""
    from vnhost.errors import VnhostError
    for attempt in range(attempts):
        try:
            with Device.open(path) as device:
                values = {}
                for reg in TOUCHED:
                    value = device.read_optional(reg)
                    values[reg] = None if value is None else list(value.flat())
                return values, device.generation
        except VnhostError:
            if attempt == attempts - 1:
                raise
            time.sleep(1.0)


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


from proccells import (CELLS, COMMAND_FAULTS, COMMANDS, FAULTS, PHASES, RATES, TIMED,  # noqa: F401 (the matrix's)
                       _HELD, _SOLUTION, _fault_line)


def run(name, seed=3, next_command=True):
    """Run the cell ``name`` (see CELLS); returns a dict: the outcome (survived, failed cleanly or
    lost), the command's exit code, what differs, the WNVs the device received and whether the
    command had reached ``phase persist`` (verification passed) before the first of them.
    ``next_command=False`` leaves out the next command (a killed run is then never completed: the
    judge must call it lost)."""
    args, how, where, sim_args = CELLS[name]
    with tempfile.TemporaryDirectory(prefix="vnhost-procmatrix-") as scratch:
        state = os.path.join(scratch, "state")
        files = {"SOLUTION": os.path.join(scratch, "solution.json"), "OUT": os.path.join(scratch, "out.csv"),
                 "BACKUP": os.path.join(scratch, "backup.json")}
        args = [files.get(a, a) for a in args]
        with open(files["SOLUTION"], "w") as f:
            json.dump(_SOLUTION, f)
        hold = []
        if how in _HELD:
            hold = ["--hold-after", where[0] if how == "fault_held" else where]
        elif how == "term_then_kill":
            hold = ["--hold-after", "VNWRG,23#2"]      # the rollback's first write (23 is written once before)
        sim = Sim(os.path.join(scratch, "usb-VectorNav-sim"), "--seed", str(seed), *(hold + sim_args))
        try:
            return _cell(sim, args, how, where, state, files, next_command)
        finally:
            sim.stop()


def _restore_setup(sim, backup):
    """A backup of the device as it is, then register 23 changed by hand since: restore puts the
    backup back. Returns the registers the backup holds."""
    with Device.open(sim.path) as device:
        saved = {cls: device.read_register(cls) for cls in BACKED_UP}
        os.rename(write_backup(os.path.dirname(backup), backup_data(device.info, saved)), backup)
        device.write_register(type(saved[BACKED_UP[0]])(((1.01, 0, 0), (0, 0.99, 0), (0, 0, 1.0)), (0.02, -0.01, 0.0)))


def _strike(sim, proc, how, where, state, lines, seen):
    """Strike the command ``proc`` as ``how`` says; returns (struck, the second vnhost's result)."""
    if how in ("kill_at_phase", "fault_at_phase"):
        phase = where if how == "kill_at_phase" else where[0]
        if not _until(lines, "phase " + phase, seen, WAIT):
            return False, None
        if how == "kill_at_phase":
            proc.send_signal(signal.SIGKILL)
        else:
            sim.control(_fault_line(where[1]))
        return True, None
    if how == "kill_at_log":
        if _until(lines, where, seen, WAIT):
            time.sleep(1.0)
            proc.send_signal(signal.SIGKILL)
            return True, None
        return False, None
    if how in _HELD:
        struck = bool(sim.wait_for("held", WAIT, proc))
        if struck:
            if how == "fault_held":
                sim.control(_fault_line(where[1]))
            elif how != "power_held":
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
            if how in ("power_held", "power_kill_held"):
                sim.power_cycle()
        sim.release()
        return struck, None
    if how == "term_then_kill":
        struck = False
        if _until(lines, "phase " + where, seen, WAIT):
            time.sleep(1.0)
            proc.send_signal(signal.SIGTERM)
            if sim.wait_for("held", 60, proc):
                struck = True
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
        sim.release()
        return struck, None
    if how == "second":
        if not _until(lines, "phase " + where, seen, WAIT):
            return False, None
        second = subprocess.run([sys.executable, "-m", "vnhost", "calibrate", "--yes", "--port", sim.path],
                                capture_output=True, text=True, env=_env(state + "-2"), timeout=60)
        proc.send_signal(signal.SIGTERM)      # then the first stopped as systemd stops a unit: 143, restored
        return True, second
    return how == "none", None


def _cell(sim, args, how, where, state, files, next_command=True):
    start, generation = registers(sim.path)         # RAM as the device powered up: flash
    restore = args[0] == "restore"
    if restore:
        _restore_setup(sim, files["BACKUP"])
    before, _ = registers(sim.path) if restore else (start, generation)
    if how == "journal_fails":
        os.makedirs(state)
        open(os.path.join(state, "flash"), "w").close()   # where the record of WNV goes: a file
    proc = _start(args + ["--port", sim.path], state)
    lines, seen = queue.Queue(), []
    _watch(proc, lines)
    struck, second = _strike(sim, proc, how, where, state, lines, seen)
    out, err = proc.communicate(timeout=WAIT)
    while _until(lines, "\0", seen, 0.5):
        pass
    struck = struck or how == "journal_fails" and "cannot record WNV" in "\n".join(seen)
    code = proc.returncode
    sim.control("heal")      # plugged in again, talking, no random faults: the next command can run
    folder = os.path.join(state, "journal")
    journal_before = [n for n in os.listdir(folder) if n.endswith(".json")] if os.path.isdir(folder) else []
    after_cmd = subprocess.CompletedProcess([], 0, "", "")     # (none, with next_command=False)
    for _ in range(3 if next_command else 0):   # the next command that reaches the device (again if it found none)
        after_cmd = subprocess.run([sys.executable, "-m", "vnhost", "info", "--port", sim.path, "--json",
                                    "--state-dir", state], capture_output=True, text=True, env=_env(state), timeout=60)
        if after_cmd.returncode != 69:
            break
    ram, _ = registers(sim.path)
    sim.power_cycle()
    flash, _ = registers(sim.path)
    wnv_lines = [line for line in sim.drain() if line.startswith("wnv")]
    dry = "--dry-run" in args
    calibrate = args[0] == "calibrate" and not dry
    persist = calibrate or "--persist" in args
    # every line of its stderr: the watching thread and communicate() both read the pipe, so a line may
    # have reached either (a long run's "phase persist" was found in err only, and the cell called lost)
    stderr_lines = seen + (err or "").splitlines()
    verified_first = any("phase persist" in line for line in stderr_lines) or not calibrate
    # killed once its run had ended (verified, WNV sent, the journal cleared): nothing left to complete
    # (one WNV: a rollback after WNV would have sent a second)
    ended = calibrate and len(wnv_lines) == 1 and verified_first \
        and any("phase done" in line for line in stderr_lines) and not journal_before
    finished = "recognised as finished" in after_cmd.stderr or ended
    differ = []
    if code == 0 or finished:
        wrote = calibrate or args[0] in ("apply", "register")         # what their success leaves in RAM
        differ += differences(start if restore else before, ram, generation, calibrated=wrote)
        if persist:       # flash holds what RAM holds
            differ += ["flash: " + d for d in differences(ram, flash, generation)]
            if calibrate and not finished and '"persisted": true' not in out and "written to flash" not in out:
                differ.append("passed without writing to flash")
        else:             # flash as the device powered up
            differ += ["flash: " + d for d in differences(start, flash, generation)]
    else:
        differ += differences(before, ram, generation) + ["flash: " + d for d in differences(start, flash, generation)]
    if (dry or not persist) and wnv_lines:
        differ.append("WNV from a command that does not persist")
    journal_left = os.listdir(folder) if os.path.isdir(folder) else []
    if journal_left:
        differ.append("journal left: {}".format(journal_left))
    if second is not None and second.returncode != 75:
        differ.append("the second vnhost exited {} (not 75): {}".format(second.returncode, second.stderr[-200:]))
    if how == "second" and code != 143:
        differ.append("SIGTERM gave {}, not 143".format(code))
    if code not in (0, 2, 65, 66, 69, 70, 74, 75, 76, 78, 130, 143, KILLED):
        differ.append("exit code {}".format(code))
    if "Traceback" in err:
        differ.append("a traceback: " + err.strip().splitlines()[-1][:160])
    lost = bool(differ) or (wnv_lines and not verified_first) or after_cmd.returncode != 0
    outcome = "lost" if lost else "survived" if code == 0 or finished else "failed cleanly"
    return {"outcome": outcome, "exit_code": code, "differences": differ, "wnv": len(wnv_lines),
            "struck": struck_words(struck, stderr_lines),
            "wnv_unverified": bool(wnv_lines and not verified_first), "next": after_cmd.stderr.strip()[-300:],
            "second": None if second is None else second.returncode,
            "reason": _reason(out, err)}


def _reason(out, err):
    """The reason a run gave for its end (its report's ``status: failed (REASON)``, else the first
    words of its last ``error:`` line), for the table."""
    import re
    found = re.search(r"^status: \w+ \((\w+)\)", out or "", re.M)
    if found:
        return found.group(1)
    for line in reversed((err or "").splitlines()):
        if "error:" in line:
            return line.split("error:", 1)[1].split(": ")[0].strip()[:60]
    return ""
