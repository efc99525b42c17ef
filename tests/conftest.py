"""Shared fixtures: the simulator in-process and on a real pseudo-terminal; the suite kept out of the
user's home.

Isolation: before anything of vnhost is imported, HOME, the XDG base directories and VNHOST_STATE_DIR
point into a temporary folder of this process (each pytest-xdist worker imports this file and gets its
own), which subprocesses inherit and which goes when the session ends; every test then gets a fresh
home of its own (``isolated_home``), with its temporary folders in it. At the end of the session the real ``~/.local/share/vnhost`` is
compared with what it was at the start, and the run fails loudly if the suite touched it.
"""

import contextlib
import os
import pwd
import shutil
import tempfile
import threading

import pytest

# the user's real data homes, remembered across xdist workers (they inherit the controller's temporary HOME)
_REAL_DATA = os.environ.setdefault("_VNHOST_TESTS_REAL_DATA", os.pathsep.join(sorted({
    os.path.join(os.path.expanduser("~"), ".local", "share"),
    os.path.join(pwd.getpwuid(os.getuid()).pw_dir, ".local", "share"),
    os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")})))
WATCHED = [os.path.join(data, "vnhost") for data in _REAL_DATA.split(os.pathsep)]   # the suite leaves these alone


def _homes(base):
    """The environment that puts every default location of vnhost (and of anything else) under ``base``."""
    data = os.path.join(base, ".local", "share")
    return {"HOME": base, "XDG_DATA_HOME": data, "XDG_STATE_HOME": os.path.join(base, ".local", "state"),
            "XDG_CONFIG_HOME": os.path.join(base, ".config"), "VNHOST_STATE_DIR": os.path.join(data, "vnhost"),
            "VNHOST_LOCK_DIR": os.path.join(base, "lock")}   # UUCP lock files: never the real /run/lock


def home_snapshot():
    """What the WATCHED folders hold: every entry's path, size (or "dir") and modification time."""
    seen = {}
    for top in WATCHED:
        if not os.path.lexists(top):
            seen[top] = None
            continue
        for folder, dirs, files in os.walk(top):
            for name in [""] + files:
                path = os.path.join(folder, name) if name else folder
                try:
                    st = os.lstat(path)
                except OSError:
                    continue
                seen[path] = (st.st_size if name else "dir", st.st_mtime_ns)
    return seen


# One BLAS thread per process: the workers of pytest-xdist (and the CLI run as subprocesses) already keep
# every core busy, and OpenBLAS's threads on matrices this small spend more CPU than they save. Set
# before numpy is imported anywhere in this process; subprocesses inherit it.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

_AT_START = home_snapshot()
_SESSION_HOME = tempfile.mkdtemp(prefix="vnhost-tests-")
os.environ.update(_homes(_SESSION_HOME))
os.environ.pop("VNHOST_METRICS_DIR", None)   # the user's node_exporter folder: no test run writes there
os.environ.setdefault("XDG_RUNTIME_DIR", os.path.join(_SESSION_HOME, "run"))   # the port PID files
os.makedirs(os.environ["XDG_RUNTIME_DIR"], exist_ok=True)
os.makedirs(os.environ["VNHOST_LOCK_DIR"], exist_ok=True)

from vnhost.device import Device
from vnhost.sim.clock import RealClock
from vnhost.sim.device import SimulatedVN100
from vnhost.sim.pty import PtyServer


@contextlib.contextmanager
def pty_simulator(**options):
    """A PtyServer in a thread, real time; yields (path, engine)."""
    engine = SimulatedVN100(options)
    server = PtyServer(engine, RealClock(options.get("speed", 1.0)))
    stop = threading.Event()
    thread = threading.Thread(target=server.serve, args=(stop.is_set,), daemon=True)
    thread.start()
    try:
        yield server.path, engine
    finally:
        stop.set()
        thread.join(timeout=5)
        server.close()


def _url(options):
    query = "&".join("{}={}".format(k, v) for k, v in sorted(options.items()))
    return "vnsim://?" + query


@pytest.fixture(params=["inproc", "pty"])
def backend(request):
    """Opens a connected Device on the simulator, in-process (virtual time) or over a pty."""
    opened = []
    stack = contextlib.ExitStack()

    def open_device(**options):
        if request.param == "inproc":
            options.setdefault("speed", "max")
            device = Device.open(_url(options))
            engine = device.serial.sim
        else:
            path, engine = stack.enter_context(pty_simulator(**options))
            device = Device.open(path)
        opened.append(device)
        return device, engine

    open_device.kind = request.param
    yield open_device
    for device in opened:
        device.close()
    stack.close()


@pytest.fixture(autouse=True)
def isolated_home(tmp_path_factory, monkeypatch):
    """A home of this test's own (HOME, XDG_*, VNHOST_STATE_DIR), inherited by its subprocesses, and no
    COLUMNS (the tests of the width set their own); the
    temporary folders it makes with ``tempfile`` (TMPDIR for its subprocesses) go in there too, where
    pytest cleans them up with the rest of its temporary paths."""
    home = tmp_path_factory.mktemp("home")
    for name, value in _homes(str(home)).items():
        monkeypatch.setenv(name, value)
    scratch = home / "tmp"
    scratch.mkdir()
    (home / "lock").mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.delenv("COLUMNS", raising=False)   # a shell's width would wrap what tests read (vnhost.width)
    return home


def _changes(before, after):
    return ["{}: {} -> {}".format(path, before.get(path, "absent"), after.get(path, "absent"))
            for path in sorted(set(before) | set(after)) if before.get(path) != after.get(path)]


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_make_scheduler(config, log):
    """With ``-n``, xdist's work stealing instead of its default ``load``: a worker that runs out of
    tests takes pending ones from the others, so a few long tests queued late (the install script's
    pip builds, the real-time pty runs) do not leave the other workers idle at the end. Where this
    xdist has no work stealing (before 3.2), or another ``--dist`` was asked for, xdist decides."""
    if config.getvalue("dist") != "load":
        return None
    try:
        from xdist.scheduler import WorkStealingScheduling
    except ImportError:
        return None
    return WorkStealingScheduling(config, log)


def pytest_sessionfinish(session, exitstatus):
    changed = _changes(_AT_START, home_snapshot())
    if changed:
        lines = ["the test suite changed the user's state directory (or another process on this machine did "
                 "while it ran):"] + changed[:20]
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_sep("!", "HOME TOUCHED", red=True, bold=True)
            for line in lines:
                reporter.write_line(line, red=True)
        else:
            print("\n".join(lines))
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_unconfigure(config):
    shutil.rmtree(_SESSION_HOME, ignore_errors=True)


@pytest.fixture
def real_state():
    """``(WATCHED, snapshot)``: the user's real state directories and a function listing what they hold."""
    return WATCHED, home_snapshot
