"""`twrctl deploy ev3` over real SSH: an OpenSSH sshd on 127.0.0.1 stands in for the brick.

The brick's home is a temp folder (``--dir``); its /sys/class is a fake ev3dev
tree (``TWRCTL_SYSFS_ROOT`` set by the server); a fake ``brickrun`` runs the
program. Upload (``push``, and the spelling from before the verbs), checksums, the
``current`` switch, ``rollback``, ``run``, ``stop``, ``log``, ``replay``, ``probe``, kept
connections, host keys, authentication and failures half-way are tested.
"""
from __future__ import annotations

import hashlib
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3_fakebrick import FakeBrick, LockstepSim, lqr_table
from sshd import keygen, start_sshd

from twrctl.api import contract
from twrctl.cli.main import app
from twrctl.deploy import DeployError
from twrctl.deploy import ev3 as dep
from twrctl.deploy.ssh import Session, Target

# quick calibration and start; the watchdog and the overrun limit (real time here) are
# generous: a loaded test machine may stall a process for longer than a brick's 0.25 s
FAST_CAL = ["--setting", "calibration_s=0.1", "--setting", "calibration_settle_s=0",
            "--setting", "start_countdown_s=0.2", "--setting", "watchdog_s=3",
            "--setting", "overrun_limit_s=2"]


@pytest.fixture(scope="module")
def brick(tmp_path_factory):
    root = tmp_path_factory.mktemp("brick")
    FakeBrick(root / "sys").close()
    server = start_sshd(root / "sshd", env={"TWRCTL_SYSFS_ROOT": str(root / "sys"),
                                             "BRICKRUN_STOP_BUTTON": str(root / "button")})
    server.sys = root / "sys"
    server.button = root / "button"
    yield server
    server.stop()


def cli(*args, env=None):
    res = CliRunner().invoke(app, [str(a) for a in args], env=env or {"TWRCTL_SSH_PASSWORD": ""})
    return res


def table_file(tmp: Path, name="t.json", **kw) -> Path:
    p = tmp / name
    p.write_text(json.dumps(lqr_table(**kw)))
    return p


def target(brick, **kw) -> Target:
    return Target(host=brick.host, port=brick.port, user=brick.user,
                  known_hosts=brick.known_hosts(), identities=(brick.client_key,),
                  use_default_keys=False, use_agent=False, **kw)


def current(home: Path) -> str:
    return os.readlink(home / "current")


# ------------------------------------------------------------------ deploy, verify, switch

