"""Content-addressed cache of computed cells (studies, region-of-attraction maps).

A cell's key is the SHA-256 of the canonical JSON of what determines its
result: the *resolved* scenario (every default filled in, see
:func:`twrctl.io.schema.scenario.resolved_dict`) without the fields that cannot change
a number (``name``, ``description``, ``reference``), what is computed, and the
twrctl version (with a hash of the numeric source, :func:`code_version`). The store is one SQLite file (``results/.cache/cells.sqlite`` by
default): each record is committed as it arrives, so an interrupted study keeps
every cell finished before the interrupt, and several readers/writers can share
it. Errors are never cached (they are cheap to recompute and may be fixed).

Damage is detected, reported once and repaired, never used: every record carries
a SHA-256 checksum of its key and text, and callers may check its fields
(:func:`get_many`'s ``check``); a record that is not a JSON object, fails its
checksum or its check is moved to the ``damaged`` table and recomputed. A
database file that SQLite cannot read (truncated, zeroed, garbage) is renamed
``cells.sqlite.damaged-<time>`` and a new one started.

Runs sharing a cache share the work (:func:`share`): a cell is *claimed*
(``claims`` table: owner, pid, host, heartbeat) before it is computed, another
run waits for it instead of computing it again, and the claim of a run that
died (its pid is gone, or no heartbeat for :data:`STALE_S`) is taken over.
"""
from __future__ import annotations

import contextlib
import copy
import functools
import hashlib
import json
import math
import os
import socket
import sqlite3
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Iterable

from ..io.guard.atomic import pid_alive
from ..io.guard.messages import InputError, clip

from .. import __version__

DEFAULT_DIR = Path("results") / ".cache"
#: the parts of the package whose source decides a computed number
NUMERIC_SOURCES = ("models", "control", "sim", "tables", "io/schema/scenario.py",
                   "io/schema/implementation.py", "io/schema/paths.py", "io/schema/timing.py", "data/timing",
                   "analysis/sweep.py",
                   "jit")  # which compiled code a process runs (its symbols, its loads)


def _python_text(source: str) -> str:
    """Python source as the tokens the interpreter runs: no comments, no docstrings, no
    layout (one space between tokens, a line per statement, indentation as markers);
    every other token exactly as written (a string literal's text included). Python
    3.12's f-string tokens are joined back into one, so the text is the same on every
    Python version."""
    import ast
    import io
    import tokenize

    lines = source.splitlines(keepends=True)

    def pos(line: int, col: int) -> tuple[int, int]:  # the parser counts UTF-8 bytes
        return line, len(lines[line - 1].encode()[:col].decode(errors="ignore"))

    docs = {}  # start -> end of each docstring
    for node in ast.walk(ast.parse(source)):
        body = getattr(node, "body", None)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                             ast.AsyncFunctionDef)) and body \
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            d = body[0]
            docs[pos(d.lineno, d.col_offset)] = pos(d.end_lineno, d.end_col_offset)

    def text(start, end) -> str:  # the source between two token positions
        (l0, c0), (l1, c1) = start, end
        if l0 == l1:
            return lines[l0 - 1][c0:c1]
        return lines[l0 - 1][c0:] + "".join(lines[l0:l1 - 1]) + lines[l1 - 1][:c1]

    fstring = [getattr(tokenize, n, -1) for n in ("FSTRING_START", "FSTRING_END")]
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.ENDMARKER}
    marks = {tokenize.NEWLINE: "\n", tokenize.INDENT: "<indent>", tokenize.DEDENT: "<dedent>"}
    out: list[str] = []
    depth, opened, doc_end = 0, None, None
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        kind = tok.type
        if kind == fstring[0]:
            depth, opened = depth + 1, opened if depth else tok.start
            continue
        if depth:
            if kind == fstring[1]:
                depth -= 1
                if not depth:
                    out.append(text(opened, tok.end))
            continue
        if kind in skip:
            continue
        if kind == tokenize.STRING:
            doc_end = docs.get(tok.start, doc_end)
            if doc_end is not None and tok.start < doc_end:  # (a docstring's strings)
                continue
        doc_end = None
        out.append(marks.get(kind, tok.string))
    return " ".join(out)


