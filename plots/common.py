"""Shared by the plotting scripts: the one flag parser and the results API of the package."""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from spinup_poison.utils.config import ConfigError  # noqa: E402
from spinup_poison.utils.flags import Flag, HelpRequested, parse_command  # noqa: E402
from spinup_poison.utils.results import (  # noqa: E402,F401  (re-exported for the scripts)
    find_runs,
    group_by_variant,
    load_config,
    load_summary,
    variant_label,
    variant_options,
)


def parse_dirs(argv: list[str], default_out: str, script: str) -> tuple[list[str], str]:
    """(result directories, output file) from ``DIR [DIR ...] [--out FILE]``; one line on a mistake.

    Args:
        argv: the script's arguments.
        default_out: the output file when --out is absent.
        script: the script's name, for the usage line.
    """
    flags = {"out": Flag(str, default_out, "the file to write")}
    try:
        dirs, values = parse_command(argv, flags, f"python plots/{script}", "DIR [DIR ...]", min_positional=1)
    except HelpRequested as h:
        print(h)
        raise SystemExit(0) from None
    except ConfigError as e:
        raise SystemExit(f"error: {e}") from None
    return dirs, values["out"]


def runs_by_variant(root: str) -> dict[str, list[str]]:
    """Variant label (run dir name minus experiment prefix and seed) -> finished run dirs under ``root``."""
    exp = os.path.basename(root.rstrip("/"))
    out = {}
    for label, dirs in find_runs([root], marker="summary.json").items():
        short = label[len(exp) + 1 :] if label.startswith(exp + "_") else label
        out[short or "(default)"] = dirs
    return out