def test_deploy_uploads_verifies_and_switches_current(brick, tmp_path):
    home = tmp_path / "home"
    res = cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home), "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout.strip().splitlines()[-1])
    contract.validate(out)  # the --json contract
    assert out["table"]["grid"]["x3_deg"].keys() == {"lo", "hi", "step"}
    vid = out["version"]
    assert current(home) == f"versions/{vid}" and not (home / "previous").exists()
    folder = home / "versions" / vid
    names = sorted(p.name for p in folder.iterdir() if p.name != "__pycache__")  # --check
    assert names == sorted(["twrbalance.py", "controller.py", "ev3io.py", "lut.py", "table.json",
                            "config.json", "VERSION.json", "SHA256SUMS"])
    prog = folder / "twrbalance.py"
    assert prog.stat().st_mode & 0o777 == 0o755
    assert (folder / "lut.py").stat().st_mode & 0o777 == 0o644
    data = prog.read_bytes()
    assert data.startswith(b"#!/usr/bin/env python3\n") and b"\r\n" not in data
    # every file matches its checksum and the local package
    for line in (folder / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split("  ")
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest
    src = Path(dep.__file__).parent / "robot" / "twrbalance.py"
    assert data == src.read_bytes().replace(b"\r\n", b"\n")
    table = json.loads((folder / "table.json").read_text())
    assert table["sha256"] == out["table"]["sha256"] == lqr_table()["sha256"]
    cfg = json.loads((folder / "config.json").read_text())
    assert cfg["log_dir"] == "../../logs" and cfg["left_motor"] == "outD"
    assert not [p for p in (home / "versions").iterdir() if p.name.startswith(".")]


def test_the_old_spelling_pushes_and_a_kept_brick_reaches_it(brick, tmp_path):
    """`deploy ev3 SOURCE [options]` (before the verbs) pushes, its robot options kept;
    `brick save` keeps the connection, `--brick` uses it."""
    home = tmp_path / "home"
    env = {"TWRCTL_SSH_PASSWORD": "", "XDG_CONFIG_HOME": str(tmp_path / "cfg")}
    args = brick.args(home)
    r = cli("deploy", "ev3", *args[:4], table_file(tmp_path), *args[4:], "--fall-limit", "30",
            "--left-port", "outB", "--json", env=env)
    assert r.exit_code == 0, r.output
    vid = json.loads(r.stdout.splitlines()[-1])["version"]
    assert current(home) == f"versions/{vid}"
    cfg = json.loads((home / "current" / "config.json").read_text())
    assert cfg["fall_limit_deg"] == 30 and cfg["left_motor"] == "outB"
    assert cli("deploy", "ev3", "brick", "save", "b", *args, env=env).exit_code == 0
    r = cli("deploy", "ev3", "--brick", "b", "status", "--json", env=env)
    assert r.exit_code == 0, r.output
    assert contract.validate(json.loads(r.stdout.splitlines()[-1])).status.current == vid


def test_redeploy_keeps_previous_and_rollback_restores_it(brick, tmp_path):
    home = tmp_path / "home"
    a = cli("deploy", "ev3", "push", table_file(tmp_path, "a.json"), *brick.args(home), "--json")
    va = json.loads(a.stdout.splitlines()[-1])["version"]
    same = cli("deploy", "ev3", "push", table_file(tmp_path, "a.json"), *brick.args(home), "--json")
    assert json.loads(same.stdout.splitlines()[-1])["unchanged"] is True
    b = cli("deploy", "ev3", "push", table_file(tmp_path, "b.json", lookup="bilinear"),
            *brick.args(home), "--setting", "fall_limit_deg=30", "--json")
    assert b.exit_code == 0, b.output
    vb = json.loads(b.stdout.splitlines()[-1])["version"]
    assert vb != va
    assert current(home) == f"versions/{vb}" and os.readlink(home / "previous") == \
        f"versions/{va}"
    assert json.loads((home / "current" / "config.json").read_text())["fall_limit_deg"] == 30
    r = cli("deploy", "ev3", "rollback", *brick.args(home), "--json")
    assert r.exit_code == 0, r.output
    doc = contract.validate(json.loads(r.stdout.splitlines()[-1]))
    st = contract.validate(json.loads(cli("deploy", "ev3", "status", *brick.args(home),
                                          "--json").stdout.splitlines()[-1])).status
    assert doc.current == va and st.current == va and va in st.versions
    assert current(home) == f"versions/{va}" and not (home / "previous").exists()
    assert json.loads((home / "current" / "table.json").read_text())["lookup"] == "nearest"
    again = cli("deploy", "ev3", "rollback", *brick.args(home))
    assert again.exit_code == 2 and "no previous version" in again.output
    assert current(home) == f"versions/{va}"


def test_rollback_refuses_a_damaged_previous_version(brick, tmp_path):
    home = tmp_path / "home"
    cli("deploy", "ev3", "push", table_file(tmp_path, "a.json"), *brick.args(home))
    cli("deploy", "ev3", "push", table_file(tmp_path, "b.json", period=0.005), *brick.args(home))
    cur = current(home)
    prev = home / os.readlink(home / "previous")
    (prev / "lut.py").write_text("# tampered\n")
    r = cli("deploy", "ev3", "rollback", *brick.args(home))
    assert r.exit_code == 2 and "checksum" in r.output and "lut.py" in r.output
    assert current(home) == cur


def test_prune_keeps_current_previous_and_the_newest(brick, tmp_path):
    home = tmp_path / "home"
    made = []
    for k in range(3):
        r = cli("deploy", "ev3", "push", table_file(tmp_path, f"{k}.json", period=0.004 + k * 1e-3),
                *brick.args(home), "--keep", "1", "--json")
        assert r.exit_code == 0, r.output
        made.append(json.loads(r.stdout.splitlines()[-1])["version"])
    left = sorted(p.name for p in (home / "versions").iterdir())
    assert left == made[1:]  # the oldest went; previous is kept although keep is 1
    assert {current(home), os.readlink(home / "previous")} == {f"versions/{v}" for v in left}


def test_dry_run_lists_the_files_and_connects_to_nothing(tmp_path):
    res = cli("deploy", "ev3", "push", table_file(tmp_path), "--host", "127.0.0.1", "--port", "1",
              "--dir", str(tmp_path / "never"), "--dry-run")
    assert res.exit_code == 0, res.output
    for name in ("twrbalance.py", "table.json", "config.json", "SHA256SUMS", "mode 755",
                 "sha256sum -c", "current ->"):
        assert name in res.stdout
    assert not (tmp_path / "never").exists()


# ------------------------------------------------------------------ bad input, failures

def test_a_table_for_another_robot_is_refused_before_connecting(tmp_path):
    home = tmp_path / "home"
    doc = lqr_table(system="cartpole")
    bad = tmp_path / "cp.json"
    bad.write_text(json.dumps(doc))
    args = ["--host", "127.0.0.1", "--port", "1", "--dir", str(home)]
    r = cli("deploy", "ev3", "push", bad, *args)
    assert r.exit_code == 2 and "system" in r.output and "cartpole" in r.output
    hot = tmp_path / "hot.json"
    hot.write_text(json.dumps(lqr_table(vmax=48.0)))
    r = cli("deploy", "ev3", "push", hot, *args)
    assert r.exit_code == 2 and "48 V" in r.output
    nogrid = tmp_path / "g.json"
    doc = lqr_table()
    doc["table"][3][4][2] += 1.0  # edited after writing: the checksum no longer matches
    nogrid.write_text(json.dumps(doc))
    r = cli("deploy", "ev3", "push", nogrid, *args)
    assert r.exit_code == 2 and "sha256" in r.output and "checksum" in r.output
    upright = tmp_path / "up.json"
    upright.write_text(json.dumps(lqr_table(x3=(2, 20, 1))))
    r = cli("deploy", "ev3", "push", upright, *args)
    assert r.exit_code == 2 and "grid.x3_deg" in r.output and "upright" in r.output
    r = cli("deploy", "ev3", "push", "scenarios/thesis/cartpole-lqr.yaml", *args)
    assert r.exit_code == 2 and "two-wheeled" in r.output
    r = cli("deploy", "ev3", "push", "scenarios/thesis/twr-ec60-lqr-hard-48v.yaml", *args)
    assert r.exit_code == 2 and "ev3-large" in r.output
    assert not home.exists()


def test_unknown_host_key_is_refused_unless_explicitly_accepted(brick, tmp_path):
    home = tmp_path / "home"
    kh = tmp_path / "known_hosts"
    kh.write_text("")
    t = table_file(tmp_path)
    r = cli("deploy", "ev3", "push", t, *brick.args(home, known_hosts=kh))
    assert r.exit_code == 2
    assert "--accept-new-host-key" in r.output and "SHA256:" in r.output
    assert "same host keys" in r.output and not home.exists()
    r = cli("deploy", "ev3", "push", t, *brick.args(home, known_hosts=kh), "--accept-new-host-key")
    assert r.exit_code == 0, r.output
    assert kh.read_text().split()[:2] == [f"[127.0.0.1]:{brick.port}",
                                          brick.host_pub.split()[0]]
    # a key that differs from the recorded one is refused, even with the flag
    other = keygen(tmp_path / "other")
    brick.known_hosts(kh, pub=" ".join(Path(f"{other}.pub").read_text().split()[:2]))
    r = cli("deploy", "ev3", "push", t, *brick.args(home, known_hosts=kh), "--accept-new-host-key")
    assert r.exit_code == 2 and "does not match" in r.output and "ssh-keygen -R" in r.output


def test_wrong_key_and_wrong_password_are_refused_clearly(brick, tmp_path):
    stranger = keygen(tmp_path / "stranger")
    args = brick.args(tmp_path / "home")
    i = args.index("--identity")
    args[i + 1] = str(stranger)
    r = cli("deploy", "ev3", "status", *args, env={"HOME": str(tmp_path)})
    assert r.exit_code == 2 and "authentication" in r.output and "no key was accepted" in \
        r.output
    r = cli("deploy", "ev3", "status", *args,
            env={"HOME": str(tmp_path), "TWRCTL_SSH_PASSWORD": "not-the-password"})
    assert r.exit_code == 2 and "the password was wrong" in r.output
    assert "not-the-password" not in r.output


def test_unreachable_hosts_give_one_clear_message(tmp_path):
    from sshd import free_port

    r = cli("deploy", "ev3", "status", "--host", "127.0.0.1", "--port", free_port())
    assert r.exit_code == 2 and "refused the connection" in r.output
    r = cli("deploy", "ev3", "status", "--host", "brick.invalid")
    assert r.exit_code == 2 and "cannot resolve" in r.output
    assert "Traceback" not in r.output
    with socket.socket() as srv:  # something that is not an SSH server hangs up at once
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        th = threading.Thread(target=lambda: srv.accept()[0].close())
        th.start()
        # a real process: pytest's log capture would hide paramiko's own tracebacks
        code = "from twrctl.cli.main import app; app()"
        p = subprocess.run([sys.executable, "-c", code, "deploy", "ev3", "status", "--host",
                            "127.0.0.1", "--port", str(srv.getsockname()[1])],
                           capture_output=True, text=True, timeout=60)
        th.join(10)
    assert p.returncode == 2 and "SSH handshake with 127.0.0.1" in p.stderr
    assert "Traceback" not in p.stderr and "Exception" not in p.stderr


def _bundle(tmp_path, **kw):
    return dep.make_bundle(lqr_table(**kw), {"log_dir": "../../logs"}, "test")


def _deployed(brick, home, **kw):
    with Session.open(target(brick)) as s:
        return dep.deploy(s, _bundle(None, **kw), dep.Layout(str(home))).version


def test_a_connection_broken_half_way_leaves_the_previous_version(brick, tmp_path):
    home = tmp_path / "home"
    first = _deployed(brick, home)

    def cut(msg):
        if msg.startswith("uploaded table.json"):
            brick.kill_sessions()

    with pytest.raises(DeployError, match="connection|failed"):
        with Session.open(target(brick)) as s:
            dep.deploy(s, _bundle(tmp_path, period=0.006), dep.Layout(str(home)), progress=cut)
    assert current(home) == f"versions/{first}"
    # the next deploy clears the half-written upload and works
    second = _deployed(brick, home, period=0.006)
    assert current(home) == f"versions/{second}"
    assert sorted(p.name for p in (home / "versions").iterdir()) == sorted([first, second])


def test_a_file_changed_before_the_switch_is_caught_and_nothing_switches(brick, tmp_path):
    home = tmp_path / "home"
    first = _deployed(brick, home)
    bundle = _bundle(tmp_path, period=0.005)

    def tamper(msg):
        if msg.startswith("uploaded lut.py"):
            inc = home / "versions" / f".incoming-{bundle.version}"
            (inc / "lut.py").write_bytes(b"# corrupted on the way\n")

    with pytest.raises(DeployError, match="checksum check on the brick failed.*lut.py"):
        with Session.open(target(brick)) as s:
            dep.deploy(s, bundle, dep.Layout(str(home)), progress=tamper)
    assert current(home) == f"versions/{first}"
    assert [p.name for p in (home / "versions").iterdir()] == [first]


def test_a_full_disk_leaves_the_previous_version(brick, tmp_path):
    home = tmp_path / "home"
    server = start_sshd(tmp_path / "sshd", env={"TWRCTL_SYSFS_ROOT": str(brick.sys)},
                        log=False)
    try:
        first = _deployed(server, home)
        old = resource.prlimit(server.proc.pid, resource.RLIMIT_FSIZE)
        # new sessions inherit the limit: no file beyond the program's can be written (the
        # table is bigger), as when the brick's storage is full
        limit = max(len(f.data) for f in dep.program_files()) + 1024
        resource.prlimit(server.proc.pid, resource.RLIMIT_FSIZE, (limit, old[1]))
        with pytest.raises(DeployError) as exc:
            with Session.open(target(server)) as s:
                dep.deploy(s, _bundle(tmp_path, period=0.007), dep.Layout(str(home)))
    finally:
        server.stop()
    assert "table.json" in str(exc.value)
    assert current(home) == f"versions/{first}"


def test_a_deploy_folder_that_is_a_file_is_refused(brick, tmp_path):
    (tmp_path / "home").write_text("not a folder")
    r = cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(tmp_path / "home"))
    assert r.exit_code == 2 and "not a folder" in r.output


