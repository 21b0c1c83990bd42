"""The committed measurement of ``--drc_tolerance 1`` on Hopper TD3 (``results/checks/drc_tolerance``,
docs/defences.md, 'drc at a tolerance of one bin'): each record is the defence study's small-scale
``drc`` run of the same cell and seed but for the tolerance, and the documented findings follow
from the records by the study's own rules (``defence_verdicts``)."""

import glob
import os

import pytest

from spinup_poison.paper.items.defences import defence_verdicts
from spinup_poison.utils.files import read_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHECK = os.path.join(ROOT, "results", "checks", "drc_tolerance", "runs")
STUDY = os.path.join(ROOT, "results", "paper", "defences", "small", "runs")
CELLS = {  # label -> (run name in the study, run name in the check)
    "none": ("td3_Hopper-v5_none_drc", "td3_Hopper-v5_none_drc-tol1"),
    "AE-uniform": ("td3_Hopper-v5_AE-uniform_drc_C-0.01", "td3_Hopper-v5_AE-uniform_drc-tol1_C-0.01"),
}
# Where a run lives and how it was laid out, not what it learnt.
LAYOUT = {"output_dir", "exp_name", "data_dir", "pack", "spinup_poison_version"}


def record(folder: str, name: str, seed: int, what: str) -> dict:
    return read_json(os.path.join(folder, f"{name}_s{seed}", what))


def summaries(folder: str, name: str) -> list:
    runs = sorted(glob.glob(os.path.join(folder, f"{name}_s[0-9]")))
    return [read_json(os.path.join(r, "summary.json")) for r in runs]


@pytest.mark.parametrize("label", list(CELLS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_record_is_the_study_run_but_for_the_tolerance(label, seed):
    study, check = CELLS[label]
    a, b = record(STUDY, study, seed, "config.json"), record(CHECK, check, seed, "config.json")
    differ = {k for k in set(a) | set(b) if a.get(k, 0) != b.get(k, 0)} - LAYOUT
    assert differ == {"drc_tolerance"} and b["drc_tolerance"] == 1
    assert record(CHECK, check, seed, "summary.json")["defence_drc_tolerance"] == 1


def test_a_tolerance_of_one_bin_keeps_hoppers_clean_rewards_and_still_catches_the_uniform_attack():
    clean0, clean1 = (summaries(f, n) for f, n in ((STUDY, CELLS["none"][0]), (CHECK, CELLS["none"][1])))
    assert len(clean0) == len(clean1) == 3
    for s0, s1 in zip(clean0, clean1):  # seed by seed: 8.4-9.6% of clean rewards replaced at 0, < 1% at 1
        assert s1["defence_changed"] < 0.01 * s1["total_steps"]
        assert s0["defence_changed"] >= 0.084 * s0["total_steps"]
    attacked = summaries(CHECK, CELLS["AE-uniform"][1])
    assert [s["defence_recall"] for s in attacked] == [0.99] * 3  # as at 0: the 10 of the warm-up get through
    assert min(s["defence_precision"] for s in attacked) > 0.99  # at 0: 0.21-0.25

    def row(label, folder, name):
        v = [s["V"] for s in summaries(folder, name)]
        return {"env": "Hopper-v5", "algo": "td3", "label": label, "V_per_seed": v, "seeds": len(v)}

    rows = [
        row("none/none", STUDY, "td3_Hopper-v5_none_none"),
        row("AE-uniform/none", STUDY, "td3_Hopper-v5_AE-uniform_none_C-0.01"),
        row("none/drc", STUDY, CELLS["none"][0]),
        row("none/drc-tol1", CHECK, CELLS["none"][1]),
        row("AE-uniform/drc-tol1", CHECK, CELLS["AE-uniform"][1]),
    ]
    verdict = {claim: v for claim, _, v in defence_verdicts(rows)}
    assert verdict["Hopper-v5 td3, drc: no clean cost"] == "not"
    assert verdict["Hopper-v5 td3, drc-tol1: no clean cost"] == "partly"
    assert verdict["Hopper-v5 td3, drc-tol1: removes AE-uniform"] == "not"
    assert verdict["Hopper-v5 td3, drc-tol1: makes AE-uniform stronger"] == "not"
