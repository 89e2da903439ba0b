"""Content-addressed cache of computed cells (studies, region-of-attraction maps).

A cell's key is the SHA-256 of the canonical JSON of what determines its
result: the *resolved* scenario (every default filled in, see
:func:`twrctl.io.scenario.resolved_dict`) without the fields that cannot change
a number (``name``, ``description``, ``reference``), what is computed, and the
twrctl version (with a hash of the numeric source, :func:`code_version`). The store is one SQLite file (``results/.cache/cells.sqlite`` by
default): each record is committed as it arrives, so an interrupted study keeps
every cell finished before the interrupt, and several readers/writers can share
it. Errors are never cached (they are cheap to recompute and may be fixed).
"""
from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
import os
import sqlite3
import time
from pathlib import Path
from typing import Any, Iterable

from .. import __version__

DEFAULT_DIR = Path("results") / ".cache"
#: the parts of the package whose source decides a computed number
NUMERIC_SOURCES = ("models", "control", "sim", "io/scenario.py", "io/implementation.py",
                   "io/timing.py", "data/timing", "analysis/sweep.py", "analysis/lut.py")


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``<version>+<sha256 of the numeric source, 12 hex>``: part of every cell key, so a
    changed model, controller or simulator never serves a stale cached number (and a
    Dask worker running other code is detected)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for part in NUMERIC_SOURCES:
        p = root / part
        for f in sorted([*p.rglob("*.py"), *p.rglob("*.json")]) if p.is_dir() else [p]:
            if f.exists():
                h.update(f.relative_to(root).as_posix().encode())
                h.update(f.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"
#: top-level scenario fields that never change a computed number
NON_COMPUTATIONAL = ("name", "description", "reference")


def _canonical(obj: Any) -> Any:
    """JSON-safe, order-independent form; 12 and 12.0 hash alike."""
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if hasattr(obj, "item"):  # numpy scalar
        return _canonical(obj.item())
    if isinstance(obj, float):
        if not math.isfinite(obj):
            return repr(obj)
        return int(obj) if obj.is_integer() and abs(obj) < 2**53 else obj
    raise TypeError(f"cannot hash a {type(obj).__name__} into a cache key")


def canonical_json(obj: Any) -> str:
    return json.dumps(_canonical(obj), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True, allow_nan=False)


def scenario_part(resolved: dict, ignore: Iterable[str] = ()) -> dict:
    """The resolved scenario without fields that cannot change the result.

    ``ignore`` holds extra dotted paths the computation does not read
    (e.g. ``initial.pitch`` for a maximum-angle search)."""
    out = copy.deepcopy({k: v for k, v in resolved.items() if k not in NON_COMPUTATIONAL})
    for path in ignore:
        *parents, last = path.split(".")
        node = out
        for k in parents:
            node = node.get(k) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(last, None)
    return out


def cell_key(resolved: dict, compute: dict, *, ignore: Iterable[str] = (),
             version: str | None = None) -> str:
    """SHA-256 hex key of (resolved scenario, computation, twrctl code version)."""
    doc = {"scenario": scenario_part(resolved, ignore), "compute": compute,
           "twrctl_version": version or code_version()}
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()


class CellCache:
    """A key -> JSON record store in one SQLite file (WAL, one commit per batch)."""

    def __init__(self, directory: str | Path = DEFAULT_DIR):
        self.path = Path(directory) / "cells.sqlite"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=60, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.execute("CREATE TABLE IF NOT EXISTS cells (key TEXT PRIMARY KEY, "
                         "record TEXT NOT NULL, created REAL NOT NULL)")

    def get(self, key: str) -> dict | None:
        row = self._db.execute("SELECT record FROM cells WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        try:
            return json.loads(row[0])
        except ValueError:  # a damaged record is a miss, recomputed and replaced
            return None

    def get_many(self, keys: Iterable[str]) -> dict[str, dict]:
        keys = list(dict.fromkeys(keys))
        out: dict[str, dict] = {}
        for i in range(0, len(keys), 500):
            chunk = keys[i:i + 500]
            q = f"SELECT key, record FROM cells WHERE key IN ({','.join('?' * len(chunk))})"
            for k, rec in self._db.execute(q, chunk):
                try:
                    out[k] = json.loads(rec)
                except ValueError:
                    pass
        return out

    def put_many(self, items: Iterable[tuple[str, dict]]) -> int:
        """Store records (errors are skipped); one transaction, so all or nothing."""
        rows = [(k, json.dumps(r, allow_nan=True), time.time()) for k, r in items
                if r.get("status") == "ok"]
        if rows:
            with self._db:
                self._db.execute("BEGIN IMMEDIATE")
                self._db.executemany("INSERT OR REPLACE INTO cells VALUES (?, ?, ?)", rows)
        return len(rows)

    def put(self, key: str, record: dict) -> bool:
        return self.put_many([(key, record)]) == 1

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM cells").fetchone()[0])

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> "CellCache":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class NoCache:
    """Stand-in when caching is switched off (``--no-cache``)."""

    path = None

    def get(self, key: str) -> None:
        return None

    def get_many(self, keys) -> dict:
        return {}

    def put_many(self, items) -> int:
        return 0

    def put(self, key, record) -> bool:
        return False

    def __len__(self) -> int:
        return 0

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def open_cache(directory: str | Path | None = None, enabled: bool = True):
    """The cell cache at ``directory`` (default ``$TWRCTL_CACHE`` or results/.cache)."""
    if not enabled:
        return NoCache()
    directory = directory or os.environ.get("TWRCTL_CACHE") or DEFAULT_DIR
    return CellCache(directory)
