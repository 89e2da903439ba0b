"""The fast load of cached kernels (``twrctl/jit``): the same numbers, a real compile after.

Each check runs fresh processes on a filled numba cache, with the fast load (the
default under a tested numba) and with numba's standard load
(``TWRCTL_NUMBA_FAST_LOAD=0``), and compares fingerprints of every array a run
returns, for every compiled path: the exact loop with freezing, LQR, EKF and the soft
constraint, the robot's sampled loop, the iteration scheme, a gain table and a
controllability map.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import hashlib, json, sys
import numpy as np
from twrctl import jit
from twrctl.io.schema.scenario import load
from twrctl.sim.setup import problem_from_scenario
from twrctl.sim.engine import simulate

def digest(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        if a is not None:
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()[:16]

out = {"fast": jit.FAST}
for path, dur in (("scenarios/thesis/twr-ev3-freezing-A.yaml", 0.4),
                  ("scenarios/thesis/twr-ev3-lqr.yaml", 0.4),
                  ("scenarios/thesis/twr-ev3-freezing-ekf-A.yaml", 0.4),
                  ("scenarios/thesis/twr-ev3-freezing-A-soft-8v3.yaml", 0.4),
                  ("scenarios/robot/twr-ev3-freezing-A.yaml", 0.4),
                  ("scenarios/thesis/cartpole-iteration.yaml", 0.2)):
    sc = load(path, [f"simulation.duration={dur}", f"criterion.window={dur / 2}"])
    r = simulate(problem_from_scenario(sc, source=path))
    out[path] = [str(r.verdict.outcome), digest(r.x, r.u, r.K, r.xhat)]
from twrctl.api import build_table, controllability_map
t = build_table("scenarios/thesis/twr-ev3-freezing-A.yaml", x3="-10:10:3n", x4="-20:20:3n")
out["table"] = digest(t.gains)
m = controllability_map("scenarios/thesis/twr-ev3-freezing-A.yaml", x3="-30:30:3n", x4="-50:50:3n")
out["map"] = digest(m.data["rank"], m.data["sigma_ratio"])
# a compile after a fast load: numba refreshes its registries itself
from numba import njit
@njit
def f(a):
    return np.linalg.norm(np.sort(a)) + np.random.standard_normal() * 0.0
out["compiled after"] = float(f(np.array([3.0, 4.0])))
print(json.dumps(out))
"""


def _run(fast: str) -> dict:
    env = {**os.environ, "TWRCTL_NUMBA_FAST_LOAD": fast, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.splitlines()[-1])


def test_fast_load_gives_the_standard_loads_numbers():
    _run("1")  # fills the cache (compiles what is missing), then loads on the fast path
    fast, standard = _run("1"), _run("0")
    assert fast.pop("fast") is True and standard.pop("fast") is False
    assert fast == standard
    assert fast["compiled after"] == 5.0


def test_a_cached_load_skips_numbas_registry_start_up():
    """What the fast load saves, seen from outside: a warm run that loads its kernels
    from the cache never imports the registries a compile needs (numba's random
    generators, its cffi support); numba's standard load imports them all."""
    code = ("import sys\nfrom twrctl.io.schema.scenario import load\n"
            "from twrctl.sim.setup import problem_from_scenario\n"
            "from twrctl.sim.engine import simulate\n"
            "p = 'scenarios/thesis/twr-ev3-lqr.yaml'\n"
            "simulate(problem_from_scenario(load(p, ['simulation.duration=0.1', 'criterion.window=0.05']), source=p))\n"
            "print(sorted(m for m in ('numba.np.random.generator_methods',"
            " 'numba.core.typing.cffi_utils', 'numba.np.linalg') if m in sys.modules))\n")
    seen = {}
    for fast in ("1", "1", "0"):  # the first one may compile: a compile loads them
        env = {**os.environ, "TWRCTL_NUMBA_FAST_LOAD": fast, "PYTHONPATH": str(ROOT)}
        p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=900)
        assert p.returncode == 0, p.stderr[-3000:]
        seen[fast] = p.stdout.strip().splitlines()[-1]
    assert seen["1"] == "[]"
    assert "numba.np.random.generator_methods" in seen["0"]


