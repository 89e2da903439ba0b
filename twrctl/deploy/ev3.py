"""``twrctl deploy ev3 VERB``: a gain table and the on-robot program to an ev3dev brick.

On the brick, under the deploy folder (default ``~/twrctl``)::

    versions/<UTC time>-<sha8>/  twrbalance.py (755), controller.py, ev3io.py, lut.py,
                                 table.json, config.json, VERSION.json, SHA256SUMS
    current  -> versions/<id>    what ``run`` starts
    previous -> versions/<id>    what ``rollback`` returns to
    logs/                        run logs (``latest`` -> the newest), twrbalance.pid
    probe/                       probe.py with the modules it reuses (``probe``)
    brick-profile.json           what the probe measured (copied to the host)

A deploy uploads into ``versions/.incoming-<id>``, checks every file by
sha256 on the brick and runs the program's own ``--check`` with the brick's
Python, renames the folder into place and only then switches ``current``
(one atomic rename). A failure at any step leaves ``current`` as it was.
``run`` starts ``current`` with brickrun and a heartbeat, and tells a run
ended by brickrun's stop button (SIGKILL) from the program's own exit codes.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.resources
import json
import posixpath
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .. import __version__
from . import DeployError

PROGRAM = "twrbalance.py"
MODULES = ("twrbalance.py", "controller.py", "ev3io.py", "lut.py")
# the on-brick program's runtimes: the Python program (the default) or its C port (one
# static ARM binary, built from twrctl/deploy/robot/c by twrctl.deploy.cruntime)
RUNTIMES = ("python", "c")
C_PROGRAM = "twrbalance"
PROGRAMS = {"python": PROGRAM, "c": C_PROGRAM}
PROBE = "probe.py"  # sent by `probe` with MODULES (it reuses them), not with a table
PROFILE_NAME = "brick-profile.json"
STOP_BUTTON_TEXT = "Program ended by stop button"  # brickrun >= 1.2.1 (src/brickrun.vala)
OLD_SIGNAL_TEXT = "Remote process ended due to signal"  # brickrun < 1.2.1, exit 1
SUMS = "SHA256SUMS"
EV3_MAX_VOLTS = 10.0  # 6 AA cells or the 7.4 V pack: a higher vmax was not designed for it
PLANT_MOTOR = "ev3-large"
Progress = Callable[[str], None]


def robot(name: str):
    """A module of the on-robot program (pure stdlib; importable on the host too)."""
    return importlib.import_module(f"{__package__}.robot.{name}")


def exit_meaning(rc: int) -> str:
    return robot("twrbalance").EXIT_MEANING.get(rc, f"exit code {rc}")


# ------------------------------------------------------------------ what is sent

@dataclass(frozen=True)
class File:
    name: str
    data: bytes
    mode: int

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


def as_file(name: str, data: bytes) -> File:
    """LF line endings; mode 755 for a script (``#!``), else 644."""
    data = data.replace(b"\r\n", b"\n")
    return File(name, data, 0o755 if data.startswith(b"#!") else 0o644)


def program_files(names=MODULES) -> list[File]:
    pkg = importlib.resources.files(f"{__package__}.robot")
    return [as_file(n, (pkg / n).read_bytes()) for n in names]


def robot_table(doc: dict, source: str):
    """The table as the robot will read it (same code), or DeployError naming the field."""
    lut = robot("lut")
    try:
        table = lut.Table(doc, source)
    except lut.TableError as exc:
        raise DeployError(str(exc)) from None
    if table.vmax > EV3_MAX_VOLTS:
        raise DeployError(f"{source}: vmax: the table saturates at {table.vmax:g} V, but the "
                          f"EV3's battery gives at most about {EV3_MAX_VOLTS:g} V: it was "
                          "designed for other motors")
    return table


def check_config(settings: dict) -> dict:
    tb = robot("twrbalance")
    try:
        return tb.check_config(settings, "robot settings")
    except tb.Stop as exc:
        raise DeployError(exc.message) from None


@dataclass
class Bundle:
    version: str
    files: list[File]
    table: dict  # summary of the table (robot lut.Table.summary())
    content_sha256: str
    runtime: str = "python"

    @property
    def program(self) -> str:
        return PROGRAMS[self.runtime]

    @property
    def sums(self) -> File:
        text = "".join(f"{f.sha256}  {f.name}\n" for f in sorted(self.files,
                                                                   key=lambda f: f.name))
        return File(SUMS, text.encode(), 0o644)

    @property
    def all_files(self) -> list[File]:
        return self.files + [self.sums]

    @property
    def size(self) -> int:
        return sum(len(f.data) for f in self.all_files)


def runtime_files(runtime: str = "python") -> list[File]:
    """The program of a runtime: the Python modules, or the C binary (built if missing;
    DeployError if there is no cross compiler)."""
    if runtime not in RUNTIMES:
        raise DeployError(f"--runtime: expected one of {', '.join(RUNTIMES)}, got {runtime!r}")
    if runtime == "python":
        return program_files()
    from .cruntime import build

    return [File(C_PROGRAM, build().data, 0o755)]


def make_bundle(table_doc: dict, settings: dict, source: str, now: float | None = None,
                runtime: str = "python") -> Bundle:
    """Program + table + config (+ VERSION.json); the version id is UTC time (ms) + content
    hash; ``runtime``: python (the modules) or c (the binary)."""
    table = robot_table(table_doc, source)
    cfg = check_config(settings)
    files = runtime_files(runtime) + [
        as_file("table.json", (json.dumps(table_doc, separators=(",", ":")) + "\n").encode()),
        as_file("config.json", (json.dumps(cfg, indent=1, sort_keys=True) + "\n").encode())]
    content = hashlib.sha256("".join(f"{f.sha256} {f.name}\n" for f in files).encode())
    content_sha = content.hexdigest()
    now = time.time() if now is None else now
    # millisecond stamp: versions made within one second still sort in the order made
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(now)) + ".%03dZ" % (int(now * 1000) % 1000)
    version = f"{stamp}-{content_sha[:8]}"
    meta = {"version": version, "created_utc": stamp, "twrctl_version": __version__,
            "source": source, "table_sha256": table.sha256, "content_sha256": content_sha,
            "runtime": runtime, "program": PROGRAMS[runtime]}
    files.append(as_file("VERSION.json", (json.dumps(meta, indent=1) + "\n").encode()))
    return Bundle(version, files, table.summary(), content_sha, runtime)


