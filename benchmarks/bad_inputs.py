"""The figures of the table of docs/guide/bad-input.md, reproducible.

Runs the bad-input corpus (tests/badinput_corpus.py, every command, in process),
a set of interrupts (Ctrl-C / SIGTERM / SIGKILL delivered to real ``twrctl``
processes at start-up, mid-run, mid-write, in a parallel sweep and in a study),
a set of cache faults (damaged records and database files, claims of live
and dead runs), and the faults of issue 26 with real processes: every writer
under a file-size limit (RLIMIT_FSIZE) and on a full tmpfs (as root), closed,
ASCII and broken standard streams, and the process tree after each way a
parallel command can end (tests/test_edges.py, tests/test_workers.py); checks each
against its rule and prints one table:

    python benchmarks/bad_inputs.py            # everything (~2 minutes here)
    python benchmarks/bad_inputs.py --no-processes   # the in-process corpus only

Writes ``results/bad_inputs.json`` (every failure listed by name).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import badinput_corpus as bc  # noqa: E402

BASE = bc.BASE
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


def corpus(work: Path) -> tuple[dict, list[str]]:
    os.chdir(work)
    cases = bc.build(work)
    results = []
    for case in cases:
        res = bc.run_case(case, work, bc.cli_invoke)
        why = res.why if not res.ok else bc.check_line_names_what(case, res.line)
        if why:
            res.ok, res.why = False, why
        results.append((case, res))
    by = bc.summary(results)
    return by, [f for row in by.values() for f in row["failed"]]


def _check_interrupt(p, sig, folder: Path, target: Path, before: bytes | None) -> str | None:
    p.send_signal(sig)
    _, err = p.communicate(timeout=300)
    if p.returncode != CODES.get(sig, -9):
        return f"exit code {p.returncode}: {err[-200:]}"
    if "Traceback" in err or "Exception ignored" in err:
        return "traceback"
    if bc.temporaries(folder):
        return f"temporaries left: {bc.temporaries(folder)}"
    if before is not None and target.read_bytes() != before:
        return "the previous output changed"
    return None


def interrupts(work: Path) -> tuple[int, list[str], int]:
    """(interrupts delivered, failures, outputs lost)."""
    failures, n, lost = [], 0, 0
    for sig in (signal.SIGINT, signal.SIGTERM):
        name = sig.name
        # start-up imports
        d = work / f"startup-{name}"
        d.mkdir()
        p = bc.spawn("simulate", BASE, "-o", d / "t.h5")
        bc.wait_for(lambda: bc.handlers_installed(p.pid) or p.poll() is not None)
        why = _check_interrupt(p, sig, d, d / "t.h5", None)
        n += 1
        failures += [f"{name} at start-up: {why}"] if why else []
        # mid-run (the scipy reference path is slow) and mid-write (40 s recorded),
        # each over a previous complete output that must survive
        for phase, sets in (("mid-run", ["controller.solver=scipy"]),
                            ("mid-write", ["simulation.duration=40"])):
            d = work / f"{phase}-{name}"
            d.mkdir()
            out = d / "t.h5"
            q = bc.spawn("simulate", BASE, "-o", out, "--set", "simulation.duration=1.5")
            q.wait()
            before = out.read_bytes()
            args = [x for s in sets for x in ("--set", s)]
            p = bc.spawn("simulate", BASE, "-o", out, *args)
            if phase == "mid-write":
                bc.wait_for(lambda: bc.temporaries(d) or p.poll() is not None)
            else:
                bc.wait_for(lambda: bc.handlers_installed(p.pid))
                time.sleep(3.0)
            why = _check_interrupt(p, sig, d, out, before)
            n += 1
            lost += why == "the previous output changed"
            failures += [f"{name} {phase}: {why}"] if why else []
        # a parallel sweep: the verdicts so far are kept
        d = work / f"sweep-{name}"
        d.mkdir()
        p = bc.spawn("sweep-angle", BASE, "-j", "2", "-o", d / "s.json", "--set",
                     "controller.solver=scipy", "--set", "simulation.duration=3")
        bc.wait_for(lambda: bc.handlers_installed(p.pid))
        # a few verdicts in (CPU seconds of the command, not wall time: the machine is shared)
        bc.wait_for(lambda: _cpu_seconds(p.pid) >= 5.0 or p.poll() is not None,
                    timeout=300, what="the sweep's first verdicts")
        why = _check_interrupt(p, sig, d, d / "s.json", None)
        if why is None and not ((d / "s.json").exists() and
                                json.loads((d / "s.json").read_text()).get("trials")):
            why, lost = "no verdicts kept", lost + 1
        n += 1
        failures += [f"{name} parallel sweep: {why}"] if why else []
        # a study: cells finished before the interrupt are in the cache
        d = work / f"study-{name}"
        d.mkdir()
        sp = d / "s.yaml"
        sp.write_text(json.dumps({
            "name": "interrupted", "base": str(bc.STUDY_BASE),
            "set": {"controller.kind": "lqr", "simulation.duration": 3},
            "compute": {"kind": "max_angle", "coarse_step": 5},
            "axes": [{"path": "saturation.vmax", "values": [6, 7, 8.3, 9, 10, 11, 12, 14]}]}))
        p = bc.spawn("study", sp, "-j", "1", "--cache", d / "c", "-o", d / "o")
        bc.wait_for(lambda: (d / "c" / "cells.sqlite").exists() and _cells(d / "c") >= 2,
                    what="two cached cells")
        kept = _cells(d / "c")
        why = _check_interrupt(p, sig, d, d / "o.h5", None)
        if why is None:
            r = bc.spawn("study", sp, "-j", "1", "--cache", d / "c", "-o", d / "o")
            o, e = r.communicate(timeout=600)
            done = int(o.split(" cells computed")[0].split()[-1]) if r.returncode == 0 else -1
            if done < 0 or done > 8 - kept:
                why, lost = f"the rerun computed {done} of 8 with {kept} cached", lost + 1
        n += 1
        failures += [f"{name} study: {why}"] if why else []
    # SIGKILL mid-write: the next run removes the temporary file
    d = work / "sigkill"
    d.mkdir()
    p = bc.spawn("simulate", BASE, "-o", d / "t.h5", "--set", "simulation.duration=40")
    bc.wait_for(lambda: bc.temporaries(d) or p.poll() is not None)
    p.kill()
    p.wait()
    left = bc.temporaries(d)
    q = bc.spawn("simulate", BASE, "-o", d / "t.h5", "--set", "simulation.duration=1.5")
    q.communicate(timeout=300)
    n += 1
    if not left or bc.temporaries(d) or q.returncode != 0:
        failures.append(f"SIGKILL: left {left}, after the next run {bc.temporaries(d)}")
    return n, failures, lost


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cells(cache: Path) -> int:
    try:
        con = sqlite3.connect(cache / "cells.sqlite", timeout=5)
        try:
            return int(con.execute("SELECT COUNT(*) FROM cells").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def cache_faults(work: Path) -> tuple[int, list[str]]:
    """(faults injected, failures): the fault cases of tests/test_cache_faults.py, each of
    which fails if a value differs from a fresh run's, or on any traceback."""
    return process_tests(work, "test_cache_faults.py", "cache",
                         "damaged or refused or waits or taken_over or command")


