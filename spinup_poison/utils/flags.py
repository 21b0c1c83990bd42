"""The one command-line parser of every command (ALGO, plot, test_policy, medium, bench, plots/ scripts).

``--a 1 2 --b x`` gives each flag its list of raw values (a flag with no values means 'true');
``parse_command`` then checks the flags a command declares (``Flag``): unknown flags get a "did you
mean", values are parsed by the flag's type, never evaluated, and every mistake is one
``ConfigError`` line. The ALGO command declares its flags through the config dataclasses' fields
(``utils.config.opt``) and uses ``split_flags`` and ``unknown_flag`` from here.
"""

from __future__ import annotations

import difflib
import sys
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any, Optional

from spinup_poison.utils.config import ConfigError, parse_value


def split_flags(argv: list[str]) -> dict[str, list[str]]:
    """``--a 1 2 --b x`` -> {'a': ['1', '2'], 'b': ['x']}; a flag with no values means 'true'.

    Args:
        argv: the arguments (negative numbers such as ``-1`` are values, not flags).
    """
    out: dict[str, list[str]] = {}
    key = None
    for tok in argv:
        if tok.startswith("--") and len(tok) > 2 and not _is_number(tok):
            key = tok[2:].replace("-", "_")
            if "=" in key:
                key, val = key.split("=", 1)
                out.setdefault(key, []).append(val)
                continue
            if key in out:
                raise ConfigError(f"--{key} given twice; give all its values after one --{key}")
            out[key] = []
        elif key is None:
            raise ConfigError(f"unexpected argument {tok!r}: values must follow an --option")
        else:
            out[key].append(tok)
    return {k: (v if v else ["true"]) for k, v in out.items()}


def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def unknown_flag(key: str, valid, where: str) -> ConfigError:
    """The error for an unknown ``--key``, with the closest valid flags as a hint.

    Args:
        key: the flag given (without dashes).
        valid: the flags the command knows.
        where: how the message names the command (``for duel``, ``for plot``).
    """
    close = difflib.get_close_matches(key, list(valid), n=3)
    hint = f"; did you mean {', '.join('--' + c for c in close)}?" if close else ""
    return ConfigError(f"unknown option --{key} {where}{hint} (see --help)")


@dataclass
class Flag:
    """One flag of a command.

    Args:
        type: the value's type (int, float, str, bool; ``Optional[...]`` accepts none).
        default: the value when the flag is absent.
        help: one line for the usage text.
        many: takes one or more values (a list) instead of exactly one.
        at_least, above: lower bounds of a number (``>=``, ``>``).
        choices: the allowed values: a tuple, or a collection read when a value is checked (a
            ``Registry``, so that entries registered later are allowed too).
    """

    type: Any
    default: Any
    help: str
    many: bool = False
    at_least: Optional[float] = None
    above: Optional[float] = None
    choices: Optional[Collection] = field(default=None)


def parse_command(
    argv: list[str], flags: dict[str, Flag], command: str, positional: str = "", min_positional: int = 0
) -> tuple[list[str], dict[str, Any]]:
    """(positional arguments, flag values) for a command.

    Args:
        argv: the command's arguments: positional ones first, then ``--flag value ...``.
        flags: the flags the command declares.
        command: the command's name, for messages.
        positional: how the usage text names the positional arguments (``RUN_DIR``, ``DIR [DIR ...]``).
        min_positional: how many positional arguments are required.
    """
    argv = list(argv)
    if "--help" in argv or "-h" in argv:
        raise HelpRequested(usage(command, flags, positional))
    pos = []
    while argv and not (argv[0].startswith("--") and not _is_number(argv[0])):
        pos.append(argv.pop(0))
    if len(pos) < min_positional:
        raise ConfigError(usage(command, flags, positional).splitlines()[0])
    return pos, parse_flags(split_flags(argv), flags, f"for {command}")


def parse_flags(raw: dict[str, list[str]], flags: dict[str, Flag], where: str) -> dict[str, Any]:
    """Every declared flag's value: its default, or the raw values given (``split_flags``) parsed by
    its type and checked against its range; a boolean flag alone means true (``--restart``), and
    ``--restart false`` means false.

    Args:
        raw: flag name -> its raw values.
        flags: the flags the command declares.
        where: how messages name the command (``for plot``).
    """
    values = {name: f.default for name, f in flags.items()}
    for key, vals in raw.items():
        if key not in flags:
            raise unknown_flag(key, flags, where)
        f = flags[key]
        if not f.many and len(vals) != 1:
            raise ConfigError(f"--{key} takes one value, got {len(vals)}: {' '.join(vals)}")
        parsed = [parse_value(v, f.type, key) for v in vals]
        for v in parsed:
            _check(key, f, v)
        values[key] = parsed if f.many else parsed[0]
    return values


def _check(key: str, f: Flag, v) -> None:
    if v is None or isinstance(v, (bool, str)) and f.choices is None:
        return
    if f.choices is not None and v not in f.choices:
        raise ConfigError(f"--{key} {v}: must be one of {', '.join(map(str, f.choices))}")
    if f.at_least is not None and not v >= f.at_least:
        raise ConfigError(f"--{key} {v}: must be >= {f.at_least:g}")
    if f.above is not None and not v > f.above:
        raise ConfigError(f"--{key} {v}: must be > {f.above:g}")


class HelpRequested(Exception):
    """``--help`` was given: the message is the usage text (printed, exit status 0)."""


def usage(command: str, flags: dict[str, Flag], positional: str = "") -> str:
    """The usage line and one line per flag.

    Args:
        command: the command as the user types it (``python -m spinup_poison.run plot``).
        flags: the command's flags.
        positional: how the positional arguments are named.
    """
    parts = [f"usage: {command}"] + ([positional] if positional else [])
    parts += [f"[--{k} {'V [V ...]' if f.many else 'V'}]" for k, f in flags.items()]
    lines = [" ".join(parts)]
    for k, f in flags.items():
        lines.append(f"  --{k} (default {f.default!r}): {f.help}")
    return "\n".join(lines)


def exit_status(body) -> int:
    """Run a command's ``body()`` and turn what users may cause into an exit status: ``--help``
    prints the usage (0), a ``ConfigError`` prints one ``error: ...`` line to stderr (2).

    Args:
        body: the command, returning its exit status.
    """
    try:
        return body()
    except HelpRequested as h:
        print(h)
        return 0
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
