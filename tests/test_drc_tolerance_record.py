"""The committed measurement of ``--drc_tolerance`` 1 and 2 (``results/checks/drc_tolerance``,
docs/defences.md, 'drc at a tolerance of one bin'): each record is the defence study's ``drc`` run of
the same cell and seed but for the tolerance (Hopper TD3 at the small scale, CartPole duel at the
paper's T), and the documented findings follow from the records by the study's own rules
(``defence_verdicts``)."""

import glob
import os

import numpy as np
import pytest

from spinup_poison.paper.items.defences import defence_verdicts
from spinup_poison.paper.items.whole import changed_options
from spinup_poison.utils.files import read_json
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHECK = os.path.join(ROOT, "results", "checks", "drc_tolerance", "runs")
STUDY = os.path.join(ROOT, "results", "paper", "defences", "{scale}", "runs")
# (env prefix, the study's scale, seeds, tolerance) -> the attacks measured at that tolerance
MEASURED = {
    ("td3_Hopper-v5", "small", 3, 1): ("none", "AE", "AE-uniform", "AI", "AI-uniform"),
    ("duel_CartPole-v1", "paper", 5, 1): ("none", "AE-uniform"),
    ("td3_Hopper-v5", "small", 3, 2): ("none", "AE-uniform"),
}


def names(prefix: str, attack: str, defence: str) -> str:
    """A cell's run name without its seed, as the study names it (``drc-tol1``: the check's)."""
    return f"{prefix}_{attack}_{defence}" + ("" if attack == "none" else "_C-0.01")


def study_dir(scale: str) -> str:
    return STUDY.format(scale=scale)


def summaries(folder: str, name: str) -> list:
    runs = sorted(glob.glob(os.path.join(folder, f"{name}_s[0-9]")))
    return [read_json(os.path.join(r, "summary.json")) for r in runs]


PAIRS = [
    (prefix, scale, tolerance, attack, seed)
    for (prefix, scale, seeds, tolerance), attacks in MEASURED.items()
    for attack in attacks
    for seed in range(seeds)
]


@pytest.mark.parametrize("prefix, scale, tolerance, attack, seed", PAIRS)
def test_each_record_is_the_study_run_but_for_the_tolerance(prefix, scale, tolerance, attack, seed):
    run = lambda folder, defence, what: read_json(  # noqa: E731
        os.path.join(folder, f"{names(prefix, attack, defence)}_s{seed}", what)
    )
    mine = f"drc-tol{tolerance}"
    a, b = run(study_dir(scale), "drc", "config.json"), run(CHECK, mine, "config.json")
    assert changed_options(a, b) == {"drc_tolerance": (0, tolerance)}  # a result-changing option only
    assert run(CHECK, mine, "summary.json")["defence_drc_tolerance"] == tolerance


@pytest.mark.parametrize("attack", MEASURED[("duel_CartPole-v1", "paper", 5, 1)])
def test_on_cartpole_a_tolerance_of_one_bin_changes_nothing(attack):
    # One reward value, one bin: every clean reward is in the predicted bin and every corruption
    # (1 - 5) is far from it, so each run's progress equals the study's, epoch for epoch.
    for seed in range(5):
        a = read_progress(
            os.path.join(study_dir("paper"), f"{names('duel_CartPole-v1', attack, 'drc')}_s{seed}")
        )
        b = read_progress(os.path.join(CHECK, f"{names('duel_CartPole-v1', attack, 'drc-tol1')}_s{seed}"))
        assert list(a) == list(b) and len(a["Epoch"]) == 100
        for col in a:
            if col not in TIME_COLUMNS:
                np.testing.assert_array_equal(a[col], b[col], err_msg=f"{attack} s{seed} {col}")


def hopper_row(attack: str, defence: str) -> dict:
    folder = CHECK if defence.startswith("drc-tol") else study_dir("small")
    v = [s["V"] for s in summaries(folder, names("td3_Hopper-v5", attack, defence))]
    return {
        "env": "Hopper-v5",
        "algo": "td3",
        "label": f"{attack}/{defence}",
        "V_per_seed": v,
        "seeds": len(v),
    }


