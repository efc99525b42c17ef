"""Magnetometer sample files: vnhost's own, Magneto's plain ``x y z``, and files with header lines.

vnhost writes ``#`` comment lines (``# key: value``: firmware, serial number, units, what was done
about the device's compensation), then a header row ``t,mx,my,mz[,ax,ay,az[,gx,gy,gz]]`` and one
row per sample, in Gauss, m/s^2 and rad/s. The reader takes that, or any comma- or
whitespace-separated file of 3 (x y z), 4 (t x y z), 6 (x y z ax ay az) or 7 columns, in any units,
skipping header lines; rows that are not all numbers, or not all finite, are skipped and counted.

``read_recording`` is what ``fit``, ``verify`` and ``plot`` read: a sample file, or a report kept by
``vnhost calibrate`` or ``vnhost check`` (JSON naming the ``samples_file`` kept beside it). Any other
file, a report without samples included, is refused (RejectedError, exit 65) saying what it is.
"""

import json
import math
import os
import re
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..errors import RejectedError
from ..files import atomic_write, misfiled

_SPLIT = re.compile(r"[,;\s]+")
_NAMES = {"t": "t", "time": "t", "mx": "mx", "my": "my", "mz": "mz", "x": "mx", "y": "my", "z": "mz",
          "ax": "ax", "ay": "ay", "az": "az", "gx": "gx", "gy": "gy", "gz": "gz"}


@dataclass
class Samples:
    mag: np.ndarray                       # N x 3
    t: Optional[np.ndarray] = None        # N seconds
    accel: Optional[np.ndarray] = None    # N x 3, m/s^2
    gyro: Optional[np.ndarray] = None     # N x 3, rad/s
    units: str = "unknown"
    meta: dict = field(default_factory=dict)
    skipped: int = 0

    def __len__(self):
        return len(self.mag)

    def subset(self, keep):
        """The samples where the boolean mask ``keep`` is true."""
        pick = (lambda a: None if a is None else a[keep])
        return Samples(self.mag[keep], pick(self.t), pick(self.accel), pick(self.gyro), self.units,
                       dict(self.meta), self.skipped)


def _numbers(parts):
    try:
        return [float(p) for p in parts]
    except ValueError:
        return None


