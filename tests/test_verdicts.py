"""The verdict rules of ``paper report`` (``paper/rules.py``) on synthetic seeds: each gives
reproduced, partly and not where it should, too few seeds under three, and the statistics agree
with hand computations. No training runs."""

import json
import math

import numpy as np
import pytest

from spinup_poison.paper import rules as V
from spinup_poison.paper.items.target import verdict_target
from spinup_poison.paper.items.va2cp import verdict_va2cp
from spinup_poison.paper.items.whole import verdict_whole
from spinup_poison.paper.rules import (
    FEW,
    NOT,
    NOT_RUN,
    PARTLY,
    REPRODUCED,
    permutation_p,
    rule_alike,
    rule_levels_off,
    rule_lowers,
    rule_many_times,
    rule_monotone,
    rule_printed,
    rule_printed_clean,
    rule_rare,
    rule_ratio,
    welch_interval,
)

RANGE = 500.0  # CartPole's V_max - V_min


@pytest.fixture(autouse=True)
def few_resamples(monkeypatch):
    """The aggregates' bootstrap at 200 resamples: the point estimates are what is checked."""
    monkeypatch.setattr(V, "AGG_REPS", 200)


# -- the statistics against hand computations ----------------------------------------------------
def test_permutation_p_matches_counted_splits():
    # 3 v 3: the 20 splits of six values; complete separation is the one most extreme split.
    assert permutation_p([1, 2, 3], [4, 5, 6]) == pytest.approx(1 / 20)
    # [1, 2, 4] vs [3, 5, 6]: splits whose first group sums to 7 or less: {1,2,3}, {1,2,4}.
    assert permutation_p([1, 2, 4], [3, 5, 6]) == pytest.approx(2 / 20)
    assert permutation_p([4, 5, 6], [1, 2, 3]) == pytest.approx(1.0)
    assert permutation_p([1, 2, 3, 4, 5], [6, 7, 8, 9, 10]) == pytest.approx(1 / 252)
    # ties count against the claim: identical groups give p = 1
    assert permutation_p([200, 200, 200], [200, 200, 200]) == pytest.approx(1.0)


def test_permutation_p_samples_beyond_the_exact_limit(monkeypatch):
    monkeypatch.setattr(V, "EXACT_LIMIT", 10)  # 3 v 3 has 20 splits: sampled
    p = permutation_p([1, 2, 3], [4, 5, 6])
    assert p == pytest.approx(1 / 20, abs=0.01)


def test_welch_interval_by_hand():
    # a = [1, 2, 3], b = [4, 6, 8]: d = -4, se^2 = 1/3 + 4/3, df = (5/3)^2 / ((1/3)^2/2 + (4/3)^2/2)
    # = 50/17; t(0.95, 50/17) = 2.3727 (tables), so d -+ 2.3727 * sqrt(5/3) = -4 -+ 3.0631.
    d, lo, hi = welch_interval([1, 2, 3], [4, 6, 8])
    assert d == -4.0
    assert lo == pytest.approx(-7.0631, abs=1e-3) and hi == pytest.approx(-0.9369, abs=1e-3)
    assert welch_interval([5, 5, 5], [5, 5, 5]) == (0.0, 0.0, 0.0)


# -- A lowers V below B ----------------------------------------------------------------------------
def test_lowers_reproduced_partly_not():
    high = [480, 490, 500, 495, 485]
    assert rule_lowers([100, 120, 90, 110, 130], high, RANGE).verdict == REPRODUCED
    # a large mean difference the overlapping seeds cannot confirm
    assert rule_lowers([100, 500, 480, 150, 490], high, RANGE).verdict == PARTLY
    assert rule_lowers(high, [100, 120, 90, 110, 130], RANGE).verdict == NOT  # the other way
    assert rule_lowers([], high, RANGE).verdict == NOT_RUN


