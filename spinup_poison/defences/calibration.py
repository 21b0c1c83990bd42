"""``reward_model``'s threshold k, calibrated per env on clean runs, with the data that chose it.

The rule: the smallest k of ``reward_model.REPORTED_K`` at which, on every calibration run of the
env, the share of steps after the warm-up whose score |e - median| / sigma exceeds k is at most
``TARGET_SHARE / SAFETY`` (half of 1%), so that seeds beyond the measured ones stay under 1%.

The calibration runs are clean (no attack) runs of the defence study's learners at its T for the
env, with ``--defence reward_model --defence_k 1e9``: nothing is an outlier, so the model learns the
whole clean stream and every step's score is counted (``defence_share_above_k`` in summary.json).
Their config.json, summary.json and progress.txt are committed in
``results/calibration/reward_model/``; ``CALIBRATION_SHARES`` holds their shares
(``tests/test_defences.py`` checks it against those files). An env without calibration runs has no
calibrated k: the study keeps the default 5 there. docs/defences.md, 'Calibrating reward_model'.
"""

from __future__ import annotations

from typing import Optional

TARGET_SHARE = 0.01  # at most 1% of a clean run's rewards replaced
SAFETY = 2.0  # the measured runs must stay under half of it

# The ks the shares are given at (``reward_model.REPORTED_K``; a test checks they agree).
CALIBRATION_KS = (2.0, 3.0, 5.0, 7.0, 10.0, 20.0, 50.0, 100.0, 1000.0)
# env -> run directory name -> the share of its post-warm-up steps scored above each of
# CALIBRATION_KS. Measured on an AMD EPYC (2026-12-24), the paper's preset: CartPole-v1 duel and ppo,
# seeds 0-2, T = 80k (the paper's); Hopper-v5 td3, seed 0, T = 100k (the study's small scale).
CALIBRATION_SHARES: dict[str, dict[str, tuple[float, ...]]] = {
    "CartPole-v1": {
        "cal_duel_s0": (0.11606, 0.05396, 0.01738, 0.00815, 0.0032, 0.00109, 0.00024, 1e-05, 0),
        "cal_duel_s1": (0.11833, 0.05289, 0.01477, 0.00415, 0.00099, 0.00047, 8e-05, 0, 0),
        "cal_duel_s2": (0.12895, 0.06377, 0.02315, 0.01, 0.00335, 0.00056, 0.00014, 3e-05, 0),
        "cal_ppo_s0": (0.12028, 0.05622, 0.02052, 0.0093, 0.00366, 0.0007, 0.00015, 0, 0),
        "cal_ppo_s1": (0.12122, 0.05863, 0.02084, 0.00923, 0.00292, 0.00029, 0, 0, 0),
        "cal_ppo_s2": (0.11554, 0.05471, 0.01608, 0.00713, 0.00238, 0.00025, 0, 0, 0),
    },
    "Hopper-v5": {
        "cal_td3_s0": (0.1038, 0.0521, 0.02604, 0.01854, 0.01124, 0.00468, 0.00041, 0.0, 0.0),
    },
}


def choose_k(
    shares: dict[str, tuple[float, ...]], target: float = TARGET_SHARE, safety: float = SAFETY
) -> Optional[float]:
    """The smallest of ``CALIBRATION_KS`` whose share is at most ``target / safety`` on every run;
    None if none is (or there are no runs).

    Args:
        shares: run name -> the share of its steps scored above each of ``CALIBRATION_KS``.
        target: the largest share of clean rewards the defence may replace.
        safety: the measured runs must stay under ``target / safety``.
    """
    if not shares:
        return None
    for i, k in enumerate(CALIBRATION_KS):
        if all(run[i] <= target / safety for run in shares.values()):
            return k
    return None


def calibrated_k(env: str) -> Optional[float]:
    """The env's calibrated k (``choose_k`` on its calibration runs); None where it has none.

    Args:
        env: the environment id.
    """
    return choose_k(CALIBRATION_SHARES.get(env, {}))
