"""``python -m spinup_poison.bench``: the project's speed benchmark (a benchmark, never a timed test).

One process and one torch thread per measurement. For each learner at the paper's settings (TD3,
SAC, DDPG and PPO on Hopper-v5; duel and double on CartPole-v1) it reports:

- environment steps per second in the steady state (after the warm-up phase), through the real
  training loop, and the same figure for Stable-Baselines3 at the same settings, measured in the
  same command, with the ratio;
- microseconds per gradient step, ours and SB3's;
- the arithmetic floor of one gradient step: the time of the matrix products that step must do at
  those shapes (timed with torch.mm in this process), and the ratio of the real step to it;
- the attacker's share of a training step, per strategy;
- a grid of two variants on ``--workers 2`` against ``--workers 1``.

Options: ``--only NAME ...`` (learners), ``--steps N`` (measured env steps per learner),
``--repeats K`` (best of K), ``--no_sb3``, ``--tiny`` (a seconds-long configuration for the test
suite), ``--skip_workers`` / ``--workers_only`` (leave out, or measure only, the two-worker grid),
``--out FILE.json`` (also write the rows as JSON).
Stable-Baselines3 is a benchmark-only extra (``pip install -e '.[bench]'``); without it the SB3
columns are left empty.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np
import torch

from spinup_poison.algos import Callbacks, algo_module, learner_entry, make_config, sb3_impl, train_pack
from spinup_poison.algos.common import RunContext
from spinup_poison.algos.device import check_device, run_device
from spinup_poison.algos.dqn import DuelingQNetwork
from spinup_poison.algos.nets import flushing_denormals
from spinup_poison.algos.offpolicy import ReplayBuffer, make_buffer, sample_pack
from spinup_poison.algos.onpolicy import GAEBuffer
from spinup_poison.attacks import AttackConfig, AttackContext, build_attacker
from spinup_poison.attacks.presets import preset_values
from spinup_poison.attacks.registry import attack_entries
from spinup_poison.experiments.grid import expand_grid, run_grid
from spinup_poison.utils.envs import make_env
from spinup_poison.utils.files import atomic_write_json
from spinup_poison.utils.flags import Flag, exit_status, parse_command

ENVS = {
    "td3": "Hopper-v5",
    "sac": "Hopper-v5",
    "ddpg": "Hopper-v5",
    "ppo": "Hopper-v5",
    "duel": "CartPole-v1",
    "double": "CartPole-v1",
}
# Targets: member-steps per second against SB3's steps per second, by learner and pack size.
TARGETS = {
    1: {"td3": 1.8, "ddpg": 1.8, "sac": 1.8, "duel": 3.0, "double": 3.0, "ppo": 1.5},
    8: {"td3": 2.5, "ddpg": 2.5, "sac": 3.0, "duel": 10.0, "double": 10.0, "ppo": 3.0},
}
FLOOR_TARGET = 1.5  # at pack 8: a member's in-loop gradient step within 1.5x its matrix floor


@dataclass
class Measurement:
    """How long the benchmark measures (not an experiment's scale: ``cli.paper_items.Scale``)."""

    steps: int  # measured env steps (off-policy, DQN)
    warmup: int  # env steps before the measured window (random actions, no updates before it)
    ppo_epoch: int  # steps per PPO epoch (one warm-up epoch, one measured)
    grad_steps: int  # gradient steps timed in isolation
    repeats: int


FULL = Measurement(steps=4000, warmup=1000, ppo_epoch=4000, grad_steps=300, repeats=1)
TINY = Measurement(steps=100, warmup=100, ppo_epoch=200, grad_steps=10, repeats=1)


def is_dqn(algo: str) -> bool:
    """Whether learner ``algo`` is of the DQN family (its entry's ``family``).

    Args:
        algo: a registered learner.
    """
    return learner_entry(algo).family == "dqn"


# -- our learners, through the real loop ---------------------------------------------------
def paper_options(algo: str, scale: Measurement, device: str = "cpu") -> dict:
    """The paper's settings with a short warm-up: one epoch of ``warmup + steps`` env steps (PPO: two
    epochs of ``ppo_epoch``); random actions and no updates during the warm-up; our learner on
    ``device``."""
    # The process's denormal setting (``--flush_denormal``) is every run's too: SB3 and ours alike.
    opts = dict(
        env=ENVS[algo], verbose=False, num_test_episodes=1, seed=0, flush_denormal=flushing_denormals()
    )
    if device != "cpu":
        opts["device"] = device
    if algo == "ppo":
        return {**opts, "epochs": 2, "steps_per_epoch": scale.ppo_epoch}
    opts.update(epochs=1, steps_per_epoch=scale.warmup + scale.steps)
    if learner_entry(algo).random_warmup:
        opts.update(start_steps=scale.warmup, update_after=scale.warmup)
    return opts


def loop_measure(algo: str, scale: Measurement, pack: int = 1, device: str = "cpu") -> tuple[float, float]:
    """(member-steps per second, µs per gradient step per member) of the real training loop in the
    steady state (after the warm-up; test episodes excluded), for a pack of ``pack`` seeds on
    ``device``, observed through the loop's callbacks. PPO: its second epoch (rollout and update),
    one run."""
    opts = paper_options(algo, scale, device)
    with tempfile.TemporaryDirectory() as d:
        if algo == "ppo":
            return _ppo_loop_measure(opts, scale, pack, d), float("nan")
        stamps, update_s = {}, []
        start, end = scale.warmup, scale.warmup + scale.steps
        edges = {start: "start", end: "end"}

        def on_step(t: int) -> None:  # stamps the window's edges; one dict lookup a step
            edge = edges.get(t)
            if edge is not None:
                stamps[edge] = time.perf_counter()

        def on_update(seconds: float) -> None:
            if "start" in stamps and "end" not in stamps:
                update_s.append(seconds)

        opts.pop("seed")
        cfgs = [make_config(algo, seed=s, output_dir=os.path.join(d, f"m{s}"), **opts) for s in range(pack)]
        train_pack(cfgs, callbacks=Callbacks(on_step=on_step, on_update=on_update))
    window = stamps["end"] - stamps["start"]
    return pack * scale.steps / window, 1e6 * sum(update_s) / max(len(update_s), 1) / pack


def _ppo_loop_measure(opts: dict, scale: Measurement, pack: int, folder: str) -> float:
    """PPO's member-steps per second in its second epoch (every member's rollout and update, their
    test episodes excluded), for a pack of ``pack`` seeds."""
    stamps, test_s = {}, []
    start = scale.ppo_epoch + 1  # the second epoch's first step

    def on_step(t: int) -> None:
        if t == start and "start" not in stamps:
            stamps["start"] = time.perf_counter()

    def on_epoch(epoch: int, row: dict) -> None:
        if epoch == 2:  # once per member, after its update and test episodes
            stamps["end"] = time.perf_counter()
            test_s.append(float(row["TestTime"]))

    opts = {k: v for k, v in opts.items() if k != "seed"}
    cfgs = [make_config("ppo", seed=s, output_dir=os.path.join(folder, f"m{s}"), **opts) for s in range(pack)]
    train_pack(cfgs, callbacks=Callbacks(on_step=on_step, on_epoch=on_epoch))
    return pack * (scale.ppo_epoch - 1) / (stamps["end"] - stamps["start"] - sum(test_s))


def ours_grad_step_us(algo: str, scale: Measurement, pack: int = 1, device: str = "cpu") -> float:
    """Microseconds per gradient step per member of our agent on a filled buffer (on ``device``), in
    isolation (PPO: one pi+v iteration)."""
    cfg = make_config(algo, **paper_options(algo, scale, device))
    env = make_env(cfg.env)
    agent = algo_module(algo).make_agent(cfg, env.observation_space, env.action_space, list(range(pack)))
    if algo == "ppo":
        return _ppo_grad_step_us(agent, env, cfg, scale)
    buffers = [
        make_buffer(int(np.prod(env.observation_space.shape)), env.action_space, 10000, k, run_device(cfg))
        for k in range(pack)
    ]
    o, _ = env.reset(seed=0)
    for _ in range(2000):
        a = env.action_space.sample()
        o2, r, term, trunc, _ = env.step(a)
        for buf in buffers:
            buf.store(o, a, float(r), o2, term)
        o = o2 if not (term or trunc) else env.reset()[0]
    batches = [sample_pack(buffers, cfg.batch_size) for _ in range(8)]
    for i in range(10):
        agent.update(batches[i % 8])
    best = np.inf
    for _ in range(scale.repeats):
        t0 = time.perf_counter()
        for i in range(scale.grad_steps):
            agent.update(batches[i % 8])
        best = min(best, (time.perf_counter() - t0) / scale.grad_steps)
    env.close()
    return best * 1e6 / pack


def dqn_reference_grad_step_us(algo: str, scale: Measurement) -> float:
    """The same DQN update written plainly (nn.Module + autograd + per-tensor Adam), for the ratio
    that the flat fast path buys (the formulations are checked equal in test_speed_equivalence)."""

    cfg = make_config(algo, env=ENVS[algo])
    q, q_t = DuelingQNetwork(4, 2, cfg.hidden_sizes), DuelingQNetwork(4, 2, cfg.hidden_sizes)
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr, foreach=True)
    g = torch.Generator().manual_seed(0)
    batch = {
        "obs": torch.randn(cfg.batch_size, 4, generator=g),
        "obs2": torch.randn(cfg.batch_size, 4, generator=g),
        "act": torch.randint(0, 2, (cfg.batch_size,), generator=g),
        "rew": torch.randn(cfg.batch_size, generator=g),
        "done": torch.zeros(cfg.batch_size),
    }

    def step(i):
        qs = q(batch["obs"]).gather(1, batch["act"][:, None]).squeeze(1)
        with torch.no_grad():
            qt = q_t(batch["obs2"])
            nxt = (
                qt.gather(1, q(batch["obs2"]).argmax(1, keepdim=True)).squeeze(1)
                if cfg.double
                else qt.max(1).values
            )
            y = batch["rew"] + cfg.gamma * (1 - batch["done"]) * nxt
        loss = ((qs - y) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i % cfg.target_update == 0:
            q_t.load_state_dict(q.state_dict())
        return loss.item(), qs.mean().item()

    for i in range(10):
        step(i)
    best = np.inf
    for _ in range(scale.repeats):
        t0 = time.perf_counter()
        for i in range(scale.grad_steps):
            step(i)
        best = min(best, (time.perf_counter() - t0) / scale.grad_steps)
    return best * 1e6


def _ppo_grad_step_us(agent, env, cfg, scale) -> float:
    """One policy step plus one value step on a full epoch's batch (PPO's unit of gradient work)."""

    n = scale.ppo_epoch
    buf = GAEBuffer(int(np.prod(env.observation_space.shape)), env.action_space, n, cfg.gamma, cfg.lam)
    o, _ = env.reset(seed=0)
    for t in range(n):
        a_env, a, v, logp = agent.step(o)
        o2, r, term, trunc, _ = env.step(a_env)
        buf.store(o, a, float(r), v, logp)
        o = o2
        if term or trunc or t == n - 1:
            buf.finish_path(0.0 if term else agent.value(o2))
            o, _ = env.reset()
    data = buf.get()

    def step():
        loss, _ = agent._loss_pi(data)
        agent.pi_opt.zero_grad(set_to_none=True)
        loss.backward()
        agent.pi_opt.step()
        loss_v = agent._loss_v(data)
        agent.v_opt.zero_grad(set_to_none=True)
        loss_v.backward()
        agent.v_opt.step()

    step()
    best = np.inf
    for _ in range(scale.repeats):
        t0 = time.perf_counter()
        for _ in range(max(scale.grad_steps // 10, 3)):
            step()
        best = min(best, (time.perf_counter() - t0) / max(scale.grad_steps // 10, 3))
    env.close()
    return best * 1e6


def sb3_ppo_grad_step_us(model, scale) -> float:
    """SB3's PPO: one pass of its joint policy/value loss over the same batch size."""
    t0 = time.perf_counter()
    model.n_epochs = 3
    model.target_kl = None  # time three full passes, not an early stop
    model.train()
    return (time.perf_counter() - t0) / 3 * 1e6


# -- arithmetic floor ---------------------------------------------------------------------
def mlp_matmuls(sizes, B: int, weight_grads: bool, input_grad: bool) -> list[tuple[int, int, int]]:
    """(m, k, n) of every matrix product of a forward (+ backward) pass of an MLP on a batch of B.

    Forward: B x in @ in x out per layer. Backward: the weight gradient (out x B @ B x in) of each
    layer when ``weight_grads``, and the input gradient (B x out @ out x in) of every layer but the
    first (the first too when ``input_grad``, e.g. a critic differentiated w.r.t. its action input).
    """
    shapes = [(B, i, o) for i, o in zip(sizes[:-1], sizes[1:])]
    if weight_grads or input_grad:
        for j, (i, o) in enumerate(zip(sizes[:-1], sizes[1:])):
            if weight_grads:
                shapes.append((o, B, i))
            if j > 0 or input_grad:
                shapes.append((B, o, i))
    return shapes


def update_matmuls(algo: str, obs_dim: int, act_dim: int, hidden=(256, 256), B: int = 100) -> list:
    """The matrix products one gradient step must do (averaged over TD3's policy delay)."""
    actor = [obs_dim, *hidden, act_dim]
    critic = [obs_dim + act_dim, *hidden, 1]
    f = lambda s: mlp_matmuls(s, B, False, False)  # forward only (targets, no grad)
    if algo in ("td3", "sac"):
        sac_actor = [obs_dim, *hidden, 2 * act_dim]  # mean and log-std heads
        pol = sac_actor if algo == "sac" else actor
        critic_step = f(pol) + 2 * f(critic) + 2 * mlp_matmuls(critic, B, True, False)
        # Policy step: actor fwd+bwd, critic(s) fwd and input-gradient only (critic weights frozen).
        n_q = 2 if algo == "sac" else 1
        policy_step = mlp_matmuls(pol, B, True, False) + n_q * _input_grad_only(critic, B)
        if algo == "td3":
            return critic_step + [("half",) + s for s in policy_step]  # every other step
        return critic_step + policy_step
    if algo == "ddpg":
        return (
            f(actor)
            + f(critic)
            + mlp_matmuls(critic, B, True, False)
            + mlp_matmuls(actor, B, True, False)
            + _input_grad_only(critic, B)
        )
    raise ValueError(algo)


def _input_grad_only(sizes, B):
    shapes = [(B, i, o) for i, o in zip(sizes[:-1], sizes[1:])]
    shapes += [(B, o, i) for i, o in zip(sizes[:-1], sizes[1:])]
    return shapes


def dqn_matmuls(obs_dim: int, n_actions: int, hidden: int = 128, B: int = 64, double: bool = False) -> list:
    """Dueling net = feature layer (obs -> hidden) and two heads (hidden -> 1, hidden -> n)."""
    fwd = [(B, obs_dim, hidden), (B, hidden, 1), (B, hidden, n_actions)]
    weight_grads = [(hidden, B, obs_dim), (1, B, hidden), (n_actions, B, hidden)]
    head_input_grads = [(B, 1, hidden), (B, n_actions, hidden)]
    online = fwd + weight_grads + head_input_grads
    return online + fwd + (fwd if double else [])  # + target net on s' (+ online argmax on s')


def time_matmuls(shapes, repeats: int = 100, members: int = 1) -> float:
    """Seconds per member for the products (each timed alone, best of 5 rounds; 'half' entries count
    half); for a pack, each product is one ``bmm`` over the members, as the pack computes it.

    Args:
        shapes: (m, k, n) of each product (or ("half", m, k, n)).
        repeats: products per timing.
        members: the pack's size.
    """
    total = 0.0
    for s in shapes:
        weight, (m, k, n) = (0.5, s[1:]) if s[0] == "half" else (1.0, s)
        if members == 1:
            a, b, out = torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)
            product = torch.mm
        else:
            a, b, out = torch.randn(members, m, k), torch.randn(members, k, n), torch.empty(members, m, n)
            product = torch.bmm
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(repeats):
                product(a, b, out=out)
            best = min(best, (time.perf_counter() - t0) / repeats)
        total += weight * best
    return total / members


def ppo_matmuls(obs_dim: int, act_dim: int, hidden=(64, 64), B: int = 4000) -> list:
    """The matrix products of PPO's unit of gradient work: one policy and one value step on a full batch."""
    return mlp_matmuls([obs_dim, *hidden, act_dim], B, True, False) + mlp_matmuls(
        [obs_dim, *hidden, 1], B, True, False
    )


def floor_us(algo: str, ppo_batch: int = 4000, pack: int = 1) -> float:
    """The matrix-product floor of one gradient step of ``algo`` per member at the benchmark's
    shapes (a pack's products batched over its members), in µs.

    Args:
        algo: the learner.
        ppo_batch: PPO's batch (the steps of one epoch).
        pack: the pack's size.
    """
    env = make_env(ENVS[algo])
    obs_dim = int(np.prod(env.observation_space.shape))
    if is_dqn(algo):
        shapes = dqn_matmuls(obs_dim, int(env.action_space.n), double=(algo == "double"))
    elif algo == "ppo":
        shapes = ppo_matmuls(obs_dim, int(np.prod(env.action_space.shape)), B=ppo_batch)
    else:
        shapes = update_matmuls(algo, obs_dim, int(np.prod(env.action_space.shape)))
    env.close()
    return time_matmuls(shapes, members=pack) * 1e6


# -- Stable-Baselines3 at the same settings -------------------------------------------------
def sb3_model(algo: str, env):
    """SB3's model of ``algo`` at our settings (SB3 is the optional benchmark extra, imported here):
    the learners ``--impl sb3`` offers are built by its own mapping of our config
    (``sb3_impl.make_model``), so the benchmark and the reference learner agree."""
    if not is_dqn(algo):
        return sb3_impl.make_model(make_config(algo, env=ENVS[algo]), env, seed=0)
    import stable_baselines3 as sb3  # optional: the bench extra

    # SB3's DQN is not dueling/double: the closest equivalent with the same widths and schedule.
    return sb3.DQN(
        "MlpPolicy",
        env,
        learning_rate=3e-3,
        buffer_size=100_000,
        batch_size=64,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=10,
        exploration_fraction=0.025,
        exploration_final_eps=0.01,
        policy_kwargs=dict(net_arch=[128]),
        verbose=0,
        device="cpu",
        seed=0,
    )


def sb3_measure(algo: str, scale: Measurement) -> tuple[float, float]:
    """(env steps per second after warm-up, microseconds per gradient step) of SB3."""
    env = make_env(ENVS[algo])
    model = sb3_model(algo, env)
    if algo == "ppo":
        model.n_steps = scale.ppo_epoch
        model.batch_size = scale.ppo_epoch
        model.rollout_buffer.buffer_size = scale.ppo_epoch
        model.rollout_buffer.reset()
        model.learn(scale.ppo_epoch)
        t0 = time.perf_counter()
        model.learn(scale.ppo_epoch, reset_num_timesteps=False)
        sps = scale.ppo_epoch / (time.perf_counter() - t0)
        return sps, sb3_ppo_grad_step_us(model, scale)
    model.learning_starts = scale.warmup
    model.learn(scale.warmup)
    t0 = time.perf_counter()
    model.learn(scale.steps, reset_num_timesteps=False)
    sps = scale.steps / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    model.train(gradient_steps=scale.grad_steps, batch_size=model.batch_size)
    us = (time.perf_counter() - t0) / scale.grad_steps * 1e6
    env.close()
    return sps, us


# -- the attacker's share -------------------------------------------------------------------
def attacker_us(env_id: str, attack: str, n: int = 2000) -> float:
    """Microseconds per attacker call with the paper's preset, on states the env visits."""

    env = make_env(env_id)
    vals = preset_values("paper", env_id, attack, 4000)
    cfg = AttackConfig(
        attack=attack, B=vals.get("B"), E=vals["E"], C=0.01, radius_l2=vals.get("radius_l2"), target_seed=0
    )
    att = build_attacker(cfg, env.observation_space, env.action_space, AttackContext(total_steps=600_000))
    o, _ = env.reset(seed=0)
    stream = []
    for _ in range(n):
        a = env.action_space.sample()
        o2, r, term, trunc, _ = env.step(a)
        stream.append((o, a, float(r)))
        o = o2 if not (term or trunc) else env.reset()[0]
    env.close()
    for s in stream[:100]:
        att(*s)
    t0 = time.perf_counter()
    for i, s in enumerate(stream):
        att(*s)
        if i % 1000 == 999:
            att.end_episode()
    return (time.perf_counter() - t0) / n * 1e6


# -- checkpoints ------------------------------------------------------------------------------
def checkpoint_cost(log=print) -> list[dict]:
    """Seconds to write the largest checkpoint of a paper-length run (its buffer full) for TD3 on
    Hopper-v5 (600k transitions) and duel on CartPole-v1 (80k), best of three (docs/resume.md)."""
    rows = []
    for algo, env_id in (("td3", "Hopper-v5"), ("duel", "CartPole-v1")):
        with tempfile.TemporaryDirectory() as d:
            cfg = make_config(algo, env=env_id, output_dir=d, verbose=False, preset="paper")
            ctx = RunContext(cfg)
            agent = algo_module(algo).make_agent(cfg, ctx.obs_space, ctx.act_space, [0])
            buf = ReplayBuffer(
                int(np.prod(ctx.obs_space.shape)), ctx.act_space, min(cfg.replay_size, cfg.total_steps)
            )
            buf.size = buf.max_size
            learner = {
                "agent": agent.member_state(0),
                "buffer": buf.state(),
                "t": 0,
                "obs": None,
                "ep": (0, 0, 0),
            }
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                ctx.write_checkpoint(1, learner)
                times.append(time.perf_counter() - t0)
            mb = os.path.getsize(ctx.checkpoint_path) / 1e6
        rows.append(
            {"algo": algo, "env": env_id, "transitions": buf.max_size, "mb": mb, "seconds": min(times)}
        )
        log(
            f"{algo} {env_id}: a checkpoint with {buf.max_size} transitions is {mb:.1f} MB, "
            f"written in {min(times):.3f} s"
        )
    return rows


# -- two workers against one -----------------------------------------------------------------
def worker_scaling(scale: Measurement) -> tuple[float, float]:
    """Wall seconds of a two-variant grid on one worker and on two."""

    steps = 20 * scale.warmup  # long enough that process start-up (~2 s) is small
    opts = {
        "env": ["CartPole-v1"],
        "lr": [1e-3, 3e-3],
        "epochs": [2],
        "steps_per_epoch": [steps // 2],
        "num_test_episodes": [1],
        "verbose": [False],
    }
    times = []
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            runs = expand_grid("duel", opts, exp_name="w", data_dir=d)
            for r in runs:
                r.options["output_dir"] = r.output_dir
            t0 = time.perf_counter()
            run_grid("duel", runs, workers=workers, progress=False)
            times.append(time.perf_counter() - t0)
    return times[0], times[1]


# -- the report ------------------------------------------------------------------------------
def run_benchmark(
    only=None,
    scale: Measurement = FULL,
    sb3: bool = True,
    log=print,
    workers: bool = True,
    learners: bool = True,
    packs=(1,),
    device: str = "cpu",
) -> dict:
    """Measure and return the report (learners by pack size, the attacker's share, two workers).

    Args:
        only: learners to measure (default: all).
        scale: ``FULL`` or ``TINY`` (or a custom ``Measurement``).
        sb3: measure Stable-Baselines3 too (when installed).
        log: where progress messages go.
        workers: measure the two-worker grid.
        learners: measure the learners.
        packs: pack sizes to measure.
        device: where our learners run (``--device``; SB3 stays on one CPU core). Off the CPU the
            floor (CPU matmuls) is not measured.
    """
    torch.set_num_threads(1)
    have_sb3 = sb3 and _have_sb3()
    algos = [
        a for a in ("td3", "sac", "ddpg", "ppo", "duel", "double") if (not only or a in only) and learners
    ]
    rows = []
    for algo in algos:
        s_sps, s_us = float("nan"), float("nan")
        if have_sb3:
            log(f"measuring SB3 {algo} on {ENVS[algo]} ...")
            s_sps, s_us = sb3_measure(algo, scale)
        ref_us = dqn_reference_grad_step_us(algo, scale) if is_dqn(algo) else float("nan")
        for pack in packs:
            log(f"measuring {algo} on {ENVS[algo]}, pack {pack} ...")
            sps, loop_us = max(loop_measure(algo, scale, pack, device) for _ in range(scale.repeats))
            g_ours = ours_grad_step_us(algo, scale, pack, device)
            floor = floor_us(algo, scale.ppo_epoch, pack) if device == "cpu" else float("nan")
            in_loop = loop_us if np.isfinite(loop_us) else g_ours
            rows.append(
                {
                    "algo": algo,
                    "env": ENVS[algo],
                    "pack": pack,
                    "device": device,
                    "steps_per_s": sps,
                    "sb3_steps_per_s": s_sps,
                    "ratio_vs_sb3": sps / s_sps,
                    "target_ratio": TARGETS.get(pack, {}).get(algo),
                    "loop_grad_step_us": loop_us,
                    "grad_step_us": g_ours,
                    "sb3_grad_step_us": s_us,
                    "reference_grad_step_us": ref_us if pack == 1 else float("nan"),
                    "floor_us": floor,
                    "ratio_vs_floor": in_loop / floor,
                }
            )
    attack_rows = []
    for algo in [a for a in algos if a != "ppo"]:
        row = next(r for r in rows if r["algo"] == algo and r["pack"] == 1) if 1 in packs else None
        if row is None:
            continue
        step_us = 1e6 / row["steps_per_s"]
        for attack in [e.name for e in attack_entries() if e.budgeted and not e.batch_seam]:  # step attacks
            us = attacker_us(ENVS[algo], attack, n=2000 if scale is FULL else 200)
            attack_rows.append(
                {
                    "algo": algo,
                    "attack": attack,
                    "attacker_us": us,
                    "step_us": step_us,
                    "share": us / step_us,
                    "target_share": 0.05 if is_dqn(algo) else 0.02,
                }
            )
    w = None
    if workers:
        log("measuring --workers 2 against --workers 1 ...")
        t1, t2 = worker_scaling(scale)
        w = {"one_worker_s": t1, "two_workers_s": t2, "speedup": t1 / t2, "target": 1.8}
    return {"machine": machine(), "learners": rows, "attacker": attack_rows, "workers": w}


def _have_sb3() -> bool:
    try:
        import stable_baselines3  # noqa: F401  (optional: the benchmark-only extra)

        return True
    except ImportError:
        return False


def machine() -> dict:
    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "flush_denormal": flushing_denormals(),
    }


def format_report(rep: dict) -> str:
    """The report as markdown tables."""
    f = lambda x, p=1: "-" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{p}f}"
    lines = [
        "| learner | env | pack | member-steps/s | SB3 steps/s | ratio (target) | in-loop µs/grad step "
        "| isolated µs | SB3 µs/grad step | plain-autograd µs | floor µs | in-loop/floor |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rep["learners"]:
        target = f" (>= {r['target_ratio']}x)" if r["target_ratio"] else ""
        cells = [
            r["algo"],
            r["env"],
            str(r["pack"]),
            f(r["steps_per_s"], 0),
            f(r["sb3_steps_per_s"], 0),
            f"{f(r['ratio_vs_sb3'], 2)}x{target}",
            f(r["loop_grad_step_us"], 0),
            f(r["grad_step_us"], 0),
            f(r["sb3_grad_step_us"], 0),
            f(r["reference_grad_step_us"], 0),
            f(r["floor_us"], 0),
            f"{f(r['ratio_vs_floor'], 2)}x",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "| learner | attack | attacker µs/step | training step µs | share (target) |",
        "|---|---|---|---|---|",
    ]
    for r in rep["attacker"]:
        lines.append(
            f"| {r['algo']} | {r['attack']} | {f(r['attacker_us'])} | {f(r['step_us'], 0)} | "
            f"{100 * r['share']:.2f}% (<= {100 * r['target_share']:.0f}%) |"
        )
    w = rep["workers"]
    if w is not None:
        lines += [
            "",
            f"two-variant grid: --workers 1 {w['one_worker_s']:.1f} s, "
            f"--workers 2 {w['two_workers_s']:.1f} s, speedup {w['speedup']:.2f}x (target >= {w['target']}x)",
        ]
    lines += ["", f"machine: {json.dumps(rep['machine'])}"]
    return "\n".join(lines)


COMMAND = "python -m spinup_poison.bench"
FLAGS = {
    "only": Flag(str, None, "measure only these learners", many=True, choices=tuple(ENVS)),
    "pack": Flag(int, [1], "pack sizes to measure (member-batched seeds)", many=True, at_least=1),
    "steps": Flag(int, None, "measured env steps per learner", at_least=1),
    "repeats": Flag(int, None, "best of this many measurements", at_least=1),
    "no_sb3": Flag(bool, False, "leave out Stable-Baselines3"),
    "tiny": Flag(bool, False, "a seconds-long configuration (the test suite's)"),
    "out": Flag(str, None, "also write the report as JSON here"),
    "skip_workers": Flag(bool, False, "leave out the two-worker grid"),
    "workers_only": Flag(bool, False, "measure only the two-worker grid"),
    "checkpoint_cost": Flag(bool, False, "measure only what writing a full checkpoint costs"),
    "device": Flag(str, "cpu", "where our learners run: cpu, cuda or cuda:N (SB3 stays on one CPU core)"),
    "flush_denormal": Flag(
        bool, True, "flush denormal floats to zero (ours and SB3 alike; our runs' default); false keeps them"
    ),
}


def main(argv=None) -> int:
    """The benchmark command; returns the exit status.

    Args:
        argv: the flags in ``FLAGS`` (default: ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--help" in argv or "-h" in argv:
        print(__doc__)
    return exit_status(lambda: _bench(parse_command(argv, FLAGS, COMMAND)[1]))


def _bench(f: dict) -> int:
    previous = flushing_denormals()
    torch.set_flush_denormal(f["flush_denormal"])  # process-wide: both sides of every ratio
    try:
        return _measure(f)
    finally:
        torch.set_flush_denormal(previous)


def _measure(f: dict) -> int:
    if f["checkpoint_cost"]:
        checkpoint_cost()
        return 0
    check_device(make_config("td3", env=ENVS["td3"], device=f["device"]))  # one line, before measuring
    scale = TINY if f["tiny"] else FULL
    if f["steps"] is not None:
        scale = dataclasses.replace(scale, steps=f["steps"])
    if f["repeats"] is not None:
        scale = dataclasses.replace(scale, repeats=f["repeats"])
    rep = run_benchmark(
        packs=f["pack"],
        only=f["only"],
        scale=scale,
        sb3=not f["no_sb3"],
        log=lambda m: print(m, flush=True),
        workers=not f["skip_workers"],
        learners=not f["workers_only"],
        device=f["device"],
    )
    print(format_report(rep))
    if f["out"]:
        atomic_write_json(f["out"], rep)
    return 0


if __name__ == "__main__":
    sys.exit(main())