# ------------------------------------------------------------------ run, logs, stop

def test_run_and_fetch_log_over_ssh(brick, tmp_path):
    home = tmp_path / "home"
    logs = tmp_path / "logs"
    r = cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home), *FAST_CAL)
    assert r.exit_code == 0, r.output
    r = cli("deploy", "ev3", "run", *brick.args(home), "--duration", "0.3", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])
    contract.validate(out)
    assert out["exit_code"] == 0 and out["stop"] == "ended normally"
    assert not out["stop_button"]
    r = cli("deploy", "ev3", "log", *brick.args(home), "--log-dir", logs, "--figure",
            tmp_path / "r.png", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])
    contract.validate(out)
    log = out["log"]
    assert log["stop"]["reason"] == "duration" and log["loops"] > 20
    assert log["table_sha256"] == lqr_table()["sha256"]
    assert 14.5 < log["dt_mean_ms"] < 22  # the real clock, period 15 ms
    fetched = Path(log["log"])
    assert fetched.parent == logs and fetched.exists()
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
    assert os.readlink(home / "logs" / "latest") == fetched.name
    assert not (home / "logs" / "twrbalance.pid").exists()
    # the motors of the (static) brick were stopped, then reset by brickrun (>= 1.0.0 does
    # after every end)
    assert (brick.sys / "tacho-motor" / "motor4" / "command").read_text().strip() == "reset"


