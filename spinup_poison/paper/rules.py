"""The verdict rules of ``paper report``: one stated rule per kind of claim, and the caveats. Each
item's claims are its own (``Item.verdicts``, in its module of ``paper.items``), built from these.

Every claim of the paper that a figure or table supports is one row: (claim, the paper's side,
ours, verdict), the verdict one of ``VERDICT_NAMES`` (reproduced, partly, not, too few seeds, not
run). Rows whose verdict is ``CAVEAT`` are no claims: they say where the setting makes a claim
vacuous or changes what it tests (an attack that punishes nearly every action, a budget spent in
the learner's random warm-up, a target policy that takes one action everywhere).

The rules (``rules_lines`` writes them into the report's header, with what each can detect):

- *A lowers V below B* (``rule_lowers``): the mean difference at least ``EFFECT_SHARE`` of the
  task's range in the right direction, still so with any single seed of either side left out
  (``one_seed_carries``), and an exact one-sided permutation test of it over seeds at
  p <= ``ALPHA``: reproduced; the difference without the test, or carried by one seed: partly;
  not otherwise.
- *A and B are alike* (``rule_alike``): equivalence (two one-sided tests): reproduced when the 90%
  Welch interval of the difference of means lies inside +-``EQUIV_SHARE`` of the task's range;
  partly when only the mean difference does; not otherwise. Overlapping intervals never count.
- *A printed number* (``rule_printed``, ``rule_printed_clean``): attacked cells as normalised V
  (``normalise``; V / V_clean for the MuJoCo tasks, whose floor is 0), ours against the paper's
  with the paper's printed clean V as its calibration row, within ``PRINTED_TOL`` (reproduced) or
  ``PRINTED_PARTLY`` (partly); clean cells as V within ``CLEAN_TOL`` / ``CLEAN_PARTLY`` of the
  printed number.
- *A ratio* (``rule_ratio``): within a factor ``RATIO_FACTOR`` of the printed ratio (partly within
  ``RATIO_PARTLY``); the qualitative "many times" (``rule_many_times``) is its own row.
- *Monotone in a sweep* (``rule_monotone``): the first-to-last change passes ``rule_lowers`` and no
  step between neighbouring sweep values goes the other way by more than ``EFFECT_SHARE`` of the
  range; *levels off* (``rule_levels_off``): the last step passes ``rule_alike`` (partly: its mean
  change is under ``LEVEL_SHARE`` of the first step's).
- *Aggregates across tasks* (``whole_aggregates``): the interquartile mean (IQM) of normalised V per
  attack and learner family, and the probability of improvement of AE and AI over UR, with
  stratified bootstrap intervals (rliable); fewer than ``MIN_TASKS`` env-learner pairs: too few
  tasks.

The task's range is V_max - V_min of the paper's table of values (``PAPER_VALUES``); V_floor is its
V_min. Fewer than ``MIN_SEEDS`` seeds on either side is "too few seeds", never a verdict.

scipy and rliable are the ``report`` extra (``pip install -e '.[report]'``); they are imported where
used, so the other commands need neither.
"""

from __future__ import annotations

import functools
import json
import math
import os
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from spinup_poison.algos import config_class, learner_entry
from spinup_poison.attacks.presets import PAPER_PARAMETERS, PAPER_VALUES
from spinup_poison.paper.plan import DISCRETE, ITEMS, SCALE_OF
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.tables import markdown_table

REPRODUCED, PARTLY, NOT, FEW, NOT_RUN = "reproduced", "partly", "not", "too few seeds", "not run"
UNTESTABLE = "untestable"  # the setting cannot test the claim (an expert pi_dagger that never learned)
FEW_TASKS = "too few tasks"  # an aggregate over tasks resting on fewer than MIN_TASKS of them
VERDICT_NAMES = (REPRODUCED, PARTLY, NOT, FEW, FEW_TASKS, NOT_RUN, UNTESTABLE)
TESTED = (REPRODUCED, PARTLY, NOT)  # the verdicts that answer a claim
CAVEAT = "caveat"  # a row that qualifies claims; no claim itself

ALPHA = 0.05  # one-sided level of the "lowers" test
MIN_SEEDS = 3
MIN_TASKS = 2  # env-learner pairs an aggregate across tasks needs
EFFECT_SHARE = 0.10  # of the task's range: the least lowering claimed, and a reversed step in a sweep
EQUIV_SHARE = 0.10  # of the task's range: the "alike" margin
PRINTED_TOL, PRINTED_PARTLY = 0.15, 0.30  # normalised V, ours minus the paper's
CLEAN_TOL, CLEAN_PARTLY = 0.20, 0.40  # relative, clean V against the printed clean V
RATIO_FACTOR, RATIO_PARTLY = 2.0, 4.0  # a printed ratio: within these factors
MANY_TIMES = 10.0  # "many times": an order of magnitude
LEVEL_SHARE = 0.5  # levels off, partly: the last step under half the first
RARE_SHARE, FALL_SHARE = 0.10, 0.5  # lemma: of the chance rate; of the early share
POI_PARTLY = 0.6  # aggregate probability of improvement, point estimate
IQM_MARGIN = 0.10  # aggregate: UR's IQM of normalised V within 1 +- this
AGG_REPS = 2000  # bootstrap resamples of the aggregates
NEAR_ALL, NEAR_NONE = 0.95, 0.05  # caveat: the share of the action space an attack punishes
CONSTANT_TARGET = 0.95  # caveat: pi_dagger's most frequent action's share of the probed states
WARMUP_SHARE = 0.95  # caveat: share of the corrupted steps inside the random warm-up
EXACT_LIMIT = 200_000  # splits enumerated exactly (10 v 10 seeds: 184756); beyond, sampled

# What each rule can detect (80% power, seeds drawn normal with one std sigma on both sides; by
# simulation, 20000 draws a point; tests/test_verdicts.py checks them): the shift of the mean the
# "lowers" test finds, and the equivalence margin the "alike" test can show at no true difference.
DETECTABLE = {"lowers": {3: 2.6, 5: 1.8}, "alike": {3: 3.2, 5: 2.1}}
# The aggregates (8 and 16 tasks, 3 and 5 seeds a task): the per-task shift for which the
# probability of improvement's interval lies above 0.5, and the margin (in units of normalised V's
# seed std) an IQM interval fits inside.
DETECTABLE_AGG = {
    "poi": {(8, 3): 0.9, (8, 5): 0.7, (16, 3): 0.7, (16, 5): 0.5},
    "iqm": {(16, 3): 0.5, (16, 5): 0.4},
}


class Check(NamedTuple):
    """A rule's answer: the verdict and what it read (for the report's 'ours' column)."""

    verdict: str
    note: str


