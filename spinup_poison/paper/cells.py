"""Cells by identity: what the report reads wherever a run is committed, not by which item trained it.

A cell is the set of runs that differ only in their seed. Its identity (``cell_identity``) is the
learner and the options that change a run's results (``run_files.result_options``), the seed left
out; an option a record lacks reads as its default (as ``run_files.config_differences`` compares a
run with its config), a target policy is named by its run directory (a record made elsewhere names
the same expert by another path), a random pi_dagger drawn with the run's own seed is part of the
seed, and a run with no attack drops the options only an attack reads
(its B, C, E, preset, target, ...), so a clean run made with the plain ``td3`` command is the clean
cell of every item. ``committed_runs`` indexes every finished run recorded under the results
folder (``<run>/config.json`` beside ``<run>/summary.json``); ``fill_rows`` gives an item's rows the
seeds of their cell committed elsewhere (its JSON's own seeds first), and the cells it plans that
its JSON lacks. A seed committed in several folders reads the item's own run, else the one of the
earliest folder the caller gives (the report: its items in order), else the first in path order.
"""

from __future__ import annotations

import json
import os
from typing import Optional, Sequence

from spinup_poison.algos.names import config_class
from spinup_poison.algos.run_files import result_options
from spinup_poison.utils.files import read_json
from spinup_poison.utils.stats import seed_stats

# The options only an attack reads: a run without attack is the same run whatever they hold.
ATTACK_ONLY = (
    "B",
    "C",
    "E",
    "budget",
    "pacing",
    "preset",
    "radius",
    "radius_l2",
    "target_checkpoint",
    "target_policy",
    "target_seed",
    "ur_prob",
    "ur_sign",
)
ATTACK_ONLY_PREFIXES = ("kbatch_", "va2cp_")


def cell_identity(config: dict) -> Optional[str]:
    """A run's cell: the learner and its result-changing options but the seed (JSON text), or None
    for a config without a known learner.

    Args:
        config: a run's config.json, or a planned run's options with ``algo``.
    """
    try:
        defaults = result_options(config_class(config["algo"])())
    except (KeyError, TypeError, ValueError):
        return None
    options = {k: config.get(k, d) for k, d in defaults.items() if k != "seed"}
    if options.get("target_seed") == config.get("seed", defaults["seed"]):
        options["target_seed"] = "the run's seed"  # pi_dagger drawn per seed: part of the seed
    if options.get("target_policy"):
        options["target_policy"] = os.path.basename(str(options["target_policy"]).rstrip("/"))
    if options.get("attack", "none") == "none":
        options = {
            k: v
            for k, v in options.items()
            if k not in ATTACK_ONLY and not k.startswith(ATTACK_ONLY_PREFIXES)
        }
    return json.dumps(options, sort_keys=True, default=str)


def committed_runs(results_root: str) -> dict:
    """Every finished run recorded under ``results_root``: identity -> seed -> [(V, the run's folder
    relative to ``results_root``)], a seed's folders in sorted order (an item's copy of another's
    run is one more folder of the same seed). A damaged record is no run, nor is one whose config
    or summary is a link or not a regular file (only JSON is read, never a pickle).

    Args:
        results_root: the results folder (the parent of ``results/paper``).
    """
    index: dict = {}
    for here, dirs, _ in os.walk(results_root):
        dirs.sort()
        paths = [os.path.join(here, n) for n in ("config.json", "summary.json")]
        if not all(os.path.isfile(f) and not os.path.islink(f) for f in paths):
            continue  # a link (which may lead out of results/) or a FIFO is no record
        try:
            config = read_json(os.path.join(here, "config.json"))
            v = float(read_json(os.path.join(here, "summary.json"))["V"])
            seed = int(config["seed"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        identity = cell_identity(config)
        if identity is not None:
            found = index.setdefault(identity, {}).setdefault(seed, [])
            found.append((v, os.path.relpath(here, results_root)))
    return index


def fill_rows(
    rows: list[dict], planned: dict, index: dict, own: str, precedence: Sequence[str] = ()
) -> list[dict]:
    """An item's rows with each cell's seeds wherever they are committed: a row whose cell (by
    identity) has more committed seeds than the row reads all of them (``also_from``: the folders
    outside the item's own records they come from), and a planned cell the JSON has no row for gets
    one when any of its seeds is committed. Rows the plan does not know stay as they are.

    Args:
        rows: the item's JSON rows.
        planned: (env, algo, label, sweep value, impl) -> the cell's identity (``cell_identity``).
        index: ``committed_runs``.
        own: the item's records folder relative to the results folder (``paper/<item>/<scale>/runs``).
        precedence: folder prefixes in the order a seed committed in several of them is read from
            after ``own`` (the report passes the items' folders in the report's item order); a seed
            in none of them reads its first folder in sorted order.
    """
    out, seen = [], set()
    for r in rows:
        key = (r["env"], r["algo"], r["label"], r["x"], r.get("impl", "ours"))
        seen.add(key)
        out.append(_with_seeds(r, index.get(planned.get(key), {}), own, precedence))
    for key in sorted(set(planned) - seen, key=str):
        found = index.get(planned[key], {})
        if found:
            env, algo, label, x, impl = key
            empty = {"env": env, "algo": algo, "label": label, "x": x, "impl": impl, "runs": []}
            out.append(_with_seeds({**empty, "seeds": 0, "V_per_seed": []}, found, own, precedence))
    return out


def _with_seeds(row: dict, found: dict, own: str, precedence: Sequence[str] = ()) -> dict:
    """``row`` reading every seed of ``found`` (seed -> [(V, folder)]) when it has more than the
    row; the row as it is otherwise. A seed found in several folders reads the one in ``own``,
    else the one under the earliest of ``precedence``, else the first in sorted order."""
    if len(found) <= row["seeds"]:
        return row
    # A seed run twice (by two items; packs of other sizes round otherwise) reads by a precedence
    # fixed by the report, not by whichever folder name sorts first.
    chosen = [_read_first(runs, (own + os.sep, *precedence)) for _, runs in sorted(found.items())]
    values = [v for v, _ in chosen]
    elsewhere = [f for _, f in chosen if not f.startswith(own + os.sep)]
    stats = seed_stats(values)
    return {
        **row,
        "seeds": stats["n"],
        "V_per_seed": values,
        "V_mean": stats["mean"],
        "V_std": stats["std"],
        "V_ci95": stats["ci95"],
        "also_from": sorted({os.path.dirname(f) for f in elsewhere}),
    }


def _read_first(runs: list, precedence: Sequence[str]) -> tuple:
    """The (V, folder) of one seed that is read: the run under the earliest prefix of
    ``precedence`` that has one, else the first folder in sorted order.

    Args:
        runs: the seed's [(V, folder)], folders in sorted order (``committed_runs``).
        precedence: folder prefixes, each ending in the path separator.
    """
    for prefix in precedence:
        for r in runs:
            if r[1].startswith(prefix):
                return r
    return runs[0]
