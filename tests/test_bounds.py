"""``bounds``: an env's per-step reward range measured from a policy's steps, split into terminal
and other steps; checked on envs whose reward is exact (CartPole, MountainCar), on a toy env whose
every step is known by hand, on a saved run's policy, and on its one-line refusals."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from spinup_poison.algos import load_policy
from spinup_poison.algos.policies import evaluate
from spinup_poison.run import main

FAST = ["--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "200", "--num_test_episodes", "1"]
TOY = "spinup_poison_test/BoundsToy-v0"


class ToyEnv(gym.Env):
    """Step k of an episode (1, 2, ...) gives reward k and info x_velocity = -k; an episode reset
    with an even seed terminates at step 3, one with an odd seed runs into the time limit (4)."""

    observation_space = spaces.Box(-10.0, 10.0, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k, self.ends = 0, seed % 2 == 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.k += 1
        obs = np.full(1, self.k, np.float32)
        return obs, float(self.k), self.ends and self.k == 3, False, {"x_velocity": -float(self.k)}


@pytest.fixture
def toy_env():
    gym.register(TOY, entry_point=ToyEnv, max_episode_steps=4, disable_env_checker=True)
    yield TOY
    del gym.registry[TOY]


def measured(capsys, tmp_path, argv: list[str]) -> dict:
    """The JSON record that ``bounds argv --out`` writes (the command must succeed)."""
    out = tmp_path / "bounds.json"
    code = main(["bounds", *argv, "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert f"written to {out}" in captured.out
    return json.loads(out.read_text())


def test_cartpole_random_every_reward_is_one(capsys, tmp_path):
    rec = measured(capsys, tmp_path, ["--env", "CartPole-v1", "--steps", "600", "--seed", "3"])
    (m,) = rec["policies"]
    assert m["policy"] == "random" and m["steps"] == 600
    assert m["reward"] == {"count": 600, "min": 1.0, "max": 1.0, "mean": 1.0}
    # every finished random episode falls over (none lasts 500 steps): one terminal step each
    assert m["terminal"]["count"] == m["episodes"] > 0
    assert m["terminal"]["count"] + m["non_terminal"]["count"] == 600
    assert m["mean_return"] == pytest.approx((600 - m["unfinished_steps"]) / m["episodes"])
    assert m["x_velocity"] is None
    assert (rec["env"], rec["seed"], rec["steps"]) == ("CartPole-v1", 3, 600)


def test_mountaincar_random_every_reward_is_minus_one(capsys, tmp_path):
    rec = measured(capsys, tmp_path, ["--env", "MountainCar-v0", "--steps", "450"])
    (m,) = rec["policies"]
    assert m["reward"] == {"count": 450, "min": -1.0, "max": -1.0, "mean": -1.0}
    # random actions never reach the flag in 200 steps: two truncated episodes, 50 steps of a third
    assert m["terminal"] == {"count": 0, "min": None, "max": None, "mean": None}
    assert (m["episodes"], m["mean_return"], m["unfinished_steps"]) == (2, -200.0, 50)


def test_the_terminal_split_on_a_hand_checked_toy(capsys, tmp_path, toy_env):
    # seeds 0, 1, 2: rewards 1 2 3(terminal) | 1 2 3 4(truncated) | 1 2 3(terminal) = 10 steps
    rec = measured(capsys, tmp_path, ["--env", toy_env, "--steps", "10"])
    (m,) = rec["policies"]
    assert m["terminal"] == {"count": 2, "min": 3.0, "max": 3.0, "mean": 3.0}
    assert m["non_terminal"] == {"count": 8, "min": 1.0, "max": 4.0, "mean": 2.0}
    assert m["reward"] == {"count": 10, "min": 1.0, "max": 4.0, "mean": 2.2}
    assert (m["episodes"], m["unfinished_steps"]) == (3, 0)
    assert m["mean_return"] == pytest.approx(22 / 3)
    assert m["x_velocity"] == {"min": -4.0, "max": -1.0}
    # from seed 1: 1 2 3 4(truncated) | 1 2 3(terminal) | 1 2 (unfinished)
    (m,) = measured(capsys, tmp_path, ["--env", toy_env, "--steps", "9", "--seed", "1"])["policies"]
    assert m["terminal"] == {"count": 1, "min": 3.0, "max": 3.0, "mean": 3.0}
    assert m["non_terminal"] == {"count": 8, "min": 1.0, "max": 4.0, "mean": 2.0}  # 16 / 8
    assert (m["episodes"], m["unfinished_steps"], m["mean_return"]) == (2, 2, 8.0)


def test_lunar_landers_heuristic_ends_only_with_a_crash_or_a_rest(capsys, tmp_path):
    rec = measured(capsys, tmp_path, ["--env", "LunarLander-v3", "--policy", "heuristic", "--steps", "800"])
    (m,) = rec["policies"]
    assert m["policy"] == "heuristic" and m["terminal"]["count"] >= 1
    assert {m["terminal"]["min"], m["terminal"]["max"]} <= {-100.0, 100.0}
    assert -100 < m["non_terminal"]["min"] and m["non_terminal"]["max"] < 100


@pytest.fixture(scope="module")
def cartpole_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("bounds_run")
    assert main(["duel", *FAST, "--exp_name", "c", "--data_dir", str(root)]) == 0
    return root / "c" / "c_s0"


def test_a_saved_run_plays_its_deterministic_episodes(cartpole_run, capsys, tmp_path):
    ev = evaluate(load_policy(str(cartpole_run)), episodes=3, seed=4)
    steps = sum(ev.lengths)  # exactly the first three episodes that evaluate plays
    argv = ["--env", "CartPole-v1", "--policy", "random", str(cartpole_run), "--steps", str(steps)]
    rec = measured(capsys, tmp_path, [*argv, "--seed", "4"])
    assert rec["gymnasium"] == gym.__version__ and rec["checkpoint"] == "best"
    assert (rec["env"], rec["steps"], rec["seed"]) == ("CartPole-v1", steps, 4)
    rand, run = rec["policies"]
    assert (rand["policy"], rand["kind"], rand["run"]) == ("random", "random", None)
    assert (run["policy"], run["kind"]) == (str(cartpole_run), "run")
    assert run["run"]["run_dir"] == str(cartpole_run) and run["run"]["epoch"] == 1
    assert (run["episodes"], run["unfinished_steps"]) == (3, 0)
    assert run["mean_return"] == pytest.approx(ev.V)
    assert run["reward"] == {"count": steps, "min": 1.0, "max": 1.0, "mean": 1.0}
    assert main(["bounds", *argv, "--seed", "4"]) == 0
    out = capsys.readouterr().out
    rows = out.splitlines()[2:]
    assert [r.split()[0] for r in rows] == ["random", str(cartpole_run)]


def one_error_line(capsys, argv: list[str]) -> str:
    code = main(["bounds", *argv])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert captured.err.startswith("error: ") and captured.err.count("\n") == 1, captured.err
    return captured.err.strip()


def test_bad_input_is_one_line(capsys, tmp_path, cartpole_run):
    assert one_error_line(capsys, ["--env", "Hoper-v5"]).startswith(
        "error: unknown env id 'Hoper-v5'; closest valid ids: Hopper-v5"
    )
    assert one_error_line(capsys, []) == (
        "error: bounds needs --env ENV (a registered Gymnasium id, e.g. Hopper-v5)"
    )
    steps = one_error_line(capsys, ["--env", "CartPole-v1", "--steps", "0"])
    assert steps == "error: --steps 0: must be >= 1"
    assert one_error_line(capsys, ["--env", "Hopper-v5", "--policy", "heuristic"]) == (
        "error: --policy heuristic: Gymnasium ships a heuristic for LunarLander only, not Hopper-v5 "
        "(give random or a saved run's directory)"
    )
    missing = tmp_path / "missing"
    assert one_error_line(capsys, ["--env", "CartPole-v1", "--policy", str(missing)]) == (
        f"error: --policy {missing}: no such directory; give random, heuristic (LunarLander only) "
        f"or a saved run's directory"
    )
    assert one_error_line(capsys, ["--env", "CartPole-v1", "--policy", str(tmp_path)]) == (
        f"error: {tmp_path} is not a run directory (no config.json)"
    )
    assert one_error_line(capsys, ["--env", "Acrobot-v1", "--policy", "random", str(cartpole_run)]) == (
        f"error: --policy {cartpole_run}: its run was trained on CartPole-v1, not --env Acrobot-v1 "
        f"(measure it with --env CartPole-v1)"
    )
    assert one_error_line(capsys, ["--env", "CartPole-v1", "--out", str(tmp_path)]) == (
        f"error: --out {tmp_path} is a directory; give a file name (FILE.json)"
    )
    assert list(tmp_path.iterdir()) == []  # nothing written by any refusal
