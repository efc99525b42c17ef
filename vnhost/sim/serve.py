"""A simulated VN-100 served on a new pseudo-terminal until told to stop: what ``vnhost sim`` runs.

Here rather than in the CLI because it is the simulator's business (which clock, which engine,
what its truth file holds) and any program may want a simulator on a real tty; the CLI keeps only
its options (built from ``options.OPTIONS``), the signals and the exit code. No click here.
"""

import logging

from ..errors import ConfigError
from ..files import atomic_json
from .clock import make_clock
from .device import SimulatedVN100
from .options import from_mapping
from .pty import PtyServer

log = logging.getLogger("vnhost")


def serve(options, ready, stopped, truth_out=None, on_engine=None):
    """Serve the simulator ``options`` choose (name -> value as typed; unset ones take their default).

    ``ready(path)`` is called once the pseudo-terminal exists, before anything is served;
    ``stopped()`` is polled, True ends the serving. On the way out, however it ends, the true
    parameters and remaining error are written to ``truth_out`` (JSON) when one is given.
    ``on_engine(engine)`` is called with the simulated device before serving (the CLI's controls)."""
    chosen = from_mapping(options)
    if chosen["speed"] == "max":
        raise ConfigError("speed=max (virtual time) works in-process only (vnsim://?speed=max); "
                          "a pseudo-terminal runs in real time, at any positive speed")
    clock = make_clock(chosen["speed"])
    engine = SimulatedVN100(chosen)
    server = PtyServer(engine, clock)
    if on_engine is not None:
        on_engine(engine)
    try:
        ready(server.path)
        log.info("simulated VN-100 (%s) on %s", chosen["profile"], server.path)
        server.serve(stopped)
    finally:
        server.close()
        if truth_out:
            atomic_json(truth_out, engine.truth_report())