def _save_many(path: str, tag: str, n: int) -> None:
    from numba.core.caching import IndexDataCacheFile

    import twrctl.jit  # noqa: F401  - the locked save
    f = IndexDataCacheFile(path, "f", "stamp")
    for i in range(n):
        f.save((tag, i), f"{tag}-{i}")


def test_concurrent_cache_saves_keep_every_entry_with_its_own_data(tmp_path):
    """Processes saving different entries of one function at once (a pool compiling,
    parallel tests) each keep their entries, each under its own data file."""
    import multiprocessing as mp

    from numba.core.caching import IndexDataCacheFile
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_save_many, args=(str(tmp_path), t, 30)) for t in "ab"]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    f = IndexDataCacheFile(str(tmp_path), "f", "stamp")
    for t in "ab":
        for i in range(30):
            assert f.load((t, i)) == f"{t}-{i}"


TRACKERS = r"""
import json, sys
import numpy as np
from twrctl.control import care as C, tracker as T
out = {}
for n in map(int, sys.argv[1:]):
    rng = np.random.default_rng(n)
    A, B, Q, R = rng.normal(size=(n, n)), rng.normal(size=(n, 1)), np.eye(n), np.eye(1)
    trk = T.new_tracker(n, Q)
    T.place(trk, C.care(A, B, Q, R))
    track = T.tracker(n)  # this size's closure alone (T.track compiles all three)
    status = [int(track(A + 1e-3 * k * np.eye(n), B @ B.T, Q, trk, 1e-10, 8))
              for k in range(20)]
    out[n] = [status, trk.P.tolist(), T.stats(trk)]
print(json.dumps(out))
"""


def _defined(nbc: Path) -> set[str]:
    """The functions a cached library defines (numba's data file: the library's state
    first, its object code and linkable bitcode in it)."""
    import pickle

    import numba  # noqa: F401  - LLVM initialised
    from llvmlite import binding as ll
    _, kind, (_, bitcode) = pickle.loads(nbc.read_bytes())[0]
    assert kind == "object"
    return {f.name for f in ll.parse_bitcode(bitcode).functions if not f.is_declaration}


def test_closure_variants_compiled_apart_keep_their_own_code_when_loaded_together(tmp_path):
    """Two processes compile the 4- and the 5-state CARE tracker (one closure, another n)
    into an empty cache: none of the factory's symbols is defined by both, and a process
    that loads both, in either order, gets each one's own numbers. With numba's
    per-process symbol counter (numba#10486) both compiles gave their functions the same
    names, and the tracker loaded second ran the first one's
    ``cond_bound``: the 5-state one a wrong cond(P), the 4-state one failing every step
    (5x5 loops over its 4x4 arrays, a heap overwrite: the suite's intermittent aborts)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "nb"), "PYTHONPATH": str(ROOT),
           "PYTHONHASHSEED": "0"}  # one compile order (numba walks sets) in every process

    def run(*sizes):
        p = subprocess.run([sys.executable, "-c", TRACKERS, *map(str, sizes)], env=env,
                           capture_output=True, text=True, timeout=900)
        assert p.returncode == 0, p.stderr[-3000:]
        return json.loads(p.stdout.splitlines()[-1])

    alone = {**run(4), **run(5)}  # each compiles its tracker
    assert all(st == [0] * 20 for st, _, _ in alone.values())
    four, five = (_defined(p) for p in sorted((tmp_path / "nb").rglob("*track_n*.nbc")))
    clash = [name for name in four & five if "_specialise" in name]  # the factory's code
    assert not clash, f"{len(clash)} of the factory's symbols defined by both libraries"
    assert run(4, 5) == alone  # both loaded from the cache
    assert run(5, 4) == alone
