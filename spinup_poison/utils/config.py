"""Typed, documented options: the machinery behind every config dataclass.

Every option a user can pass lives in exactly one dataclass field (``opt(...)``) with its type,
default, help text and valid range. The CLI, ``config.json``, the learners' docstrings, ``--help``
and the one range check (``check_ranges``) are all made from these fields, so they never drift
apart and a new option cannot skip the check. Values from the command line are parsed by the
field's type, never with ``eval``. The config classes themselves live with their owners:
``attacks.config.AttackConfig``, ``algos.config.RunConfig`` and each learner's own.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import field
from typing import Any, Optional, Union


class ConfigError(ValueError):
    """A user-facing configuration mistake; the CLI prints its message as one line."""


def opt(
    default: Any,
    help: str,
    short: Optional[str] = None,
    *,
    at_least: Optional[float] = None,
    above: Optional[float] = None,
    at_most: Optional[float] = None,
    below: Optional[float] = None,
    choices: Optional[tuple] = None,
    allow_inf: bool = False,
):
    """A documented config field with its valid range. A float is finite unless ``allow_inf``
    (nan is never valid).

    Args:
        default: the default value (tuples for sequences).
        help: the help text shown by ``--help`` and in docstrings.
        short: the abbreviation used in grid variant names.
        at_least, above, at_most, below: bounds of a number (``>=``, ``>``, ``<=``, ``<``); for a
            tuple of numbers they apply to every element. None (an optional option) is always valid.
        choices: the allowed values of a string option.
        allow_inf: the option accepts inf (its help says what inf means).
    """
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for sequence defaults")
    bounds = {
        k: v
        for k, v in (("at_least", at_least), ("above", above), ("at_most", at_most), ("below", below))
        if v is not None
    }
    return field(
        default=default,
        metadata={"help": help, "short": short, "bounds": bounds, "choices": choices, "allow_inf": allow_inf},
    )


_BOUND_TEXT = {"at_least": ">= {}", "above": "> {}", "at_most": "<= {}", "below": "< {}"}
_BOUND_OK = {
    "at_least": lambda x, b: x >= b,
    "above": lambda x, b: x > b,
    "at_most": lambda x, b: x <= b,
    "below": lambda x, b: x < b,
}


def range_text(f: dataclasses.Field) -> str:
    """The valid range of a field as text (``> 0``, ``>= 0 and <= 1``, ``one of a, b``), or ''."""
    if f.metadata.get("choices"):
        return "one of " + ", ".join(str(c) for c in f.metadata["choices"])
    bounds = f.metadata.get("bounds") or {}
    return " and ".join(_BOUND_TEXT[k].format(_num_text(v)) for k, v in bounds.items())


def _num_text(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def check_ranges(cfg) -> None:
    """Check every field of a config dataclass against the range its ``opt`` declares.

    Raises a ConfigError naming the first option outside its range, e.g.
    ``--lr -1.0: must be > 0``. NaN is outside every range.

    Args:
        cfg: a config dataclass instance whose fields were made with ``opt``.
    """
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if value is None:
            continue
        choices = f.metadata.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"--{f.name} {value!r}: must be {range_text(f)}")
        bounds = f.metadata.get("bounds")
        if not bounds:
            continue
        if isinstance(value, tuple) and not value:
            raise ConfigError(f"--{f.name}: give at least one value ({range_text(f)})")
        for x in value if isinstance(value, tuple) else (value,):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                continue
            if math.isnan(x) or not all(_BOUND_OK[k](x, b) for k, b in bounds.items()):
                shown = (
                    ",".join(_num_text(v) for v in value) if isinstance(value, tuple) else _num_text(value)
                )
                raise ConfigError(f"--{f.name} {shown}: must be {range_text(f)}")


def check_finite_options(cfg) -> None:
    """A ConfigError naming the first float option that is nan or inf (inf only where its field
    says ``allow_inf``); run after the options' own checks, whose messages say more.

    Args:
        cfg: a config dataclass instance whose fields were made with ``opt``.
    """
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        for x in value if isinstance(value, tuple) else (value,):
            if isinstance(x, float) and not math.isfinite(x) and not (x > 0 and f.metadata.get("allow_inf")):
                rng = range_text(f)
                raise ConfigError(f"--{f.name} {x}: must be a finite number" + (f" ({rng})" if rng else ""))


Number = Union[int, float]
_NONE_WORDS = {"none", "null", "inf", "unlimited"}


def parse_value(text: str, annotation: Any, name: str) -> Any:
    """Parse one command-line value for a field of the given type annotation."""
    hint = annotation
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is Union:
        non_none = [a for a in args if a is not type(None)]
        if type(None) in args and text.strip().lower() in _NONE_WORDS:
            return None
        if set(non_none) == {int, float}:
            return parse_number(text, name)
        if len(non_none) == 1:
            return parse_value(text, non_none[0], name)
        raise TypeError(f"unsupported annotation {hint}")
    if origin in (tuple, typing.Tuple):
        parts = [p for p in text.replace("(", "").replace(")", "").split(",") if p.strip()]
        return tuple(parse_value(p.strip(), args[0], name) for p in parts)
    if hint is bool:
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"--{name}: expected true or false, got {text!r}")
    if hint is int:
        try:
            return int(text)
        except ValueError:
            try:
                val = float(text)
            except ValueError:
                val = math.nan
            if val.is_integer():
                return int(val)
            raise ConfigError(f"--{name}: expected an integer, got {text!r}") from None
    if hint is float:
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"--{name}: expected a number, got {text!r}") from None
    if hint is str:
        return text
    raise TypeError(f"unsupported annotation {hint}")


def parse_number(text: str, name: str) -> Number:
    """An int when written as one (``500``), a float otherwise (``0.01``, ``1e3``, ``1.0``)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--{name}: expected a number, got {text!r}") from None


