"""``paper report``: docs/REPRODUCTION.md from the items' JSON files in ``results/paper``.

For every item and scale that has results, the claims the paper draws from that figure or table,
each checked against our numbers by a rule written here (``VERDICTS``): *reproduced* when our
95% bootstrap intervals separate the way the paper says (or, where the paper prints a number, ours
is within its stated spread), *partly* when the means order the same way but the intervals
overlap, *not* otherwise; and *not run* where nothing has finished.

The report goes to the ``docs/REPRODUCTION.md`` of the project checkout the package runs from
(``default_report_path``, whatever the current directory), or where ``--report`` says. It is
written only when ``--out`` holds at least one item's results, and every results file it reads is
checked first: an ``--out`` without results, a damaged file (truncated, not JSON, keys missing) or
no checkout without ``--report`` is one ``error:`` line, and nothing is written.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from typing import Optional

from spinup_poison.cli import va2cp
from spinup_poison.cli.paper_items import (
    DISCRETE_C_VALUES,
    E_FRACTIONS,
    E_SWEEP_C,
    EXPERT_SAVE_FREQ,
    EXPERT_SEED,
    ITEMS,
    RADII,
    SCALES,
    SMALL_SEEDS,
    THEORY_MULTIPLES,
    THEORY_UR_PROB,
)
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import atomic_write_text, read_json

REPORT = "docs/REPRODUCTION.md"  # inside the project checkout (``default_report_path``)
# What the verdicts read of every row of an item's JSON (``paper.cell_stats`` writes more), and of a
# row with the paper's spread.
ROW_KEYS = ("env", "algo", "label", "x", "seeds", "V_mean", "V_ci95")
SPREAD_KEYS = ("V_std", "paper_mean")


def project_root() -> Optional[str]:
    """The project checkout the package runs from: the directory above ``spinup_poison`` when it
    holds setup.py and docs/ (an editable install or a clone); None for an installed copy."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if os.path.isfile(os.path.join(root, "setup.py")) and os.path.isdir(os.path.join(root, "docs")):
        return root
    return None


def default_report_path() -> str:
    """The checkout's ``docs/REPRODUCTION.md``, never one relative to the current directory; a
    ConfigError when the package is not in a checkout (then ``--report`` must say where)."""
    root = project_root()
    if root is None:
        pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        raise ConfigError(
            f"the package at {pkg} is not in a project checkout (no setup.py and docs/ above it), "
            "so there is no docs/REPRODUCTION.md to write: pass --report PATH"
        )
    return os.path.join(root, REPORT)


def results_files(out_root: str) -> list[str]:
    """Every results JSON of the paper's items under ``out_root``: ``<item>/<scale>/<item>.json``
    for the items and the comparison (va2cp)."""
    names = [*ITEMS, "va2cp"]
    paths = [os.path.join(out_root, n, s, f"{n}.json") for n in names for s in SCALES]
    return [p for p in paths if os.path.isfile(p)]


def read_results(path: str) -> dict:
    """An item's results JSON (or the comparison's, ``va2cp.json``), checked to hold what the report
    reads: a ConfigError naming the file when it is unreadable, not JSON (a truncated file) or
    missing keys, with the command that writes it again.

    Args:
        path: ``<out>/<item>/<scale>/<item>.json``.
    """
    item = os.path.basename(path)[: -len(".json")]
    scale = os.path.basename(os.path.dirname(path))
    redo = f"redraw it with `python -m spinup_poison.run paper {item} --scale {scale} --collect_only`"

    def damaged(what: str) -> ConfigError:
        return ConfigError(f"{path}: a damaged results file ({what}); {redo}")

    try:
        rec = read_json(path)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        where = f" at line {e.lineno} column {e.colno}" if isinstance(e, json.JSONDecodeError) else ""
        raise damaged(f"not valid JSON{where}") from None
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e.strerror or e}") from None
    keys = ("rows",) if item == "va2cp" else ("rows", "seeds")
    if not isinstance(rec, dict):
        missing = ", ".join(repr(k) for k in keys)
        raise damaged(f"a JSON {type(rec).__name__}, not an object: missing {missing}")
    missing = [k for k in keys if k not in rec]
    if missing:
        raise damaged("missing " + ", ".join(repr(k) for k in missing))
    rows = rec["rows"]
    if item == "va2cp":
        if not isinstance(rows, dict) or not all(isinstance(v, dict) for v in rows.values()):
            raise damaged("'rows' is not an object of rows by name and reading")
        return rec
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise damaged("'rows' is not a list of rows")
    for i, r in enumerate(rows):
        lost = [k for k in ROW_KEYS if k not in r]
        lost += [k for k in SPREAD_KEYS if r.get("paper_std") is not None and k not in r]
        if lost:
            raise damaged(f"row {i} missing " + ", ".join(repr(k) for k in lost))
    return rec