def test_stop_interrupts_a_running_controller(brick, tmp_path):
    home = tmp_path / "home"
    assert cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home),
               *FAST_CAL).exit_code == 0
    done = {}

    def runner():
        with Session.open(target(brick)) as s:
            done["rc"] = dep.run(s, dep.Layout(str(home)), [], timeout=60).rc

    th = threading.Thread(target=runner)
    th.start()
    pid = home / "logs" / "twrbalance.pid"
    deadline = time.monotonic() + 20
    while not (pid.exists() and (home / "logs" / "latest").exists()) and \
            time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    r = cli("deploy", "ev3", "stop", *brick.args(home), "--json")
    th.join(30)
    assert r.exit_code == 0, r.output
    assert contract.validate(json.loads(r.stdout.splitlines()[-1])).stopped is True
    got = cli("deploy", "ev3", "log", *brick.args(home), "--log-dir", tmp_path / "logs")
    assert got.exit_code == 0 and "stop: stopped" in got.output, got.output
    assert done["rc"] == 0
    text = (home / "logs" / os.readlink(home / "logs" / "latest")).read_text()
    assert '"reason": "stopped"' in text and "SIGINT" in text


def test_a_missing_gyro_is_reported_from_the_brick(tmp_path):
    fake = FakeBrick(tmp_path / "sys", gyro=False)
    fake.close()
    server = start_sshd(tmp_path / "sshd", env={"TWRCTL_SYSFS_ROOT": str(fake.root)})
    try:
        home = tmp_path / "home"
        r = cli("deploy", "ev3", "push", table_file(tmp_path), *server.args(home))
        assert r.exit_code == 0, r.output
        r = cli("deploy", "ev3", "run", *server.args(home), "--duration", "1")
    finally:
        server.stop()
    assert r.exit_code == 1
    assert "no lego-ev3-gyro found" in r.output and "motors untouched" in r.output
    assert "the program ended: device missing or unusable (exit 3)" in r.output
    # untouched by the program; brickrun resets every tacho motor after every end
    assert (fake.motors["outA"] / "command").read_text().strip() in ("", "reset")


