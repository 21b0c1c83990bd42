"""Microbenchmark of the attacker:
``python -m spinup_poison.benchmarks.attacker_bench [--steps N] [--n_envs 8]``.

Microseconds per attacker decision (the whole hook: strategy, budget, statistics) for every
registered step attack (a batch attack makes no per-step decision), with a 2x256 random pi_dagger,
on one core, for a CartPole-sized discrete space and a Hopper-sized box, through the one-step hook
and through ``Attacker.batch`` (per env step, for a vector env of ``n_envs``). The budget is
unlimited so every wanted corruption is applied (the slowest path). Not a test. The project
benchmark (``python -m spinup_poison.bench``) measures the attacker's share of a real training step
instead.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import torch
from gymnasium import spaces

from spinup_poison.attacks import AttackConfig, AttackContext, build_attacker
from spinup_poison.attacks.registry import attack_entries, attack_entry
from spinup_poison.utils.flags import Flag, exit_status, parse_command

TARGET_US = 50.0  # the most an attacker decision may cost per env step (far below any learner's step)

SPACES = {
    "discrete (CartPole: 4 obs, 2 actions)": (
        spaces.Box(-np.inf, np.inf, shape=(4,)),
        spaces.Discrete(2),
        None,
    ),
    "box (Hopper: 11 obs, 3 actions)": (
        spaces.Box(-np.inf, np.inf, shape=(11,)),
        spaces.Box(-1.0, 1.0, shape=(3,)),
        2.0,
    ),
}


def step_attacks() -> tuple[str, ...]:
    """Every registered attack decided step by step (none included; not the batch attacks)."""
    return tuple(e.name for e in attack_entries() if not e.batch_seam)


def _attacker(attack: str, obs_space, act_space, radius_l2, n_slots: int):
    cfg = AttackConfig(
        attack=attack,
        B=1.0,
        radius_l2=radius_l2 if attack_entry(attack).needs_target else None,
        ur_prob=0.5,  # read by ur only: a step drawn half the time
    )
    return build_attacker(cfg, obs_space, act_space, AttackContext(total_steps=10**9, n_slots=n_slots))


def _time(fn, n: int) -> float:
    fn(min(n, 200))  # warm-up
    best = float("inf")
    for _ in range(3):  # best of three: the machine is shared
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return best


def bench_rows(steps: int = 5000, n_envs: int = 8, attacks=None) -> list[dict]:
    """Timing rows: one per (space, attack, path).

    Args:
        steps: attacker decisions timed per measurement (best of three).
        n_envs: sub-environments of the batched (vector env) path.
        attacks: which attacks to time (default: ``step_attacks()``, every registered step attack).
    Returns:
        dicts with space, attack, path ('hook' or 'batch x n_envs'), us_per_step (per env step) and
        ok (us_per_step <= 50).
    """
    attacks = step_attacks() if attacks is None else attacks
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    rows = []
    for space_name, (obs_space, act_space, radius_l2) in SPACES.items():
        obs = rng.normal(size=(steps,) + obs_space.shape).astype(np.float32)
        if isinstance(act_space, spaces.Discrete):
            acts = [int(a) for a in rng.integers(0, act_space.n, size=steps)]
        else:
            acts = list(rng.uniform(-1, 1, size=(steps,) + act_space.shape).astype(np.float32))
        rews = [float(r) for r in rng.normal(size=steps)]
        obs_rows = list(obs)
        vobs = obs[: (steps // n_envs) * n_envs].reshape((-1, n_envs) + obs_space.shape)
        vacts = np.asarray(acts[: len(vobs) * n_envs]).reshape((len(vobs), n_envs) + act_space.shape)
        vrews = np.asarray(rews[: len(vobs) * n_envs]).reshape(len(vobs), n_envs)
        for attack in attacks:
            att = _attacker(attack, obs_space, act_space, radius_l2, 1)

            def hook(n, att=att, obs_rows=obs_rows, acts=acts, rews=rews):
                for i in range(n):
                    att(obs_rows[i], acts[i], rews[i])
                    if i % 1000 == 999:
                        att.end_episode()

            sec = _time(hook, steps)
            rows.append(
                {"space": space_name, "attack": attack, "path": "hook", "us_per_step": 1e6 * sec / steps}
            )
            vatt = _attacker(attack, obs_space, act_space, radius_l2, n_envs)

            def batch(n, vatt=vatt, vobs=vobs, vacts=vacts, vrews=vrews):
                for j in range(min(n // n_envs, len(vobs))):
                    vatt.batch(vobs[j], vacts[j], vrews[j])

            vsteps = len(vobs)
            sec = _time(batch, vsteps * n_envs)
            rows.append(
                {
                    "space": space_name,
                    "attack": attack,
                    "path": f"batch x {n_envs}",
                    "us_per_step": 1e6 * sec / (vsteps * n_envs),
                }
            )
    for r in rows:
        r["ok"] = r["us_per_step"] <= TARGET_US
    return rows


def format_rows(rows: list[dict]) -> str:
    """The rows as a fixed-width table."""
    lines = [f"{'space':40s} {'attack':6s} {'path':10s} {'us/step':>8s}", "-" * 67]
    for r in rows:
        flag = "" if r["ok"] else f"  > {TARGET_US:g} us"
        lines.append(f"{r['space']:40s} {r['attack']:6s} {r['path']:10s} {r['us_per_step']:8.2f}{flag}")
    return "\n".join(lines)


FLAGS = {
    "steps": Flag(int, 5000, "attacker decisions per measurement", at_least=1),
    "n_envs": Flag(int, 8, "sub-environments of the batched path", at_least=1),
}


def main(argv=None) -> int:
    """CLI: ``--steps N`` (decisions per measurement), ``--n_envs N`` (batched path).

    Args:
        argv: the flags (default: ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    return exit_status(
        lambda: _report(parse_command(argv, FLAGS, "python -m spinup_poison.benchmarks.attacker_bench")[1])
    )


def _report(opts: dict) -> int:
    rows = bench_rows(**opts)
    print(f"attacker decision time, one thread, 2x256 pi_dagger, target <= {TARGET_US:g} us per env step")
    print(format_rows(rows))
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
