"""Operations: the health check, the history, plots, logging, progress, the units, cron and install."""

import datetime
import fcntl
import io
import json
import logging
import os
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest

from vnhost import history, logs
from vnhost.check import check, judge
from vnhost.solver.coverage import sweep_deg
from vnhost.solver.data import Samples

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = os.path.join(ROOT, "scripts")
CALIBRATED = "vnsim://?speed=max&motion_start=0&calibrated=1"


def vnhost(*args, env=None, timeout=120, **kwargs):
    full_env = {k: v for k, v in os.environ.items() if k not in ("JOURNAL_STREAM", "NO_COLOR")
                and (not k.startswith("VNHOST_") or k == "VNHOST_LOCK_DIR")}
    full_env.update(env or {})
    return subprocess.run([sys.executable, "-m", "vnhost"] + list(args), text=True, timeout=timeout,
                          env=full_env, **dict({"capture_output": True}, **kwargs))


# ---- the health check ------------------------------------------------------------------------------

def _written(engine):
    return [text for _, text in engine.received if text.startswith(("VNWRG", "VNWNV", "VNRFS", "VNRST"))]


@pytest.mark.parametrize("options,status", [
    ({"calibrated": 1}, "healthy"),
    ({"calibrated": 1, "drift": "0.01,0.005,0"}, "degraded"),     # the hard iron moved since
    ({}, "degraded"),                                               # never calibrated
    ({"calibrated": 1, "motion": "still"}, "not_enough_motion"),    # a parked vehicle
])
def test_check_judges_and_writes_nothing(backend, options, status):
    pty = backend.kind == "pty"
    device, engine = backend(motion_start=0, seed=5, **dict(options, speed=5) if pty else options)
    before = {k: list(v) for k, v in engine.regs.items()}
    report = check(device, 6.0 if pty else 30.0)
    assert report["status"] == status, report["message"]
    assert _written(engine) == [] and {k: list(v) for k, v in engine.regs.items() if k != 47} == \
        {k: v for k, v in before.items() if k != 47}
    assert report["serial_number"] and set(report["registers"]) == {"23", "44", "47"}
    if status == "not_enough_motion":
        assert report["verification"] is None and "not enough motion" in report["message"]
    else:
        assert report["verification"]["norm_half_range_pct"] > 0


def test_check_polls_register_20_when_the_stream_carries_no_magnetometer():
    from vnhost.device import Device
    from vnhost.registers import AsyncDataOutputType
    with Device.open(CALIBRATED) as device:
        device.write_register(AsyncDataOutputType(1))   # VNYPR: no magnetometer
        device.serial.sim.received.clear()
        report = check(device, 20.0)
    assert report["status"] == "healthy" and "polling register 20" in report["input"]
    assert report["samples"] >= 100


def test_sweep_and_judge_on_synthetic_data():
    rng = np.random.default_rng(0)
    still = np.tile([0.2, 0.0, 0.45], (500, 1)) + rng.normal(0, 0.001, (500, 3))
    assert sweep_deg(still) < 1.0
    idle = judge(Samples(still, units="G"))
    assert idle["status"] == "not_enough_motion"
    assert idle["residual_hard_iron"] is None and idle["residual_hard_iron_pct"] is None   # present, null
    U = rng.normal(size=(2000, 3))
    sphere = 0.5 * U / np.linalg.norm(U, axis=1)[:, None]
    assert sweep_deg(sphere) > 170
    healthy = judge(Samples(sphere + rng.normal(0, 0.0005, sphere.shape), units="G"))
    assert healthy["status"] == "healthy" and max(map(abs, healthy["residual_hard_iron"])) < 0.001
    shifted = judge(Samples(sphere + [0.02, 0, 0], units="G"))
    assert shifted["status"] == "degraded" and shifted["residual_hard_iron"][0] == pytest.approx(0.02, abs=1e-3)
    assert shifted["residual_hard_iron_pct"] == pytest.approx(4.0, abs=0.3)   # 0.02 G of a 0.5 G field


