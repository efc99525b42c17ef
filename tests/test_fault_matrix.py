"""Issues: reliability, 13 (crash consistency) and 22 (one transaction, flash included). Every
fault in every phase either survives or fails cleanly; nothing is lost, in RAM or in flash, for
any register vnhost touches (for a killed process or a device that went away: once the next vnhost
command has opened the device), and no WNV is sent unless verification passed.

The whole matrix is ``scripts/fault_matrix.py`` (docs/faults.md), every cell a real process
(``procmatrix``); here a sample of its cells, one of each kind of strike, the cheapest of each
kind (a full calibration on a pty takes 40 s of wall time, so the calibrations struck here are
struck early), and the judge's own ability to fail. Then a few in-process cells (``faultmatrix``,
virtual time) for what only a whole calibration reaches: a fault in verification, a power cut as
WNV is answered, a kill after WNV."""

import pytest

import procmatrix
from faultmatrix import KILLED, run_case, run_killed_after_wnv

SAMPLE = (
    "kill between the two writes of 44 (reset)",          # calibrate killed inside a write sequence
    "kill at stream",                                      # SIGKILL at a phase boundary
    "register write 44, killed after it",
    "apply --persist, killed as WNV is answered",          # flash written, then put back by the next command
    "restore: kill after its first write",
    "record: reset_at after its first write",              # a simulator fault through vnhost sim --control
    "apply: replug_lost after its first write",            # the cable pulled, the device back from flash
    "two vnhost processes on one device (the second refused, the first then stopped by SIGTERM)",
)


@pytest.mark.parametrize("cell", SAMPLE)
def test_real_processes(cell):
    result = procmatrix.run(cell)
    assert result["struck"] is True, result
    assert result["outcome"] in ("survived", "failed cleanly") and not result["wnv_unverified"], result


def test_the_judge_calls_a_killed_run_that_nobody_completed_lost():
    """Without the next command a register write killed after its write leaves 44 changed and its
    journal behind: the same cell, judged the same way, must say so."""
    result = procmatrix.run("register write 44, killed after it", next_command=False)
    assert result["outcome"] == "lost", result
    assert any(d.startswith("44 HSIMode") for d in result["differences"]), result
    assert any(d.startswith("journal left") for d in result["differences"]), result


def test_differences_sees_every_register_it_compares():
    regs = {5: [115200], 6: [14], 7: [40], 23: [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0], 30: [0, 0, 0, 0, 1, 0, 1],
            44: [1, 3, 5], 47: [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0], 75: [0, 0, 0], 76: [0, 0, 0], 77: [0, 0, 0]}
    assert procmatrix.differences(regs, regs, 2) == []
    for reg, value in ((5, [921600]), (6, [0]), (7, [200]), (30, [0, 0, 0, 0, 3, 0, 1]), (75, [1, 0, 0]),
                       (44, [0, 3, 5]), (44, [1, 3, 4]), (23, [1, 0, 0, 0, 1, 0, 0, 0, 1, 0.1, 0, 0])):
        changed = {**regs, reg: value}
        said = procmatrix.differences(regs, changed, 2)
        assert said, (reg, value)
    # a calibration may change 23 and 44, nothing else
    assert procmatrix.differences(regs, {**regs, 23: [1.02] + regs[23][1:], 44: [0, 1, 5]}, 2, calibrated=True) == []
    assert procmatrix.differences(regs, {**regs, 6: [0]}, 2, calibrated=True)


def _judge(result):
    assert result["outcome"] in ("survived", "failed cleanly"), result
    assert not result["wnv_unverified"], result
    if result["outcome"] == "failed cleanly":
        assert result["exit_code"] in (65, 66, 69, 74, 76, KILLED), result
    else:
        assert result["wnv"]


@pytest.mark.parametrize("fault", ("reset_at", "replug_lost"))
def test_in_process_a_reset_in_verification_fails_cleanly(fault):
    _judge(run_case("verify", fault))


def test_in_process_a_power_cut_as_wnv_is_answered_is_ridden_out_with_flash_holding_the_calibration():
    result = run_case("persist", "power_after_wnv")
    _judge(result)
    assert result["outcome"] == "survived" and result["flash"] == "written", result


def test_in_process_a_run_killed_after_wnv_is_recognised_as_finished():
    result = run_killed_after_wnv()
    assert result["outcome"] == "survived", result
