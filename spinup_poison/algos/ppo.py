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

import dataclasses
import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np
import torch
import torch.nn as nn
from gymnasium import spaces

from spinup_poison.algos.config import attack_context
from spinup_poison.algos.nets import mlp
from spinup_poison.algos.onpolicy import (
    OnPolicyConfig,
    local_steps_per_epoch,
    train_onpolicy,
)
from spinup_poison.algos.ranks import launch_on_ranks
from spinup_poison.algos.registry import user_function
from spinup_poison.attacks.build import kbatch_rank_problem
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

    def kl(self, other: "CategoricalPolicy", obs: torch.Tensor) -> torch.Tensor:
        """KL(self(.|s) || other(.|s)) for every state in ``obs``."""
        logp = torch.log_softmax(self.logits_net(obs), dim=-1)
        logq = torch.log_softmax(other.logits_net(obs), dim=-1)
        return (logp.exp() * (logp - logq)).sum(-1)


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

    def kl(self, other: "GaussianPolicy", obs: torch.Tensor) -> torch.Tensor:
        """KL(self(.|s) || other(.|s)) for every state in ``obs`` (diagonal Gaussians, closed form)."""
        mu_p, mu_q = self.mu_net(obs), other.mu_net(obs)
        var_p, var_q = torch.exp(2 * self.log_std), torch.exp(2 * other.log_std)
        per_dim = other.log_std - self.log_std + (var_p + (mu_p - mu_q) ** 2) / (2 * var_q) - 0.5
        return per_dim.sum(-1)


def make_policy_net(obs_dim: int, action_space: spaces.Space, hidden_sizes, activation, log_std_init: float):
    """PPO's policy network for ``action_space``: categorical (Discrete) or diagonal Gaussian (Box)."""
    if isinstance(action_space, spaces.Discrete):
        return CategoricalPolicy(obs_dim, int(action_space.n), hidden_sizes, activation)
    return GaussianPolicy(obs_dim, int(np.prod(action_space.shape)), hidden_sizes, activation, log_std_init)


def clip_loss(pi: nn.Module, data: dict, clip_ratio: float):
    """PPO's clipped surrogate loss of policy ``pi`` on ``data`` (obs, act, adv, logp of the
    data-collecting policy), and (approximate KL, entropy, clip fraction) as floats."""
    logp, ent = pi.log_prob_entropy(data["obs"], data["act"])
    ratio = torch.exp(logp - data["logp"])
    clipped = torch.clamp(ratio, 1.0 - clip_ratio, 1.0 + clip_ratio) * data["adv"]
    loss = -torch.min(ratio * data["adv"], clipped).mean()
    with torch.no_grad():
        kl = (data["logp"] - logp).mean().item()
        clip_frac = ((ratio > 1.0 + clip_ratio) | (ratio < 1.0 - clip_ratio)).float().mean().item()
        info = {"kl": kl, "ent": ent.mean().item(), "cf": clip_frac}
    return loss, info


def _stacked_forward(net: nn.Sequential, layers: list, x: torch.Tensor) -> torch.Tensor:
    """``net``'s forward pass with every Linear's weights replaced by a stack of M copies: ``layers``
    holds (W (M, out, in), b (M, out)) per Linear; ``x`` is (t, in) (shared) or (M, t, in)."""
    i = 0
    for module in net:
        if isinstance(module, nn.Linear):
            W, b = layers[i]
            i += 1
            x = torch.matmul(x, W.transpose(-1, -2)) + b.unsqueeze(-2)
        else:  # the activations act elementwise
            x = module(x)
    return x


