"""Issue 13: the journal. A state-changing vnhost killed with SIGKILL is repaired by the next vnhost
command that opens the device (or by ``vnhost recover``), from what it recorded before its first
write; a run killed after verification is recognised as finished."""

import json
import os
import signal
import subprocess
import sys
import time

from test_cli import SimProcess, vnhost
from test_cli_calibrate import output_of, same_output

from vnhost.device import Device
from vnhost.procedure.backup import encode_registers
from vnhost.procedure.journal import Journal, finish, recover
from vnhost.registers import MagCalControl, MagCompensation


def _start(args, state):
    env = {k: v for k, v in os.environ.items() if not k.startswith("VNHOST_")}
    env["VNHOST_STATE_DIR"] = state
    return subprocess.Popen([sys.executable, "-m", "vnhost"] + args, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(proc, words, seconds=60):
    deadline = time.monotonic() + seconds
    line = ""
    while words not in line and time.monotonic() < deadline and proc.poll() is None:
        line = proc.stderr.readline()
    assert words in line, "never saw {!r}".format(words)


def _info(path, state):
    result = vnhost("info", "--port", path, "--json", env={"VNHOST_STATE_DIR": state})
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout), result.stderr


def test_kill_9_during_collection_is_repaired_by_the_next_info(tmp_path):
    state = str(tmp_path / "state")
    with SimProcess("--speed", "5") as sim:       # the simulator outlives the killed process
        before, _ = _info(sim.path, state)
        proc = _start(["calibrate", "--port", sim.path, "--yes"], state)
        _wait_for(proc, "phase collect")
        time.sleep(1.0)                             # well into collection: 44 changed, 47 reset
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        assert proc.returncode == -signal.SIGKILL
        journal = os.listdir(os.path.join(state, "journal"))
        assert len(journal) == 1, journal
        killed = vnhost("register", "read", "44", "--port", sim.path, "--json", env={"VNHOST_STATE_DIR": "/nonexistent"})
        assert json.loads(killed.stdout)["values"]["hsi_output"] == 1     # left as the kill found it
        after, stderr = _info(sim.path, state)
        again, quiet = _info(sim.path, state)
    assert "unfinished `vnhost calibrate`" in stderr and "completed its rollback" in stderr, stderr
    assert same_output(output_of(before), output_of(after))
    assert os.listdir(os.path.join(state, "journal")) == [] and quiet == ""
    assert same_output(output_of(after), output_of(again))
