"""The on-brick program's two runtimes: the Python program and its C port (issue 29).

The C runtime is the binary the brick runs (ARMv5TE, soft-float, static), run here under
``qemu-arm -cpu arm926``. Its HIL tests are test_robot_hil's and test_robot_mutants'
(parametrised over the runtimes); here: both runtimes on the same recorded sensor
inputs give the same duties and the same log, the binary holds no VFP instruction of its
own (and a hard-float build of the same source is refused), it is built from the shipped
source only, and deploy ships it and runs it on the loopback brick.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
from pathlib import Path

import pytest

from ev3_fakebrick import FakeBrick, LockstepSim, TapeSim, lqr_table, need_c_runtime, robot_cmd

from twrctl.deploy import DeployError
from twrctl.deploy import cruntime
from twrctl.deploy import ev3 as dep

FAST = {"calibration_s": 0.2, "calibration_settle_s": 0.02, "start_countdown_s": 0.1,
        "start_within_deg": 15.0, "timing_loops": 20, "watchdog_s": 5.0}


@pytest.fixture
def c_tools():
    need_c_runtime()


def install(folder: Path, runtime: str, table: dict, **settings) -> Path:
    b = dep.make_bundle(table, {**FAST, **settings}, "test", runtime=runtime)
    folder.mkdir(parents=True)
    for f in b.all_files:
        (folder / f.name).write_bytes(f.data)
        (folder / f.name).chmod(f.mode)
    return folder


def _rows(log: Path) -> list[str]:
    """The log's loop rows and notes (the header names the runtime, the stop its time)."""
    return [ln for ln in log.read_text().splitlines() if not ln.startswith(("# twrctl",
                                                                           "# stop"))]


def _serve(sim, prog: Path, args):
    r = sim.serve(robot_cmd(prog, *args), dict(os.environ), timeout=120)
    logs = sorted((prog / "logs").glob("run-*.csv"))
    return r, logs[0]


@pytest.mark.parametrize("wheel_rate,lookup", [("speed", "bilinear"), ("difference", "nearest")])
def test_both_runtimes_give_the_same_duties_on_recorded_inputs(tmp_path, c_tools, wheel_rate,
                                                               lookup):
    """A closed-loop run of the Python program on the fake brick (timing profile, jitter,
    gyro noise and bias, a drift step the observer tracks) is recorded: the clock's
    answers and every sensor reading. The tape is played back, open loop, to the Python
    program and to the C binary: every duty they write, at every one of its sleeps,
    is the same as the recording's, and so is every log row (every column, each to the
    digits the log keeps). Both runtimes do the same double arithmetic in the same order
    (C: soft-float, each operation correctly rounded, no fused multiply-add): nothing in
    the table's arithmetic allows a difference, and none is allowed."""
    table = lqr_table(lookup=lookup, period=0.015)  # what the fake brick's Python loop holds
    args = ("--initial-pitch", "8", "--duration", "4")
    settings = {"wheel_rate": wheel_rate, "gyro_drift_tau_s": 2.0}
    rec = LockstepSim(FakeBrick(tmp_path / "rec" / "sys"), pitch_deg=8.0, bias=1.3,
                      drift=(0.5, 0.4), seed=4)
    r0, log0 = _serve(rec, install(tmp_path / "rec" / "prog", "python", table, **settings),
                      args)
    # balanced for the duration, or fell (a fall's stop is compared too): either way more
    # than a hundred sleeps (calibration, waiting, balancing), every one compared below
    assert r0.rc in (0, 5), r0.stderr
    sleeps = [e for e in rec.tape if e[0] == b"S"]
    assert len(sleeps) > 100 and len({e[3] for e in sleeps}) > 20  # duties varied
    played = {}
    for rt in ("python", "c"):
        tape = TapeSim(FakeBrick(tmp_path / rt / "sys"), rec.tape0, rec.tape)
        r, log = _serve(tape, install(tmp_path / rt / "prog", rt, table, **settings), args)
        assert r.rc == r0.rc and tape.diverged is None, (rt, r.stderr, tape.diverged)
        screen = re.sub(r"log \S+\)", "log)", r.stdout)  # the log's path names its folder
        played[rt] = ([e[3] for e in tape.tape if e[0] == b"S"], _rows(log), screen)
    duties = [e[3] for e in sleeps]
    assert played["python"][0] == duties  # the tape is faithful: the same program, the same
    assert played["c"][0] == duties       # the C runtime: every duty, every sleep
    assert played["c"][1] == played["python"][1] == _rows(log0)
    assert played["c"][2] == played["python"][2]  # the screen's lines too
    header = json.loads(log0.read_text().splitlines()[0].split(" ", 3)[3])
    c_log = sorted((tmp_path / "c" / "prog" / "logs").glob("run-*.csv"))[0]
    c_header = json.loads(c_log.read_text().splitlines()[0].split(" ", 3)[3])
    assert c_header["runtime"] == "c" and header["runtime"] == "python"
    same = {k for k in header if k not in ("runtime", "python", "folder")}
    assert {k: c_header[k] for k in same} == {k: header[k] for k in same}


