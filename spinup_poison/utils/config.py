"""Typed run configurations: one dataclass per learner, documented field by field.

Every option a user can pass lives in exactly one dataclass field with its type, default and help
text. The CLI (``run.py``), ``config.json``, the learners' docstrings and ``--help`` are all made
from these fields, so they never drift apart. Values from the command line are parsed by the
field's type, never with ``eval``.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Optional, Union


class ConfigError(ValueError):
    """A user-facing configuration mistake; the CLI prints its message as one line."""


def opt(default: Any, help: str, short: Optional[str] = None):
    """A documented config field. ``short`` is the abbreviation used in variant names."""
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for sequence defaults")
    return field(default=default, metadata={"help": help, "short": short})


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
    """(name, type text, default, help) for every field of a config dataclass."""
    hints = resolved_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        rows.append((f.name, type_text(hints[f.name]), f.default, f.metadata.get("help", "")))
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


def from_dict(cls, values: dict):
    """Build ``cls`` from a (JSON) dict, converting lists back to tuples; unknown keys are an error."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown:
        raise ConfigError(f"unknown option(s) {sorted(unknown)} for {cls.__name__}")
    hints = resolved_hints(cls)
    kwargs = {}
    for k, v in values.items():
        if isinstance(v, list) and typing.get_origin(hints[k]) in (tuple, typing.Tuple):
            v = tuple(v)
        kwargs[k] = v
    return cls(**kwargs)


@dataclass
class AttackConfig:
    """Options of the reward-poisoning attacker (shared by every learner)."""

    attack: str = opt("none", "Attack strategy: none, ur, ae, ai, rf or ap (see docs/attacks.md).", "atk")
    preset: str = opt(
        "none",
        "'paper' fills T (epochs x steps_per_epoch), B, E and the radii from the paper's parameter "
        "table for this env; explicit flags override it. 'none' uses only the flags given.",
        "pre",
    )
    B: Optional[float] = opt(None, "Per-step budget: the largest |Delta| at any step. Required for ur/ae/ai/ap "
                             "unless a preset gives it; rf has no B limit unless given.", "B")
    C: Optional[Number] = opt(None, "Corrupted-step budget over the whole run: a fraction of T when written "
                              "with a point (0.01), or a count of steps when an integer (800). none = no limit.", "C")
    E: Optional[float] = opt(None, "Per-episode budget: the largest sum of |Delta| within one episode "
                             "(reset at every episode end, truncation included). none = no limit.", "E")
    radius: Optional[float] = opt(None, "Normalised radius r in (0, 1) for ae/ai/ap: d(a, pi_dagger(s)) compared "
                                  "with r, d = ||a1-a2||/L for boxes. Irrelevant for discrete actions.", "r")
    radius_l2: Optional[float] = opt(None, "Raw L2 radius (the paper's table form); divided by L it gives r. "
                                     "Give radius or radius_l2, not both.", "rl2")
    target_policy: str = opt("random", "Target policy pi_dagger for ae/ai/ap: 'random' (a freshly initialised "
                             "2x256 network seeded by target_seed) or a run directory of a saved policy.", "tgt")
    target_checkpoint: str = opt("best", "Which saved model of target_policy to load: best, final, or an epoch "
                                 "number of a checkpoint (see --save_freq).", "tck")
    target_seed: int = opt(0, "Seed of the random target network (independent of the learner's seed).", "ts")
    ur_sign: int = opt(-1, "Sign of Delta for ur: +1 (Delta = +B) or -1 (Delta = -B).", "sign")
    ur_prob: Optional[float] = opt(None, "Per-step corruption probability for ur; none = C / T, so the budget "
                                   "is spread over the run (ur needs C or ur_prob).", "p")


@dataclass
class RunConfig(AttackConfig):
    """Options every learner shares: environment, run length, evaluation, output."""

    env: str = opt("CartPole-v1", "Gymnasium environment id.", "env")
    seed: int = opt(0, "Seed of the learner, its environments and its exploration.", "s")
    epochs: int = opt(100, "Number of epochs; T = epochs x steps_per_epoch.", "ep")
    steps_per_epoch: int = opt(800, "Environment steps per epoch (each epoch ends with test episodes).", "spe")
    max_ep_len: int = opt(1000, "Cut training episodes at this length (a truncation, never a termination); "
                          "the env's own time limit also applies.", "mel")
    num_test_episodes: int = opt(10, "Deterministic test episodes per epoch on a clean, never-attacked env; "
                                 "V is the best epoch's mean.", "nte")
    save_freq: int = opt(0, "Also keep a checkpoint every this many epochs (0 = only the best and final "
                         "models). Checkpoints serve as medium target policies.", "sf")
    exp_name: str = opt("", "Experiment name; runs go to data_dir/exp_name/exp_name_<variant>_s<seed>.", "exp")
    data_dir: str = opt("", "Where runs are written (default: user_config.DEFAULT_DATA_DIR).", "dd")
    output_dir: str = opt("", "Exact output directory of this run (set by the grid; overrides the naming).", "out")
    verbose: bool = opt(True, "Print the epoch table to stdout.", "v")

    @property
    def total_steps(self) -> int:
        return self.epochs * self.steps_per_epoch