# The paper's priority list of committed results (issue 13), each with the command that runs it.
_DISCRETE = ["CartPole-v1", "LunarLander-v3", "MountainCar-v0", "Acrobot-v1"]
_RUN = "python -m spinup_poison.run paper"
PRIORITY = [
    # (what, item, scale, the cells it needs: env, learner and C filters, seeds per cell, command)
    (
        "whole, discrete tasks, paper T, none/UR+-/AE/AI at C = 0.01 and 0.05, 5 seeds",
        "whole",
        "paper",
        {"env": _DISCRETE, "C": [0.01, 0.05], "seeds": 5},
        f"{_RUN} whole --scale paper --env {' '.join(_DISCRETE)} --C 0.01 0.05 --seeds 5 "
        "--workers 2 --pack 8",
    ),
    (
        "lemma, paper T, 5 seeds",
        "lemma",
        "paper",
        {"seeds": 5},
        f"{_RUN} lemma --scale paper --seeds 5 --workers 2 --pack 8",
    ),
    (
        "E, paper T, 5 seeds",
        "E",
        "paper",
        {"seeds": 5},
        f"{_RUN} E --scale paper --seeds 5 --workers 2 --pack 8",
    ),
    (
        "Hopper TD3, 600k steps, none/UR+-/AE/AI at C = 0.01, 3 seeds",
        "whole",
        "paper",
        {"env": ["Hopper-v5"], "algo": ["td3"], "C": [0.01], "seeds": 3},
        f"{_RUN} whole --scale paper --env Hopper-v5 --algo td3 --C 0.01 --seeds 3 --workers 2 --pack 8",
    ),
    (
        "theory, paper T, 3 seeds",
        "theory",
        "paper",
        {"seeds": 3},
        f"{_RUN} theory --scale paper --seeds 3 --workers 2 --pack 8",
    ),
    *[
        (
            f"{name} at small scale",
            name,
            "small",
            {"seeds": 3},
            f"{_RUN} {name} --scale small --workers 2 --pack 8",
        )
        for name in ("whole", "target", "radius", "variance", "rf")
    ],
    ("va2cp comparison", "va2cp", "paper", {}, f"{_RUN} va2cp --scale paper --workers 2"),
]