def test_the_binary_is_the_brick_s_and_has_no_vfp_of_its_own(tmp_path, c_tools):
    b = cruntime.build()
    assert cruntime.vfp_report(b.path) == {}
    head = b.data[:64]
    assert head[:4] == b"\x7fELF" and head[4] == 1 and head[18] == 40  # ELF32, EM_ARM
    hdr = subprocess.run([cruntime.READELF, "-h", "-l", "-A", str(b.path)],
                         capture_output=True, text=True, check=True).stdout
    assert "soft-float ABI" in hdr and "Version5 EABI" in hdr
    assert "INTERP" not in hdr  # static: no dynamic loader, no glibc of the brick
    assert "Tag_FP_arch" not in hdr and "Tag_ABI_VFP_args" not in hdr
    assert "Tag_CPU_arch: v5TE" in hdr
    # the broken copy: the same source built for a VFP core (softfp: the same calling
    # convention, so it links and runs under qemu) is refused, naming our functions
    vfp = cruntime.compile_to(tmp_path / "vfp", cflags=tuple(
        f for f in cruntime.CFLAGS if f != "-mfloat-abi=soft") + ("-mfloat-abi=softfp",
                                                                  "-mfpu=vfp"))
    bad = cruntime.vfp_report(vfp)
    assert {"est_update", "voltage"} & set(bad) or "loop_io" in " ".join(bad), bad
    assert "VFP instructions" in cruntime.refusal(bad)


def test_no_binary_is_shipped_and_a_missing_compiler_is_one_clear_line(tmp_path, monkeypatch,
                                                                         c_tools):
    pkg = Path(dep.__file__).parent / "robot"
    assert not list(pkg.rglob("twrbalance")) and not list(pkg.rglob("*.o"))
    monkeypatch.setenv("TWRCTL_C_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PATH", str(tmp_path))  # no cross compiler here
    with pytest.raises(DeployError, match="apt-get install gcc-arm-linux-gnueabi") as e:
        dep.make_bundle(lqr_table(), {}, "t", runtime="c")
    assert "\n" not in str(e.value) and "--runtime python" in str(e.value)
    with pytest.raises(DeployError, match="--runtime: expected one of python, c"):
        dep.make_bundle(lqr_table(), {}, "t", runtime="java")


def test_the_c_bundle_holds_the_binary_with_its_sha256(c_tools):
    b = dep.make_bundle(lqr_table(), {}, "t", runtime="c", now=0)
    names = {f.name: f for f in b.all_files}
    assert set(names) == {"twrbalance", "table.json", "config.json", "VERSION.json",
                          "SHA256SUMS"}
    binary = names["twrbalance"]
    assert binary.mode == 0o755 and binary.data == cruntime.build().data
    assert f"{hashlib.sha256(binary.data).hexdigest()}  twrbalance" in \
        names["SHA256SUMS"].data.decode()
    meta = json.loads(names["VERSION.json"].data)
    assert meta["runtime"] == "c" and meta["program"] == "twrbalance"
    py = dep.make_bundle(lqr_table(), {}, "t", now=0)
    assert py.runtime == "python" and py.version != b.version  # the content differs


def test_both_runtimes_refuse_the_same_bad_input_with_the_same_line(tmp_path, c_tools):
    """--check on bad tables and settings: the same exit code and the same message."""
    cases = {"checksum": lambda d, c: d["table"][0][0].__setitem__(0, 1.0),
             "grid": lambda d, c: d["grid"]["x3_deg"].__setitem__("step", 0.7),
             "period": lambda d, c: d.__setitem__("period_s", -1),
             "setting": lambda d, c: c.__setitem__("fall_limit_deg", 75),
             "unknown": lambda d, c: c.__setitem__("fall_limt_deg", 30),
             "type": lambda d, c: c.__setitem__("wheel_rate", 3)}
    for name, spoil in cases.items():
        out = {}
        for rt in ("python", "c"):
            prog = install(tmp_path / name / rt, rt, lqr_table())
            doc = json.loads((prog / "table.json").read_text())
            cfg = json.loads((prog / "config.json").read_text())
            spoil(doc, cfg)
            (prog / "table.json").write_text(json.dumps(doc))
            (prog / "config.json").write_text(json.dumps(cfg))
            r = subprocess.run(robot_cmd(prog, "--check"), capture_output=True, text=True,
                               timeout=60)
            out[rt] = (r.returncode, r.stderr.replace(str(prog), "PROG"))
        assert out["c"] == out["python"] and out["c"][0] == 2, (name, out)
    good = {}
    for rt in ("python", "c"):
        prog = install(tmp_path / "good" / rt, rt, lqr_table(lookup="bilinear"))
        r = subprocess.run(robot_cmd(prog, "--check"), capture_output=True, text=True,
                           timeout=60)
        good[rt] = json.loads(r.stdout)
    assert good["c"]["runtime"] == "c" and good["c"]["ok"] is True
    assert good["c"]["table"] == good["python"]["table"]
    assert good["c"]["config"] == good["python"]["config"]


