"""``--impl sb3``: Stable-Baselines3's ddpg, td3, sac and ppo under the project's attacker, writing
the run directory our runs write (algos/sb3_impl.py; docs/learners_continuous.md, "A reference
learner"). SB3 is in the test extra, so none of these tests skips."""

import json
import os

import numpy as np
import pytest
import stable_baselines3  # noqa: F401  (the test extra installs it: these tests never skip)
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from spinup_poison.algos import Callbacks, algo_module, load_policy, make_config, train
from spinup_poison.algos.config import attack_context
from spinup_poison.algos.recorder import StepRecorder
from spinup_poison.algos.sb3_impl import converted_policy_state, make_model, poisoned_env
from spinup_poison.attacks import build_attacker
from spinup_poison.benchmarks.bench import sb3_model
from spinup_poison.run import main
from spinup_poison.utils.envs import env_spaces, make_env
from spinup_poison.utils.files import read_torch
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress
from spinup_poison.utils.results import find_runs, group_by_variant, load_summary

# The done-when command at test scale (seconds): tiny networks, short episodes.
OFF_POLICY = [
    "--env", "Hopper-v5", "--epochs", "2", "--steps_per_epoch", "300", "--start_steps", "100",
    "--update_after", "100", "--hidden_sizes", "32,32", "--num_test_episodes", "1", "--max_ep_len", "150",
]  # fmt: skip
PPO = [
    "--env", "Hopper-v5", "--epochs", "2", "--steps_per_epoch", "300", "--hidden_sizes", "32,32",
    "--num_test_episodes", "1", "--max_ep_len", "150", "--train_pi_iters", "20", "--train_v_iters", "20",
]  # fmt: skip
INSTALL = "pip install -e '.[sb3]'"
ATTACK = ["--attack", "ae", "--preset", "paper", "--C", "0.05", "--seed", "0"]
TINY = {"td3": OFF_POLICY, "sac": OFF_POLICY, "ddpg": OFF_POLICY, "ppo": PPO}
# Our columns SB3 gives no numbers for (its logger records no Q values, no log pi, no loss deltas).
NOT_FROM_SB3 = {
    "td3": {f"{s}{k}" for s in ("Average", "Std", "Max", "Min") for k in ("Q1Vals", "Q2Vals")},
    "ddpg": {f"{s}QVals" for s in ("Average", "Std", "Max", "Min")},
    "sac": {f"{s}{k}" for s in ("Average", "Std", "Max", "Min") for k in ("Q1Vals", "Q2Vals", "LogPi")},
    "ppo": {"DeltaLossPi", "DeltaLossV"},
}


def columns(run_dir) -> list:
    with open(os.path.join(run_dir, "progress.txt")) as f:
        return f.readline().rstrip("\n").split("\t")