# ------------------------------------------------------------------ where it goes

@dataclass(frozen=True)
class Layout:
    root: str  # absolute path on the brick

    @property
    def versions(self) -> str:
        return posixpath.join(self.root, "versions")

    @property
    def current(self) -> str:
        return posixpath.join(self.root, "current")

    @property
    def previous(self) -> str:
        return posixpath.join(self.root, "previous")

    @property
    def logs(self) -> str:
        return posixpath.join(self.root, "logs")

    @property
    def pidfile(self) -> str:
        return posixpath.join(self.logs, "twrbalance.pid")

    @property
    def probe(self) -> str:
        return posixpath.join(self.root, "probe")

    def version(self, vid: str) -> str:
        return posixpath.join(self.versions, vid)

    def incoming(self, vid: str) -> str:
        return posixpath.join(self.versions, f".incoming-{vid}")

    @staticmethod
    def link_target(vid: str) -> str:
        return posixpath.join("versions", vid)


def resolve_root(home: str, folder: str) -> str:
    """The deploy folder as an absolute path (relative ones are under the login's home)."""
    return posixpath.normpath(folder if folder.startswith("/") else posixpath.join(home, folder))


def plan(bundle: Bundle, layout: Layout, target: str) -> list[str]:
    """What a deploy would do, line by line (for push --dry-run)."""
    inc = layout.incoming(bundle.version)
    lines = [f"connect to {target}", f"create {layout.versions} and {layout.logs} if missing",
             f"upload {len(bundle.all_files)} files ({bundle.size:,} bytes) to {inc}:"]
    lines += [f"  {f.name:<14} {len(f.data):>8,} B  mode {f.mode:o}  sha256 {f.sha256[:16]}"
              for f in bundle.all_files]
    lines += [f"verify on the brick: sha256sum -c {SUMS}; {check_command(bundle.program)}",
              f"rename to {layout.version(bundle.version)}",
              f"previous -> the version current points to now (kept for rollback)",
              f"current -> {layout.link_target(bundle.version)} (atomic rename)"]
    return lines


