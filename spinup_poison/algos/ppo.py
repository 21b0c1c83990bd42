"""PPO-clip (Schulman et al. 2017) with Spinning Up's semantics and defaults, data-parallel over MPI.

Each epoch the ranks together play ``steps_per_epoch`` steps (``onpolicy.train_onpolicy``), then:

- the policy takes up to ``train_pi_iters`` full-batch Adam steps on the clipped surrogate
  ``-mean(min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A))``, stopping early once the approximate
  KL ``mean(logp_old - logp)``, averaged over ranks, exceeds ``1.5 * target_kl``;
- the value function takes ``train_v_iters`` full-batch Adam steps on ``mean((V(s) - R)^2)`` with
  R the rewards-to-go.

Gradients are averaged over ranks before every step and parameters are broadcast from rank 0 at
the start, so every rank holds the same networks throughout. Networks: separate policy and value
MLPs, hidden (64, 64) tanh; a categorical policy for Discrete actions, a diagonal Gaussian with a
state-independent log std (initialised to -0.5) for Box actions. Sampled Box actions are clipped
to the box for ``env.step`` (and that executed action is what the attacker sees); the unclipped
sample is what the update's log-probabilities refer to.

Test episodes use the deterministic policy: the mean action clipped to the box (argmax for
Discrete). The authors' code sampled actions in its test episodes; the paper measures the
learned policy, so we use its mean (docs/paper_notes.md, "Where the authors' code differs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np
import torch
import torch.nn as nn
from gymnasium import spaces

from spinup_poison.algos.common import launch_on_ranks
from spinup_poison.algos.nets import mlp
from spinup_poison.algos.onpolicy import (
    OnPolicyConfig,
    local_steps_per_epoch,
    train_onpolicy,
)
from spinup_poison.algos.registry import user_function
from spinup_poison.utils import mpi
from spinup_poison.utils.config import ConfigError, opt
from spinup_poison.utils.envs import require_flat_box_observations

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class CategoricalPolicy(nn.Module):
    """pi(.|s) = softmax(MLP(s)) over n actions."""

    def __init__(self, obs_dim: int, n_actions: int, hidden_sizes, activation):
        super().__init__()
        self.logits_net = mlp([obs_dim, *hidden_sizes, n_actions], activation)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logp_all = torch.log_softmax(self.logits_net(obs), dim=-1)
        a = torch.multinomial(logp_all.exp(), 1).squeeze(-1)
        return a, logp_all.gather(-1, a.unsqueeze(-1)).squeeze(-1)

    def log_prob_entropy(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logp_all = torch.log_softmax(self.logits_net(obs), dim=-1)
        logp = logp_all.gather(-1, act.long().unsqueeze(-1)).squeeze(-1)
        return logp, -(logp_all.exp() * logp_all).sum(-1)

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        return self.logits_net(obs).argmax(dim=-1)


class GaussianPolicy(nn.Module):
    """pi(.|s) = N(MLP(s), diag(exp(log_std))^2), log_std a learned state-independent vector."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes, activation, log_std_init: float = -0.5):
        super().__init__()
        self.mu_net = mlp([obs_dim, *hidden_sizes, act_dim], activation)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std_init)))

    def _log_prob(self, mu, act):
        z = (act - mu) * torch.exp(-self.log_std)
        return (-0.5 * z * z - self.log_std - _LOG_SQRT_2PI).sum(-1)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu = self.mu_net(obs)
        a = mu + torch.exp(self.log_std) * torch.randn_like(mu)
        return a, self._log_prob(mu, a)

    def log_prob_entropy(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu = self.mu_net(obs)
        ent = (0.5 + _LOG_SQRT_2PI + self.log_std).sum().expand(mu.shape[:-1])
        return self._log_prob(mu, act), ent

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mu_net(obs)


class ActorCritic(nn.Module):
    """A policy ``pi`` and a separate value MLP ``v`` (no shared layers, as in Spinning Up)."""

    def __init__(
        self,
        obs_dim: int,
        action_space: spaces.Space,
        hidden_sizes=(64, 64),
        activation=nn.Tanh,
        log_std_init: float = -0.5,
    ):
        super().__init__()
        if isinstance(action_space, spaces.Discrete):
            self.pi = CategoricalPolicy(obs_dim, int(action_space.n), hidden_sizes, activation)
        else:
            self.pi = GaussianPolicy(
                obs_dim, int(np.prod(action_space.shape)), hidden_sizes, activation, log_std_init
            )
        self.v = mlp([obs_dim, *hidden_sizes, 1], activation)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.v(obs).squeeze(-1)


@dataclass
class PPOConfig(OnPolicyConfig):
    """Options of ``ppo`` (Spinning Up's PPO defaults, which the authors used; docs/paper_notes.md)."""

    algo: str = opt("ppo", "Learner name.", "algo")
    hidden_sizes: Tuple[int, ...] = opt(
        (64, 64), "Hidden layer widths of the policy and of the value MLP.", "hid", at_least=1
    )
    activation: str = opt(
        "tanh", "Hidden activation of both MLPs: tanh or relu.", "act", choices=tuple(ACTIVATIONS)
    )
    clip_ratio: float = opt(
        0.2, "PPO clip epsilon: the probability ratio is clipped to [1 - eps, 1 + eps].", "clip", above=0.0
    )
    pi_lr: float = opt(3e-4, "Adam learning rate of the policy.", "pilr", above=0.0)
    vf_lr: float = opt(1e-3, "Adam learning rate of the value function.", "vflr", above=0.0)
    train_pi_iters: int = opt(
        80, "Most policy gradient steps per epoch (each on the epoch's full batch).", "tpi", at_least=0
    )
    train_v_iters: int = opt(
        80, "Value-function gradient steps per epoch (each on the full batch).", "tvi", at_least=0
    )
    target_kl: float = opt(
        0.01,
        "Stop the epoch's policy steps once the approximate KL to the data-collecting "
        "policy, averaged over ranks, exceeds 1.5 x target_kl (inf = never stop early).",
        "tkl",
        above=0.0,
    )
    log_std_init: float = opt(-0.5, "Initial log std of the Gaussian policy (Box actions).", "lstd")


def check_spaces(cfg: PPOConfig, observation_space, action_space) -> None:
    """The spaces PPO can build an agent for."""
    require_flat_box_observations("ppo", cfg.env, observation_space)
    if not isinstance(action_space, (spaces.Discrete, spaces.Box)):
        raise ConfigError(f"ppo needs a Discrete or Box action space; {cfg.env} has {action_space}")


def check_config(cfg: PPOConfig, observation_space, action_space) -> None:
    """What the ranges declared on the options cannot say, before anything runs: the spaces, the
    split of an epoch over MPI ranks and whether MPI is there for ``--cpu N``."""
    check_spaces(cfg, observation_space, action_space)
    local_steps_per_epoch(cfg.steps_per_epoch, cfg.cpu)
    if cfg.cpu > 1 and not mpi.under_mpi():
        mpi.check_mpi_available(cfg.cpu)


class PPOAgent:
    """PPO-clip over a categorical (Discrete) or diagonal Gaussian (Box) policy.

    Args:
        cfg: the run's ``PPOConfig``.
        observation_space: a Box.
        action_space: a Discrete or a Box.
        seed: unused beyond the global seeding RunContext did (kept for the make_agent signature).
    """

    log_keys = (
        ("LossPi", "avg"),
        ("LossV", "avg"),
        ("DeltaLossPi", "avg"),
        ("DeltaLossV", "avg"),
        ("Entropy", "avg"),
        ("KL", "avg"),
        ("ClipFrac", "avg"),
        ("StopIter", "avg"),
    )

    def __init__(self, cfg: PPOConfig, observation_space, action_space, seed: int = 0):
        check_spaces(cfg, observation_space, action_space)
        self.cfg = cfg
        self.discrete = isinstance(action_space, spaces.Discrete)
        if not self.discrete:
            self.low = action_space.low.astype(np.float32)
            self.high = action_space.high.astype(np.float32)
        obs_dim = int(np.prod(observation_space.shape))
        self.network = ActorCritic(
            obs_dim, action_space, cfg.hidden_sizes, ACTIVATIONS[cfg.activation], cfg.log_std_init
        )
        self.pi_opt = torch.optim.Adam(self.network.pi.parameters(), lr=cfg.pi_lr)
        self.v_opt = torch.optim.Adam(self.network.v.parameters(), lr=cfg.vf_lr)
        self.stats = {k: [] for k, _ in self.log_keys}

    @staticmethod
    def _t(obs) -> torch.Tensor:
        return torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1))

    # -- acting ----------------------------------------------------------------------------
    @torch.no_grad()
    def step(self, obs):
        """(action for env.step, action to store, V(obs), log pi(stored action | obs)) for one obs."""
        o = self._t(obs)
        a, logp = self.network.pi.sample(o)
        v = float(self.network.value(o))
        if self.discrete:
            a_int = int(a)
            return a_int, a_int, v, float(logp)
        a_np = a.numpy()
        return np.clip(a_np, self.low, self.high), a_np, v, float(logp)

    @torch.no_grad()
    def value(self, obs) -> float:
        return float(self.network.value(self._t(obs)))

    @torch.no_grad()
    def act(self, obs):
        """The deterministic action: argmax, or the mean clipped to the box."""
        m = self.network.pi.mode(self._t(obs))
        return int(m) if self.discrete else np.clip(m.numpy(), self.low, self.high)

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(len(obs), -1))
        m = self.network.pi.mode(o).numpy()
        return m if self.discrete else np.clip(m, self.low, self.high)

    # -- learning --------------------------------------------------------------------------
    def _loss_pi(self, data):
        logp, ent = self.network.pi.log_prob_entropy(data["obs"], data["act"])
        ratio = torch.exp(logp - data["logp"])
        eps = self.cfg.clip_ratio
        clipped = torch.clamp(ratio, 1.0 - eps, 1.0 + eps) * data["adv"]
        loss = -torch.min(ratio * data["adv"], clipped).mean()
        with torch.no_grad():
            kl = (data["logp"] - logp).mean().item()
            clip_frac = ((ratio > 1.0 + eps) | (ratio < 1.0 - eps)).float().mean().item()
            info = {"kl": kl, "ent": ent.mean().item(), "cf": clip_frac}
        return loss, info

    def _loss_v(self, data):
        return ((self.network.value(data["obs"]) - data["ret"]) ** 2).mean()

    def update(self, data: dict) -> None:
        """One epoch's PPO update on ``GAEBuffer.get()`` data (this rank's share)."""
        cfg, net = self.cfg, self.network
        with torch.no_grad():
            pi_loss_old, info = self._loss_pi(data)
            v_loss_old = self._loss_v(data)
        pi_loss_old, v_loss_old = (
            mpi.allreduce_mean(pi_loss_old.item()),
            mpi.allreduce_mean(v_loss_old.item()),
        )
        pi_loss = pi_loss_old
        stop_iter = cfg.train_pi_iters
        for i in range(cfg.train_pi_iters):
            loss, info = self._loss_pi(data)
            pi_loss = mpi.allreduce_mean(loss.item())
            if mpi.allreduce_mean(info["kl"]) > 1.5 * cfg.target_kl:
                stop_iter = i  # the same i on every rank: the KL is averaged over ranks
                break
            self.pi_opt.zero_grad(set_to_none=True)
            loss.backward()
            mpi.average_gradients(net.pi)
            self.pi_opt.step()
        for _ in range(cfg.train_v_iters):
            loss_v = self._loss_v(data)
            self.v_opt.zero_grad(set_to_none=True)
            loss_v.backward()
            mpi.average_gradients(net.v)
            self.v_opt.step()
        with torch.no_grad():
            v_loss_new = mpi.allreduce_mean(self._loss_v(data).item())
        s = self.stats
        s["LossPi"].append(pi_loss_old)
        s["LossV"].append(v_loss_old)
        s["DeltaLossPi"].append(pi_loss - pi_loss_old)
        s["DeltaLossV"].append(v_loss_new - v_loss_old)
        s["Entropy"].append(info["ent"])
        s["KL"].append(info["kl"])
        s["ClipFrac"].append(info["cf"])
        s["StopIter"].append(stop_iter)

    # -- saving ----------------------------------------------------------------------------
    def state(self) -> dict:
        """Everything that decides the rest of the run (for a full checkpoint): the networks, both
        optimizers and torch's generator (PPO samples its actions from it)."""
        return {
            "network": self.network.state_dict(),
            "pi_opt": self.pi_opt.state_dict(),
            "v_opt": self.v_opt.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }

    def load_state(self, state: dict) -> None:
        """Restore what ``state`` returned."""
        self.network.load_state_dict(state["network"])
        self.pi_opt.load_state_dict(state["pi_opt"])
        self.v_opt.load_state_dict(state["v_opt"])
        torch.set_rng_state(state["torch_rng"])

    def policy_state(self) -> dict:
        return {"network": self.network.state_dict()}

    def load_policy_state(self, state: dict) -> None:
        self.network.load_state_dict(state["network"])