def write_faults(work: Path) -> tuple[int, list[str]]:
    """(faults injected, failures): every writer under a file-size limit, and on a full
    and a nearly full tmpfs when this runs as root (tests/badinput_corpus.py's rule)."""
    import subprocess

    cases = bc.write_fault_cases(work)
    n, failures = 0, []
    modes = ["ulimit -f"]
    mnt = work / "tmpfs"
    if os.geteuid() == 0:
        mnt.mkdir()
        if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                          capture_output=True).returncode == 0:
            modes += ["full disk", "nearly full disk"]
    try:
        for mode in modes:
            for writer, (argv, keep) in cases.items():
                if mode == "nearly full disk" and writer not in NEARLY:
                    continue
                folder = mnt if mode != "ulimit -f" else work / f"out-{n}"
                folder.mkdir(exist_ok=True)
                args, before = bc.aim_write_case(argv, keep, folder)
                if mode != "ulimit -f":
                    bc.fill(folder, leave=24 * 1024 if mode == "nearly full disk" else 0)
                code, err = bc.run_cli(args, cwd=work,
                                       fsize=600 if mode == "ulimit -f" else None)
                if mode != "ulimit -f":
                    (folder / "filler").unlink()
                why = bc.judge_write_fault(code, err, folder, keep, before)
                n += 1
                failures += [f"{mode}, {writer}: {why}"] if why else []
                if mode != "ulimit -f":
                    for p in folder.iterdir():
                        subprocess.run(["rm", "-rf", str(p)])
    finally:
        if len(modes) > 1:
            subprocess.run(["umount", "-l", str(mnt)])
    return n, failures


