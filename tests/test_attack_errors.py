"""Every bad attack input gives one clear line, through the Python API and through the CLI."""

import os
import shutil

import gymnasium as gym
import pytest
import torch
from command import run_command

from spinup_poison.algos import load_target, make_config
from spinup_poison.algos.config import attack_context
from spinup_poison.attacks import build_attacker
from spinup_poison.utils.config import ConfigError

torch.set_num_threads(1)
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
T = 3 * 800  # --epochs 3 with duel's 800 steps per epoch

BOTH = "give either --radius (normalised, in (0, 1)) or --radius_l2 (raw L2), not both"
RADIUS_OUT = (
    "--radius {} is outside (0, 1); it is normalised by L, the largest distance between two actions "
    "(use --radius_l2 for the raw L2 form)"
)

# (CLI flags, the same options for make_config, the exact message)
CASES = {
    "B_negative": (
        ["--attack", "ae", "--B", "-1"],
        {"attack": "ae", "B": -1.0},
        "--B -1.0: the per-step budget must be a finite number >= 0",
    ),
    "B_nan": (
        ["--attack", "ur", "--B", "nan"],
        {"attack": "ur", "B": float("nan")},
        "--B nan: the per-step budget must be a finite number >= 0",
    ),
    "ur_without_C": (
        ["--attack", "ur", "--B", "5"],
        {"attack": "ur", "B": 5.0},
        "--attack ur needs --C (its probability is C/T, the budget spread over the run) or --ur_prob",
    ),
    "C_negative": (
        ["--attack", "ae", "--B", "5", "--C", "-3"],
        {"attack": "ae", "B": 5.0, "C": -3},
        "--C -3: the number of corrupted steps must be >= 0",
    ),
    "C_fraction_above_1": (
        ["--attack", "ae", "--B", "5", "--C", "1.5"],
        {"attack": "ae", "B": 5.0, "C": 1.5},
        "--C 1.5: a fraction of the run's steps must lie in [0, 1] (write a count of steps as an integer)",
    ),
    "C_above_T": (
        ["--attack", "ae", "--B", "5", "--C", str(T + 1)],
        {"attack": "ae", "B": 5.0, "C": T + 1},
        f"--C {T + 1} is larger than the run's {T} steps (epochs x steps_per_epoch); allowed: 0 to {T}, "
        f"or a fraction in [0, 1]",
    ),
    "E_negative": (
        ["--attack", "ai", "--B", "5", "--E", "-2"],
        {"attack": "ai", "B": 5.0, "E": -2.0},
        "--E -2.0: the per-episode budget must be >= 0",
    ),
    "radius_zero": (
        ["--attack", "ae", "--B", "5", "--radius", "0"],
        {"attack": "ae", "B": 5.0, "radius": 0.0},
        RADIUS_OUT.format(0.0),
    ),
    "radius_one": (
        ["--attack", "ai", "--B", "5", "--radius", "1"],
        {"attack": "ai", "B": 5.0, "radius": 1.0},
        RADIUS_OUT.format(1.0),
    ),
    "both_radii": (
        ["--attack", "ae", "--B", "5", "--radius", "0.5", "--radius_l2", "1"],
        {"attack": "ae", "B": 5.0, "radius": 0.5, "radius_l2": 1.0},
        BOTH,
    ),
    "unknown_attack": (
        ["--attack", "flip"],
        {"attack": "flip"},
        "unknown attack 'flip'; valid: none, ur, ae, ai, rf, ap, va2cp",
    ),
    "missing_target": (
        ["--attack", "ae", "--B", "5", "--target_policy", "/no/such/run"],
        {"attack": "ae", "B": 5.0, "target_policy": "/no/such/run"},
        "--target_policy /no/such/run: no such run directory (give 'random' or the directory of a saved run)",
    ),
}


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    from spinup_poison.algos import train

    out = tmp_path_factory.mktemp("runs") / "clean"
    train(
        "duel",
        env="CartPole-v1",
        epochs=1,
        steps_per_epoch=200,
        num_test_episodes=1,
        output_dir=str(out),
        verbose=False,
        seed=0,
    )
    return str(out)


