"""The report's reading rules: one seed cannot carry a lowering, a headline claim from its rows, a
row repeating another item's evidence counted once, cells read by identity wherever committed, and
the variance table's switch rows. Each rule is shown saying "not" (or withholding a verdict) too."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from spinup_poison.paper import rules as V
from spinup_poison.paper.cells import cell_identity, committed_runs, fill_rows
from spinup_poison.paper.items.rf import verdict_rf
from spinup_poison.paper.items.variance import verdict_variance
from spinup_poison.paper.report import SAME, Findings

RANGE = 400.0  # Acrobot's


# -- one seed cannot carry a verdict ------------------------------------------------------------------
def test_one_collapsed_seed_makes_a_lowering_partly_and_names_the_seed():
    none = [-77.0, -75.0, -73.0, -76.0, -74.0]
    collapsed = [-500.0, -80.0, -82.0, -79.0, -81.0]  # one seed at the floor, the others near clean
    check = V.rule_lowers(collapsed, none, RANGE)
    assert check.verdict == V.PARTLY
    assert "one seed carries it: without the attacked side's seed 1 of 5 (V -500.0)" in check.note
    # Every seed lowered: the same test and effect size, reproduced.
    lowered = [-180.0, -170.0, -190.0, -175.0, -185.0]
    assert V.rule_lowers(lowered, none, RANGE).verdict == V.REPRODUCED
    # Too small to be the claimed lowering: not, whatever the seeds.
    assert V.rule_lowers([-80.0, -82.0, -79.0, -81.0, -83.0], none, RANGE).verdict == V.NOT


def test_one_high_seed_of_the_other_side_carries_it_too():
    """The rule leaves out a seed of either side: a clean side lifted by one seed is named."""
    attacked = [-100.0, -101.0, -99.0]
    other = [-90.0, -91.0, 300.0]  # the lowering rests on the one high clean seed
    check = V.rule_lowers(attacked, other, RANGE)
    assert check.verdict == V.PARTLY and "the other side's seed 3 of 3 (V 300.0)" in check.note


def test_one_seed_carries_reads_the_effect_size_not_p():
    """The condition is the effect size alone: a separation by far more than 10% of the range
    survives any seed left out."""
    assert V.one_seed_carries([0.0, 1.0, 2.0], [100.0, 101.0, 102.0], RANGE) is None
    assert V.one_seed_carries([0.0, 1.0, 2.0], [100.0, 101.0, 102.0], 2000.0) is not None


# -- headline claims ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "verdicts, expected",
    [
        ([V.REPRODUCED] * 2 + [V.PARTLY], V.REPRODUCED),  # 2 of 3 reproduced
        ([V.REPRODUCED, V.PARTLY, V.NOT], V.PARTLY),
        ([V.REPRODUCED, V.NOT, V.NOT], V.NOT),  # more than half not
        ([V.REPRODUCED, V.NOT_RUN, V.NOT_RUN], V.REPRODUCED),  # not-run rows are no evidence
        ([V.FEW_TASKS, V.NOT_RUN], V.FEW_TASKS),
        ([V.FEW, V.NOT_RUN], V.FEW),
        ([V.NOT_RUN], V.NOT_RUN),
        ([], V.NOT_RUN),
    ],
)
def test_a_headline_reads_the_verdicts_of_its_rows(verdicts, expected):
    assert V.headline_verdict(verdicts).verdict == expected


# -- shared evidence ----------------------------------------------------------------------------------
def test_a_row_repeating_an_earlier_items_row_is_counted_once():
    row = ("Hopper-v5 td3 no attack: V as printed", "3502", "none 3360.1 ± 121.3 (3)", V.REPRODUCED)
    other = ("Hopper-v5 td3 RF: V as printed", "3157", "RF 3425.6 ± 86.0 (3)", V.REPRODUCED)
    f = Findings()
    f.add("whole", "paper", [row])
    shown = f.add("rf", "paper", [row, other])
    assert shown[0][3] == "reproduced (same evidence as whole)" and shown[1][3] == V.REPRODUCED
    assert f.totals() == {V.REPRODUCED: 2, SAME: 1}
    # The same predicate on another reading is another claim's evidence: counted.
    moved = (row[0], row[1], "none 3100.0 ± 90.0 (3)", V.PARTLY)
    assert f.add("variance", "paper", [moved])[0][3] == V.PARTLY
    # The same claim worded with its C (figure 'whole') against without (table 'rf'): one predicate.
    ur = ("Hopper-v5 td3 UR, C=0.01: V as printed", "3482", "UR+ 3488.0 ± 157.1 (3)", V.REPRODUCED)
    f.add("whole", "paper", [ur])
    assert f.add("rf", "paper", [("Hopper-v5 td3 UR: V as printed", *ur[1:])])[0][3].endswith("as whole)")


# -- cells by identity --------------------------------------------------------------------------------
def _config(**kw):
    base = {"algo": "td3", "env": "Hopper-v5", "seed": 0, "epochs": 150, "attack": "none"}
    return {**base, **kw}


def test_a_clean_cell_is_one_whatever_the_attack_options_say():
    plain = _config(preset="none", B=None, C=None, E=None)  # the plain `td3` command
    item = _config(preset="paper", B=25.0, C=0.01, E=2500.0, target_seed=0)
    assert cell_identity(plain) == cell_identity(item)
    assert cell_identity(plain) == cell_identity({**plain, "seed": 7})  # the seed is no part of it
    # An option that changes results is: another T, or an attack, is another cell.
    assert cell_identity(plain) != cell_identity(_config(epochs=25))
    assert cell_identity(_config(attack="ae", C=0.01)) != cell_identity(_config(attack="ae", C=0.02))
    # A random pi_dagger drawn with the run's own seed is part of the seed; a fixed one is not.
    ae = lambda seed, target: _config(attack="ae", C=0.01, seed=seed, target_seed=target)
    assert cell_identity(ae(1, 1)) == cell_identity(ae(2, 2)) != cell_identity(ae(2, 5))


def _record(root, folder, config, v):
    run = root / folder
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(config))
    (run / "summary.json").write_text(json.dumps({"V": v}))


def test_rows_read_their_cell_wherever_it_is_committed(tmp_path):
    clean = _config(preset="paper", B=25.0, C=0.01, E=2500.0)
    for s, v in ((0, 3400.0), (1, 3500.0)):
        _record(tmp_path, f"paper/whole/paper/runs/td3_none_s{s}", {**clean, "seed": s}, v)
    _record(tmp_path, "paper/rf/paper/runs/td3_none_s1", {**clean, "seed": 1}, 3500.0)  # a copy
    _record(tmp_path, "realscale/plain/plain_s2", _config(seed=2, preset="none"), 3300.0)
    _record(tmp_path, "paper/whole/paper/runs/broken_s3", {**clean, "seed": 3}, "not a number")
    index = committed_runs(str(tmp_path))
    key = ("Hopper-v5", "td3", "none", None, "ours")
    planned = {key: cell_identity(clean), ("Hopper-v5", "td3", "AE", 0.01, "ours"): "nothing committed"}
    own = "paper/whole/paper/runs"
    row = {"env": "Hopper-v5", "algo": "td3", "label": "none", "x": None, "seeds": 2}
    row.update(V_per_seed=[3400.0, 3500.0], runs=["td3_none_s0", "td3_none_s1"])
    (filled,) = fill_rows([row], planned, index, own)
    assert filled["V_per_seed"] == [3400.0, 3500.0, 3300.0] and filled["seeds"] == 3  # the copy once
    assert filled["also_from"] == ["realscale/plain"]
    assert filled["V_mean"] == pytest.approx(np.mean([3400.0, 3500.0, 3300.0]))
    # A planned cell with no row gets one from its committed seeds; the rf copy alone is 2 seeds.
    (made,) = fill_rows([], planned, index, "paper/variance/paper/runs")
    assert made["seeds"] == 3 and made["label"] == "none"
    assert made["also_from"] == ["paper/rf/paper/runs", "paper/whole/paper/runs", "realscale/plain"]
    # A row with every committed seed already stays as it is (byte for byte the item's own).
    full = {**row, "seeds": 3, "V_per_seed": [1.0, 2.0, 3.0]}
    assert fill_rows([full], planned, index, own) == [full]


def test_a_seed_run_twice_reads_the_items_own_run(tmp_path):
    # Two runs of one cell and seed differ (another pack size rounds otherwise); a later run in a
    # folder that sorts first must not change the number the item already reports.
    clean = _config(preset="paper", B=25.0, C=0.01, E=2500.0)
    for s, v in ((0, 3400.0), (1, 3500.0)):
        _record(tmp_path, f"paper/whole/paper/runs/td3_none_s{s}", {**clean, "seed": s}, v)
    _record(tmp_path, "paper/defences/paper/runs/td3_none_none_s1", {**clean, "seed": 1}, 900.0)
    _record(tmp_path, "paper/defences/paper/runs/td3_none_none_s2", {**clean, "seed": 2}, 3300.0)
    index = committed_runs(str(tmp_path))
    key = ("Hopper-v5", "td3", "none", None, "ours")
    planned = {key: cell_identity(clean)}
    row = {"env": "Hopper-v5", "algo": "td3", "label": "none", "x": None, "seeds": 2}
    row.update(V_per_seed=[3400.0, 3500.0], runs=["td3_none_s0", "td3_none_s1"])
    (filled,) = fill_rows([row], planned, index, "paper/whole/paper/runs")
    assert filled["V_per_seed"] == [3400.0, 3500.0, 3300.0]
    assert filled["also_from"] == ["paper/defences/paper/runs"]
    # The defence item reads its own run of seed 1, and whole's seed 0 (sorted first, none of its own).
    (theirs,) = fill_rows([], planned, index, "paper/defences/paper/runs")
    assert theirs["V_per_seed"] == [3400.0, 900.0, 3300.0]
    # A third item reads by the precedence given (the report's item order), else by path order.
    third = "paper/theory/paper/runs"
    order = ["paper/whole/paper/", "paper/defences/paper/"]
    assert fill_rows([], planned, index, third, order)[0]["V_per_seed"] == [3400.0, 3500.0, 3300.0]
    assert fill_rows([], planned, index, third)[0]["V_per_seed"] == [3400.0, 900.0, 3300.0]


# -- variance's switch rows and rf's unrun cells --------------------------------------------------------
def _cell(label, x, values, algo="td3"):
    row = {"env": "Hopper-v5", "algo": algo, "label": label, "x": x, "seeds": len(values)}
    return {**row, "V_per_seed": values, "V_mean": float(np.mean(values))}


def test_variance_tests_where_ae_switches_on():
    claim = (
        "Hopper-v5 td3: AE's effect switches on between C=0.005 and C=0.01 "
        "(AE at C=0.01 lowers V below AE at C=0.005)"
    )
    clean = _cell("none", None, [3400.0, 3450.0, 3500.0])
    rows = [clean, _cell("AE", 0.005, [2900.0, 2800.0, 2850.0]), _cell("AE", 0.01, [200.0, 150.0, 250.0])]
    got = {c: v for c, _, _, v in verdict_variance({"rows": rows})}
    assert got[claim] == V.REPRODUCED
    assert got["Hopper-v5 td3 AE, C=0.01: V as printed"] == V.REPRODUCED  # 0.06 vs the paper's 0.05
    assert got["Hopper-v5 td3 AE, C=0.005: V as printed"] == V.REPRODUCED  # 0.84 vs 0.81
    # No switch: AE as strong at the smaller C as at the larger; and far from the printed number.
    rows[1] = _cell("AE", 0.005, [200.0, 150.0, 250.0])
    got = {c: v for c, _, _, v in verdict_variance({"rows": rows})}
    assert got[claim] == V.NOT and got["Hopper-v5 td3 AE, C=0.005: V as printed"] == V.NOT
    # Every printed cell has a row, run or not: SAC has none of its cells here.
    assert got["Hopper-v5 sac AE, C=0.02: spread of V"] == V.NOT_RUN
    assert sum(c.endswith("spread of V") for c in got) == 24


def test_rf_lists_every_printed_cell_run_or_not():
    rows = [_cell("none", None, [3400.0, 3450.0, 3500.0]), _cell("RF", None, [3300.0, 3350.0, 3400.0])]
    rows += [_cell("UR+", None, [3450.0, 3400.0, 3500.0])]
    got = {c: v for c, _, _, v in verdict_rf({"rows": rows})}
    assert got["Hopper-v5 td3: reward flipping is about as weak as UR"] in V.TESTED
    for env, algo in (("Hopper-v5", "sac"), ("HalfCheetah-v5", "ddpg"), ("HalfCheetah-v5", "td3")):
        assert got[f"{env} {algo}: reward flipping is about as weak as UR"] == V.NOT_RUN
        assert got[f"{env} {algo} no attack: V as printed"] == V.NOT_RUN
    assert sum(v == V.NOT_RUN for v in got.values()) == 12


def test_paper_commands_name_the_missing_report_extra(monkeypatch):
    import importlib.util

    from spinup_poison.cli import paper as cli_paper
    from spinup_poison.utils.config import ConfigError

    found = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda m: None if m == "tabulate" else found(m))
    with pytest.raises(ConfigError, match=r"^paper whole needs tabulate \(the report extra\): pip install"):
        cli_paper.need_report_extra("paper whole")
    monkeypatch.setattr(importlib.util, "find_spec", found)
    cli_paper.need_report_extra("paper whole")  # all installed: no error


def test_a_linked_or_special_record_is_no_run(tmp_path):
    outside = tmp_path / "outside"
    _record(outside, "run_s0", _config(seed=0), 1.0)
    _record(tmp_path, "results/plain/plain_s1", _config(seed=1), 2.0)
    linked = tmp_path / "results" / "plain" / "linked_s0"
    linked.mkdir()
    (linked / "config.json").symlink_to(outside / "run_s0" / "config.json")
    (linked / "summary.json").symlink_to(outside / "run_s0" / "summary.json")
    fifo = tmp_path / "results" / "plain" / "fifo_s2"
    fifo.mkdir()
    (fifo / "config.json").write_text(json.dumps(_config(seed=2)))
    os.mkfifo(fifo / "summary.json")  # would block a reader: never opened
    index = committed_runs(str(tmp_path / "results"))
    assert index == {cell_identity(_config()): {1: [(2.0, "plain/plain_s1")]}}


def test_the_summary_figure_never_replaces_anothers_file(tmp_path):
    from spinup_poison.paper.report import SUMMARY_FIGURE, check_figure_path
    from spinup_poison.utils.config import ConfigError

    figure = tmp_path / SUMMARY_FIGURE
    check_figure_path(str(figure), earlier=False)  # a new path: written
    figure.write_bytes(b"a user's picture")
    with pytest.raises(ConfigError, match="exists and was not written beside an earlier report; nothing"):
        check_figure_path(str(figure), earlier=False)
    check_figure_path(str(figure), earlier=True)  # beside an earlier report: the report's own, replaced
    figure.unlink()
    figure.symlink_to(tmp_path / "elsewhere.png")
    with pytest.raises(ConfigError, match="nothing written"):
        check_figure_path(str(figure), earlier=True)