@pytest.mark.parametrize("algo", ["td3", "sac", "ddpg", "ppo"])
def test_the_done_when_command_writes_a_run_directory_every_reader_reads(algo, tmp_path, capsys):
    sb3, ours = tmp_path / "sb3" / "r_s0", tmp_path / "ours" / "r_s0"
    assert main([algo, "--impl", "sb3", *TINY[algo], *ATTACK, "--output_dir", str(sb3)]) == 0
    assert main([algo, *TINY[algo], *ATTACK, "--output_dir", str(ours), "--verbose", "false"]) == 0
    names = sorted(os.listdir(sb3))
    assert names == sorted(os.listdir(ours)), names  # no resume.pt left: the run finished
    assert {".spinup_poison_run", ".lock", "config.json", "progress.txt", "status.json"} <= set(names)
    assert {"summary.json", "model_best.pt", "model_final.pt"} <= set(names)
    config = json.load(open(sb3 / "config.json"))
    assert config["impl"] == "sb3" and config["target_seed"] == 0  # pi_dagger as our seed-0 run's
    assert json.load(open(sb3 / "status.json"))["state"] == "finished"
    # The same columns as our run, in the same order, but those SB3 gives no numbers for.
    assert columns(sb3) == [c for c in columns(ours) if c not in NOT_FROM_SB3[algo]]
    prog, summary = read_progress(str(sb3)), load_summary(str(sb3))
    assert len(prog["Epoch"]) == 2 and np.all(np.isfinite(prog["AverageTestEpRet"]))
    for key in ("AverageEpRet", "AveragePoisonedEpRet", "EpLen", "AverageTrainEpRet"):
        assert np.all(np.isfinite(prog[key])), key  # the training episodes SB3 played, logged
    assert summary["V"] == pytest.approx(np.max(prog["AverageTestEpRet"]))
    assert summary["impl"] == "sb3" and summary["sb3_version"] == stable_baselines3.__version__
    assert summary["corrupted_steps"] == prog["CorruptedTotal"][-1] <= summary["C"] == int(0.05 * 600)
    assert summary["corrupted_steps"] > 0 and summary["max_abs_delta"] <= summary["B"]
    assert summary["train_episodes"] > 0 and summary["attack_seconds"] > 0
    for key in ("LossPi", "LossQ") if algo != "ppo" else ("LossPi", "LossV", "KL", "StopIter"):
        assert np.all(np.isfinite(prog[key])), key  # SB3's losses, one value per train() averaged
    # The readers: plot, test_policy, load_policy, and those of the grid table and paper report.
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "sb3"), "--out", str(tmp_path / "c.png")]) == 0
    assert os.path.getsize(tmp_path / "c.png") > 0
    assert main(["test_policy", str(sb3), "--episodes", "1"]) == 0
    assert "mean return over 1 episodes" in capsys.readouterr().out
    policy = load_policy(str(sb3), "best")
    assert policy.act(np.zeros(policy.observation_space.shape)).shape == policy.action_space.shape
    assert list(find_runs([str(tmp_path / "sb3")], "summary.json")) == ["r"]
    ((options, runs),) = group_by_variant([str(sb3)])
    assert options["impl"] == "sb3" and runs == [str(sb3)]


@pytest.mark.parametrize("algo, env", [("td3", "Hopper-v5"), ("sac", "Hopper-v5"), ("ddpg", "Hopper-v5"),
                                       ("ppo", "Hopper-v5"), ("ppo", "CartPole-v1")])  # fmt: skip
def test_the_saved_model_acts_as_sb3_predicts(algo, env):
    cfg = make_config(algo, env=env, hidden_sizes=(32, 32), seed=1)
    model = make_model(cfg, make_env(env))
    with torch.no_grad():  # away from the initial weights (PPO's log std starts at ours, -0.5)
        for p in model.policy.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    obs_space, act_space = env_spaces(env)
    agent = algo_module(algo).make_agent(cfg, obs_space, act_space, [0])
    agent.load_policy_state(converted_policy_state(algo, model, agent.policy_state()))
    obs = np.random.default_rng(0).normal(size=(32, *obs_space.shape)).astype(np.float32)
    ours = np.array([agent.act(o) for o in obs])
    theirs = np.array([model.predict(o, deterministic=True)[0] for o in obs])
    if algo == "ppo" and env == "CartPole-v1":
        assert np.array_equal(ours, theirs)
    else:
        np.testing.assert_allclose(ours, theirs, atol=1e-5)
        assert np.ptp(theirs) > 0.01  # not a constant policy that any copy would match
    if algo == "ppo":  # the rest of the saved network too: the value function and the log std
        with torch.no_grad():
            values = model.policy.predict_values(torch.as_tensor(obs)).squeeze(-1).numpy()
        np.testing.assert_allclose([agent.value(o) for o in obs], values, rtol=1e-5, atol=1e-5)
        if env != "CartPole-v1":
            assert torch.equal(agent.network.pi.log_std, model.policy.log_std)


