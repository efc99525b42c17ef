"""A simulated VN-100 that plugs in where the serial port does.

``device.SimulatedVN100`` is the device, driven by time: its state and queues, with ``commands``
(parsing a command line and the handlers), ``wire`` (checksums, framing, number and async formats),
``faults`` (the fault options), ``pipeline`` (world -> raw -> register 23 -> register 47: the measured
outputs, also used by ``truth``), ``binary_output`` (registers 75-77), ``estimator`` (the on-board
hard/soft-iron estimator) and ``tables`` (its own register tables, written from the manual, not
imported from the client). ``world`` holds the field it measures, ``motion`` how it moves, ``truth``
what remains of the error, ``clock`` the time it runs on, ``options`` the settings shared by the
``vnsim://`` URL and ``vnhost sim``, ``profiles`` the firmware generations; ``pty`` serves it on a
pseudo-terminal. (The harnesses that play a host taking raw samples and run whole calibrations over
its variants are the tests' and benchmarks': ``tests/recording.py``, ``tests/montecarlo.py``.)
"""
