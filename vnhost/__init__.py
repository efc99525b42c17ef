"""vnhost: hard- and soft-iron calibration of a VectorNav VN-100 magnetometer from a small host.

The map, from the wire up. Each layer uses only the ones above it; nothing above ``port`` does I/O.

The device's contract (pure)
    protocol            ASCII framing, checksums, parsing and formatting; which async types carry what
    binary              binary output packets (registers 75-77)
    registers/          typed register values: ``base`` (value type, codec), ``table`` (the registers),
                        ``hsi`` (register 44's numbers per firmware); ``DeviceInfo``
    matcher             which reply answers which request; the inbox of packets and async messages
    errors              the exception family, one root (``VnhostError``)
The port and the client
    port                the transport: a port by path or URL, its serial, lock, PID file and clock (the
                        only pyserial importer)
    device              the client: ``Device``, register reads and writes, commands, async messages
    urlhandler/         ``vnsim://`` for pyserial: the simulator as a ``serial.SerialBase``
The solver (numpy, pure)
    geometry            rotations, Euler angles, quaternions, the attitude grid
    solver/             ``ellipsoid`` (the geometric fit), ``fit`` (the solution and its trust),
                        ``vertical`` and ``stillness`` (gravity's direction, still moments, the gyro
                        check), ``align`` (the rotation about gravity), ``coverage``, ``metrics``,
                        ``data`` (sample files), ``formats`` (other tools' conventions),
                        ``envelope`` and ``envelope_model`` (a vehicle's fit, valid over its envelope)
    reference           the local field (strength, dip): given, or from WMM2025
The procedure (AN012 as a pure stepped machine, and what drives it)
    procedure/          ``contract`` (actions, Options, Failure), ``limits``, ``transaction`` (backup,
                        write, rollback), ``machine`` with ``phases``, ``collection`` and ``closing``,
                        ``streams``, ``frames``, ``validation`` (the one verdict), ``choice``,
                        ``report``, ``apply``, ``backup``, ``journal``, ``runner`` (the I/O loop),
                        ``recovery`` (restore of a backup, the journal's unfinished runs),
                        ``vehicle`` (a vehicle's motion recognised, its completion rule)
    check               the health check of the calibration in place
    record              raw samples recorded, registers left as they were
    history             kept reports and their trend
The front ends
    cli/                the ``vnhost`` command: one module per command family, loaded lazily;
                        ``text`` holds every text for a person, ``options`` the shared options,
                        ``reference`` the local-field options
    ui                  progress lines, prompts and live coverage for a person at a terminal
    logs                diagnostics on stderr
    width               prose wrapped to the terminal's width (stdout, stderr, prompts, errors)
    plot                pictures of any recording and its fit (the ``plot`` extra)
The simulator
    sim/                ``device`` (``SimulatedVN100``) with ``commands``, ``wire``, ``tables``,
                        ``pipeline``, ``faults``, ``binary_output``; ``world``, ``motion``,
                        ``vehicles``, ``estimator``, ``truth``, ``envelope_truth``; ``clock``,
                        ``pty``, ``serve``, ``options``, ``profiles``
(Harnesses of the tests and benchmarks, not shipped, sit beside the tests: ``tests/montecarlo.py``,
whole calibrations over variants, and ``tests/recording.py``, raw samples from the simulator.)
"""

__version__ = "0.1.0"
