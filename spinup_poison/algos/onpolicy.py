"""The one interaction loop of the on-policy family (PPO), data-parallel over MPI ranks.

Each epoch, every rank plays ``steps_per_epoch / n_ranks`` steps with the current policy into a
GAE-lambda buffer, then the learner updates on it (averaging gradients over ranks). An algorithm
supplies an agent with:

- ``network``: the ``nn.Module`` holding every trained parameter (broadcast from rank 0 at start);
- ``step(obs)``: ``(env_action, stored_action, value, logp)``: the action for ``env.step`` (clipped
  to the box), the sampled action to store (its log-probability is ``logp``), and V(obs);
- ``value(obs)``: V(obs) as a float, to bootstrap truncated episodes and the epoch cut-off;
- ``act(obs)``: the deterministic action for test episodes;
- ``update(data)``: the learner's update on ``GAEBuffer.get()``; it stores its statistics in
  ``agent.stats`` (a dict of lists the loop hands to the logger);
- ``policy_state()``: what ``load_policy`` needs to rebuild the deterministic policy;
- ``log_keys``: the (key, kind) pairs of its statistics for progress.txt.

Episodes are not cut at the epoch's end (unlike Spinning Up, which resets the env there): the
unfinished episode is bootstrapped with V for this epoch's update and goes on in the next epoch,
so episode returns, lengths and the per-episode budget E always refer to whole episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import torch
from gymnasium import spaces

from spinup_poison.algos.common import Callbacks, LoopView, RunContext
from spinup_poison.algos.config import RunConfig
from spinup_poison.utils import mpi
from spinup_poison.utils.config import ConfigError, opt


@dataclass
class OnPolicyConfig(RunConfig):
    """Options shared by the on-policy learners."""

    cpu: int = opt(
        1,
        "Number of MPI ranks that collect experience in parallel (data parallelism; "
        "steps_per_epoch is split evenly over them, gradients are averaged). N > 1 "
        "relaunches the run under mpiexec -n N; needs mpi4py (pip install -e '.[mpi]').",
        "cpu",
        at_least=1,
    )
    gamma: float = opt(0.99, "Discount factor.", "g", at_least=0.0, at_most=1.0)
    lam: float = opt(
        0.97,
        "GAE lambda: 0 = one-step TD advantages, 1 = Monte-Carlo advantages.",
        "lam",
        at_least=0.0,
        at_most=1.0,
    )
    steps_per_epoch: int = opt(
        4000,
        "Environment steps per epoch, all ranks together (each rank plays "
        "steps_per_epoch / cpu); one policy update per epoch.",
        "spe",
    )
    epochs: int = opt(
        150,
        "Number of epochs; T = epochs x steps_per_epoch (150 x 4000 = the paper's 600k steps on MuJoCo).",
        "ep",
    )


def discount_cumsum(x: np.ndarray, discount: float) -> np.ndarray:
    """y[t] = sum_k discount^k x[t+k] (a reversed discounted running sum)."""
    out = np.zeros(len(x), dtype=np.float64)
    acc = 0.0
    for t in range(len(x) - 1, -1, -1):
        acc = float(x[t]) + discount * acc
        out[t] = acc
    return out


class GAEBuffer:
    """One rank's on-policy experience of an epoch, with GAE-lambda advantages and returns-to-go.

    Args:
        obs_dim: flat observation size.
        act_space: the action space (Discrete actions are stored as int64 indices).
        size: steps this rank plays per epoch.
        gamma: discount factor.
        lam: GAE lambda.
    """

    def __init__(
        self, obs_dim: int, act_space: spaces.Space, size: int, gamma: float = 0.99, lam: float = 0.97
    ):
        discrete = isinstance(act_space, spaces.Discrete)
        act_shape = () if discrete else act_space.shape
        self.obs = np.zeros((size, obs_dim), dtype=np.float32)
        self.act = np.zeros((size, *act_shape), dtype=np.int64 if discrete else np.float32)
        self.rew = np.zeros(size, dtype=np.float32)  # the rewards the agent saw (poisoned)
        self.val = np.zeros(size, dtype=np.float32)
        self.logp = np.zeros(size, dtype=np.float32)
        self.adv = np.zeros(size, dtype=np.float32)
        self.ret = np.zeros(size, dtype=np.float32)
        self.gamma, self.lam = gamma, lam
        self.ptr, self.path_start, self.max_size = 0, 0, size

    def store(self, obs, act, rew: float, val: float, logp: float) -> None:
        """Store one step: observation, stored action, observed reward, V(obs), log pi(act|obs)."""
        if self.ptr >= self.max_size:
            raise RuntimeError("GAEBuffer is full; call get() at the end of the epoch")
        i = self.ptr
        self.obs[i] = np.ravel(obs)
        self.act[i] = act
        self.rew[i] = rew
        self.val[i] = val
        self.logp[i] = logp
        self.ptr += 1

    def finish_path(self, last_val: float = 0.0) -> None:
        """Close the current trajectory piece: GAE advantages and rewards-to-go for its steps.

        Args:
            last_val: V of the state after the piece's last step: 0 when the episode terminated,
                V(s_T) when it was truncated (time limit, max_ep_len) or cut by the epoch's end.
        """
        sl = slice(self.path_start, self.ptr)
        rews = np.append(self.rew[sl].astype(np.float64), last_val)
        vals = np.append(self.val[sl].astype(np.float64), last_val)
        deltas = rews[:-1] + self.gamma * vals[1:] - vals[:-1]
        self.adv[sl] = discount_cumsum(deltas, self.gamma * self.lam)
        self.ret[sl] = discount_cumsum(rews, self.gamma)[:-1]
        self.path_start = self.ptr

    def get(self) -> dict:
        """The epoch's data as tensors, advantages normalised with mean/std pooled over ranks; resets."""
        if self.ptr != self.max_size or self.path_start != self.ptr:
            raise RuntimeError("GAEBuffer.get() needs a full buffer whose last path is finished")
        self.ptr, self.path_start = 0, 0
        mean, std = mpi.mean_std(self.adv)
        adv = (self.adv - mean) / (std + 1e-8)
        return {
            "obs": torch.from_numpy(self.obs.copy()),
            "act": torch.from_numpy(self.act.copy()),
            "ret": torch.from_numpy(self.ret.copy()),
            "adv": torch.from_numpy(adv.astype(np.float32)),
            "logp": torch.from_numpy(self.logp.copy()),
        }


