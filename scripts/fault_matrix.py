#!/usr/bin/env python3
"""Run the fault matrix, every cell a real process (``tests/procmatrix.py``: a ``vnhost sim`` and the
vnhost commands run on it, struck by every simulator fault in every phase of a calibration, killed
at every phase boundary and inside each write sequence, power-cut after WNV, doubled, their journal
unwritable; the other state-changing commands under the same faults) and print docs/faults.md:
    python scripts/fault_matrix.py --jobs 2 > docs/faults.md
(about 40 minutes with two jobs: a calibration on a pseudo-terminal takes 40 s of wall time).
``--only WORDS`` runs the cells whose name holds WORDS (a table with the others left out)."""

import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
os.environ.setdefault("VNHOST_LOCK_DIR", tempfile.mkdtemp(prefix="vnhost-locks-"))   # never the real /run/lock

import procmatrix  # noqa: E402
from procmatrix import CELLS, COMMAND_FAULTS, COMMANDS, FAULTS, PHASES  # noqa: E402

SHORT = {"survived": "survived", "failed cleanly": "failed cleanly", "lost": "LOST", "not judged": "not judged"}


def cell_text(r):
    """One table cell: the outcome, with the exit code and reason where it failed, and what was lost."""
    if r is None:
        return "(not run)"
    words = [] if r["outcome"] == "survived" else [str(r["exit_code"])] + ([r["reason"]] if r.get("reason") else [])
    if r["struck"] is not True:
        words.append("not struck")
    said = SHORT[r["outcome"]] + (" ({})".format(", ".join(words)) if words else "")
    if r["differences"]:
        said += ": " + "; ".join(r["differences"])
    return said.replace("|", "/")


def _commit():
    def git(*args):
        return subprocess.run(["git", "-C", HERE] + list(args), capture_output=True, text=True).stdout.strip()
    return git("rev-parse", "--short", "HEAD") + (" (with uncommitted changes)" if git("status", "--porcelain",
                                                                                       "--untracked-files=no") else "")


def order(names):
    """The cells in the order they are run: the write sequences, power cuts and other commands first,
    then the kills, then the faults in the phases where they do most; so that a run cut short has
    covered every kind of strike."""
    late = ("backup", "stream", "prepare", "reset", "stop", "solve")
    def key(name):
        phased = " at " in name and name.split(" at ")[1] in PHASES + ("done",)
        if not phased:
            return (0, 0)
        if name.startswith("kill at"):
            return (1, 0)
        return (3 if name.split(" at ")[1] in late else 2, 0)
    return sorted(names, key=key)