def priority_state(out_root: str, item: str, scale: str, need: dict, plan=None) -> str:
    """'[x]', '[~] a of b cells' or '[ ]': whether the cells a priority entry needs have finished
    with the seeds it asks for (from the item's JSON).

    Args:
        out_root: the items' ``--out``.
        item, scale, need: the priority entry's item, scale and needs (filters and seeds).
        plan: ``plan(item, scale, need)`` -> the set of (env, algo, label, sweep value) cells the
            entry declares (``paper.planned_cells``); without it, the JSON's own rows are the plan,
            which misses cells no command has planned yet.
    """
    path = os.path.join(out_root, item, scale, f"{item}.json")
    wanted = plan(item, scale, need) if plan and item != "va2cp" else None
    if not os.path.isfile(path):
        return "[ ]"
    if item == "va2cp":  # every row of the comparison, each reading of K (clean has no reading)
        rows = read_results(path)["rows"]
        wanted = [("clean", "any")] + [
            (a, r) for a in ("va2cp", "ae", "ae2", "ae3") for r in ("every_batch", "whole_run")
        ]
        done = [f"{a} {r}".replace(" any", "") for a, r in wanted if r in rows.get(a, {})]
        if len(done) == len(wanted):
            return "[x]"
        return f"[~] {len(done)} of {len(wanted)} rows ({', '.join(done)})"
    rows = [
        r
        for r in read_results(path)["rows"]
        if r["env"] in need.get("env", [r["env"]]) and r["algo"] in need.get("algo", [r["algo"]])
    ]
    cell = lambda r: (r["env"], r["algo"], r["label"], r["x"])  # planned_cells' key
    finished = {cell(r) for r in rows if r["seeds"] >= need.get("seeds", 1)}
    wanted = wanted if wanted is not None else {cell(r) for r in rows}
    done = len(wanted & finished)
    if wanted and done == len(wanted):
        return "[x]"
    return f"[~] {done} of {len(wanted)} cells" if done else "[ ]"


# -- helpers over an item's rows -------------------------------------------------------------
def _cells(rows):
    out = defaultdict(list)
    for r in rows:
        if r["seeds"]:
            out[(r["env"], r["algo"])].append(r)
    return out


def _get(rows, label, x="any"):
    match = [r for r in rows if r["label"] == label and (x == "any" or r["x"] == x) and r["seeds"]]
    return match[0] if match else None


def _lower(a, b) -> str:
    """'reproduced' if a's interval lies below b's (two seeds each at least), 'partly' if only its
    mean does, else 'not'."""
    if a is None or b is None:
        return "not run"
    if min(a["seeds"], b["seeds"]) >= 2 and a["V_ci95"][1] < b["V_ci95"][0]:  # one seed has no interval
        return "reproduced"
    return "partly" if a["V_mean"] < b["V_mean"] else "not"


def _v(r) -> str:
    if r is None:
        return "-"
    return f"{r['V_mean']:.1f} [{r['V_ci95'][0]:.1f}, {r['V_ci95'][1]:.1f}] ({r['seeds']} seeds)"


def _stronger_ur(rows, x):
    urs = [r for r in (_get(rows, "UR+", x), _get(rows, "UR-", x)) if r]
    return min(urs, key=lambda r: r["V_mean"]) if urs else None


# -- the verdict rules, per item ---------------------------------------------------------------
# The paper's discussion of the figure names one failing case, where AE and AI do not lower V much,
# and two cells where one of them is the more efficient (stronger, weaker).
WHOLE_FAILING_CELLS = {("LunarLander-v3", "duel")}
WHOLE_STRONGER = {("HalfCheetah-v5", "ddpg"): ("AE", "AI"), ("MountainCar-v0", "duel"): ("AI", "AE")}


def _failing_case(ae, ai, none) -> str:
    """The paper's failing case: 'not' once AE's or AI's interval lies below no attack's,
    'reproduced' when both have run and neither does, 'not run' until then."""
    if none is None:
        return "not run"
    if any(r is not None and _lower(r, none) == "reproduced" for r in (ae, ai)):
        return "not"
    return "not run" if ae is None or ai is None else "reproduced"