def read_samples(path):
    """Read a sample file. RejectedError when nothing in it is usable."""
    try:
        with open(path, "r", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise RejectedError("cannot read {}: {}".format(path, exc)) from None
    return parse_samples(lines, source=path)


def _json(path):
    """The JSON a file holds, or None when it does not start like JSON (a sample file)."""
    try:
        with open(path, "r", errors="replace") as f:
            text = f.read()
    except OSError as exc:
        raise RejectedError("cannot read {}: {}".format(path, exc)) from None
    if not text.lstrip().startswith(("{", "[")):
        return None
    try:
        return json.loads(text)
    except ValueError as exc:
        raise RejectedError("{} is not JSON ({}), nor a sample file".format(path, exc)) from None


def read_recording(path):
    """(samples, report): a sample file's (report None), or a kept report's samples and the report.

    RejectedError (65) for any other file, saying what it is; a report's samples are raw for a
    calibration and the device's compensated output for a check (``files.report_kind``)."""
    data = _json(path)
    if data is None:
        return read_samples(path), None
    if not (isinstance(data, dict) and "status" in data and data.get("samples_file")):
        raise RejectedError(misfiled(path, data, "recording"))
    samples_path = os.path.join(os.path.dirname(os.path.abspath(path)), os.path.basename(data["samples_file"]))
    if not os.path.exists(samples_path):
        raise RejectedError("{}: its samples, {}, are not beside it (a report's samples are kept in its "
                            "folder)".format(path, data["samples_file"]))
    return read_samples(samples_path), data


def parse_samples(lines, source="input"):
    meta, columns, rows, skipped, width = {}, None, [], 0, None
    for line in lines:
        text = line.strip()
        if not text:
            continue
        if text.startswith("#"):
            key, sep, value = text[1:].partition(":")
            if sep:
                meta[key.strip().lower()] = value.strip()
            continue
        parts = [p for p in _SPLIT.split(text) if p]
        values = _numbers(parts)
        if values is None:
            names = [_NAMES.get(p.lower()) for p in parts]
            if rows == [] and columns is None and all(names) and "mx" in names:
                columns = names
            elif rows:
                skipped += 1
            continue
        if width is None:
            width = len(values)
        if len(values) != width or not all(math.isfinite(v) for v in values):
            skipped += 1
            continue
        rows.append(values)
    if not rows:
        raise RejectedError("{}: no rows of numbers found".format(source))
    data = np.array(rows, dtype=float)
    if columns is None or len(columns) != width:
        columns = {3: ["mx", "my", "mz"], 4: ["t", "mx", "my", "mz"], 6: ["mx", "my", "mz", "ax", "ay", "az"],
                   7: ["t", "mx", "my", "mz", "ax", "ay", "az"],
                   10: ["t", "mx", "my", "mz", "ax", "ay", "az", "gx", "gy", "gz"]}.get(width)
        if columns is None:
            raise RejectedError("{}: rows of {} numbers; expected 3 (x y z), 4 (t x y z), 6 or 7 "
                                "(with ax ay az)".format(source, width))
    index = {name: i for i, name in enumerate(columns)}

    def group(names):
        if all(n in index for n in names):
            return data[:, [index[n] for n in names]]
        return None
    if group(["mx", "my", "mz"]) is None:
        raise RejectedError("{}: a header names columns {} but not all of mx my mz (or x y z)".format(
            source, " ".join(columns)))
    t = data[:, index["t"]] if "t" in index else None
    units = meta.get("units", "unknown")
    return Samples(group(["mx", "my", "mz"]), t, group(["ax", "ay", "az"]), group(["gx", "gy", "gz"]),
                   units, meta, skipped)


def write_samples(path, samples, header=None):
    """Write vnhost's own format (see the module docstring); ``header`` adds ``# key: value`` lines."""
    columns = ["t", "mx", "my", "mz"]
    blocks = [samples.t if samples.t is not None else np.arange(len(samples), dtype=float), samples.mag]
    if samples.accel is not None:
        columns += ["ax", "ay", "az"]
        blocks.append(samples.accel)
        if samples.gyro is not None:
            columns += ["gx", "gy", "gz"]
            blocks.append(samples.gyro)
    table = np.column_stack([b if b.ndim == 2 else b[:, None] for b in blocks])
    lines = ["# vnhost samples\n", "# units: {}\n".format(samples.units)]
    lines += ["# {}: {}\n".format(key, value) for key, value in (header or {}).items()]
    lines.append(",".join(columns) + "\n")
    lines += [",".join(("%.4f" if i == 0 else "%.7g") % v for i, v in enumerate(row)) + "\n" for row in table]
    atomic_write(path, "".join(lines))   # whole and synced, never half a recording




def regular_times(received, rate=None):
    """Sample times from receive times, for a stream at a steady ``rate`` (Hz; estimated if None).

    Lines arrive in bursts (read in one chunk, or held up behind a reply), so their receive times
    bunch together; the device sent them 1/rate apart. A line can arrive late, never early, so going
    backwards from the last line each one was sent at the latest one period before the next, and
    no later than it was received (which also restarts the count after lost lines or a pause)."""
    t = np.asarray(received, dtype=float)
    if len(t) < 2:
        return t.copy()
    if not rate:
        span = float(t[-1] - t[0])
        rate = (len(t) - 1) / span if span > 0 else 40.0
    period = 1.0 / rate
    out = np.empty_like(t)
    out[-1] = t[-1]
    for i in range(len(t) - 2, -1, -1):
        out[i] = min(t[i], out[i + 1] - period)
    return out
