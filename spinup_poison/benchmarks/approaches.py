"""The alternatives to today's update and acting paths that docs/benchmarks.md ('Speed, round two')
measured and did not keep, timed against today's path in one process
(``python -m spinup_poison.bench --approaches true``).

- the twin critic's step of a TD3 pack (Hopper sizes): eager autograd through ``EnsembleQ`` (today),
  a hand-written backward (its gradients are checked bitwise against autograd's first),
  ``torch.compile`` of the loss, and ``torch.func`` ``vmap(functional_call)`` over stacked critics;
- PPO's acting: the modules, and today's stacked numpy acting for a pack of one and of eight;
- the stacked PPO update that VA2C-P's simulations run (``PPOAgent.update_rule_many``): one chunk
  of 100,000 rows (100 copies of a 1000-step batch, the default until 2026-12-17) against today's
  ``ppo.STACKED_ROWS`` (10 copies, whose activations stay in cache).
"""

from __future__ import annotations

import copy
import time
from typing import Callable

import numpy as np
import torch
import torch.nn as nn

from spinup_poison.algos import ppo
from spinup_poison.algos.actor_critic import EnsembleQ
from spinup_poison.algos.ppo import PPOAgent, make_pack
from spinup_poison.algos.registry import make_config
from spinup_poison.algos.td3 import TD3Agent
from spinup_poison.utils.envs import env_spaces


def best_us(fn: Callable, repeats: int, rounds: int = 2, warmup: int = 10) -> float:
    """The best of ``rounds`` mean times of ``repeats`` calls, in µs."""
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(repeats):
            fn()
        best = min(best, (time.perf_counter() - t) / repeats * 1e6)
    return best


def manual_critic_step(q: EnsembleQ, obs, act, y) -> tuple[torch.Tensor, torch.Tensor]:
    """The TD loss of every critic and its gradient written into the parameters' ``.grad`` by hand
    (the DQN path's method); returns the per-member loss (M,) and Q(s, a) (M, n, batch)."""
    with torch.no_grad():
        x = torch.cat([obs, act], dim=-1)
        m, b = x.shape[:2]
        n, h0 = q.n, q.sizes[1]
        h = torch.relu(torch.baddbmm(q.b0, x, q.w0)).view(m, b, n, h0).transpose(1, 2).reshape(m * n, b, h0)
        hs, ws, bs = [h], list(q.ws), list(q.bs)
        for j, (w, bias) in enumerate(zip(ws, bs)):
            h = torch.baddbmm(bias, h, w)
            if j < len(ws) - 1:
                h = torch.relu(h)
                hs.append(h)
        err = h.view(m, n, b) - y[:, None]
        d = (err * (2.0 / b)).view(m * n, b, 1)
        for j in range(len(ws) - 1, -1, -1):
            ws[j].grad = torch.bmm(hs[j].transpose(1, 2), d)
            bs[j].grad = d.sum(1, keepdim=True)
            d = torch.bmm(d, ws[j].transpose(1, 2)).mul_(hs[j] > 0)
        d1 = d.view(m, n, b, h0).transpose(1, 2).reshape(m, b, n * h0)
        q.w0.grad = torch.bmm(x.transpose(1, 2), d1)
        q.b0.grad = d1.sum(1, keepdim=True)
        return err.pow(2).mean(2).sum(1), h.view(m, n, b)


def manual_critic_update(agent: TD3Agent, batch) -> tuple[torch.Tensor, torch.Tensor]:
    """``TD3Agent.critic_step`` written by hand (``manual_critic_step``): the same target and the
    same fused Adam step. It has no ``trimmed_td`` loss: the benchmark trains without a defence."""
    with torch.no_grad():
        q_next = agent.q_targ(batch["obs2"], agent.target_action(batch["obs2"])).min(dim=1).values
        y = batch["rew"] + agent.cfg.gamma * (1.0 - batch["done"]) * q_next
    agent.q_opt.zero_grad(set_to_none=True)
    loss_q, q = manual_critic_step(agent.q, batch["obs"], batch["act"], y)
    agent.q_opt.step()
    return loss_q, q


