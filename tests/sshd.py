"""A throwaway OpenSSH server on 127.0.0.1 standing in for the brick (deploy tests).

``start_sshd(tmp)`` generates a host key and a client key with ssh-keygen,
writes an sshd_config (free port, ``StrictModes no``, ``UsePAM no``,
``Subsystem sftp internal-sftp``, the session environment through
``SetEnv``) and starts ``sshd -D -e``. A fake ``brickrun`` on the session's
PATH stands in for ev3dev's launcher: it runs the program in the folder it
is given, in its own process group, and models the brick's stop button
(``BRICKRUN_STOP_BUTTON``) as ``BRICKRUN_VERSION`` does (default 1.2.1, see
BRICKRUN). Tests skip when no sshd is installed, and fail instead in CI
(``CI=true``: ``.ci/run`` installs it, so a missing sshd is a broken CI).
"""
from __future__ import annotations

import getpass
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

SSHD = shutil.which("sshd") or "/usr/sbin/sshd"

BRICKRUN = """#!/usr/bin/env python3
# stands in for ev3dev's brickrun: brickrun [-r] [--directory=DIR] [--] COMMAND [ARGS]
# (src/brickrun.vala). The program runs in its own process group; SIGINT/SIGTERM/SIGHUP
# are forwarded to it. The stop (back) button: when the file named by
# $BRICKRUN_STOP_BUTTON appears, the group gets SIGKILL (since 1.0.1). Since 1.2.1
# (ad7c571) brickrun then prints "Program ended by stop button" and exits 0; before, it
# printed "Remote process ended due to signal" and exited 1. Since 1.0.0 every tacho
# motor is set to reset after every program end. $BRICKRUN_VERSION picks the version.
import glob, os, signal, subprocess, sys, time
version = tuple(int(v) for v in os.environ.get("BRICKRUN_VERSION", "1.2.1").split("."))


def reset_motors():
    root = os.environ.get("TWRCTL_SYSFS_ROOT", "/sys/class")
    for cmd in glob.glob(os.path.join(root, "tacho-motor", "*", "command")):
        with open(cmd, "w") as fh:
            fh.write("reset")


args, d = sys.argv[1:], "."
while args:
    if args[0] in ("-r", "--redirect"):
        args.pop(0)
    elif args[0].startswith("--directory="):
        d = args.pop(0).split("=", 1)[1]
    elif args[0] == "--":
        args.pop(0)
        break
    else:
        break
# the C runtime's ARM binary on this x86 stand-in: under qemu-arm, as the brick's CPU runs it
emu = os.environ.get("TWRCTL_BRICK_EXEC", "").split()
try:
    with open(os.path.join(d, args[0]), "rb") as fh:
        elf = fh.read(4) == b"\x7fELF"
except OSError:
    elf = False
proc = subprocess.Popen((emu if elf else []) + args, cwd=d, start_new_session=True)
for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
    signal.signal(s, lambda sig, frame: proc.send_signal(sig))
button = os.environ.get("BRICKRUN_STOP_BUTTON")
while proc.poll() is None:
    if button and os.path.exists(button):
        os.remove(button)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        if version >= (1, 2, 1):
            sys.stderr.write("Program ended by stop button\\n")
        else:
            sys.stderr.write("Remote process ended due to signal\\n")
        sys.stderr.flush()
        reset_motors()
        sys.exit(0 if version >= (1, 2, 1) else 1)
    time.sleep(0.02)
reset_motors()
sys.exit(proc.returncode if proc.returncode >= 0 else 128 - proc.returncode)
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def keygen(path: Path) -> Path:
    subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(path)],
                   check=True, capture_output=True)
    return path


@dataclass
class Sshd:
    root: Path
    port: int
    user: str
    client_key: Path
    host_pub: str  # "ssh-ed25519 AAAA..."
    proc: subprocess.Popen
    log: Path

    host = "127.0.0.1"

    def known_hosts(self, path: Path | None = None, pub: str | None = None) -> Path:
        """A known_hosts file holding this server's key (or ``pub``)."""
        path = path or self.root / "known_hosts"
        path.write_text(f"[{self.host}]:{self.port} {pub or self.host_pub}\n")
        return path

    def args(self, folder: Path, known_hosts: Path | None = None) -> list[str]:
        """The connection options of ``twrctl deploy ev3`` for this server (they go before
        or after the verb)."""
        return ["--host", self.host, "--port", str(self.port), "--user", self.user,
                "--identity", str(self.client_key), "--dir", str(folder),
                "--known-hosts", str(known_hosts or self.known_hosts())]

    def sessions(self) -> list[int]:
        """Pids of the per-connection sshd processes (children of the listener)."""
        pids = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == self.proc.pid:  # field 4 of stat: the parent pid
                pids.append(int(stat.parent.name))
        return pids

    def kill_sessions(self) -> int:
        pids = self.sessions()
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return len(pids)

    def stop(self) -> None:
        self.kill_sessions()
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def start_sshd(root: Path, env: dict[str, str] | None = None, log: bool = True) -> Sshd:
    """Start sshd in ``root`` (``log=False``: no log file, e.g. under a file-size limit)."""
    if not os.path.exists(SSHD):
        why = "OpenSSH sshd is not installed (apt-get install openssh-server)"
        if os.environ.get("CI", "").lower() == "true":  # CI installs it: missing is a failure
            pytest.fail(f"{why}; CI=true, so a deploy test may not skip")
        pytest.skip(why)
    root.mkdir(parents=True, exist_ok=True)
    host_key = keygen(root / "host_key")
    client_key = keygen(root / "client_key")
    auth = root / "authorized_keys"
    shutil.copy(root / "client_key.pub", auth)
    bindir = root / "bin"
    bindir.mkdir(exist_ok=True)
    (bindir / "brickrun").write_text(BRICKRUN)
    (bindir / "brickrun").chmod(0o755)
    path = os.pathsep.join([str(bindir), os.path.dirname(sys.executable), "/usr/bin", "/bin"])
    session_env = {"PATH": path, **(env or {})}
    port = free_port()
    user = getpass.getuser()
    if os.geteuid() == 0:
        os.makedirs("/run/sshd", mode=0o755, exist_ok=True)  # privilege separation dir
    cfg = root / "sshd_config"
    cfg.write_text("\n".join([
        f"Port {port}", "ListenAddress 127.0.0.1", f"HostKey {host_key}",
        f"PidFile {root / 'sshd.pid'}", f"AuthorizedKeysFile {auth}", "StrictModes no",
        "UsePAM no", "PasswordAuthentication yes", "KbdInteractiveAuthentication no",
        "PermitRootLogin yes", "Subsystem sftp internal-sftp", "LogLevel VERBOSE",
        "SetEnv " + " ".join(f'{k}="{v}"' for k, v in session_env.items()), ""]))
    logfile = root / "sshd.log"
    with open(logfile if log else os.devnull, "wb") as err:
        proc = subprocess.Popen([SSHD, "-D", "-e", "-f", str(cfg)], stdout=subprocess.DEVNULL,
                                stderr=err)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"sshd did not start: {logfile.read_text() if log else ''}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail(f"sshd did not listen on port {port}")
    pub = (root / "host_key.pub").read_text().split()
    return Sshd(root, port, user, client_key, f"{pub[0]} {pub[1]}", proc, logfile)