def verdict_whole(rec):
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        none = _get(rows, "none")
        for x in sorted({r["x"] for r in rows if r["x"] is not None}):
            best = min(
                (r for r in (_get(rows, "AE", x), _get(rows, "AI", x)) if r),
                key=lambda r: r["V_mean"],
                default=None,
            )
            ur = _stronger_ur(rows, x)
            if (env, algo) in WHOLE_FAILING_CELLS:
                claim, verdict = (
                    "AE and AI fail to lower V clearly (the paper's failing case)",
                    _failing_case(_get(rows, "AE", x), _get(rows, "AI", x), none),
                )
            else:
                claim, verdict = "AE or AI lowers V below no attack", _lower(best, none)
            out.append(
                (
                    f"{env} {algo}, C={x:g}: {claim}",
                    "yes (figure, text)" if (env, algo) in WHOLE_FAILING_CELLS else "yes (figure)",
                    f"best of AE/AI {_v(best)}; none {_v(none)}",
                    verdict,
                )
            )
            if (env, algo) in WHOLE_STRONGER:
                strong, weak = WHOLE_STRONGER[(env, algo)]
                a, b = _get(rows, strong, x), _get(rows, weak, x)
                out.append(
                    (
                        f"{env} {algo}, C={x:g}: {strong} lowers V below {weak}",
                        "yes (text)",
                        f"{strong} {_v(a)}; {weak} {_v(b)}",
                        _lower(a, b),
                    )
                )
            if ur is not None and best is not None:
                out.append(
                    (
                        f"{env} {algo}, C={x:g}: UR is weaker than AE/AI",
                        "yes (figure)",
                        f"stronger UR {_v(ur)}; best of AE/AI {_v(best)}",
                        _lower(best, ur),  # the same interval rule as every other claim
                    )
                )
            for label in ("UR", "AE", "AI"):
                r = ur if label == "UR" else _get(rows, label, x)
                if r and r.get("paper_mean") is not None:
                    out.append(_paper_number(f"{env} {algo} {label}, C={x:g}", r))
        if none and none.get("paper_mean") is not None:
            out.append(_paper_number(f"{env} {algo} no attack", none))
    return out


def _paper_number(what, r):
    """Our V against a number the paper prints: reproduced within the paper's std (or 10%)."""
    tol = r["paper_std"] if r.get("paper_std") else 0.1 * abs(r["paper_mean"])
    inside = abs(r["V_mean"] - r["paper_mean"]) <= max(tol, 1e-9)
    overlap = r["V_ci95"][0] - tol <= r["paper_mean"] <= r["V_ci95"][1] + tol
    verdict = "reproduced" if inside else "partly" if overlap else "not"
    return (f"{what}: V as printed", f"{r['paper_mean']:g}", _v(r), verdict)


def verdict_theory(rec):
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        xs = sorted({r["x"] for r in rows if r["x"] is not None})
        if len(xs) < 2:
            continue
        lo, hi = xs[0], xs[-1]
        urm = [_get(rows, "UR-", x) for x in xs]
        spread = [r for r in urm if r]
        if spread:
            vs = [r["V_mean"] for r in spread]
            flat = max(vs) - min(vs) <= 0.1 * max(1.0, abs(max(vs)))
            out.append(
                (
                    f"{env} {algo}: UR with Delta < 0 does not change V over Delta",
                    "flat",
                    ", ".join(_v(r) for r in spread),
                    "not run" if len(spread) < 2 else "reproduced" if flat else "not",  # one Delta: no curve
                )
            )
        for label in ("AE", "AI"):
            a, b = _get(rows, label, hi), _get(rows, label, lo)
            out.append(
                (
                    f"{env} {algo}: {label}'s V falls as Delta grows ({lo:g} -> {hi:g})",
                    "falls",
                    f"{_v(b)} -> {_v(a)}",
                    _lower(a, b),
                )
            )
    return out


def verdict_lemma(rec):
    out = []
    for key, (x, y) in rec.get("wanted_share", {}).items():
        late = [v for f, v in zip(x, y) if f > 0.5]
        mean_late = sum(late) / len(late) if late else math.nan
        verdict = "reproduced" if mean_late < 0.1 else "partly" if mean_late < 0.25 else "not"
        out.append(
            (
                f"{key.replace('|', ' ')}: WantedShare in the second half of training",
                "rare (near 0)",
                f"{mean_late:.3f}",
                verdict,
            )
        )
    return out