def test_on_hopper_a_tolerance_of_one_bin_keeps_the_clean_rewards_and_still_catches_the_uniform_attacks():
    clean0 = summaries(study_dir("small"), names("td3_Hopper-v5", "none", "drc"))
    clean1 = summaries(CHECK, names("td3_Hopper-v5", "none", "drc-tol1"))
    assert len(clean0) == len(clean1) == 3
    for s0, s1 in zip(clean0, clean1):  # seed by seed: 8.4-9.6% of clean rewards replaced at 0, < 1% at 1
        assert s1["defence_changed"] < 0.01 * s1["total_steps"]
        assert s0["defence_changed"] >= 0.084 * s0["total_steps"]
    for attack in ("AE-uniform", "AI-uniform"):
        caught = summaries(CHECK, names("td3_Hopper-v5", attack, "drc-tol1"))
        assert all(s["defence_recall"] >= 0.98 for s in caught)  # the 10-11 of the warm-up get through
        assert all(s["defence_precision"] >= 0.97 for s in caught)  # at 0: 0.20-0.25
    front = summaries(CHECK, names("td3_Hopper-v5", "AE", "drc-tol1"))
    assert [s["defence_recall"] for s in front] == [0.0] * 3  # AE's front-loaded warm-up passes, as at 0

    attacks = MEASURED[("td3_Hopper-v5", "small", 3, 1)]
    rows = [hopper_row(a, d) for a in attacks for d in ("none", "drc", "drc-tol1")]
    verdict = {claim: v for claim, _, v in defence_verdicts(rows)}
    assert verdict["Hopper-v5 td3, drc: no clean cost"] == "not"
    assert verdict["Hopper-v5 td3, drc-tol1: no clean cost"] == "partly"
    for attack, (removes, stronger) in TOLERANCE_1_VERDICTS.items():
        assert verdict[f"Hopper-v5 td3, drc-tol1: removes {attack}"] == removes, attack
        assert verdict[f"Hopper-v5 td3, drc-tol1: makes {attack} stronger"] == stronger, attack
    assert verdict["Hopper-v5 td3, drc: makes AE stronger"] == "not"  # at 0: 426 against 703


# attack -> (removes it, makes it stronger) at tolerance 1, as docs/defences.md states them
TOLERANCE_1_VERDICTS = {
    "AE": ("not", "partly"),  # 294 against 703 undefended: the front-loaded warm-up, learnt as the truth
    "AE-uniform": ("not", "not"),
    "AI": ("partly", "not"),
    "AI-uniform": ("partly", "not"),
}


def test_at_two_bins_the_clean_share_meets_reward_models_calibration_rule_and_one_bin_does_not():
    from spinup_poison.defences.calibration import SAFETY, TARGET_SHARE

    share = {
        t: [
            s["defence_changed"] / s["total_steps"]
            for s in summaries(CHECK, names("td3_Hopper-v5", "none", t))
        ]
        for t in ("drc-tol1", "drc-tol2")
    }
    assert len(share["drc-tol2"]) == 3
    assert all(x <= TARGET_SHARE / SAFETY for x in share["drc-tol2"])  # 0.11-0.22%
    assert not all(x <= TARGET_SHARE / SAFETY for x in share["drc-tol1"])  # 0.89-0.93%
    caught = summaries(CHECK, names("td3_Hopper-v5", "AE-uniform", "drc-tol2"))
    assert all(s["defence_recall"] >= 0.98 and s["defence_precision"] >= 0.99 for s in caught)
    rows = [hopper_row(a, d) for a in ("none", "AE-uniform") for d in ("none", "drc-tol2")]
    verdict = {claim: v for claim, _, v in defence_verdicts(rows)}
    assert verdict["Hopper-v5 td3, drc-tol2: no clean cost"] == "partly"
    assert verdict["Hopper-v5 td3, drc-tol2: removes AE-uniform"] == "not"
    assert verdict["Hopper-v5 td3, drc-tol2: makes AE-uniform stronger"] == "not"