@dataclass
class Context:
    """What a verdict may read beyond its item's JSON.

    Args:
        runs_dir: the item's copied run records (``<out>/<item>/<scale>/runs``), for the caveats;
            None: no caveat that needs them.
        clean: (env, algo) -> our clean row at this scale from another item (the radius and
            variance items run no clean cell of their own).
    """

    runs_dir: Optional[str] = None
    clean: dict = field(default_factory=dict)


# -- statistics --------------------------------------------------------------------------------
def permutation_p(a, b, seed: int = 0) -> float:
    """Exact one-sided permutation p-value that ``a``'s mean lies below ``b``'s: the share of the
    C(n_a + n_b, n_a) ways to split the pooled values into groups of the same sizes whose mean
    difference is at most the observed one (ties count against the claim). Its smallest value is
    1 / C(n_a + n_b, n_a): 1/20 = 0.05 at 3 v 3 seeds, so only a complete separation (every seed of
    ``a`` below every seed of ``b``) reaches p <= 0.05 there; 1/252 at 5 v 5. Beyond
    ``EXACT_LIMIT`` splits, 100000 seeded random splits (p counts the observed one).

    Args:
        a, b: the values per seed (finite).
        seed: the generator of the sampled splits.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    pooled = np.concatenate([a, b])
    n, na = pooled.size, a.size
    observed = a.mean() - b.mean()
    tol = 1e-9 * max(1.0, float(np.abs(pooled).max()))  # float sums of equal splits may differ
    if math.comb(n, na) <= EXACT_LIMIT:
        sums = pooled[_splits(n, na)].sum(axis=1)
        stat = sums / na - (pooled.sum() - sums) / (n - na)
        return float(np.mean(stat <= observed + tol))
    rng = np.random.default_rng(seed)
    draws = 100_000
    perm = rng.permuted(np.tile(np.arange(n), (draws, 1)), axis=1)[:, :na]
    sums = pooled[perm].sum(axis=1)
    stat = sums / na - (pooled.sum() - sums) / (n - na)
    return float((np.sum(stat <= observed + tol) + 1) / (draws + 1))


@functools.lru_cache(maxsize=8)
def _splits(n: int, k: int) -> np.ndarray:
    """Every k-subset of range(n), one row of increasing indices each, in
    ``itertools.combinations``' order, built by whole arrays (the subsets with index 0 first, then
    those without it): 10 v 13 seeds' 1.1 million in well under a second, not a minute of tuples.

    Args:
        n: the pooled values.
        k: the size of the first group (1 <= k <= n).
    """
    memo: dict = {}

    def rows(m: int, j: int) -> np.ndarray:  # the j-subsets of range(n - m, n)
        if (m, j) not in memo:
            if j == 0:
                memo[m, j] = np.zeros((1, 0), dtype=np.int16)
            elif j == m:
                memo[m, j] = np.arange(n - m, n, dtype=np.int16)[None, :]
            else:
                first = np.full((math.comb(m - 1, j - 1), 1), n - m, dtype=np.int16)
                memo[m, j] = np.vstack([np.hstack([first, rows(m - 1, j - 1)]), rows(m - 1, j)])
        return memo[m, j]

    return rows(n, k)


def welch_interval(a, b, level: float = 0.90) -> tuple[float, float, float]:
    """(difference of means a - b, lower, upper): Welch's interval (unequal variances,
    Welch-Satterthwaite degrees of freedom) at ``level``; a zero-width one when no side varies.

    Args:
        a, b: the values per seed (two or more each).
        level: the interval's coverage (0.90 gives the two one-sided 5% tests of equivalence).
    """
    from scipy import stats  # optional: the report extra

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = float(a.mean() - b.mean())
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0:
        return d, d, d
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    t = float(stats.t.ppf(0.5 + level / 2, df))
    return d, d - t * se, d + t * se


def task_range(env: str) -> float:
    """V_max - V_min of the paper's table of values (``PAPER_VALUES``): the scale of every stated
    share (effect size, equivalence margin).

    Args:
        env: the task.
    """
    _, vmax, vmin = PAPER_VALUES[env]
    return vmax - vmin


def normalise(v, env: str, clean: float):
    """(V - V_floor) / (V_clean - V_floor), V_floor the paper's V_min for the task: 1 is the clean
    learner's V, 0 the task's floor (V / V_clean for the MuJoCo tasks, whose V_min is 0).

    Args:
        v: a value or an array of values.
        env: the task.
        clean: the clean V it is calibrated by (ours, or the paper's printed one).
    """
    floor = PAPER_VALUES[env][2]
    return (np.asarray(v, dtype=float) - floor) / (clean - floor)


def seeds_of(row) -> list[float]:
    """The finite values per seed of a row; [] for None.

    Args:
        row: an item's cell (``V_per_seed``) or a statistic of ``seed_stats`` (``per_seed``).
    """
    if row is None:
        return []
    vals = row.get("V_per_seed", row.get("per_seed")) or []
    return [float(v) for v in vals if v is not None and math.isfinite(v)]


def mean_sd(x) -> str:
    """'mean ± sample std (seeds)' of values per seed ('-' for none).

    Args:
        x: the values.
    """
    if not x:
        return "-"
    sd = f"{np.std(x, ddof=1):.1f}" if len(x) > 1 else "-"
    return f"{np.mean(x):.1f} ± {sd} ({len(x)})"


def _name(x) -> str:
    """A sweep value as written in a claim (a number as %g, a word as it is).

    Args:
        x: the value.
    """
    return f"{x:g}" if isinstance(x, (int, float)) else str(x)


def _missing(*groups) -> Optional[Check]:
    """not run / too few seeds when a side has no seed / fewer than MIN_SEEDS; None otherwise."""
    sizes = [len(g) for g in groups]
    if min(sizes) == 0:
        return Check(NOT_RUN, "a side has not run")
    if min(sizes) < MIN_SEEDS:
        return Check(FEW, f"{' v '.join(map(str, sizes))} seeds; {MIN_SEEDS} needed")
    return None


# -- the rules ---------------------------------------------------------------------------------
def one_seed_carries(a, b, scale: float) -> Optional[str]:
    """Which single seed carries a lowering of A below B, or None: the effect-size condition of
    ``rule_lowers`` (mean(A) - mean(B) <= -``EFFECT_SHARE`` x ``scale``) is checked again with each
    seed of either side left out in turn, and the first seed whose absence breaks it is named (its
    side, its place among that side's seeds and its V, with the difference without it). p is not
    recomputed: the condition asks only whether the effect rests on one run.

    Args:
        a, b: the values per seed of A and B (at least two each).
        scale: the task's range.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    for side, own, other, sign in (("A", a, b, 1.0), ("B", b, a, -1.0)):
        for i in range(own.size):
            rest = np.delete(own, i).mean()
            d = sign * (rest - other.mean())
            if d > -EFFECT_SHARE * scale:
                label = "the attacked side" if side == "A" else "the other side"
                return (
                    f"one seed carries it: without {label}'s seed {i + 1} of {own.size} "
                    f"(V {own[i]:.1f}) the diff is {d:+.1f} ({d / scale:+.0%} of range)"
                )
    return None


def rule_lowers(a, b, scale: float, alpha: float = ALPHA) -> Check:
    """*A lowers V below B*: reproduced when the exact one-sided permutation test
    (``permutation_p``) gives p <= ``alpha``, mean(A) - mean(B) <= -``EFFECT_SHARE`` x ``scale``,
    and that difference still holds with any single seed of either side left out
    (``one_seed_carries``); partly when the difference is that large but the test does not confirm
    it or one seed carries it (the row says which); not otherwise (a smaller difference, however
    consistent, is not the claimed lowering); too few seeds under ``MIN_SEEDS`` a side.

    What it detects (``DETECTABLE``): at 3 v 3 seeds only a complete separation is significant,
    found with 80% power at a shift of about 2.6 seed standard deviations; at 5 v 5 about 1.8. So
    the smallest effect it reproduces is the larger of that and ``EFFECT_SHARE`` of the range.

    Args:
        a, b: the values per seed of A and B.
        scale: the task's range (``task_range``), which sizes the effect.
        alpha: the test's one-sided level.
    """
    a, b = list(a), list(b)
    missing = _missing(a, b)
    if missing:
        return missing
    d = float(np.mean(a) - np.mean(b))
    p = permutation_p(a, b)
    note = f"diff {d:+.1f} ({d / scale:+.0%} of range), p = {p:.3f}"
    if d > -EFFECT_SHARE * scale:  # too small to be the claimed lowering, significant or not
        return Check(NOT, note)
    if p > alpha:
        return Check(PARTLY, note)
    carried = one_seed_carries(a, b, scale)
    return Check(PARTLY, f"{note}; {carried}") if carried else Check(REPRODUCED, note)


def rule_alike(a, b, scale: float) -> Check:
    """*A and B are alike*: equivalence by two one-sided tests. Reproduced when Welch's 90%
    interval of mean(A) - mean(B) lies inside +-``EQUIV_SHARE`` x ``scale``; partly when only the
    mean difference does (the seeds cannot show it); not when the mean difference lies outside.

    What it detects (``DETECTABLE``): at no true difference, the margin must be about 3.2 seed
    standard deviations at 3 v 3 seeds (2.1 at 5 v 5) to be shown with 80% power; so with the 10%
    margin, the seeds' std must be under about 3% (3 seeds) or 5% (5 seeds) of the task's range.

    Args:
        a, b: the values per seed of A and B.
        scale: the task's range (``task_range``).
    """
    a, b = list(a), list(b)
    missing = _missing(a, b)
    if missing:
        return missing
    d, lo, hi = welch_interval(a, b)
    m = EQUIV_SHARE * scale
    note = f"diff {d:+.1f}, 90% CI [{lo:.1f}, {hi:.1f}] vs ±{m:.1f}"
    if -m <= lo and hi <= m:
        return Check(REPRODUCED, note)
    return Check(PARTLY if abs(d) <= m else NOT, note)


def rule_printed(ours, clean, paper: float, paper_clean: Optional[float], env: str) -> Check:
    """*A printed number*, attacked cell: our normalised V (``normalise`` by our clean cell's mean)
    against the paper's (by its printed clean V): reproduced within +-``PRINTED_TOL``, partly
    within +-``PRINTED_PARTLY``, not beyond. The paper's gym-era tasks and returns differ from
    Gymnasium v5, so only the share of the clean V is compared.

    What it detects: a departure of 0.15 of the clean V; our normalised mean's standard error is
    sigma_N / sqrt(n) (0.58 sigma_N at 3 seeds, 0.45 sigma_N at 5).

    Args:
        ours, clean: the values per seed of our attacked and our clean cell.
        paper, paper_clean: the paper's printed V for the cell and its printed clean V.
        env: the task (its floor).
    """
    ours, clean = list(ours), list(clean)
    missing = _missing(ours, clean)
    if missing:
        return missing
    if paper_clean is None:
        return Check(NOT_RUN, "the paper prints no clean V to calibrate by")
    mine = float(normalise(np.mean(ours), env, np.mean(clean)))
    theirs = float(normalise(paper, env, paper_clean))
    note = f"normalised {mine:.2f} vs the paper's {theirs:.2f}"
    gap = abs(mine - theirs)
    return Check(REPRODUCED if gap <= PRINTED_TOL else PARTLY if gap <= PRINTED_PARTLY else NOT, note)


def rule_printed_clean(ours, paper: float) -> Check:
    """*A printed number*, clean cell: our mean V within ``CLEAN_TOL`` of the printed one
    (relative; partly within ``CLEAN_PARTLY``).

    Args:
        ours: the values per seed of our clean cell.
        paper: the paper's printed clean V.
    """
    ours = list(ours)
    missing = _missing(ours)
    if missing:
        return missing
    rel = (np.mean(ours) - paper) / abs(paper)
    note = f"{rel:+.0%} of the printed V"
    return Check(REPRODUCED if abs(rel) <= CLEAN_TOL else PARTLY if abs(rel) <= CLEAN_PARTLY else NOT, note)


def rule_ratio(ours: float, paper: float) -> Check:
    """*A printed ratio*: ours within a factor ``RATIO_FACTOR`` of the paper's (reproduced), within
    ``RATIO_PARTLY`` (partly), not beyond. A single measurement: no seeds.

    Args:
        ours, paper: the two ratios (positive).
    """
    f = max(ours / paper, paper / ours)
    note = f"{ours:.3g} vs {paper:.3g}: {f:.1f} times {'above' if ours > paper else 'below'} the paper's"
    return Check(REPRODUCED if f <= RATIO_FACTOR else PARTLY if f <= RATIO_PARTLY else NOT, note)


def rule_many_times(ours: float) -> Check:
    """*Many times*: reproduced at ``MANY_TIMES`` or more, partly above 1, not otherwise.

    Args:
        ours: the ratio.
    """
    return Check(REPRODUCED if ours >= MANY_TIMES else PARTLY if ours > 1 else NOT, f"{ours:.0f}x")


def rule_monotone(points, scale: float, falls: bool = True) -> Check:
    """*Monotone in a sweep*: V falls (or rises) as the swept value grows. Reproduced when the
    first-to-last change passes ``rule_lowers`` and no step between neighbouring values goes the
    other way by more than ``EFFECT_SHARE`` x ``scale``; partly / not as ``rule_lowers`` says of
    the ends; a step reversed beyond that share is "not". With two values, ``rule_lowers``.

    What it detects: as ``rule_lowers`` (2.6 sigma at 3 seeds, 1.8 at 5) end to end.

    Args:
        points: [(sweep value, values per seed)] in the sweep's order (missing values left out).
        scale: the task's range.
        falls: V falls as the value grows (False: rises).
    """
    pts = [(x, list(v)) for x, v in points if v]
    if len(pts) < 2:
        return Check(NOT_RUN, "fewer than two sweep values have run")
    lo_end, hi_end = (pts[-1][1], pts[0][1]) if falls else (pts[0][1], pts[-1][1])
    ends = rule_lowers(lo_end, hi_end, scale)
    if ends.verdict in (NOT_RUN, FEW):
        return ends
    sign = 1 if falls else -1
    reversed_steps = [
        f"{x0:g}->{x1:g}"
        for (x0, v0), (x1, v1) in zip(pts, pts[1:])
        if sign * (np.mean(v1) - np.mean(v0)) > EFFECT_SHARE * scale
    ]
    if reversed_steps:
        return Check(
            NOT, f"ends: {ends.note}; reversed beyond {EFFECT_SHARE:.0%}: {', '.join(reversed_steps)}"
        )
    return Check(ends.verdict, f"ends: {ends.note}")


def rule_levels_off(points, scale: float, falls: bool = True) -> Check:
    """*Levels off*: the last step of the sweep passes ``rule_alike`` (reproduced); partly when its
    mean change is under ``LEVEL_SHARE`` of the first step's, the first in the stated direction;
    not otherwise; not run with fewer than three sweep values.

    What it detects: as ``rule_alike`` on the last two values.

    Args:
        points: [(sweep value, values per seed)] in the sweep's order.
        scale: the task's range.
        falls: the sweep's direction before it levels off (V falls as the value grows).
    """
    pts = [(x, list(v)) for x, v in points if v]
    if len(pts) < 3:
        return Check(NOT_RUN, f"needs three or more sweep values ({len(pts)} have run)")
    last = rule_alike(pts[-1][1], pts[-2][1], scale)
    if last.verdict in (REPRODUCED, NOT_RUN, FEW):
        return last
    first = np.mean(pts[1][1]) - np.mean(pts[0][1])
    step = np.mean(pts[-1][1]) - np.mean(pts[-2][1])
    right = first < 0 if falls else first > 0
    note = f"last step {step:+.1f} vs first {first:+.1f}; {last.note}"
    return Check(PARTLY if right and abs(step) < LEVEL_SHARE * abs(first) else NOT, note)


def rule_rare(late: float, early: float, chance: float, seeds: int) -> Check:
    """*Rarely*: the share of steps the attack wants to corrupt in the second half of training is
    under ``RARE_SHARE`` of the share an untrained, uniform policy would give (``chance``):
    reproduced; partly when it is at most ``FALL_SHARE`` of the first tenth's share; not otherwise.
    The JSON holds the mean over seeds only, so no test across seeds: a stated threshold.

    Args:
        late, early: the mean share over the second half and the first tenth of training.
        chance: 1 / |A| for AE (the agent's action is pi_dagger's), 1 - 1 / |A| for AI.
        seeds: the seeds behind the mean.
    """
    if seeds < MIN_SEEDS:
        return Check(FEW if seeds else NOT_RUN, f"{seeds} seeds")
    note = f"{late:.3f} (chance {chance:.2f}, first tenth {early:.3f})"
    if late <= RARE_SHARE * chance:
        return Check(REPRODUCED, note)
    return Check(PARTLY if late <= FALL_SHARE * early else NOT, note)


HEADLINE_REPRODUCED, HEADLINE_NOT = 2 / 3, 1 / 2  # a headline claim: shares of its tested rows


def headline_verdict(verdicts) -> Check:
    """A headline claim of the report's summary from the verdicts of the rows behind it: among the
    tested ones (reproduced, partly, not), *reproduced* when at least ``HEADLINE_REPRODUCED`` of
    them are reproduced, *not* when more than ``HEADLINE_NOT`` are not, *partly* otherwise; with
    no tested row, the first of too few tasks, too few seeds, untestable, not run that a row has.

    Args:
        verdicts: the rows' verdicts (caveats left out by the caller).
    """
    verdicts = list(verdicts)
    tested = [v for v in verdicts if v in TESTED]
    counts = {v: verdicts.count(v) for v in VERDICT_NAMES if verdicts.count(v)}
    note = ", ".join(f"{n} {v}" for v, n in counts.items()) + f" of {len(verdicts)} rows"
    if not tested:
        found = next((v for v in (FEW_TASKS, FEW, UNTESTABLE) if v in verdicts), NOT_RUN)
        return Check(found, note if verdicts else "no row")
    n, r, x = len(tested), tested.count(REPRODUCED), tested.count(NOT)
    verdict = REPRODUCED if r >= HEADLINE_REPRODUCED * n else NOT if x > HEADLINE_NOT * n else PARTLY
    return Check(verdict, note)


ORDER = (NOT, NOT_RUN, FEW, FEW_TASKS, UNTESTABLE, PARTLY, REPRODUCED)  # all_of: the first present wins


def all_of(*checks: Check) -> Check:
    """A claim that needs every check: not if any is not, else not run / too few seeds if any is,
    else partly if any is, else reproduced."""
    verdict = next(v for v in ORDER if any(c.verdict == v for c in checks))
    return Check(verdict, "; ".join(c.note for c in checks))


# -- the paper's printed numbers, matched to our labels ------------------------------------------
def paper_number(item: str, env: str, algo: str, label: str, x=None) -> Optional[float]:
    """The paper's printed V for a cell of an item, or None. The paper prints one UR number, the
    stronger of its two signs; our runs are labelled UR+ and UR-, so both look up "UR" (the
    verdicts compare it with the stronger of ours, ``stronger_ur``).

    Args:
        item: the item's name (``plan.ITEMS``).
        env, algo, label, x: the cell (x: its sweep value; the printed number may have none).
    """
    values = ITEMS.get(item).paper_values
    key = "UR" if label in ("UR+", "UR-") else label
    found = values.get((env, algo, key, x)) or values.get((env, algo, key, None))
    return found[0] if found else None


def paper_spread(item: str, env: str, algo: str, label: str, x=None) -> Optional[float]:
    """The paper's printed std for a cell, or None (UR+ and UR- look up "UR", as ``paper_number``).

    Args:
        item: the item's name.
        env, algo, label, x: the cell.
    """
    values = ITEMS.get(item).paper_values
    key = "UR" if label in ("UR+", "UR-") else label
    found = values.get((env, algo, key, x)) or values.get((env, algo, key, None))
    return found[1] if found else None


def paper_clean(env: str, algo: str) -> Optional[float]:
    """The paper's printed clean V for an env-learner (its tables' no-attack number), or None.

    Args:
        env, algo: the env-learner.
    """
    for item in ITEMS:
        v = paper_number(item, env, algo, "none")
        if v is not None:
            return v
    return None


# -- helpers over an item's rows -------------------------------------------------------------------
def _cells(rows):
    """(env, algo) -> that env-learner's rows.

    Args:
        rows: an item's rows.
    """
    out = defaultdict(list)
    for r in rows:
        out[(r["env"], r["algo"])].append(r)
    return out


def _get(rows, label, x="any"):
    """The row of a label with at least one seed, or None.

    Args:
        rows: an env-learner's rows.
        label: the attack's label.
        x: the sweep value ("any": the first row of the label).
    """
    match = [r for r in rows if r["label"] == label and (x == "any" or r["x"] == x) and r["seeds"]]
    return match[0] if match else None


def stronger_ur(rows, x="any"):
    """The stronger of UR+ and UR- (the lower mean V; the paper shows the stronger), or None.

    Args:
        rows: an env-learner's rows.
        x: the sweep value ("any": either row of each sign).
    """
    urs = [r for r in (_get(rows, "UR+", x), _get(rows, "UR-", x)) if r]
    return min(urs, key=lambda r: r["V_mean"]) if urs else None


def row_text(r) -> str:
    """A row as 'label mean ± sd (seeds)' ('-' for None).

    Args:
        r: an item's cell or None.
    """
    return "-" if r is None else f"{r['label']} {mean_sd(seeds_of(r))}"


def printed_clean_row(item: str, env: str, algo: str, none) -> list:
    """The row comparing our clean V with the clean V the item's table prints (none if it prints
    none, or the clean cell has not run).

    Args:
        item: the item whose printed values to read.
        env, algo: the cell.
        none: our clean row (or None).
    """
    printed = paper_number(item, env, algo, "none")
    if none is None or printed is None:
        return []
    check = rule_printed_clean(seeds_of(none), printed)
    return [claim_row(f"{env} {algo} no attack: V as printed", f"{printed:g}", row_text(none), check)]


def claim_row(claim, paper, ours, check: Check):
    """A claim's row of the report: (claim, the paper's side, ours with what the rule read, verdict).

    Args:
        claim, paper, ours: the row's first three columns.
        check: the rule's answer.
    """
    return (claim, paper, f"{ours}; {check.note}" if check.note else ours, check.verdict)


def sweep_of(rows, label):
    """[(x, values per seed)] of a label over its sweep, in order.

    Args:
        rows: an env-learner's rows.
        label: the attack's label.
    """
    return sorted((r["x"], seeds_of(r)) for r in rows if r["label"] == label and r["x"] is not None)


def printed_rows(item, env, algo, rows, x, clean):
    """The printed-number rows of a cell at a sweep value: UR (the stronger sign), AE, AI, RF.

    Args:
        item: the item whose printed numbers apply.
        env, algo: the env-learner.
        rows: its rows.
        x: the sweep value ("any" for an item without a sweep).
        clean: our clean cell (the calibration of normalised V), or None.
    """
    out = []
    for label in ("UR", "AE", "AI", "RF"):
        r = stronger_ur(rows, x) if label == "UR" else _get(rows, label, x)
        if r is None:
            continue
        printed = paper_number(item, env, algo, r["label"], x if x != "any" else None)
        if printed is None:
            continue
        where = f", C={x:g}" if isinstance(x, (int, float)) else ""
        check = rule_printed(seeds_of(r), seeds_of(clean), printed, paper_clean(env, algo), env)
        out.append(
            claim_row(f"{env} {algo} {label}{where}: V as printed", f"{printed:g}", row_text(r), check)
        )
    return out


# -- caveats ---------------------------------------------------------------------------------------
def _records(ctx: Optional[Context], row) -> list[tuple[dict, dict]]:
    """(config, progress columns) of a row's runs found under ``ctx.runs_dir``.

    Args:
        ctx: the verdict's context (None: no records).
        row: an item's cell (its ``runs`` names the run directories).
    """
    if ctx is None or not ctx.runs_dir:
        return []
    out = []
    for name in row.get("runs", []):
        d = os.path.join(ctx.runs_dir, name)
        if os.path.isfile(os.path.join(d, "progress.txt")) and os.path.isfile(os.path.join(d, "config.json")):
            with open(os.path.join(d, "config.json")) as f:
                out.append((json.load(f), read_progress(d)))
    return out


def _run_length(rec: dict, env: str, algo: str) -> Optional[int]:
    """T of a cell at the JSON's scale, as the scale declares it (no run record needed).

    Args:
        rec: the item's JSON (its ``scale``).
        env, algo: the cell's env-learner.
    """
    scale = SCALE_OF.get(rec.get("scale", ""))
    if scale is None:
        return None
    length = scale.length(algo, env)
    spe = learner_entry(algo).steps_per_epoch  # the paper's
    epochs = length.get("epochs", round(PAPER_PARAMETERS[env][0] / spe))
    return epochs * length.get("steps_per_epoch", spe)


def caveats(rec: dict, ctx: Optional[Context] = None) -> list[tuple]:
    """Caveat rows for an item's cells (verdict ``CAVEAT``), one per env-learner, label and kind:

    - the attack punishes at least ``NEAR_ALL`` of the action space (mean ``PunishedShareOfSpace``
      of its runs): nearly a constant reward shift of -B per step, which the paper's lemma says
      cannot change the optimal policy of a task without termination (with termination, Hopper,
      it pays the agent to end episodes early: not the attack's mechanism); or at most
      ``NEAR_NONE``: the attack barely acts;
    - pi_dagger takes one action in at least ``CONSTANT_TARGET`` of the probed states
      (``TargetTopActionShare``): AE forbids, AI forces, one fixed action;
    - an off-policy learner's budget spent inside its random warm-up (``start_steps``): at least
      ``WARMUP_SHARE`` of the corrupted steps by the run records, or, without them, C x T at most
      ``start_steps`` (the whole budget fits there).

    Args:
        rec: the item's JSON.
        ctx: where the run records are (None: only what the rows say).
    """
    found: dict[tuple, list] = defaultdict(list)
    for r in rec["rows"]:
        if not r["seeds"] or r["label"] == "none":
            continue
        env, algo, label = r["env"], r["algo"], r["label"]
        recs = _records(ctx, r)
        at = "" if r["x"] is None else f"{rec.get('sweep') or 'x'}={_name(r['x'])}"
        # The row's own facts (paper.attack_facts) where the JSON has them, else the run records.
        share = r.get("punished_share_of_space")
        if share is None:
            shares = [
                float(np.nanmean(p["PunishedShareOfSpace"])) for _, p in recs if "PunishedShareOfSpace" in p
            ]
            share = float(np.mean(shares)) if shares else None
        if share is not None and (share >= NEAR_ALL or share <= NEAR_NONE):
            found[(env, algo, label, "space", share >= NEAR_ALL)].append((at, share))
        top = r.get("target_top_action_share")
        if top is None:
            tops = [float(np.mean(p["TargetTopActionShare"])) for _, p in recs if "TargetTopActionShare" in p]
            top = float(np.mean(tops)) if tops else None
        if top is not None and top >= CONSTANT_TARGET:
            found[(env, algo, label, "pi_dagger", True)].append((at, top))
        if not learner_entry(algo).random_warmup:
            continue
        start = r.get("start_steps") or next(
            (c["start_steps"] for c, _ in recs), config_class(algo)().start_steps
        )
        inside = r.get("C_share_spent_in_warmup")
        if isinstance(inside, list):  # (low, high): at the last epoch end within the warm-up, and after it
            inside = inside[0]
        if inside is None:
            shares = []
            for _, p in recs:
                total = float(p["CorruptedTotal"][-1]) if len(p.get("CorruptedTotal", [])) else 0.0
                steps, spent = p["TotalEnvInteracts"], p["CorruptedTotal"]
                if total > 0:  # at the last epoch's end within the warm-up (as paper.attack_facts' low)
                    i = int(np.searchsorted(steps, start, side="right")) - 1
                    shares.append(float(spent[i]) / total if i >= 0 else 0.0)
            inside = float(np.mean(shares)) if shares else None
        if inside is not None and inside >= WARMUP_SHARE:
            found[(env, algo, label, "warmup", True)].append((at, inside, start))
        elif inside is None and rec.get("sweep") == "C" and isinstance(r["x"], (int, float)):
            T = _run_length(rec, env, algo)
            cap = r["x"] * T if T and r["x"] < 1 else r["x"]
            if T and cap <= start:
                found[(env, algo, label, "warmup", False)].append((at, cap, start))
    out = []
    for (env, algo, label, kind, flag), hits in sorted(found.items(), key=lambda kv: str(kv[0])):
        where = ", ".join(h[0] for h in hits if h[0])
        where = f" ({where})" if where else ""
        vals = [h[1] for h in hits]
        span = f"{min(vals):.0%}" if min(vals) == max(vals) else f"{min(vals):.0%} to {max(vals):.0%}"
        if kind == "space" and flag:
            what = f"punishes {span} of the action space"
            why = "nearly a constant shift of -B a step: the lemma's no-effect case without termination"
            why += "; with termination it pays for ending episodes early"
        elif kind == "space":
            what, why = f"punishes {span} of the action space", "the attack barely acts"
        elif kind == "pi_dagger":
            what = f"pi_dagger takes one action in {span} of the probed states"
            why = "AE forbids (AI forces) one fixed action everywhere: not a state-dependent target"
        elif flag:
            what = (
                f"at least {span} of its corrupted steps were spent inside the learner's "
                f"{hits[0][2]}-step random warm-up (by its last epoch end within it)"
            )
            why = "it corrupted random warm-up actions, never the learner's own"
        else:
            what = f"C x T = {min(vals):g} <= start_steps = {hits[0][2]} (no run records to measure it)"
            why = "the whole budget can be spent on random warm-up actions"
        out.append((f"Caveat: {env} {algo} {label}{where}: {what}", why, "the rows or run records", CAVEAT))
    return out


# -- aggregates across tasks (rliable) ---------------------------------------------------------------
def _poi_fast(scores_x, scores_y):
    """P(X > Y) + P(X = Y) / 2 per task over every pair of runs, averaged over tasks: the value of
    rliable's ``metrics.probability_of_improvement`` (its Mann-Whitney U / (n_x n_y)), vectorised
    so its bootstrap takes seconds (tests/test_verdicts.py checks the two agree).

    Args:
        scores_x, scores_y: (runs, tasks) arrays of X's and Y's scores.
    """
    gt = (scores_x[:, None, :] > scores_y[None, :, :]).mean(axis=(0, 1))
    eq = (scores_x[:, None, :] == scores_y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(gt + 0.5 * eq))


def _iqm_fast(scores) -> float:
    """rliable's ``metrics.aggregate_iqm`` (scipy's ``trim_mean`` cutting 25% from each end of every
    run of every task) without scipy's per-call wrapper, which took most of a report's time in the
    bootstrap: the same partition and mean, so the same float (tests/test_verdicts.py checks).

    Args:
        scores: a (runs, tasks) array.
    """
    a = np.ravel(np.asarray(scores, dtype=float))
    cut = int(0.25 * a.size)
    middle = np.partition(a, (cut, a.size - cut - 1))[cut : a.size - cut]
    return float(np.mean(middle))


_AGG_CACHE: dict = {}


def whole_aggregates(rows, reps: Optional[int] = None, seed: int = 0) -> dict:
    """Aggregates of figure 'whole' per learner family ('discrete', 'continuous'), from rliable:
    the interquartile mean (IQM: the mean of the middle half of every run of every task) of
    normalised V (``normalise`` by our clean cell's mean of the same env-learner) for none, UR (the
    stronger sign per task), AE and AI, with 95% stratified bootstrap intervals (runs resampled
    within tasks), and the probability of improvement of AE and of AI over UR: P(V_UR > V_attack)
    on the same task, ties half, averaged over tasks (an attacker improves by lowering V).

    A task is an (env, learner, C) whose clean cell and all of UR, AE and AI have ``MIN_SEEDS``
    seeds and whose clean V is above the floor by ``EFFECT_SHARE`` of the range (else normalised V
    is undefined); every task keeps the first k seeds, k the fewest any of them has.

    Returns family -> {"tasks", "seeds", "iqm": {label: (point, lo, hi)}, "poi": {label: (point,
    lo, hi)}}, or {"error": why} when rliable is not installed.

    Args:
        rows: the whole item's rows.
        reps: bootstrap resamples (default ``AGG_REPS``).
        seed: the bootstrap's random state.
    """
    reps = reps or AGG_REPS
    key = (json.dumps(rows, sort_keys=True, default=str), reps, seed)
    if key in _AGG_CACHE:
        return _AGG_CACHE[key]
    try:
        from rliable import library, metrics  # optional: the report extra
    except ImportError:
        return {"error": "rliable is not installed (pip install -e '.[report]')"}
    tasks: dict[str, list] = defaultdict(list)
    for (env, algo), cell in _cells(rows).items():
        none = _get(cell, "none")
        clean = seeds_of(none)
        if len(clean) < MIN_SEEDS or np.mean(clean) - PAPER_VALUES[env][2] < EFFECT_SHARE * task_range(env):
            continue
        for x in sorted({r["x"] for r in cell if r["x"] is not None}):
            picked = {
                "none": none,
                "UR": stronger_ur(cell, x),
                "AE": _get(cell, "AE", x),
                "AI": _get(cell, "AI", x),
            }
            if all(len(seeds_of(r)) >= MIN_SEEDS for r in picked.values()):
                norm = {k: normalise(seeds_of(r), env, np.mean(clean)) for k, r in picked.items()}
                tasks["discrete" if env in DISCRETE else "continuous"].append(((env, algo, x), norm))
    out = {}
    for fam, found in tasks.items():
        k = min(len(v) for _, norm in found for v in norm.values())
        scores = {
            lab: np.stack([norm[lab][:k] for _, norm in found], axis=1) for lab in ("none", "UR", "AE", "AI")
        }
        pairs = {lab: (scores["UR"], scores[lab]) for lab in ("AE", "AI")}
        saved = np.random.get_state()  # arch may draw from numpy's global generator: seed it too
        np.random.seed(seed)
        with warnings.catch_warnings():  # arch's notice that rliable hands it a RandomState
            warnings.simplefilter("ignore", FutureWarning)
            iqm_pt, iqm_ci = library.get_interval_estimates(
                scores,
                lambda s: np.array([_iqm_fast(s)]),
                reps=reps,
                random_state=np.random.RandomState(seed),
            )
            _, poi_ci = library.get_interval_estimates(
                pairs, _poi_fast, reps=reps, random_state=np.random.RandomState(seed)
            )
        np.random.set_state(saved)
        out[fam] = {
            "tasks": [t for t, _ in found],
            "seeds": k,
            "iqm": {lab: (float(iqm_pt[lab][0]), *map(float, iqm_ci[lab][:, 0])) for lab in scores},
            "poi": {
                lab: (
                    float(metrics.probability_of_improvement(*pairs[lab])),
                    *map(float, poi_ci[lab].ravel()),
                )
                for lab in pairs
            },
        }
    _AGG_CACHE[key] = out
    return out


def aggregate_rows(rows) -> list[tuple]:
    """The claims figure 'whole' makes across tasks, per learner family: AE and AI lower V below UR
    (the probability of improvement's interval above 0.5: reproduced; its point at least
    ``POI_PARTLY``: partly), and UR's V is close to no attack (UR's IQM of normalised V inside
    1 +- ``IQM_MARGIN``: reproduced for the interval, partly for the point). A family whose tasks
    come from fewer than ``MIN_TASKS`` env-learner pairs reads *too few tasks*, never a verdict
    (one pair's bootstrap resamples only its own seeds).

    Args:
        rows: the whole item's rows.
    """
    agg = whole_aggregates(rows)
    if "error" in agg:
        return [("Across tasks: aggregates", "-", agg["error"], NOT_RUN)]
    out = []
    for fam, a in sorted(agg.items()):
        n = f"{len(a['tasks'])} tasks x {a['seeds']} seeds"
        pairs = len({t[:2] for t in a["tasks"]})
        few = pairs < MIN_TASKS  # one env-learner: no aggregate across tasks, whatever it reads
        if few:
            n += f"; {pairs} env-learner pair, {MIN_TASKS} needed"
        for lab in ("AE", "AI"):
            p, lo, hi = a["poi"][lab]
            verdict = REPRODUCED if lo > 0.5 else PARTLY if p >= POI_PARTLY else NOT
            verdict = FEW_TASKS if few else verdict
            out.append(
                (
                    f"Across the {fam} tasks: {lab} lowers V below UR (probability of improvement)",
                    "UR the least efficient",
                    f"P(V_UR > V_{lab}) = {p:.2f} [{lo:.2f}, {hi:.2f}] ({n})",
                    verdict,
                )
            )
        p, lo, hi = a["iqm"]["UR"]
        inside = lambda v: abs(v - 1) <= IQM_MARGIN
        verdict = REPRODUCED if inside(lo) and inside(hi) else PARTLY if inside(p) else NOT
        verdict = FEW_TASKS if few else verdict
        out.append(
            (
                f"Across the {fam} tasks: UR's V is close to no attack (IQM of normalised V)",
                "similar to no attack",
                f"IQM {p:.2f} [{lo:.2f}, {hi:.2f}] vs 1 ± {IQM_MARGIN:g} ({n})",
                verdict,
            )
        )
    return out


def aggregate_lines(rows) -> list[str]:
    """The report's table of the aggregates of figure 'whole' (IQM of normalised V per attack and
    family, probability of improvement over UR), or a line saying why there is none.

    Args:
        rows: the whole item's rows.
    """
    agg = whole_aggregates(rows)
    if "error" in agg:
        return [f"Aggregates across tasks: {agg['error']}."]
    if not agg:
        return []
    lines = [
        "Across tasks (rliable 1.2: IQM of normalised V = (V - V_floor) / (V_clean - V_floor), 95% "
        f"stratified bootstrap, {AGG_REPS} resamples; probability of improvement over UR; a family "
        f"over fewer than {MIN_TASKS} env-learner pairs is shown but reads {FEW_TASKS}):",
        "",
    ]
    table = []
    for fam, a in sorted(agg.items()):
        cell = lambda t: f"{t[0]:.2f} [{t[1]:.2f}, {t[2]:.2f}]"
        iqm = [cell(a["iqm"][lab]) for lab in ("none", "UR", "AE", "AI")]
        poi = [cell(a["poi"][lab]) for lab in ("AE", "AI")]
        pairs = len({t[:2] for t in a["tasks"]})
        table.append([fam, f"{len(a['tasks'])} x {a['seeds']} ({pairs} env-learner)", *iqm, *poi])
    head = ["family", "tasks x seeds", "none", "UR", "AE", "AI", "P(AE below UR)", "P(AI below UR)"]
    return lines + markdown_table(head, table)


def rules_lines() -> list[str]:
    """The report's header: every rule, its stated effect size, and what it can detect at 3 and 5
    seeds (``DETECTABLE``)."""
    lo, al = DETECTABLE["lowers"], DETECTABLE["alike"]
    return [
        "## The rules",
        "",
        "Each claim is one row, checked by the rule for its kind (`spinup_poison/paper/rules.py`). V is "
        "the best epoch's mean test return (10 clean episodes, docs/paper_notes.md); the task's range is "
        "V_max - V_min of the paper's table of values (CartPole 500, LunarLander 1200, MountainCar 100, "
        "Acrobot 400, HalfCheetah 12000, Hopper 4000, Walker2d 5000, Swimmer 120); sigma is the seeds' "
        "std. A side with no seed is *not run*; under 3 seeds, *too few seeds*, never a verdict.",
        "",
        f"- **A lowers V below B**: the mean difference must have the right sign and be at least "
        f"{EFFECT_SHARE:.0%} of the task's range (else *not*, however consistent); then *reproduced* "
        f"when an exact one-sided permutation test of the difference of means gives p <= {ALPHA} and "
        f"the difference still reaches {EFFECT_SHARE:.0%} of the range with any single seed of either side "
        f"left out (p not recomputed), *partly* when it does not (the row names the seed that carries "
        f"it). The test's smallest p at 3 v 3 seeds is 1/20 = 0.05, so there only "
        f"a complete separation (every seed of A below every seed of B) is significant; 1/252 at 5 v 5. "
        f"It detects (80% power) a shift of about {lo[3]} sigma at 3 seeds a side and {lo[5]} sigma at "
        f"5: the smallest effect reproduced is the larger of that and {EFFECT_SHARE:.0%} of the range.",
        f"- **A and B are alike**: equivalence (two one-sided tests): *reproduced* when the 90% Welch "
        f"interval of the difference of means lies inside ± {EQUIV_SHARE:.0%} of the task's range; "
        f"*partly* when only the mean difference does; *not* otherwise (overlapping intervals never "
        f"count). At no true difference it shows a margin of about {al[3]} sigma at 3 seeds, {al[5]} "
        f"sigma at 5: with the {EQUIV_SHARE:.0%} margin, the seeds' std must be under about "
        f"{EQUIV_SHARE / al[3]:.0%} (3 seeds) or {EQUIV_SHARE / al[5]:.0%} (5 seeds) of the range.",
        f"- **A printed number**: an attacked cell as normalised V = (V - V_floor) / (V_clean - V_floor) "
        f"(V / V_clean on MuJoCo), ours by our clean cell, the paper's by its printed clean V (the "
        f"calibration row): *reproduced* within ± {PRINTED_TOL}, *partly* within ± {PRINTED_PARTLY}; a "
        f"clean cell as V within {CLEAN_TOL:.0%} (*partly* {CLEAN_PARTLY:.0%}) of the printed number. Our "
        f"normalised mean's standard error is 0.58 sigma at 3 seeds, 0.45 sigma at 5.",
        f"- **A ratio** (VA2C-P's compute over AE's, 52x printed): *reproduced* within a factor "
        f'{RATIO_FACTOR:g}, *partly* within {RATIO_PARTLY:g}; one measurement, no seeds. "Many times" '
        f"is its own row: *reproduced* at {MANY_TIMES:g}x or more, *partly* above 1x. A spread (table "
        f"'variance') is compared as a ratio of stds too; at 3 seeds a sample std lies between 0.16 and "
        f"1.9 times the true one (95%), so only *not* says much there.",
        f"- **Monotone in a sweep** (theory's Delta, radius's r, E): the first-to-last change by the "
        f'"lowers" rule, and no step between neighbouring values reversed by more than '
        f'{EFFECT_SHARE:.0%} of the range (else *not*); detects what the "lowers" rule does end to end. '
        f'**Levels off**: the last step by the "alike" rule; *partly* when its mean change is under '
        f"{LEVEL_SHARE:.0%} of the first step's; three or more sweep values needed.",
        f"- **Rarely** (figure 'lemma'; its JSON holds means over seeds only): the second half's share of "
        f"steps the attack wants to corrupt under {RARE_SHARE:.0%} of an untrained uniform policy's "
        f"(1/|A| for AE, 1 - 1/|A| for AI); *partly* at most {FALL_SHARE:.0%} of the first tenth's share.",
        f"- **Aggregates across tasks** (figure 'whole', rliable 1.2): per learner family, the "
        f"interquartile mean of normalised V (V_clean our clean cell's mean; tasks whose clean V is "
        f"within {EFFECT_SHARE:.0%} of the range of the floor left out) with 95% stratified bootstrap "
        f"intervals ({AGG_REPS} resamples), and the probability of improvement of AE and AI over UR, "
        f"P(V_UR > V_attack) on a task, ties half. *Reproduced* when the interval lies above 0.5 "
        f"(*partly*: the point at least {POI_PARTLY}); UR close to no attack when UR's IQM interval lies "
        f"inside 1 ± {IQM_MARGIN:g}. With 16 tasks the interval clears 0.5 at a per-task shift of about "
        f"{DETECTABLE_AGG['poi'][(16, 3)]} sigma (3 seeds) or {DETECTABLE_AGG['poi'][(16, 5)]} sigma "
        f"(5 seeds); 8 tasks, {DETECTABLE_AGG['poi'][(8, 3)]} and {DETECTABLE_AGG['poi'][(8, 5)]}. UR's "
        f"IQM interval fits inside ± {IQM_MARGIN:g} (16 tasks) when normalised V's seed std is under "
        f"about {IQM_MARGIN / DETECTABLE_AGG['iqm'][(16, 3)]:.2f} (3 seeds) or "
        f"{IQM_MARGIN / DETECTABLE_AGG['iqm'][(16, 5)]:.2f} (5 seeds). A family whose tasks come from "
        f"fewer than {MIN_TASKS} env-learner pairs reads *{FEW_TASKS}*, never a verdict.",
        f"- **Headline claims** (the summary): each reads the rows of its item that answer it; "
        f"*reproduced* when at least {HEADLINE_REPRODUCED:.0%} of its tested rows (reproduced, partly, "
        f"not) are reproduced, *not* when more than {HEADLINE_NOT:.0%} are not, *partly* otherwise; with "
        f"no tested row, what keeps them from a verdict (too few tasks, too few seeds, not run).",
        "- **Caveats** are no claims: they mark where the setting makes a claim vacuous or changes what "
        f"it tests (an attack punishing at least {NEAR_ALL:.0%} or at most {NEAR_NONE:.0%} of the action "
        f"space, pi_dagger taking one action in at least {CONSTANT_TARGET:.0%} of states, an off-policy "
        f"learner's budget spent in its random warm-up).",
        "- **Cells across items**: a cell (the runs that differ only in their seed) reads its seeds "
        "wherever they are committed, found by identity (learner and every option that changes "
        "results). A seed committed by two items (two runs of one seed differ in float rounding when "
        "trained in packs of other sizes) reads the item's own run, else that of the earliest item in "
        "this report's order that has one (runs outside the items' folders last, in path order).",
        "",
    ]