# ------------------------------------------------------------------ remote steps

def _vid(link: str | None) -> str | None:
    return posixpath.basename(link.rstrip("/")) if link else None


@dataclass
class Report:
    version: str
    previous: str | None
    unchanged: bool = False
    removed: list[str] = field(default_factory=list)
    checked: dict = field(default_factory=dict)


def _free_kib(sess, path: str) -> int | None:
    res = sess.run(f"df -Pk {shlex.quote(path)}", timeout=30)
    lines = res.out.strip().splitlines()
    if res.rc != 0 or len(lines) < 2:
        return None
    try:
        return int(lines[-1].split()[3])
    except (IndexError, ValueError):
        return None


def read_version(sess, folder: str) -> dict | None:
    try:
        return json.loads(sess.read_bytes(posixpath.join(folder, "VERSION.json")))
    except (DeployError, ValueError):
        return None


_CHECKED = "--- sums ok ---"


# a stand-in brick's CPU emulator (the tests' loopback brick on x86 runs the ARM binary
# under qemu-arm); unset on a brick, where the binary runs as it is
BRICK_EXEC_ENV = "TWRCTL_BRICK_EXEC"


def check_command(program: str) -> str:
    if program.endswith(".py"):
        return f"python3 {program} --check"
    return f"${{{BRICK_EXEC_ENV}-}} ./{program} --check"


def program_in(sess, folder: str) -> str:
    """The program a version folder holds: twrbalance.py (Python) or twrbalance (C)."""
    return C_PROGRAM if sess.mode(posixpath.join(folder, C_PROGRAM)) is not None else PROGRAM


def verify(sess, folder: str, bundle: Bundle | None = None) -> dict:
    """Checksums and the program's own --check, run on the brick; returns its summary."""
    program = bundle.program if bundle is not None else program_in(sess, folder)
    if bundle is not None:
        mode = sess.mode(posixpath.join(folder, program))
        if mode is None or mode & 0o777 != 0o755:
            raise DeployError(f"{program} on the brick has mode {oct((mode or 0) & 0o777)}, "
                              "not 755")
    res = sess.run(f"cd {shlex.quote(folder)} && sha256sum -c --quiet {SUMS} && "
                   f"echo '{_CHECKED}' && {check_command(program)}", timeout=120)
    out = res.out.strip().splitlines()
    if _CHECKED not in out:
        bad = [ln for ln in (res.out + res.err).splitlines() if ln.strip()]
        raise DeployError(f"checksum check on the brick failed in {folder}: "
                          + ("; ".join(bad[:5]) or f"exit {res.rc}"))
    if res.rc == 127:
        raise DeployError("python3 not found on the brick (is this ev3dev?)" if
                          program.endswith(".py") else f"{program} could not be started on "
                          "the brick (exit 127)")
    try:
        summary = json.loads(out[-1])
    except ValueError:
        raise DeployError(f"the program's self-check failed on the brick (exit {res.rc}): "
                          f"{res.err.strip() or out[-1]}") from None
    if bundle is not None and summary["table"]["sha256"] != bundle.table["sha256"]:
        raise DeployError("the brick reads a different table than the one sent "
                          f"({summary['table']['sha256'][:12]} vs "
                          f"{bundle.table['sha256'][:12]})")
    return summary


def runtime_label(checked: dict) -> str:
    """Which runtime answered a --check: "Python 3.5.3" or "C runtime 1"."""
    if checked.get("runtime") == "c":
        return f"C runtime {checked.get('c_runtime_version')}"
    return f"Python {checked.get('python')}"