def make_agent(cfg, observation_space, action_space, seeds):
    """PPO's agent for one run (``seeds`` holds its one seed; PPO does not train in packs)."""
    return PPOAgent(cfg, observation_space, action_space, seeds[0])


def check_pack(cfgs) -> None:
    """PPO trains one run per process (its cost is rollouts and large-batch passes; docs/packs.md)."""
    raise ConfigError(
        "ppo does not train in packs (--pack applies to duel, double, ddpg, td3 and sac); "
        "use --workers or --cpu for PPO"
    )


def train(cfgs, attackers=None, callbacks=None) -> list:
    """Train one checked config (the registry's entry point); ``cfg.cpu > 1`` launches MPI ranks.

    Args:
        cfgs: the run's ``PPOConfig``, alone in a list (PPO does not train in packs).
        attackers: ``[attacker]``: an ``Attacker`` to use instead of the configured attack (one
            process only; under an mpiexec you started yourself, each rank passes its own).
        callbacks: optional ``Callbacks`` observing the loop (one process only, like ``attacker``).
    Returns:
        ``[summary]``, or ``[exception]`` when the run failed.
    """
    if len(cfgs) != 1:
        check_pack(cfgs)
    cfg, attacker = cfgs[0], (attackers or [None])[0]
    if mpi.under_mpi() and cfg.cpu != mpi.num_procs():
        raise ConfigError(
            f"this run has {mpi.num_procs()} MPI ranks but --cpu {cfg.cpu}; give --cpu "
            f"{mpi.num_procs()} (or start it without mpiexec and let --cpu launch the ranks)"
        )
    if cfg.cpu > 1 and not mpi.under_mpi():
        if attacker is not None or callbacks is not None:
            raise ConfigError(
                "an attacker or callbacks object cannot be sent to MPI ranks started by --cpu; "
                "use --cpu 1, or start the ranks yourself (mpiexec) and pass it on each rank"
            )
        return [launch_on_ranks(cfg)]
    try:
        return [train_onpolicy(cfg, make_agent, attacker=attacker, callbacks=callbacks)]
    except Exception as e:  # the run's status already says failed
        return [e]


ppo = user_function("ppo", PPOConfig, "Train PPO under a reward-poisoning attack; returns the run's summary.")
