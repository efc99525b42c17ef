"""The calibration machine's last phases: solve, apply, verify, persist.

A mixin of ``machine.Calibration`` (whose ``__init__`` holds all the state). Solve takes the
collected samples back to the raw field (``frames``), refuses what the data cannot support, and
lets ``choice`` pick among the validated candidates (what a sphere's and a vehicle's solve and
verification do differently is the run's ``rules``, ``judging``); apply writes register 23 (``frames``) and
HSIOutput; verify judges fresh data with ``validation``'s one pass rule; persist asks for stillness,
checks that registers 23 and 44 still hold what was verified, and sends WNV.
"""

import numpy as np

from ..errors import NoDeviceError, NotEnoughDataError, ProtocolError
from ..registers import HsiMode, HsiOutput, MagCalControl, MagCompensation
from ..solver.coverage import MIN_SWEEP_DEG, coverage, sweep_deg
from ..solver.fit import planar_offsets
from ..solver.holdout import BLOCK_SECONDS, BLOCK_TURN_DEG, MIN_JUDGED, held_out, judged
from .backup import same
from .choice import choose
from .contract import PROGRESS, Failure, Listen, Persist, Prompt, Read, Write
from .frames import register23, to_raw
from .limits import MIN_SOLVE_SAMPLES, MIN_VERIFY_GRID_PCT, MIN_VERIFY_SAMPLES, STILL_RATE, STILL_WAIT_SECONDS, VERIFY_SECONDS
from .streams import stream_restores
from .validation import failed_words, verification

#: Share of the progress bar verification may fill (from PROGRESS["verify"]), as its seconds pass.
VERIFY_PROGRESS_SPAN = 19