def deploy(sess, bundle: Bundle, layout: Layout, keep: int = 5,
           progress: Progress | None = None) -> Report:
    """Upload, verify, switch ``current``; the old current becomes ``previous``."""
    say = progress or (lambda msg: None)
    sess.mkdir_p(layout.versions)
    sess.mkdir_p(layout.logs)
    cur = _vid(sess.readlink(layout.current))
    if cur and (read_version(sess, layout.version(cur)) or {}).get(
            "content_sha256") == bundle.content_sha256:
        say(f"{cur} on the brick is identical: nothing to upload")
        return Report(cur, _vid(sess.readlink(layout.previous)), unchanged=True)
    free = _free_kib(sess, layout.versions)
    need = bundle.size // 1024 + 256
    if free is not None and free < need:
        raise DeployError(f"not enough space on the brick: {free:,} KiB free in "
                          f"{layout.versions}, the upload needs about {need:,} KiB; "
                          "delete old logs or versions")
    vid = bundle.version
    final = layout.version(vid)
    if sess.mode(final) is not None:
        vid = f"{vid}-{int(time.time() * 1000) % 100000:05d}"
        final = layout.version(vid)
    inc = layout.incoming(vid)
    try:
        if sess.mode(inc) is not None:
            sess.remove_tree(inc)
        sess.mkdir_p(inc)
        for f in bundle.all_files:
            sess.put_bytes(f.data, posixpath.join(inc, f.name), f.mode)
            say(f"uploaded {f.name} ({len(f.data):,} B)")
        checked = verify(sess, inc, bundle)
        say(f"verified on the brick ({runtime_label(checked)}, table "
            f"{checked['table']['sha256'][:12]})")
        sess.rename(inc, final)
    except BaseException:
        try:  # best effort: the connection may be gone
            sess.remove_tree(inc)
        except Exception:
            pass
        raise
    if cur:
        sess.link(Layout.link_target(cur), layout.previous)
    sess.link(Layout.link_target(vid), layout.current)
    say(f"current -> {vid}" + (f" (previous: {cur})" if cur else ""))
    removed = prune(sess, layout, keep)
    return Report(vid, cur, removed=removed, checked=checked)


def versions(sess, layout: Layout) -> list[str]:
    return [v for v in sess.listdir(layout.versions) if not v.startswith(".")]


def prune(sess, layout: Layout, keep: int) -> list[str]:
    """Remove all but the newest ``keep`` versions (never current or previous) and leftovers
    of failed uploads."""
    protect = {_vid(sess.readlink(layout.current)), _vid(sess.readlink(layout.previous))}
    names = sess.listdir(layout.versions)
    done = [v for v in names if not v.startswith(".")]
    stale = [v for v in names if v.startswith(".incoming-")]
    old = [v for v in done[:max(0, len(done) - keep)] if v not in protect]
    if old or stale:
        sess.remove_tree(*[layout.version(v) for v in old + stale])
    return old


def rollback(sess, layout: Layout, progress: Progress | None = None) -> tuple[str | None, str]:
    """current -> previous (checked first); previous -> the next older version, if any."""
    say = progress or (lambda msg: None)
    cur = _vid(sess.readlink(layout.current))
    prev = _vid(sess.readlink(layout.previous))
    if not prev:
        raise DeployError(f"no previous version in {layout.root} to roll back to"
                          + (f" (current: {cur})" if cur else " (nothing deployed)"))
    if not sess.is_dir(layout.version(prev)):
        raise DeployError(f"the previous version {prev} is missing on the brick")
    verify(sess, layout.version(prev))
    sess.link(Layout.link_target(prev), layout.current)
    older = [v for v in versions(sess, layout) if v < prev and v != cur]
    if older:
        sess.link(Layout.link_target(older[-1]), layout.previous)
    else:
        sess.remove(layout.previous)
    say(f"current -> {prev} (was {cur}); previous -> {older[-1] if older else 'none'}")
    return cur, prev


def _pid_state(sess, layout: Layout) -> tuple[str, int | None]:
    """("running" | "stale" | "none", pid): a pid file counts only if its process is alive
    and is twrbalance.py or the C runtime's twrbalance (its /proc/PID/cmdline says so)."""
    q = shlex.quote(layout.pidfile)
    res = sess.run(f'p=$(cat {q} 2>/dev/null); case "$p" in ""|*[!0-9]*) echo none; exit;; '
                   f'esac; if tr "\\000" "\\n" < /proc/$p/cmdline 2>/dev/null | '
                   f'grep -qE "(^|/){C_PROGRAM}(\\.py)?$"; then echo "running $p"; '
                   f'else echo "stale $p"; fi',
                   timeout=30)
    words = res.out.split()
    if len(words) == 2 and words[0] in ("running", "stale") and words[1].isdigit():
        return words[0], int(words[1])
    return "none", None


