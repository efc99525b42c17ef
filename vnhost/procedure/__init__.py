"""The calibration procedure: ``machine`` (pure, stepped), ``runner`` (drives a device), ``backup``.

A host controller steps ``machine.Calibration`` from its own loop; everybody else calls
``runner.calibrate(device, Options(...))``.
"""
