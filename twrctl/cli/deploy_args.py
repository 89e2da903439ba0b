"""The command line of ``twrctl deploy ev3``, before click reads it.

Two things: the connection options (``--host``, ``--brick``, ...; the ``ev3`` group's)
may come anywhere, also after the verb (``deploy ev3 run --host h``: they are moved
before it); and the old one-command spelling (``deploy ev3 SOURCE [options]``, from
before the verbs) still pushes, its old robot-setting options turned into ``--setting``.
Its old action flags (``--run``, ``--probe``, ...) are refused with one line naming the
verb that does it now.
"""
from __future__ import annotations

from ..io.guard.messages import InputError

#: an old action flag -> the verb (and option) that does it now
OLD_ACTIONS = {
    "--run": "run", "--detached": "run --detached", "--link-timeout": "run --link-timeout",
    "--duration": "run --duration", "--realtime": "run --realtime", "--probe": "probe",
    "--probe-option": "probe --option", "--status": "status", "--stop": "stop",
    "--fetch-log": "log", "--log-dir": "log --log-dir", "--figure": "log --figure",
    "--plot": "log --figure", "--replay": "replay", "--rollback": "rollback"}
#: an old push option -> the robot setting it set (``push --setting KEY=VALUE`` now)
OLD_SETTINGS = {"--left-port": "left_motor", "--right-port": "right_motor",
                "--gyro-port": "gyro_port", "--gyro-sign": "gyro_sign",
                "--polarity": "polarity", "--fall-limit": "fall_limit_deg",
                "--initial-pitch": "initial_pitch_deg"}


def _option(token: str, names: dict[str, bool]) -> tuple[str, str | None] | None:
    """(name, value given with ``=``) when ``token`` is one of ``names``, else None."""
    name, eq, value = token.partition("=")
    if token.startswith("--") and eq and name in names:
        return name, value
    return (token, None) if token in names else None


def split_options(args: list[str], names: dict[str, bool]) -> tuple[list[str], list[str]]:
    """(the options of ``names`` with their values, the other arguments), each in order;
    ``names``: option -> whether it takes a value. Nothing after ``--`` is an option."""
    mine, rest = [], []
    i = 0
    while i < len(args):
        tok = args[i]
        if tok == "--":
            rest += args[i:]
            break
        hit = _option(tok, names)
        if hit is None:
            rest.append(tok)
        elif names[hit[0]] and hit[1] is None and i + 1 < len(args):
            mine += args[i:i + 2]
            i += 1
        else:
            mine.append(tok)
        i += 1
    return mine, rest


def old_actions(rest: list[str]) -> list[str]:
    """The old action flags among these arguments, in order."""
    end = rest.index("--") if "--" in rest else len(rest)
    return [t.partition("=")[0] for t in rest[:end] if t.partition("=")[0] in OLD_ACTIONS]


def old_action_error(flags: list[str], source: str | None) -> str:
    """One line: the old flags, and the commands that do it now."""
    verbs = list(dict.fromkeys(OLD_ACTIONS[f] for f in flags))
    steps = ([f"push {source}"] if source else []) + verbs
    return (f"{', '.join(flags)}: the actions of `deploy ev3` are verbs now: "
            + " then ".join(f"`twrctl deploy ev3 {s}`" for s in steps)
            + " (the connection options go with each)")


def old_settings(rest: list[str]) -> list[str]:
    """The arguments with each old robot-setting option as ``--setting KEY=VALUE``."""
    out = []
    i = 0
    while i < len(rest):
        hit = _option(rest[i], dict.fromkeys(OLD_SETTINGS, True))
        if hit is None or rest[i] == "--":
            out.append(rest[i])
            if rest[i] == "--":
                return out + rest[i + 1:]
            i += 1
            continue
        name, value = hit
        if value is None:
            if i + 1 == len(rest):  # no value: click says so, under the new name
                return out + ["--setting"]
            value, i = rest[i + 1], i + 1
        value = value[1:] if value[:1] == "+" and value[1:].isdigit() else value  # +1
        out += ["--setting", f"{OLD_SETTINGS[name]}={value}"]
        i += 1
    return out


def verb_args(args: list[str], verbs: set[str], connection: dict[str, bool],
              help_names=("--help",)) -> list[str]:
    """The arguments as the ``ev3`` group reads them: its options first, then the verb
    and the verb's arguments (InputError for an old action flag)."""
    mine, rest = split_options(args, connection)
    if not rest or rest[0] in verbs or rest[0] in help_names:
        return mine + rest
    flags = old_actions(rest)
    if flags:
        source = rest[0] if not rest[0].startswith("-") else None
        raise InputError(old_action_error(flags, source))
    rest = [x for t in rest for x in (["--profile", "none"] if t == "--no-profile" else [t])]
    return mine + ["push"] + old_settings(rest)