def test_balance_end_to_end_over_ssh_in_lock_step(tmp_path):
    """Deploy a scenario over SSH, --run it: the program balances the simulated robot."""
    fake = FakeBrick(tmp_path / "sys", battery_v=8.3)
    # the ideal tacho: with the driver's speed the scenario's gains do not keep it up
    # (studies/wheel-rate.yaml); the replay simulates the driver's, so its RMS is not
    # checked here (test_robot_hil's replay test)
    sim = LockstepSim(fake, pitch_deg=10.0, tacho="ideal")
    sock = str(tmp_path / "ls.sock")
    srv, _ = sim.listen(sock)
    server = start_sshd(tmp_path / "sshd", env={"TWRCTL_SYSFS_ROOT": str(fake.root),
                                                 "TWRCTL_LOCKSTEP": sock})
    try:
        th = threading.Thread(target=sim.serve_one, args=(srv,), kwargs={"timeout": 60})
        th.start()
        home = tmp_path / "home"
        r = cli("deploy", "ev3", "push", "scenarios/robot/twr-ev3-lqr.yaml", *server.args(home),
                "--setting", "initial_pitch_deg=10", "--setting", "start_within_deg=15",
                "--setting", "start_countdown_s=0.2", "--setting", "watchdog_s=5")
        assert r.exit_code == 0, r.output
        r = cli("deploy", "ev3", "run", *server.args(home), "--duration", "3")
        assert r.exit_code == 0, r.output
        th.join(60)
        r = cli("deploy", "ev3", "replay", *server.args(home), "--log-dir", tmp_path / "logs",
                "--json")
    finally:
        server.stop()
        srv.close()
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])
    assert out["log"]["stop"]["reason"] == "duration"
    rep = out["replay"]  # the run's table fetched from its version folder, re-simulated
    assert rep["loops"] > 150 and rep["rms_pitch_deg"] >= 0
    assert Path(rep["plot"]).read_bytes()[:4] == b"\x89PNG"
    run = sim.result(0, "")
    pitch = abs(run.x[run.running][:, 2]) * 57.29577951308232
    t = run.t[run.running]
    assert pitch[0] > 9.9 and pitch[t > t[-1] - 1.0].max() < 0.5  # upright over the last second



