"""The study cache: every damaged record or database file is detected, reported once,
moved aside and recomputed (never a traceback, never a wrong value); concurrent runs
share the work through claims."""
from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from twrctl.analysis import study as st
from twrctl.analysis.cache import HOST, CellCache, checksum, code_version
from twrctl.analysis.executors import LocalExecutor

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "studies" / "bases" / "twr-ev3.yaml"


def study_file(tmp_path: Path, kind="simulate", values=(7, 8.3, 12)) -> Path:
    doc = {"name": "cache faults", "base": str(BASE),
           "set": {"controller.kind": "lqr", "simulation.duration": 1.5},
           "compute": ({"kind": "simulate", "value": "peak_pitch_deg"} if kind == "simulate"
                       else {"kind": "max_angle", "coarse_step": 10}),
           "axes": [{"path": "saturation.vmax", "values": list(values), "unit": "V"}]}
    p = tmp_path / "study.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def run(study, cache_dir: Path):
    reports: list[str] = []
    with CellCache(cache_dir, report=reports.append) as cache:
        r = st.run_study(study, LocalExecutor(1), cache)
        return r, reports, cache.damaged


def values(r):
    return [rec["value"] for rec in r.records]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fresh")
    s = st.load_study(study_file(tmp))
    r, reports, _ = run(s, tmp / "c")
    assert r.computed == 3 and not reports
    return s, values(r), tmp / "c"


