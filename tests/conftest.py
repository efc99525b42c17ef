"""Shared fixtures: the simulator in-process and on a real pseudo-terminal."""

import contextlib
import threading

import pytest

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



def _isolate_state():
    """No test touches the user's home: the default state directory (reports, backups, journal) and
    the port PID files point into a temporary folder for the whole session, subprocesses included."""
    import os
    import tempfile
    base = tempfile.mkdtemp(prefix="vnhost-tests-")
    os.environ["XDG_DATA_HOME"] = os.path.join(base, "data")
    os.environ.setdefault("XDG_RUNTIME_DIR", os.path.join(base, "run"))
    os.makedirs(os.environ["XDG_RUNTIME_DIR"], exist_ok=True)


_isolate_state()
