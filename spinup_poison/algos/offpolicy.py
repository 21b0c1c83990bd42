"""The one interaction loop of the off-policy family (duel, double, DDPG, TD3, SAC).

An algorithm supplies an agent with:

- ``explore(obs, t)``: the behaviour action at global step t (random warm-up, noise, epsilon);
- ``act(obs)``: the deterministic action for test episodes;
- ``update(batch, step)``: one gradient step on a sampled batch; it stores its own statistics in
  ``agent.stats`` (a dict of lists the loop hands to the logger);
- ``policy_state()``: what ``load_policy`` needs to rebuild the deterministic policy;
- ``log_keys``: the (key, kind) pairs of its statistics for progress.txt.

Everything else, the attacker hook included, is here once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import torch
from gymnasium import spaces

from spinup_poison.algos.common import Callbacks, LoopView, RunContext
from spinup_poison.algos.config import RunConfig
from spinup_poison.utils.config import opt


@dataclass
class OffPolicyConfig(RunConfig):
    """Options shared by the off-policy learners."""

    gamma: float = opt(0.99, "Discount factor.", "g", at_least=0.0, at_most=1.0)
    replay_size: int = opt(1_000_000, "Replay buffer capacity (transitions).", "rs", at_least=1)
    batch_size: int = opt(100, "Minibatch size of a gradient step.", "bs", at_least=1)
    start_steps: int = opt(
        10000, "Uniformly random actions for this many first steps (exploration warm-up).", "ss", at_least=0
    )
    update_after: int = opt(1000, "No gradient steps before this many environment steps.", "ua", at_least=0)
    update_every: int = opt(
        50,
        "Do this many gradient steps every this many environment steps "
        "(one gradient step per env step on average).",
        "ue",
        at_least=1,
    )


class ReplayBuffer:
    """A preallocated FIFO replay buffer; ``sample`` returns torch tensors without extra copies.

    Args:
        obs_dim: flat observation size.
        act_space: the action space (Discrete actions are stored as int64 indices).
        size: capacity.
        seed: seed of the sampling generator.
    """

    def __init__(self, obs_dim: int, act_space: spaces.Space, size: int, seed: int = 0):
        size = int(size)
        self.discrete = isinstance(act_space, spaces.Discrete)
        act_shape = () if self.discrete else act_space.shape
        self.obs = torch.zeros((size, obs_dim), dtype=torch.float32)
        self.obs2 = torch.zeros((size, obs_dim), dtype=torch.float32)
        self.act = torch.zeros((size, *act_shape), dtype=torch.int64 if self.discrete else torch.float32)
        self.rew = torch.zeros(size, dtype=torch.float32)
        self.done = torch.zeros(size, dtype=torch.float32)
        self._np = {k: getattr(self, k).numpy() for k in ("obs", "obs2", "act", "rew", "done")}
        self.ptr, self.size, self.max_size = 0, 0, size
        self.rng = np.random.default_rng(seed)

    def store(self, obs, act, rew: float, obs2, terminated: bool) -> None:
        """Store one transition; ``terminated`` (never ``truncated``) stops bootstrapping."""
        i, n = self.ptr, self._np
        n["obs"][i] = obs
        n["obs2"][i] = obs2
        n["act"][i] = act
        n["rew"][i] = rew
        n["done"][i] = float(terminated)
        self.ptr = (i + 1) % self.max_size
        self.size = min(self.size + 1, self.max_size)

    def sample(self, batch_size: int) -> dict:
        idx = torch.from_numpy(self.rng.integers(0, self.size, size=batch_size))
        return {k: getattr(self, k).index_select(0, idx) for k in ("obs", "obs2", "act", "rew", "done")}


def train_offpolicy(
    cfg: OffPolicyConfig, make_agent: Callable, attacker=None, callbacks: Optional[Callbacks] = None
) -> dict:
    """Train one off-policy learner under the configured attack; returns the run's summary.

    Args:
        cfg: the learner's config (an ``OffPolicyConfig`` subclass with an ``algo`` field).
        make_agent: ``make_agent(cfg, observation_space, action_space, seed)`` -> agent.
        attacker: use this attacker object instead of building one from ``cfg`` (a hook for
            researchers' own attackers and for tests).
        callbacks: optional observers of the loop (``Callbacks``).
    """
    ctx = RunContext(cfg, callbacks=callbacks)
    with ctx.recording_failure():
        return _offpolicy_loop(ctx, cfg, make_agent, attacker)


def _offpolicy_loop(ctx: RunContext, cfg: OffPolicyConfig, make_agent: Callable, attacker) -> dict:
    if attacker is not None:
        ctx.attacker = attacker
    attacker = ctx.attacker
    agent = make_agent(cfg, ctx.obs_space, ctx.act_space, ctx.seed)
    obs_dim = int(np.prod(ctx.obs_space.shape))
    buffer = ReplayBuffer(obs_dim, ctx.act_space, min(cfg.replay_size, cfg.total_steps), seed=ctx.seed)
    logger, env = ctx.logger, ctx.env
    if ctx.callbacks.on_start is not None:
        ctx.callbacks.on_start(LoopView(cfg, agent, buffer, attacker, env))
    on_step = ctx.callbacks.on_step

    o = ctx.reset_train_env(first=True)
    ep_ret = ep_ret_seen = 0.0
    ep_len = 0
    steps_per_epoch, total = cfg.steps_per_epoch, cfg.total_steps
    for t in range(total):
        a = agent.explore(o, t)
        o2, r, terminated, truncated, _ = env.step(a)
        r_seen = attacker(o, a, r)  # the only place a reward can be poisoned
        buffer.store(o, a, r_seen, o2, terminated)
        ep_ret += float(r)
        ep_ret_seen += r_seen
        ep_len += 1
        o = o2
        if terminated or truncated or ep_len >= cfg.max_ep_len:
            attacker.end_episode()
            logger.store(EpRet=ep_ret, PoisonedEpRet=ep_ret_seen, EpLen=ep_len)
            o = ctx.reset_train_env()
            ep_ret = ep_ret_seen = 0.0
            ep_len = 0
        if on_step is not None:
            on_step(t + 1)
        if t + 1 >= cfg.update_after and (t + 1) % cfg.update_every == 0:
            for j in range(cfg.update_every):
                agent.update(buffer.sample(cfg.batch_size), t + 1 - cfg.update_every + j)
        if (t + 1) % steps_per_epoch == 0:
            for key, vals in agent.stats.items():
                logger.store(**{key: vals})
            agent.stats = {k: [] for k in agent.stats}
            ctx.end_epoch((t + 1) // steps_per_epoch, t + 1, agent.policy_state, agent.act, agent.log_keys)
    return ctx.finish(total)


def entry_points(agent_cls) -> tuple[Callable, Callable]:
    """``make_agent`` and ``train`` (the registry's two entry points) for an off-policy agent class."""

    def make_agent(cfg, observation_space, action_space, seed):
        return agent_cls(cfg, observation_space, action_space, seed)

    def train(cfg, attacker=None, callbacks=None) -> dict:
        """Train from a full config; ``attacker`` replaces the configured attack, ``callbacks``
        observe the loop."""
        return train_offpolicy(cfg, make_agent, attacker=attacker, callbacks=callbacks)

    return make_agent, train
