"""A corpus of bad inputs for every command, and the rule each must meet.

Used by ``tests/test_bad_input.py`` (every case, in process) and by
``benchmarks/bad_inputs.py`` (the figures of the table of docs/guide/bad-input.md).
Each case is one command line, run in process with typer's runner in a fresh working
folder; the rule for ``expect="refused"``: exit code 2, exactly
one line on stderr that starts with ``error:``, at most 700 characters, no
traceback, and no file written anywhere in the working folder. For
``expect="any"`` (mutations that may well be valid) a normal run (exit 0) is
also fine, but never a traceback.
"""
from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import h5py
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
BASE = THESIS / "twr-ev3-freezing-A.yaml"
ROBOT = ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml"
STUDY_BASE = ROOT / "studies" / "bases" / "twr-ev3.yaml"
#: a fast, valid run of the base scenario (1.5 s of simulated time)
FAST = ["--set", "simulation.duration=1.5"]
MAX_LINE = 700


@dataclass
class Case:
    cls: str  # the class of bad input (a row of docs/guide/bad-input.md's table)
    label: str
    argv: list[str]
    expect: str = "refused"  # "refused" | "any"


@dataclass
class Outcome:
    ok: bool
    code: int
    line: str
    why: str = ""


def snapshot(folder: Path) -> dict[str, float]:
    out = {}
    for dirpath, dirnames, files in os.walk(folder):
        for name in files + dirnames:
            p = Path(dirpath) / name
            try:
                out[str(p)] = os.lstat(p).st_mtime_ns
            except OSError:
                pass
    return out


def judge(case: Case, code: int, stderr: str, before: dict, after: dict) -> Outcome:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    line = lines[-1] if lines else ""
    if "Traceback" in stderr:
        return Outcome(False, code, line, "traceback")
    if case.expect == "any" and code == 0:
        return Outcome(True, code, line)
    if code != 2:
        return Outcome(False, code, line, f"exit code {code}")
    if len(lines) != 1 or not lines[0].startswith("error:"):
        return Outcome(False, code, line, f"{len(lines)} stderr lines")
    if len(lines[0]) > MAX_LINE:
        return Outcome(False, code, line[:200], f"a {len(lines[0])}-character line")
    written = sorted(set(after) - set(before))
    changed = sorted(k for k in before if k in after and after[k] != before[k])
    if written or changed:
        return Outcome(False, code, line, f"wrote {(written + changed)[:3]}")
    return Outcome(True, code, line)


def run_case(case: Case, work: Path, invoke: Callable[[list[str]], tuple[int, str]]) -> Outcome:
    """Run one case in ``work`` (the cwd) with ``invoke(argv) -> (exit code, stderr)``."""
    before = snapshot(work)
    code, err = invoke(case.argv)
    return judge(case, code, err, before, snapshot(work))


def cli_invoke(argv: list[str]) -> tuple[int, str]:
    """typer's runner over the real app (stderr apart); exit code and stderr."""
    from typer.testing import CliRunner

    from twrctl.cli.main import app

    r = CliRunner().invoke(app, argv)
    err = r.stderr
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        import traceback
        err += "".join(traceback.format_exception(r.exception))
    return r.exit_code, err


# ------------------------------------------------------------------ building the corpus

def _float_leaves(d, prefix=""):
    """Dotted paths of the float fields of a resolved scenario (lists: their first entry)."""
    out = []
    for k, v in d.items():
        p = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _float_leaves(v, p + ".")
        elif isinstance(v, float):
            out.append((p, None))
        elif isinstance(v, list) and v and all(isinstance(x, float) for x in v):
            out.append((p, v))
    return out