def source_bytes(path: Path) -> bytes:
    """What of a numeric source file decides the code version: a Python file's code
    without comments and docstrings (:func:`_python_text`; a comment edit keeps the
    version, any code edit changes it), any other file (timing tables) byte for byte."""
    import tokenize

    data = path.read_bytes()
    if path.suffix != ".py":
        return data
    try:
        return _python_text(data.decode("utf-8")).encode()
    except (SyntaxError, UnicodeDecodeError, ValueError, tokenize.TokenError):
        return data  # not parsable: every byte counts


def source_hash(root: Path, parts=NUMERIC_SOURCES, extra=()) -> str:
    """SHA-256 (hex) of the numeric sources ``parts`` under ``root`` (each file's
    :func:`source_bytes`, by its path) and of the files ``extra``."""
    h = hashlib.sha256()
    for part in parts:
        p = root / part
        for f in sorted([*p.rglob("*.py"), *p.rglob("*.json")]) if p.is_dir() else [p]:
            if f.exists() and "__pycache__" not in f.parts:  # (sources, not caches)
                h.update(f.relative_to(root).as_posix().encode())
                h.update(source_bytes(f))
    for f in extra:
        if os.path.isfile(f):
            h.update(source_bytes(Path(f)))
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``<version>+<sha256 of the numeric source, 12 hex>``: part of every cell key, so a
    changed model, controller or simulator never serves a stale cached number (and a
    Dask worker running other code is detected). Comments and docstrings do not count
    (:func:`source_bytes`)."""
    from ..models.registry import plugin_files
    root = Path(__file__).resolve().parents[1]
    # plants registered from outside the package (TWRCTL_PLANTS) count too
    return f"{__version__}+{source_hash(root, NUMERIC_SOURCES, plugin_files())[:12]}"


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


#: a claim whose owner sent no heartbeat for this long is taken over
STALE_S = 30.0
HEARTBEAT_S = 5.0
HOST = socket.gethostname()


class CacheError(InputError):
    """The cache cannot be used at all (e.g. its folder is read-only)."""


def checksum(key: str, text: str) -> str:
    return hashlib.sha256(f"{key}\n{text}".encode()).hexdigest()


_SCHEMA = ("CREATE TABLE IF NOT EXISTS cells (key TEXT PRIMARY KEY, record TEXT NOT NULL, "
           "created REAL NOT NULL, checksum TEXT)",
           "CREATE TABLE IF NOT EXISTS damaged (key TEXT, record TEXT, reason TEXT, "
           "moved REAL)",
           "CREATE TABLE IF NOT EXISTS claims (key TEXT PRIMARY KEY, owner TEXT NOT NULL, "
           "pid INTEGER, host TEXT, heartbeat REAL NOT NULL)")


#: SQLite's primary result codes of a machine that cannot write now, never of a damaged
#: file: PERM, BUSY, LOCKED, READONLY, IOERR (e.g. ulimit -f), FULL (CANTOPEN is damage:
#: a folder where the file should be)
_NOT_DAMAGE = {3: "permission denied", 5: "", 6: "", 8: "the cache is read-only",
               10: "an I/O error: a file-size limit (ulimit -f) or a failing device",
               13: "the disk is full"}


def _is_damage(exc: sqlite3.Error) -> bool:
    """A database error that means the file is unusable (not a lock held by another run,
    not a full disk or a size limit: the file is whole, the machine cannot write now)."""
    text = str(exc).lower()
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None and code & 0xFF in _NOT_DAMAGE:
        return False
    return isinstance(exc, sqlite3.DatabaseError) and not (
        "locked" in text or "busy" in text)


def _machine_error(path: Path, exc: sqlite3.Error) -> Exception:
    """A database error that is not damage, as the error the command reports: a write the
    machine refused (exit 1, the cache unchanged) or another run's lock (CacheError)."""
    why = _NOT_DAMAGE.get((getattr(exc, "sqlite_errorcode", None) or 0) & 0xFF)
    if why:
        from ..io.guard.atomic import WriteError

        return WriteError(0, f"cache {path}: cannot write: {why} ({clip(exc, 80)}); the "
                             "cache is unchanged (every cell it held is kept)")
    return CacheError(f"cache {path}: {exc}")