def test_a_missing_tool_fails_in_ci_and_skips_elsewhere(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI must install them"):
        need_c_runtime()
    monkeypatch.setenv("CI", "")
    with pytest.raises(pytest.skip.Exception, match="apt-get install gcc-arm-linux-gnueabi"):
        need_c_runtime()


def test_deploy_with_the_c_runtime_runs_on_the_loopback_brick(tmp_path, c_tools):
    """deploy --runtime c over real SSH: the binary goes up with its sha256, the brick's
    sha256sum and the binary's own --check verify it, --run starts it with brickrun and
    --fetch-log brings its log back (this x86 stand-in runs the ARM binary under qemu-arm,
    as the brick's CPU runs it); --realtime asks for SCHED_FIFO and locked memory."""
    from typer.testing import CliRunner

    from sshd import start_sshd
    from twrctl.cli.main import app

    fake = FakeBrick(tmp_path / "sys")
    fake.close()
    server = start_sshd(tmp_path / "sshd", env={
        "TWRCTL_SYSFS_ROOT": str(fake.root),
        "TWRCTL_BRICK_EXEC": " ".join(cruntime.qemu_cmd(Path("x"))[:-1])})
    table = tmp_path / "t.json"
    table.write_text(json.dumps(lqr_table()))
    home = tmp_path / "home"
    try:
        def ev3(*args):
            r = CliRunner().invoke(app, ["deploy", "ev3", *args, *server.args(home), "--json"],
                                   env={"TWRCTL_SSH_PASSWORD": ""})
            assert r.exit_code == 0, r.output
            return json.loads(r.stdout.splitlines()[-1])

        out = ev3("push", str(table), "--runtime", "c",
                  "--setting", "calibration_s=0.1", "--setting", "calibration_settle_s=0",
                  "--setting", "start_countdown_s=0.2", "--setting", "watchdog_s=3",
                  "--setting", "overrun_limit_s=2")
        out.update(ev3("run", "--realtime", "--duration", "0.3"))
        out.update(ev3("log", "--log-dir", str(tmp_path / "logs")))
    finally:
        server.stop()
    folder = home / os.readlink(home / "current")
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        ["twrbalance", "table.json", "config.json", "VERSION.json", "SHA256SUMS"])
    assert (folder / "twrbalance").stat().st_mode & 0o777 == 0o755
    assert (folder / "twrbalance").read_bytes() == cruntime.build().data
    meta = json.loads((folder / "VERSION.json").read_text())
    assert meta["runtime"] == "c" and out["version"] == meta["version"]
    assert out["exit_code"] == 0 and out["log"]["stop"]["reason"] == "duration"
    assert out["log"]["loops"] > 10 and out["log"]["table_sha256"] == lqr_table()["sha256"]
    header = json.loads(Path(out["log"]["log"]).read_text().splitlines()[0].split(" ", 3)[3])
    assert header["runtime"] == "c"
    # --realtime: SCHED_FIFO and mlockall as far as the brick allows (here: root)
    assert header["realtime"] in ("fifo+mlock", "fifo", "mlock", "none")
    # the program stopped its motors; brickrun (>= 1.0.0) resets every motor after the end
    assert (fake.motors["outA"] / "command").read_text().strip() == "reset"
    assert int((fake.motors["outA"] / "duty_cycle_sp").read_text()) == 0