RECORD_FAULTS = {
    "null": lambda rec: "null",
    "empty object": lambda rec: "{}",
    "a list": lambda rec: "[1, 2]",
    "a string value": lambda rec: json.dumps({**json.loads(rec), "value": "abc"}),
    "a value edited to 999": lambda rec: json.dumps({**json.loads(rec), "value": 999}),
    "truncated": lambda rec: rec[: len(rec) // 2],
    "not text": lambda rec: b"\x00\x01",
}


@pytest.mark.parametrize("fault", list(RECORD_FAULTS))
def test_damaged_record_is_moved_aside_and_recomputed(fresh, tmp_path, fault):
    s, expected, src = fresh
    db = tmp_path / "c"
    db.mkdir()
    (db / "cells.sqlite").write_bytes(_snapshot(src))
    con = sqlite3.connect(db / "cells.sqlite")
    key = s.cells[1].key
    (rec,) = con.execute("SELECT record FROM cells WHERE key = ?", (key,)).fetchone()
    con.execute("UPDATE cells SET record = ? WHERE key = ?", (RECORD_FAULTS[fault](rec), key))
    con.commit()
    con.close()
    r, reports, damaged = run(s, db)
    assert values(r) == expected  # never the damaged value
    assert (r.computed, r.cached, damaged) == (1, 2, 1)
    assert len(reports) == 1 and "moved" in reports[0]
    con = sqlite3.connect(db / "cells.sqlite")
    assert con.execute("SELECT COUNT(*) FROM damaged").fetchone()[0] == 1
    con.close()
    r2, reports2, _ = run(s, db)  # repaired: all cached, nothing to report again
    assert (r2.computed, r2.cached, reports2) == (0, 3, [])


def test_record_with_a_valid_checksum_but_a_wrong_type_is_refused(fresh, tmp_path):
    """A record stored through the API by buggy code is checked field by field too."""
    s, expected, _ = fresh
    with CellCache(tmp_path / "c") as cache:
        rec = {"status": "ok", "value": "12", "metrics": {}, "verdict": "stabilised",
               "twrctl_version": code_version()}
        cache.put(s.cells[0].key, rec)
    r, reports, damaged = run(s, tmp_path / "c")
    assert values(r) == expected and damaged == 1 and len(reports) == 1


def _snapshot(src: Path) -> bytes:
    """The database as one file (the WAL folded in)."""
    con = sqlite3.connect(src / "cells.sqlite")
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
    return (src / "cells.sqlite").read_bytes()


@pytest.mark.parametrize("fault", ["truncated", "zeroed", "garbage", "a folder"])
def test_damaged_database_file_is_moved_aside(fresh, tmp_path, fault):
    s, expected, src = fresh
    db = tmp_path / "c"
    db.mkdir()
    data = _snapshot(src)
    target = db / "cells.sqlite"
    if fault == "truncated":
        target.write_bytes(data[: len(data) * 2 // 3])
    elif fault == "zeroed":
        target.write_bytes(b"\0" * len(data))
    elif fault == "garbage":
        target.write_bytes(os.urandom(len(data)))
    else:
        target.mkdir()
    r, reports, _ = run(s, db)
    assert values(r) == expected
    assert len(reports) == 1 and "damaged" in reports[0] and "moved aside" in reports[0]
    assert any(p.name.startswith("cells.sqlite.damaged-") for p in db.iterdir())


def test_a_run_waits_for_a_cell_another_run_is_computing(fresh, tmp_path):
    s, expected, src = fresh
    key = s.cells[2].key
    with CellCache(tmp_path / "c") as other:  # a live run (this pid) holds a claim
        assert other.claim([key]) == {key}
        rec = {"status": "ok", "value": expected[2], "metrics": {}, "verdict": "stabilised",
               "twrctl_version": code_version()}
        threading.Timer(0.8, lambda: CellCache(tmp_path / "c").put(key, rec)).start()
        t0 = time.perf_counter()
        r, _, _ = run(s, tmp_path / "c")
    assert r.computed == 2 and r.shared == 1 and values(r) == expected
    assert time.perf_counter() - t0 >= 0.7


def test_a_dead_runs_claim_is_taken_over(fresh, tmp_path):
    s, expected, _ = fresh
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    with CellCache(tmp_path / "c") as cache:
        cache._db.executemany("INSERT INTO claims VALUES (?, ?, ?, ?, ?)",
                              [(c.key, "gone", int(dead), HOST, time.time()) for c in s.cells])
    t0 = time.perf_counter()
    r, _, _ = run(s, tmp_path / "c")
    assert r.computed == 3 and values(r) == expected and time.perf_counter() - t0 < 30


def test_checksums_cover_key_and_text():
    assert checksum("a", "{}") != checksum("b", "{}") != checksum("a", "{ }")


def test_two_studies_on_one_cache_share_the_cells(tmp_path):
    sp = study_file(tmp_path, kind="max_angle", values=(6, 7, 8.3, 9, 10, 12))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-m", "twrctl", "study", str(sp), "-j", "1",
                               "--cache", str(tmp_path / "c"), "-o", str(tmp_path / name)],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for name in ("a", "b")]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (o, e) in zip(procs, outs):
        assert p.returncode == 0, e
    computed = [int(o.split(" cells computed")[0].split()[-1]) for o, _ in outs]
    assert sum(computed) == 6  # every cell computed once, by one run or the other
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    with CellCache(tmp_path / "c") as cache:
        assert len(cache) == 6
        assert cache._db.execute("SELECT COUNT(*) FROM claims").fetchone()[0] == 0


def test_the_command_reports_damage_once_and_recomputes(tmp_path):
    from typer.testing import CliRunner

    from twrctl.cli.main import app

    sp = study_file(tmp_path)
    args = ["study", str(sp), "-j", "1", "--cache", str(tmp_path / "c"), "-o",
            str(tmp_path / "o")]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.stderr
    csv = (tmp_path / "o.csv").read_text()
    con = sqlite3.connect(tmp_path / "c" / "cells.sqlite")
    con.execute("UPDATE cells SET record = 'null'")  # every record damaged
    con.commit()
    con.close()
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.stderr
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 1 and "3 damaged record(s)" in warnings[0]
    said = " ".join(r.stdout.split())
    assert "3 cells computed" in said and "3 damaged cache records recomputed" in said
    assert (tmp_path / "o.csv").read_text() == csv


def test_a_cache_of_an_older_twrctl_is_upgraded_not_discarded(tmp_path):
    """No checksum column: the column is added; its records (unverifiable) are recomputed."""
    (tmp_path / "c").mkdir()
    con = sqlite3.connect(tmp_path / "c" / "cells.sqlite")
    con.execute("CREATE TABLE cells (key TEXT PRIMARY KEY, record TEXT NOT NULL, "
                "created REAL NOT NULL)")
    con.execute("INSERT INTO cells VALUES ('k', '{\"status\": \"ok\", \"value\": 1}', 0)")
    con.commit()
    con.close()
    reports: list[str] = []
    with CellCache(tmp_path / "c", report=reports.append) as cache:
        assert cache.get("k") is None and cache.damaged == 1
        cache.put("k", {"status": "ok", "value": 2})
        assert cache.get("k")["value"] == 2
    assert not any(p.name.startswith("cells.sqlite.damaged") for p in (tmp_path / "c").iterdir())
