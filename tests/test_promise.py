"""Issue 13, item 4: every state-changing command leaves the output as it found it unless it
succeeded: record with a running estimator and a prior register 23, apply when WNV fails or the
backup folder cannot be written, and dry runs (nothing written, ``passed`` only when verified)."""

import json
import os

import numpy as np
import pytest

from test_cli import vnhost
from faultmatrix import output_map, same_output

from vnhost.device import Device
from vnhost.errors import NoResponseError
from vnhost.procedure.journal import Journal
from vnhost.procedure.contract import Options
from vnhost.procedure.runner import Runner, apply_solution
from vnhost.record import record


def open_sim(**options):
    query = "&".join("{}={}".format(k, v) for k, v in options.items())
    return Device.open("vnsim://?speed=max" + ("&" + query if query else ""))


def writes(engine):
    return [text for _, text in engine.received if text.startswith(("VNWRG", "VNWNV", "VNRFS", "VNRST"))]


def test_record_freezes_a_running_estimator_and_restores_23_and_44_exactly(tmp_path):
    device = open_sim(calibrated=1, motion_start=0, seed=4)
    engine = device.serial.sim
    device.write_register(type(device.read_register(44))(1, 3, 5))   # estimator running, output uses 47
    device.clock.sleep(5.0)
    device.read_register(47)                                         # the simulator catches up to now
    regs = {k: list(engine.regs[k]) for k in (23, 44, 47)}
    worst = engine.truth_report()["heading_error_worst_deg"]
    samples, header = record(device, 30.0, journal=Journal(str(tmp_path)), port="vnsim://")
    assert len(samples) > 1000
    assert np.allclose(engine.regs[23], regs[23], atol=1e-6) and engine.regs[44] == regs[44]   # as printed
    assert np.allclose(engine.regs[47], regs[47], atol=1e-9)          # frozen while 23 was identity
    assert abs(engine.truth_report()["heading_error_worst_deg"] - worst) < 1e-3
    modes = [t for t in writes(engine) if t.startswith("VNWRG,44")]
    assert modes[1].startswith("VNWRG,44,0,1")                           # HSIMode off before 23 identity
    assert os.listdir(str(tmp_path / "journal")) == []


def test_apply_whose_wnv_fails_puts_registers_23_and_44_back_exactly(tmp_path):
    device = open_sim()
    engine = device.serial.sim
    before = {k: list(engine.regs[k]) for k in (23, 44)}
    mapped = output_map(engine)

    def no_wnv():
        raise NoResponseError("no reply to $VNWNV (simulated)")
    device.write_settings = no_wnv
    with pytest.raises(NoResponseError):
        apply_solution(device, np.eye(3) * 1.01, [0.01, 0.02, 0.03], str(tmp_path / "b"), persist=True,
                       journal=Journal(str(tmp_path)))
    assert engine.regs[44] == before[44] == [1, 3, 5]                  # no fold: 47 never changed
    assert engine.regs[23] == before[23] and same_output(mapped, output_map(engine))
    # WNV may have reached flash (no reply), and the rollback's WNV failed too: the journal stays, saying
    # so, for the next command to put flash back
    [entry] = os.listdir(str(tmp_path / "journal"))
    assert json.load(open(str(tmp_path / "journal" / entry)))["wnv"] and len(os.listdir(str(tmp_path / "b"))) == 1


def test_apply_with_a_running_estimator_that_moves_47_before_a_failure_folds_it(tmp_path):
    """The estimator (HSIMode as found: running) learns from the new register 23 at once; when the
    command then fails, register 47 is no longer as backed up: the rollback reads it and folds the
    backed-up 47 into 23, so that the output is as found."""
    device = open_sim(motion_start=0, seed=6)
    engine = device.serial.sim
    device.clock.sleep(5.0)
    device.read_register(47)
    mapped = output_map(engine)
    assert engine.regs[44][:2] == [1, 3]

    def slow_failing_wnv():
        device.clock.sleep(5.0)            # turning on with the new register 23: register 47 moves
        raise NoResponseError("no reply to $VNWNV (simulated)")
    device.write_settings = slow_failing_wnv
    with pytest.raises(NoResponseError):
        apply_solution(device, np.eye(3) * 1.01, [0.01, 0.02, 0.03], str(tmp_path / "b"), persist=True,
                       journal=Journal(str(tmp_path)))
    assert engine.regs[44][1] == 1                                      # folded: register 23 only
    assert same_output(mapped, output_map(engine))


def _solution(tmp_path):
    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"C": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "B": [0.01, 0, 0], "units": "G"}))
    return str(path)


def test_apply_with_an_unwritable_backup_folder_is_a_usage_error_before_anything(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = vnhost("apply", _solution(tmp_path), "--port", "vnsim://?speed=max", "--backup-dir", str(blocker / "x"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "--backup-dir" in result.stderr and "cannot be made" in result.stderr


def test_apply_and_restore_honour_vnhost_state_dir(tmp_path):
    state = str(tmp_path / "state")
    result = vnhost("apply", _solution(tmp_path), "--port", "vnsim://?speed=max", env={"VNHOST_STATE_DIR": state})
    assert result.returncode == 0, result.stderr
    backups = os.listdir(os.path.join(state, "backups"))
    assert len(backups) == 1 and os.path.join(state, "backups", backups[0]) in result.stdout
    assert os.listdir(os.path.join(state, "journal")) == []


def test_a_dry_run_writes_nothing_and_passes_only_when_its_verification_passed(tmp_path):
    for profile, status in (("fw3", "passed"), ("fw2", "failed")):
        device = open_sim(profile=profile, motion_start=0)
        runner = Runner(device, Options(dry_run=True, timeout=30), str(tmp_path / "b"), journal=Journal(str(tmp_path)))
        report = runner.run()
        assert report["status"] == status, report["message"]
        assert report["verification"]["passed"] is (status == "passed")
        if status == "failed":
            assert report["reason"] == "verification_failed" and "norm half-range" in report["message"]
        assert writes(device.serial.sim) == [] and not os.path.exists(str(tmp_path / "b"))
        assert not os.path.exists(str(tmp_path / "journal"))


def test_a_failed_dry_run_keeps_no_history_and_exits_65(tmp_path):
    state = str(tmp_path / "state")
    result = vnhost("calibrate", "--port", "vnsim://?speed=max&motion_start=0", "--dry-run", "--yes", "--timeout",
                    "30", "--state-dir", state)
    assert result.returncode == 65 and "verification_failed" in result.stdout
    assert not os.path.exists(os.path.join(state, "reports"))


def test_dry_run_with_source_onboard_is_a_clear_error(tmp_path):
    result = vnhost("calibrate", "--port", "vnsim://?speed=max", "--dry-run", "--source", "onboard", "--yes",
                    "--state-dir", str(tmp_path))
    assert result.returncode == 78 and "Traceback" not in result.stderr and "--dry-run" in result.stderr
