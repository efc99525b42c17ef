#!/usr/bin/env python3
"""Run the fault matrix (every simulator fault, and kill -9, starting in every phase of a calibration;
the other state-changing commands under the same faults) and print docs/faults.md:
    python scripts/fault_matrix.py > docs/faults.md"""

import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import logging  # noqa: E402
logging.disable(logging.CRITICAL)   # the runs' own warnings (re-plugs, resets) are not the table

from faultmatrix import (COMMAND_FAULTS, COMMANDS, FAULTS, PHASES, RATES, run_case, run_command,  # noqa: E402
                         run_killed_after_wnv)

SHORT = {"survived": "survived", "failed cleanly": "failed cleanly", "lost": "LOST"}


def table(p, what, columns, rows, cell):
    """A Markdown table: one row per ``what``, one column per entry of ``columns``."""
    p("| {} | ".format(what) + " | ".join(columns) + " |")
    p("|---|" + "---|" * len(columns))
    for name, row in rows.items():
        p("| `{}` | {} |".format(name, " | ".join(cell(r) for r in row)))


def cell(r):
    if r["outcome"] == "survived":
        return "survived"
    return "{} ({}{})".format(SHORT[r["outcome"]], r["exit_code"], ", " + r["reason"] if r.get("reason") else "")


def main():
    start = time.time()
    rows = {fault: [run_case(phase, fault) for phase in PHASES] for fault in FAULTS}
    baud = run_case("backup", None, baud_mismatch=57600)
    after_wnv = run_killed_after_wnv()
    commands = {c: [run_command(c, f) for f in COMMAND_FAULTS] for c in COMMANDS}
    results = [r for row in rows.values() for r in row] + [baud, after_wnv] + \
        [r for row in commands.values() for r in row]
    counts = {k: sum(1 for r in results if r["outcome"] == k) for k in SHORT}
    wnv_unverified = sum(1 for row in rows.values() for r in row if r["wnv"] and r["outcome"] != "survived")
    p = print
    p("# Fault matrix")
    p()
    p("Each simulator fault, and `kill -9`, switched on as a calibration (`vnhost calibrate`, simulator")
    p("`seed=21`, virtual time) enters each phase; then the other state-changing commands under the same")
    p("faults. Made by `python scripts/fault_matrix.py` in {:.0f} s and run in the normal test suite".format(
        time.time() - start))
    p("(`tests/test_fault_matrix.py`). Rates: " + ", ".join("{}={}".format(k, v) for k, v in RATES.items()) +
      "; the timed faults start 10 ms into the phase. `kill` stops the process dead as the phase begins")
    p("(no rollback runs); `replug_at` pulls the cable for 2 s with the device's power kept, `replug_lost`")
    p("with it lost (the device comes back with its flash values).")
    p()
    p("- **survived**: passed, the true heading error within the bound it reported, persisted (WNV after")
    p("  verification);")
    p("- **failed cleanly**: failed with the exit code shown (137: killed) and the device's output as")
    p("  before once the next vnhost command has opened the device (which completes the journal of a")
    p("  killed run, and of one whose device went away, once it is back), no WNV;")
    p("- **lost**: anything else.")
    p()
    p("Runs: {}. Survived: {}. Failed cleanly: {}. Left the output different from how it was found: {}. "
      "WNV without passed verification: {}.".format(len(results), counts["survived"], counts["failed cleanly"],
                                                    counts["lost"], wnv_unverified))
    p()
    table(p, "fault", PHASES, rows, cell)
    p()
    p("`kill -9` after WNV, before the run cleared its journal: {} (the next command finds registers 23".format(
        after_wnv["outcome"]))
    p("and 44 holding what was verified and says the run finished). A device at another baud rate")
    p("(`baud_mismatch=57600`): {} (found by baud detection).".format(baud["outcome"]))
    p()
    p("## The other state-changing commands")
    p()
    p("Each fault strikes right after the command's first register write (the dry run, which writes")
    p("nothing, as its collection begins; it runs on firmware 3.x, whose estimator is off, so that the")
    p("output it leaves can be compared). `apply` writes a host fit without `--persist`; `restore` puts")
    p("a backup back over a register 23 changed since.")
    p()
    table(p, "command", COMMAND_FAULTS, commands, cell)
    p()
    p("## Reading the tables")
    p()
    p("Line noise, corrupted lines, dropped replies, `$VNERR,03` bursts and slow replies are ridden out by")
    p("retransmission and re-synchronisation (an error burst that outlasted the retries would fail with 76).")
    p("A spontaneous reset (the stream pauses, a command goes unanswered, then registers written in the run")
    p("read back their flash values) is ridden out until the solution is applied: what the reset undid is")
    p("written again (register 23 as found, the asynchronous output, HSIOutput, the estimator's reset) and")
    p("collection starts afresh. After the solution is applied, what was verified is no longer what the")
    p("device holds: the run fails (76, `device_reset`) and rolls back. A port that vanishes is opened again")
    p("for `--replug-grace` seconds (30); the same serial number must answer; with its power kept the run")
    p("goes on, with it lost the device is treated as reset. Silence and a port that never comes back end")
    p("the run (69 or 74); the registers are rolled back where the device still answers, else the journal")
    p("(and the backup file) stays and the next vnhost command on the device, or `vnhost recover`, puts")
    p("it back. `record`, `apply` and `restore` do not ride out resets or re-plugs: they fail, and what")
    p("they began is completed from their journal by the next command.")
    p()
    p("## The other promises")
    p()
    p("- **Journal.** Before its first write, every state-changing command (calibrate, apply, restore,")
    p("  record, register write) writes `STATE_DIR/journal/<serial number>-<pid>.json`, fsynced: the")
    p("  registers to return to, the backup, what it is about to write, and who it is (PID, process start")
    p("  time, boot id). It is removed once the device is back in a known state. Any vnhost command that")
    p("  opens a device first completes the entries of dead processes for its serial number (saying so on")
    p("  stderr), register 47 folded into 23 where it cannot be written back; `vnhost recover` does it")
    p("  alone, and the systemd units run it before their work (`tests/test_journal.py` kills a real")
    p("  `vnhost calibrate` with SIGKILL during collection, on the pty of a `vnhost sim` that outlives it).")
    p("- **Signals.** SIGINT and SIGTERM only set a flag, checked between register operations, so a")
    p("  register write is never cut in half; the first one starts the same rollback as a failure (exit 130")
    p("  or 143, status `aborted`), later ones are ignored until the rollback is done")
    p("  (`tests/test_cli_calibrate.py`, `tests/test_procedure.py`).")
    p("- **No WNV unless verification passed.** WNV is the last step and comes only after verification")
    p("  passed and registers 23 and 44 were read back holding what was applied; every failing run of the")
    p("  matrix is checked to have sent no WNV. A dry run writes nothing (device, backups, history) and")
    p("  reports `passed` only when its own verification passed.")
    p("- **Port locking.** A device path is locked with flock (the kernel releases it when a process dies,")
    p("  so a stale lock never blocks); the holder writes its PID and command beside it, and a second")
    p("  vnhost exits at once with 75 naming it.")
    p("- **Backups.** Written before anything else, atomically (temporary file, fsync, rename), under a new")
    p("  name each time; an unwritable folder is exit 78. `vnhost restore` writes only what differs,")
    p("  verifies by read-back, and is idempotent.")
    p("- **Hostile input.** Property-based tests feed the protocol parser random bytes, truncations of")
    p("  valid lines and oversized lines (only the protocol error type escapes, valid lines round-trip),")
    p("  the register decoders random field lists, the sample-file reader random text, and every typed")
    p("  CLI option bad values (exit 2) (`tests/test_hostile.py`, `tests/test_protocol.py`,")
    p("  `tests/test_solver.py`).")


if __name__ == "__main__":
    main()
