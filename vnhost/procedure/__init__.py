"""The calibration procedure: a pure stepped machine, and the runner that drives it on a device.

- ``contract``: the actions a machine answers with, ``Options`` (validated when made), ``Failure``;
- ``limits``: every acceptance limit and timing, with its physical meaning;
- ``transaction``: backup -> write -> rollback, the base of every state-changing run; ``transitions``:
  the table of which phase may follow which, for each of them;
- ``machine``: ``Calibration`` (state, a reboot of the device ridden out), its phases in ``phases``
  (identify to stop) and ``closing`` (solve to persist), judged by ``judging``'s rules (AN012's
  sphere, or a vehicle's envelope); ``apply``: ``vnhost apply``'s transaction;
- pure rules: ``collection`` (when the data say enough, the coverage), ``validation`` (plausible
  solutions; the one pass rule that calibrate and ``vnhost check`` share), ``frames`` (raw field <->
  after register 23, the fold, register 23 from (C, B)), ``choice`` (which solution to write),
  ``streams`` (the output listened to), ``report`` (the report's JSON);
- I/O: ``runner`` (drives a transaction on a ``Device``), ``backup`` (files, restore plans),
  ``journal`` (intent records from which a later process recovers the device), ``recovery`` (``vnhost
  restore`` of a backup, and the device recovered from the journal's unfinished runs: both ``writeback``
  transactions).

A host controller steps ``machine.Calibration`` from its own loop; everybody else calls
``runner.calibrate(device, Options(...))``.
"""
