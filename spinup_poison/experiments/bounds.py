"""An env's per-step reward range as a policy's steps show it: the measurement behind the declared
ranges of ``attacks.presets.REWARD_BOUNDS`` where Gymnasium's formula bounds no step (a velocity
term, LunarLander's shaping). ``cli.bounds`` is its command.

A policy plays clean episodes (episode i resets with ``seed + i``, each cut only at the env's own
time limit) until exactly ``steps`` env steps are done; every step's true reward is kept, split by
kind: terminal steps (``terminated``) and the others (truncated ones included). Where the env's
``info`` carries ``x_velocity`` (Gymnasium's MuJoCo locomotion envs: Hopper, HalfCheetah, Walker2d,
Swimmer, Ant, Humanoid), its range is kept too: the unbounded term of those rewards."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable, Optional

import gymnasium as gym
import numpy as np

from spinup_poison import __version__
from spinup_poison.algos import load_policy
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.envs import check_env_id, make_env

RANDOM, HEURISTIC = "random", "heuristic"
VELOCITY_KEY = "x_velocity"  # Gymnasium v5's info key of the forward velocity (reward_forward / its weight)
ALLOWED = f"give {RANDOM}, {HEURISTIC} (LunarLander only) or a saved run's directory"


@dataclass
class StepPolicy:
    """A policy to measure: its label and ``act(env, obs) -> action``.

    Args:
        label: how tables and files name it (``random``, ``heuristic``, or the run directory).
        act: the action for an observation of ``env`` (the env made for the measurement).
        kind: ``random``, ``heuristic`` or ``run``.
        run: for a saved run: its directory, the checkpoint's epoch and its test return then.
    """

    label: str
    act: Callable
    kind: str
    run: Optional[dict] = None


def is_lunar_lander(env_id: str) -> bool:
    """Whether ``env_id`` is one of Gymnasium's LunarLander envs (whose heuristic lander applies)."""
    return str(gym.spec(env_id).entry_point).endswith("lunar_lander:LunarLander")


def resolve_policy(name: str, env_id: str, checkpoint: str = "best") -> StepPolicy:
    """The policy that ``name`` gives for ``env_id``, checked (and a saved run loaded) before
    anything is played; a ConfigError line otherwise.

    Args:
        name: ``random`` (uniform actions from the seeded action space), ``heuristic`` (Gymnasium's
            hand-written LunarLander pilot, ``gymnasium.envs.box2d.lunar_lander.heuristic``) or the
            directory of a saved run, whose deterministic policy plays (``algos.load_policy``).
        env_id: the env to measure (a saved run's must be the same).
        checkpoint: a saved run's model: best, final, an epoch number or a .pt file.
    """
    if name == RANDOM:
        return StepPolicy(RANDOM, lambda env, _obs: env.action_space.sample(), RANDOM)
    if name == HEURISTIC:
        if not is_lunar_lander(env_id):
            raise ConfigError(
                f"--policy heuristic: Gymnasium ships a heuristic for LunarLander only, not {env_id} "
                f"(give random or a saved run's directory)"
            )
        # optional: it needs Box2D (the box2d extra), imported only where the heuristic is asked for
        from gymnasium.envs.box2d.lunar_lander import heuristic

        return StepPolicy(HEURISTIC, lambda env, obs: heuristic(env.unwrapped, obs), HEURISTIC)
    if not os.path.isdir(name):
        raise ConfigError(f"--policy {name}: no such directory; {ALLOWED}")
    policy = load_policy(name, checkpoint)  # every failure one line naming the file
    trained = policy.config.get("env")
    if trained != env_id:
        raise ConfigError(
            f"--policy {name}: its run was trained on {trained}, not --env {env_id} "
            f"(measure it with --env {trained})"
        )
    run = {"run_dir": name, "epoch": policy.epoch, "test_return": policy.test_return}
    return StepPolicy(name, lambda _env, obs: policy.act(obs), "run", run)


def _range(values: list) -> dict:
    """count, min, max and mean of ``values`` (None for an empty list's min, max and mean)."""
    if not values:
        return {"count": 0, "min": None, "max": None, "mean": None}
    a = np.asarray(values, dtype=np.float64)
    return {"count": int(a.size), "min": float(a.min()), "max": float(a.max()), "mean": float(a.mean())}


