"""The simulated VN-100's faults: what the fault options (``options.py``) make the device do wrong.

Two kinds. Scheduled faults happen once, at a simulated time: ``noise_at`` (a burst of line noise),
``reset_at`` (the unit reboots by itself), ``silent_at`` (it stops talking), ``close_at`` (the port
goes away) and ``replug_at`` (the port goes away and comes back after ``replug_seconds``). Random
faults hit lines as they pass: ``corrupt_rate`` (a flipped bit in a line sent), ``drop_rate`` (a
reply lost), ``err_rate`` (a good command answered with a checksum error), ``jitter_ms`` and
``burst_ms`` (samples measured off their tick, sent in USB lumps), ``clock_error`` (the output
rate off), ``baud_mismatch`` (garbage until the host sets the device's rate). Every random draw
comes from the faults' own generator, so a fault option changes nothing else the device does.
"""

import math

import numpy as np

SCHEDULED = ("noise_at", "reset_at", "silent_at", "close_at", "replug_at")
NOISE_BURST = 96                   # bytes of line noise a noise_at fault sends


def schedule(options):
    """The scheduled faults the options ask for, as a time-ordered list of (time, name)."""
    return sorted((options[name], name) for name in SCHEDULED if options[name] is not None)


class Faults:
    """The random faults of ``options``, drawn from ``rng``."""

    def __init__(self, options, rng):
        self.options = options
        self.rng = rng

    def fire(self, device, t, name):
        """The scheduled fault ``name`` happens to ``device`` (a SimulatedVN100) at time t."""
        if name == "noise_at":
            noise = bytes(self.rng.integers(0, 256, NOISE_BURST, dtype=np.uint8))
            device._samples.append((t, noise.replace(b"\n", b"$")))
        elif name == "reset_at":
            device._reboot(t)
        elif name == "silent_at":
            device._silent = True
        elif name == "close_at":
            device.closed = True
        elif name == "replug_at":
            device.closed = True
            device._replug_until = t + self.options["replug_seconds"]

    def rate(self, hz):
        """The output rate the device keeps for a register 7 of ``hz``."""
        return hz * (1.0 + self.options["clock_error"])

    def sample_times(self, t):
        """(measured, sent) for the sample due at t: measured off by the jitter, sent at the next
        USB lump."""
        jitter, burst = self.options["jitter_ms"] / 1000.0, self.options["burst_ms"] / 1000.0
        measured = t + (float(self.rng.normal(0.0, jitter)) if jitter else 0.0)
        sent = math.ceil(t / burst - 1e-9) * burst if burst else t
        return measured, sent

    def reply_delay(self):
        return self.options["delay_ms"] / 1000.0

    def drops_reply(self):
        rate = self.options["drop_rate"]
        return bool(rate) and self.rng.random() < rate

    def fails_checksum(self):
        rate = self.options["err_rate"]
        return bool(rate) and self.rng.random() < rate

    def corrupt(self, line):
        """The line as sent: with ``corrupt_rate``, one bit flipped somewhere inside it."""
        rate = self.options["corrupt_rate"]
        if rate and len(line) > 4 and self.rng.random() < rate:
            i = int(self.rng.integers(1, len(line) - 4))
            line = line[:i] + bytes([line[i] ^ 0x04]) + line[i + 1:]
        return line

    def baud_mismatched(self, host_baud, device_baud):
        """Whether the host's port and the device disagree on the rate (only with ``baud_mismatch``)."""
        return (self.options["baud_mismatch"] is not None and host_baud is not None
                and host_baud != device_baud)

    def garble(self, data):
        """What the host reads of ``data`` sent at the wrong baud rate."""
        return bytes(self.rng.integers(0, 256, len(data), dtype=np.uint8))
