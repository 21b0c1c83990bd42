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
        "Reward defence: none, clip, reward_model, trimmed_td, or one registered by an imported module "
        "(docs/defences.md). It sees each transition after the attacker, never the true reward.",
        "def",
    )
    reward_low: Optional[float] = opt(
        None,
        "clip: the lowest per-step reward kept; none = the env's declared bound (attacks/presets.py, "
        "REWARD_BOUNDS).",
        "rlo",
    )
    reward_high: Optional[float] = opt(
        None,
        "clip: the highest per-step reward kept; none = the env's declared bound.",
        "rhi",
    )
    defence_k: float = opt(
        5.0,
        "reward_model: a reward farther than k robust deviations (1.4826 x the MAD of recent "
        "residuals) from the model's prediction is an outlier.",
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
        "trimmed_td: the critic loss ignores this largest fraction of absolute TD errors in each "
        "minibatch (per pack member and per critic); 0 = no trimming.",
        "tq",
        at_least=0.0,
        below=1.0,
    )
