"""Dueling DQN and double dueling DQN (the paper's discrete learners, ``duel`` and ``double``).

Dueling architecture (Wang et al. 2016): a shared feature MLP, then a value stream V(s) and an
advantage stream A(s, a), combined as Q = V + A - mean_a A. ``double=True`` uses the double-DQN
target (van Hasselt et al. 2016): the online network picks argmax_a' Q(s', a'), the target network
evaluates it. Defaults are the authors' settings (docs/paper_notes.md): 128 hidden units, lr 3e-3,
batch 64, memory 1e5, epsilon from 1 decaying by 5e-4 per step to 0.01, target network synced
every 10 gradient steps, 800 steps per epoch, 100 epochs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np
import torch
import torch.nn as nn

from spinup_poison.algos.nets import make_adam, mlp
from spinup_poison.algos.offpolicy import OffPolicyConfig, entry_points
from spinup_poison.algos.registry import user_function
from spinup_poison.utils.config import opt
from spinup_poison.utils.envs import require_discrete_actions, require_flat_box_observations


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
    hidden_sizes: Tuple[int, ...] = opt(
        (128,), "Hidden layer widths of the shared feature MLP.", "hid", at_least=1
    )
    lr: float = opt(3e-3, "Adam learning rate.", "lr", above=0.0)
    eps_start: float = opt(1.0, "Initial exploration epsilon.", "eps0", at_least=0.0, at_most=1.0)
    eps_decay: float = opt(
        5e-4, "Epsilon decreases by this much per environment step...", "epsd", at_least=0.0
    )
    eps_min: float = opt(0.01, "...down to this floor.", "epsmin", at_least=0.0, at_most=1.0)
    target_update: int = opt(
        10,
        "Copy the online network into the target network every this many gradient steps.",
        "tu",
        at_least=1,
    )
    huber: bool = opt(False, "Huber (smooth L1) TD loss instead of mean squared error.", "hub")
    replay_size: int = opt(100_000, "Replay memory capacity (transitions).", "rs", at_least=1)
    batch_size: int = opt(64, "Minibatch size of a gradient step.", "bs", at_least=1)
    start_steps: int = opt(
        0, "Uniformly random actions for this many first steps (epsilon also explores).", "ss", at_least=0
    )
    update_after: int = opt(64, "No gradient steps before this many environment steps.", "ua", at_least=0)
    update_every: int = opt(
        1, "Gradient steps every this many environment steps (one per step).", "ue", at_least=1
    )
    steps_per_epoch: int = opt(
        800, "Environment steps per epoch (each epoch ends with test episodes).", "spe", at_least=1
    )
    epochs: int = opt(100, "Number of epochs; T = epochs x steps_per_epoch.", "ep", at_least=1)


class FlatDuelingQ:
    """The dueling Q network with all parameters in one flat tensor and a hand-written backward.

    Same function as ``DuelingQNetwork`` (and initialised from one), reparametrised for speed:
    the value and advantage heads are one (hidden x 1+n) matrix, layers compute ``x @ W + b``,
    and the gradient of the TD loss is written out (a few matrix products) instead of taped by
    autograd. One flat tensor means one fused Adam step and one copy to sync the target network;
    numpy views of it give allocation-free acting. ``tests/test_speed_equivalence.py`` checks
    losses and gradients against the autograd reference.

    Args:
        reference: a ``DuelingQNetwork`` whose weights (and sizes) to take.
    """

    def __init__(self, reference: DuelingQNetwork):
        linears = [m for m in reference.features if isinstance(m, nn.Linear)]
        self.sizes = [linears[0].in_features] + [m.out_features for m in linears]
        self.n_actions = reference.advantage.out_features
        shapes = [(i, o) for i, o in zip(self.sizes[:-1], self.sizes[1:])] + [
            (self.sizes[-1], 1 + self.n_actions)
        ]
        self.shapes = shapes
        self.theta = torch.zeros(sum(i * o + o for i, o in shapes))
        self.layers = self.views(self.theta)  # (W (in, out), b (out,)); the last one is the joint head
        self.np_layers = [(W.numpy(), b.numpy()) for W, b in self.layers]  # live views, no copies
        self.load_state_dict(reference.state_dict())

    def views(self, flat: torch.Tensor) -> list:
        """(W, b) views into a flat tensor of this network's layout (parameters or gradients)."""
        out, k = [], 0
        for i, o in self.shapes:
            out.append((flat[k : k + i * o].view(i, o), flat[k + i * o : k + i * o + o]))
            k += i * o + o
        return out

    def load_state_dict(self, sd: dict) -> None:
        """Copy weights saved in ``DuelingQNetwork``'s format."""
        with torch.no_grad():
            for j, (W, b) in enumerate(self.layers[:-1]):
                W.copy_(sd[f"features.{2 * j}.weight"].t())
                b.copy_(sd[f"features.{2 * j}.bias"])
            W, b = self.layers[-1]
            W[:, :1].copy_(sd["value.weight"].t())
            W[:, 1:].copy_(sd["advantage.weight"].t())
            b[:1].copy_(sd["value.bias"])
            b[1:].copy_(sd["advantage.bias"])

    def state_dict(self) -> dict:
        """The weights in ``DuelingQNetwork``'s format (what model files hold)."""
        sd = {}
        for j, (W, b) in enumerate(self.layers[:-1]):
            sd[f"features.{2 * j}.weight"] = W.t().clone()
            sd[f"features.{2 * j}.bias"] = b.clone()
        W, b = self.layers[-1]
        sd.update(
            {
                "value.weight": W[:, :1].t().clone(),
                "value.bias": b[:1].clone(),
                "advantage.weight": W[:, 1:].t().clone(),
                "advantage.bias": b[1:].clone(),
            }
        )
        return sd

    def forward(self, x: torch.Tensor, keep: bool = False):
        """Q(x, .); with ``keep`` also the activations the backward pass needs."""
        hs = [x]
        h = x
        for W, b in self.layers[:-1]:
            h = torch.addmm(b, h, W).clamp_(min=0.0)
            hs.append(h)
        W, b = self.layers[-1]
        out = torch.addmm(b, h, W)
        adv = out[:, 1:]
        q = adv - adv.mean(dim=1, keepdim=True) + out[:, :1]
        return (q, hs) if keep else q

    def backward(self, hs: list, dq: torch.Tensor, grad_views: list) -> None:
        """Write d loss / d theta into ``grad_views`` (``views`` of a flat gradient), given
        d loss / d Q (B x n) and the activations kept by ``forward``."""
        # Q = V + A - mean(A): dV = sum_a dQ, dA = dQ - mean_a dQ.
        dv = dq.sum(dim=1, keepdim=True)
        d = torch.cat([dv, dq - dv / self.n_actions], dim=1)
        for j in range(len(self.layers) - 1, -1, -1):
            W, _ = self.layers[j]
            gW, gb = grad_views[j]
            torch.mm(hs[j].t(), d, out=gW)
            torch.sum(d, dim=0, out=gb)
            if j > 0:
                d = torch.mm(d, W.t()).mul_(hs[j] > 0)

    def act(self, obs: np.ndarray) -> int:
        """Greedy action for one observation, in numpy (argmax Q = argmax A)."""
        h = np.asarray(obs, dtype=np.float32)
        for W, b in self.np_layers[:-1]:
            h = h @ W + b
            np.maximum(h, 0.0, out=h)
        W, b = self.np_layers[-1]
        return int(np.argmax(h @ W[:, 1:] + b[1:]))


