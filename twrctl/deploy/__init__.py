"""Deploying controllers to robots: ``ev3`` (ev3dev over SSH), with the on-robot
program in ``robot/`` (pure standard library, Python 3.5)."""
from __future__ import annotations


class DeployError(Exception):
    """A deploy step failed in a way the user can act on; ``str()`` is the message."""


class AuthError(DeployError):
    """The server was reached but refused the login (a password may help)."""