def test_the_wrapper_and_our_loops_hook_give_the_same_delta_at_every_step():
    """One recorded action stream, two attackers of one config: through SB3's env path (its
    DummyVecEnv over ``poisoned_env``) and through our loops' ``StepRecorder`` on an identically
    seeded env. Episodes are cut at max_ep_len, E binds within episodes and C over the run."""
    cfg = make_config(
        "td3", env="Hopper-v5", attack="ae", preset="paper", B=25.0, E=250.0, C=100, radius=0.3,
        epochs=1, steps_per_epoch=600, max_ep_len=40, seed=3,
    )  # fmt: skip
    spaces, context = env_spaces(cfg.env), attack_context(cfg)
    actions = np.random.default_rng(0).uniform(-1, 1, (cfg.steps_per_epoch, 3)).astype(np.float32)

    ours_attacker = build_attacker(cfg, *spaces, context)
    recorder = StepRecorder(make_env(cfg.env), ours_attacker, cfg.seed, cfg.max_ep_len, cfg.steps_per_epoch)
    obs, ours = recorder.start(), []
    for a in actions:
        state = obs
        o2, seen, _, episode, obs = recorder.step(state, a)
        ours.append((state, ours_attacker.last_delta, seen, episode is not None))

    sb3_attacker = build_attacker(cfg, *spaces, context)
    venv = DummyVecEnv([lambda: poisoned_env(make_env(cfg.env), sb3_attacker, cfg.max_ep_len)])
    venv.seed(cfg.seed)  # as SB3's seed=: the first reset only, as our recorder
    obs, theirs = venv.reset(), []
    for a in actions:
        state = obs[0]
        obs, seen, done, info = venv.step(a[None])
        delta = info[0]["poison_delta"]
        assert float(seen[0]) == pytest.approx(info[0]["true_reward"] + delta, rel=1e-6)  # SB3's float32
        theirs.append((state, delta, info[0]["true_reward"] + delta, bool(done[0])))

    for t, (o, d, r, end) in enumerate(ours):
        o2, d2, r2, end2 = theirs[t]
        assert np.array_equal(o, o2) and d == d2 and r == r2 and end == end2, t
    deltas = np.array([d for _, d, _, _ in ours])
    ends = sum(end for *_, end in ours)
    totals = ours_attacker.summary()
    assert np.count_nonzero(deltas) == totals["corrupted_steps"] == 100 and ends >= 10  # C used up
    assert totals["max_episode_abs_delta"] == 250.0 and 0.3 < totals["wanted_share"] < 0.8  # E bound
    assert ours_attacker.state() == sb3_attacker.state()


def _interrupt_after(epoch: int) -> Callbacks:
    def on_epoch(e, row):
        if e == epoch:
            raise KeyboardInterrupt  # after epoch 3's row: the last checkpoint is epoch 2's

    return Callbacks(on_epoch=on_epoch)


def test_a_killed_run_resumes_from_its_sb3_save_and_never_exceeds_C(tmp_path, capsys):
    out = tmp_path / "r"
    C = 700  # of T = 1200: the first two epochs spend most of it, so a lost attacker state would overshoot
    opts = dict(env="Hopper-v5", epochs=4, steps_per_epoch=300, start_steps=100, update_after=100)
    opts.update(hidden_sizes=(32, 32), num_test_episodes=1, max_ep_len=150, checkpoint_every=2, seed=0)
    opts.update(attack="ae", preset="paper", C=C)
    with pytest.raises(KeyboardInterrupt):
        train("td3", impl="sb3", output_dir=str(out), verbose=False, callbacks=_interrupt_after(3), **opts)
    first = read_progress(str(out))
    assert len(first["Epoch"]) == 3  # epoch 3's row was written, then the run was stopped
    payload = read_torch(str(out / "resume.pt"))  # tensors and plain data: no SB3 pickle inside
    sb3 = payload["learner"]["sb3"]
    assert payload["epoch"] == 2 and sb3["counters"]["num_timesteps"] == 600 and sb3["state_dicts"]
    assert sb3["replay_buffer"]["pos"] == 600 and payload["run"]["attacker_state"]["totals"]
    spent_before = int(first["CorruptedTotal"][1])
    assert 0 < spent_before < C

    argv = ["td3", "--impl", "sb3", "--output_dir", str(out), "--verbose", "false"]
    for k, v in opts.items():
        argv += [f"--{k}", ",".join(map(str, v)) if isinstance(v, tuple) else str(v)]
    assert main(argv) == 0
    assert "resuming from its checkpoint of epoch 2" in capsys.readouterr().out
    final, summary = read_progress(str(out)), load_summary(str(out))
    assert list(final["Epoch"]) == [1, 2, 3, 4] and not (out / "resume.pt").exists()
    for key in ("CorruptedSteps", "CorruptedTotal", "AverageTestEpRet"):
        assert np.array_equal(final[key][:2], first[key][:2]), key  # the first attempt's epochs are kept
    # Both attempts' corrupted steps add up to the total, and the total stays within C.
    total = summary["corrupted_steps"]
    assert int(final["CorruptedSteps"].sum()) == int(final["CorruptedTotal"][-1]) == total
    assert summary["corrupted_steps"] <= C == summary["C"]
    assert final["CorruptedSteps"][2:].sum() == summary["corrupted_steps"] - spent_before
    assert summary["total_steps"] == 1200 and np.all(np.isfinite(final["LossQ"][2:]))