def resolved_hints(cls) -> dict:
    return typing.get_type_hints(cls)


def field_docs(cls) -> list[tuple[str, str, Any, str]]:
    """(name, type text, default, help) for every field of a config dataclass; the help ends with
    the field's valid range when it declares one."""
    hints = resolved_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        help_text = f.metadata.get("help", "")
        rng = range_text(f)
        if rng:
            help_text = f"{help_text} Valid: {rng}."
        rows.append((f.name, type_text(hints[f.name]), f.default, help_text))
    return rows


def type_text(hint: Any) -> str:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is Union:
        non_none = [a for a in args if a is not type(None)]
        base = "number" if set(non_none) == {int, float} else type_text(non_none[0])
        return f"{base} or none" if type(None) in args else base
    if origin in (tuple, typing.Tuple):
        return f"comma-separated {type_text(args[0])}s"
    return getattr(hint, "__name__", str(hint))


def make_docstring(summary: str, cls) -> str:
    """A docstring documenting every field of ``cls``, for the function users call."""
    lines = [summary.strip(), "", "Args:"]
    for name, typ, default, help_text in field_docs(cls):
        lines.append(f"    {name} ({typ}, default {default!r}): {help_text}")
    return "\n".join(lines)


def to_jsonable(cfg) -> dict:
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def from_dict(cls, values: dict, strict: bool = True):
    """Build ``cls`` from a (JSON) dict, converting lists back to tuples. A missing key takes its
    field's default.

    Args:
        cls: the config dataclass.
        values: option name -> value (a config.json).
        strict: unknown keys are an error; otherwise they are dropped (a run's config.json written
            by a version that had an option this one no longer offers).
    """
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown and strict:
        raise ConfigError(f"unknown option(s) {sorted(unknown)} for {cls.__name__}")
    values = {k: v for k, v in values.items() if k in names}
    hints = resolved_hints(cls)
    kwargs = {}
    for k, v in values.items():
        if isinstance(v, list) and typing.get_origin(hints[k]) in (tuple, typing.Tuple):
            v = tuple(v)
        kwargs[k] = v
    return cls(**kwargs)