#: the writers whose output outgrows a nearly full (24 KiB free) disk
NEARLY = ("HDF5 trace (simulate)", "HDF5 table (lut -f h5)", "CSV (lut -f csv)", "PNG (plot)")


def process_tests(work: Path, test_file: str, name: str, keyword: str | None = None
                  ) -> tuple[int, list[str]]:
    """(cases, failures) of one of the process-level test files, run by pytest."""
    import pytest

    counter = _Counter()
    args = ["-q", "-p", "no:cacheprovider", str(ROOT / "tests" / test_file),
            "--basetemp", str(work / f"pt-{name}")]
    code = pytest.main(args + (["-k", keyword] if keyword else []), plugins=[counter])
    return counter.n, counter.failed + ([] if code == 0 else [f"pytest exit {code}"])


class _Counter:
    def __init__(self):
        self.n, self.failed = 0, []

    def pytest_runtest_logreport(self, report):
        if report.when == "call":
            self.n += 1
            if report.failed:
                self.failed.append(report.nodeid)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-processes", action="store_true",
                    help="only the in-process corpus (no interrupts, no cache faults)")
    args = ap.parse_args()
    here = Path.cwd()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "corpus").mkdir()
        t0 = time.perf_counter()
        by, failed = corpus(work / "corpus")
        os.chdir(here)
        out = {"corpus": by, "corpus_seconds": round(time.perf_counter() - t0, 1)}
        if not args.no_processes:
            (work / "int").mkdir()
            n_int, f_int, lost = interrupts(work / "int")
            n_cache, f_cache = cache_faults(work)
            out.update(interrupts={"delivered": n_int, "failed": f_int, "outputs_lost": lost},
                       cache={"faults": n_cache, "failed": f_cache})
            (work / "wf").mkdir()
            n_wf, f_wf = write_faults(work / "wf")
            n_st, f_st = process_tests(work, "test_edges.py", "streams",
                                       "closed or ascii or pipe or usage")
            n_wk, f_wk = process_tests(work, "test_workers.py", "workers", "outlives")
            out.update(write_faults={"injected": n_wf, "failed": f_wf},
                       streams={"cases": n_st, "failed": f_st},
                       workers={"endings": n_wk, "failed": f_wk})
    tried = sum(r["tried"] for r in by.values())
    refused = sum(r["refused"] for r in by.values())
    print(f"{'class':22} {'tried':>6} {'refused':>8} {'failed':>7}")
    for cls, r in by.items():
        print(f"{cls:22} {r['tried']:6d} {r['refused']:8d} {len(r['failed']):7d}")
    print(f"{'all bad inputs':22} {tried:6d} {refused:8d} {len(failed):7d}")
    for f in failed:
        print("  FAILED", f)
    if not args.no_processes:
        i, c = out["interrupts"], out["cache"]
        print(f"interrupts: {i['delivered']} delivered, {len(i['failed'])} failed, "
              f"{i['outputs_lost']} outputs lost")
        print(f"cache faults: {c['faults']} injected, {len(c['failed'])} failed (a wrong value "
              "or a traceback)")
        w, s, k = out["write_faults"], out["streams"], out["workers"]
        print(f"write faults (full disk, ulimit -f): {w['injected']} injected, "
              f"{len(w['failed'])} failed (a crash, a traceback, a temporary file left or a "
              "previous output changed)")
        print(f"streams (closed, ASCII, broken pipes): {s['cases']} cases, "
              f"{len(s['failed'])} failed")
        print(f"workers (TERM, INT, HUP, SIGKILL; process tree listed): {k['endings']} "
              f"endings, {len(k['failed'])} left a process behind")
        for f in i["failed"] + c["failed"] + w["failed"] + s["failed"] + k["failed"]:
            print("  FAILED", f)
    (ROOT / "results").mkdir(exist_ok=True)
    (ROOT / "results" / "bad_inputs.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
