"""DDPG (Lillicrap et al. 2016), with Spinning Up's semantics and defaults.

A deterministic actor mu(s) = act_limit * tanh(MLP(s)) and one critic Q(s, a)
(``actor_critic.DeterministicAgent`` builds both, their targets and optimizers).
- Critic: minimise (Q(s, a) - y)^2 with y = r + gamma (1 - d) Q_targ(s', mu_targ(s')), where d is
  1 only on termination (a truncated episode still bootstraps).
- Actor: maximise Q(s, mu(s)) (the critic's parameters get no gradient from this loss).
- After each step, both target networks follow by Polyak averaging.
- Exploration: uniform random actions for ``start_steps`` steps, then mu(s) + act_noise * N(0, 1)
  clipped to the box (the noise is absolute, not scaled by act_limit, as in Spinning Up).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from spinup_poison.algos.actor_critic import (
    DeterministicAgent,
    DeterministicConfig,
    check_config,
    gradient_step,
    polyak_update,
)
from spinup_poison.algos.offpolicy import entry_points
from spinup_poison.algos.registry import user_function
from spinup_poison.utils.config import opt

__all__ = ["DDPGConfig", "DDPGAgent", "check_config", "make_agent", "train", "ddpg"]


@dataclass
class DDPGConfig(DeterministicConfig):
    """Options of ``ddpg``."""

    algo: str = opt("ddpg", "Learner name.", "algo")


class DDPGAgent(DeterministicAgent):
    """DDPG's actor, critic, their targets and one gradient step per ``update``.

    Args: as ``ActorCriticAgent`` (cfg, observation_space, action_space, seed).
    """

    log_keys = (("LossQ", "avg"), ("LossPi", "avg"), ("QVals", "minmax"))
    n_critics = 1

    def loss_q(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """The mean squared TD error, and Q(s, a) of shape (1, batch)."""
        q = self.q(batch["obs"], batch["act"])
        with torch.no_grad():
            q_next = self.q_targ(batch["obs2"], self.pi_targ(batch["obs2"]))[0]
            y = batch["rew"] + self.cfg.gamma * (1.0 - batch["done"]) * q_next
        return (q - y).pow(2).mean(dim=1).sum(), q

    def update(self, batch, step: int) -> None:
        """One gradient step: critic, actor, then both targets.

        Args:
            batch: a ``ReplayBuffer.sample`` dict of tensors (obs, act, rew, obs2, done).
            step: the global environment step it belongs to (unused: the agent counts its own updates).
        """
        loss_q, q = self.loss_q(batch)
        gradient_step(self.q_opt, loss_q)
        loss_pi = self.loss_pi(batch)
        gradient_step(self.pi_opt, loss_pi)
        polyak_update(self._targ_params, self._params, self.cfg.polyak)
        self.n_updates += 1
        self._record(LossQ=loss_q, LossPi=loss_pi, QVals=q[0].mean())


make_agent, train = entry_points(DDPGAgent)


ddpg = user_function(
    "ddpg", DDPGConfig, "Train DDPG under a reward-poisoning attack; returns the run's summary."
)