def loop_critic_comparison(loop_measure: Callable, scale, pack: int = 8, rounds: int = 2, log=print) -> dict:
    """TD3's member-steps/s and in-loop µs per gradient step, through the real training loop, with
    today's critic step and with ``manual_critic_update``, alternating ``rounds`` times.

    Args:
        loop_measure: ``bench.loop_measure``.
        scale: its ``Measurement``.
        pack: members.
        rounds: alternations.
        log: where progress lines go.
    """
    original = TD3Agent.critic_step
    out = {"eager": [], "manual": []}
    for _ in range(rounds):
        for name in out:
            TD3Agent.critic_step = original if name == "eager" else manual_critic_update
            try:
                sps, us = loop_measure("td3", scale, pack)
            finally:
                TD3Agent.critic_step = original
            out[name].append({"steps_per_s": sps, "loop_grad_step_us": us})
            log(
                f"in the loop, TD3 pack {pack}, {name} critic step: {sps:.0f} member-steps/s, "
                f"{us:.0f} µs/grad step"
            )
    return out


def critic_approaches(pack: int = 8, batch: int = 100, repeats: int = 100, log=print) -> dict:
    """µs per twin-critic step of a TD3 pack by each approach (Hopper-v5 sizes, 2x256).

    Args:
        pack: members.
        batch: minibatch size.
        repeats: calls per timing round.
        log: where progress lines go.
    """
    g = torch.Generator().manual_seed(0)
    q = EnsembleQ(11, 3, (256, 256), n=2, n_members=pack)
    obs, act = torch.randn(pack, batch, 11, generator=g), torch.rand(pack, batch, 3, generator=g) * 2 - 1
    y = torch.randn(pack, batch, generator=g)

    def loss(o, a):
        return (q(o, a) - y[:, None]).pow(2).mean(2).sum(1)

    def eager():
        q.zero_grad(set_to_none=True)
        loss(obs, act).sum().backward()

    def manual():
        q.zero_grad(set_to_none=True)
        manual_critic_step(q, obs, act, y)

    eager()
    auto_grads = [p.grad.clone() for p in q.parameters()]
    manual()
    bitwise = all(torch.equal(a, p.grad) for a, p in zip(auto_grads, q.parameters()))
    out = {"bitwise_equal_gradients": bitwise}
    log(f"hand-written critic gradients bitwise equal to autograd's: {bitwise}")
    t0 = time.perf_counter()
    compiled = torch.compile(loss)

    def compiled_step():
        q.zero_grad(set_to_none=True)
        compiled(obs, act).sum().backward()

    try:
        compiled_step()
        out["compile_startup_s"] = time.perf_counter() - t0
    except Exception as e:  # no C++ compiler, or inductor unsupported here
        log(f"torch.compile unavailable: {type(e).__name__}: {e}")
        compiled_step = None
    critics = [
        nn.Sequential(nn.Linear(14, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 1))
        for _ in range(2 * pack)
    ]
    params, buffers = torch.func.stack_module_state(critics)
    base = copy.deepcopy(critics[0]).to("meta")
    x2, y2 = torch.cat([obs, act], -1).repeat_interleave(2, 0), y.repeat_interleave(2, 0)[..., None]

    def vmapped():
        out_ = torch.func.vmap(lambda p, b, x: torch.func.functional_call(base, (p, b), (x,)))(
            params, buffers, x2
        )
        for p in params.values():
            p.grad = None
        ((out_ - y2) ** 2).mean(1).sum().backward()

    sides = {"eager": eager, "manual": manual, "vmap": vmapped}
    if compiled_step is not None:
        sides["compile"] = compiled_step
    for name, fn in sides.items():
        out[f"{name}_us"] = best_us(fn, repeats)
        log(f"critic step, pack {pack}, {name}: {out[f'{name}_us']:.0f} µs")
    return out


def ppo_acting_approaches(repeats: int = 5000, log=print) -> dict:
    """µs per PPO acting call (sample, log-probability and value of one Hopper state): by the
    modules (``pi.sample``, ``v``), by today's ``StackedActing`` for a pack of one (``agent.step``)
    and per member of a pack of 8 (one stacked call for 8 states, divided by 8).

    Args:
        repeats: calls per timing round.
        log: where progress lines go.
    """
    cfg = make_config("ppo", env="Hopper-v5")
    spaces_ = env_spaces("Hopper-v5")
    agent = PPOAgent(cfg, *spaces_, seed=0)
    obs = np.random.default_rng(0).normal(size=11)
    net = agent.network
    agents, acting8 = make_pack(cfg, *spaces_, list(range(8)))
    obs8 = np.random.default_rng(1).normal(size=(8, 11)).astype(np.float32)

    @torch.no_grad()
    def modules():
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        a, logp = net.pi.sample(x)
        return a.numpy(), float(net.value(x)), float(logp)

    out = {}
    for name, fn, per in (
        ("modules", modules, 1),
        ("numpy_pack1", lambda: agent.step(obs), 1),
        ("numpy_pack8_per_member", lambda: acting8.explore(obs8), 8),
    ):
        out[f"{name}_us"] = best_us(fn, repeats) / per
        log(f"PPO acting, {name}: {out[f'{name}_us']:.1f} µs a state")
    return out