@pytest.fixture(scope="module")
def broken_runs(saved_run, tmp_path_factory):
    """A run whose model_best.pt is garbage, and one whose model_best.pt holds no policy."""
    root = tmp_path_factory.mktemp("broken")
    garbage, foreign = str(root / "garbage"), str(root / "foreign")
    for d in (garbage, foreign):
        shutil.copytree(saved_run, d)
    with open(os.path.join(garbage, "model_best.pt"), "wb") as f:
        f.write(b"not a torch file\n")
    torch.save({"weights": torch.zeros(3)}, os.path.join(foreign, "model_best.pt"))
    return garbage, foreign


def build(env_id="CartPole-v1", **options):
    cfg = make_config("duel", env=env_id, epochs=3, **options)
    env = gym.make(env_id)
    try:
        # A saved pi_dagger is loaded on the learners' side and handed to the attacker.
        return build_attacker(
            cfg, env.observation_space, env.action_space, attack_context(cfg), target=load_target(cfg)
        )
    finally:
        env.close()


def assert_cli_error(args, message, tmp_path, real_process=False):
    """The command refuses ``args`` with exit status 2, one ``error: message`` line on stderr and no
    run directory: through ``main`` in this process (the CLI's own path), or in a real process,
    which also shows that nothing an import prints reaches stderr (3 s of imports a process, so
    only some cases take it)."""
    data = tmp_path / "data"
    env = {**os.environ, "OMP_NUM_THREADS": "1"} if real_process else None
    proc = run_command(["duel", "--epochs", "3", "--data_dir", data, *args], real_process, cwd=REPO, env=env)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert lines[0] == "error: " + message
    assert not data.exists() or not any(data.iterdir())


@pytest.mark.parametrize("case", sorted(CASES))
def test_api_message(case):
    _, options, message = CASES[case]
    with pytest.raises(ConfigError) as err:
        build(**options)
    assert str(err.value) == message
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("case", sorted(CASES))
def test_cli_message(case, tmp_path):
    args, _, message = CASES[case]
    real = case in ("B_nan", "missing_target", "unknown_attack")  # the rest through main, in-process
    assert_cli_error(["--env", "CartPole-v1", *args], message, tmp_path, real_process=real)


def test_B_infinite_api():
    with pytest.raises(ConfigError, match=r"^--B inf: the per-step budget must be a finite number >= 0$"):
        build(attack="ae", B=float("inf"))


def test_radius_l2_outside_box(tmp_path):
    msg = (
        "--radius_l2 4.0 gives r = 1.155 (L = 3.464 for this action box); r must lie in (0, 1), "
        "so radius_l2 in (0, 3.464)"
    )
    with pytest.raises(ConfigError) as err:
        build("Hopper-v5", attack="ae", B=25.0, radius_l2=4.0)
    assert str(err.value) == msg
    with pytest.raises(ConfigError, match="a raw L2 radius must be a finite number > 0"):
        build("Hopper-v5", attack="ae", B=25.0, radius_l2=-1.0)


def test_incompatible_target(saved_run, tmp_path):
    # CartPole's policy (4 observations, 2 actions) as pi_dagger on Acrobot (6 observations, 3 actions)
    msg = f"target policy {saved_run} expects observations of shape (4,), the env gives (6,)"
    with pytest.raises(ConfigError) as err:
        build("Acrobot-v1", attack="ae", B=4.0, target_policy=saved_run)
    assert str(err.value) == msg
    assert_cli_error(
        ["--env", "Acrobot-v1", "--attack", "ae", "--B", "4", "--target_policy", saved_run], msg, tmp_path
    )
    # same observations, other actions
    from gymnasium import spaces

    from spinup_poison.algos import load_policy
    from spinup_poison.attacks import SavedTargetPolicy

    with pytest.raises(ConfigError, match=r"acts in Discrete\(2\), the env's actions are Discrete\(3\)$"):
        SavedTargetPolicy(
            load_policy(saved_run), spaces.Box(-1, 1, shape=(4,)), spaces.Discrete(3), label=saved_run
        )


