"""Shared by the plotting scripts: find runs, group them by variant, read their summaries."""
from __future__ import annotations

import json
import os
import re
import sys
from collections import defaultdict

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def runs_by_variant(root: str) -> dict[str, list[str]]:
    """Variant label (run dir name minus the experiment prefix and seed) -> finished run dirs."""
    groups = defaultdict(list)
    exp = os.path.basename(root.rstrip("/"))
    for dirpath, _, files in os.walk(root):
        if "summary.json" in files:
            name = re.sub(r"_s\d+$", "", os.path.basename(dirpath))
            label = name[len(exp) + 1:] if name.startswith(exp + "_") else name
            groups[label or "(default)"].append(dirpath)
    return dict(sorted(groups.items()))


def load_summary(run_dir: str) -> dict:
    with open(os.path.join(run_dir, "summary.json")) as f:
        return json.load(f)


def load_config(run_dir: str) -> dict:
    with open(os.path.join(run_dir, "config.json")) as f:
        return json.load(f)


def parse_out(argv: list[str], default: str) -> tuple[list[str], str]:
    dirs, out = [], default
    it = iter(argv)
    for a in it:
        if a == "--out":
            out = next(it)
        else:
            dirs.append(a)
    if not dirs:
        raise SystemExit(f"usage: {os.path.basename(sys.argv[0])} DIR [DIR ...] [--out FILE]")
    return dirs, out
