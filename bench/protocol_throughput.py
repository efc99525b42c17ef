"""Benchmark 3: VNYMR lines framed, checksum-checked and parsed to numbers per second, on one core.

Against a reference parser pinned here (the obvious Python: rpartition, a byte-wise XOR with
functools.reduce, float() of every field) on the same bytes, and against the line rate of a
921,600-baud link. Target: at least 2.5 times the reference, the absolute rate beside it.

    python bench/protocol_throughput.py [--quick]
"""

import functools
import operator

import common
from vnhost.protocol import LineSplitter, frame, parse_async, parse_packet

LINK_BAUD = 921600
TARGET_RATIO = 2.5


def stream(n=20000):
    """``n`` VNYMR lines as a VN-100 prints them (from the simulator), one bytes object."""
    from recording import simulate
    samples, _ = simulate(n / 40.0 + 1, seed=3)
    lines = []
    for k in range(n):
        m, a, g = samples.mag[k], samples.accel[k], samples.gyro[k]
        fields = ["%+09.3f" % v for v in (12.5 + k % 300, -3.25, 1.5)] + ["%+08.4f" % v for v in m] + \
                 ["%+07.3f" % v for v in a] + ["%+08.6f" % v for v in g]
        lines.append(frame("YMR", fields))
    return b"".join(lines)


def reference(data):
    """The pinned reference: frame on line ends, check, parse; returns the number of lines parsed."""
    count = 0
    for line in data.split(b"\r\n"):
        if not line:
            continue
        body, _, cs = line[1:].rpartition(b"*")
        if functools.reduce(operator.xor, body) != int(cs, 16):
            continue
        [float(x) for x in body.split(b",")[1:]]
        count += 1
    return count


def vnhost_parse(data, chunk=4096):
    """vnhost's path: LineSplitter on chunks as a port delivers them, parse_packet, parse_async."""
    splitter = LineSplitter()
    count = 0
    for i in range(0, len(data), chunk):
        for line in splitter.feed(data[i:i + chunk]):
            parse_async(parse_packet(line))
            count += 1
    return count


def run(quick=False):
    data = stream(5000 if quick else 20000)
    lines = data.count(b"\r\n")
    assert reference(data) == lines == vnhost_parse(data)
    repeat = 3 if quick else 7
    t_ref = common.best_of(lambda: reference(data), repeat)
    t_ours = common.best_of(lambda: vnhost_parse(data), repeat)
    ours, ref = lines / t_ours, lines / t_ref
    link = LINK_BAUD / 10.0 / (len(data) / lines)     # 8N1: ten bits a byte
    return [
        common.Row(3, "VNYMR parse, one core", "{:,.0f} lines/s".format(ours),
                   "reference parser {:,.0f} lines/s".format(ref), ours / ref,
                   ">= {} x the reference".format(TARGET_RATIO), ours / ref >= TARGET_RATIO),
        common.Row(3, "against the link", "{:,.0f} lines/s".format(ours),
                   "921,600-baud link {:,.0f} lines/s".format(link), ours / link, "(context)", None),
    ]


if __name__ == "__main__":
    common.main(run)