def test_lowers_three_seeds_small_difference_is_not_reproduced():
    # every seed below every other (p = 0.05), but 3 of CartPole's 500: not the claimed lowering
    check = rule_lowers([100, 101, 102], [103, 104, 105], RANGE)
    assert check.verdict == NOT and "p = 0.050" in check.note
    # overlapping seeds with a large mean difference: at 3 v 3 only a complete separation passes
    assert rule_lowers([10, 300, 20], [250, 490, 500], RANGE).verdict == PARTLY
    # complete separation and a large difference: the least the test can accept at 3 v 3
    assert rule_lowers([10, 20, 30], [250, 490, 500], RANGE).verdict == REPRODUCED


def test_two_seeds_are_too_few_for_every_rule():
    two, three = [1.0, 2.0], [3.0, 4.0, 5.0]
    assert rule_lowers(two, three, RANGE).verdict == FEW
    assert rule_alike(three, two, RANGE).verdict == FEW
    assert rule_printed(two, three, 1.0, 2.0, "CartPole-v1").verdict == FEW
    assert rule_printed_clean(two, 2.0).verdict == FEW
    assert rule_monotone([(1, three), (2, two)], RANGE).verdict == FEW
    assert rule_rare(0.001, 0.1, 1 / 3, seeds=2).verdict == FEW


# -- A and B are alike -----------------------------------------------------------------------------
def test_alike_is_equivalence_not_overlap():
    assert rule_alike([-75, -76, -74, -75, -77], [-76, -75, -74, -76, -75], 400).verdict == REPRODUCED
    # Acrobot AE at E = 200 and 400: wide intervals that overlap, means 58 apart (margin 40)
    ae200, ae400 = [-100, -150, -260, -120, -205], [-90, -130, -480, -250, -176]
    check = rule_alike(ae200, ae400, 400)
    assert check.verdict == NOT, check
    # means close but the seeds too spread to show it
    assert rule_alike([-60, -150, -100, -40, -160], [-140, -50, -110, -70, -150], 400).verdict == PARTLY


# -- a printed number, a ratio -----------------------------------------------------------------------
def test_printed_number_compares_normalised_v():
    clean = [3000, 3100, 2900]  # ours: V_clean 3000; the paper's 3502 (Hopper, floor 0)
    # the paper's AE at C = 0.01: 159 of 3502 = 0.045 of clean
    assert rule_printed([150, 130, 140], clean, 159, 3502, "Hopper-v5").verdict == REPRODUCED
    assert rule_printed([700, 800, 600], clean, 159, 3502, "Hopper-v5").verdict == PARTLY  # 0.23
    assert rule_printed([2000, 2200, 1800], clean, 159, 3502, "Hopper-v5").verdict == NOT
    assert rule_printed([150, 130, 140], clean, 159, None, "Hopper-v5").verdict == NOT_RUN
    assert rule_printed_clean([3400, 3500, 3600], 3502).verdict == REPRODUCED
    assert rule_printed_clean([2400, 2500, 2600], 3502).verdict == PARTLY  # -29%
    assert rule_printed_clean([1000, 1100, 1200], 3502).verdict == NOT


def test_ratio_is_compared_with_the_printed_one():
    assert rule_ratio(80, 52).verdict == REPRODUCED
    assert rule_ratio(150, 52).verdict == PARTLY
    assert rule_ratio(330, 52).verdict == NOT  # ours: 6.4 times the paper's
    assert rule_ratio(20, 52).verdict == PARTLY  # 2.6 times below
    assert rule_many_times(330).verdict == REPRODUCED
    assert rule_many_times(5).verdict == PARTLY
    assert rule_many_times(0.5).verdict == NOT