@pytest.mark.parametrize("query,code,words", [
    ("", 0, "healthy"),
    ("&drift=0.01,0,0", 65, "degraded"),
    ("&motion=still", 66, "not enough motion"),
])
def test_check_command_exit_codes_and_kept_report(tmp_path, query, code, words):
    result = vnhost("check", "--port", CALIBRATED + query, "--seconds", "30", "--state-dir", str(tmp_path))
    assert result.returncode == code, result.stderr
    assert words in result.stdout and "Traceback" not in result.stderr
    kept = history.load(str(tmp_path))
    assert len(kept) == 1 and kept[0]["kind"] == "check" and kept[0]["samples_file"].endswith("-check.csv")


# ---- history -----------------------------------------------------------------------------------

def _report(kind, status, B=None, half_range=0.4, bound=0.5, serial="42", residual=None):
    r = {"status": status, "serial_number": serial,
         "verification": {"norm_half_range_pct": half_range, "heading_error_bound_deg": bound}}
    if kind == "calibrate":
        r["solution"] = {"C": np.eye(3).tolist(), "B": B}
    else:
        r["residual_hard_iron"] = residual
    return r


def test_history_keeps_reports_per_serial_and_flags_drift(tmp_path):
    t0 = datetime.datetime(2026, 1, 1, tzinfo=datetime.timezone.utc)
    day = datetime.timedelta(days=1)
    state = str(tmp_path)
    history.save(state, "calibrate", _report("calibrate", "passed", [0.1, 0.0, 0.0]), now=t0)
    history.save(state, "check", _report("check", "healthy", residual=[0.001, 0, 0]), now=t0 + day)
    history.save(state, "check", _report("check", "degraded", half_range=1.6, bound=3.0, residual=[0.008, 0, 0]),
                 now=t0 + 2 * day)
    history.save(state, "calibrate", _report("calibrate", "passed", [0.108, 0.0, 0.0]), now=t0 + 3 * day)
    history.save(state, "check", _report("check", "healthy", serial="7", residual=None), now=t0 + day)
    with open(os.path.join(state, "reports", "42", "20260109T000000.000000Z-check.json"), "w") as f:
        f.write("{damaged")
    rows = history.trend(history.by_serial(history.load(state))["42"])
    assert [r["kind"] for r in rows] == ["calibrate", "check", "check", "calibrate"]
    assert rows[0]["flags"] == [] and rows[1]["flags"] == []
    assert "degraded" in rows[2]["flags"] and any("residual hard iron 8.0 mG" in f for f in rows[2]["flags"])
    assert any("heading bound 3.00 deg" in f for f in rows[2]["flags"])
    assert rows[3]["flags"] == ["hard iron moved 8.0 mG since the previous calibration"]
    assert [r["serial_number"] for r in history.load(state, "7")] == ["7"]

    text = vnhost("history", "--state-dir", state)
    assert text.returncode == 0, text.stderr
    assert "sensor 42: 4 reports, 2 flagged" in text.stdout and "sensor 7: 1 report," in text.stdout
    assert "latest: hard iron moved 8.0 mG" in text.stdout
    data = json.loads(vnhost("history", "--state-dir", state, "--json", "--serial", "42").stdout)
    assert list(data) == ["42"] and data["42"][-1]["hard_iron_mG"] == pytest.approx(108.0)


def test_history_of_nothing_says_so(tmp_path):
    result = vnhost("history", "--state-dir", str(tmp_path / "none"))
    assert result.returncode == 0 and result.stdout == "" and "no reports kept" in result.stderr


def test_calibrate_keeps_its_report_and_samples_and_backups_under_the_state_dir(tmp_path):
    state = str(tmp_path / "state")
    result = vnhost("calibrate", "--port", "vnsim://?speed=max&seed=3", "--yes", "--no-persist",
                    "--state-dir", state, "--timeout", "40")
    assert result.returncode == 0, result.stderr
    kept = history.load(state)
    assert len(kept) == 1 and kept[0]["status"] == "passed"
    assert os.path.exists(os.path.join(os.path.dirname(kept[0]["path"]), kept[0]["samples_file"]))
    assert os.listdir(os.path.join(state, "backups"))
    assert kept[0]["backup"].startswith(os.path.join(state, "backups"))


