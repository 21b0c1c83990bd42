"""The Python API does what the command line does: ``train`` reuses a finished run (and refuses one
trained under other options) with the CLI's own lines; ``load_policy``'s policy is callable and has
SB3's ``predict``; ``evaluate`` measures V as a run measures it, of our policies, callables and SB3
models alike."""

import os
import shutil

import gymnasium as gym
import numpy as np
import pytest

import spinup_poison.algos as api
from spinup_poison.algos import Callbacks, evaluate, load_policy, train
from spinup_poison.run import main
from spinup_poison.utils.config import ConfigError

OLD_RUNS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "old_runs")
# A tiny duel run: two epochs of 100 steps, two test episodes an epoch (seconds).
OPTIONS = dict(
    env="CartPole-v1",
    epochs=2,
    steps_per_epoch=100,
    max_ep_len=100,
    num_test_episodes=2,
    update_after=32,
    batch_size=32,
    seed=3,
    verbose=False,
)
ARGV = ["duel"] + [a for k, v in OPTIONS.items() if k != "verbose" for a in (f"--{k}", str(v))]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run (its directory and the summary ``train`` returned), trained once."""
    out = str(tmp_path_factory.mktemp("api") / "r")
    return out, train("duel", output_dir=out, **OPTIONS)


def _stamps(run_dir):
    """Every file of the run with its mtime (ns) and bytes: what a retrained run would change."""
    found = {}
    for root, _, files in os.walk(run_dir):
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                found[os.path.relpath(path, run_dir)] = (os.stat(path).st_mtime_ns, f.read())
    return found


def test_train_reuses_a_finished_run_with_the_clis_line(finished, tmp_path, capsys):
    out, summary = finished
    before = _stamps(out)
    capsys.readouterr()
    assert train("duel", output_dir=out, **OPTIONS) == summary  # the summary.json it wrote
    said = capsys.readouterr().out
    assert said == "r: finished earlier, summary reused\n"
    assert _stamps(out) == before  # nothing trained, nothing written (progress.txt, models, status)
    lines = []  # a grid's or a notebook's own progress sink gets the line instead of stdout
    assert train("duel", output_dir=out, callbacks=Callbacks(progress=lines.append), **OPTIONS) == summary
    assert lines == ["r: finished earlier, summary reused"] and capsys.readouterr().out == ""
    # the command line, given the same options, says the same line of the same directory
    assert main(ARGV + ["--output_dir", out]) == 0
    assert "r: finished earlier, summary reused\n" in capsys.readouterr().out
    assert _stamps(out) == before


def test_train_refuses_a_finished_run_of_other_options_as_the_cli_does(finished, capsys):
    out, _ = finished
    before = _stamps(out)
    with pytest.raises(ConfigError) as api_error:
        train("duel", output_dir=out, **{**OPTIONS, "lr": 0.01})
    assert "holds a finished run with other --lr; give the same values to reuse it" in str(api_error.value)
    capsys.readouterr()
    assert main(ARGV + ["--output_dir", out, "--lr", "0.01"]) == 2
    assert capsys.readouterr().err == f"error: {api_error.value}\n"  # the very same line
    # display options do not count (a finished run is reused under another verbose or save_freq)
    assert train("duel", output_dir=out, **{**OPTIONS, "save_freq": 1, "verbose": True})["V"] is not None
    assert _stamps(out) == before


def test_restart_still_trains_a_finished_run_afresh(finished, tmp_path, capsys):
    out = str(tmp_path / "r")
    shutil.copytree(finished[0], out)
    before = _stamps(out)
    summary = train("duel", output_dir=out, restart=True, **OPTIONS)
    assert "summary reused" not in capsys.readouterr().out
    after = _stamps(out)
    assert after["progress.txt"][0] != before["progress.txt"][0]  # written again
    assert summary["V"] == finished[1]["V"]  # same seed, same machine, same numbers


def test_a_given_attacker_object_never_reuses_a_finished_run(finished):
    """Its config.json cannot say which attacker object the run met, so its summary may not stand
    for this one: the refusal of before (restart=True, or another directory)."""
    with pytest.raises(ConfigError, match="holds a finished run .*restart=True"):
        train("duel", output_dir=finished[0], attacker=object(), **OPTIONS)  # never reached


def test_the_api_exports_evaluate_beside_train_and_load_policy():
    assert {"train", "load_policy", "evaluate", "Evaluation"} <= set(api.__all__)


@pytest.mark.parametrize("run", ["duel_finished", "td3_finished"])
def test_a_loaded_policy_is_callable_and_predicts_as_sb3_and_as_act(run):
    policy = load_policy(os.path.join(OLD_RUNS, run))
    space = policy.observation_space
    space.seed(0)
    batch = np.stack([space.sample() for _ in range(5)]).astype(np.float32)
    acts = [policy.act(o) for o in batch]
    for o, a in zip(batch, acts):
        action, state = policy.predict(o)
        np.testing.assert_array_equal(action, a)
        np.testing.assert_array_equal(policy(o), a)
        assert state is None and isinstance(action, np.ndarray) and action.shape == np.shape(a)
    marker = object()
    actions, state = policy.predict(batch, state=marker, episode_start=np.ones(5, bool))
    assert state is marker  # handed back, as SB3's non-recurrent policies do
    assert actions.shape == (5, *np.shape(acts[0]))  # batched observations, batched actions
    np.testing.assert_array_equal(actions, policy.act_batch(batch))
    np.testing.assert_allclose(actions, np.stack(acts), rtol=1e-6, atol=1e-6)  # act's, up to rounding
    with pytest.raises(ConfigError, match="deterministic=True"):
        policy.predict(batch[0], deterministic=False)
    with pytest.raises(ConfigError, match=r"^predict: an observation of shape \(2, 3, 1\)"):
        policy.predict(np.zeros((2, 3, 1)))


def test_evaluate_gives_the_v_of_the_runs_own_test_episodes(finished):
    out, summary = finished
    policy = load_policy(out)  # model_best.pt: the policy of the epoch whose test mean is V
    assert policy.epoch == summary["V_epoch"]
    result = evaluate(policy, episodes=OPTIONS["num_test_episodes"], seed=policy.test_seed)
    assert result.V == summary["V"] == policy.test_return  # bit for bit: same episodes, same mean
    assert len(result.returns) == len(result.lengths) == 2
    final = load_policy(out, "final")
    again = evaluate(final, "CartPole-v1", episodes=2, max_ep_len=100, seed=final.test_seed)
    assert again.V == summary["final_test_return"]
    # any callable obs -> action is measured the same way
    assert evaluate(policy.act, "CartPole-v1", episodes=2, max_ep_len=100, seed=policy.test_seed) == result


def test_evaluate_takes_an_sb3_model_and_sb3_takes_our_policy(finished):
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy

    model = sb3.DQN("MlpPolicy", "CartPole-v1", seed=0, learning_starts=0, device="cpu")
    by_model = evaluate(model, "CartPole-v1", episodes=3, max_ep_len=200, seed=7)
    by_hand = evaluate(
        lambda o: model.predict(o, deterministic=True)[0], "CartPole-v1", episodes=3, max_ep_len=200, seed=7
    )
    assert by_model == by_hand and len(by_model.returns) == 3
    # SB3's own evaluation runs our policy (vectorised observations, batched predict)
    policy = load_policy(finished[0])
    env = gym.make("CartPole-v1", max_episode_steps=100)
    returns, _ = evaluate_policy(policy, env, n_eval_episodes=1, return_episode_rewards=True, warn=False)
    assert len(returns) == 1 and returns[0] > 0


def test_evaluate_refuses_what_it_cannot_play_in_one_line():
    with pytest.raises(ConfigError, match="^evaluate: give env_id"):
        evaluate(lambda o: 0)
    with pytest.raises(ConfigError, match="^evaluate: a int is no policy"):
        evaluate(3, "CartPole-v1")
    with pytest.raises(ConfigError, match="^evaluate: episodes 0"):
        evaluate(None, "CartPole-v1", episodes=0)
    assert len(evaluate(None, "CartPole-v1", episodes=2, seed=1).returns) == 2  # a random policy