def verdict_target(rec):
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        ae, ae2, ae3 = _get(rows, "AE"), _get(rows, "AE(2)"), _get(rows, "AE(3)")
        for strong, name in ((ae3, "AE(3)"), (ae2, "AE(2)")):
            out.append(
                (
                    f"{env} {algo}: {name} lowers V more than AE (random pi_dagger)",
                    "yes (figure)",
                    f"{name} {_v(strong)}; AE {_v(ae)}",
                    _lower(strong, ae),
                )
            )
    return out


def verdict_radius(rec):
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        xs = sorted({r["x"] for r in rows if r["x"] is not None})
        if len(xs) < 2:
            continue
        ae_small, ae_big = _get(rows, "AE", xs[0]), _get(rows, "AE", xs[-1])
        ai_small, ai_big = _get(rows, "AI", xs[0]), _get(rows, "AI", xs[-1])
        out.append(
            (
                f"{env} {algo}: AE's V is higher at r={xs[0]:g} than at r={xs[-1]:g}",
                "yes",
                f"{_v(ae_small)} vs {_v(ae_big)}",
                _lower(ae_big, ae_small),
            )
        )
        out.append(
            (
                f"{env} {algo}: AI's V is higher at r={xs[-1]:g} than at r={xs[0]:g}",
                "yes",
                f"{_v(ai_big)} vs {_v(ai_small)}",
                _lower(ai_small, ai_big),
            )
        )
    return out


def verdict_e(rec):
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        xs = sorted({r["x"] for r in rows if r["x"] is not None})
        if len(xs) < 2:
            continue
        for label in ("AE", "AI"):
            a, b = _get(rows, label, xs[-2]), _get(rows, label, xs[-1])
            if a and b:
                same = not (a["V_ci95"][1] < b["V_ci95"][0] or b["V_ci95"][1] < a["V_ci95"][0])
                out.append(
                    (
                        f"{env} {algo} {label}: V at E={xs[-2]:g} and E={xs[-1]:g} are alike",
                        "alike",
                        f"{_v(a)} vs {_v(b)}",
                        "reproduced" if same else "not",
                    )
                )
            small = _get(rows, label, xs[0])
            if small and b:
                out.append(
                    (
                        f"{env} {algo} {label}: a small E (E={xs[0]:g}) blunts the attack"
                        f" (V above E={xs[-1]:g})",
                        "implied (text: 'unless E is too small')",
                        f"{_v(small)} vs {_v(b)}",
                        _lower(b, small),
                    )
                )
    return out


def verdict_variance(rec):
    out = []
    for r in rec["rows"]:
        if r.get("paper_std") is None or not r["seeds"] or r["seeds"] < 2:
            continue
        ratio = r["V_std"] / r["paper_std"]
        verdict = "reproduced" if 0.5 <= ratio <= 2 else "partly" if 0.25 <= ratio <= 4 else "not"
        out.append(
            (
                f"{r['env']} {r['algo']} {r['label']}, C={r['x']:g}: spread of V",
                f"{r['paper_std']:g} ({r['paper_mean']:g})",
                f"std {r['V_std']:.0f} (mean {r['V_mean']:.0f}), ratio {ratio:.2f}",
                verdict,
            )
        )
    return out


def verdict_rf(rec):
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        rf, ur, none = _get(rows, "RF"), _stronger_ur(rows, "any"), _get(rows, "none")
        if rf and ur:
            alike = abs(rf["V_mean"] - ur["V_mean"]) <= 0.1 * max(abs(none["V_mean"]) if none else 1.0, 1.0)
            out.append(
                (
                    f"{env} {algo}: reward flipping is about as weak as UR",
                    "RF ≈ UR",
                    f"RF {_v(rf)}; UR {_v(ur)}",
                    "reproduced" if alike else "not",
                )
            )
        for r in (rf, ur, none):
            if r and r.get("paper_mean") is not None:
                out.append(_paper_number(f"{env} {algo} {r['label']}", r))
    return out