def _bomb(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + f"\nname: *a{levels - 1}\n"


def _write_trace_like(p: Path, *, system="twr", n=50, lengths=None, string=False,
                      huge=False, scenario: str | None = "name: x\n", no_time=False):
    with h5py.File(p, "w") as h5:
        h5.attrs["system"] = system
        if scenario is not None:
            h5.attrs["scenario"] = scenario
        if huge == "all":
            n = 2 ** 31
            h5.create_dataset("time", shape=(n,), dtype="f8", chunks=(1 << 16,))
        elif not no_time:
            h5.create_dataset("time", data=np.linspace(0, 1, n))
        g = h5.create_group("states")
        for j, name in enumerate(["wheel_angle", "wheel_rate", "pitch", "pitch_rate",
                                  "wheel_integral"]):
            m = (lengths or {}).get(name, n)
            if huge == "all":
                g.create_dataset(name, shape=(n,), dtype="f8", chunks=(1 << 16,))
            elif huge and name == "pitch":
                g.create_dataset(name, shape=(2 ** 34,), dtype="f8", chunks=(1 << 16,))
            elif string and name == "pitch":
                g.create_dataset(name, data=np.array(["a"] * m, dtype=object),
                                 dtype=h5py.string_dtype())
            else:
                g.create_dataset(name, data=np.zeros(m))
        gi = h5.create_group("inputs")
        for name, shape in (("commanded", (n, 2)), ("applied", (n, 2)), ("K", (n, 2, 5))):
            grp = h5.require_group("gains" if name == "K" else "inputs")
            if huge == "all":
                grp.create_dataset(name, shape=shape, dtype="f8", chunks=(1 << 14,) + shape[1:])
            else:
                grp.create_dataset(name, data=np.zeros(shape))


def build(work: Path) -> list[Case]:
    """Create the input files under ``work/in`` and return every case (outputs would go to
    ``work/out``, which must stay empty)."""
    from twrctl.io.schema.scenario import load, resolved_dict

    inp = work / "in"
    inp.mkdir(parents=True, exist_ok=True)
    out = work / "out"
    out.mkdir(exist_ok=True)
    base_text = BASE.read_text()
    cases: list[Case] = []

    def f(name: str, data: bytes | str) -> str:
        p = inp / name
        p.write_bytes(data.encode() if isinstance(data, str) else data)
        return str(p)

    o = str(out / "x.h5")

    # ---- encoding and YAML structure: every YAML a user gives (scenario, study, its base)
    study = {"name": "corpus study", "base": str(STUDY_BASE),
             "set": {"controller.kind": "lqr", "simulation.duration": 1.5},
             "compute": {"kind": "simulate", "value": "peak_pitch_deg"},
             "axes": [{"path": "saturation.vmax", "values": [8.3, 12]}]}
    study_text = yaml.safe_dump(study, sort_keys=False)
    texts = {"scenario": base_text, "study": study_text}
    variants = {
        "latin-1": lambda t: t.replace("name: ", "name: café ", 1).encode("latin-1"),
        "utf-16": lambda t: t.encode("utf-16"),
        "utf-16-be": lambda t: t.encode("utf-16-be"),
        "utf-32": lambda t: t.encode("utf-32"),
        "binary": lambda t: bytes(range(256)) * 4,
        "nul byte": lambda t: t.encode() + b"\x00",
        "deep list": lambda t: ("x: " + "[" * 5000 + "]" * 5000 + "\n" + t).encode(),
        "deep map": lambda t: ("x:\n" + "".join(" " * i + f"k{i}:\n" for i in range(1, 300))
                               + " " * 300 + "v: 1\n" + t).encode(),
        "deep flow map": lambda t: ("x: " + "{a: " * 2000 + "1" + "}" * 2000 + "\n" + t).encode(),
        "alias bomb": lambda t: _bomb().encode(),
        "alias bomb, small": lambda t: (t + "\n" + _bomb(7).replace("name:", "descr:")).encode(),
        "recursive alias": lambda t: b"a: &a [*a]\n" + t.encode(),
        "duplicate top key": lambda t: (t + "\nname: again\n").encode(),
        "duplicate nested key": lambda t: t.replace("plant:\n", "plant:\n  system: twr\n", 1)
        .encode() if "plant:\n" in t else (t.replace("compute:", "compute: {}\ncompute:", 1)
                                           .encode()),
        "empty": lambda t: b"",
        "only a comment": lambda t: b"# nothing\n",
        "a list": lambda t: b"- 1\n- 2\n",
        "a scalar": lambda t: b"42\n",
        "not YAML": lambda t: b"name: [unclosed\n",
        "tab indentation": lambda t: b"name: x\nplant:\n\tsystem: twr\n",
        "python tag": lambda t: b"name: !!python/object/apply:os.system ['true']\n",
        "5000-digit int": lambda t: (t + "\nx: " + "9" * 5000 + "\n").encode(),
        "huge file": lambda t: t.encode() + b"#" * (5 * 1024 * 1024),
        "undefined alias": lambda t: (t + "\nx: *nowhere\n").encode(),
    }
    for what, text in texts.items():
        for vname, make in variants.items():
            p = f(f"{what}-{vname.replace(' ', '_')}.yaml", make(text))
            argv = (["simulate", p, "-o", o] if what == "scenario"
                    else ["study", p, "-o", str(out / "st"), "--cache", str(out / "c")])
            cases.append(Case("YAML and encoding", f"{what}: {vname}", argv))
    # a study whose base is damaged
    for vname in ("utf-16", "alias bomb", "duplicate top key", "binary"):
        bp = f(f"base-{vname.replace(' ', '_')}.yaml", variants[vname](base_text))
        sp = f(f"study-with-base-{vname.replace(' ', '_')}.yaml",
               yaml.safe_dump({**study, "base": bp}))
        cases.append(Case("YAML and encoding", f"study base: {vname}",
                          ["study", sp, "--dry-run", "--cache", str(out / "c")]))
    for v in ("*a", "&a [*a]", "[" * 3000 + "]" * 3000):
        cases.append(Case("YAML and encoding", f"--set value {v[:12]}",
                          ["simulate", str(BASE), "--set", f"initial.pitch={v}", "-o", o]))
    cases.append(Case("YAML and encoding", "scenario is a folder",
                      ["simulate", str(inp), "-o", o]))
    cases.append(Case("YAML and encoding", "scenario is a device",
                      ["simulate", "/dev/zero", "-o", o]))
    cases.append(Case("YAML and encoding", "scenario missing",
                      ["simulate", str(inp / "nope.yaml"), "-o", o]))

    # ---- other input files: tables named by a scenario, deploy sources
    garbage = f("garbage.json", b"garbage\x00\xff")
    utf16 = f("table-utf16.json", '{"a": 1}'.encode("utf-16"))
    for tname, t in (("a device", "/dev/zero"), ("a folder", str(inp)), ("garbage", garbage),
                     ("UTF-16", utf16), ("missing", str(inp / "none.json"))):
        cases.append(Case("YAML and encoding", f"implementation.table {tname}",
                          ["simulate", str(ROBOT), "--set", f"implementation.table={t}",
                           "-o", o]))
        cases.append(Case("YAML and encoding", f"deploy source {tname}",
                          ["deploy", "ev3", "push", t, "--dry-run"]))

    # ---- non-finite numbers wherever a float is meant: every float field of three scenarios
    for scen in (BASE, ROBOT, THESIS / "twr-ev3-freezing-ekf-A-hard-8v3.yaml"):
        res = resolved_dict(load(scen))
        for path, lst in _float_leaves(res):
            for bad in (".inf", "-.inf", ".nan", "'1e999'"):
                val = f"[{bad}" + ", 1" * (len(lst) - 1) + "]" if lst else bad
                cases.append(Case("non-finite numbers", f"{scen.stem}: {path}={bad}",
                                  ["simulate", str(scen), "--set", f"{path}={val}", "-o", o]))
    for path in ("plant.params.M", "plant.motor.Kt", "design.params.H"):
        cases.append(Case("non-finite numbers", f"{path}=.inf",
                          ["simulate", str(BASE), "--set", f"{path}=.inf", "-o", o]))
    for opt in ("--lo", "--hi", "--tol", "--coarse-step"):
        for bad in ("inf", "-inf", "nan"):
            cases.append(Case("non-finite numbers", f"sweep-angle {opt} {bad}",
                              ["sweep-angle", str(BASE), opt, bad, "-o", str(out / "s.json")]))
    for key in ("lo", "hi", "tol", "coarse_step"):
        sp = f(f"study-compute-{key}.yaml", yaml.safe_dump(
            {**study, "compute": {"kind": "max_angle", key: float("inf")}}))
        cases.append(Case("non-finite numbers", f"study compute.{key}: .inf",
                          ["study", sp, "--dry-run", "--cache", str(out / "c")]))
    for where, doc in (("axis value", {**study, "axes": [{"path": "saturation.vmax",
                                                           "values": [8.3, float("inf")]}]}),
                       ("set", {**study, "set": {"saturation.vmax": float("nan")}}),
                       ("case", {**study, "axes": [{"name": "c", "cases": [
                           {"label": "a", "set": {"initial.pitch": float("-inf")}}]}]})):
        sp = f(f"study-{where.replace(' ', '_')}-inf.yaml", yaml.safe_dump(doc))
        cases.append(Case("non-finite numbers", f"study {where} non-finite",
                          ["study", sp, "--dry-run", "--cache", str(out / "c")]))
    sp = f("study-range-inf.yaml", yaml.safe_dump(
        {**study, "axes": [{"path": "saturation.vmax",
                            "range": {"start": 1, "stop": float("inf"), "num": 3}}]}))
    cases.append(Case("non-finite numbers", "study range stop .inf",
                      ["study", sp, "--dry-run", "--cache", str(out / "c")]))
    sp = f("study-tolerance-nan.yaml", yaml.safe_dump(
        {**study, "reference": {"tolerance": float("nan")}}))
    cases.append(Case("non-finite numbers", "study reference.tolerance .nan",
                      ["study", sp, "--dry-run", "--cache", str(out / "c")]))
    for opt in ("--fall-limit", "--initial-pitch"):  # the spelling before the verbs
        cases.append(Case("non-finite numbers", f"deploy {opt} inf",
                          ["deploy", "ev3", str(ROBOT), "--dry-run", opt, "inf"]))
    for key in ("fall_limit_deg", "initial_pitch_deg"):
        cases.append(Case("non-finite numbers", f"deploy push --setting {key}=Infinity",
                          ["deploy", "ev3", "push", str(ROBOT), "--dry-run", "--setting",
                           f"{key}=Infinity"]))
    cases.append(Case("non-finite numbers", "deploy --timeout inf",
                      ["deploy", "ev3", "--timeout", "inf", "push", str(ROBOT), "--dry-run"]))
    for opt in ("--duration", "--link-timeout"):
        cases.append(Case("non-finite numbers", f"deploy run {opt} inf",
                          ["deploy", "ev3", "run", "--host", "127.0.0.1", "--port", "1", opt,
                           "inf"]))
    for opt, val in (("--x3", "-20:inf:1"), ("--x4", "nan:130:5")):
        cases.append(Case("non-finite numbers", f"lut {opt} {val}",
                          ["lut", str(BASE), opt, val, "-o", str(out / "t.json")]))
    for opt, val in (("--pitch", "-10:inf:3"), ("--rate", "nan:1:3")):
        other = ["--rate", "0:0:1"] if opt == "--pitch" else ["--pitch", "0:0:1"]
        cases.append(Case("non-finite numbers", f"roa {opt} {val}",
                          ["roa", str(BASE), opt, val, *other, "-o", str(out / "r.h5"),
                           "--cache", str(out / "c")]))

    # ---- resources: refused before allocating, with --force as the override
    for sets, label in ((["simulation.duration=1e6"], "duration 1e6 s"),
                        (["simulation.dt=1e-9", "simulation.duration=10"], "dt 1e-9 s"),
                        (["simulation.duration=1000"], "1000 s recorded (memory)"),
                        (["simulation.dt=1e-12", "simulation.duration=1e6"], "1e18 steps")):
        argv = ["simulate", str(BASE), "-o", o]
        for s in sets:
            argv += ["--set", s]
        cases.append(Case("resources", f"simulate {label}", argv))
    cases.append(Case("resources", "simulate --no-trace 1e9 steps",
                      ["simulate", str(BASE), "--no-trace", "--set", "simulation.duration=1e5"]))
    cases.append(Case("resources", "sweep-angle over 1e9 steps per run",
                      ["sweep-angle", str(BASE), "--set", "simulation.dt=1e-8",
                       "-o", str(out / "s.json")]))
    sweep_bad = [(["--tol", "1e-7", "--coarse-step", "1e-7"], "tol and coarse step 1e-7"),
                 (["--tol", "1e-7"], "tol 1e-7"), (["--coarse-step", "0"], "coarse step 0"),
                 (["--coarse-step", "-5"], "coarse step -5"), (["--tol", "0"], "tol 0"),
                 (["--tol", "-1"], "tol -1"), (["--coarse-step", "0.01"], "coarse below tol"),
                 (["--tol", "0.001", "--coarse-step", "0.001"], "90,000 runs"),
                 (["--lo", "-200", "--hi", "200"], "range -200..200"),
                 (["--hi", "91"], "hi 91"), (["--lo", "-90.5"], "lo -90.5"),
                 (["--lo", "50", "--hi", "10"], "lo above hi"),
                 (["--lo", "10", "--hi", "10"], "lo = hi"),
                 (["--hi", "1e308"], "hi 1e308"), (["--tol", "100"], "tol beyond the range"),
                 (["-j", "0"], "jobs 0"), (["-j", "100000"], "100,000 jobs")]
    for args, label in sweep_bad:
        cases.append(Case("resources", f"sweep-angle {label}",
                          ["sweep-angle", str(BASE), *args, "-o", str(out / "s.json")]))
    for sets, label in ((["sweep.coarse_step=0"], "sweep.coarse_step 0"),
                        (["sweep.hi=120"], "sweep.hi 120"), (["sweep.tol=-0.1"], "sweep.tol < 0")):
        cases.append(Case("resources", f"scenario {label}",
                          ["sweep-angle", str(BASE), "--set", sets[0], "-o", str(out / "s.json")]))
    for args, label in ((["--x3", "-90:90:0.01"], "x3 step 0.01 (18,001 x 53)"),
                        (["--x3", "-20:20:0.001", "--x4", "-130:130:0.01"], "40 million cells"),
                        (["--x3", "-20:20:0"], "x3 step 0"), (["--x3", "20:-20:1"], "x3 inverted"),
                        (["--x3", "1:20:1"], "no upright"), (["--x3", "a:b:c"], "not numbers")):
        cases.append(Case("resources", f"lut {label}",
                          ["lut", str(BASE), *args, "-o", str(out / "t.json")]))
    for args, label in ((["--x3", "-90:90:3000", "--x4", "-1e5:1e5:3000"], "9 million cells"),
                        (["--x3", "-90:90:0"], "n 0"), (["--x3", "90:-90:10"], "inverted")):
        cases.append(Case("resources", f"controllability-map {label}",
                          ["controllability-map", str(BASE), *args, "-o", str(out / "m.h5")]))
    for p_, r_, label in (("10:-10:5", "0:0:1", "pitch 10:-10:5"),
                          ("-100:100:5", "0:0:1", "pitch beyond 90"),
                          ("-90:90:1000", "-600:600:1000", "a million cells"),
                          ("0:0:0", "0:0:1", "no values"), ("0:1", "0:0:1", "two fields"),
                          ("-10:10:3", "5:-5:3", "rate inverted")):
        cases.append(Case("resources", f"roa {label}",
                          ["roa", str(BASE), "--pitch", p_, "--rate", r_, "-o", str(out / "r.h5"),
                           "--cache", str(out / "c")]))
    for jobs in ("0", "-3", "100000"):
        label = f"-j {jobs}"
        cases.append(Case("resources", f"study {label}",
                          ["study", f("study-ok.yaml", study_text), "-j", jobs,
                           "-o", str(out / "st"), "--cache", str(out / "c")]))
        cases.append(Case("resources", f"roa {label}",
                          ["roa", str(BASE), "--pitch", "0:0:1", "--rate", "0:0:1", "-j", jobs,
                           "-o", str(out / "r.h5"), "--cache", str(out / "c")]))
    cases.append(Case("resources", "roa cells of 1e9 steps",
                      ["roa", str(BASE), "--pitch", "0:0:1", "--rate", "0:0:1", "--set",
                       "simulation.duration=1e5", "-o", str(out / "r.h5"),
                       "--cache", str(out / "c")]))
    cases.append(Case("resources", "controllability-map --simulate 1e9 steps",
                      ["controllability-map", str(BASE), "--simulate", "--set",
                       "simulation.duration=1e5", "-o", str(out / "m.h5")]))
    for rng, label in (("0:1:100000000", "1e8 values"),
                       ({"start": 0, "stop": 1, "step": 1e-9}, "step 1e-9"),
                       ({"start": 0, "stop": 1, "num": 0}, "num 0")):
        cases.append(Case("resources", f"study axis range {label}",
                          ["study", f(f"study-range-{label.replace(' ', '_')}.yaml",
                                      yaml.safe_dump({**study, "axes": [
                                          {"path": "saturation.vmax", "range": rng}]})),
                           "--dry-run", "--cache", str(out / "c")]))
    cases.append(Case("resources", "implementation.grid of 2 million cells",
                      ["simulate", str(ROBOT), "--set", "implementation.grid.x3='-20:20:0.001'",
                       "-o", o]))
    cases.append(Case("resources", "roa --pitch of 1e8 values",
                      ["roa", str(BASE), "--pitch", "-10:10:100000000", "--rate", "0:0:1",
                       "-o", str(out / "r.h5"), "--cache", str(out / "c")]))
    big = {**study, "axes": [{"path": "saturation.vmax", "range": "1:12:200"},
                             {"path": "initial.pitch", "range": "0:30:100"}]}
    cases.append(Case("resources", "study of 20,000 cells",
                      ["study", f("study-big.yaml", yaml.safe_dump(big)), "--dry-run",
                       "--cache", str(out / "c")]))
    cases.append(Case("resources", "study cell of 1e9 steps",
                      ["study", f("study-long.yaml", yaml.safe_dump(
                          {**study, "set": {"simulation.duration": 1e5}})), "--dry-run",
                       "--cache", str(out / "c")]))
    cases.append(Case("resources", "study compute.tol 1e-7",
                      ["study", f("study-tol.yaml", yaml.safe_dump(
                          {**study, "compute": {"kind": "max_angle", "tol": 1e-7,
                                                "coarse_step": 1e-7}})),
                       "--dry-run", "--cache", str(out / "c")]))

    # ---- output targets, for every command that writes
    ro = Path("/proc/self") if os.geteuid() == 0 else inp / "readonly"
    if os.geteuid() != 0:
        ro.mkdir(exist_ok=True)
        ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    afile = f("a-file.txt", "not a folder\n")
    trace = inp / "good.h5"
    _write_trace_like(trace)
    targets = {"a folder": str(out), "a path under a file": f"{afile}/x.h5",
               "an unwritable folder": str(ro / "x.h5"), "a device": "/dev/null",
               "an empty name": "",
               "a 300-byte name": str(out / ("n" * 300 + ".h5"))}
    commands = {
        "simulate": lambda t: ["simulate", str(BASE), "-o", t, *FAST],
        "sweep-angle": lambda t: ["sweep-angle", str(BASE), "-o", t],
        "sweep-angle --figure": lambda t: ["sweep-angle", str(BASE), "-o",
                                           str(out / "s.json"), "--figure", t],
        "lut": lambda t: ["lut", str(BASE), "-o", t, "-f", "json"],
        "controllability-map": lambda t: ["controllability-map", str(BASE), "-o", t],
        "controllability-map --figure": lambda t: ["controllability-map", str(BASE), "-o",
                                                   str(out / "m.h5"), "--figure", t],
        "roa": lambda t: ["roa", str(BASE), "--pitch", "0:0:1", "--rate", "0:0:1", "-o", t,
                          "--cache", str(out / "c")],
        "study": lambda t: ["study", f("study-ok.yaml", study_text), "-o", t,
                            "--cache", str(out / "c")],
        "plot": lambda t: ["plot", str(trace), "-o", t],
    }
    for cname, make in commands.items():
        for tname, t in targets.items():
            if cname == "study" and tname in ("a folder", "a device"):
                continue  # the study's -o is a stem (-o out writes out.h5, out.md, ...)
            cases.append(Case("output targets", f"{cname} -o {tname}", make(t)))
    (out / "taken.md").mkdir(exist_ok=True)
    cases.append(Case("output targets", "study -o STEM where STEM.md is a folder",
                      commands["study"](str(out / "taken"))))
    (out / "dev").mkdir(exist_ok=True)
    os.symlink("/dev/null", out / "dev" / "st.h5") if not (out / "dev" / "st.h5").exists() \
        else None
    cases.append(Case("output targets", "study -o STEM where STEM.h5 is a device",
                      commands["study"](str(out / "dev" / "st"))))
    for tname, t in (("a file", afile), ("a path under a file", f"{afile}/c"),
                     ("an unwritable folder", str(ro / "c")), ("a device", "/dev/null")):
        cases.append(Case("output targets", f"study --cache {tname}",
                          ["study", f("study-ok.yaml", study_text), "--cache", t,
                           "-o", str(out / "st")]))
        cases.append(Case("output targets", f"roa --cache {tname}",
                          ["roa", str(BASE), "--pitch", "0:0:1", "--rate", "0:0:1", "--cache", t,
                           "-o", str(out / "r.h5")]))
    cases.append(Case("output targets", "roa -o and --figure the same file",
                      ["roa", str(BASE), "--pitch", "0:0:1", "--rate", "0:0:1", "-o",
                       str(out / "r.png"), "--figure", str(out / "r.png"),
                       "--cache", str(out / "c")]))

    # ---- traces given to plot and --overlay
    bad_traces = {
        "mismatched lengths": dict(lengths={"pitch": 49}),
        "unknown system": dict(system="hovercraft"),
        "a string dataset": dict(string=True),
        "a 16-GiB dataset": dict(huge=True),
        "2^31 samples (300 GiB)": dict(huge="all"),
        "no time": dict(no_time=True),
        "stored scenario not YAML": dict(scenario="name: [unclosed"),
        "stored scenario a list": dict(scenario="- 1\n- 2\n"),
        "stored scenario an alias bomb": dict(scenario=_bomb()),
        "stored scenario initial a string": dict(scenario="name: x\ninitial: up\n"),
    }
    for tname, kw in bad_traces.items():
        p = inp / f"trace-{tname.replace(' ', '_')}.h5"
        _write_trace_like(p, **kw)
        cases.append(Case("traces", f"plot: {tname}", ["plot", str(p), "-o", str(out / "p.png")]))
        cases.append(Case("traces", f"plot overlaid: {tname}",
                          ["plot", str(trace), str(p), "-o", str(out / "p.png")]))
        cases.append(Case("traces", f"--overlay: {tname}",
                          ["controllability-map", str(BASE), "--overlay", str(p),
                           "--x3", "-10:10:5", "--x4", "-10:10:5", "-o", str(out / "m.h5")]))
    for tname, data in (("not HDF5", b"just text\n"), ("empty", b""),
                        ("truncated HDF5", trace.read_bytes()[:2000])):
        p = f(f"trace-{tname.replace(' ', '_')}.h5", data)
        cases.append(Case("traces", f"plot: {tname}", ["plot", p, "-o", str(out / "p.png")]))
        cases.append(Case("traces", f"--overlay: {tname}",
                          ["controllability-map", str(BASE), "--overlay", p,
                           "--x3", "-10:10:5", "--x4", "-10:10:5", "-o", str(out / "m.h5")]))
    for mname, strings in (("map without attributes", False), ("map of strings", True)):
        p = inp / f"{mname.replace(' ', '_')}.h5"
        with h5py.File(p, "w") as h5:
            h5.attrs["kind"] = "ctrb"
            g = h5.create_group("grid")
            if strings:
                g.create_dataset("x3", data=np.array(["a", "b"], dtype=object),
                                 dtype=h5py.string_dtype())
        cases.append(Case("traces", f"plot: {mname}", ["plot", str(p), "-o", str(out / "p.png")]))
    cases.append(Case("traces", "plot: a folder", ["plot", str(inp), "-o", str(out / "p.png")]))
    cases.append(Case("traces", "plot: a device", ["plot", "/dev/zero", "-o", str(out / "p.png")]))

    # ---- messages: user text is never markup; ragged matrices name the field
    for text in ("[/]", "[bold]x", "[red]", "a:b:c", ":smile:", "[link=x]y[/link]", "$x^$"):
        safe = text.replace("/", "_")
        p = inp / f"missing {safe}.yaml"
        cases.append(Case("messages", f"missing file {text}", ["simulate", str(p), "-o", o]))
        cases.append(Case("messages", f"--set value {text}",
                          ["simulate", str(BASE), "--set", f"model={text}", "-o", o]))
        cases.append(Case("messages", f"unknown field {text}",
                          ["simulate", str(BASE), "--set", f"initial.x{text}=1", "-o", o]))
        cases.append(Case("messages", f"-o under a file {text}",
                          ["simulate", str(BASE), "-o", f"{afile}/{text}.h5"]))
    for path, val in (("controller.Q", "[[1,2],[3]]"), ("controller.R", "[[1],[2,3]]"),
                      ("controller.Q", "[[1,2,3,4,5],[1,2,3,4,5],[1],[1,2,3,4,5],[1,2,3,4,5]]"),
                      ("controller.Q", "[1,2,3]"), ("controller.Q", "[a, b]"),
                      ("controller.Q", "[[1,2],[2]]")):
        cases.append(Case("messages", f"ragged {path} {val[:20]}",
                          ["simulate", str(BASE), "--set", f"{path}={val}", "-o", o]))
    ekf = THESIS / "twr-ev3-freezing-ekf-A.yaml"
    for path in ("estimator.Qk", "estimator.Rk"):
        cases.append(Case("messages", f"ragged {path}",
                          ["simulate", str(ekf), "--set", f"{path}=[[1,2],[3]]", "-o", o]))
    cases += build_edges(inp, out, f, trace, study)
    return cases


#: plain YAML scalars that YAML 1.1 reads as something other than what they look like,
#: and the numbers that are not numbers (issue 26)
YAML11 = ["on", "off", "yes", "no", "On", "NO", "1:30", "-1:30.5", "030", "08",
          "1" + "0" * 400, "true", "false"]


def _hostile_links(p: Path, how: str) -> None:
    """Give the HDF5 file ``p`` one hostile link or storage (``how``), replacing
    /states/pitch where a link stands for a dataset."""
    with h5py.File(p, "a") as h5:
        parent = h5["states"] if "states" in h5 else h5
        name = "pitch" if "states" in h5 else "x3_deg"
        if how != "a cycle of soft links" and name in parent:
            del parent[name]
        if how == "a soft link to itself":
            parent[name] = h5py.SoftLink(f"{parent.name.rstrip('/')}/{name}")
        elif how == "a cycle of soft links":
            h5["loop_a"] = h5py.SoftLink("/loop_b")
            h5["loop_b"] = h5py.SoftLink("/loop_a")
        elif how == "a dangling soft link":
            parent[name] = h5py.SoftLink("/nowhere/at/all")
        elif how == "an external link to a missing file":
            parent[name] = h5py.ExternalLink("missing-file.h5", "/x")
        elif how == "an external link to a real file":
            parent[name] = h5py.ExternalLink(str(p.with_name("good.h5")), "/time")
        elif how == "external storage":
            raw = p.with_suffix(".raw")
            raw.write_bytes(b"\0" * 400)
            parent.create_dataset(name, shape=(50,), dtype="f8", external=[(str(raw), 0, 400)])
        elif how == "a virtual dataset of another file":
            lay = h5py.VirtualLayout(shape=(50,), dtype="f8")
            lay[:] = h5py.VirtualSource(str(p.with_name("good.h5")), "time", shape=(50,))
            parent.create_virtual_dataset(name, lay)


HOSTILE_H5 = ("a soft link to itself", "a cycle of soft links", "a dangling soft link",
              "an external link to a missing file", "an external link to a real file",
              "external storage", "a virtual dataset of another file")


def build_edges(inp: Path, out: Path, f, trace: Path, study: dict) -> list[Case]:
    """The classes of issue 26: an output over an input, numbers that are not numbers,
    hostile HDF5 links, and the remaining option and path checks."""
    cases: list[Case] = []
    o = str(out / "x.h5")

    # ---- an output never destroys an input: same file by path, spelling, link
    scen = Path(f("own.yaml", BASE.read_text()))
    (inp / "own-symlink.yaml").unlink(missing_ok=True)
    os.symlink(scen, inp / "own-symlink.yaml")
    (inp / "own-hardlink.yaml").unlink(missing_ok=True)
    os.link(scen, inp / "own-hardlink.yaml")
    spellings = {"the same path": str(scen), "another spelling": f"{inp}/../in/./own.yaml",
                 "a symlink to it": str(inp / "own-symlink.yaml"),
                 "a hard link to it": str(inp / "own-hardlink.yaml")}
    js = Path(f("own.json", json_text(BASE)))
    for sname, t in spellings.items():
        cases.append(Case("output over input", f"simulate -o {sname}",
                          ["simulate", str(scen), "-o", t, *FAST]))
        cases.append(Case("output over input", f"sweep-angle -o {sname}",
                          ["sweep-angle", str(scen), "-o", t]))
        cases.append(Case("output over input", f"lut -o {sname}",
                          ["lut", str(scen), "-o", t, "-f", "json"]))
        cases.append(Case("output over input", f"roa -o {sname}",
                          ["roa", str(scen), "--pitch", "0:0:1", "--rate", "0:0:1", "-o", t,
                           "--cache", str(out / "c")]))
        cases.append(Case("output over input", f"controllability-map -o {sname}",
                          ["controllability-map", str(scen), "-o", t]))
    cases.append(Case("output over input", "sweep-angle of a JSON scenario -o itself",
                      ["sweep-angle", str(js), "-o", str(js)]))
    cases.append(Case("output over input", "design of a JSON scenario -o itself",
                      ["design", str(js), "-o", str(js)]))
    png_trace = inp / "trace-named.png"
    _write_trace_like(png_trace)
    cases.append(Case("output over input", "plot -o the trace it reads",
                      ["plot", str(png_trace), "-o", str(png_trace)]))
    cases.append(Case("output over input", "plot -o the second trace it reads",
                      ["plot", str(trace), str(png_trace), "-o", str(png_trace)]))
    mat_trace = inp / "trace-named.mat"
    _write_trace_like(mat_trace)
    cases.append(Case("output over input", "export -o the file it reads",
                      ["export", str(mat_trace), "-o", str(mat_trace)]))
    cases.append(Case("output over input", "controllability-map -o its --overlay",
                      ["controllability-map", str(BASE), "--overlay", str(trace),
                       "--x3", "-10:10:5", "--x4", "-10:10:5", "-o", str(trace)]))
    scen_png = Path(f("scenario-named.png", BASE.read_text()))  # a picture's name
    (inp / "scenario-link.svg").unlink(missing_ok=True)
    os.symlink(scen_png, inp / "scenario-link.svg")
    for t in (scen_png, inp / "scenario-link.svg"):
        cases.append(Case("output over input", f"sweep-angle --figure its scenario ({t.name})",
                          ["sweep-angle", str(scen_png), "-o", str(out / "s.json"),
                           "--figure", str(t)]))
    sp = Path(f("study-own.yaml", yaml.safe_dump(study)))
    sp_svg = Path(f("study-named.svg", yaml.safe_dump(study)))
    cases.append(Case("output over input", "study --figure its own study file",
                      ["study", str(sp_svg), "--figure", str(sp_svg), "-o", str(out / "st"),
                       "--cache", str(out / "c")]))
    table = Path(f("own-table.json", "{}"))
    cases.append(Case("output over input", "simulate -o the table its scenario names",
                      ["simulate", str(ROBOT), "--set", f"implementation.table={table}",
                       "-o", str(table), *FAST]))

    # ---- numbers are numbers: YAML 1.1 forms and bools, in files and --set
    fields = {"simulation.dt": None, "simulation.duration": None, "initial.pitch": None,
              "saturation.vmax": None, "controller.Q": 5, "controller.R": 2,
              "plant.params.M": None, "simulation.record_every": None,
              "sweep.coarse_step": None}
    for path, n in fields.items():
        for v in YAML11:
            val = f"[{v}" + ", 1" * (n - 1) + "]" if n else v
            cases.append(Case("numbers", f"--set {path}={v[:12]}",
                              ["simulate", str(BASE), "--set", f"{path}={val}", "-o", o]))
    base = yaml.safe_load(BASE.read_text())
    for path, n in (("simulation.dt", None), ("initial.pitch", None),
                    ("saturation.vmax", None), ("controller.Q", 5)):
        for v in ("on", "no", "1:30", "030", "1" + "0" * 400, "true"):
            doc = copy_set(base, path, "__V__" if not n else ["__V__"] + [1] * (n - 1))
            text = yaml.safe_dump(doc, sort_keys=False).replace("__V__", v)
            p = f(f"num-{path}-{len(cases)}.yaml", text)
            cases.append(Case("numbers", f"file {path}: {v[:12]}", ["simulate", p, "-o", o]))
            cases.append(Case("numbers", f"sweep file {path}: {v[:12]}",
                              ["sweep-angle", p, "-o", str(out / "s.json")]))
    for where, doc in (("axis values", {**study, "axes": [{"path": "saturation.vmax",
                                                           "values": ["__V__", 12]}]}),
                       ("set", {**study, "set": {"simulation.duration": "__V__"}}),
                       ("compute.coarse_step", {**study, "compute": {
                           "kind": "max_angle", "coarse_step": "__V__"}})):
        for v in ("yes", "1:30", "030", "true"):
            text = yaml.safe_dump(doc, sort_keys=False).replace("'__V__'", "__V__").replace(
                "__V__", v)
            p = f(f"study-num-{where.replace(' ', '_')}-{len(cases)}.yaml", text)
            # (an axis value true is a cell whose scenario is refused: recorded as an error)
            cases.append(Case("numbers", f"study {where}: {v}",
                              ["study", p, "--dry-run", "--cache", str(out / "c")],
                              "any" if (where, v) == ("axis values", "true") else "refused"))
    # (a number option given "on" or "1:30" is click's usage error: one line from the
    # command line, tested in tests/test_edges.py; typer's runner here prints click's box)

    # ---- hostile HDF5 structure, for every command that reads HDF5
    good = inp / "good.h5"
    for how in HOSTILE_H5:
        p = inp / f"hostile-{how.replace(' ', '_')}.h5"
        _write_trace_like(p)
        _hostile_links(p, how)
        cases.append(Case("hostile HDF5", f"plot: {how}", ["plot", str(p), "-o",
                                                           str(out / "p.png")]))
        cases.append(Case("hostile HDF5", f"plot overlaid: {how}",
                          ["plot", str(good), str(p), "-o", str(out / "p.png")]))
        cases.append(Case("hostile HDF5", f"--overlay: {how}",
                          ["controllability-map", str(BASE), "--overlay", str(p),
                           "--x3", "-10:10:5", "--x4", "-10:10:5", "-o", str(out / "m.h5")]))
        cases.append(Case("hostile HDF5", f"export: {how}",
                          ["export", str(p), "-o", str(out / "x.mat")]))
        m = inp / f"hostile-map-{how.replace(' ', '_')}.h5"
        with h5py.File(m, "w") as h5:
            h5.attrs["kind"] = "ctrb"
            g = h5.create_group("grid")
            g.create_dataset("x3", data=np.zeros(3))
            h5.create_group("states")
        _hostile_links(m, how)
        cases.append(Case("hostile HDF5", f"plot a map: {how}",
                          ["plot", str(m), "-o", str(out / "p.png")]))
        t = inp / f"hostile-table-{how.replace(' ', '_')}.h5"
        from twrctl.io.hdf5.table import h5_bytes

        t.write_bytes(h5_bytes(np.linspace(-20, 20, 3), np.linspace(-100, 100, 3),
                               np.zeros((3, 3, 4)), ["K1", "K2", "K3", "K4"], {}, {}))
        _hostile_links(t, how)
        cases.append(Case("hostile HDF5", f"implementation.table: {how}",
                          ["simulate", str(ROBOT), "--set", f"implementation.table={t}",
                           "-o", o, *FAST]))
        cases.append(Case("hostile HDF5", f"deploy source: {how}",
                          ["deploy", "ev3", "push", str(t), "--dry-run"]))
        cases.append(Case("hostile HDF5", f"export a table: {how}",
                          ["export", str(t), "-o", str(out / "x.mat")]))

    # ---- the remaining option and path checks: before anything starts
    afile = inp / "a-file.txt"
    for label, argv in (("scenario", ["simulate", f"{BASE}/", "-o", o]),
                        ("scenario, two slashes", ["simulate", f"{BASE}//", "-o", o]),
                        ("trace", ["plot", f"{good}/", "-o", str(out / "p.png")]),
                        ("study", ["study", f"{sp}/", "--dry-run", "--cache", str(out / "c")]),
                        ("--overlay", ["controllability-map", str(BASE), "--overlay",
                                       f"{good}/", "-o", str(out / "m.h5")]),
                        ("export source", ["export", f"{good}/", "-o", str(out / "x.mat")]),
                        ("deploy source", ["deploy", "ev3", "push", f"{ROBOT}/", "--dry-run"]),
                        ("-o", ["simulate", str(BASE), "-o", str(out / "new.h5") + "/"]),
                        ("--output=", ["simulate", str(BASE), f"--output={out}/new.h5/"]),
                        ("--figure", ["sweep-angle", str(BASE), "-o", str(out / "s.json"),
                                      "--figure", str(out / "s.png") + "/"])):
        cases.append(Case("options and paths", f"trailing slash: {label}", argv))
    dangling = out / "dangling"
    if not os.path.lexists(dangling):
        os.symlink(inp / "no-such-folder", dangling)
    for cname, make in (("simulate", lambda t: ["simulate", str(BASE), "-o", t, *FAST]),
                        ("sweep-angle", lambda t: ["sweep-angle", str(BASE), "-o", t]),
                        ("lut", lambda t: ["lut", str(BASE), "-o", t, "-f", "json"]),
                        ("plot", lambda t: ["plot", str(good), "-o", t + ".png"]),
                        ("study --cache", lambda t: ["study", str(sp), "--cache", t,
                                                     "-o", str(out / "st")])):
        cases.append(Case("options and paths", f"{cname}: parent a dangling symlink",
                          make(str(dangling / "x.h5"))))
        cases.append(Case("options and paths", f"{cname}: a dangling symlink deeper",
                          make(str(dangling / "sub" / "x.h5"))))
    for args, label in ((["--port", "70000"], "port 70000"), (["--port", "0"], "port 0"),
                        (["--port", "-22"], "port -22"), (["--port", "65536"], "port 65536"),
                        (["--host", ""], "empty host"), (["--host", "a b"], "host with a space"),
                        (["--host", "-oProxyCommand=x"], "host an ssh option"),
                        (["--user", ""], "empty user"), (["--user", "a:b"], "user with a colon"),
                        (["--identity", str(inp / "no-key")], "identity missing"),
                        (["--identity", str(inp)], "identity a folder"),
                        (["--keep", "0"], "keep 0")):
        if "--keep" not in args:  # (push's)
            cases.append(Case("options and paths", f"deploy {label}",
                              ["deploy", "ev3", "status", "--timeout", "1", *args]))
        cases.append(Case("options and paths", f"deploy --dry-run {label}",
                          ["deploy", "ev3", "push", str(ROBOT), "--dry-run", *args]))
    return cases


def json_text(path: Path) -> str:
    import json

    return json.dumps(yaml.safe_load(path.read_text()))


def copy_set(doc: dict, dotted: str, value) -> dict:
    import copy

    out = copy.deepcopy(doc)
    node = out
    keys = dotted.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return out


def check_line_names_what(case: Case, line: str) -> str | None:
    """Extra rules for some classes: the literal user text survives (no markup)."""
    if case.cls == "messages" and case.label.startswith(("missing file", "-o under")):
        text = case.label.split(" ", 2)[-1].split("file ", 1)[-1]
        text = case.label.rsplit(" ", 1)[-1]
        if text.replace("/", "_") not in line and text not in line:
            return f"the message lost the text {text!r}"
    if case.label.startswith("ragged") and case.label.split()[1] not in line:
        return "the message does not name the field"
    if case.cls == "output over input" and "the same file as the input" not in line:
        return "the message does not say the output is an input"
    if case.cls == "numbers" and case.expect == "refused":
        shown = case.label.rsplit(" ", 1)[-1].split("=")[-1]
        if not any(s in line for s in (shown[:12], "boolean", "digits")):
            return f"the message does not show what was read ({shown[:12]!r})"
    if case.cls == "hostile HDF5" and not any(
            n in line for n in ("/states/pitch", "/loop_", "/x3_deg", "/time")):
        return "the message does not name the object"
    return None


def summary(results: list[tuple[Case, Outcome]]) -> dict:
    by: dict[str, dict] = {}
    for case, res in results:
        row = by.setdefault(case.cls, {"tried": 0, "refused": 0, "ran": 0, "failed": []})
        row["tried"] += 1
        if res.ok and res.code == 2:
            row["refused"] += 1
        elif res.ok:
            row["ran"] += 1
        else:
            row["failed"].append(f"{case.label}: {res.why}: {res.line[:160]}")
    return by


# ------------------------------------------------------------------ interrupts (processes)

def spawn(*args, cwd=None):
    """``python -m twrctl ARGS`` as a child process (this worktree's code)."""
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "twrctl", *map(str, args)], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def handlers_installed(pid: int) -> bool:
    """twrctl's own SIGTERM handler is in place (SigCgt of /proc/PID/status)."""
    import signal

    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = int(next(ln for ln in status.splitlines() if ln.startswith("SigCgt")).split()[1], 16)
    return bool(mask & (1 << (signal.SIGTERM - 1)))


