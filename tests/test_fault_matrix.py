"""Issue: reliability. Every fault in every phase either survives or fails cleanly; nothing is lost,
and no WNV is sent unless verification passed (``faultmatrix.run_case`` classifies each run)."""

import pytest

from faultmatrix import FAULTS, PHASES, run_case


@pytest.mark.parametrize("phase", PHASES)
@pytest.mark.parametrize("fault", FAULTS)
def test_fault_in_phase(fault, phase):
    result = run_case(phase, fault)
    assert result["outcome"] in ("survived", "failed cleanly"), result
    if result["outcome"] == "failed cleanly":
        assert result["exit_code"] in (65, 66, 69, 74, 76) and not result["wnv"]
    else:
        assert result["wnv"]


def test_a_device_at_another_baud_rate_is_found_and_calibrated():
    assert run_case("backup", None, baud_mismatch=57600)["outcome"] == "survived"
