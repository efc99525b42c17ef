"""Raw samples straight from the simulated device, for tests and benchmarks of the host solver.

``simulate(seconds, **options)`` runs a SimulatedVN100 with register 23 at identity and the output
set to register 23 only (so the samples are the raw field, as ``vnhost record`` takes them), the
motion started at once, and returns (Samples, engine): the engine holds the truth.
"""

import numpy as np

from vnhost.protocol import LineSplitter, frame, parse_async, parse_packet
from vnhost.solver.data import Samples
from vnhost.sim.device import SimulatedVN100


def simulate(seconds, rate=40, **options):
    options.setdefault("motion_start", "0")
    engine = SimulatedVN100(options)
    output = 0 if engine.generation == 1 else 1    # no compensation / register 23 only (identity)
    for text in ("WRG,44,0,{},5".format(output), "WRG,6,14", "WRG,7,{}".format(rate)):
        cmd, _, rest = text.partition(",")
        engine.receive(frame(cmd, rest.split(",")), 0.0)
    splitter = LineSplitter()
    t, mag, accel, gyro = [], [], [], []
    now, step = 0.0, 0.5
    while now < seconds:
        now = min(seconds, now + step)
        for line in splitter.feed(engine.output(now)):
            packet = parse_packet(line)
            if packet.cmd != "YMR":
                continue
            message = parse_async(packet)
            t.append(round(len(t) / float(rate), 6))
            mag.append(message.values["mag"])
            accel.append(message.values["accel"])
            gyro.append(message.values["gyro"])
    samples = Samples(np.array(mag), np.array(t), np.array(accel), np.array(gyro), units="G")
    return samples, engine