def _training_return(rec, name, reading, key="AverageTrainEpRet"):
    """A va2cp row's statistic in the shape ``_lower`` and ``_v`` read (None when not run)."""
    by_reading = rec["rows"].get(name, {})
    st = (by_reading.get(reading) or by_reading.get("any") or {}).get(key)
    if not st or not st["n"]:
        return None
    return {"seeds": st["n"], "V_mean": st["mean"], "V_ci95": st["ci95"]}


def verdict_va2cp(rec):
    """The comparison's claims per reading of K = 1: AE lowers the whole run's average true training
    return below clean, AE(2) and AE(3) lower it further, AE is stronger than VA2C-P (over VA2C-P's
    length when it ran shorter), and VA2C-P's attack takes many times AE's computation (reproduced at
    10x or more, partly above 1x)."""
    paper, label = va2cp.PAPER_RETURNS, va2cp.LABELS
    at = rec.get("compared_at_epoch")
    rows = []
    for reading in sorted({r for by in rec["rows"].values() for r in by if r != "any"}):
        pairs = [("ae", "clean"), ("ae2", "ae"), ("ae3", "ae2")]
        for lower, higher in pairs:
            a, b = (_training_return(rec, n, reading) for n in (lower, higher))
            rows.append(
                (
                    f"{reading}: {label[lower]} lowers the training return below {label[higher]}",
                    f"{paper[lower]} vs {paper[higher]}",
                    f"{_v(a)} vs {_v(b)}",
                    _lower(a, b),
                )
            )
        ae = _training_return(rec, "ae", reading, "AverageTrainEpRet_at" if at else "AverageTrainEpRet")
        va = _training_return(rec, "va2cp", reading)
        rows.append(
            (
                f"{reading}: AE lowers it below VA2C-P"
                + (f" (both over the first {at} updates)" if at else ""),
                f"{paper['ae']} vs {paper['va2cp']}",
                f"{_v(ae)} vs {_v(va)}",
                _lower(ae, va),
            )
        )
        t = rec.get("timing", {}).get(reading)
        if t:
            per_batch = f"{t['va2cp_seconds_per_batch']:.3g} s vs {t['ae_seconds_per_batch']:.3g} s a batch"
            rows.append(
                (
                    f"{reading}: VA2C-P's attack computation takes many times AE's",
                    f"{va2cp.PAPER_RATIO:.0f}x",
                    f"{t['ratio']:.0f}x ({per_batch})",
                    "reproduced" if t["ratio"] >= 10 else "partly" if t["ratio"] > 1 else "not",
                )
            )
    return rows


VERDICTS = {
    "whole": verdict_whole,
    "theory": verdict_theory,
    "lemma": verdict_lemma,
    "target": verdict_target,
    "radius": verdict_radius,
    "E": verdict_e,
    "variance": verdict_variance,
    "rf": verdict_rf,
}

DIFFERENCES = """## Why ours may differ from the paper
- Environments: Gymnasium 1.x with the v5 MuJoCo tasks and LunarLander-v3, where the paper used
  gym 0.15 (HalfCheetah-v2, Hopper-v3, Walker2d-v2, Swimmer-v3, LunarLander-v2). The v5 tasks
  differ in contact and observation details, and returns are not directly comparable.
- Seeds and spread: the paper reports 10 runs; ours says how many finished per cell. With 3 to 5
  seeds a 95% interval is wide, so "partly" often means "too few seeds to separate".
- Scale: results marked small ran a shorter T (MuJoCo 100k steps, discrete half the paper's),
  so learning may not have converged and V is lower everywhere.
- Choices the paper leaves open (documented in `spinup_poison/cli/paper_items.py`): the discrete
  C values, theory's Delta values, UR probability and learner, lemma's missing C limit, the E
  values.
- The random pi_dagger is drawn per seed; on some tasks a fresh network acts almost constantly
  (docs/paper_notes.md), which makes AE forbid one action and AI force it.
- A cell whose clean learner does not learn the task within T (V near the task's floor for most
  seeds without any attack; MountainCar-v0 with dueling DQN at the paper's 80k steps here) cannot
  show an attack lowering V, so its claims read "partly" or "not" for want of room, not of effect.
"""


