"""Helpers for driving the simulated device directly, on its own time."""

from vnhost.protocol import LineSplitter, frame, parse_async, parse_packet
from vnhost.sim.device import SimulatedVN100


class Bench:
    """A SimulatedVN100 with a hand on its port: send commands, collect parsed output by time."""

    def __init__(self, **options):
        self.sim = SimulatedVN100(options)
        self.splitter = LineSplitter()
        self.now = 0.0
        self.bad = 0

    def send(self, text, at=None):
        if at is not None:
            self.now = at
        cmd, _, rest = text.partition(",")
        self.sim.receive(frame(cmd, rest.split(",") if rest else []), self.now)

    def run(self, until, step=0.05):
        """Advance to ``until`` in steps; return the packets that came out, as (time, packet)."""
        out = []
        while self.now < until:
            self.now = until if until - self.now <= step * 1.0001 else self.now + step
            for line in self.splitter.feed(self.sim.output(self.now)):
                try:
                    out.append((self.now, parse_packet(line)))
                except Exception:
                    self.bad += 1
        return out

    def calibrate_onboard(self, rate=5, output=3):
        """AN012 on the device itself: reset (motion starts), run."""
        self.send("WRG,44,2,{},{}".format(output, rate))
        self.send("WRG,44,1,{},{}".format(output, rate))


def messages(packets, header=None):
    return [parse_async(p) for _, p in packets if p.cmd not in ("RRG", "WRG", "ERR", "WNV", "RST", "ASY")
            and (header is None or p.cmd == header)]


def replies(packets):
    return [p for _, p in packets if p.cmd in ("RRG", "WRG", "ERR", "WNV", "RST", "RFS", "ASY", "KMD")]
