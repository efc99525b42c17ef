"""vnhost: hard- and soft-iron calibration of a VectorNav VN-100 magnetometer from a small host.

Layers, each with one job: ``protocol`` (framing, checksums, parsing; pure), ``registers`` (typed
register values), ``device`` (the serial port; the only importer of pyserial), ``sim`` (a simulated
VN-100, reachable as the pyserial URL ``vnsim://``), ``cli`` (the ``vnhost`` command).
"""

__version__ = "0.1.0"
