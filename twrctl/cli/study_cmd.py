"""CLI commands (registered on the shared typer app). Placeholder until implemented."""
from __future__ import annotations

from .main import app  # noqa: F401