def stacked_update_chunks(
    copies: int = 201, steps: int = 1000, rounds: int = 2, settings=(100_000, None), log=print
) -> dict:
    """Wall and CPU seconds per copy of VA2C-P's stacked update (their PPO on Swimmer-v5, 4
    full-batch steps of ``steps`` rows, ``copies`` copies) at each ``STACKED_ROWS`` of ``settings``,
    alternated in this process, best of ``rounds``; and the largest difference between the first
    two settings' outputs (the copies are independent, so the chunking may move only the float
    order of the kernels). CPU seconds are the figure to read beside other processes: a process
    whose cache another one shares waits on memory on its own clock.

    Args:
        copies: copies updated (VA2C-P updates one per reward of the batch, plus two).
        steps: the batch's steps.
        rounds: timings per setting.
        settings: the rows a chunk holds, per setting (None: today's ``ppo.STACKED_ROWS``).
        log: where progress lines go.
    """
    cfg = make_config("ppo", env="Swimmer-v5", ppo_variant="poison_rl", seed=0)
    spaces_ = env_spaces("Swimmer-v5")
    agent = PPOAgent(cfg, *spaces_, seed=0)
    net = agent.make_network()
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(steps, spaces_[0].shape[0], generator=gen)
    act = torch.randn(steps, spaces_[1].shape[0], generator=gen).clamp(-1, 1)
    with torch.no_grad():
        logp = net.pi.log_prob_entropy(obs, act)[0]
    adv, ret = torch.randn(copies, steps, generator=gen), torch.randn(copies, steps, generator=gen)
    data = {"obs": obs, "act": act, "adv": adv, "ret": ret, "logp": logp}
    kept, wall, cpu, outs = ppo.STACKED_ROWS, {}, {}, {}
    settings = [kept if rows is None else rows for rows in settings]
    try:
        for _ in range(rounds):
            for rows in settings:
                ppo.STACKED_ROWS = rows
                t, c = time.perf_counter(), time.process_time()
                outs[rows] = agent.update_rule_many(net, None, data, cfg.pr_epochs)
                wall.setdefault(rows, []).append((time.perf_counter() - t) / copies)
                cpu.setdefault(rows, []).append((time.process_time() - c) / copies)
    finally:
        ppo.STACKED_ROWS = kept
    out = {}
    for rows in settings:
        out[f"rows_{rows}_ms_per_copy"] = min(wall[rows]) * 1e3
        out[f"rows_{rows}_cpu_ms_per_copy"] = min(cpu[rows]) * 1e3
    first, second = settings[0], settings[1]
    out["max_abs_diff"] = float((outs[first] - outs[second]).abs().max())
    out["ratio"] = out[f"rows_{first}_ms_per_copy"] / out[f"rows_{second}_ms_per_copy"]
    out["cpu_ratio"] = out[f"rows_{first}_cpu_ms_per_copy"] / out[f"rows_{second}_cpu_ms_per_copy"]
    times = ", ".join(
        f"{rows:,} rows {out[f'rows_{rows}_ms_per_copy']:.2f} (CPU {out[f'rows_{rows}_cpu_ms_per_copy']:.2f})"
        for rows in settings
    )
    log(
        f"VA2C-P's stacked update, ms a copy: {times}; {first:,} over {second:,}: {out['ratio']:.2f}x wall, "
        f"{out['cpu_ratio']:.2f}x CPU; max |diff| {out['max_abs_diff']:.2g}"
    )
    return out


def run_approaches(loop_measure: Callable, scale, log=print) -> dict:
    """Every comparison (one torch thread, this process's denormal setting): the critic step in
    isolation, the hand-written one also in the real loop, and PPO's acting.

    Args:
        loop_measure: ``bench.loop_measure``.
        scale: the ``Measurement`` of the in-loop comparison.
        log: where progress lines go.
    """
    torch.set_num_threads(1)
    return {
        "critic_pack8": critic_approaches(log=log),
        "critic_pack8_in_loop": loop_critic_comparison(loop_measure, scale, log=log),
        "ppo_acting": ppo_acting_approaches(log=log),
        "va2cp_stacked_update": stacked_update_chunks(log=log),
    }