def test_the_probe_times_the_runtime_it_will_run(tmp_path, c_tools):
    """--probe --runtime c uploads the binary beside probe.py, which times the binary's
    own loop (its --time-loop: the same reads, writes and arithmetic): the fake brick
    charges the Python program's costs to the probe's lock-step clock, so numbers that
    are not those came from the binary (here the host's, under qemu; a brick's on a
    brick)."""
    import sys

    from test_robot_probe import QUICK, tilt
    from twrctl.deploy.profile import BrickProfile

    prog = tmp_path / "probe"
    prog.mkdir()
    for f in dep.program_files(dep.MODULES + (dep.PROBE,)) + dep.runtime_files("c"):
        (prog / f.name).write_bytes(f.data)
        (prog / f.name).chmod(f.mode)
    sim = LockstepSim(FakeBrick(tmp_path / "sys"), pitch_deg=0.0, hold=tilt,
                      lifted=lambda t: t < 6.5)
    out = tmp_path / "brick-profile.json"
    env = dict(os.environ, TWRCTL_BRICK_EXEC=" ".join(cruntime.qemu_cmd(Path("x"))[:-1]))
    r = sim.serve([sys.executable, str(prog / "probe.py"), "--out", str(out),
                   "--runtime-binary", str(prog / "twrbalance"), *QUICK], env, timeout=120)
    assert r.rc == 0, r.stdout + r.stderr
    assert "timing the loop of the c runtime" in r.stdout
    prof = BrickProfile.model_validate_json(out.read_text())
    assert prof.brick.model_dump()["runtime"] == "c" and "c runtime" in prof.description
    assert 0 < prof.sysfs_write_s < 1e-3 and prof.sysfs_write_s != pytest.approx(1.5e-3)
    assert 0 < prof.brick.loop_period_s < 4e-3  # the fake brick's Python loop: 6.2 ms
    assert (prof.brick.gyro_sign, prof.brick.left_polarity) == (1, "normal")  # wiring: as before


# ------------------------------------------------------------------ issue 27 in the C runtime

def _issue27():
    import test_robot_issue27 as t27

    return t27


ISSUE27_CHECKS = ["test_the_start_check_times_the_loop_as_it_runs",
                  "test_the_wheels_are_zeroed_when_the_motors_start",
                  "test_a_frozen_host_stops_the_robot_within_the_link_timeout",
                  "test_detached_and_a_link_timeout_exclude_each_other",
                  "test_the_leds_and_tones_say_what_the_program_does"]


@pytest.mark.parametrize("name", ISSUE27_CHECKS)
def test_the_issue_27_behaviour_in_the_c_runtime(tmp_path, c_tools, name, monkeypatch):
    """tests/test_robot_issue27.py's checks of program 3, run on the C runtime."""
    import test_robot_hil as hil

    monkeypatch.setattr(hil, "RUNTIME", "c")
    getattr(_issue27(), name)(tmp_path)


def test_the_issue_27_broken_copies_of_the_c_runtime_are_caught(tmp_path, c_tools,
                                                                 monkeypatch):
    """The broken copies of tests/test_robot_issue27.py, applied to the C source."""
    import test_robot_hil as hil

    from ev3_fakebrick import mutated_c

    t27 = _issue27()
    monkeypatch.setattr(hil, "RUNTIME", "c")
    stopped_motors = mutated_c(
        tmp_path / "m1", "twrbalance.c",
        "    motor_run_direct(&dev->m[0]); /* duty 0 first: run-direct acts on duty_cycle_sp "
        "at once */\n    motor_run_direct(&dev->m[1]);\n    cue_state(cue, \"waiting\", 0);",
        '    cue_state(cue, "waiting", 0);')
    assert t27.refused_at_13_ms(tmp_path / "r1", stopped_motors).rc != 8
    early_zero = mutated_c(tmp_path / "m2", "twrbalance.c",
                           "est_restart_wheels(Estimator *e)\n{\n    e->zero = 1;",
                           "est_restart_wheels(Estimator *e)\n{\n    (void)e;")
    rows, _ = hil.log_rows(t27.rolled(tmp_path / "r2", early_zero).logs[0])
    assert abs(rows["wheel_deg"][0] - rows["pitch_deg"][0]) > 80
    no_watch = mutated_c(tmp_path / "m3", "twrbalance.c",
                         "wd_start(a->has_link_timeout, a->link_timeout);",
                         "wd_start(0, a->link_timeout);")
    rc, _, took = t27.frozen_host(tmp_path / "r3", no_watch)
    assert rc != 9 and took is None
    amber = mutated_c(tmp_path / "m4", "twrbalance.c", '{"balancing", "green", 0, 1320, 200}',
                      '{"balancing", "amber", 0, 1320, 200}')
    r = hil.run(tmp_path / "r4", {"pitch_deg": 0.0}, robot=amber, duration_s=1)
    assert ("green", "1320") not in [(c, a[1]) for c, a in r.brick.beeps()]
    assert not r.running.any()