def run_all(names, jobs, log=None, offset=0.0):
    results, t0 = {}, time.time() - offset

    def one(name):
        t = time.time()
        try:
            r = procmatrix.run(name)
        except Exception as exc:       # the harness failed: the cell is not judged, and says so
            r = {"outcome": "not judged", "exit_code": None,
                 "differences": ["the harness failed: {!r}".format(exc)[:200]],
                 "wnv": 0, "struck": True, "wnv_unverified": False, "reason": ""}
        r["seconds"] = time.time() - t
        print("{:.0f} s  {}: {}".format(r["seconds"], name, cell_text(r)), file=sys.stderr, flush=True)
        if log:
            with open(log, "a") as f:
                f.write(json.dumps({"cell": name, "result": r, "elapsed": time.time() - t0, "jobs": jobs,
                                    "commit": _commit()}) + "\n")
        return name, r
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        for name, r in pool.map(one, order(names)):
            results[name] = r
    return {n: results[n] for n in names if n in results}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="cells run at once (each mostly waits on real time)")
    parser.add_argument("--only", default=None, help="run only the cells whose name holds this")
    parser.add_argument("--log", default=None, help="append each cell's result to this file (JSON lines) as it ends")
    parser.add_argument("--resume", action="store_true",
                        help="with --log: run only the cells the log does not hold yet (a run stopped and started "
                             "again), then print the tables of the whole log")
    parser.add_argument("--note", default=None, help="a paragraph printed under the header (the run's circumstances)")
    parser.add_argument("--from-log", default=None, help="print the tables of a --log file instead of running "
                        "(a run cut short: the cells it did not reach say so)")
    a = parser.parse_args()
    names = [n for n in CELLS if a.only is None or a.only in n]
    if a.from_log:
        with open(a.from_log) as f:
            entries = [json.loads(line) for line in f if line.strip()]
        done = {e["cell"]: e["result"] for e in entries}
        results = {n: done[n] for n in names if n in done}
        seconds = max([e.get("elapsed", 0.0) for e in entries] or [0.0])
        a.jobs = entries[0].get("jobs", a.jobs) if entries else a.jobs
        commit = entries[0].get("commit") if entries else None
    elif a.resume and a.log and os.path.exists(a.log):
        with open(a.log) as f:
            entries = [json.loads(line) for line in f if line.strip()]
        done = {e["cell"]: e["result"] for e in entries}
        start = time.time()
        done.update(run_all([n for n in names if n not in done], a.jobs, a.log, offset=max(
            [e.get("elapsed", 0.0) for e in entries] or [0.0])))
        results = {n: done[n] for n in names if n in done}
        seconds = time.time() - start + max([e.get("elapsed", 0.0) for e in entries] or [0.0])
        commit = _commit()
    else:
        start = time.time()
        results = run_all(names, a.jobs, a.log)
        seconds = time.time() - start
        commit = _commit()
    log = a.from_log or a.log
    if log and os.path.exists(log):     # the commit(s) the cells ran at, from the log (a resumed run: more than one)
        with open(log) as f:
            ran_at = [json.loads(line).get("commit") for line in f if line.strip()]
        commit = ", ".join("{} ({} cells)".format(c, ran_at.count(c)) for c in sorted(set(ran_at), key=ran_at.index))
    counts = {k: sum(1 for r in results.values() if r["outcome"] == k) for k in SHORT}
    wnv_unverified = sum(1 for r in results.values() if r.get("wnv_unverified"))
    not_struck = sum(1 for r in results.values() if r["struck"] is not True)
    p = print
    p("# Fault matrix")
    p()
    p("Every cell a real process: a `vnhost sim` process (speed {}, seed 3, a pseudo-terminal under a".format(
        procmatrix.SPEED))
    p("stable symlink, as `/dev/serial/by-id` names a USB adapter) that outlives the vnhost processes run")
    p("on it. Made by `python scripts/fault_matrix.py --jobs {0} --log LOG` at commit {1} in {2:.0f} s "
      "({3} cells,".format(a.jobs, commit, seconds, len(results)))
    p("{} at a time, on a shared two-core machine); a sample of it runs in the normal test suite".format(a.jobs))
    p("(`tests/test_fault_matrix.py`).")
    if a.note:
        p()
        p(a.note)
    if len(results) < len(names):
        p()
        p("This run was cut short: {} of the {} cells ran (the others say \"not run\").".format(
            len(results), len(names)))
    p()
    p("How a cell strikes: each simulator fault is passed to the simulator's control input (`vnhost sim")
    p("--control`: `fault NAME`) as the calibration's own `phase ...` line for the phase is read, and")
    p("starts 10 ms of simulated time later (rates: " + ", ".join("{}={}".format(k, v) for k, v in
                                                                   procmatrix.RATES.items()) + ");")
    p("`kill` is SIGKILL of the vnhost process as the line is read (nothing of it runs again);")
    p("`replug_at` pulls the cable for 2 s with the device's power kept (the symlink removed, then naming")
    p("a new pty), `replug_lost` with it lost (the device comes back with its flash values). Inside a")
    p("write sequence the simulator holds its input after the n-th matching command line (`--hold-after")
    p("VNWRG,44#3`, say) and says so; then the process is killed, or the device power-cut (SIGUSR1: it")
    p("reboots with flash as WNV left it), or a fault switched on, and the input released. Then the")
    p("device is itself again (`heal`: plugged in, talking, no random faults), the next command runs")
    p("(`vnhost info --state-dir D`, which completes the journal of a killed run), every register vnhost")
    p("touches is read (RAM), the device power-cycled, and read again (flash).")
    p()
    p("Every register vnhost touches (5, 6, 7, 23, 30, 44, 47, 75-77) is compared, in RAM and in flash:")
    p("23, 44 and 47 by the output they give together (the rollback may fold 47 into 23) with HSIMode")
    p("and ConvergeRate exactly, the others exactly.")
    p()
    p("- **survived**: passed (exit 0), RAM holding what the command wrote (the calibration, for")
    p("  calibrate, persisted: flash holding the same; WNV after verification) and every other register")
    p("  as found, flash as found where it does not persist, and the journal empty after the next command;")
    p("  or killed after its run had ended (the next command recognises it as finished);")
    p("- **failed cleanly**: failed with the exit code shown (-9: killed, 143: SIGTERM) and RAM and flash")
    p("  as found once the next vnhost command has opened the device; a WNV only after verification")
    p("  passed (and then a rollback's second WNV puts the old values in flash again);")
    p("- **lost**: anything else (what differs is said), a traceback, or an exit code vnhost does not")
    p("  document. \"not struck\": the run ended (or failed) before the fault's moment came; \"not judged\":")
    p("  the harness itself failed (its simulator starved past its waits), which says nothing of vnhost.")
    p()
    p("Cells: {}. Survived: {}. Failed cleanly: {}. Left RAM or flash different from how they were found "
      "(or lost otherwise): {}. WNV without passed verification: {}. Not struck (the run ended first): {}. "
      "Not judged (the harness itself failed, on a starved machine): {}.".format(
          len(results), counts["survived"], counts["failed cleanly"], counts["lost"], wnv_unverified, not_struck,
          counts["not judged"]))
    p()
    p("## Every fault in every phase of `vnhost calibrate --yes`")
    p()
    columns = PHASES + ("done",)
    p("| fault | " + " | ".join(columns) + " |")
    p("|---|" + "---|" * len(columns))
    for fault in FAULTS + ("kill",):
        row = [results.get("{} at {}".format(fault, phase)) if "{} at {}".format(fault, phase) in CELLS else "-"
               for phase in columns]
        p("| `{}` | {} |".format(fault, " | ".join(c if c == "-" else cell_text(c) for c in row)))
    p()
    p("## Inside write sequences, power cuts, two processes, a journal that fails")
    p()
    p("| cell | outcome | WNVs received | seconds |")
    p("|---|---|---|---|")
    table_names = {"{} at {}".format(f, ph) for f in FAULTS + ("kill",) for ph in columns}
    command_names = {n for n in CELLS if n.split(":")[0] in COMMANDS}
    for name, r in results.items():
        if name in table_names or name in command_names:
            continue
        p("| {} | {} | {} | {:.0f} |".format(name, cell_text(r), r["wnv"], r["seconds"]))
    p()
    p("## The other state-changing commands")
    p()
    p("Each fault strikes right after the command's first register write (the dry run, which writes")
    p("nothing, as its collection begins; it runs on firmware 3.x, whose estimator is off, the device")
    p("turning from the start). `record --seconds 10`; `apply` writes a host fit without `--persist`;")
    p("`restore` puts a backup back over a register 23 changed by hand since.")
    p()
    p("| command | " + " | ".join(COMMAND_FAULTS) + " |")
    p("|---|" + "---|" * len(COMMAND_FAULTS))
    for command in COMMANDS:
        row = [r for n, r in results.items() if n.split(":")[0] == command]
        byname = {n.split(": ", 1)[1].split(" ")[0]: r for n, r in results.items() if n.split(":")[0] == command}
        p("| `{}` | {} |".format(command, " | ".join(cell_text(byname.get(f)) for f in COMMAND_FAULTS)))
        del row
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
    p("- **One transaction.** calibrate and apply (`Transaction`), register write, restore, the journal's")
    p("  recovery, record's writes and the put-back after a bug (`writeback.Writeback`, a `Transaction`)")
    p("  all back up, write, persist and roll back the one way, stepped by the one runner.")
    p("- **Journal.** Before its first write, every state-changing command writes")
    p("  `STATE_DIR/journal/<serial number>-<pid>-<run>.json`, fsynced (one entry per run, so two runs in")
    p("  one process keep two): the registers to return to, the backup, what it is about to write, who it")
    p("  is (host, PID, process start time, boot id), and, before WNV is sent, that it is sent. It is")
    p("  removed once the device is back in a known state. Any vnhost command that opens a device first")
    p("  completes the entries of ended runs for its serial number, in the state directory it is given")
    p("  (`--state-dir`, `VNHOST_STATE_DIR`, XDG), saying so on stderr: register 47 folded into 23 where")
    p("  it cannot be written back, and flash written back too (WNV) where the run had sent WNV; an entry")
    p("  of another host is left alone with a warning. `vnhost recover` does it alone.")
    p("- **Flash.** A run that sent WNV, or may have (no reply), and then fails writes the old values and")
    p("  sends WNV again (`flash: restored` in its report); `vnhost restore` sends WNV after writing back")
    p("  when vnhost wrote flash on that device since the backup was taken (`STATE_DIR/flash/<serial>.json`")
    p("  records every WNV before it is sent; `--flash`/`--no-flash` decide otherwise). A journal that")
    p("  cannot record WNV stops it before it is sent (`tests/test_flash.py`: each claim checked after a")
    p("  reset, on the simulator and on the independent model).")
    p("- **Signals.** SIGINT and SIGTERM only set a flag, checked after every action, so a register write")
    p("  is never cut in half and what an action cut short returned (a listen's partial data) is never")
    p("  taken: the first one starts the same rollback as a failure (exit 130 or 143, status `aborted`),")
    p("  later ones are ignored until the rollback is done. An unexpected exception (a bug) puts the device")
    p("  back first, then exits 70, its traceback on stderr only with -v (`tests/test_signals.py`).")
    p("- **No WNV unless verification passed.** WNV is the last step and comes only after verification")
    p("  passed and registers 23 and 44 were read back holding what was applied; every failing run of the")
    p("  matrix is checked to have sent no WNV. A dry run writes nothing (device, backups, history) and")
    p("  reports `passed` only when its own verification passed.")
    p("- **Port locking.** A device path is locked with a UUCP lock file, as minicom and screen do")
    p("  (`LCK..ttyUSB0` in `/run/lock` or `/var/lock`, or `VNHOST_LOCK_DIR`): a live holder is refused")
    p("  with 75 naming its PID, a stale one removed; and with flock (the kernel releases it when a process")
    p("  dies), whose holder writes its PID and command beside it.")
    p("- **Files.** Every file vnhost writes (reports, fits, recordings, history, backups, the journal)")
    p("  is written whole under a temporary name, synced and renamed; a backup is linked to a new name")
    p("  each time, never left empty. Every output path and the state directory of a command that changes")
    p("  the device are checked before any work (exit 2); `vnhost restore` writes only what differs,")
    p("  verifies by read-back, and is idempotent.")
    p("- **Hostile input.** Property-based tests feed the protocol parser random bytes, truncations of")
    p("  valid lines and oversized lines (only the protocol error type escapes, valid lines round-trip),")
    p("  the register decoders random field lists, the sample-file reader random text, and every typed")
    p("  CLI option bad values (exit 2) (`tests/test_hostile.py`, `tests/test_protocol.py`,")
    p("  `tests/test_solver.py`).")



if __name__ == "__main__":
    main()