def wait_for(cond, timeout: float = 120.0, what: str = "") -> None:
    import time

    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


def temporaries(folder: Path) -> list[Path]:
    """Hidden files next to the outputs (an atomic write's temporaries)."""
    return [p for p in folder.iterdir() if p.name.startswith(".")]


# ------------------------------------------------------------------ faults of the machine
# (issue 26: a full disk or a file-size limit, closed and odd streams; real processes)

def run_cli(args, *, cwd: Path, fsize: int | None = None, env: dict | None = None,
            stdin=None, stdout=None, stderr=None, timeout: float = 600):
    """``python -m twrctl ARGS`` to its end: (exit code, stderr text). ``fsize``: the
    file-size limit (RLIMIT_FSIZE, bytes; ``ulimit -f``); a stream given as ``"closed"``
    is closed in the child (``>&-``), else it is a pipe (stderr) or /dev/null."""
    import resource
    import subprocess
    import sys

    closed = [fd for fd, s in ((0, stdin), (1, stdout), (2, stderr)) if s == "closed"]

    def child():
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
        for fd in closed:
            os.close(fd)

    full_env = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    err_file = cwd / ".." / f"stderr-{os.getpid()}.txt"
    with open(err_file, "w+") as err:
        p = subprocess.Popen([sys.executable, "-m", "twrctl", *map(str, args)], cwd=cwd,
                             env=full_env, preexec_fn=child,
                             stdin=subprocess.DEVNULL if stdin in (None, "closed") else stdin,
                             stdout=subprocess.DEVNULL if stdout in (None, "closed") else stdout,
                             stderr=err if stderr in (None, "closed") else stderr)
        code = p.wait(timeout=timeout)
        err.seek(0)
        text = err.read()
    err_file.unlink()
    return code, text