def test_an_unwritable_state_dir_is_a_warning_not_a_failure(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = vnhost("check", "--port", CALIBRATED, "--seconds", "20", "--state-dir", str(blocker / "sub"))
    assert result.returncode == 0 and "cannot keep the report" in result.stderr


# ---- plots ---------------------------------------------------------------------------------------

def _png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_plot_renders_a_png_of_a_recording_and_of_kept_reports(tmp_path):
    pytest.importorskip("matplotlib")
    from recording import simulate
    from vnhost.solver.data import write_samples
    samples, _ = simulate(40, seed=2)
    recording = str(tmp_path / "rec.csv")
    write_samples(recording, samples)
    out = str(tmp_path / "rec.png")
    result = vnhost("plot", recording, "-o", out)
    assert result.returncode == 0, result.stderr
    width, height = _png_size(out)
    assert width > 800 and height > 600 and os.path.getsize(out) > 20000

    state = str(tmp_path / "state")
    assert vnhost("check", "--port", CALIBRATED, "--seconds", "20", "--state-dir", state).returncode == 0
    report = history.load(state)[0]["path"]
    assert vnhost("plot", report, "-o", str(tmp_path / "check.png")).returncode == 0
    _png_size(str(tmp_path / "check.png"))

    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"status": "passed"}))
    refused = vnhost("plot", str(bare), "-o", str(tmp_path / "x.png"))
    assert refused.returncode == 65 and "keeps no samples" in refused.stderr