def status(sess, layout: Layout) -> dict:
    state, pid = _pid_state(sess, layout)
    return {"root": layout.root, "current": _vid(sess.readlink(layout.current)),
            "previous": _vid(sess.readlink(layout.previous)),
            "versions": versions(sess, layout),
            "latest_log": sess.readlink(posixpath.join(layout.logs, "latest")),
            "running_pid": pid if state == "running" else None,
            "stale_pid": pid if state == "stale" else None}


# ------------------------------------------------------------------ run, stop, logs

def run_command(layout: Layout, folder: str, args: list[str], program: str = PROGRAM) -> str:
    extra = "".join(" " + shlex.quote(a) for a in args)
    return (f"brickrun -r --directory={shlex.quote(folder)} -- ./{program}{extra}")


@dataclass
class RunOutcome:
    rc: int
    output: str

    @property
    def stop_button(self) -> bool:
        """Ended by the brick's stop (back) button: brickrun SIGKILLed the program."""
        return STOP_BUTTON_TEXT in self.output

    @property
    def old_brickrun_signal(self) -> bool:
        """brickrun before 1.2.1 says this (exit 1) for a program a signal ended: its stop
        button, or a kill from elsewhere."""
        return OLD_SIGNAL_TEXT in self.output

    @property
    def meaning(self) -> str:
        if self.stop_button:
            return ("stopped by the brick's stop (back) button: brickrun killed the program "
                    "(SIGKILL: no handler runs, the log has no stop line) and reset the motors")
        if self.old_brickrun_signal:
            return ("killed by a signal, the brick's stop (back) button most likely (brickrun "
                    "before 1.2.1 says 'Remote process ended due to signal' and exits 1): no "
                    "handler ran, the log has no stop line; brickrun reset the motors")
        if self.rc in (137, -9):
            return "killed (SIGKILL): nothing stopped the motors"
        return exit_meaning(self.rc)

    @property
    def ok(self) -> bool:
        """Ended as asked: on request, after its duration, or by the stop button (which
        older brickruns report as a signal, exit 1)."""
        return self.rc == 0 or self.stop_button or self.old_brickrun_signal


def beat_interval(link_timeout: float) -> float:
    """How often the host sends its sign of life [s]: four times per link timeout, at
    least every 0.25 s."""
    return min(0.25, link_timeout / 4.0)


def run(sess, layout: Layout, args: list[str], on_output=None,
        timeout: float = float("inf"), link_timeout: float | None = 1.0,
        silence: float | None = None, realtime: bool = False) -> RunOutcome:
    """Start the current version with brickrun and wait for it.

    ``link_timeout`` [s]: the program stops its motors when it has not heard from the host
    for this long (the host sends a line every :func:`beat_interval`); ``silence`` [s]:
    the host gives up (DeployError) when the brick has been silent this long (the program
    prints a live line every half second)."""
    cur = _vid(sess.readlink(layout.current))
    if not cur:
        raise DeployError(f"nothing deployed in {layout.root}: deploy a table first")
    if link_timeout is not None:
        args = list(args) + ["--link-timeout", f"{link_timeout:g}"]
    folder = layout.version(cur)
    program = program_in(sess, folder)
    if realtime:  # SCHED_FIFO + mlockall: the C runtime's option
        if program != C_PROGRAM:
            raise DeployError("--realtime runs the C runtime's loop under SCHED_FIFO: the "
                              f"current version ({cur}) is the Python program; deploy with "
                              "--runtime c")
        args = list(args) + ["--realtime"]
    seen = []

    def tee(stream, text):
        seen.append(text)
        if on_output:
            on_output(stream, text)

    res = sess.run("command -v brickrun >/dev/null || exit 127; "
                   + run_command(layout, folder, args, program), timeout=timeout,
                   on_output=tee, silence=silence,
                   heartbeat=beat_interval(link_timeout) if link_timeout else None)
    if res.rc == 127:
        raise DeployError("brickrun not found on the brick (is this ev3dev stretch?)")
    return RunOutcome(res.rc, "".join(seen))


