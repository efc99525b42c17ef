"""Clocks for the simulator: real time at some speed, or virtual time that jumps when waited on.

Everything in the simulator and the client's deadlines is measured in simulated seconds from
``now()``; ``sleep(dt)`` waits ``dt`` simulated seconds (``dt / speed`` of wall time, or none at all
for the virtual clock, which simply advances). One clock shared by the simulator and the client makes
a run reproducible byte for byte.
"""

import time


class RealClock:
    """Wall time scaled by ``speed`` (1 = real time), starting at 0."""

    virtual = False

    def __init__(self, speed=1.0):
        if not speed > 0:
            raise ValueError("speed must be positive")
        self.speed = float(speed)
        self._start = time.monotonic()

    def now(self):
        return (time.monotonic() - self._start) * self.speed

    def sleep(self, seconds):
        if seconds > 0:
            time.sleep(seconds / self.speed)


class VirtualClock:
    """Simulated time that advances only when somebody sleeps: runs as fast as the CPU allows."""

    virtual = True
    speed = float("inf")

    def __init__(self, start=0.0):
        self._now = float(start)

    def now(self):
        return self._now

    def sleep(self, seconds):
        if seconds > 0:
            self._now += seconds


def make_clock(speed):
    """``speed`` a positive number, or ``"max"`` / ``inf`` for the virtual clock."""
    if speed in ("max", "virtual") or speed == float("inf"):
        return VirtualClock()
    return RealClock(float(speed))
