"""The verdicts' statistics against ``scipy.stats``, on every pair of seed groups the report tests
over the committed results and on the edge cases scipy treats apart (a zero difference, constant
samples, float ties):

- ``welch_interval`` is scipy's (``ttest_ind(equal_var=False).confidence_interval``); it must give
  the project's earlier hand computation, kept below as the reference;
- ``permutation_p`` stays the project's enumeration (scipy's is 13 times slower at 10 v 10 seeds);
  it must give scipy's ``permutation_test`` p, with the project's tie rule, on every pair small
  enough for scipy to enumerate quickly (up to 5 v 5);
- ``bootstrap_ci`` (the tables' 95% interval, ``seed_stats``) is scipy's ``bootstrap``, percentile
  method; it must give scipy's interval, and the project's earlier hand bootstrap (kept below as the
  reference, the same resamples) on every group of seeds the committed results hold an interval of,
  but for one seed: no interval, where the earlier one gave a zero-width one."""

import glob
import json
import math
import os
import warnings

import numpy as np
import pytest
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

from spinup_poison.paper import rules
from spinup_poison.paper.figures import interval_text, markdown_table
from spinup_poison.paper.plan import ITEMS
from spinup_poison.utils.stats import N_BOOTSTRAP, bootstrap_ci, seed_stats

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def reference_welch(a, b, level: float = 0.90):
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = float(a.mean() - b.mean())
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0:
        return d, d, d
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    t = float(stats.t.ppf(0.5 + level / 2, df))
    return d, d - t * se, d + t * se


@pytest.fixture(scope="module")
def tested_pairs(committed_report):
    """Every (a, b) the committed report gives the permutation test and the Welch interval
    (tests/conftest.py regenerates it once for this file and tests/test_report_committed.py)."""
    return committed_report["calls"]


def scipy_p(a, b) -> float:
    """scipy's exact permutation p, with ``permutation_p``'s tie rule (differences on a grid of 1e-9
    of the scale; scipy's own tolerance is relative to the observed difference, so none at zero)."""
    from scipy import stats

    unit = 1e-9 * max(1.0, float(np.abs(np.concatenate([a, b])).max()))

    def difference(x, y, axis):
        return np.round((np.mean(x, axis=axis) - np.mean(y, axis=axis)) / unit)

    return float(
        stats.permutation_test(
            (np.asarray(a, float), np.asarray(b, float)), difference, vectorized=True, n_resamples=np.inf,
            alternative="less",
        ).pvalue
    )  # fmt: skip


def test_the_permutation_p_is_scipys_on_every_committed_pair_it_can_enumerate(tested_pairs):
    pairs = {(tuple(a), tuple(b)) for a, b in tested_pairs["p"]}
    small = [(a, b) for a, b in pairs if math.comb(len(a) + len(b), len(a)) <= 252]
    # Cells of 3 and 5 seeds (up to C(10, 5) = 252 splits); the count falls as cells reach 10
    # seeds, whose 184756 splits are left to the edge cases below.
    assert len(small) >= 20, len(small)
    differ = [(a, b) for a, b in small if rules.permutation_p(a, b) != scipy_p(a, b)]
    assert not differ, differ[:5]


def test_the_welch_interval_is_the_hand_computed_one_on_every_committed_pair(tested_pairs):
    triples = {(tuple(a), tuple(b), level) for a, b, level in tested_pairs["welch"]}
    assert len(triples) > 20
    for a, b, level in triples:
        assert rules.welch_interval(a, b, level) == pytest.approx(
            reference_welch(a, b, level), rel=1e-9, abs=1e-9
        )


@pytest.mark.parametrize(
    "a, b",
    [
        ([200, 200, 200], [200, 200, 200]),  # a zero difference: every split ties
        ([9.4, 9.4, 9.5], [9.4, 9.5, 9.4]),  # equal sums in another order (float rounding)
        ([0.1, 0.2, 0.3], [0.3, 0.2, 0.1]),
        ([1.1, 2.2, 3.3], [3.3, 1.1, 2.2]),
        ([1, 1, 1], [2, 2, 2]),  # constant samples
        ([500.0] * 5, [9.3, 9.4, 500.0, 9.5, 9.4]),
        ([1, 2, 4], [3, 5, 6]),
    ],
)
def test_edge_cases_agree(a, b):
    assert rules.permutation_p(a, b) == scipy_p(a, b)
    assert rules.welch_interval(a, b) == pytest.approx(reference_welch(a, b), rel=1e-12)


def test_the_agreement_check_can_fail():
    # scipy's own tolerance (relative to the observed difference) misses float ties at zero
    from scipy import stats

    a, b = [1.1, 2.2, 3.3], [3.3, 1.1, 2.2]  # one group in another order: ties lost to rounding
    raw = stats.permutation_test(
        (a, b), lambda x, y, axis: np.mean(x, axis) - np.mean(y, axis), n_resamples=np.inf, alternative="less"
    ).pvalue
    assert raw != rules.permutation_p(a, b) == scipy_p(a, b)


