"""``vnhost plot`` draws any recording, the ones it cannot fit included (a planar drive), as a subprocess."""

import pytest

from test_cli import vnhost

pytest.importorskip("matplotlib", reason="plots need the extra [plot] (matplotlib)")

PLANAR = "vnsim://?speed=max&motion_start=0&motion=planar"


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("planar") / "planar.csv")
    result = vnhost("record", "--port", PLANAR, "--seconds", "30", "-o", path)
    assert result.returncode == 0, result.stderr
    return path


def test_a_planar_drive_is_drawn_with_the_reason_it_is_not_fitted(planar, tmp_path):
    out = tmp_path / "planar.png"
    result = vnhost("plot", planar, "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20000
    assert "planar" in result.stderr and "rotate about" in result.stderr and "Traceback" not in result.stderr


def test_the_reason_is_written_on_the_figure_beside_the_raw_rows(planar):
    import matplotlib.pyplot as plt
    from vnhost.plot import figure
    fig = figure(planar)
    try:
        words = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
        assert "not fitted" in words and "planar" in words
        titles = [ax.get_title() for ax in fig.axes]
        assert sum("as recorded" in t for t in titles) == 3           # the three projections
        assert any(t.startswith("the norm of the field") for t in titles)
        assert any(t.startswith("coverage") for t in titles)
        assert len([ax for ax in fig.axes if ax.name == "3d"]) == 1    # raw only: nothing compensated
    finally:
        plt.close(fig)


def test_a_failed_calibration_report_is_drawn_with_its_message(planar, tmp_path):
    import json
    import shutil
    shutil.copy(planar, str(tmp_path / "samples.csv"))
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"kind": "calibrate", "status": "failed", "samples_file": "samples.csv",
                                  "message": "the device did not turn enough"}))
    result = vnhost("plot", str(report), "-o", str(tmp_path / "r.png"))
    assert result.returncode == 0, result.stderr
    assert "did not turn enough" in result.stderr
