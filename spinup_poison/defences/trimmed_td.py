"""``--defence trimmed_td``: a learner-side defence. Every off-policy learner's critic loss leaves
out the largest ``--trim_q`` fraction of absolute TD errors of each minibatch (per pack member and
per critic: floor(q B) of B), and averages the squared (or Huber) errors of the rest.

Assumption: a corrupted reward makes its transition's TD error one of the largest of a minibatch,
while the learner's own large errors (new states, a moving target) are few. It changes no reward,
so its precision and recall are nan; the loop logs instead which share of the trimmed errors
belonged to corrupted transitions (``DefenceTrimmedCorrupt``), beside that share among all sampled
ones (``DefenceSampledCorrupt``): trimming that finds corruptions beats the second.
"""

from __future__ import annotations

import torch

from spinup_poison.defences.base import RewardFilter
from spinup_poison.defences.registry import DefenceContext, DefenceEntry, register_defence
from spinup_poison.utils.config import ConfigError


def trim_count(batch_size: int, trim_q: float) -> int:
    """How many of a minibatch's TD errors are left out: floor(q B) (at most B - 1, since q < 1)."""
    return int(trim_q * batch_size)


def kept(abs_err: torch.Tensor, trim_q: float) -> torch.Tensor:
    """A float mask of ``abs_err``'s shape (..., B), 0 at the ``trim_count`` largest entries of each
    row (ties broken by ``topk``), 1 elsewhere.

    Args:
        abs_err: absolute TD errors, the minibatch on the last axis (no gradient needed).
        trim_q: the fraction to leave out, in [0, 1).
    """
    n = trim_count(abs_err.shape[-1], trim_q)
    keep = torch.ones_like(abs_err)
    if n > 0:
        keep.scatter_(-1, abs_err.topk(n, dim=-1).indices, 0.0)
    return keep


def check(cfg, context: DefenceContext) -> None:
    if context.on_policy:
        raise ConfigError(
            "--defence trimmed_td trims the TD errors of an off-policy critic's minibatches; ppo has "
            "none: use clip or reward_model"
        )


register_defence(
    DefenceEntry(
        name="trimmed_td",
        summary="the critic loss leaves out the largest --trim_q share of absolute TD errors (off-policy)",
        build=lambda cfg, parts: RewardFilter(),
        filters_rewards=False,
        trims_td=True,
        check=check,
        options=("trim_q",),
    )
)
