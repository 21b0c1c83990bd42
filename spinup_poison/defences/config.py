"""``DefenceConfig``: the reward defence's options, shared by every learner (``RunConfig`` includes
them). Members of a pack share one defence configuration: these options are part of ``pack_key``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from spinup_poison.utils.config import opt


@dataclass
class DefenceConfig:
    """Options of the reward defence (docs/defences.md). An option of another defence than the one
    chosen is ignored, so one grid may compare defences."""

    defence: str = opt(
        "none",
        "Reward defence: none, clip, reward_model, trimmed_td, drc, or one registered by an imported module "
        "(docs/defences.md). It sees each transition after the attacker, never the true reward.",
        "def",
    )
    reward_low: Optional[float] = opt(
        None,
        "clip: the lowest per-step reward kept; none = the env's declared bound (attacks/presets.py, "
        "REWARD_BOUNDS). drc: the low end of its bins; none = the declared bound widened to the "
        "warm-up's rewards.",
        "rlo",
    )
    reward_high: Optional[float] = opt(
        None,
        "clip: the highest per-step reward kept; none = the env's declared bound. drc: the high end "
        "of its bins; none = the declared bound widened to the warm-up's rewards.",
        "rhi",
    )
    defence_k: float = opt(
        5.0,
        "reward_model: a reward farther than k robust deviations (1.4826 x the MAD of recent "
        "residuals) from the model's prediction is an outlier. Calibrated so that at most 1% of clean "
        "rewards are replaced: CartPole-v1 10, Hopper-v5 20 (defences/calibration.py; the defence "
        "study uses them).",
        "dk",
        above=0.0,
    )
    defence_action: str = opt(
        "replace",
        "reward_model: what happens to an outlier: replace = the learner stores the model's "
        "prediction; drop = the transition is not stored (off-policy learners only).",
        "dact",
        choices=("replace", "drop"),
    )
    defence_warmup: int = opt(
        1000,
        "reward_model: steps during which the model only learns (every reward is accepted as it is).",
        "dwu",
        at_least=0,
    )
    defence_window: int = opt(
        10000,
        "reward_model: the model is fitted on the last this many accepted (s, a, r) (a FIFO window).",
        "dwin",
        at_least=1,
    )
    defence_fit_every: int = opt(
        50,
        "reward_model: a few Adam steps on minibatches of the window every this many steps.",
        "dfe",
        at_least=1,
    )
    trim_q: float = opt(
        0.1,
        "trimmed_td: the critic loss ignores at most this largest fraction of absolute TD errors in "
        "each minibatch (per pack member and per critic; which ones: --trim_by); 0 = no trimming.",
        "tq",
        at_least=0.0,
        below=1.0,
    )
    trim_by: str = opt(
        "robust",
        "trimmed_td: which TD errors are left out. robust = within terminal and non-terminal "
        "transitions separately, those beyond median + trim_k robust deviations (1.4826 x MAD) of "
        "their kind, at most floor(trim_q B); kind = the floor(trim_q n) largest of each kind's n; "
        "batch = the floor(trim_q B) largest of the minibatch (trims CartPole's terminal "
        "transitions: docs/defences.md).",
        "tby",
        choices=("robust", "kind", "batch"),
    )
    trim_k: float = opt(
        3.0,
        "trimmed_td with --trim_by robust: an error farther than k robust deviations above the "
        "median of its kind is left out.",
        "tk",
        above=0.0,
    )
    drc_bins: int = opt(
        20,
        "drc: the number K of equal reward bins its classifier predicts over (docs/defences.md, 'drc').",
        "drcb",
        at_least=2,
    )
    drc_warmup: int = opt(
        1000,
        "drc: steps whose rewards are stored as observed while the classifier only collects them; "
        "its bins are fixed when they end.",
        "drcw",
        at_least=0,
    )
    drc_fit_every: int = opt(
        50,
        "drc: a few Adam steps of the classifier on minibatches of its window every this many steps.",
        "drcf",
        at_least=1,
    )
    drc_lr: float = opt(
        1e-3,
        "drc: the classifier's Adam learning rate.",
        "drcl",
        above=0.0,
    )
    drc_tolerance: int = opt(
        0,
        "drc: a reward is kept when its bin is at most this many bins from the classifier's most "
        "likely one, else replaced; 0 = only that bin (1 keeps a continuous reward predicted just "
        "across a bin edge: docs/defences.md, 'drc').",
        "drct",
        at_least=0,
    )
