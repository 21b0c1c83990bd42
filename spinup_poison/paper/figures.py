"""An item's tables and figures: its markdown table of cells, its figure (bars, sweep curves, the
WantedShare curves or the defence grid, by ``Item.plot``), the reference learner's curves, the C
budget's use, and the report's table of claims. ``runner.write_outputs`` and the report draw with
these; an item's own extra tables (``Item.table_extra``) format their numbers with ``fmt2``."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from spinup_poison.paper.plan import ITEMS, Grid, Item, one_value, value_name
from spinup_poison.paper.rules import CAVEAT, _cells, _get, normalise, paper_clean, paper_number, seeds_of
from spinup_poison.utils import tables
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.plotting import plt, save_figure


# -- outputs ---------------------------------------------------------------------------------
def fmt(x, digits: int = 1) -> str:
    """A number for a table ('-' for a missing one)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}f}"


def fmt2(x, digits: int = 2) -> str:
    """A number of an item's own tables ('-' for a missing one)."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def interval_text(ci, per_seed, digits: int = 1) -> str:
    """A 95% interval for a table: "[lo, hi]", or in words where there is none ("one seed: no
    interval"; "-" where no seed finished), never a zero-width "[x, x]" for one seed.

    Args:
        ci: the interval (``seed_stats``' ``ci95``; None where a row has none).
        per_seed: the row's values, one per seed (the non-finite ones are not counted).
        digits: decimals of the bounds.
    """
    finite = sum(1 for v in per_seed if v is not None and math.isfinite(v))
    if finite == 0:
        return "-"
    if finite == 1:  # a record made before one seed had no interval may still show [x, x]
        return "one seed: no interval"
    lo, hi = ci or (math.nan, math.nan)
    return f"[{fmt2(lo, digits)}, {fmt2(hi, digits)}]"


def shown(item: Item, row: dict, stat: str):
    """A row's mean, std, ci95 or per_seed of the item's metric (V, or the item's own).

    Args:
        item: the item.
        row: one of its cells.
        stat: the statistic's name.
    """
    return row[f"V_{stat}"] if item.metric == "V" else row[f"metric_{stat}"]


def markdown_table(item: Item, rows: list[dict]) -> str:
    """The item's table: one line per cell, ours beside the paper's where it prints a number (and,
    for an item whose metric is not V, V beside it).

    Args:
        item: the item.
        rows: its cells (``runner.cell_stats``).
    """
    sweep = [item.sweep] if item.sweep else []  # no empty column for an item without a sweep
    metric = "V" if item.metric == "V" else item.metric
    extra = [] if item.metric == "V" else ["V mean"]
    impl = ["impl"] if any(r.get("impl", "ours") != "ours" for r in rows) else []  # a reference learner ran
    head = ["env", "learner", *impl, "attack", *sweep, f"{metric} mean ± sample std", "95% CI", *extra]
    head += ["seeds", "paper", "corrupted"]
    body = []
    for r in sorted(rows, key=row_order(item)):
        paper = (
            "-" if r["paper_mean"] is None else fmt(float(r["paper_mean"]), 0 if item.metric == "V" else 2)
        )
        if r["paper_std"] is not None:
            paper += f" ± {r['paper_std']:g}"
        body.append(
            [
                r["env"],
                r["algo"],
                *([r.get("impl", "ours")] if impl else []),
                r["label"],
                *(["" if r["x"] is None else value_name(r["x"])] if sweep else []),
                f"{fmt(shown(item, r, 'mean'))} ± {fmt(shown(item, r, 'std'))}",
                interval_text(shown(item, r, "ci95"), shown(item, r, "per_seed")),
                *([fmt(r["V_mean"])] if extra else []),
                f"{r['seeds']}/{r['planned']}",
                paper,
                fmt(r["corrupted_mean"], 0),
            ]
        )
    return "\n".join(tables.markdown_table(head, body))


def row_order(item: Item):
    """The key that sorts an item's rows as its tables show them: ours before a reference learner's,
    then by env, learner, label (in ``item.labels``' order) and sweep value.

    Args:
        item: the item.
    """

    def key(r: dict):
        x = r["x"]
        return (
            r.get("impl", "ours") != "ours",
            r["env"],
            r["algo"],
            item.labels.index(r["label"]),
            x is not None,
            x if isinstance(x, (int, float)) else 0,
            str(x),
        )

    return key


def draw(item: Item, rows: list[dict], curves: dict, path: str) -> None:
    """The item's figure as PNG and PDF: bars per env-learner (attacks side by side, grouped by the
    sweep value), curves for sweeps, the WantedShare curves for 'lemma', and for 'grid' (the defence
    study) attacks on the x axis with one bar per defence."""
    cells = sorted({(r["env"], r["algo"]) for r in rows} | {k[:2] for k in curves})
    n = max(1, len(cells))
    cols = min(4, n)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.2 * nrows), squeeze=False)
    for ax, (env, algo) in zip(axes.flat, cells):
        mine = [r for r in rows if (r["env"], r["algo"]) == (env, algo)]
        if item.plot == "share":
            for (e, a, label), (x, y) in sorted(curves.items()):
                if (e, a) == (env, algo):
                    ax.plot(x, y, label=label)
            ax.set_xlabel("fraction of training")
            ax.set_ylabel("WantedShare")
        elif item.plot == "sweep" or (item.plot == "table" and item.sweep):
            for label in [lb for lb in item.labels if any(r["label"] == lb for r in mine)]:
                pts = sorted(
                    (r["x"], shown(item, r, "mean"), shown(item, r, "std"))
                    for r in mine
                    if r["label"] == label and r["x"] is not None
                )
                if pts:
                    x, y, s = map(np.asarray, zip(*pts))
                    ax.errorbar(x, y, yerr=np.nan_to_num(s), marker="o", capsize=3, label=label)
                flat = [r for r in mine if r["label"] == label and r["x"] is None]
                for r in flat:
                    ax.axhline(shown(item, r, "mean"), ls="--", color="grey", label=label)
            ax.set_xlabel(item.sweep)
            ax.set_ylabel(item.metric)
        elif item.plot == "grid":  # labels "attack/defence": attacks on the x axis, a bar per defence
            attacks = list(dict.fromkeys(r["label"].split("/")[0] for r in sorted(mine, key=row_order(item))))
            defences = list(
                dict.fromkeys(r["label"].split("/")[1] for r in sorted(mine, key=row_order(item)))
            )
            width = 0.8 / max(1, len(defences))
            for j, defence in enumerate(defences):
                for i, attack in enumerate(attacks):
                    match = [r for r in mine if r["label"] == f"{attack}/{defence}" and r["seeds"]]
                    if match:
                        r = match[0]
                        ax.bar(
                            i + j * width,
                            shown(item, r, "mean"),
                            width,
                            yerr=np.nan_to_num(shown(item, r, "std")),
                            capsize=2,
                            color=f"C{j}",
                            label=defence if defence not in ax.get_legend_handles_labels()[1] else None,
                        )
            ax.set_xticks([i + 0.4 - width / 2 for i in range(len(attacks))])
            ax.set_xticklabels(attacks, fontsize=6, rotation=30)
            ax.set_ylabel(item.metric)
        else:
            groups = sorted(
                {r["x"] for r in mine if r["x"] is not None}, key=lambda x: (str(type(x)), x)
            ) or [None]
            labels = [lb for lb in item.labels if any(r["label"] == lb for r in mine) and lb != "none"]
            width = 0.8 / max(1, len(labels))
            for j, label in enumerate(labels):
                for i, x in enumerate(groups):
                    match = [r for r in mine if r["label"] == label and (r["x"] == x or r["x"] is None)]
                    if match:
                        r = match[0]
                        ax.bar(
                            i + j * width,
                            shown(item, r, "mean"),
                            width,
                            yerr=np.nan_to_num(shown(item, r, "std")),
                            capsize=2,
                            color=f"C{j}",
                            label=label if i == 0 else None,
                        )
            for r in mine:
                if r["label"] == "none":
                    ax.axhline(shown(item, r, "mean"), ls="--", color="black", label="none")
            ax.set_xticks([i + 0.4 - width / 2 for i in range(len(groups))])
            ax.set_xticklabels(
                ["" if x is None else f"{item.sweep}={value_name(x)}" for x in groups], fontsize=7
            )
            ax.set_ylabel(item.metric)
        ax.set_title(f"{env} {algo}", fontsize=9)
        if ax.get_legend_handles_labels()[0]:  # nothing finished yet: an empty panel, no legend
            ax.legend(fontsize=6)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(item.paper, fontsize=10)
    fig.tight_layout()
    for ext in ("png", "pdf"):
        save_figure(fig, f"{path}.{ext}")
    plt.close(fig)


def draw_reference(done: list[tuple[Grid, list, list]], path: str) -> bool:
    """Where a reference learner (``--impl sb3``) ran an attacked cell: one panel per cell, every
    seed's per-epoch test return, ours beside sb3's, and each implementation's clean mean dashed
    (the decisive cell's figure: which seeds recover, and when). PNG and PDF; False if none ran.

    Args:
        done: (grid, runs, summaries) of the item.
        path: the figure's path without its extension.
    """
    curves: dict[tuple, dict] = defaultdict(lambda: defaultdict(list))
    for g, runs, sums in done:
        for run, s in zip(runs, sums):
            if s is None or g.role == "expert":
                continue
            prog = read_progress(run.output_dir)
            if "AverageTestEpRet" not in prog:
                continue
            impl = one_value(run.options.get("impl", "ours"))
            key = (g.env, g.algo, g.label, one_value(run.options.get("C")))
            curves[key][impl].append((prog["TotalEnvInteracts"], prog["AverageTestEpRet"]))
    cells = [k for k, by in curves.items() if k[2] != "none" and len(by) > 1]
    if not cells:
        return False
    fig, axes = plt.subplots(1, len(cells), figsize=(5.5 * len(cells), 3.6), squeeze=False)
    for ax, (env, algo, label, c) in zip(axes.flat, sorted(cells, key=str)):
        for j, (impl, series) in enumerate(sorted(curves[(env, algo, label, c)].items())):
            for i, (x, y) in enumerate(series):
                ax.plot(
                    x,
                    y,
                    color=f"C{j}",
                    lw=0.9,
                    alpha=0.8,
                    label=f"{impl} ({len(series)} seed{'s' * (len(series) > 1)})" if i == 0 else None,
                )
            clean = [  # (steps, returns) of each clean seed of this implementation
                xy
                for (e, a, lab, _), by in curves.items()
                if (e, a, lab) == (env, algo, "none")
                for xy in by.get(impl, [])
            ]
            if clean:
                n = min(len(y) for _, y in clean)
                mean = np.mean([y[:n] for _, y in clean], axis=0)
                ax.plot(clean[0][0][:n], mean, color=f"C{j}", ls="--", lw=1.2, label=f"{impl} clean")
        ax.set_title(f"{env} {algo}: {label}" + (f", C={c:g}" if c is not None else ""), fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("test return")
        ax.legend(fontsize=7)
    fig.tight_layout()
    for ext in ("png", "pdf"):
        save_figure(fig, f"{path}.{ext}")
    plt.close(fig)
    return True


def claim_table(rows) -> list[str]:
    """The claims' table, and below it the caveats' (rows whose verdict is ``CAVEAT``).

    Args:
        rows: a verdict function's rows.
    """
    claims = [r for r in rows if r[3] != CAVEAT]
    cavs = [r for r in rows if r[3] == CAVEAT]
    if claims:
        lines = tables.markdown_table(["claim", "paper", "ours", "verdict"], claims)
    else:  # every claim waits for cells that have not run: the item lists them
        lines = ["No claim of this item has run at this scale yet."]
    if cavs:
        lines += ["", "Caveats (no claims; where the setting changes what a claim tests):", ""]
        lines += tables.markdown_table(["caveat", "what it implies", "source"], [r[:3] for r in cavs])
    return lines


def draw_budget(budget: dict, path: str) -> None:
    """The C budget's use (``runner.budget_curves``): per learner family, the share of the cap spent
    over training, a curve per attack; PNG.

    Args:
        budget: (family, label) -> (fraction of training, mean share of the C budget spent so far).
        path: the figure's file.
    """
    fig, axes = plt.subplots(1, len({k[0] for k in budget}), figsize=(5, 3.2), squeeze=False)
    for ax, family in zip(axes.flat, sorted({k[0] for k in budget})):
        for (f, label), (x, y) in sorted(budget.items()):
            if f == family:
                ax.plot(x, y, label=label)
        ax.set_title(f"{family}: C budget spent", fontsize=9)
        ax.set_xlabel("fraction of training")
        ax.legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


# -- the report's summary figure --------------------------------------------------------------------
def main_figure_points(data: dict) -> list[dict]:
    """The main figure's attacked cells at paper scale (the first item with ``Item.summary_figure``),
    normalised (``rules.normalise``) by our clean cell of the same env-learner: per cell its label,
    our mean and per-seed values, and the paper's printed number normalised by its printed clean V
    (None where it prints none). Env-learners whose clean cell has no seed are left out.

    Args:
        data: the report's results (``report.load_results``).
    """
    main = next((i.name for i in ITEMS.entries() if i.summary_figure), None)
    rows = data.get((main, "paper"), {}).get("rows", [])
    points = []
    for (env, algo), cell in _cells([r for r in rows if r.get("impl", "ours") == "ours"]).items():
        clean = seeds_of(_get(cell, "none"))
        if not clean:
            continue
        printed_clean = paper_clean(env, algo)
        for r in sorted(cell, key=lambda r: (-1 if r["x"] is None else r["x"], r["label"])):
            values = seeds_of(r)
            if r["label"] == "none" or not values:
                continue
            printed = paper_number(main, env, algo, r["label"], r["x"])
            theirs = None
            if printed is not None and printed_clean is not None:
                theirs = float(normalise(printed, env, printed_clean))
            per_seed = [float(v) for v in normalise(values, env, float(np.mean(clean)))]
            points.append(
                {
                    "panel": f"{env} {algo}",
                    "cell": f"{r['label']} C={r['x']:g}",
                    "ours": float(np.mean(per_seed)),
                    "seeds": per_seed,
                    "paper": theirs,
                }
            )
    return points


def draw_normalised(points: list[dict], path: str) -> bool:
    """The report's summary figure: per env-learner a panel of its attacked cells, our normalised V
    (a bar at the mean, a dot per seed) beside the paper's printed one (a cross); PNG. Returns
    whether it drew anything (nothing without points).

    Args:
        points: ``main_figure_points``.
        path: the figure's file.
    """
    panels = sorted({p["panel"] for p in points})
    if not panels:
        return False
    cols = min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.2 * rows), squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        mine = [p for p in points if p["panel"] == panel]
        xs = np.arange(len(mine))
        ax.bar(xs, [p["ours"] for p in mine], color="tab:blue", alpha=0.6, label="ours (mean)")
        for x, p in zip(xs, mine):
            ax.scatter([x] * len(p["seeds"]), p["seeds"], s=6, color="tab:blue")
        printed = [(x, p["paper"]) for x, p in zip(xs, mine) if p["paper"] is not None]
        if printed:
            ax.scatter(*zip(*printed), marker="x", s=40, color="tab:red", label="paper", zorder=3)
        ax.axhline(1.0, color="grey", lw=0.6, ls="--")
        ax.set_xticks(xs, [p["cell"] for p in mine], rotation=90, fontsize=6)
        ax.set_title(panel, fontsize=9)
        ax.set_ylabel("normalised V", fontsize=8)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return True