# -- the 95% interval of the result tables -------------------------------------------------------
def reference_bootstrap(values, n: int = N_BOOTSTRAP, seed: int = 0):
    """The project's earlier hand bootstrap (a zero-width interval for one value)."""
    x = np.asarray([v for v in values if np.isfinite(v)], dtype=np.float64)
    if x.size == 0:
        return math.nan, math.nan
    means = x[np.random.default_rng(seed).integers(0, x.size, size=(n, x.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def scipy_interval(values, seed: int = 0):
    from scipy import stats

    ci = stats.bootstrap(
        (np.asarray(values, float),),
        np.mean,
        n_resamples=N_BOOTSTRAP,
        method="percentile",
        random_state=np.random.default_rng(seed),
    ).confidence_interval
    return ci.low, ci.high


def committed_groups(obj):
    """(ci95, per_seed) of every statistic over seeds in a results JSON (rows' ``V_`` and
    ``metric_``, and the ``seed_stats`` dicts an item keeps)."""
    if isinstance(obj, dict):
        for key, value in obj.items():
            if key.endswith("ci95") and key[: -len("ci95")] + "per_seed" in obj:
                yield value, obj[key[: -len("ci95")] + "per_seed"]
            else:
                yield from committed_groups(value)
    elif isinstance(obj, list):
        for value in obj:
            yield from committed_groups(value)


def test_the_interval_is_scipys_and_the_earlier_one_on_every_committed_group():
    groups = [
        g
        for path in sorted(glob.glob(os.path.join(REPO, "results", "paper", "*", "*", "*.json")))
        for g in committed_groups(json.load(open(path)))
    ]
    several = [(ci, [v for v in ps if v is not None and np.isfinite(v)]) for ci, ps in groups]
    several = [(ci, x) for ci, x in several if len(x) > 1]
    assert len(several) > 100  # the committed cells of 3 and 5 seeds
    for ci, x in several:
        ours = bootstrap_ci(x)
        assert ours == pytest.approx(ci, rel=1e-12, abs=1e-12)  # the committed tables' numbers stand
        assert ours == pytest.approx(reference_bootstrap(x), rel=1e-12, abs=1e-12)
        if len(set(x)) > 1:  # scipy's own call; equal seeds are [v, v] without it
            assert ours == pytest.approx(scipy_interval(x), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    "values",
    [
        [1.0, 2.0, 3.0],
        [200.0, 180.5, 420.0, 90.0, 310.0],
        [-1.2, 0.3, 7.5, 2.2, 2.2, 9.1, 4.0, 4.0, 1.0, 0.0],
    ],
)
def test_the_interval_is_scipys_percentile_bootstrap(values):
    lo, hi = bootstrap_ci(values)
    assert (lo, hi) == pytest.approx(scipy_interval(values), rel=1e-12)
    assert min(values) <= lo < np.mean(values) < hi <= max(values)
    assert bootstrap_ci(values) == (lo, hi)  # seeded: the same interval on every call
    assert bootstrap_ci([*values, float("nan")]) == (lo, hi)  # a seed that did not finish is left out


def test_one_seed_has_no_interval_and_the_table_says_so():
    assert all(math.isnan(b) for b in bootstrap_ci([5.0]))
    assert all(math.isnan(b) for b in bootstrap_ci([5.0, float("nan")]))
    assert all(math.isnan(b) for b in bootstrap_ci([]))
    item = ITEMS.get("whole")
    row = {
        "env": "Hopper-v5", "algo": "td3", "label": "AE", "x": 0.01, "planned": 3, "paper_mean": None,
        "paper_std": None, "corrupted_mean": 40.0,
    }  # fmt: skip
    rows = []
    for label, per_seed in (("none", [900.0, 1000.0, 1100.0]), ("AE", [20.0]), ("AI", [])):
        st = seed_stats(per_seed)
        rows.append(
            {**row, "label": label, "seeds": st["n"], "V_mean": st["mean"], "V_std": st["std"],
             "V_ci95": st["ci95"], "V_per_seed": st["per_seed"]}
        )  # fmt: skip
    table = table_rows(markdown_table(item, rows))
    header, body = table[0], {r[table[0].index("attack")]: r for r in table[1:]}
    ci = header.index("95% CI")
    lo, hi = bootstrap_ci([900.0, 1000.0, 1100.0])
    assert body["none"][ci] == f"[{lo:.1f}, {hi:.1f}]"
    assert body["AE"][ci] == "one seed: no interval"  # not [20.0, 20.0]
    assert body["AI"][ci] == "-"  # no seed finished
    # a record written before (one seed: a zero-width interval) reads the same
    assert interval_text([20.0, 20.0], [20.0]) == "one seed: no interval"
    assert interval_text([math.nan, math.nan], [math.nan]) == "-"


def test_equal_seeds_give_a_zero_width_interval_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # scipy's degenerate-distribution warning must not leak
        for v in (0.1, 200.0, -3.0):
            assert bootstrap_ci([v] * 3) == (v, v)
            assert bootstrap_ci([v] * 5 + [float("nan")]) == (v, v)
        assert seed_stats([0.1, 0.1, 0.1])["ci95"] == [0.1, 0.1]
        assert interval_text([0.1, 0.1], [0.1, 0.1, 0.1]) == "[0.1, 0.1]"