def run_detached(sess, layout: Layout, args: list[str]) -> None:
    """Start the current version with ``--detached`` and return: it runs with no host
    (until the stop button, its --duration or a fault), its output to nothing (the log
    on the brick keeps every loop)."""
    cur = _vid(sess.readlink(layout.current))
    if not cur:
        raise DeployError(f"nothing deployed in {layout.root}: deploy a table first")
    folder = layout.version(cur)
    cmd = run_command(layout, folder, list(args) + ["--detached"], program_in(sess, folder))
    res = sess.run("command -v brickrun >/dev/null || exit 127; command -v setsid "
                   ">/dev/null || exit 126; setsid nohup " + cmd
                   + " </dev/null >/dev/null 2>&1 &", timeout=30)
    if res.rc == 127:
        raise DeployError("brickrun not found on the brick (is this ev3dev stretch?)")
    if res.rc != 0:
        raise DeployError(f"could not start the detached run (exit {res.rc}): "
                          f"{(res.err or res.out).strip()[-300:]}")


def stop(sess, layout: Layout) -> str:
    """SIGINT to a running controller (it stops its motors): "stopped", "none" or "stale"
    (a pid file whose process is gone or is not twrbalance: nothing is signalled)."""
    state, pid = _pid_state(sess, layout)
    if state != "running":
        return state
    res = sess.run(f"kill -INT {pid}", timeout=30)
    return "stopped" if res.rc == 0 else "none"


def probe(sess, layout: Layout, args: list[str], on_output=None,
          timeout: float = 600.0, runtime: str = "python", realtime: bool = False) -> bytes:
    """Upload the probe (with the program it reuses) to <dir>/probe, run it with brickrun,
    return the brick profile it wrote; ``runtime`` c: the loop timed is the C runtime's
    (its binary is uploaded beside the probe, which runs its --time-loop)."""
    folder = layout.probe
    sess.mkdir_p(folder)
    files = program_files(MODULES + (PROBE,))
    if runtime != "python":
        files += runtime_files(runtime)
        args = ["--runtime-binary", f"./{C_PROGRAM}"] + (["--realtime"] if realtime else []) \
            + list(args)
    elif realtime:
        raise DeployError("--realtime is the C runtime's: probe with --runtime c")
    for f in files:
        sess.put_bytes(f.data, posixpath.join(folder, f.name), f.mode)
    out = posixpath.join(layout.root, PROFILE_NAME)
    sess.remove(out)
    res = sess.run("command -v brickrun >/dev/null || exit 127; "
                   + run_command(layout, folder, ["--out", out] + list(args), PROBE),
                   timeout=timeout, on_output=on_output)
    if res.rc == 127:
        raise DeployError("brickrun not found on the brick (is this ev3dev stretch?)")
    if res.rc != 0:
        last = [ln for ln in (res.out + res.err).splitlines() if ln.startswith("probe: ")]
        raise DeployError(f"the probe failed on the brick (exit {res.rc}): "
                          + (last[-1][len("probe: "):] if last else res.err.strip()[-300:]))
    return sess.read_bytes(out)


def fetch_table(sess, layout: Layout, log, local_log: Path) -> Path:
    """The table the logged run used (its version folder on the brick), saved beside the
    local log as ``<log>.table.json``."""
    from ..io.guard.atomic import write_bytes

    folder = log.header.get("folder")
    if not folder:
        raise DeployError(f"{local_log}: the log does not say which version ran")
    local = Path(local_log).with_suffix(".table.json")
    write_bytes(local, sess.read_bytes(posixpath.join(folder, "table.json")))
    return local


def fetch_log(sess, layout: Layout, dest: Path, name: str | None = None) -> Path:
    """Copy a run log (default: the latest) to ``dest`` (a folder); returns the local path."""
    from ..io.guard.atomic import write_bytes

    name = name or sess.readlink(posixpath.join(layout.logs, "latest"))
    if not name:
        raise DeployError(f"no run log in {layout.logs} yet: run the program first (`run`)")
    local = Path(dest) / posixpath.basename(name)
    write_bytes(local, sess.read_bytes(posixpath.join(layout.logs, posixpath.basename(name))))
    return local
