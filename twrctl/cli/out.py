"""Lines on stdout and stderr: rich's styles on a terminal, plain text elsewhere.

A line is a sequence of parts, each a text or a ``(text, style)`` pair in rich's style
language (``("error:", "bold red")``); no part is ever read as markup, so user text
(names, paths, messages) needs no escaping. Where rich would write no escape codes (the
stream is not a terminal and neither ``FORCE_COLOR`` nor ``TTY_COMPATIBLE`` says
otherwise) the line is written as rich would write it there, the parts' text without the
control characters rich drops, never wrapped, and rich is not loaded (about 20 ms of a
command's start-up: a sweep's lines in a pipe, every error, warning and note in a
script). :data:`console` and :data:`err_console` are rich consoles made on first use,
for the tables and progress bars of the commands that show them.
"""
from __future__ import annotations

import os
import sys
from typing import Union

#: a part of a line: a text, or a text and its rich style
Part = Union[str, "tuple[str, str]"]
#: what rich drops from the text it prints (rich.control.strip_control_codes)
_CONTROL = dict.fromkeys((7, 8, 11, 12, 13))


class LazyConsole:
    """A ``rich.console.Console`` made when first used (:attr:`rich`); every other
    attribute is the console's (``console.print(...)``)."""

    def __init__(self, stderr: bool = False):
        self.stderr = stderr
        self._console = None

    @property
    def rich(self):
        if self._console is None:
            from rich.console import Console

            # user text is escaped where it meets markup; never emoji codes
            self._console = Console(stderr=self.stderr, emoji=False)
        return self._console

    def __getattr__(self, name: str):
        return getattr(self.rich, name)


console = LazyConsole()
err_console = LazyConsole(stderr=True)


def styled(stream) -> bool:
    """Whether rich writes escape codes to ``stream``: its ``Console.is_terminal`` rule
    (``TTY_COMPATIBLE`` 1 / 0, then a non-empty ``FORCE_COLOR``, then ``isatty()``)."""
    tty = os.environ.get("TTY_COMPATIBLE", "")
    if tty in ("0", "1"):
        return tty == "1"
    force = os.environ.get("FORCE_COLOR")
    if force is not None:
        return force != ""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def line(*parts: Part, err: bool = False) -> None:
    """Write one line of ``parts`` to stdout (``err``: stderr), styled on a terminal."""
    stream = sys.stderr if err else sys.stdout
    if styled(stream):
        from rich.text import Text

        con = (err_console if err else console).rich
        con.print(Text.assemble(*parts), highlight=False, soft_wrap=True)
        return
    text = "".join(p if isinstance(p, str) else p[0] for p in parts)
    stream.write(text.translate(_CONTROL) + "\n")


def escape(text: str) -> str:
    """``text`` as rich markup that shows it verbatim (rich.markup.escape)."""
    from rich.markup import escape as rich_escape

    return rich_escape(text)
