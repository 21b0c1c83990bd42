"""Dueling DQN and double dueling DQN (the paper's discrete learners, ``duel`` and ``double``).

Dueling architecture (Wang et al. 2016): a shared feature MLP, then a value stream V(s) and an
advantage stream A(s, a), combined as Q = V + A - mean_a A. ``double=True`` uses the double-DQN
target (van Hasselt et al. 2016): the online network picks argmax_a' Q(s', a'), the target network
evaluates it. Defaults are the authors' settings (OFFICIAL_CODE_FACTS): 128 hidden units, lr 3e-3,
batch 64, memory 1e5, epsilon from 1 decaying by 5e-4 per step to 0.01, target network synced
every 10 gradient steps, 800 steps per epoch, 100 epochs.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np
import torch
import torch.nn as nn
from gymnasium import spaces

from spinup_poison.algos.offpolicy import OffPolicyConfig, train_offpolicy
from spinup_poison.utils.config import ConfigError, make_docstring, opt


def mlp(sizes, activation=nn.ReLU, output_activation=nn.Identity) -> nn.Sequential:
    layers = []
    for j in range(len(sizes) - 1):
        act = activation if j < len(sizes) - 2 else output_activation
        layers += [nn.Linear(sizes[j], sizes[j + 1]), act()]
    return nn.Sequential(*layers)


class DuelingQNetwork(nn.Module):
    """Q(s, .) = V(s) + A(s, .) - mean A(s, .), over a shared ReLU feature MLP."""

    def __init__(self, obs_dim: int, n_actions: int, hidden_sizes=(128,)):
        super().__init__()
        self.features = mlp([obs_dim, *hidden_sizes], output_activation=nn.ReLU)
        self.value = nn.Linear(hidden_sizes[-1], 1)
        self.advantage = nn.Linear(hidden_sizes[-1], n_actions)

    def forward(self, obs):
        h = self.features(obs)
        adv = self.advantage(h)
        return self.value(h) + adv - adv.mean(dim=-1, keepdim=True)


@dataclass
class DQNConfig(OffPolicyConfig):
    """Options of ``duel`` and ``double``."""

    algo: str = opt("duel", "Learner name (duel or double).", "algo")
    double: bool = opt(False, "Use the double-DQN target (set by the 'double' learner).", "dbl")
    hidden_sizes: Tuple[int, ...] = opt((128,), "Hidden layer widths of the shared feature MLP.", "hid")
    lr: float = opt(3e-3, "Adam learning rate.", "lr")
    eps_start: float = opt(1.0, "Initial exploration epsilon.", "eps0")
    eps_decay: float = opt(5e-4, "Epsilon decreases by this much per environment step...", "epsd")
    eps_min: float = opt(0.01, "...down to this floor.", "epsmin")
    target_update: int = opt(10, "Copy the online network into the target network every this many gradient steps.", "tu")
    huber: bool = opt(False, "Huber (smooth L1) TD loss instead of mean squared error.", "hub")
    replay_size: int = opt(100_000, "Replay memory capacity (transitions).", "rs")
    batch_size: int = opt(64, "Minibatch size of a gradient step.", "bs")
    start_steps: int = opt(0, "Uniformly random actions for this many first steps (epsilon also explores).", "ss")
    update_after: int = opt(64, "No gradient steps before this many environment steps.", "ua")
    update_every: int = opt(1, "Gradient steps every this many environment steps (one per step).", "ue")
    steps_per_epoch: int = opt(800, "Environment steps per epoch (each epoch ends with test episodes).", "spe")
    epochs: int = opt(100, "Number of epochs; T = epochs x steps_per_epoch.", "ep")


class DQNAgent:
    """Epsilon-greedy dueling (double) DQN over a discrete action space."""

    log_keys = (("LossQ", "avg"), ("QVals", "minmax"))

    def __init__(self, cfg: DQNConfig, observation_space, action_space, seed: int):
        if not isinstance(action_space, spaces.Discrete):
            raise ConfigError(f"{cfg.algo} needs a discrete action space; {cfg.env} has {action_space}")
        self.cfg = cfg
        obs_dim, self.n_actions = int(np.prod(observation_space.shape)), int(action_space.n)
        self.q = DuelingQNetwork(obs_dim, self.n_actions, cfg.hidden_sizes)
        self.q_target = DuelingQNetwork(obs_dim, self.n_actions, cfg.hidden_sizes)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr, foreach=True)
        self.rng = np.random.default_rng(seed)
        self.n_updates = 0
        self.stats = {"LossQ": [], "QVals": []}

    def epsilon(self, t: int) -> float:
        return max(self.cfg.eps_min, self.cfg.eps_start - self.cfg.eps_decay * t)

    @torch.no_grad()
    def act(self, obs) -> int:
        q = self.q(torch.as_tensor(obs, dtype=torch.float32))
        return int(q.argmax())

    def explore(self, obs, t: int) -> int:
        if t < self.cfg.start_steps or self.rng.random() < self.epsilon(t):
            return int(self.rng.integers(self.n_actions))
        return self.act(obs)

    def loss(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """TD loss of a batch and the Q values of the taken actions."""
        q_all = self.q(batch["obs"])
        q = q_all.gather(1, batch["act"].unsqueeze(1)).squeeze(1)
        with torch.no_grad():
            q_next_target = self.q_target(batch["obs2"])
            if self.cfg.double:
                a_next = self.q(batch["obs2"]).argmax(dim=1, keepdim=True)
                q_next = q_next_target.gather(1, a_next).squeeze(1)
            else:
                q_next = q_next_target.max(dim=1).values
            target = batch["rew"] + self.cfg.gamma * (1.0 - batch["done"]) * q_next
        if self.cfg.huber:
            loss = nn.functional.smooth_l1_loss(q, target)
        else:
            loss = ((q - target) ** 2).mean()
        return loss, q

    def update(self, batch, step: int) -> None:
        loss, q = self.loss(batch)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.n_updates += 1
        if self.n_updates % self.cfg.target_update == 0:
            self.q_target.load_state_dict(self.q.state_dict())
        self.stats["LossQ"].append(loss.item())
        self.stats["QVals"].append(q.mean().item())

    def policy_state(self) -> dict:
        return {"q": self.q.state_dict()}

    def load_policy_state(self, state: dict) -> None:
        self.q.load_state_dict(state["q"])

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self.q(torch.as_tensor(obs, dtype=torch.float32)).argmax(dim=1).numpy()


def make_agent(cfg, observation_space, action_space, seed):
    return DQNAgent(cfg, observation_space, action_space, seed)


def train(cfg: DQNConfig, attacker=None) -> dict:
    """Train from a full config (the registry's entry point)."""
    return train_offpolicy(cfg, make_agent, attacker=attacker)


def duel(**options) -> dict:
    from spinup_poison.algos import train as train_named

    return train_named("duel", **options)


def double(**options) -> dict:
    from spinup_poison.algos import train as train_named

    return train_named("double", **options)


duel.__doc__ = make_docstring("Train dueling DQN under a reward-poisoning attack; returns the run's summary.", DQNConfig)
double.__doc__ = make_docstring("Train double dueling DQN under a reward-poisoning attack; returns the run's summary.", DQNConfig)