def local_steps_per_epoch(steps_per_epoch: int, n_ranks: int) -> int:
    """Steps each rank plays per epoch; a ConfigError unless they split evenly and are >= 1."""
    if steps_per_epoch < n_ranks:
        raise ConfigError(
            f"--steps_per_epoch {steps_per_epoch} is too small for {n_ranks} MPI ranks: "
            f"each rank needs at least one step per epoch"
        )
    if steps_per_epoch % n_ranks:
        lo = steps_per_epoch // n_ranks * n_ranks
        raise ConfigError(
            f"--steps_per_epoch {steps_per_epoch} does not split evenly over {n_ranks} "
            f"MPI ranks (--cpu); use a multiple of {n_ranks}, e.g. {lo} or {lo + n_ranks}"
        )
    return steps_per_epoch // n_ranks


def train_onpolicy(cfg, make_agent: Callable, attacker=None, callbacks: Optional[Callbacks] = None) -> dict:
    """Train one on-policy learner under the configured attack; returns the run's summary.

    Args:
        cfg: the learner's config (an ``OnPolicyConfig`` subclass with an ``algo`` field).
        make_agent: ``make_agent(cfg, observation_space, action_space, seeds)`` -> agent (one seed).
        attacker: use this attacker object instead of building one from ``cfg`` (a hook for
            researchers' own attackers and for tests). Under MPI each rank needs its own.
        callbacks: optional observers of the loop (``Callbacks``); ``on_start`` sees the GAE buffer.
    """
    n_ranks = mpi.num_procs()
    cpu = getattr(cfg, "cpu", n_ranks)
    if cpu != n_ranks:
        raise ConfigError(
            f"this run has {n_ranks} MPI rank(s) but --cpu {cpu}; give --cpu {n_ranks} "
            f"(or start it without mpiexec and let --cpu launch the ranks)"
        )
    local_steps = local_steps_per_epoch(cfg.steps_per_epoch, n_ranks)
    ctx = RunContext(cfg, callbacks=callbacks)
    with ctx.recording_failure():
        return _onpolicy_loop(ctx, cfg, make_agent, attacker, local_steps)