def test_unreadable_policy_file(broken_runs, tmp_path):
    garbage, foreign = broken_runs
    msg = (
        f"cannot read the saved model {os.path.join(garbage, 'model_best.pt')}: UnpicklingError (not a model "
        f"saved by spinup_poison, or a damaged file)"
    )
    with pytest.raises(ConfigError) as err:
        build(attack="ae", B=5.0, target_policy=garbage)
    assert str(err.value) == msg
    assert_cli_error(
        ["--attack", "ae", "--B", "5", "--target_policy", garbage], msg, tmp_path, real_process=True
    )
    with pytest.raises(ConfigError) as err:
        build(attack="ai", B=5.0, target_policy=foreign)
    assert str(err.value) == (
        f"{os.path.join(foreign, 'model_best.pt')} is not a model saved by spinup_poison (it needs a "
        f"policy, an epoch and a test return)"
    )


def test_target_run_without_a_learner(saved_run, tmp_path):
    # A directory with a model file and a config.json that names no learner of this package.
    other = tmp_path / "other"
    shutil.copytree(saved_run, other)
    (other / "config.json").write_text('{"env": "CartPole-v1"}')
    msg = (
        f"{other / 'config.json'} names no learner this package has (its 'algo' is None; "
        f"valid: duel, double, ddpg, td3, sac, ppo): not a spinup_poison run directory"
    )
    with pytest.raises(ConfigError) as err:
        build(attack="ae", B=5.0, target_policy=str(other))
    assert str(err.value) == msg
    assert_cli_error(["--attack", "ae", "--B", "5", "--target_policy", str(other)], msg, tmp_path)


def test_missing_checkpoint(saved_run):
    with pytest.raises(ConfigError, match=r"^no saved model at .*model_epoch7\.pt"):
        build(attack="ae", B=5.0, target_policy=saved_run, target_checkpoint="7")


def test_medium_errors(saved_run, tmp_path):
    from spinup_poison.cli.medium import main

    with pytest.raises(ConfigError, match=r"has no checkpoints .*--save_freq"):
        main([saved_run])
    with pytest.raises(ConfigError, match="no such run directory"):
        main([str(tmp_path / "nothing")])
    with pytest.raises(ConfigError, match="^usage: "):
        main([])
    assert not os.path.exists(os.path.join(saved_run, "medium.json"))


def test_medium_picks_closest_to_halfway(tmp_path, capsys):
    import json

    from spinup_poison.algos import train
    from spinup_poison.cli.medium import main

    run = str(tmp_path / "clean")
    train(
        "duel",
        env="CartPole-v1",
        epochs=3,
        steps_per_epoch=200,
        num_test_episodes=1,
        save_freq=1,
        output_dir=run,
        verbose=False,
        seed=0,
    )
    assert main([run, "--episodes", "2"]) == 0
    rec = json.load(open(os.path.join(run, "medium.json")))
    rets = {int(k): v for k, v in rec["checkpoint_returns"].items()}
    assert sorted(rets) == [1, 2, 3]
    half = (rec["random_return"] + rec["expert_return"]) / 2
    assert rec["halfway"] == pytest.approx(half)
    assert abs(rets[rec["medium_epoch"]] - half) == min(abs(v - half) for v in rets.values())
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert f"--target_policy {run} --target_checkpoint {rec['medium_epoch']}" in line
    gap = abs(rets[rec["medium_epoch"]] - half) / abs(rec["expert_return"] - rec["random_return"])
    assert rec["medium_gap"] == pytest.approx(gap)
    assert ("no checkpoint returns near halfway" in line) == (gap > 0.25)
    # the choice is usable as a target policy
    build(attack="ae", B=5.0, target_policy=run, target_checkpoint=str(rec["medium_epoch"]))


def test_a_medium_far_from_halfway_is_flagged():
    from spinup_poison.experiments.medium import describe_medium

    rec = {"run_dir": "r", "medium_epoch": 10, "random_return": -2.0, "expert_return": 48.0, "halfway": 23.0}
    near = describe_medium({**rec, "medium_return": 27.0, "medium_gap": 0.08})
    assert near == "medium policy: epoch 10 of r (return 27.0; random -2.0, expert 48.0, halfway 23.0)"
    far = describe_medium({**rec, "medium_return": 38.0, "medium_gap": 0.3})
    assert far.startswith(near.replace("27.0", "38.0"))
    assert "; warning: no checkpoint returns near halfway (the closest is 30% of the random-to-expert" in far
    assert "--save_freq" in far