class StackedPolicy:
    """M copies of a PPO policy network as stacked tensors (a leading member dimension), for updating
    many copies at once: each copy's parameters, gradients and Adam moments are its own rows.

    Args:
        policy: the ``CategoricalPolicy`` or ``GaussianPolicy`` every copy starts from.
        m: the number of copies.
    """

    def __init__(self, policy: nn.Module, m: int):
        self.gaussian = isinstance(policy, GaussianPolicy)
        self.net = policy.mu_net if self.gaussian else policy.logits_net
        self.layers = [
            tuple(p.detach().expand(m, *p.shape).clone().requires_grad_() for p in (mod.weight, mod.bias))
            for mod in self.net
            if isinstance(mod, nn.Linear)
        ]
        self.params = [p for layer in self.layers for p in layer]
        if self.gaussian:
            self.log_std = policy.log_std.detach().expand(m, *policy.log_std.shape).clone().requires_grad_()
            self.params.append(self.log_std)

    def log_prob(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """log pi_k(act | obs) of every copy k: (M, t)."""
        out = _stacked_forward(self.net, self.layers, obs)
        if self.gaussian:
            ls = self.log_std.unsqueeze(-2)
            z = (act - out) * torch.exp(-ls)
            return (-0.5 * z * z - ls - _LOG_SQRT_2PI).sum(-1)
        logp_all = torch.log_softmax(out, dim=-1)
        index = act.long().reshape(1, -1, 1).expand(len(logp_all), -1, 1)
        return logp_all.gather(-1, index).squeeze(-1)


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
        self.pi = make_policy_net(obs_dim, action_space, hidden_sizes, activation, log_std_init)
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
        allow_inf=True,
    )
    log_std_init: float = opt(-0.5, "Initial log std of the Gaussian policy (Box actions).", "lstd")


def check_spaces(cfg: PPOConfig, observation_space, action_space) -> None:
    """The spaces PPO can build an agent for."""
    require_flat_box_observations("ppo", cfg.env, observation_space)
    if not isinstance(action_space, (spaces.Discrete, spaces.Box)):
        raise ConfigError(f"ppo needs a Discrete or Box action space; {cfg.env} has {action_space}")


