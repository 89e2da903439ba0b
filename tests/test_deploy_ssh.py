"""`twrctl deploy ev3` over real SSH: an OpenSSH sshd on 127.0.0.1 stands in for the brick.

The brick's home is a temp folder (``--dir``); its /sys/class is a fake ev3dev
tree (``TWRCTL_SYSFS_ROOT`` set by the server); a fake ``brickrun`` runs the
program. Upload, checksums, the ``current`` switch, rollback, --run and
--fetch-log, host keys, authentication and failures half-way are tested.
"""
from __future__ import annotations

import hashlib
import json
import os
import resource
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

from twrctl.cli import contract
from twrctl.cli.main import app
from twrctl.deploy import DeployError
from twrctl.deploy import ev3 as dep
from twrctl.deploy.ssh import Session, Target

FAST_CAL = ["--setting", "calibration_s=0.1", "--setting", "calibration_settle_s=0"]


@pytest.fixture(scope="module")
def brick(tmp_path_factory):
    root = tmp_path_factory.mktemp("brick")
    FakeBrick(root / "sys").close()
    server = start_sshd(root / "sshd", env={"TWRCTL_SYSFS_ROOT": str(root / "sys")})
    server.sys = root / "sys"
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
    res = cli("deploy", "ev3", table_file(tmp_path), *brick.args(home), "--json")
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


def test_redeploy_keeps_previous_and_rollback_restores_it(brick, tmp_path):
    home = tmp_path / "home"
    a = cli("deploy", "ev3", table_file(tmp_path, "a.json"), *brick.args(home), "--json")
    va = json.loads(a.stdout.splitlines()[-1])["version"]
    same = cli("deploy", "ev3", table_file(tmp_path, "a.json"), *brick.args(home), "--json")
    assert json.loads(same.stdout.splitlines()[-1])["unchanged"] is True
    b = cli("deploy", "ev3", table_file(tmp_path, "b.json", lookup="bilinear"),
            *brick.args(home), "--fall-limit", "30", "--json")
    assert b.exit_code == 0, b.output
    vb = json.loads(b.stdout.splitlines()[-1])["version"]
    assert vb != va
    assert current(home) == f"versions/{vb}" and os.readlink(home / "previous") == \
        f"versions/{va}"
    assert json.loads((home / "current" / "config.json").read_text())["fall_limit_deg"] == 30
    r = cli("deploy", "ev3", *brick.args(home), "--rollback", "--status", "--json")
    assert r.exit_code == 0, r.output
    doc = contract.validate(json.loads(r.stdout.splitlines()[-1]))
    assert doc.current == va and doc.status.current == va and va in doc.status.versions
    assert current(home) == f"versions/{va}" and not (home / "previous").exists()
    assert json.loads((home / "current" / "table.json").read_text())["lookup"] == "nearest"
    again = cli("deploy", "ev3", *brick.args(home), "--rollback")
    assert again.exit_code == 2 and "no previous version" in again.output
    assert current(home) == f"versions/{va}"


def test_rollback_refuses_a_damaged_previous_version(brick, tmp_path):
    home = tmp_path / "home"
    cli("deploy", "ev3", table_file(tmp_path, "a.json"), *brick.args(home))
    cli("deploy", "ev3", table_file(tmp_path, "b.json", period=0.005), *brick.args(home))
    cur = current(home)
    prev = home / os.readlink(home / "previous")
    (prev / "lut.py").write_text("# tampered\n")
    r = cli("deploy", "ev3", *brick.args(home), "--rollback")
    assert r.exit_code == 2 and "checksum" in r.output and "lut.py" in r.output
    assert current(home) == cur


def test_prune_keeps_current_previous_and_the_newest(brick, tmp_path):
    home = tmp_path / "home"
    made = []
    for k in range(3):
        r = cli("deploy", "ev3", table_file(tmp_path, f"{k}.json", period=0.004 + k * 1e-3),
                *brick.args(home), "--keep", "1", "--json")
        assert r.exit_code == 0, r.output
        made.append(json.loads(r.stdout.splitlines()[-1])["version"])
    left = sorted(p.name for p in (home / "versions").iterdir())
    assert left == made[1:]  # the oldest went; previous is kept although keep is 1
    assert {current(home), os.readlink(home / "previous")} == {f"versions/{v}" for v in left}


