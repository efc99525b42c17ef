"""Issues: reliability, and 13 (crash consistency). Every fault in every phase either survives or
fails cleanly; nothing is lost (for a killed process or a device that went away: once the next
vnhost command has opened the device), and no WNV is sent unless verification passed
(``faultmatrix.run_case`` classifies each run). The other state-changing commands likewise."""

import pytest

from faultmatrix import COMMAND_FAULTS, COMMANDS, FAULTS, KILLED, PHASES, run_case, run_command, run_killed_after_wnv


@pytest.mark.parametrize("phase", PHASES)
@pytest.mark.parametrize("fault", FAULTS)
def test_fault_in_phase(fault, phase):
    result = run_case(phase, fault)
    assert result["outcome"] in ("survived", "failed cleanly"), result
    if result["outcome"] == "failed cleanly":
        assert result["exit_code"] in (65, 66, 69, 74, 76, KILLED) and not result["wnv"]
    else:
        assert result["wnv"]


@pytest.mark.parametrize("phase", ("collect", "reset", "stop"))
@pytest.mark.parametrize("fault", ("reset_at", "replug_at", "replug_lost"))
def test_a_reset_or_a_replug_before_the_solution_is_applied_is_ridden_out(fault, phase):
    assert run_case(phase, fault)["outcome"] == "survived"


def test_a_run_killed_after_wnv_is_recognised_as_finished():
    result = run_killed_after_wnv()
    assert result["outcome"] == "survived", result


@pytest.mark.parametrize("fault", COMMAND_FAULTS)
@pytest.mark.parametrize("command", COMMANDS)
def test_other_commands_keep_the_output_as_found(command, fault):
    result = run_command(command, fault)
    assert result["outcome"] in ("survived", "failed cleanly"), result
    if fault == "none":
        assert result["outcome"] == "survived", result


def test_a_device_at_another_baud_rate_is_found_and_calibrated():
    assert run_case("backup", None, baud_mismatch=57600)["outcome"] == "survived"