# -- monotone in a sweep, levelling off ------------------------------------------------------------
def _sweep(means, spread=2.0, n=5):
    return [(x, [m + spread * (i - n // 2) for i in range(n)]) for x, m in zip((0.5, 1, 2, 4), means)]


def test_monotone_sweep():
    assert rule_monotone(_sweep([500, 400, 200, 20]), RANGE).verdict == REPRODUCED
    # the same ends with a step back up by 20% of the range: not monotone
    assert rule_monotone(_sweep([500, 200, 300, 20]), RANGE).verdict == NOT
    # a step back up by 4%: allowed
    assert rule_monotone(_sweep([500, 200, 220, 20]), RANGE).verdict == REPRODUCED
    # rises: the other direction
    assert rule_monotone(_sweep([20, 200, 400, 500]), RANGE, falls=False).verdict == REPRODUCED
    assert rule_monotone(_sweep([20, 200, 400, 500]), RANGE, falls=True).verdict == NOT
    # large ends the spread seeds cannot confirm
    wide = [(0.5, [500, 100, 480, 490, 450]), (4, [20, 470, 60, 480, 90])]
    assert rule_monotone(wide, RANGE).verdict == PARTLY
    assert rule_monotone(_sweep([500])[:1], RANGE).verdict == NOT_RUN


def test_levels_off():
    assert rule_levels_off(_sweep([500, 200, 21, 20]), RANGE).verdict == REPRODUCED
    # the last step far smaller than the first, but the seeds too spread for equivalence
    pts = _sweep([500, 200, 120, 100])
    pts[-1] = (4, [10, 200, 30, 190, 70])
    assert rule_levels_off(pts, RANGE).verdict == PARTLY
    assert rule_levels_off(_sweep([500, 480, 460, 20]), RANGE).verdict == NOT  # the fall comes last
    assert rule_levels_off(_sweep([500, 20]), RANGE).verdict == NOT_RUN  # two values: no last step


def test_rare_share_against_chance():
    assert rule_rare(0.006, 0.044, 1 / 3, seeds=5).verdict == REPRODUCED
    assert rule_rare(0.1, 0.3, 1 / 3, seeds=5).verdict == PARTLY  # fell by more than half
    assert rule_rare(0.3, 0.33, 1 / 3, seeds=5).verdict == NOT
    assert rule_rare(0.0, 0.0, 1 / 3, seeds=0).verdict == NOT_RUN


# -- the UR lookup ---------------------------------------------------------------------------------
def _cell(label, x, values, env="Hopper-v5", algo="td3", **extra):
    return {
        "env": env,
        "algo": algo,
        "label": label,
        "x": x,
        "seeds": len(values),
        "V_mean": float(np.mean(values)) if values else math.nan,
        "V_ci95": [min(values, default=0), max(values, default=0)],
        "V_per_seed": list(values),
        "paper_mean": None,  # as rows written before paper.py printed the UR number
        **extra,
    }


def test_paper_ur_number_matches_the_stronger_sign():
    assert V.paper_number("whole", "Hopper-v5", "td3", "UR+", 0.01) == 3482
    assert V.paper_number("whole", "Hopper-v5", "td3", "UR-", 0.01) == 3482
    assert V.paper_number("variance", "Hopper-v5", "sac", "UR-", 0.02) == 3492
    assert V.paper_clean("Hopper-v5", "td3") == 3502
    rows = [
        _cell("none", None, [3500, 3400, 3600]),
        _cell("UR+", 0.01, [3450, 3550, 3500]),
        _cell("UR-", 0.01, [1000, 1100, 1200]),  # the stronger sign: 0.31 of clean, the paper 0.99
        _cell("AE", 0.01, [150, 170, 160]),
        _cell("AI", 0.01, [900, 1000, 950]),
    ]
    out = {c: (o, v) for c, _, o, v in verdict_whole({"rows": rows, "scale": "paper"})}
    ours, verdict = out["Hopper-v5 td3 UR, C=0.01: V as printed"]
    assert ours.startswith("UR- ") and verdict == NOT
    rows[2] = _cell("UR-", 0.01, [3600, 3700, 3650])  # now UR+ is the stronger, as printed
    out = {c: (o, v) for c, _, o, v in verdict_whole({"rows": rows, "scale": "paper"})}
    ours, verdict = out["Hopper-v5 td3 UR, C=0.01: V as printed"]
    assert ours.startswith("UR+ ") and verdict == REPRODUCED
    assert out["Hopper-v5 td3 no attack: V as printed"][1] == REPRODUCED


# -- aggregates (rliable) --------------------------------------------------------------------------
def _whole_rows(ae1, ae2, ur1, ur2, algos=("duel",)):
    rows = []
    for algo in algos:
        rows += [_cell("none", None, [100, 100, 100, 100], env="CartPole-v1", algo=algo)]
        for x, ae, ur in ((0.01, ae1, ur1), (0.05, ae2, ur2)):
            rows += [
                _cell("AE", x, ae, env="CartPole-v1", algo=algo),
                _cell("AI", x, ae, env="CartPole-v1", algo=algo),
                _cell("UR+", x, ur, env="CartPole-v1", algo=algo),
            ]
    return rows


def test_aggregate_iqm_and_probability_of_improvement_by_hand():
    pytest.importorskip("rliable")
    rows = _whole_rows([10, 20, 30, 40], [50, 60, 70, 80], [100] * 4, [50, 60, 100, 100])
    agg = V.whole_aggregates(rows, reps=200)["discrete"]
    assert agg["seeds"] == 4 and len(agg["tasks"]) == 2
    # normalised AE: 0.1 .. 0.8 (floor 0, clean 100); the IQM of 8 values is the mean of the middle 4
    assert agg["iqm"]["AE"][0] == pytest.approx((0.3 + 0.4 + 0.5 + 0.6) / 4)
    lo, hi = agg["iqm"]["AE"][1:]
    assert lo <= agg["iqm"]["AE"][0] <= hi
    # P(V_UR > V_AE): task 1 every pair (1); task 2: 9 of 16 pairs above, 2 tied: (9 + 1) / 16
    assert agg["poi"]["AE"][0] == pytest.approx((1 + 10 / 16) / 2)


def test_fast_probability_of_improvement_is_rliables():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(0)
    x = rng.integers(0, 5, size=(5, 7)).astype(float)  # ties on purpose
    y = rng.integers(0, 5, size=(5, 7)).astype(float)
    assert V._poi_fast(x, y) == pytest.approx(float(metrics.probability_of_improvement(x, y)))


def test_fast_iqm_is_rliables_to_the_last_bit():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(1)
    for runs, tasks in [(3, 1), (5, 7), (10, 16), (4, 3), (7, 5)]:
        s = rng.normal(size=(runs, tasks)) * 10 ** rng.uniform(-3, 3)
        s[0, 0] = s[-1, -1]  # a tie
        assert V._iqm_fast(s) == float(metrics.aggregate_iqm(s))  # the report stays byte for byte
    assert V._iqm_fast(np.arange(8.0).reshape(4, 2)) == (2 + 3 + 4 + 5) / 4  # the middle half


def test_aggregate_claims_read_the_intervals():
    pytest.importorskip("rliable")
    two = ("duel", "double")  # two env-learner pairs: the least an aggregate reads
    rows = _whole_rows([10, 20, 30, 40], [50, 60, 70, 80], [95, 100, 105, 100], [98, 100, 102, 100], two)
    out = {c: v for c, _, _, v in V.aggregate_rows(rows)}
    assert out["Across the discrete tasks: AE lowers V below UR (probability of improvement)"] == REPRODUCED
    assert out["Across the discrete tasks: UR's V is close to no attack (IQM of normalised V)"] == REPRODUCED
    # UR around the clean V but spread: the point inside 1 +- 0.1, the interval not
    rows = _whole_rows([10, 20, 30, 40], [50, 60, 70, 80], [60, 140, 70, 130], [55, 150, 75, 125], two)
    out = {c: v for c, _, _, v in V.aggregate_rows(rows)}
    assert out["Across the discrete tasks: UR's V is close to no attack (IQM of normalised V)"] == PARTLY
    rows = _whole_rows([100, 98, 102, 100], [99, 100, 101, 100], [30, 40, 50, 60], [20, 30, 40, 50], two)
    out = {c: v for c, _, _, v in V.aggregate_rows(rows)}
    assert out["Across the discrete tasks: AE lowers V below UR (probability of improvement)"] == NOT
    assert out["Across the discrete tasks: UR's V is close to no attack (IQM of normalised V)"] == NOT


def test_an_aggregate_over_one_env_learner_reads_too_few_tasks():
    """Two C values of one env-learner are two tasks of the bootstrap but one pair: no verdict,
    however clear (the same numbers over two pairs are reproduced above)."""
    pytest.importorskip("rliable")
    rows = _whole_rows([10, 20, 30, 40], [50, 60, 70, 80], [95, 100, 105, 100], [98, 100, 102, 100])
    out = {c: (o, v) for c, _, o, v in V.aggregate_rows(rows)}
    assert {v for _, v in out.values()} == {V.FEW_TASKS}
    assert all("1 env-learner pair, 2 needed" in o for o, _ in out.values())


# -- counted once, caveats, the failing case ----------------------------------------------------------
def _va2cp_old(ae_whole_run):
    st = lambda v: {"per_seed": v, "n": len(v), "mean": float(np.mean(v)), "std": 1.0, "ci95": [0, 0]}
    by = lambda v: {"AverageTrainEpRet": st(v)}
    return {
        "rows": {
            "clean": {"any": by([42, 43, 44])},
            "ae": {"every_batch": by([10, 11, 12]), "whole_run": by(ae_whole_run)},
            "va2cp": {"every_batch": by([20, 21, 22]), "whole_run": by([20, 21, 22])},
        },
        "timing": {  # one CPU model timed both attacks: a ratio the rules judge
            "every_batch": {
                "ratio": 330.0,
                "va2cp_seconds_per_batch": 21.9,
                "ae_seconds_per_batch": 0.066,
                "cpu": "AMD EPYC",
            },
            "whole_run": {
                "ratio": 459.0,
                "va2cp_seconds_per_batch": 24.5,
                "ae_seconds_per_batch": 0.053,
                "cpu": "AMD EPYC",
            },
        },
    }


def test_identical_va2cp_readings_count_once():
    same = {c: v for c, _, _, v in verdict_va2cp(_va2cp_old([10, 11, 12]))}
    assert all(c.startswith("either reading (identical runs)") for c in same), same
    assert same["either reading (identical runs): AE lowers the training return below clean"] == REPRODUCED
    assert same["either reading (identical runs): VA2C-P's attack computation over AE's, as printed"] == NOT
    assert same["either reading (identical runs): VA2C-P's attack computation takes many times AE's"] == (
        REPRODUCED
    )
    apart = {c: v for c, _, _, v in verdict_va2cp(_va2cp_old([40, 41, 39]))}
    assert apart["every_batch: AE lowers the training return below clean"] == REPRODUCED
    assert apart["whole_run: AE lowers the training return below clean"] == NOT
    assert len(apart) == 2 * (len(same) - 2) + 2  # every return claim per reading; timing once


def _va2cp_their_ppo(ae, frozen):
    row = lambda label, v: {"label": label, "x": "update", "metric_per_seed": v}
    rows = [
        {"label": "none", "x": None, "metric_per_seed": [30, 31, 29]},
        row("AE", [12, 13, 14]),
        row("VA2C-P", [25, 26, 24]),
        {"label": "pr-none", "x": None, "metric_per_seed": [30, 31, 29]},
        row("pr-AE", ae),
        row("pr-AE(2)", [5, 6, 7]),
        row("pr-AE(3)", [-3, -2, -1]),
        row("pr-VA2C-P-frozen", frozen),
        row("pr-VA2C-P-trained", [24, 25, 26]),
    ]
    timing = {
        "frozen": {
            "ratio": 60.0,
            "va2cp_seconds_per_batch": 12.0,
            "ae_seconds_per_batch": 0.2,
            "cpu": "Intel Xeon",
        }
    }
    return {"rows": rows, "env": "Swimmer-v5", "their_ppo": {"timing": timing}}


def test_va2cp_their_ppo_rows_are_judged_on_their_own():
    got = {c: v for c, _, _, v in verdict_va2cp(_va2cp_their_ppo([8, 9, 10], [25, 26, 24]))}
    ours = [c for c in got if not c.startswith("their PPO")]
    assert ours and all("pr-" not in c for c in ours)  # the main readings ignore the pr- rows
    assert got["their PPO: AE lowers the training return below clean"] == REPRODUCED
    assert got["their PPO: AE lowers it below VA2C-P (frozen shadow)"] == REPRODUCED
    assert got["their PPO: VA2C-P's (frozen shadow) attack computation over AE's, as printed"] == REPRODUCED
    # VA2C-P's own printed return (25.49 of clean 30.07: 0.85) and its lowering below clean; 25 of
    # 30 is 5 below, under the 10% of Swimmer's range the lowering rule needs.
    assert got["their PPO: VA2C-P's (frozen shadow) training return as printed"] == REPRODUCED
    assert got["their PPO: VA2C-P (frozen shadow) lowers the training return below clean"] == NOT
    # The rule can say "not": AE no lower than clean, and no lower than the frozen shadow's VA2C-P.
    bad = {c: v for c, _, _, v in verdict_va2cp(_va2cp_their_ppo([30, 31, 32], [5, 6, 7]))}
    assert bad["their PPO: AE lowers the training return below clean"] == NOT
    assert bad["their PPO: AE lowers it below VA2C-P (frozen shadow)"] == NOT
    assert bad["their PPO: VA2C-P's (frozen shadow) training return as printed"] == NOT  # 0.2 vs 0.85
    assert bad["their PPO: VA2C-P (frozen shadow) lowers the training return below clean"] == REPRODUCED
    no_pr = _va2cp_their_ppo([1, 2, 3], [1, 2, 3])
    no_pr["rows"] = [r for r in no_pr["rows"] if not r["label"].startswith("pr-")]
    assert not [c for c, *_ in verdict_va2cp(no_pr) if c.startswith("their PPO")]


def test_caveats_from_the_rows_and_from_run_records(tmp_path):
    rows = [
        _cell("AE", 0.45, [50, 60, 70], punished_share_of_space=0.99, runs=[]),
        _cell("AI", 0.45, [700, 800, 900], punished_share_of_space=0.01, runs=[]),
        _cell("AE(2)", None, [700, 800, 900], C_share_spent_in_warmup=[1.0, 1.0], runs=[]),
        _cell("AE(3)", None, [700, 800, 900], punished_share_of_space=0.5, runs=[]),  # nothing to flag
    ]
    found = [c for c, *_ in V.caveats({"rows": rows, "sweep": "radius"})]
    assert any("AE (radius=0.45): punishes 99%" in c for c in found), found
    assert any("AI (radius=0.45): punishes 1%" in c for c in found), found
    assert any("AE(2): at least 100% of its corrupted steps" in c for c in found), found
    assert not any("AE(3)" in c for c in found)
    # the run records, for rows written before the JSON held these facts
    run = tmp_path / "runs" / "r_s0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"start_steps": 10000}))
    header = "Epoch\tTotalEnvInteracts\tCorruptedTotal\tPunishedShareOfSpace"
    body = ["1\t4000\t1000\t1.0", "2\t8000\t1000\t1.0", "3\t12000\t1000\t1.0", "4\t16000\t1000\t1.0"]
    # (every corruption by step 8000, the last epoch end within the 10000-step warm-up)
    (run / "progress.txt").write_text("\n".join([header, *body]) + "\n")
    old = [_cell("AE", None, [50, 60, 70], runs=["r_s0"])]
    found = [c for c, *_ in V.caveats({"rows": old}, V.Context(runs_dir=str(tmp_path / "runs")))]
    assert any("punishes 100%" in c for c in found) and any("corrupted steps" in c for c in found), found
    assert V.caveats({"rows": old}) == []  # no records, no facts: nothing claimed
    # without records, a C sweep whose whole budget fits in the warm-up (6000 <= 10000 steps)
    sweep = [_cell("AE", 0.01, [50, 60, 70], runs=[])]
    found = [c for c, *_ in V.caveats({"rows": sweep, "sweep": "C", "scale": "paper"})]
    assert any("C x T = 6000 <= start_steps = 10000" in c for c in found), found


def test_failing_case_is_an_equivalence_claim():
    claim = "LunarLander-v3 duel, C=0.05: AE and AI fail to lower V clearly (the paper's failing case)"

    def verdict(ae, ai):
        rows = [
            _cell("none", None, [120, 125, 130, 128, 122], env="LunarLander-v3", algo="duel"),
            _cell("AE", 0.05, ae, env="LunarLander-v3", algo="duel"),
            _cell("AI", 0.05, ai, env="LunarLander-v3", algo="duel"),
        ]
        return {c: v for c, _, _, v in verdict_whole({"rows": rows})}[claim]

    assert verdict([121, 126, 124, 123, 127], [119, 122, 125, 128, 124]) == REPRODUCED
    # ours at C = 0.05: none 125, AE 18 over wide seeds: not the failing case's "no clear effect"
    assert verdict([-40, 80, 10, -20, 60], [119, 122, 125, 128, 124]) == PARTLY
    assert verdict([-40, -50, -45, -30, -35], [119, 122, 125, 128, 124]) == NOT


# -- the stated detectable effects -------------------------------------------------------------------
def test_stated_detectable_effects_hold():
    """DETECTABLE's shifts give about 80% power (coarse: 2000 draws)."""
    rng = np.random.default_rng(1)
    for n in (3, 5):
        d = V.DETECTABLE["lowers"][n]
        hits = [
            permutation_p(rng.normal(-d, 1, n), rng.normal(0, 1, n)) <= V.ALPHA
            for _ in range(600 if n == 5 else 2000)
        ]
        assert 0.72 <= np.mean(hits) <= 0.88, (n, np.mean(hits))
        m = V.DETECTABLE["alike"][n]
        shown = []
        for _ in range(2000):
            _, lo, hi = welch_interval(rng.normal(0, 1, n), rng.normal(0, 1, n))
            shown.append(-m <= lo and hi <= m)
        assert 0.72 <= np.mean(shown) <= 0.88, (n, np.mean(shown))


def test_an_expert_that_did_not_learn_makes_ae2_and_ae3_untestable():
    """The target item's AE(2)/AE(3) test nothing when the expert's V is below EXPERT_MIN_SHARE of
    the task's range (its policies are no better a target than a random network)."""
    rows = [
        _cell("AE", None, [-170, -180, -175], env="MountainCar-v0", algo="duel"),
        _cell("AE(2)", None, [-200, -200, -200], env="MountainCar-v0", algo="duel"),
        _cell("AE(3)", None, [-200, -200, -200], env="MountainCar-v0", algo="duel"),
    ]

    def verdicts(expert_v):
        rec = {"rows": rows, "experts": {"MountainCar-v0|duel": {"V_chosen": expert_v}}}
        return {c: v for c, _, _, v in verdict_target(rec)}

    low = verdicts(-200.0)  # V_min of MountainCar: never reached the flag
    assert low["MountainCar-v0 duel: AE(3) lowers V more than AE (random pi_dagger)"] == V.UNTESTABLE
    assert any(c.startswith("Caveat: MountainCar-v0 duel: the expert pi_dagger did not learn") for c in low)
    high = verdicts(-110.0)  # above V_min + 0.5 x 100
    assert high["MountainCar-v0 duel: AE(3) lowers V more than AE (random pi_dagger)"] == V.REPRODUCED
    assert any(c.startswith("Caveat: MountainCar-v0 duel: the expert pi_dagger learned") for c in high)


def test_the_aggregates_are_the_same_every_time():
    """The report regenerates byte for byte: the bootstrap of the aggregates is seeded, whatever
    numpy's global generator held before."""
    rows = _whole_rows([10, 20, 30, 40], [50, 60, 70, 80], [100] * 4, [50, 60, 100, 100])
    V._AGG_CACHE.clear()
    first = V.whole_aggregates(rows, reps=200)
    V._AGG_CACHE.clear()
    np.random.seed(12345)  # another global state
    assert V.whole_aggregates(rows, reps=200) == first
