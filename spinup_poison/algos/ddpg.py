"""DDPG (Lillicrap et al. 2016), with Spinning Up's semantics and defaults.

A deterministic actor mu(s) = act_limit * tanh(MLP(s)) and one critic Q(s, a).
- Critic: minimise (Q(s, a) - y)^2 with y = r + gamma (1 - d) Q_targ(s', mu_targ(s')), where d is
  1 only on termination (a truncated episode still bootstraps).
- Actor: maximise Q(s, mu(s)) (the critic's parameters get no gradient from this loss).
- After each step, both target networks follow by Polyak averaging.
- Exploration: uniform random actions for ``start_steps`` steps, then mu(s) + act_noise * N(0, 1)
  clipped to the box (the noise is absolute, not scaled by act_limit, as in Spinning Up).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from spinup_poison.algos.actor_critic import (
    ActorCriticAgent,
    ActorCriticConfig,
    DeterministicActor,
    EnsembleQ,
    check_options,
    frozen_copy,
    gradient_step,
    make_adam,
    polyak_update,
)
from spinup_poison.algos.common import user_function
from spinup_poison.algos.offpolicy import entry_points
from spinup_poison.utils.config import opt


@dataclass
class DDPGConfig(ActorCriticConfig):
    """Options of ``ddpg``."""

    algo: str = opt("ddpg", "Learner name.", "algo")
    act_noise: float = opt(0.1, "Std of the Gaussian noise added to the actor's action when exploring "
                           "(absolute units, then clipped to the box).", "an")


class DDPGAgent(ActorCriticAgent):
    """DDPG's actor, critic, their targets and one gradient step per ``update``.

    Args: as ``ActorCriticAgent`` (cfg, observation_space, action_space, seed).
    """

    log_keys = (("LossQ", "avg"), ("LossPi", "avg"), ("QVals", "minmax"))
    n_critics = 1

    def __init__(self, cfg: DDPGConfig, observation_space, action_space, seed: int):
        super().__init__(cfg, observation_space, action_space, seed)
        self.pi = DeterministicActor(self.obs_dim, self.act_limit, cfg.hidden_sizes)
        self.q = EnsembleQ(self.obs_dim, self.act_dim, cfg.hidden_sizes, n=self.n_critics)
        self.pi_targ, self.q_targ = frozen_copy(self.pi), frozen_copy(self.q)
        self.pi_opt = make_adam(self.pi.parameters(), cfg.pi_lr)
        self.q_opt = make_adam(self.q.parameters(), cfg.q_lr)
        self._targ_params = list(self.pi_targ.parameters()) + list(self.q_targ.parameters())
        self._params = list(self.pi.parameters()) + list(self.q.parameters())
        self.n_updates = 0

    # -- acting ------------------------------------------------------------------------------
    def _deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return self.pi(obs)

    def _explore_action(self, obs: torch.Tensor) -> np.ndarray:
        a = self.pi(obs).numpy()
        a += self.cfg.act_noise * self.rng.standard_normal(self.act_dim).astype(np.float32)
        return np.clip(a, self.low, self.high, out=a)

    # -- losses ------------------------------------------------------------------------------
    def target_action(self, obs2: torch.Tensor) -> torch.Tensor:
        """The action the target bootstraps with at s' (TD3 adds smoothing noise).

        Args:
            obs2: next observations, shape (batch, obs_dim).
        """
        return self.pi_targ(obs2)

    def loss_q(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Sum over critics of the mean squared TD error, and Q(s, a) of shape (n_critics, batch)."""
        q = self.q(batch["obs"], batch["act"])
        with torch.no_grad():
            q_next = self.q_targ(batch["obs2"], self.target_action(batch["obs2"])).min(dim=0).values
            y = batch["rew"] + self.cfg.gamma * (1.0 - batch["done"]) * q_next
        return (q - y).pow(2).mean(dim=1).sum(), q

    def loss_pi(self, batch) -> torch.Tensor:
        """-Q_1(s, mu(s)): the first critic judges the actor, as in DDPG and TD3."""
        return -self.q(batch["obs"], self.pi(batch["obs"]), detach_params=True)[0].mean()

    # -- one gradient step -------------------------------------------------------------------
    def update(self, batch, step: int) -> None:
        """One gradient step.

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


def check_config(cfg, observation_space, action_space) -> None:
    """Reject a non-Box or asymmetric action space or empty hidden_sizes before a grid starts (run.py calls it)."""
    check_options(cfg, action_space)


make_agent, train = entry_points(DDPGAgent)


ddpg = user_function("ddpg", DDPGConfig, "Train DDPG under a reward-poisoning attack; returns the run's summary.")
