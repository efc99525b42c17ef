"""A simulated VN-100 that plugs in where the serial port does.

``device.SimulatedVN100`` is the device (registers, commands, asynchronous output), driven by time;
``world`` holds the field it measures; ``clock`` the time it runs on; ``options`` the settings shared
by the ``vnsim://`` URL and ``vnhost sim``; ``pty`` serves it on a pseudo-terminal.
"""