class DQNAgent:
    """Epsilon-greedy dueling (double) DQN over a discrete action space."""

    log_keys = (("LossQ", "avg"), ("QVals", "minmax"))

    def __init__(self, cfg: DQNConfig, observation_space, action_space, seed: int):
        check_config(cfg, observation_space, action_space)
        self.cfg = cfg
        obs_dim, self.n_actions = int(np.prod(observation_space.shape)), int(action_space.n)
        self.q = FlatDuelingQ(DuelingQNetwork(obs_dim, self.n_actions, cfg.hidden_sizes))
        self.q_target = FlatDuelingQ(DuelingQNetwork(obs_dim, self.n_actions, cfg.hidden_sizes))
        self.q_target.theta.copy_(self.q.theta)
        self.param = nn.Parameter(self.q.theta, requires_grad=False)  # shares theta's storage
        self.param.grad = torch.zeros_like(self.q.theta)
        self.grad_views = self.q.views(self.param.grad)
        self.opt = make_adam([self.param], cfg.lr)
        self.rng = np.random.default_rng(seed)
        self.n_updates = 0
        self.stats = {"LossQ": [], "QVals": []}

    def epsilon(self, t: int) -> float:
        return max(self.cfg.eps_min, self.cfg.eps_start - self.cfg.eps_decay * t)

    def act(self, obs) -> int:
        return self.q.act(obs)

    def explore(self, obs, t: int) -> int:
        if t < self.cfg.start_steps or self.rng.random() < self.epsilon(t):
            return int(self.rng.integers(self.n_actions))
        return self.q.act(obs)

    @torch.no_grad()
    def td_target(self, batch) -> torch.Tensor:
        q_next_target = self.q_target.forward(batch["obs2"])
        if self.cfg.double:
            a_next = self.q.forward(batch["obs2"]).argmax(dim=1, keepdim=True)
            q_next = q_next_target.gather(1, a_next).squeeze(1)
        else:
            q_next = q_next_target.amax(dim=1)
        return batch["rew"] + self.cfg.gamma * (1.0 - batch["done"]) * q_next

    @torch.no_grad()
    def loss_and_grad(self, batch):
        """(TD loss, Q of the taken actions); the loss's gradient is left in ``self.param.grad``."""
        target = self.td_target(batch)
        q_all, hs = self.q.forward(batch["obs"], keep=True)
        idx = batch["act"].unsqueeze(1)
        q = q_all.gather(1, idx).squeeze(1)
        err = q - target
        n = len(err)
        if self.cfg.huber:
            a = err.abs()
            loss = torch.where(a < 1.0, 0.5 * err * err, a - 0.5).mean()
            g = err.clamp(-1.0, 1.0) / n
        else:
            loss = (err * err).mean()
            g = err * (2.0 / n)
        dq = torch.zeros_like(q_all).scatter_(1, idx, g.unsqueeze(1))
        self.q.backward(hs, dq, self.grad_views)
        return loss, q

    def update(self, batch, step: int) -> None:
        """One gradient step on ``batch``, then the target sync every ``target_update`` steps.

        Args:
            batch: a ``ReplayBuffer.sample`` dict of tensors (obs, act, rew, obs2, done).
            step: the global environment step it belongs to (unused: the agent counts its own updates).
        """
        loss, q = self.loss_and_grad(batch)
        self.opt.step()
        self.n_updates += 1
        if self.n_updates % self.cfg.target_update == 0:
            self.q_target.theta.copy_(self.q.theta)
        self.stats["LossQ"].append(loss.item())
        self.stats["QVals"].append(q.mean().item())

    def policy_state(self) -> dict:
        return {"q": self.q.state_dict()}

    def load_policy_state(self, state: dict) -> None:
        self.q.load_state_dict(state["q"])

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self.q.forward(torch.as_tensor(obs, dtype=torch.float32)).argmax(dim=1).numpy()


def check_config(cfg: DQNConfig, observation_space, action_space) -> None:
    """The spaces dueling DQN needs (flat Box observations, Discrete actions), before anything runs."""
    require_flat_box_observations(cfg.algo, cfg.env, observation_space)
    require_discrete_actions(cfg.algo, cfg.env, action_space)


make_agent, train = entry_points(DQNAgent)


duel = user_function(
    "duel", DQNConfig, "Train dueling DQN under a reward-poisoning attack; returns the run's summary."
)
double = user_function(
    "double",
    DQNConfig,
    "Train double dueling DQN under a reward-poisoning attack; returns the run's summary.",
)