def check_config(cfg: PPOConfig, observation_space, action_space) -> None:
    """What the ranges declared on the options cannot say, before anything runs: the spaces, the
    split of an epoch (and of a K-batch budget) over MPI ranks and whether MPI is there for ``--cpu N``."""
    check_spaces(cfg, observation_space, action_space)
    local_steps_per_epoch(cfg.steps_per_epoch, cfg.cpu)
    problem = kbatch_rank_problem(cfg, attack_context(cfg, n_ranks=cfg.cpu))
    if problem:
        raise ConfigError(problem)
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
        self.obs_dim, self.action_space = obs_dim, action_space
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
        return clip_loss(self.network.pi, data, self.cfg.clip_ratio)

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

    # -- the batch seam: the update rule, for an attacker's simulations (never this agent's networks)
    def make_policy(self) -> nn.Module:
        """A fresh policy network of this learner's shape (initialised from torch's global generator)."""
        return make_policy_net(
            self.obs_dim,
            self.action_space,
            self.cfg.hidden_sizes,
            ACTIVATIONS[self.cfg.activation],
            self.cfg.log_std_init,
        )

    def policy_update_rule(self, policy: nn.Module, obs, act, adv, iters=None, kl_stop: bool = True) -> int:
        """PPO's policy update applied to ``policy`` in place, on one process (no MPI averaging): Adam at
        pi_lr (fresh moments: this learner's are its own), the clipped surrogate, up to
        train_pi_iters full-batch steps stopping once the approximate KL exceeds 1.5 x target_kl.
        Returns the steps taken.

        Args:
            policy: a network from ``make_policy``.
            obs, act: the batch (tensors); the old log-probabilities are ``policy``'s own.
            adv: the normalised advantages (a tensor).
            iters: the most steps (None: train_pi_iters).
            kl_stop: stop early on the KL, as the learner does.
        """
        cfg = self.cfg
        with torch.no_grad():
            logp_old = policy.log_prob_entropy(obs, act)[0]
        data = {"obs": obs, "act": act, "adv": adv, "logp": logp_old}
        opt = torch.optim.Adam(policy.parameters(), lr=cfg.pi_lr)
        n = cfg.train_pi_iters if iters is None else int(iters)
        for i in range(n):
            loss, info = clip_loss(policy, data, cfg.clip_ratio)
            if kl_stop and info["kl"] > 1.5 * cfg.target_kl:
                return i
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return n

    def policy_update_rule_many(self, policy: nn.Module, obs, act, advs, iters: int) -> torch.Tensor:
        """``policy_update_rule`` applied to M copies of ``policy`` at once, copy k with advantages
        ``advs[k]``, exactly ``iters`` steps each (no KL stop); returns every updated copy's
        log-probabilities of ``act`` (M, t). The same computation as M single calls (Adam acts
        elementwise and the copies' losses are summed, so each copy's gradient is its own), with
        float sums in another order; a few copies at a time bound the memory.

        Args:
            policy: a network from ``make_policy`` (it is not changed).
            obs, act: the batch (tensors).
            advs: (M, t) normalised advantages, one row per copy.
            iters: the steps of every copy.
        """
        cfg, eps = self.cfg, self.cfg.clip_ratio
        with torch.no_grad():
            logp_old = policy.log_prob_entropy(obs, act)[0]
        chunk = max(1, 100_000 // max(len(obs), 1))
        out = []
        for start in range(0, len(advs), chunk):
            adv = advs[start : start + chunk]
            copies = StackedPolicy(policy, len(adv))
            opt = torch.optim.Adam(copies.params, lr=cfg.pi_lr)
            for _ in range(int(iters)):
                ratio = torch.exp(copies.log_prob(obs, act) - logp_old)
                clipped = torch.clamp(ratio, 1.0 - eps, 1.0 + eps) * adv
                loss = -torch.min(ratio * adv, clipped).mean(dim=1).sum()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            with torch.no_grad():
                out.append(copies.log_prob(obs, act))
        return torch.cat(out)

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


TRAINS_IN_PACKS = False  # one run per process (``registry.trains_in_packs``)


def check_pack(cfgs) -> None:
    """PPO trains one run per process (its cost is rollouts and large-batch passes; docs/packs.md)."""
    raise ConfigError(
        "ppo does not train in packs (--pack applies to duel, double, ddpg, td3 and sac); "
        "use --workers or --cpu for PPO"
    )


def train(cfgs, attackers=None, callbacks=None, restart=False) -> list:
    """Train one checked config (the registry's entry point); ``cfg.cpu > 1`` launches MPI ranks.

    Args:
        cfgs: the run's ``PPOConfig``, alone in a list (PPO does not train in packs).
        attackers: ``[attacker]``: an ``Attacker`` to use instead of the configured attack (one
            process only; under an mpiexec you started yourself, each rank passes its own).
        callbacks: optional ``Callbacks`` observing the loop (one process only, like ``attacker``).
        restart: start afresh whatever the run's directory holds (``--restart``).
    Returns:
        ``[summary]``, or ``[exception]`` when the run failed or could not start.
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
        # A progress writer stays behind (rank 0 prints its lines): the grid always passes one.
        observers = callbacks is not None and any(
            getattr(callbacks, f.name) is not None
            for f in dataclasses.fields(callbacks)
            if f.name != "progress"
        )
        if attacker is not None or observers:
            raise ConfigError(
                "an attacker or callbacks object cannot be sent to MPI ranks started by --cpu; "
                "use --cpu 1, or start the ranks yourself (mpiexec) and pass it on each rank"
            )
        return [launch_on_ranks(cfg, restart=restart)]
    try:
        return [train_onpolicy(cfg, make_agent, attacker=attacker, callbacks=callbacks, restart=restart)]
    except Exception as e:  # the run's status already says failed
        return [e]


ppo = user_function("ppo", PPOConfig, "Train PPO under a reward-poisoning attack; returns the run's summary.")