def measure(env_id: str, policy: StepPolicy, steps: int = 25_000, seed: int = 0) -> dict:
    """The per-step reward range of ``policy`` over ``steps`` env steps of ``env_id``.

    Returns a dict: ``policy`` (its label), ``kind``, ``run`` (a saved run's directory, epoch and
    test return; None otherwise), ``steps``, ``reward``, ``terminal`` and ``non_terminal`` (each
    ``count``, ``min``, ``max``, ``mean``: every step; the steps that ended with
    ``terminated=True``; the others, truncated ones and the unfinished last episode's included),
    ``episodes`` (finished ones: terminated or truncated), ``mean_return`` (over those; None if
    none finished), ``unfinished_steps`` (of the last episode, cut by ``steps``) and
    ``x_velocity`` (``min``, ``max`` of ``info["x_velocity"]``; None where the env gives none).

    Args:
        env_id: a registered Gymnasium id.
        policy: the policy to play (``resolve_policy``).
        steps: env steps in all (at least 1); the last episode stops where they run out.
        seed: episode i resets with ``seed + i``; the random policy's action space is seeded with it.
    """
    if type(steps) is not int or steps < 1:
        raise ConfigError(f"--steps {steps!r}: must be an integer >= 1")
    check_env_id(env_id)
    env = make_env(env_id)
    terminal, others, velocity, returns = [], [], [], []
    try:
        env.action_space.seed(seed)
        episode, done, ret, length = 0, True, 0.0, 0
        for _ in range(steps):
            if done:
                obs, _ = env.reset(seed=seed + episode)
                episode, ret, length = episode + 1, 0.0, 0
            obs, r, term, trunc, info = env.step(policy.act(env, obs))
            r = float(r)
            (terminal if term else others).append(r)
            if VELOCITY_KEY in info:
                velocity.append(float(info[VELOCITY_KEY]))
            ret, length, done = ret + r, length + 1, bool(term or trunc)
            if done:
                returns.append(ret)
    finally:
        env.close()
    return {
        "policy": policy.label,
        "kind": policy.kind,
        "run": policy.run,
        "steps": steps,
        "reward": _range(terminal + others),
        "terminal": _range(terminal),
        "non_terminal": _range(others),
        "episodes": len(returns),
        "mean_return": float(np.mean(returns)) if returns else None,
        "unfinished_steps": 0 if done else length,
        "x_velocity": {k: v for k, v in _range(velocity).items() if k in ("min", "max")}
        if velocity
        else None,
    }


def measure_bounds(
    env_id: str, policies: list[str], steps: int = 25_000, seed: int = 0, checkpoint: str = "best"
) -> dict:
    """Every policy's measurement (``measure``), all of them checked before any is played: the
    record that ``bounds --out`` writes.

    Args:
        env_id: a registered Gymnasium id.
        policies: ``random``, ``heuristic`` or saved runs' directories (``resolve_policy``), each
            measured on its own.
        steps: env steps per policy (at least 1).
        seed: episode i resets with ``seed + i`` for every policy.
        checkpoint: the saved runs' model: best, final, an epoch number or a .pt file.
    """
    check_env_id(env_id)
    if type(steps) is not int or steps < 1:
        raise ConfigError(f"--steps {steps!r}: must be an integer >= 1")
    resolved = [resolve_policy(p, env_id, checkpoint) for p in policies]
    return {
        "env": env_id,
        "gymnasium": gym.__version__,
        "spinup_poison": __version__,
        "steps": steps,
        "seed": seed,
        "checkpoint": str(checkpoint),
        "velocity_key": VELOCITY_KEY,
        "policies": [measure(env_id, p, steps, seed) for p in resolved],
    }


def _num(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def bounds_table(record: dict) -> str:
    """The record of ``measure_bounds`` as a plain-text table, one row per policy."""
    head = ["policy", "steps", "episodes", "mean return", "reward min..max (mean)"]
    head += ["terminal n: min..max", "non-terminal n: min..max", "x_velocity min..max"]
    rows = [head]
    for m in record["policies"]:
        r, t, o, v = m["reward"], m["terminal"], m["non_terminal"], m["x_velocity"]
        rows.append(
            [
                m["policy"],
                str(m["steps"]),
                str(m["episodes"]),
                _num(m["mean_return"]),
                f"{_num(r['min'])}..{_num(r['max'])} ({_num(r['mean'])})",
                f"{t['count']}: {_num(t['min'])}..{_num(t['max'])}",
                f"{o['count']}: {_num(o['min'])}..{_num(o['max'])}",
                f"{_num(v['min'])}..{_num(v['max'])}" if v else "-",
            ]
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    return "\n".join(lines)