def test_dry_run_lists_the_files_and_connects_to_nothing(tmp_path):
    res = cli("deploy", "ev3", table_file(tmp_path), "--host", "127.0.0.1", "--port", "1",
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
    r = cli("deploy", "ev3", bad, *args)
    assert r.exit_code == 2 and "system" in r.output and "cartpole" in r.output
    hot = tmp_path / "hot.json"
    hot.write_text(json.dumps(lqr_table(vmax=48.0)))
    r = cli("deploy", "ev3", hot, *args)
    assert r.exit_code == 2 and "48 V" in r.output
    nogrid = tmp_path / "g.json"
    doc = lqr_table()
    doc["table"][3][4][2] += 1.0  # edited after writing: the checksum no longer matches
    nogrid.write_text(json.dumps(doc))
    r = cli("deploy", "ev3", nogrid, *args)
    assert r.exit_code == 2 and "sha256" in r.output and "checksum" in r.output
    upright = tmp_path / "up.json"
    upright.write_text(json.dumps(lqr_table(x3=(2, 20, 1))))
    r = cli("deploy", "ev3", upright, *args)
    assert r.exit_code == 2 and "grid.x3_deg" in r.output and "upright" in r.output
    r = cli("deploy", "ev3", "scenarios/thesis/cartpole-lqr.yaml", *args)
    assert r.exit_code == 2 and "two-wheeled" in r.output
    r = cli("deploy", "ev3", "scenarios/thesis/twr-ec60-lqr-hard-48v.yaml", *args)
    assert r.exit_code == 2 and "ev3-large" in r.output
    assert not home.exists()


def test_unknown_host_key_is_refused_unless_explicitly_accepted(brick, tmp_path):
    home = tmp_path / "home"
    kh = tmp_path / "known_hosts"
    kh.write_text("")
    t = table_file(tmp_path)
    r = cli("deploy", "ev3", t, *brick.args(home, known_hosts=kh))
    assert r.exit_code == 2
    assert "--accept-new-host-key" in r.output and "SHA256:" in r.output
    assert "same host keys" in r.output and not home.exists()
    r = cli("deploy", "ev3", t, *brick.args(home, known_hosts=kh), "--accept-new-host-key")
    assert r.exit_code == 0, r.output
    assert kh.read_text().split()[:2] == [f"[127.0.0.1]:{brick.port}",
                                          brick.host_pub.split()[0]]
    # a key that differs from the recorded one is refused, even with the flag
    other = keygen(tmp_path / "other")
    brick.known_hosts(kh, pub=" ".join(Path(f"{other}.pub").read_text().split()[:2]))
    r = cli("deploy", "ev3", t, *brick.args(home, known_hosts=kh), "--accept-new-host-key")
    assert r.exit_code == 2 and "does not match" in r.output and "ssh-keygen -R" in r.output


def test_wrong_key_and_wrong_password_are_refused_clearly(brick, tmp_path):
    stranger = keygen(tmp_path / "stranger")
    args = brick.args(tmp_path / "home")
    i = args.index("--identity")
    args[i + 1] = str(stranger)
    r = cli("deploy", "ev3", "--status", *args, env={"HOME": str(tmp_path)})
    assert r.exit_code == 2 and "authentication" in r.output and "no key was accepted" in \
        r.output
    r = cli("deploy", "ev3", "--status", *args,
            env={"HOME": str(tmp_path), "TWRCTL_SSH_PASSWORD": "not-the-password"})
    assert r.exit_code == 2 and "the password was wrong" in r.output
    assert "not-the-password" not in r.output


def test_unreachable_hosts_give_one_clear_message(tmp_path):
    from sshd import free_port

    r = cli("deploy", "ev3", "--status", "--host", "127.0.0.1", "--port", free_port())
    assert r.exit_code == 2 and "refused the connection" in r.output
    r = cli("deploy", "ev3", "--status", "--host", "brick.invalid")
    assert r.exit_code == 2 and "cannot resolve" in r.output
    assert "Traceback" not in r.output
    with socket.socket() as srv:  # something that is not an SSH server hangs up at once
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        th = threading.Thread(target=lambda: srv.accept()[0].close())
        th.start()
        # a real process: pytest's log capture would hide paramiko's own tracebacks
        code = "from twrctl.cli.main import app; app()"
        p = subprocess.run([sys.executable, "-c", code, "deploy", "ev3", "--status", "--host",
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
        # new sessions inherit the limit: no file beyond 16 KiB can be written, as when the
        # brick's storage is full
        resource.prlimit(server.proc.pid, resource.RLIMIT_FSIZE, (16384, old[1]))
        with pytest.raises(DeployError) as exc:
            with Session.open(target(server)) as s:
                dep.deploy(s, _bundle(tmp_path, period=0.007), dep.Layout(str(home)))
    finally:
        server.stop()
    assert "table.json" in str(exc.value)
    assert current(home) == f"versions/{first}"


def test_a_deploy_folder_that_is_a_file_is_refused(brick, tmp_path):
    (tmp_path / "home").write_text("not a folder")
    r = cli("deploy", "ev3", table_file(tmp_path), *brick.args(tmp_path / "home"))
    assert r.exit_code == 2 and "not a folder" in r.output


# ------------------------------------------------------------------ run, logs, stop

def test_run_and_fetch_log_over_ssh(brick, tmp_path):
    home = tmp_path / "home"
    logs = tmp_path / "logs"
    r = cli("deploy", "ev3", table_file(tmp_path), *brick.args(home), *FAST_CAL, "--run",
            "--duration", "0.3", "--fetch-log", "--log-dir", logs, "--figure", tmp_path / "r.png",
            "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])
    contract.validate(out)
    assert out["exit_code"] == 0 and out["stop"] == "ended normally"
    log = out["log"]
    assert log["stop"]["reason"] == "duration" and log["loops"] > 20
    assert log["table_sha256"] == lqr_table()["sha256"]
    assert 3.5 < log["dt_mean_ms"] < 12  # the real clock, period 4 ms
    fetched = Path(log["log"])
    assert fetched.parent == logs and fetched.exists()
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
    assert os.readlink(home / "logs" / "latest") == fetched.name
    assert not (home / "logs" / "twrbalance.pid").exists()
    # the motors of the (static) brick were stopped at the end
    assert (brick.sys / "tacho-motor" / "motor4" / "command").read_text().strip() == "stop"


def test_stop_interrupts_a_running_controller(brick, tmp_path):
    home = tmp_path / "home"
    assert cli("deploy", "ev3", table_file(tmp_path), *brick.args(home),
               *FAST_CAL).exit_code == 0
    done = {}

    def runner():
        with Session.open(target(brick)) as s:
            done["rc"] = dep.run(s, dep.Layout(str(home)), [], timeout=60)

    th = threading.Thread(target=runner)
    th.start()
    pid = home / "logs" / "twrbalance.pid"
    deadline = time.monotonic() + 20
    while not (pid.exists() and (home / "logs" / "latest").exists()) and \
            time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    r = cli("deploy", "ev3", *brick.args(home), "--stop", "--fetch-log", "--log-dir",
            tmp_path / "logs", "--json")
    th.join(30)
    assert r.exit_code == 0, r.output
    assert contract.validate(json.loads(r.stdout.splitlines()[-1])).stopped is True
    assert done["rc"] == 0
    text = (home / "logs" / os.readlink(home / "logs" / "latest")).read_text()
    assert '"reason": "stopped"' in text and "SIGINT" in text


def test_a_missing_gyro_is_reported_from_the_brick(tmp_path):
    fake = FakeBrick(tmp_path / "sys", gyro=False)
    fake.close()
    server = start_sshd(tmp_path / "sshd", env={"TWRCTL_SYSFS_ROOT": str(fake.root)})
    try:
        r = cli("deploy", "ev3", table_file(tmp_path), *server.args(tmp_path / "home"),
                "--run", "--duration", "1")
    finally:
        server.stop()
    assert r.exit_code == 1
    assert "no lego-ev3-gyro found" in r.output and "motors untouched" in r.output
    assert "the program ended: device missing or unusable (exit 3)" in r.output
    assert (fake.motors["outA"] / "command").read_text().strip() == ""


def test_balance_end_to_end_over_ssh_in_lock_step(tmp_path):
    """Deploy a scenario over SSH, --run it: the program balances the simulated robot."""
    fake = FakeBrick(tmp_path / "sys", battery_v=8.3)
    sim = LockstepSim(fake, pitch_deg=10.0)
    sock = str(tmp_path / "ls.sock")
    srv, _ = sim.listen(sock)
    server = start_sshd(tmp_path / "sshd", env={"TWRCTL_SYSFS_ROOT": str(fake.root),
                                                 "TWRCTL_LOCKSTEP": sock})
    try:
        th = threading.Thread(target=sim.serve_one, args=(srv,), kwargs={"timeout": 60})
        th.start()
        home = tmp_path / "home"
        r = cli("deploy", "ev3", "scenarios/robot/twr-ev3-lqr.yaml", *server.args(home),
                "--initial-pitch", "10", "--run", "--duration", "3", "--fetch-log",
                "--log-dir", tmp_path / "logs", "--json")
        th.join(60)
    finally:
        server.stop()
        srv.close()
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])
    assert out["log"]["stop"]["reason"] == "duration"
    run = sim.result(0, "")
    pitch = abs(run.x[run.running][:, 2]) * 57.29577951308232
    assert pitch[0] > 9.9 and pitch[-250:].max() < 0.5  # upright over the last second