# ------------------------------------------------------------------ the robot's side of a run

def _wait_for(pred, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.05)
    return pred()


def _balancing(home):
    latest = home / "logs" / "latest"
    return latest.exists() and len(latest.read_text().splitlines()) > 5


def _motors(sys_root) -> set[str]:
    return {(sys_root / "tacho-motor" / m / "command").read_text().strip()
            for m in ("motor4", "motor7")}


@pytest.mark.parametrize("version,rc", [("1.2.1", 0), ("1.2.0", 1)])
def test_the_stop_button_is_reported_as_such(tmp_path, version, rc):
    """brickrun 1.2.1 and later: "Program ended by stop button", exit 0; before: "Remote
    process ended due to signal", exit 1. Either way deploy says the button ended it (and
    exits 0: a normal way to end a run), and brickrun reset every motor."""
    FakeBrick(tmp_path / "sys").close()
    brick = start_sshd(tmp_path / "sshd", env={"TWRCTL_SYSFS_ROOT": str(tmp_path / "sys"),
                                                "BRICKRUN_STOP_BUTTON": str(tmp_path / "b"),
                                                "BRICKRUN_VERSION": version})
    brick.sys, brick.button = tmp_path / "sys", tmp_path / "b"
    try:
        home = tmp_path / "home"
        assert cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home),
                   *FAST_CAL).exit_code == 0
        res = {}
        th = threading.Thread(target=lambda: res.update(r=cli(
            "deploy", "ev3", "run", *brick.args(home), "--json")))
        th.start()
        assert _wait_for(lambda: _balancing(home))
        brick.button.write_text("")  # the person presses the back button
        th.join(30)
        out = json.loads(res["r"].stdout.splitlines()[-1])
        assert res["r"].exit_code == 0, res["r"].output
        assert out["exit_code"] == rc and out["stop_button"]
        assert "stop (back) button" in out["stop"]
        assert ("SIGKILL" if version == "1.2.1" else "before 1.2.1") in out["stop"]
        assert "unexpected error" not in res["r"].output
        assert _motors(brick.sys) == {"reset"}  # brickrun reset them; the program could not
        log = (home / "logs" / os.readlink(home / "logs" / "latest")).read_text()
        assert "# stop " not in log  # killed: no handler ran
        st = cli("deploy", "ev3", "status", *brick.args(home))
        assert "no controller is running" in st.output and "stale" not in st.output.split(
            "running_pid")[0]
        stop = cli("deploy", "ev3", "stop", *brick.args(home), "--json")
        out = json.loads(stop.stdout.splitlines()[-1])
        assert out["stopped"] is False and out["pid_file"] == "stale"
    finally:
        brick.stop()


def test_brickrun_resets_the_motors_after_every_end(brick, tmp_path):
    home = tmp_path / "home"
    assert cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home),
               *FAST_CAL).exit_code == 0
    r = cli("deploy", "ev3", "run", *brick.args(home), "--duration", "0.5", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout.splitlines()[-1])["stop"] == "ended normally"
    assert _motors(brick.sys) == {"reset"}  # the program stopped them, brickrun reset them


def test_a_frozen_laptop_stops_the_robot_within_the_link_timeout(brick, tmp_path):
    """The host process frozen (SIGSTOP) with its SSH connection open: no FIN, no more
    heartbeats. The robot stops within --link-timeout (1 s), not --timeout (15 s)."""
    home = tmp_path / "home"
    assert cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home),
               *FAST_CAL).exit_code == 0
    host = subprocess.Popen([sys.executable, "-m", "twrctl", "deploy", "ev3", "run",
                             *map(str, brick.args(home)), "--timeout", "15"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, TWRCTL_SSH_PASSWORD=""))
    try:
        assert _wait_for(lambda: _balancing(home), 60)
        host.send_signal(signal.SIGSTOP)
        t0 = time.monotonic()
        latest = home / "logs" / "latest"
        assert _wait_for(lambda: "# stop " in latest.read_text(), 10)
        took = time.monotonic() - t0
        stop = json.loads(latest.read_text().splitlines()[-1][len("# stop "):])
        assert stop["reason"] == "lost" and "limit 1 s" in stop["message"], stop
        assert took < 1.0 + 1.0, took  # the link timeout and the log's last write
        assert _wait_for(lambda: _motors(brick.sys) <= {"stop", "reset"}, 5)
        print(f"frozen laptop: the robot stopped {took:.2f} s after the freeze")
    finally:
        host.send_signal(signal.SIGCONT)
        host.kill()
        host.wait()