def test_same_seed_same_numbers(tmp_path):
    rows = []
    for name in ("a", "b"):
        argv = ["ddpg", "--impl", "sb3", *OFF_POLICY, *ATTACK, "--output_dir", str(tmp_path / name)]
        assert main(argv) == 0
        rows.append(read_progress(str(tmp_path / name)))
    for key in rows[0]:
        if key not in TIME_COLUMNS:
            np.testing.assert_array_equal(rows[0][key], rows[1][key], err_msg=key)


def test_a_grid_of_seeds_on_two_workers(tmp_path, capsys):
    argv = ["td3", "--impl", "sb3", *OFF_POLICY, *ATTACK[:-2], "--seed", "0", "1", "--workers", "2"]
    argv += ["--exp_name", "g", "--data_dir", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "2 run(s) of td3 on 2 worker(s)" in out and "V (mean ± sample std)" in out
    (row,) = json.load(open(tmp_path / "g" / "grid_summary.json"))
    assert row["seeds"] == 2 and row["corrupted_mean"] <= row["C"]
    configs = [json.load(open(tmp_path / "g" / f"g_s{s}" / "config.json")) for s in (0, 1)]
    assert [c["target_seed"] for c in configs] == [0, 1]  # each seed its own pi_dagger, as ours
    assert all(load_summary(str(tmp_path / "g" / f"g_s{s}"))["impl"] == "sb3" for s in (0, 1))
    assert main(argv) == 0 and "finished earlier, summary reused" in capsys.readouterr().out


def test_a_ray_grid_trains_sb3_runs_as_packs_of_one(tmp_path, capsys, monkeypatch):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    argv = ["sac", "--impl", "sb3", *OFF_POLICY, *ATTACK, "--backend", "ray"]
    assert main(argv + ["--exp_name", "g", "--data_dir", str(tmp_path)]) == 0
    assert "V (mean ± sample std)" in capsys.readouterr().out
    assert load_summary(str(tmp_path / "g" / "g_s0"))["impl"] == "sb3"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["td3", "--impl", "fast"], "--impl 'fast': must be one of ours, sb3"),
        (["duel", "--impl", "sb3"], "SB3's DQN has neither dueling nor double Q-learning; use --impl ours"),
        (["double", "--impl", "sb3"], "SB3's DQN has neither dueling nor double Q-learning; use --impl ours"),
        (["td3", "--impl", "sb3", "--pack", "2"], "--pack 2: --impl sb3 trains one run per process"),
        (["sac", "--impl", "sb3", "--pi_lr", "3e-4"], "--impl sb3 has one learning rate: give --pi_lr"),
        (["ppo", "--impl", "sb3", "--cpu", "2"], "--impl sb3 trains PPO on one process: give --cpu 1"),
    ],
)
def test_one_line_errors(argv, message, capsys, tmp_path):
    small = ["--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "100"]  # were it not refused
    small = TINY.get(argv[0], small)
    assert main(argv + small + ["--data_dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1, err
    assert not any(tmp_path.iterdir())  # nothing was written


def test_without_sb3_installed_it_is_one_line_naming_the_extra(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "stable_baselines3", None)  # import now fails
    assert main(["td3", "--impl", "sb3", "--data_dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == "error: --impl sb3 needs Stable-Baselines3, which is not installed: " + INSTALL + "\n"
    assert main(["td3", *OFF_POLICY, "--data_dir", str(tmp_path), "--verbose", "false"]) == 0  # ours: no SB3


def test_the_benchmark_builds_sb3_with_the_shared_mapping():
    td3 = sb3_model("td3", make_env("Hopper-v5"))
    assert td3.learning_starts == 10000 and td3.tau == pytest.approx(0.005) and td3.batch_size == 100
    assert td3.policy_delay == 2 and td3.target_policy_noise == 0.2 and td3.gradient_steps == 50
    ppo = sb3_model("ppo", make_env("Hopper-v5"))
    assert ppo.n_steps == ppo.batch_size == 4000 and ppo.n_epochs == 80 and ppo.target_kl == 0.01
    assert sb3_model("duel", make_env("CartPole-v1")).batch_size == 64  # DQN stays the benchmark's own
