"""SSH and SFTP to a robot with paramiko: connect, put, get, links, remote commands.

Host keys are checked against a known_hosts file; a key the file does not
hold is refused unless the caller explicitly accepts new keys (then it is
appended, like OpenSSH's ``StrictHostKeyChecking=accept-new``); a key that
differs from the recorded one is always refused. Authentication uses the
agent, the default keys or given key files, then a password if one is given
(never taken from the command line: see :mod:`twrctl.cli.deploy_cmd`).
Every failure becomes a :class:`DeployError` with one clear message.
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import posixpath
import shlex
import socket
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from . import AuthError, DeployError

DEFAULT_KNOWN_HOSTS = Path("~/.ssh/known_hosts")
# paramiko logs failed handshakes with tracebacks; our DeployError says it once. Without
# this handler they would reach logging's last-resort stderr handler.
logging.getLogger("paramiko").addHandler(logging.NullHandler())


@dataclass(frozen=True)
class Target:
    """Where and how to log in."""

    host: str = "ev3dev.local"
    port: int = 22
    user: str = "robot"
    known_hosts: Path = DEFAULT_KNOWN_HOSTS
    accept_new_host_key: bool = False
    identities: tuple[Path, ...] = ()
    password: str | None = field(default=None, repr=False)
    use_agent: bool = True
    use_default_keys: bool = True
    timeout: float = 15.0  # connect, and every remote operation (SFTP, exec) [s]
    keepalive: float = 2.0  # SSH keepalive interval [s]

    @property
    def where(self) -> str:
        return f"{self.user}@{self.host}" + (f":{self.port}" if self.port != 22 else "")

    @property
    def host_entry(self) -> str:
        """The host as known_hosts names it (``[host]:port`` off port 22)."""
        return self.host if self.port == 22 else f"[{self.host}]:{self.port}"


@dataclass
class Result:
    rc: int
    out: str
    err: str


def fingerprint(key) -> str:
    import base64
    import hashlib
    digest = hashlib.sha256(key.asbytes()).digest()
    return "SHA256:" + base64.b64encode(digest).decode().rstrip("=")


def _host_key_policy(target: Target, known_hosts: Path):
    import paramiko

    class Policy(paramiko.MissingHostKeyPolicy):
        def missing_host_key(self, client, hostname, key):
            fp = f"{key.get_name()} {fingerprint(key)}"
            if not target.accept_new_host_key:
                raise DeployError(
                    f"the host key of {target.host_entry} ({fp}) is not in {known_hosts}; "
                    "check it, then re-run with --accept-new-host-key to trust and record it "
                    "(note: every stock ev3dev image ships the same host keys, so the key "
                    "does not identify one brick)")
            known_hosts.parent.mkdir(parents=True, exist_ok=True)
            with open(known_hosts, "a") as fh:
                fh.write(f"{target.host_entry} {key.get_name()} {key.get_base64()}\n")
            client.get_host_keys().add(target.host_entry, key.get_name(), key)

    return Policy()


class Session:
    """A logged-in SSH connection with an SFTP channel (use as a context manager)."""

    def __init__(self, target: Target, client, sftp):
        self.target = target
        self.client = client
        self.sftp = sftp

    # ---------------------------------------------------------------- connect
    @classmethod
    def open(cls, target: Target) -> "Session":
        import paramiko

        known = target.known_hosts.expanduser()
        client = paramiko.SSHClient()
        if known.exists():
            try:
                client.load_host_keys(str(known))
            except (OSError, paramiko.SSHException) as exc:
                raise DeployError(f"cannot read known_hosts {known}: {exc}") from None
        client.set_missing_host_key_policy(_host_key_policy(target, known))
        keys = [str(Path(p).expanduser()) for p in target.identities]
        for k in keys:
            if not os.path.exists(k):
                raise DeployError(f"identity file {k} not found")
        try:
            client.connect(target.host, target.port, target.user, password=target.password,
                           key_filename=keys or None, allow_agent=target.use_agent,
                           look_for_keys=target.use_default_keys, timeout=target.timeout,
                           banner_timeout=target.timeout, auth_timeout=target.timeout)
            client.get_transport().set_keepalive(max(1, int(round(target.keepalive))))
            sftp = client.open_sftp()
            sftp.get_channel().settimeout(target.timeout)  # no SFTP call waits forever
        except BaseException as exc:
            client.close()
            if isinstance(exc, DeployError) or not isinstance(exc, Exception):
                raise
            raise connect_error(target, exc) from None
        return cls(target, client, sftp)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.sftp.close()
        self.client.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------------- commands
    def run(self, command: str, timeout: float = 60.0,
            on_output: Callable[[str, str], None] | None = None,
            heartbeat: float | None = None, silence: float | None = None) -> Result:
        """Run a shell command; ``on_output(stream, text)`` sees output as it arrives.

        ``heartbeat``: send a line on the command's stdin this often [s] (the robot
        program stops its motors when they stop coming); ``silence``: no output for
        this long [s] means the connection is gone (DeployError)."""
        try:
            chan = self.client.get_transport().open_session(timeout=self.target.timeout)
            chan.exec_command(command)
            out, err = io.StringIO(), io.StringIO()
            deadline = time.monotonic() + timeout
            heard = beat = time.monotonic()
            while True:
                busy = False
                now = time.monotonic()
                if (heartbeat is not None and now - beat >= heartbeat and not chan.closed
                        and chan.send_ready()):
                    try:
                        chan.send(b"\n")
                    except OSError:  # the command ended meanwhile: its status follows
                        pass
                    beat = now
                for ready, recv, buf, name in ((chan.recv_ready, chan.recv, out, "out"),
                                               (chan.recv_stderr_ready, chan.recv_stderr,
                                                err, "err")):
                    if ready():
                        text = recv(65536).decode("utf-8", "replace")
                        buf.write(text)
                        if on_output:
                            on_output(name, text)
                        busy = True
                        heard = time.monotonic()
                if not busy:
                    if chan.exit_status_ready() and not (chan.recv_ready()
                                                         or chan.recv_stderr_ready()):
                        break
                    if chan.closed and not chan.exit_status_ready():
                        raise DeployError(f"connection to {self.target.where} lost while "
                                          f"running: {command}")
                    if time.monotonic() > deadline:
                        chan.close()
                        raise DeployError(f"no answer from the brick within {timeout:g} s "
                                          f"while running: {command}")
                    if silence is not None and time.monotonic() - heard > silence:
                        chan.close()
                        raise DeployError(
                            f"lost the connection to {self.target.where}: nothing heard for "
                            f"{silence:g} s (Wi-Fi dropped?); the program on the brick stops "
                            "its motors when the host's heartbeat stops")
                    if not self.client.get_transport().is_active():
                        raise DeployError(f"the connection to {self.target.where} broke "
                                          f"while running: {command}")
                    time.sleep(0.01)
            rc = chan.recv_exit_status()
            chan.close()
            return Result(rc, out.getvalue(), err.getvalue())
        except DeployError:
            raise
        except Exception as exc:
            raise self.lost(f"running {command!r}", exc) from None

    def lost(self, doing: str, exc: BaseException) -> DeployError:
        return DeployError(f"{doing} on {self.target.where} failed: {describe(exc)}")

    # ---------------------------------------------------------------- files
    def put_bytes(self, data: bytes, path: str, mode: int = 0o644) -> None:
        try:
            with self.sftp.open(path, "wb") as fh:
                fh.set_pipelined(True)
                fh.write(data)
            self.sftp.chmod(path, mode)
        except Exception as exc:
            raise self.lost(f"writing {path}", exc) from None

    def read_bytes(self, path: str) -> bytes:
        try:
            with self.sftp.open(path, "rb") as fh:
                fh.prefetch()
                return fh.read()
        except Exception as exc:
            raise self.lost(f"reading {path}", exc) from None

    def mode(self, path: str) -> int | None:
        """lstat mode of ``path`` or None if it does not exist."""
        try:
            return self.sftp.lstat(path).st_mode
        except FileNotFoundError:
            return None
        except Exception as exc:
            raise self.lost(f"looking at {path}", exc) from None

    def is_dir(self, path: str) -> bool:
        m = self.mode(path)
        return m is not None and stat.S_ISDIR(m)

    def mkdir_p(self, path: str) -> None:
        parts = []
        p = path
        while p not in ("", "/") and self.mode(p) is None:
            parts.append(p)
            p = posixpath.dirname(p)
        if p not in ("", "/") and not self.is_dir(p):
            raise DeployError(f"{p} on {self.target.where} exists but is not a folder")
        for d in reversed(parts):
            try:
                self.sftp.mkdir(d)
            except Exception as exc:
                raise self.lost(f"creating the folder {d}", exc) from None

    def listdir(self, path: str) -> list[str]:
        try:
            return sorted(self.sftp.listdir(path))
        except FileNotFoundError:
            return []
        except Exception as exc:
            raise self.lost(f"listing {path}", exc) from None

    def readlink(self, path: str) -> str | None:
        m = self.mode(path)
        if m is None or not stat.S_ISLNK(m):
            return None
        try:
            return self.sftp.readlink(path)
        except Exception as exc:
            raise self.lost(f"reading the link {path}", exc) from None

    def rename(self, src: str, dst: str) -> None:
        """Atomic rename that replaces ``dst`` (posix-rename@openssh.com)."""
        try:
            self.sftp.posix_rename(src, dst)
        except Exception as exc:
            raise self.lost(f"renaming {src} to {dst}", exc) from None

    def link(self, target: str, path: str) -> None:
        """Point the symlink ``path`` at ``target``, atomically (new link, then rename)."""
        tmp = f"{path}.new-{os.getpid()}"
        with contextlib.suppress(Exception):
            self.sftp.remove(tmp)
        try:
            self.sftp.symlink(target, tmp)
        except Exception as exc:
            raise self.lost(f"creating the link {tmp}", exc) from None
        self.rename(tmp, path)

    def remove(self, path: str) -> None:
        try:
            self.sftp.remove(path)
        except FileNotFoundError:
            pass
        except Exception as exc:
            raise self.lost(f"removing {path}", exc) from None

    def remove_tree(self, *paths: str) -> None:
        res = self.run("rm -rf -- " + " ".join(shlex.quote(p) for p in paths), timeout=60)
        if res.rc != 0:
            raise DeployError(f"could not remove {', '.join(paths)} on {self.target.where}: "
                              f"{res.err.strip()}")


def describe(exc: BaseException) -> str:
    """A short human reason for a transport exception."""
    import paramiko

    if isinstance(exc, OSError) and exc.errno == 28:
        return "no space left on the brick"
    if isinstance(exc, (socket.timeout, TimeoutError)):
        return "no answer within the timeout: the connection dropped (Wi-Fi?)"
    if isinstance(exc, (EOFError, paramiko.SSHException, ConnectionError, TimeoutError)):
        text = str(exc) or type(exc).__name__
        return f"the connection broke ({text})"
    if isinstance(exc, PermissionError):
        return f"permission denied ({exc})"
    if isinstance(exc, IOError) and str(exc) in ("Failure", "[Errno None] Failure"):
        return "the brick refused the write (disk full, or a file too large?)"
    return f"{type(exc).__name__}: {exc}"


def connect_error(target: Target, exc: BaseException) -> DeployError:
    import paramiko

    where = f"{target.host}:{target.port}"
    if isinstance(exc, socket.gaierror):
        return DeployError(f"cannot resolve the host name {target.host!r}: is the brick on "
                           "this network (ev3dev.local needs mDNS)? Try its IP address with "
                           "--host")
    if isinstance(exc, paramiko.ssh_exception.NoValidConnectionsError) or \
            isinstance(exc, ConnectionRefusedError):
        return DeployError(f"{where} refused the connection: is the brick on and its SSH "
                           "server running, and is the port right?")
    if isinstance(exc, (socket.timeout, TimeoutError)):
        return DeployError(f"no answer from {where} within {target.timeout:g} s "
                           "(unreachable host or blocked port)")
    if isinstance(exc, paramiko.BadHostKeyException):
        return DeployError(
            f"the host key of {target.host_entry} does not match the one in "
            f"{target.known_hosts} (got {fingerprint(exc.key)}): refusing to connect. If the "
            f"brick was re-flashed, remove the old entry with "
            f"ssh-keygen -R '{target.host_entry}' and connect again")
    if isinstance(exc, paramiko.BadAuthenticationType):
        return AuthError(f"{target.where} does not accept password logins (it allows: "
                           f"{', '.join(exc.allowed_types)}); use a key (--identity)")
    if isinstance(exc, paramiko.AuthenticationException):
        how = "the password was wrong" if target.password else "no key was accepted"
        return AuthError(
            f"authentication as {target.where} failed: {how}. Give the password with "
            "--ask-password or the TWRCTL_SSH_PASSWORD environment variable (stock ev3dev: "
            "'maker'), or install a key with ssh-copy-id")
    if isinstance(exc, paramiko.SSHException):
        return DeployError(f"SSH handshake with {where} failed: {exc}")
    if isinstance(exc, OSError):
        return DeployError(f"cannot connect to {where}: {exc.strerror or exc}")
    return DeployError(f"cannot connect to {where}: {type(exc).__name__}: {exc}")