class Proxy:
    """A TCP relay to the brick's sshd; ``freeze()`` drops every byte from then on without
    closing anything (a silent Wi-Fi drop); ``close()`` ends it."""

    def __init__(self, port: int):
        self.up = port
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(4)
        self.port = self.srv.getsockname()[1]
        self.frozen = False
        self.socks = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                a, _ = self.srv.accept()
            except OSError:
                return
            b = socket.create_connection(("127.0.0.1", self.up))
            self.socks += [a, b]
            for src, dst in ((a, b), (b, a)):
                threading.Thread(target=self._pump, args=(src, dst), daemon=True).start()

    def _pump(self, src, dst):
        while True:
            try:
                data = src.recv(65536)
                if not data:
                    break
                if not self.frozen:
                    dst.sendall(data)
            except OSError:
                break

    def freeze(self):
        self.frozen = True

    def close(self):
        for s in self.socks + [self.srv]:
            try:
                s.close()
            except OSError:
                pass


def test_a_dropped_connection_is_reported_in_time_and_stops_the_robot(brick, tmp_path):
    home = tmp_path / "home"
    assert cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home),
               *FAST_CAL).exit_code == 0
    proxy = Proxy(brick.port)
    args = brick.args(home)
    args[args.index("--port") + 1] = str(proxy.port)
    kh = brick.known_hosts(tmp_path / "kh")
    kh.write_text(f"[127.0.0.1]:{proxy.port} {brick.host_pub}\n")
    args[args.index("--known-hosts") + 1] = str(kh)
    res = {}
    th = threading.Thread(target=lambda: res.update(r=cli(
        "deploy", "ev3", "run", *args, "--timeout", "3")))
    try:
        th.start()
        assert _wait_for(lambda: _balancing(home))
        assert _motors(brick.sys) == {"run-direct"}
        t_cut = time.monotonic()
        proxy.freeze()
        th.join(30)
        took = time.monotonic() - t_cut
        r = res["r"]
        assert r.exit_code == 2 and "lost the connection" in r.output, r.output
        assert "nothing heard for 3 s" in r.output and "Traceback" not in r.output
        assert took < 3 + 3, took  # within the timeout (and a poll)
        latest = home / "logs" / "latest"
        assert _wait_for(lambda: "# stop " in latest.read_text(), 15)
        stop = json.loads(latest.read_text().splitlines()[-1][len("# stop "):])
        assert stop["reason"] == "lost" and "no word from it" in stop["message"]
        assert stop["message"].endswith("(limit 1 s); motors stopped")  # not --timeout
        assert _wait_for(lambda: _motors(brick.sys) <= {"stop", "reset"}, 5)
        assert "live " in r.output  # the live line ran until the drop
    finally:
        proxy.close()