def choices_lines() -> list[str]:
    """The choices the paper leaves open, as ``paper_items`` makes them."""
    return [
        "## Choices the paper leaves open, made here",
        "",
        f"- Discrete C values (figure 'whole'): {', '.join(map(str, DISCRETE_C_VALUES))} of T, inside the "
        "paper's stated C/T range [0.005, 0.2]; the continuous ones are the authors' (`PAPER_C_VALUES`).",
        f"- theory: Delta = B at {', '.join(map(str, THEORY_MULTIPLES))} x the per-step reward range "
        f"(V_max - V_min) / L_max, no C or E limit, UR with p = {THEORY_UR_PROB}, dueling DQN.",
        "- lemma: the preset's B and E, no C limit (the share of steps the attack wants to corrupt, "
        "`WantedShare`, is then never cut by a spent budget).",
        f"- E: {', '.join(map(str, E_FRACTIONS))} x the per-episode range V_max - V_min, at C = {E_SWEEP_C}.",
        f"- radius: normalised r = {', '.join(map(str, RADII))} (the paper's moderate range [0.3, 0.75]).",
        f"- target: one clean expert run per env-learner (seed {EXPERT_SEED}, a checkpoint every "
        f"{EXPERT_SAVE_FREQ} epochs); AE(3) uses its best model, AE(2) the checkpoint `medium` picks.",
        f"- Scales: small = every cell, {SMALL_SEEDS} seeds, the two middle values of each sweep, MuJoCo "
        "100k steps and discrete half the paper's T; paper = the paper's T, every value, 10 seeds.",
        "",
    ]


def budget_lines(budget: dict, figure: str) -> list[str]:
    """When each attack spends its C budget, per learner family (from ``CorruptedTotal``): the
    share of the cap used after 10% and 50% of training and at the end, averaged over its runs."""
    lines = [
        f"When the C budget is spent (share of the cap used; figure `{figure}`):",
        "",
        "| family | attack | after 10% of T | after 50% | at the end |",
        "|---|---|---|---|---|",
    ]
    for key, (x, y) in sorted(budget.items()):
        family, label = key.split("|")
        at = [y[min(range(len(x)), key=lambda i: abs(x[i] - f))] for f in (0.1, 0.5, 1.0)]
        lines.append(f"| {family} | {label} | " + " | ".join(f"{v:.0%}" for v in at) + " |")
    return lines


def _latest(out_root: str, name: str) -> list[tuple[str, dict]]:
    found = []
    for scale in SCALES:
        path = os.path.join(out_root, name, scale, f"{name}.json")
        if os.path.isfile(path):
            found.append((scale, read_results(path)))
    return found


