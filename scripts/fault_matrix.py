#!/usr/bin/env python3
"""Run the fault matrix (every simulator fault, starting in every phase of a calibration) and print
the table for docs/faults.md:  python scripts/fault_matrix.py > docs/faults.md"""

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

from faultmatrix import FAULTS, PHASES, RATES, run_case  # noqa: E402

SHORT = {"survived": "survived", "failed cleanly": "failed cleanly", "lost": "LOST"}


def main():
    start = time.time()
    rows = {fault: [run_case(phase, fault) for phase in PHASES] for fault in FAULTS}
    baud = run_case("backup", None, baud_mismatch=57600)
    results = [r for row in rows.values() for r in row] + [baud]
    counts = {k: sum(1 for r in results if r["outcome"] == k) for k in SHORT}
    print("# Fault matrix")
    print()
    print("Each simulator fault, switched on as a calibration (`vnhost calibrate`, simulator `seed=21`,")
    print("virtual time) enters each phase; made by `python scripts/fault_matrix.py` in {:.0f} s and run".format(
        time.time() - start))
    print("in the normal test suite (`tests/test_fault_matrix.py`). Rates: " + ", ".join(
        "{}={}".format(k, v) for k, v in RATES.items()) + "; the timed faults start 10 ms into the phase.")
    print()
    print("- **survived**: passed, true heading error under 0.5 deg, persisted (WNV after verification);")
    print("- **failed cleanly**: failed with the exit code shown and the device's output as before (for a")
    print("  device that went away: once it is back, after `vnhost restore` of the backup), no WNV;")
    print("- **lost**: anything else.")
    print()
    print("Faults tried: {}. Runs survived: {}. Runs failed cleanly: {}. Runs that lost data: {}.".format(
        len(results), counts["survived"], counts["failed cleanly"], counts["lost"]))
    print()
    print("| fault | " + " | ".join(PHASES) + " |")
    print("|---|" + "---|" * len(PHASES))
    for fault, row in rows.items():
        cells = ["{} {}".format(SHORT[r["outcome"]], "" if r["outcome"] == "survived" else
                                "({}, {})".format(r["exit_code"], r["reason"])).strip() for r in row]
        print("| `{}` | {} |".format(fault, " | ".join(cells)))
    print()
    print("A device at another baud rate (`baud_mismatch=57600`): {} (found by baud detection).".format(
        baud["outcome"]))
    print()
    print("Reading the table: line noise, corrupted lines, dropped replies, `$VNERR,03` bursts and slow")
    print("replies are ridden out by retransmission and re-synchronisation (an error burst that outlasted")
    print("the retries would fail with 76). A spontaneous reset reverts the registers to flash: before the")
    print("solution is applied that leaves mixed data that verification rejects (65); after it, the")
    print("check before WNV sees the revert (76). Silence and a closed port end the run (69 or 74); the")
    print("registers are rolled back where the device still answers, else the backup file says what to")
    print("restore and `vnhost restore` does it.")


if __name__ == "__main__":
    main()
