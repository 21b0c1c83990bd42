"""The verdicts' statistics against ``scipy.stats``, on every pair of seed groups the report tests
over the committed results and on the edge cases scipy treats apart (a zero difference, constant
samples, float ties):

- ``welch_interval`` is scipy's (``ttest_ind(equal_var=False).confidence_interval``); it must give
  the project's earlier hand computation, kept below as the reference;
- ``permutation_p`` stays the project's enumeration (scipy's is 13 times slower at 10 v 10 seeds);
  it must give scipy's ``permutation_test`` p, with the project's tie rule, on every pair small
  enough for scipy to enumerate quickly (up to 5 v 5)."""

import math
import os
import sys

import numpy as np
import pytest

from spinup_poison.paper import report, rules
from spinup_poison.paper.runner import planned_cells, priority_costs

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
def tested_pairs(tmp_path_factory):
    """Every (a, b) the committed report gives the permutation test and the Welch interval."""
    calls = {"p": [], "welch": []}
    p, welch = rules.permutation_p, rules.welch_interval

    def record_p(a, b, seed=0):
        calls["p"].append((list(a), list(b)))
        return p(a, b, seed)

    def record_welch(a, b, level=0.90):
        calls["welch"].append((list(a), list(b), level))
        return welch(a, b, level)

    mp = pytest.MonkeyPatch()
    for module in [m for name, m in sys.modules.items() if name.startswith("spinup_poison.paper")]:
        # every module that calls them (rules, and items importing them by name)
        if getattr(module, "permutation_p", None) is p:
            mp.setattr(module, "permutation_p", record_p)
        if getattr(module, "welch_interval", None) is welch:
            mp.setattr(module, "welch_interval", record_welch)
    try:
        out = tmp_path_factory.mktemp("report") / "REPORT.md"
        report.write_report(
            os.path.join(REPO, "results", "paper"), str(out), plan=planned_cells, cost=priority_costs
        )
    finally:
        mp.undo()
    return calls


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
    assert len(small) > 50  # the report tests many cells of 3 and 5 seeds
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