class CellCache:
    """A key -> JSON record store in one SQLite file (WAL, one commit per batch), with
    checksums, damage recovery and claims (see the module's docstring)."""

    def __init__(self, directory: str | Path = DEFAULT_DIR, *,
                 report: Callable[[str], None] | None = None):
        self.path = Path(directory) / "cells.sqlite"
        self.report = report  # called once per kind of damage found
        self.reported: list[str] = []  # every damage message, in order
        self.damaged = 0  # records moved aside by this process
        self._told: set[str] = set()
        self.owner = f"{HOST}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CacheError(f"--cache {self.path.parent}: cannot create the folder: "
                             f"{exc.strerror}") from None
        self._db = None
        self._open()

    # ---------------------------------------------------------------- the file

    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, timeout=60, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=NORMAL")
            for stmt in _SCHEMA:
                db.execute(stmt)
            cols = [r[1] for r in db.execute("PRAGMA table_info(cells)")]
            if "checksum" not in cols:  # written by an older twrctl: no record verifies
                try:
                    db.execute("ALTER TABLE cells ADD COLUMN checksum TEXT")
                except sqlite3.OperationalError as exc:  # another run added it just now
                    if "duplicate column" not in str(exc):
                        raise
            ok = db.execute("PRAGMA quick_check").fetchone()
            if not ok or ok[0] != "ok":
                raise sqlite3.DatabaseError(f"quick_check: {ok[0] if ok else 'no answer'}")
        except BaseException:
            db.close()
            raise
        return db

    def _open(self) -> None:
        try:
            self._db = self._connect()
        except sqlite3.Error as exc:
            if not _is_damage(exc):
                raise _machine_error(self.path, exc) from None
            self._move_aside(exc)
            try:
                self._db = self._connect()
            except sqlite3.Error as exc2:
                raise CacheError(f"cache {self.path}: cannot start a new database: "
                                 f"{exc2}") from None

    def _move_aside(self, exc: BaseException) -> None:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        aside = self.path.with_name(f"{self.path.name}.damaged-{stamp}-{os.getpid()}")
        if self._db is not None:
            with contextlib.suppress(sqlite3.Error):
                self._db.close()
            self._db = None
        try:
            os.replace(self.path, aside)
        except FileNotFoundError:
            pass
        except OSError as err:
            raise CacheError(f"cache {self.path}: damaged ({clip(exc, 100)}) and cannot be "
                             f"moved aside: {err.strerror}") from None
        for ext in ("-wal", "-shm"):
            with contextlib.suppress(OSError):
                os.replace(f"{self.path}{ext}", f"{aside}{ext}")
        self._say(f"cache {self.path}: the database file is damaged ({clip(exc, 100)}); "
                  f"moved aside to {aside.name}, its cells will be recomputed", "file")

    def _say(self, message: str, kind: str) -> None:
        """Tell the user, once per kind of damage in this run (all are in ``reported``)."""
        self.reported.append(message)
        if self.report is not None and kind not in self._told:
            self._told.add(kind)
            self.report(message)

    def _run(self, fn: Callable[[sqlite3.Connection], Any]) -> Any:
        """``fn(db)``; a damaged file is moved aside once and ``fn`` retried on a new one."""
        try:
            return fn(self._db)
        except sqlite3.Error as exc:
            if not _is_damage(exc):
                raise _machine_error(self.path, exc) from None
            self._move_aside(exc)
            self._open()
            return fn(self._db)

    # ---------------------------------------------------------------- records

    def get(self, key: str, check: Callable[[dict], str | None] | None = None) -> dict | None:
        return self.get_many([key], check).get(key)

    def get_many(self, keys: Iterable[str],
                 check: Callable[[dict], str | None] | None = None) -> dict[str, dict]:
        """The intact records of ``keys``. A damaged one (not a JSON object, wrong
        checksum, or refused by ``check``, which returns what is wrong or None) is
        moved to the ``damaged`` table, reported, and left out (so it is recomputed)."""
        keys = list(dict.fromkeys(keys))
        rows: list[tuple[str, str, str | None]] = []

        def read(db):
            rows.clear()
            for i in range(0, len(keys), 500):
                chunk = keys[i:i + 500]
                q = (f"SELECT key, record, checksum FROM cells WHERE key IN "
                     f"({','.join('?' * len(chunk))})")
                rows.extend(db.execute(q, chunk))
        self._run(read)
        out: dict[str, dict] = {}
        bad: list[tuple[str, str, str]] = []
        for k, text, digest in rows:
            why = None
            rec = None
            if not isinstance(text, str):
                why = "not text"
            elif digest != checksum(k, text):
                why = "checksum mismatch (edited or damaged)" if digest else "no checksum"
            else:
                try:
                    rec = json.loads(text)
                except (ValueError, RecursionError):
                    why = "not JSON"
            if why is None and not (isinstance(rec, dict) and rec.get("status") == "ok"):
                why = "not a result record"
            if why is None and check is not None:
                why = check(rec)
            if why is None:
                out[k] = rec
            else:
                bad.append((k, text if isinstance(text, str) else repr(text), why))
        if bad:
            self._quarantine(bad)
        return out

    def _quarantine(self, bad: list[tuple[str, str, str]]) -> None:
        now = time.time()

        def move(db):
            with db:
                db.execute("BEGIN IMMEDIATE")
                db.executemany("INSERT INTO damaged VALUES (?, ?, ?, ?)",
                               [(k, t, why, now) for k, t, why in bad])
                db.executemany("DELETE FROM cells WHERE key = ?", [(k,) for k, _, _ in bad])
        self._run(move)
        self.damaged += len(bad)
        self._say(f"cache {self.path}: {len(bad)} damaged record(s) moved to its 'damaged' "
                  f"table and recomputed (first: {bad[0][2]})", "records")

    def put_many(self, items: Iterable[tuple[str, dict]]) -> int:
        """Store records (errors are skipped); one transaction, so all or nothing. The
        claims on the stored keys end with it."""
        rows = []
        for k, r in items:
            if r.get("status") != "ok":
                continue
            text = json.dumps(r, allow_nan=True)
            rows.append((k, text, time.time(), checksum(k, text)))
        if rows:
            def write(db):
                with db:
                    db.execute("BEGIN IMMEDIATE")
                    db.executemany("INSERT OR REPLACE INTO cells (key, record, created, "
                                   "checksum) VALUES (?, ?, ?, ?)", rows)
                    db.executemany("DELETE FROM claims WHERE key = ?",
                                   [(r[0],) for r in rows])
            self._run(write)
        return len(rows)

    def put(self, key: str, record: dict) -> bool:
        return self.put_many([(key, record)]) == 1

    def __len__(self) -> int:
        return int(self._run(lambda db: db.execute("SELECT COUNT(*) FROM cells").fetchone()[0]))

    # ---------------------------------------------------------------- claims

    def claim(self, keys: Iterable[str], limit: int | None = None) -> set[str]:
        """Claim (at most ``limit`` of) the keys that have no record and no live claim of
        another run; the keys this run now computes."""
        keys = list(dict.fromkeys(keys))
        now = time.time()
        mine: set[str] = set()

        def take(db):
            mine.clear()
            with db:
                db.execute("BEGIN IMMEDIATE")
                for i in range(0, len(keys), 500):
                    if limit is not None and len(mine) >= limit:
                        break
                    chunk = keys[i:i + 500]
                    marks = ",".join("?" * len(chunk))
                    done = {r[0] for r in db.execute(
                        f"SELECT key FROM cells WHERE key IN ({marks})", chunk)}
                    held = {r[0]: r[1:] for r in db.execute(
                        f"SELECT key, owner, pid, host, heartbeat FROM claims WHERE key IN "
                        f"({marks})", chunk)}
                    rows = []
                    for k in chunk:
                        if k in done or (limit is not None and len(mine) >= limit):
                            continue
                        c = held.get(k)
                        if c is None or c[0] == self.owner or self._stale(c, now):
                            rows.append((k, self.owner, os.getpid(), HOST, now))
                            mine.add(k)
                    db.executemany("INSERT OR REPLACE INTO claims VALUES (?, ?, ?, ?, ?)",
                                   rows)
        self._run(take)
        return mine

    @staticmethod
    def _stale(claim: tuple, now: float) -> bool:
        owner, pid, host, beat = claim
        if now - float(beat or 0) > STALE_S:
            return True
        return host == HOST and pid is not None and not pid_alive(int(pid))

    def release(self, keys: Iterable[str] | None = None) -> None:
        """End this run's claims on ``keys`` (default: all of them): done, failed or
        abandoned."""
        if keys is None:
            self._run(lambda db: db.execute("DELETE FROM claims WHERE owner = ?",
                                            (self.owner,)))
            return
        rows = [(k, self.owner) for k in keys]
        self._run(lambda db: db.executemany("DELETE FROM claims WHERE key = ? AND owner = ?",
                                            rows))

    def heartbeat(self, db: sqlite3.Connection | None = None) -> None:
        (db or self._db).execute("UPDATE claims SET heartbeat = ? WHERE owner = ?",
                                 (time.time(), self.owner))

    @contextlib.contextmanager
    def heartbeats(self, every: float = HEARTBEAT_S):
        """Keep this run's claims alive from a thread (its own connection) while the block
        runs; release them at the end, however it ends."""
        stop = threading.Event()

        def beat():
            try:
                db = sqlite3.connect(self.path, timeout=60, isolation_level=None)
            except sqlite3.Error:
                return
            try:
                while not stop.wait(every):
                    with contextlib.suppress(sqlite3.Error):
                        self.heartbeat(db)
            finally:
                db.close()
        th = threading.Thread(target=beat, name="twrctl-cache-heartbeat", daemon=True)
        th.start()
        try:
            yield self
        finally:
            stop.set()
            th.join(timeout=2)
            with contextlib.suppress(CacheError, sqlite3.Error):
                self.release()

    def close(self) -> None:
        if self._db is not None:
            self._db.close()
            self._db = None

    def __enter__(self) -> "CellCache":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class NoCache:
    """Stand-in when caching is switched off (``--no-cache``)."""

    path = None
    reported: list = []
    damaged = 0

    def get(self, key: str, check=None) -> None:
        return None

    def get_many(self, keys, check=None) -> dict:
        return {}

    def put_many(self, items) -> int:
        return 0

    def put(self, key, record) -> bool:
        return False

    def claim(self, keys, limit=None) -> set[str]:
        keys = list(keys)
        return set(keys if limit is None else keys[:limit])

    def release(self, keys=None) -> None:
        pass

    @contextlib.contextmanager
    def heartbeats(self, every: float = HEARTBEAT_S):
        yield self

    def __len__(self) -> int:
        return 0

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def share(cache, keys: Iterable[str], compute: Callable[[list[str]], None],
          found: Callable[[dict[str, dict]], None], *,
          check: Callable[[dict], str | None] | None = None, batch: int | None = None,
          poll: float = 0.25) -> int:
    """Compute the missing ``keys`` together with any other run on the same cache.

    ``compute(keys)`` computes and stores the cells this run claimed, ``batch`` at a time
    (so a run that starts later takes its share of the rest); ``found(records)``
    receives those another run finished meanwhile. A claim another run still holds is
    waited for; one whose owner died is taken over. Returns how many keys another run
    computed."""
    pending = list(dict.fromkeys(keys))
    shared = 0
    with cache.heartbeats():
        while pending:
            mine = cache.claim(pending, batch)
            if mine:
                try:
                    compute([k for k in pending if k in mine])
                finally:  # cells that ended in an error are not stored: free them
                    cache.release(mine)
                pending = [k for k in pending if k not in mine]
                continue
            # nothing left to claim: the rest is done or being done by other runs
            got = cache.get_many(pending, check)
            if got:
                shared += len(got)
                found(got)
                pending = [k for k in pending if k not in got]
            elif pending:
                time.sleep(poll)
    return shared


def open_cache(directory: str | Path | None = None, enabled: bool = True,
               report: Callable[[str], None] | None = None):
    """The cell cache at ``directory`` (default ``$TWRCTL_CACHE`` or results/.cache)."""
    if not enabled:
        return NoCache()
    directory = directory or os.environ.get("TWRCTL_CACHE") or DEFAULT_DIR
    return CellCache(directory, report=report)