def test_plot_without_matplotlib_says_how_to_get_it(tmp_path):
    code = ("import sys\nsys.modules['matplotlib'] = None\nfrom vnhost import cli\n"
            "sys.exit(cli.main(['plot', sys.argv[1], '-o', sys.argv[2]]))\n")
    rec = tmp_path / "r.csv"
    rec.write_text("".join("{} {} {}\n".format(*v) for v in np.random.default_rng(1).normal(size=(50, 3))))
    result = subprocess.run([sys.executable, "-c", code, str(rec), str(tmp_path / "o.png")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 78 and "pip install 'vnhost[plot]'" in result.stderr


# ---- logging and progress ----------------------------------------------------------------------

def test_under_journald_lines_carry_priorities_and_nothing_else(tmp_path):
    read_end, write_end = os.pipe()
    st = os.fstat(write_end)
    env = {"JOURNAL_STREAM": "{}:{}".format(st.st_dev, st.st_ino), "TERM": "xterm"}
    proc = subprocess.Popen([sys.executable, "-m", "vnhost", "check", "--port", CALIBRATED + "&motion=still",
                             "--seconds", "20", "--state-dir", str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=write_end, text=True,
                            env={**{k: v for k, v in os.environ.items() if k != "NO_COLOR"}, **env})
    os.close(write_end)
    with os.fdopen(read_end) as f:
        err = f.read()
    proc.wait(timeout=60)
    assert proc.returncode == 66
    lines = err.strip().splitlines()
    assert lines and all(line[:3] in ("<6>", "<4>", "<3>") for line in lines), err
    assert any(line.startswith("<6>vnhost: checking") for line in lines)
    assert lines[-1].startswith("<3>vnhost: error: not enough motion")
    assert "\033" not in err and "20" + "26-" not in err   # no colour, no timestamps


def test_colour_only_at_a_terminal_and_never_with_no_color(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True
    monkeypatch.delenv("NO_COLOR", raising=False)
    monkeypatch.setenv("TERM", "xterm")
    assert logs.use_colour(Tty()) and not logs.use_colour(io.StringIO())
    monkeypatch.setenv("NO_COLOR", "")
    assert not logs.use_colour(Tty())
    record = logging.LogRecord("vnhost", logging.ERROR, __file__, 1, "bad %s", ("thing",), None)
    assert logs.Formatter(colour=True).format(record) == "vnhost: \033[31merror: \033[0mbad thing"
    assert logs.Formatter().format(record) == "vnhost: error: bad thing"
    assert logs.Formatter(journal=True).format(record) == "<3>vnhost: error: bad thing"


def test_quiet_and_verbose():
    quiet = vnhost("-q", "check", "--port", CALIBRATED, "--seconds", "20", "--state-dir", os.devnull + "/x")
    assert quiet.returncode == 0 and quiet.stderr.count("\n") <= 1   # the warning that it cannot keep it
    assert "checking" not in quiet.stderr
    loud = vnhost("-vv", "info", "--port", "vnsim://?speed=max")
    assert loud.returncode == 0 and "vnhost: -> " in loud.stderr


def test_progress_off_a_terminal_is_a_line_every_few_seconds():
    from vnhost import ui
    stream = io.StringIO()
    handler = logs.setup(stream=stream)
    try:
        progress = ui.Progress(stream)
        for k in range(200):
            progress.show(k * 0.1, "step {}".format(k))     # 20 s of updates, ten a second
        progress.done()
    finally:
        logging.getLogger("vnhost").removeHandler(handler)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 5 and lines[0] == "vnhost: step 0" and lines[1] == "vnhost: step 50"
    assert lines[-1] == "vnhost: step 199"          # the last figures, held back, logged when the line ends


# ---- units, cron, install ----------------------------------------------------------------------

def _bash():
    return shutil.which("bash")


def _install(*args):
    return subprocess.run([_bash(), os.path.join(SCRIPTS, "install.sh")] + list(args), capture_output=True,
                          text=True, timeout=600)


def test_install_into_a_prefix_then_again_then_cron_then_uninstall(tmp_path):
    """One prefix through the install script's whole life (each install is a pip build of the clone,
    so they share one test rather than one build per worker): complete, idempotent, the units
    accepted by systemd-analyze, the cron job instead, and an uninstall that keeps the user's port."""
    if not _bash():
        pytest.skip("no bash")
    prefix = str(tmp_path / "prefix")
    metrics_dir = os.path.join(prefix, "var", "lib", "prometheus", "node-exporter")
    os.makedirs(metrics_dir)                     # as Debian's node_exporter has it
    first = _install("--prefix", prefix, "--port", "/dev/serial/by-id/usb-test", "--python", sys.executable)
    assert first.returncode == 0, first.stdout + first.stderr

    # complete
    units = os.path.join(prefix, "etc", "systemd", "system")
    vnhost_bin = os.path.join(prefix, "opt", "vnhost", "venv", "bin", "vnhost")
    assert sorted(os.listdir(units)) == ["vnhost-calibrate.service", "vnhost-calibrate.timer",
                                         "vnhost-check.service", "vnhost-check.timer"]
    service = open(os.path.join(units, "vnhost-check.service")).read()
    assert "ExecStart={} check".format(vnhost_bin) in service and "Type=oneshot" in service
    assert "SupplementaryGroups=dialout" in service and "TimeoutStartSec=" in service and "@" not in service
    assert "Environment=VNHOST_METRICS_DIR={}\n".format(metrics_dir) in service
    assert "VNHOST_PORT=/dev/serial/by-id/usb-test" in open(os.path.join(prefix, "etc", "default", "vnhost")).read()
    assert "skipped (--prefix): useradd" in first.stdout
    assert subprocess.run([vnhost_bin, "--version"], capture_output=True, timeout=60).returncode == 0

    # the units as systemd reads them
    analyze = shutil.which("systemd-analyze")
    if analyze:
        names = sorted(os.path.join(units, n) for n in os.listdir(units))
        result = subprocess.run([analyze, "verify", "--man=no"] + names, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0 and result.stderr.strip() == "", result.stderr
    else:
        warnings.warn("systemd-analyze is not installed: the rendered units were not verified")

    # idempotent
    again = _install("--prefix", prefix, "--port", "/dev/other")
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("unchanged ") == 4 and "kept " + os.path.join(prefix, "etc", "default", "vnhost") \
        in again.stdout and "virtual environment" in again.stdout and "exists" in again.stdout

    # the cron job instead of the timers
    cron = _install("--prefix", prefix, "--cron")
    assert cron.returncode == 0, cron.stderr
    line = [x for x in open(os.path.join(prefix, "etc", "cron.d", "vnhost")) if x[:1].isdigit()]
    assert len(line) == 1
    fields = line[0].split(None, 6)
    assert fields[5] == "vnhost" and fields[6].startswith("flock -n /run/lock/vnhost-cron.lock ")
    assert "/dev/tty" not in fields[6]            # the lock is its own file, not the device
    assert "\nVNHOST_METRICS_DIR={}\n".format(metrics_dir) in open(os.path.join(prefix, "etc", "cron.d", "vnhost")).read()
    open(os.path.join(metrics_dir, "vnhost-100015800.prom"), "w").close()   # what vnhost would have written

    # uninstall
    removed = _install("--prefix", prefix, "--uninstall")
    assert removed.returncode == 0, removed.stderr
    assert not os.path.exists(os.path.join(prefix, "opt", "vnhost"))
    assert not os.listdir(os.path.join(prefix, "etc", "systemd", "system"))
    assert not os.path.exists(os.path.join(prefix, "etc", "cron.d", "vnhost"))
    assert os.path.exists(os.path.join(prefix, "etc", "default", "vnhost"))   # the user's port is kept
    assert os.listdir(metrics_dir) == []          # no longer updated, vnhost's metrics go; the folder stays


def test_dry_run_prints_and_changes_nothing(tmp_path):
    if not _bash():
        pytest.skip("no bash")
    prefix = str(tmp_path / "p")
    result = subprocess.run([_bash(), os.path.join(SCRIPTS, "install.sh"), "--prefix", prefix, "--dry-run"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "would run: python3 -m venv {}/opt/vnhost/venv".format(prefix) in result.stdout
    assert "would write: {}/etc/systemd/system/vnhost-check.service".format(prefix) in result.stdout
    assert not os.path.exists(prefix)
    system = subprocess.run([_bash(), os.path.join(SCRIPTS, "install.sh"), "--dry-run", "--uninstall"],
                            capture_output=True, text=True, timeout=60)
    assert system.returncode == 0 and ("would run" in system.stdout or "kept" in system.stdout), system.stdout


def test_the_cron_command_runs_and_skips_while_another_run_holds_its_lock(tmp_path):
    if not (shutil.which("flock") and _bash()):
        pytest.skip("no flock(1)")
    template = open(os.path.join(SCRIPTS, "vnhost.cron.in")).read()
    line = [x for x in template.splitlines() if x[:1].isdigit()][0]
    lock = str(tmp_path / "cron.lock")
    env_file = tmp_path / "env"
    env_file.write_text("VNHOST_PORT='{}'\n".format(CALIBRATED))
    wrapper = tmp_path / "vnhost"
    wrapper.write_text("#!/bin/sh\nexec {} -m vnhost \"$@\"\n".format(sys.executable))
    wrapper.chmod(0o755)
    command = (line.split(None, 6)[6].replace("/run/lock/vnhost-cron.lock", lock)
               .replace("@ENV_FILE@", str(env_file)).replace("@VNHOST@", str(wrapper))
               .replace("--seconds 120", "--seconds 20").replace("/var/lib/vnhost", str(tmp_path / "state")))
    env = {k: v for k, v in os.environ.items() if (not k.startswith("VNHOST_") or k == "VNHOST_LOCK_DIR")}
    ran = subprocess.run(["/bin/sh", "-c", command], capture_output=True, text=True, timeout=120, env=env)
    assert ran.returncode == 0, ran.stderr
    assert "healthy" in ran.stdout and history.load(str(tmp_path / "state"))
    with open(lock, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        skipped = subprocess.run(["/bin/sh", "-c", command], capture_output=True, text=True, timeout=60, env=env)
    assert skipped.returncode == 1 and skipped.stdout == ""


def test_a_signal_raised_while_logging_is_not_swallowed():
    from vnhost.errors import Interrupted

    class Stream(io.StringIO):
        def write(self, text):
            raise Interrupted(15, "interrupted by SIGTERM")
    handler = logs.setup(stream=Stream())
    try:
        with pytest.raises(Interrupted):
            logging.getLogger("vnhost").info("a progress line")
    finally:
        logging.getLogger("vnhost").removeHandler(handler)


def test_calibrate_ended_at_once_refuses_to_solve_and_restores(tmp_path):
    from vnhost.device import Device
    from vnhost.procedure.contract import Options
    from vnhost.procedure.runner import calibrate

    class EnterAtOnce:
        collecting = False

        def event(self, machine, phase, what):
            self.collecting = phase == "collect"

        def prompt(self, key, text):
            return "enter"

        def enter_pressed(self):
            return self.collecting
    with Device.open("vnsim://?speed=max&seed=4") as device:
        engine = device.serial.sim
        before = {k: list(engine.regs[k]) for k in (23, 44)}
        report = calibrate(device, Options(interactive=True, confirm=True), str(tmp_path), EnterAtOnce())
        after = {k: list(engine.regs[k]) for k in (23, 44)}
    assert report["status"] == "failed" and report["reason"] == "not_enough_motion"
    assert not report["applied"] and after[23] == before[23]
