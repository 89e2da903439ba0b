"""Brick connections: how to reach one brick (host, login, keys, port, deploy folder).

Every ``twrctl deploy ev3`` verb takes the same connection options. A set of them can
be kept under a name (``twrctl deploy ev3 --host 192.168.0.5 -i KEY brick save lab``)
in ``$XDG_CONFIG_HOME/twrctl/connections/<name>.json``; ``--brick lab`` (or
``$TWRCTL_BRICK``) then stands for them, and an option given on the command line wins
over the kept value. Passwords and ``--accept-new-host-key`` are never kept.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Callable, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..io.guard.messages import field_path
from . import AuthError, DeployError

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
BRICK_ENV = "TWRCTL_BRICK"


class Connection(BaseModel):
    """How to log in to a brick and where its deploy folder is (seconds for times)."""

    model_config = ConfigDict(extra="forbid")

    host: str = "ev3dev.local"
    user: str = "robot"
    port: int = 22  # (the command line checks the range)
    dir: str = "twrctl"  # relative: under the login's home
    identity: list[str] = Field(default_factory=list)  # private key files
    known_hosts: str = "~/.ssh/known_hosts"
    timeout: float = 15.0  # s: connect, and every operation (checked by the command line)

    @property
    def where(self) -> str:
        return f"{self.user}@{self.host}:{self.port}"

    def target(self, password: str | None = None, accept_new_host_key: bool = False):
        """The SSH target (:class:`twrctl.deploy.ssh.Target`) of this connection."""
        from .ssh import Target

        return Target(host=self.host, port=self.port, user=self.user,
                      known_hosts=Path(self.known_hosts),
                      accept_new_host_key=accept_new_host_key,
                      identities=tuple(Path(p) for p in self.identity), password=password,
                      timeout=self.timeout)


def folder() -> Path:
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "twrctl" / "connections"


def path_of(name: str) -> Path:
    if not NAME.fullmatch(name or ""):
        raise DeployError(f"--brick {name!r}: expected a name of letters, digits, '.', '_' "
                          "or '-' (e.g. lab)")
    return folder() / f"{name}.json"


def names() -> list[str]:
    """The names of the kept connections, sorted."""
    return sorted(p.stem for p in folder().glob("*.json")) if folder().is_dir() else []


def load(name: str) -> Connection:
    """The connection kept as ``name``; DeployError naming the file and field."""
    path = path_of(name)
    if not path.exists():
        raise DeployError(f"--brick {name}: no such brick connection ({path}); keep one with "
                          f"`twrctl deploy ev3 --host HOST ... brick save {name}`")
    try:
        return Connection.model_validate(json.loads(path.read_text(encoding="utf-8")))
    except ValidationError as exc:
        err = exc.errors()[0]
        raise DeployError(f"{path}: {field_path(err['loc'])}: {err['msg']}") from None
    except ValueError as exc:
        raise DeployError(f"{path}: not a brick connection (not valid JSON: {exc})") from None


def resolve(name: str | None, given: dict) -> Connection:
    """The connection to use: the one kept as ``name`` (or the defaults), with every
    value of ``given`` that is not None over it."""
    base = load(name) if name else Connection()
    over = {k: v for k, v in given.items() if v not in (None, [], ())}
    try:
        return Connection.model_validate({**base.model_dump(), **over})
    except ValidationError as exc:
        err = exc.errors()[0]
        raise DeployError(f"--{field_path(err['loc'])}: {err['msg']}") from None


def save(name: str, conn: Connection) -> Path:
    """Keep ``conn`` as ``name`` (written whole or not at all); its path."""
    from ..io.guard.atomic import write_text

    path = path_of(name)
    write_text(path, json.dumps(conn.model_dump(), indent=1) + "\n")
    return path


def forget(name: str) -> bool:
    """Remove the connection kept as ``name``; whether there was one."""
    path = path_of(name)
    if not path.exists():
        return False
    path.unlink()
    return True


def open_session(target, ask_password: Optional[Callable[[], str]] = None):
    """A logged-in :class:`~twrctl.deploy.ssh.Session`; when the keys are refused and no
    password was given, ``ask_password()`` (if given) is asked for one, once."""
    import dataclasses

    from .ssh import Session

    try:
        return Session.open(target)
    except AuthError:
        if target.password is not None or ask_password is None:
            raise
        return Session.open(dataclasses.replace(target, password=ask_password()))