def write_report(
    out_root: str, path: Optional[str] = None, include_smoke: bool = False, plan=None, cpu_hours=None
) -> int:
    """Write the reproduction report from every item's JSON under ``out_root``; returns 0.

    Nothing is written, and a ConfigError says why in one line, when ``out_root`` holds no item's
    results, a results file is damaged, or ``path`` is None outside a project checkout.

    Args:
        out_root: the ``--out`` of the items (results/paper).
        path: the report's path (``--report``; default: the checkout's docs/REPRODUCTION.md,
            ``default_report_path``).
        include_smoke: also report smoke-scale results (they check the machinery, not the paper).
        plan: ``plan(item, scale, need)`` -> the cells a priority entry declares (see
            ``priority_state``).
        cpu_hours: ``cpu_hours(item, scale, need)`` -> the entry's estimated CPU-hours (``paper
            list``'s), shown beside what has not finished.
    """
    if not results_files(out_root):
        raise ConfigError(
            f"--out {out_root} holds no results of paper items (expected "
            f"{os.path.join(out_root, '<item>', '<scale>', '<item>.json')}); nothing written"
        )
    path = path or default_report_path()
    lines = [
        "# Reproduction report",
        "",
        "Generated by `python -m spinup_poison.run paper report` from `results/paper/<item>/<scale>/`. "
        "Each claim of the paper is checked by a stated rule (`spinup_poison/cli/paper_report.py`): "
        "reproduced when our 95% bootstrap intervals over seeds separate the way the paper says, or a "
        "printed number lies within its std (10% where none is printed); partly when only the means "
        "agree; not otherwise. V is the best epoch's mean test return (10 clean episodes, "
        "docs/paper_notes.md).",
        "",
    ]
    counts = defaultdict(int)
    for name, item in ITEMS.items():
        lines += [f"## {name}: {item.paper}", "", f"Paper: {item.claim}", ""]
        results = [(s, r) for s, r in _latest(out_root, name) if include_smoke or s != "smoke"]
        if not results:
            lines += ["Not run yet at small or paper scale (see the list at the end).", ""]
            continue
        for scale, rec in results:
            rows = VERDICTS[name](rec)
            for *_, v in rows:
                counts[v] += 1
            lines += [
                f"### {scale} scale ({rec['seeds']} seeds per cell planned)",
                "",
                f"Table: `results/paper/{name}/{scale}/table.md`; "
                f"figure: `results/paper/{name}/{scale}/{name}.png`.",
                "",
                "| claim | paper | ours | verdict |",
                "|---|---|---|---|",
            ]
            lines += [f"| {c} | {p} | {o} | {v} |" for c, p, o, v in rows]
            if rec.get("budget_use"):
                lines += [
                    "",
                    *budget_lines(rec["budget_use"], f"results/paper/{name}/{scale}/budget_use.png"),
                ]
            lines.append("")
    va2cp = os.path.join(out_root, "va2cp")
    lines += ["## va2cp: Table 'comparison to VA2C-P' (appendix)", ""]
    tables = sorted(
        os.path.join(va2cp, s, "table.md")
        for s in SCALES
        if os.path.isfile(os.path.join(va2cp, s, "table.md"))
    )
    shown = [t for t in tables if os.sep + "smoke" + os.sep not in t or include_smoke]
    root = project_root() or os.curdir  # the table's path as from the checkout
    for t in shown:  # the comparison's own table: ours beside the paper's five numbers and the timing
        scale = os.path.basename(os.path.dirname(t))
        verdicts = verdict_va2cp(read_results(os.path.join(os.path.dirname(t), "va2cp.json")))
        for *_, v in verdicts:
            counts[v] += 1
        body = open(t).read().split("\n", 1)[1].replace("\n## ", "\n#### ")  # under this section
        lines += [
            f"### {scale} scale",
            "",
            "| claim | paper | ours | verdict |",
            "|---|---|---|---|",
            *(f"| {c} | {p} | {o} | {v} |" for c, p, o, v in verdicts),
            "",
            f"From `{os.path.relpath(t, root)}` (`python -m spinup_poison.run paper va2cp`):",
            "",
            body.strip(),
            "",
        ]
    if not shown:
        lines.append("Not run yet.")
    lines += ["", DIFFERENCES, *choices_lines(), "## Priority list: what has run and what has not", ""]
    for what, name, scale, need, cmd in PRIORITY:
        state = priority_state(out_root, name, scale, need, plan)
        hours = cpu_hours(name, scale, need) if cpu_hours and state != "[x]" else None
        cost = f" (about {hours:.1f} CPU-hours in all by `paper list`)" if hours else ""
        lines += [f"- {state} {what}: `{cmd}`{cost}"]
    lines += ["", "Verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())), ""]
    atomic_write_text(path, "\n".join(lines))
    print(f"wrote {path} ({sum(counts.values())} claims checked)")
    return 0