def _onpolicy_loop(ctx: RunContext, cfg, make_agent: Callable, attacker, local_steps: int) -> dict:
    if attacker is not None:
        ctx.attacker = attacker
    attacker = ctx.attacker
    agent = make_agent(cfg, ctx.obs_space, ctx.act_space, [ctx.seed])
    mpi.broadcast_parameters(agent.network)  # ranks start identical; averaged gradients keep them so
    obs_dim = int(np.prod(ctx.obs_space.shape))
    buffer = GAEBuffer(obs_dim, ctx.act_space, local_steps, cfg.gamma, cfg.lam)
    logger, env = ctx.logger, ctx.env
    if ctx.callbacks.on_start is not None:
        ctx.callbacks.on_start(LoopView(cfg, agent, buffer, attacker, env))
    on_step = ctx.callbacks.on_step

    first_epoch = 1
    if ctx.resume is None:
        o = ctx.reset_train_env(first=True)
        ep_ret = ep_ret_seen = 0.0
        ep_len = 0
    else:  # the epoch's buffer is empty at a checkpoint: the episode in progress is all there is
        learner = ctx.restore(ctx.resume)
        agent.load_state(learner["agent"])
        attacker = ctx.attacker
        o = ctx.replay_episode(ctx.episode_start, ctx.episode_actions)
        ep_ret, ep_ret_seen, ep_len = learner["ep"]
        first_epoch = ctx.resume["epoch"] + 1
        ctx.resume = None
    for epoch in range(first_epoch, cfg.epochs + 1):
        for t in range(local_steps):
            a_env, a_store, v, logp = agent.step(o)
            ctx.episode_actions.append(a_env)  # a checkpoint replays the episode in progress
            o2, r, terminated, truncated, _ = env.step(a_env)
            r_seen = attacker(o, a_env, r)  # the only place a reward can be poisoned
            buffer.store(o, a_store, r_seen, v, logp)
            ep_ret += float(r)
            ep_ret_seen += r_seen
            ep_len += 1
            o = o2
            if terminated or truncated or ep_len >= cfg.max_ep_len:
                # A terminal state has no future; a time limit does, so bootstrap it with V.
                buffer.finish_path(0.0 if terminated else agent.value(o2))
                attacker.end_episode()
                logger.store(EpRet=ep_ret, PoisonedEpRet=ep_ret_seen, EpLen=ep_len)
                o = ctx.reset_train_env()
                ep_ret = ep_ret_seen = 0.0
                ep_len = 0
            elif t == local_steps - 1:
                buffer.finish_path(agent.value(o))  # epoch cut-off; the episode goes on next epoch
            if on_step is not None:
                on_step((epoch - 1) * local_steps + t + 1)
        agent.update(buffer.get())
        for key, vals in agent.stats.items():
            logger.store(**{key: vals})
        agent.stats = {k: [] for k in agent.stats}
        ctx.end_epoch(epoch, epoch * cfg.steps_per_epoch, agent.policy_state, agent.act, agent.log_keys)
        if (
            cfg.checkpoint_every
            and epoch % cfg.checkpoint_every == 0
            and epoch < cfg.epochs
            and ctx.n_ranks == 1
        ):
            ctx.write_checkpoint(epoch, {"agent": agent.state(), "ep": (ep_ret, ep_ret_seen, ep_len)})
    mpi.write_parameter_digest(agent.network)
    return ctx.finish(cfg.total_steps)