class Closing:
    """Solve to persist (see the module docstring)."""

    # ---- solve: validate and choose -----------------------------------------------------------

    def _frame_raw(self, C, B):
        """A solution for the field after register 23, as one for the raw field (composed)."""
        return to_raw(self.saved[MagCompensation], C, B)

    def _solve(self, now, reg47):
        self._enter("solve", now)
        data = self.collection_data = self._arrays()
        raw_data = self.collected = self._raw_samples(data)
        turned = sweep_deg(data.mag)
        if len(raw_data) < MIN_SOLVE_SAMPLES or turned < MIN_SWEEP_DEG:
            raise Failure("not_enough_motion", "not enough motion to calibrate: {} samples, the field turned {:.0f} "
                          "deg in the device's frame (at least {} samples and {:.0f} deg); nothing was applied".format(
                              len(raw_data), turned, MIN_SOLVE_SAMPLES, MIN_SWEEP_DEG), NotEnoughDataError)
        if reg47 is not None:
            self.onboard_raw = self._frame_raw(np.array(reg47.C), np.array(reg47.B))
        return self.rules.solve(self, now, raw_data)

    def _choose(self, rules, notes):
        """The candidate ``--source`` allows with the smallest prediction becomes the solution to
        write (``choice.choose``), or a Failure: none is allowed (``rules.none_allowed`` says why,
        ``notes``: the solve's), or its prediction is over ``--max-predicted`` (``rules.uncertain``)."""
        best, reason = choose(self.candidates, self.options.source)
        if best is None:
            self.source, self.source_reason = None, reason
            raise Failure("onboard_invalid" if self.options.source == "onboard" else "host_invalid",
                          rules.none_allowed(self, reason, notes))
        self.solution, self.source, self.source_reason = (best.C, best.B), best.source, reason
        self.rotation_cov, self.predicted = best.rotation_cov, best.predicted
        self.predictions = {c.source: c.predicted for c in self.candidates}
        if best.predicted > self.options.max_predicted:
            raise Failure("heading_uncertain", rules.uncertain(self, best), NotEnoughDataError)

    def _verification(self, data, C=None, B=None):
        data, gyro_consistent, bound, accelerometer, planar = self.rules.vertical(self, data)
        return verification(data, C, B, self.options, rotation_cov=self.rotation_cov, gyro_consistent=gyro_consistent,
                            planar=planar, bound=bound, accelerometer=accelerometer)

    def _dry_run_done(self, now, raw_data):
        """A dry run's verdict: its own verification (the solution on the data it collected) must pass."""
        self.verification = v = self._verification(raw_data, *self.solution)
        v["collection_data"] = True    # judged on the data collected, not on fresh data
        if not v["passed"]:
            why = ""
            if self.saved[MagCalControl].output(self.generation) is HsiOutput.ONBOARD:
                why = ("; the output carried the on-board solution as it kept changing (HSIOutput use on-board), "
                       "so the raw field could not be recovered well enough: calibrate without --dry-run")
            raise Failure("verification_failed", "dry run: the solution fails verification on the data collected: "
                          "norm half-range {:.2f} % (limit {} %), dip spread {} (limit {} deg), {:.0f} % of the "
                          "sphere{}".format(v["norm_half_range_pct"], self.options.max_norm_variation,
                                            "-" if v["dip_spread_deg"] is None else "%.2f deg" % v["dip_spread_deg"],
                                            self.options.max_dip_spread, v["grid_filled_pct"], why))
        return self._done(now)

    def _offsets_only(self, now, raw_data):
        reg23 = self.saved[MagCompensation]
        C, B = planar_offsets(raw_data, np.array(reg23.C), np.array(reg23.B))
        self.solution, self.source = (C, B), "host-offsets"
        self.source_reason = "planar motion: offsets only in the plane of motion, as asked (--allow-offsets-only)"
        self.notes.append("planar motion: only the hard iron in the plane of motion was calibrated; the soft iron "
                          "and the vertical offset are as they were")
        self.offsets_only = True
        return self._apply(now)

    # ---- apply, verify, persist -------------------------------------------------------------

    def _apply(self, now):
        self._enter("apply", now)
        value = register23(*self.solution)
        output = self._control(HsiMode.OFF)
        self.written = True
        self.applied_values = (value, output)
        return self._run([Write(value, True), Write(output, True)], self._applied, now)

    def _applied(self, now, got):
        self.applied = True
        self._enter("verify", now)
        self.samples = []
        self._verify_start = now
        return self._run([Listen(1.0)], self._verifying, now)

    def _verifying(self, now, got):
        """Fresh data for VERIFY_SECONDS, a second at a time so that a front end can show it coming."""
        self._take(got.messages)
        elapsed = now - self._verify_start
        data = self._arrays() if len(self.samples) >= 3 else None
        turned, more = self.rules.listen_more(self, data, elapsed)
        # (a last listen of a few ms would not move a virtual clock; a vehicle's verification goes on,
        # a second at a time, until its fresh data have turned far enough)
        if elapsed < VERIFY_SECONDS - 0.05 or more:
            if data is not None:
                self._grow_verify_coverage(data.mag)
            self.progress = max(self.progress, int(PROGRESS["verify"] + VERIFY_PROGRESS_SPAN *
                                                   min(1.0, elapsed / VERIFY_SECONDS)))
            self.events.append(("verify", "coverage"))
            left = VERIFY_SECONDS - elapsed
            return self._run([Listen(max(0.1, min(1.0, left)) if left > 0.05 else 1.0)], self._verifying, now)
        return self._verified(now, data, turned)

    def _held_out_verification(self, fresh_grid):
        """Where the device was not turned after collection: the host's solution judged on the collection
        itself, each block judged by a fit of the others (``solver.holdout``), by the same tests as fresh
        data; None where that cannot be done (another source chosen, too short a record)."""
        data = self.collection_data
        if data is None or self.source != "host" or self.options.dry_run:
            return None
        found = held_out(data, gyro_consistent=(self.alignment or {}).get("gyro_consistent"),
                         max_predicted=self.options.max_predicted)
        if found is None:
            return None
        part, share = judged(data, found[0])
        if share < MIN_JUDGED:
            return None
        v = self._verification(part)
        if v["grid_filled_pct"] < MIN_VERIFY_GRID_PCT:    # what could be judged covers too little of the sphere
            return None
        v["held_out"] = {"blocks": found[1], "block_seconds": BLOCK_SECONDS, "block_turn_deg": BLOCK_TURN_DEG,
                         "judged_pct": 100.0 * share, "fresh_grid_filled_pct": fresh_grid}
        self.notes.append("the device was not turned after collection ({:.0f} % of the sphere in the fresh data): "
                          "verified instead on the collection's own data, each block of {:.0f} s (or {:.0f} deg of "
                          "turning) judged by a fit without it ({} blocks; {:.0f} % of the samples judged, the rest "
                          "in blocks the others cannot fit without)".format(fresh_grid, BLOCK_SECONDS, BLOCK_TURN_DEG,
                                                                            found[1], 100.0 * share))
        return v

    def _grow_verify_coverage(self, X):
        cov = coverage(X, np.zeros(3))
        cov["suggestion"] = "verifying on fresh data: keep turning the device through every orientation"
        self.coverage = cov

    def _verified(self, now, data, turned):
        """Verification's verdict on the fresh ``data`` (``turned``: a vehicle's turned far enough)."""
        if len(self.samples) < MIN_VERIFY_SAMPLES:
            raise Failure("no_stream", "no output to verify the calibration with", NoDeviceError)
        self._grow_verify_coverage(data.mag)        # the live line's last grid is the one judged
        self.events.append(("verify", "coverage"))
        self.verification = v = self._verification(data)
        self.verification = v = self.rules.judged(self, v, turned)   # the held-out data's where the fresh are too few
        if v["dip_spread_deg"] is None and v["vertical"] is not None:
            self.notes.append("verification could not judge the dip angle: the vertical could not be tracked "
                              "({} trusted samples; the gyro {})".format(
                                  v["vertical"]["trusted_samples"], "disagrees with the accelerometer"
                                  if v["vertical"]["gyro_consistent"] is False else "could not be checked"))
        if not v["passed"]:
            raise Failure("verification_failed", "verification failed: " + "; ".join(failed_words(v, self.options)))
        if not self.options.persist:
            return self._run(self._stream_restores(), self._ended, now)
        self._enter("persist", now)
        if self.options.confirm:
            return self._run([Prompt("persist", "Hold the device still, then press Enter to save the calibration "
                                                "to flash (WNV), or type n to keep it only until the next reset.")],
                             self._confirmed, now)
        self._still_since = now
        return self._run([Listen(1.0)], self._still, now)

    def _confirmed(self, now, got):
        if got.answer in ("no", "n"):
            self.notes.append("not written to flash, as asked: the calibration lasts until the next reset")
            return self._run(self._stream_restores(), self._ended, now)
        return self._persist(now)

    def _stream_restores(self):
        """Writes that put back the output settings the run changed to listen, before WNV or the end."""
        return stream_restores(self.saved, self.stream_changed)

    def _persist(self, now):
        """WNV, once registers 23 and 44 still hold what was applied and verified (a reset in between
        would have reverted them, and WNV would then write the old values as if they were new)."""
        return self._run(self._stream_restores() + [Read(MagCompensation), Read(MagCalControl)],
                         self._still_applied, now)

    def _still_applied(self, now, got):
        reg23, reg44 = got.replies[-2:]
        if not same(reg23, self.applied_values[0]) or reg44 != self.applied_values[1]:
            raise Failure("device_reset", "the device reverted its registers after verification (did it reboot?): "
                                          "nothing was written to flash", ProtocolError)
        return self._run([Persist()], self._persisted, now)

    def _still(self, now, got):
        rates = [np.linalg.norm(m.values["gyro"]) for m in got.messages or [] if "gyro" in m.values]
        if rates and max(rates) > STILL_RATE and now - self._still_since < STILL_WAIT_SECONDS:
            self.events.append(("persist", "hold still"))
            return self._run([Listen(1.0)], self._still, now)
        if rates and max(rates) > STILL_RATE:
            self.notes.append("the device was still moving when the settings were written to flash")
        return self._persist(now)