def test_probe_over_ssh_keeps_the_profile_and_later_deploys_use_it(tmp_path):
    from test_robot_probe import QUICK, tilt

    fake = FakeBrick(tmp_path / "sys", mirrored=("outD",), gyro_reversed=True)
    sim = LockstepSim(fake, pitch_deg=0.0, hold=tilt, lifted=lambda t: t < 6.5)
    sock = str(tmp_path / "ls.sock")
    srv, _ = sim.listen(sock)
    server = start_sshd(tmp_path / "sshd", env={"TWRCTL_SYSFS_ROOT": str(fake.root),
                                                 "TWRCTL_LOCKSTEP": sock})
    home, prof = tmp_path / "home", tmp_path / "config" / "bricks" / "b.json"
    opts = [x for k, v in zip(QUICK[::2], QUICK[1::2])
            for x in ("--option", f"{k[2:]}={v}")]
    try:
        th = threading.Thread(target=sim.serve_one, args=(srv,), kwargs={"timeout": 60})
        th.start()
        r = cli("deploy", "ev3", "probe", *server.args(home), *opts, "--profile", prof,
                "--json")
        th.join(60)
    finally:
        server.stop()
        srv.close()
        sim.result(0, "")  # closes the brick and its inotify watch
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])["probe"]
    assert (out["gyro_sign"], out["left_polarity"], out["right_polarity"]) == \
        (-1, "inversed", "normal")
    assert json.loads(prof.read_text())["brick"]["gyro_sign"] == -1
    # a later deploy: the wiring goes into the robot's settings, a faster table is refused
    args = ["--host", "127.0.0.1", "--port", "1", "--profile", prof, "--dry-run"]
    r = cli("deploy", "ev3", "push", table_file(tmp_path, period=0.004), *args)
    assert r.exit_code == 2 and "holds" in r.output and "implementation.period=" in r.output
    b = dep.make_bundle(lqr_table(), {"gyro_sign": -1, "left_polarity": "inversed"}, "t")
    cfg = json.loads([f for f in b.files if f.name == "config.json"][0].data)
    assert cfg["left_polarity"] == "inversed" and cfg["right_polarity"] is None
    r = cli("deploy", "ev3", "push", table_file(tmp_path, "ok.json"), *args, "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout.splitlines()[-1])["profile"] == str(prof)



def test_ctrl_c_on_the_laptop_stops_the_robot(brick, tmp_path):
    import signal

    home = tmp_path / "home"
    assert cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home),
               *FAST_CAL).exit_code == 0
    code = "from twrctl.cli.main import app; app()"
    p = subprocess.Popen([sys.executable, "-c", code, "deploy", "ev3", "run",
                          *brick.args(home)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        assert _wait_for(lambda: _balancing(home))
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert "stopping the robot" in err and "Traceback" not in err
    latest = home / "logs" / "latest"
    assert _wait_for(lambda: "# stop " in latest.read_text(), 10)
    stop = json.loads(latest.read_text().splitlines()[-1][len("# stop "):])
    # SIGINT; on a loaded machine the 1 s link timeout may come first (the interrupted
    # host beats no more): either way the motors stop
    assert (stop["reason"] == "stopped" and "SIGINT" in stop["message"]
            or stop["reason"] == "lost"), stop
    assert _motors(brick.sys) <= {"stop", "reset"}


def test_a_silent_drop_during_an_upload_times_out_and_switches_nothing(brick, tmp_path):
    home = tmp_path / "home"
    first = _deployed(brick, home)
    proxy = Proxy(brick.port)
    kh = tmp_path / "kh"
    kh.write_text(f"[127.0.0.1]:{proxy.port} {brick.host_pub}\n")
    t = Target(host=brick.host, port=proxy.port, user=brick.user, known_hosts=kh,
               identities=(brick.client_key,), use_default_keys=False, use_agent=False,
               timeout=2.0)

    def drop(msg):
        if msg.startswith("uploaded twrbalance.py"):
            proxy.freeze()
            drop.t = time.monotonic()

    try:
        with pytest.raises(DeployError) as exc:
            with Session.open(t) as s:
                dep.deploy(s, _bundle(tmp_path, period=0.011), dep.Layout(str(home)),
                           progress=drop)
        took = time.monotonic() - drop.t
    finally:
        proxy.close()
    print(f"silent drop: {took:.2f} s to: {exc.value}")
    assert "no answer within the timeout" in str(exc.value) and took < 2.0 + 3.0, took
    assert current(home) == f"versions/{first}"


def test_sessions_keep_alive_and_time_out_sftp(brick):
    with Session.open(target(brick, timeout=4.0, keepalive=3.0)) as s:
        assert s.client.get_transport().packetizer._Packetizer__keepalive_interval == 3
        assert s.sftp.get_channel().gettimeout() == 4.0


def test_a_detached_run_needs_no_host(brick, tmp_path):
    """--run --detached returns at once; the program runs on without the connection (no
    link watch) until its duration."""
    home = tmp_path / "home"
    assert cli("deploy", "ev3", "push", table_file(tmp_path), *brick.args(home),
               *FAST_CAL).exit_code == 0
    r = cli("deploy", "ev3", "run", *brick.args(home), "--detached", "--duration", "1.5")
    assert r.exit_code == 0 and "started detached" in r.output, r.output
    latest = home / "logs" / "latest"
    assert _wait_for(lambda: latest.exists() and "# stop " in latest.read_text(), 30)
    lines = latest.read_text().splitlines()
    header = json.loads(lines[0].split(" ", 3)[3])
    stop = json.loads(lines[-1][len("# stop "):])
    assert header["link_timeout_s"] is None and stop["reason"] == "duration", stop
    bad = cli("deploy", "ev3", "run", *brick.args(home), "--detached", "--realtime")
    assert bad.exit_code == 2 and "--realtime is for a watched run" in bad.output
