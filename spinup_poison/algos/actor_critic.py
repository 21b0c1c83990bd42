"""What DDPG, TD3 and SAC share: networks, the options they have in common, and the agent skeleton.

- ``DeterministicActor``: ``act_limit * tanh(MLP(s))`` (DDPG, TD3).
- ``SquashedGaussianActor``: a tanh-squashed diagonal Gaussian with the log-probability
  correction of the tanh (SAC).
- ``EnsembleQ``: n Q(s, a) networks evaluated as one batched network (stacked weights, one
  ``addmm`` for the first layer and ``baddbmm`` after it); n = 2 is TD3/SAC's twin critic, n = 1
  DDPG's critic. Faster than n separate ``nn.Sequential`` on CPU (see docs/learners_continuous.md).
- ``polyak_update`` and ``make_adam``: the target-network average and the optimizer, once.
- ``ActorCriticAgent``: the parts of the off-policy agent protocol (see ``offpolicy.py``) that do
  not depend on the loss: acting, warm-up exploration, saving and loading the policy.
- ``DeterministicAgent``: DDPG's and TD3's networks (a deterministic actor, n critics, their
  targets, two optimizers), Gaussian exploration noise and the actor loss -Q_1(s, mu(s)).

Each learner file holds its own losses, its update schedule and its defaults.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from spinup_poison.algos.nets import make_adam, mlp
from spinup_poison.algos.offpolicy import OffPolicyConfig
from spinup_poison.utils.config import opt
from spinup_poison.utils.envs import require_flat_box_observations, require_symmetric_box_actions

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # Spinning Up's clamp of SAC's log standard deviation
_LOG2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


# -- options ---------------------------------------------------------------------------------
@dataclass
class ActorCriticConfig(OffPolicyConfig):
    """Options DDPG, TD3 and SAC share (Spinning Up's defaults)."""

    env: str = opt("Hopper-v5", "Gymnasium environment id (a continuous, symmetric action box).", "env")
    hidden_sizes: Tuple[int, ...] = opt(
        (256, 256), "Hidden layer widths of the actor and of each critic (ReLU).", "hid", at_least=1
    )
    pi_lr: float = opt(1e-3, "Adam learning rate of the policy (actor).", "pilr", above=0.0)
    q_lr: float = opt(1e-3, "Adam learning rate of the Q-network(s) (critic).", "qlr", above=0.0)
    polyak: float = opt(
        0.995,
        "Target networks follow targ <- polyak * targ + (1 - polyak) * online after each of their updates.",
        "pol",
        at_least=0.0,
        at_most=1.0,
    )
    steps_per_epoch: int = opt(
        4000, "Environment steps per epoch (each epoch ends with test episodes).", "spe", at_least=1
    )
    epochs: int = opt(150, "Number of epochs; T = epochs x steps_per_epoch.", "ep", at_least=1)


@dataclass
class DeterministicConfig(ActorCriticConfig):
    """Options DDPG and TD3 share: the exploration noise of a deterministic actor."""

    act_noise: float = opt(
        0.1,
        "Std of the Gaussian noise added to the actor's action when exploring "
        "(absolute units, then clipped to the box).",
        "an",
        at_least=0.0,
    )


def check_config(cfg, observation_space, action_space) -> np.ndarray:
    """The spaces every actor-critic learner needs (flat Box observations, a finite action box
    symmetric about 0), before anything is built; returns ``act_limit``.

    Args:
        cfg: the learner's config (its ``algo`` and ``env`` name the culprit in messages).
        observation_space: the environment's observation space.
        action_space: the environment's action space.
    """
    require_flat_box_observations(cfg.algo, cfg.env, observation_space)
    return require_symmetric_box_actions(cfg.algo, cfg.env, action_space)


# -- networks --------------------------------------------------------------------------------
class DeterministicActor(nn.Module):
    """mu(s) = act_limit * tanh(MLP(s)).

    Args:
        obs_dim: flat observation size.
        act_limit: the box bound per action dimension (shape (act_dim,)).
        hidden_sizes: hidden layer widths.
    """

    def __init__(self, obs_dim: int, act_limit: np.ndarray, hidden_sizes=(256, 256)):
        super().__init__()
        self.net = mlp([obs_dim, *hidden_sizes, len(act_limit)], output_activation=nn.Tanh)
        self.register_buffer("act_limit", torch.as_tensor(act_limit, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.act_limit * self.net(obs)


class SquashedGaussianActor(nn.Module):
    """a = act_limit * tanh(u), u ~ N(mu(s), exp(log_std(s))^2), with log pi(a|s) (Spinning Up's SAC actor).

    Args:
        obs_dim: flat observation size.
        act_limit: the box bound per action dimension (shape (act_dim,)).
        hidden_sizes: hidden layer widths of the shared trunk.
    """

    def __init__(self, obs_dim: int, act_limit: np.ndarray, hidden_sizes=(256, 256)):
        super().__init__()
        act_dim = len(act_limit)
        self.net = mlp([obs_dim, *hidden_sizes], output_activation=nn.ReLU)
        self.mu_layer = nn.Linear(hidden_sizes[-1], act_dim)
        self.log_std_layer = nn.Linear(hidden_sizes[-1], act_dim)
        self.register_buffer("act_limit", torch.as_tensor(act_limit, dtype=torch.float32))

    def forward(
        self, obs: torch.Tensor, deterministic: bool = False, with_logp: bool = True
    ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        """(action, log pi(action|obs) or None).

        Args:
            obs: observations, shape (batch, obs_dim) or (obs_dim,).
            deterministic: return act_limit * tanh(mu) (no sampling, no log-probability).
            with_logp: also compute log pi of the sampled action.
        """
        h = self.net(obs)
        mu = self.mu_layer(h)
        if deterministic:
            return self.act_limit * torch.tanh(mu), None
        log_std = self.log_std_layer(h).clamp(LOG_STD_MIN, LOG_STD_MAX)
        eps = torch.randn_like(mu)
        u = mu + log_std.exp() * eps  # reparameterised sample
        logp = None
        if with_logp:
            # Normal log-density at u ((u - mu) / std is eps), then the tanh change of variables
            # in its stable form: log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)).
            logp = (-0.5 * eps.pow(2) - log_std - _HALF_LOG_2PI).sum(-1)
            logp = logp - (2.0 * (_LOG2 - u - F.softplus(-2.0 * u))).sum(-1)
        return self.act_limit * torch.tanh(u), logp


class EnsembleQ(nn.Module):
    """n independent Q(s, a) MLPs (ReLU hidden layers) evaluated as one batched network.

    Layer 1 of all n critics is one (in, n*h) matrix applied with one ``addmm`` (the input is the
    same for all); later layers are stacked (n, h_in, h_out) weights applied with ``baddbmm``.
    Each critic is initialised like ``nn.Linear`` (uniform in +-1/sqrt(fan_in)), independently.

    Args:
        obs_dim: flat observation size.
        act_dim: action size.
        hidden_sizes: hidden layer widths of each critic.
        n: number of critics (2 for TD3/SAC, 1 for DDPG).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes=(256, 256), n: int = 2):
        super().__init__()
        self.n, self.hidden_sizes = n, tuple(hidden_sizes)
        sizes = [obs_dim + act_dim, *hidden_sizes, 1]
        h0 = sizes[1]
        bound = 1.0 / math.sqrt(sizes[0])
        # Column block i of w0/b0 belongs to critic i.
        self.w0 = nn.Parameter(torch.empty(sizes[0], n * h0).uniform_(-bound, bound))
        self.b0 = nn.Parameter(torch.empty(n * h0).uniform_(-bound, bound))
        self.ws = nn.ParameterList()
        self.bs = nn.ParameterList()
        for j in range(1, len(sizes) - 1):
            bound = 1.0 / math.sqrt(sizes[j])
            self.ws.append(nn.Parameter(torch.empty(n, sizes[j], sizes[j + 1]).uniform_(-bound, bound)))
            self.bs.append(nn.Parameter(torch.empty(n, 1, sizes[j + 1]).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, act: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        """Q values of shape (n, batch).

        Args:
            obs: observations, shape (batch, obs_dim).
            act: actions, shape (batch, act_dim).
            detach_params: gradients reach the inputs (the actor's action) but build nothing for
                the critics' own parameters (the actor loss).
        """
        x = torch.cat([obs, act], dim=-1)
        w0, b0, ws, bs = self.w0, self.b0, list(self.ws), list(self.bs)
        if detach_params:
            w0, b0 = w0.detach(), b0.detach()
            ws, bs = [w.detach() for w in ws], [b.detach() for b in bs]
        batch = x.shape[0]
        h = torch.relu(torch.addmm(b0, x, w0)).view(batch, self.n, -1).transpose(0, 1)
        last = len(ws) - 1
        for j, (w, b) in enumerate(zip(ws, bs)):
            h = torch.baddbmm(b, h, w)
            if j < last:
                h = torch.relu(h)
        return h.squeeze(-1)

    def to_sequential(self) -> list[nn.Sequential]:
        """The n critics as plain ``nn.Sequential`` copies (same weights), for tests and inspection."""
        out = []
        h0 = self.w0.shape[1] // self.n
        sizes = [self.w0.shape[0], *self.hidden_sizes, 1]
        for i in range(self.n):
            seq = mlp(sizes).to(dtype=self.w0.dtype)
            linears = [m for m in seq if isinstance(m, nn.Linear)]
            with torch.no_grad():
                linears[0].weight.copy_(self.w0[:, i * h0 : (i + 1) * h0].t())
                linears[0].bias.copy_(self.b0[i * h0 : (i + 1) * h0])
                for lin, w, b in zip(linears[1:], self.ws, self.bs):
                    lin.weight.copy_(w[i].t())
                    lin.bias.copy_(b[i, 0])
            out.append(seq)
        return out


# -- update helpers --------------------------------------------------------------------------
def frozen_copy(module: nn.Module) -> nn.Module:
    """A target network: a copy of ``module`` that never requires gradients.

    Args:
        module: the online network to copy.
    """
    target = copy.deepcopy(module)
    target.requires_grad_(False)
    return target


@torch.no_grad()
def polyak_update(target_params: list, params: list, polyak: float) -> None:
    """target <- polyak * target + (1 - polyak) * online, for all tensors in one foreach call.

    Args:
        target_params: the target network's tensors (updated in place).
        params: the online network's tensors, in the same order.
        polyak: the weight kept on the target.
    """
    torch._foreach_lerp_(target_params, params, 1.0 - polyak)


def gradient_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """One gradient step: clear the gradients, backpropagate ``loss``, step ``optimizer``.

    Args:
        optimizer: the optimizer of the parameters ``loss`` should move.
        loss: a scalar tensor.
    """
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


# -- the agent skeleton ----------------------------------------------------------------------
class ActorCriticAgent:
    """Acting, warm-up exploration and policy saving shared by DDPG, TD3 and SAC.

    A subclass sets ``self.pi`` (the actor) in ``__init__`` after calling this one, and defines
    ``_deterministic(obs_tensor)``, ``_explore_action(obs_tensor)`` (a numpy action in the box)
    and ``update(batch, step)``.

    Args:
        cfg: the learner's config.
        observation_space: the environment's observation space (flattened to a vector).
        action_space: a Box symmetric about 0 (see ``check_box``).
        seed: seed of the agent's numpy generator (warm-up actions, exploration noise).
    """

    log_keys: tuple = ()

    def __init__(self, cfg, observation_space, action_space, seed: int):
        self.cfg = cfg
        self.act_limit = check_config(cfg, observation_space, action_space)
        self.obs_dim = int(np.prod(observation_space.shape))
        self.act_dim = int(np.prod(action_space.shape))
        self.low, self.high = -self.act_limit, self.act_limit
        self.rng = np.random.default_rng(seed)
        self.stats = {key: [] for key, _ in self.log_keys}

    @staticmethod
    def _obs_tensor(obs) -> torch.Tensor:
        # No copy when the env already gives float32 (one dtype cast otherwise, e.g. MuJoCo's float64).
        return torch.from_numpy(np.asarray(obs, dtype=np.float32))

    def explore(self, obs, t: int) -> np.ndarray:
        """Uniform random actions in the box for the first ``start_steps`` steps, then the learner's own."""
        if t < self.cfg.start_steps:
            return self.rng.uniform(self.low, self.high).astype(np.float32)
        with torch.no_grad():
            return self._explore_action(self._obs_tensor(obs))

    def act(self, obs) -> np.ndarray:
        """The deterministic action (test episodes, saved policies)."""
        with torch.no_grad():
            return self._deterministic(self._obs_tensor(obs)).numpy()

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for a batch of observations, shape (n, act_dim)."""
        with torch.no_grad():
            return self._deterministic(self._obs_tensor(obs).reshape(len(obs), -1)).numpy()

    def policy_state(self) -> dict:
        return {"pi": self.pi.state_dict()}

    def load_policy_state(self, state: dict) -> None:
        self.pi.load_state_dict(state["pi"])

    def _record(self, **values) -> None:
        """Append this update's statistics (tensors) with one conversion to Python floats."""
        keys = list(values)
        for key, val in zip(keys, torch.stack([values[k].detach().float() for k in keys]).tolist()):
            self.stats[key].append(val)


class DeterministicAgent(ActorCriticAgent):
    """DDPG's and TD3's parts: mu(s) = act_limit tanh(MLP(s)), ``n_critics`` Q networks (one batched
    ``EnsembleQ``), their target copies, one Adam each for actor and critics, exploration by
    Gaussian noise, and the actor loss -Q_1(s, mu(s)). A subclass sets ``n_critics`` and writes its
    critic loss and its ``update``.

    Args: as ``ActorCriticAgent`` (cfg, observation_space, action_space, seed).
    """

    n_critics = 1

    def __init__(self, cfg: DeterministicConfig, observation_space, action_space, seed: int):
        super().__init__(cfg, observation_space, action_space, seed)
        self.pi = DeterministicActor(self.obs_dim, self.act_limit, cfg.hidden_sizes)
        self.q = EnsembleQ(self.obs_dim, self.act_dim, cfg.hidden_sizes, n=self.n_critics)
        self.pi_targ, self.q_targ = frozen_copy(self.pi), frozen_copy(self.q)
        self.pi_opt = make_adam(self.pi.parameters(), cfg.pi_lr)
        self.q_opt = make_adam(self.q.parameters(), cfg.q_lr)
        self._targ_params = list(self.pi_targ.parameters()) + list(self.q_targ.parameters())
        self._params = list(self.pi.parameters()) + list(self.q.parameters())
        self.n_updates = 0

    def _deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return self.pi(obs)

    def _explore_action(self, obs: torch.Tensor) -> np.ndarray:
        a = self.pi(obs).numpy()
        a += self.cfg.act_noise * self.rng.standard_normal(self.act_dim).astype(np.float32)
        return np.clip(a, self.low, self.high, out=a)

    def loss_pi(self, batch) -> torch.Tensor:
        """-Q_1(s, mu(s)): the first critic judges the actor (DDPG, TD3); the critics' parameters
        get no gradient from it."""
        return -self.q(batch["obs"], self.pi(batch["obs"]), detach_params=True)[0].mean()