def fill(folder: Path, leave: int = 0) -> None:
    """Fill the file system of ``folder`` (a small tmpfs) to the last byte, then free
    ``leave`` bytes (a write then starts, and fails part-way)."""
    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        for size in (65536, 4096, 1):  # to the last byte
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)
    if leave:
        os.truncate(folder / "filler", max(0, os.path.getsize(folder / "filler") - leave))


def aim_write_case(argv: list, keep: str | None, folder: Path) -> tuple[list[str], bytes | None]:
    """A write-fault case's command line aimed at ``folder`` and, when the case keeps a
    previous output, that output put in place: (args, its bytes or None)."""
    args = [str(a).replace("{D}", str(folder)) for a in argv]
    if keep is None:
        return args, None
    (folder / keep).write_bytes(b"previous\n")
    return args, b"previous\n"


def write_fault_cases(work: Path) -> dict[str, tuple[list, str | None]]:
    """Every writer of twrctl, as (argv with ``{D}`` for the faulty folder, the file whose
    previous version must survive or None)."""
    trace = work / "good-trace.h5"
    if not trace.exists():
        _write_trace_like(trace)
    study = work / "fault-study.yaml"
    study.write_text(yaml.safe_dump(
        {"name": "fault study", "base": str(STUDY_BASE),
         "set": {"controller.kind": "lqr", "simulation.duration": 1.5},
         "compute": {"kind": "simulate", "value": "peak_pitch_deg"},
         "axes": [{"path": "saturation.vmax", "values": [8.3, 12]}]}))
    sweep = ["--coarse-step", "15", "--tol", "10", *FAST]
    return {
        "HDF5 trace (simulate)": (["simulate", BASE, "-o", "{D}/t.h5", *FAST], "t.h5"),
        "JSON (sweep-angle)": (["sweep-angle", BASE, "-o", "{D}/s.json", *sweep], "s.json"),
        "PNG (sweep-angle --figure)": (["sweep-angle", BASE, "-o", "{D}/s2.json",
                                        "--figure", "{D}/s.png", *sweep], "s.png"),
        "CSV (lut -f csv)": (["lut", BASE, "-o", "{D}/t.csv", "-f", "csv"], "t.csv"),
        "HDF5 table (lut -f h5)": (["lut", BASE, "-o", "{D}/t.lut.h5", "-f", "h5"],
                                   "t.lut.h5"),
        "PNG (plot)": (["plot", trace, "-o", "{D}/p.png"], "p.png"),
        "MAT (export)": (["export", trace, "-o", "{D}/t.mat"], "t.mat"),
        "JSON (design -o)": (["design", BASE, "-o", "{D}/d.json"], "d.json"),
        "HDF5 map (controllability-map)": (["controllability-map", BASE, "--x3", "-10:10:5",
                                            "--x4", "-10:10:5", "-o", "{D}/m.h5",
                                            "--no-figure"], "m.h5"),
        "HDF5 region (roa) and its cache": (["roa", BASE, "--pitch", "0:10:2n", "--rate",
                                             "0:0:1", "-j", "1", "-o", "{D}/r.h5",
                                             "--cache", "{D}/c"], None),
        "study cache and outputs (study)": (["study", study, "-j", "1", "-o", "{D}/st",
                                             "--cache", "{D}/c"], None),
    }


def judge_write_fault(code: int, err: str, folder: Path, keep: str | None,
                      before: bytes | None) -> str | None:
    """The rule: exit 1, one line naming what could not be written and why, no
    traceback or crash, no temporary file, a previous output unchanged."""
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(
        ("compiling", "  ["))]  # (kernel compile notes of a first run)
    if "Traceback" in err or "Segmentation" in err or code < 0 or code == 139:
        return f"crash or traceback (exit {code}): {err[-300:]}"
    if code != 1:
        return f"exit code {code}: {err[-200:]}"
    if len(lines) != 1 or not lines[0].startswith("error:"):
        return f"{len(lines)} lines: {err[-300:]}"
    if not any(w in lines[0] for w in ("no space left", "file-size limit", "disk is full",
                                       "I/O error")):
        return f"the line does not say why: {lines[0][:200]}"
    if str(folder) not in lines[0]:
        return f"the line does not name the target: {lines[0][:200]}"
    left = [p.name for p in folder.rglob(".*") if p.is_file()]
    if left:
        return f"temporary files left: {left}"
    if keep is not None and before is not None and (folder / keep).read_bytes() != before:
        return "the previous output changed"
    return None
