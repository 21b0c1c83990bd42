"""The command line's help and refusals load no torch, gymnasium or mujoco: each command runs in a
fresh interpreter, which then reports the heavy modules it holds. The lazy packages behind that
still give every name, old import path and built-in registry entry they gave before."""

import json
import os
import subprocess
import sys

import pytest

from spinup_poison.algos.names import available_algos
from spinup_poison.cli.algo_options import algo_help

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("torch", "gymnasium", "mujoco")
MARK = "HEAVY-MODULES:"
# Runs the command line's main on the given arguments, then prints the heavy modules loaded.
RUN_MAIN = f"""
import json, sys
from spinup_poison.run import main
try:
    code = main(json.loads(sys.argv[1]))
except SystemExit as e:
    code = e.code
print({MARK!r} + json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)), file=sys.stderr)
sys.exit(code)
"""


def fresh(code: str, *args: str) -> subprocess.CompletedProcess:
    """``python -c code args`` in a fresh interpreter that imports this checkout."""
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300
    )


def run_cli(argv: list[str]) -> tuple[int, str, str, list[str]]:
    """(exit status, stdout, stderr without the report, the heavy modules loaded) of ``run argv``."""
    proc = fresh(RUN_MAIN, json.dumps(argv))
    lines = proc.stderr.splitlines()
    assert lines and lines[-1].startswith(MARK), proc.stderr
    return proc.returncode, proc.stdout, "\n".join(lines[:-1]), json.loads(lines[-1][len(MARK) :])


def test_the_top_level_help_loads_none():
    code, out, err, heavy = run_cli(["--help"])
    assert heavy == []
    assert (code, err) == (0, "")
    assert out.startswith("usage: python -m spinup_poison.run ALGO [--option value [value ...]] ...\n")
    assert f"Learners: {', '.join(available_algos())}.\n" in out
    assert "Commands: plot, test_policy, medium, bounds, paper, same_buffer, va2cp.\n" in out


@pytest.mark.parametrize("algo", available_algos())
def test_a_learners_help_loads_none(algo):
    code, out, err, heavy = run_cli([algo, "--help"])
    assert heavy == []
    assert (code, err) == (0, "")
    assert out == algo_help(algo) + "\n"
    for title in ("Learner options:", "Run options:", "Attack options:", "Defence options:", "Grid options:"):
        assert f"\n{title}\n" in out


def test_the_builtin_learners_all_have_their_help_checked():
    assert {"duel", "double", "ddpg", "td3", "sac", "ppo"} <= set(available_algos())


@pytest.mark.parametrize(
    "argv, message",
    [
        (["td3", "--bogus", "1"], "error: unknown option --bogus for td3 (see --help)"),
        (["ppo", "--epochs", "x"], "error: --epochs: expected an integer, got 'x'"),
    ],
)
def test_a_refused_option_loads_none(argv, message):
    code, out, err, heavy = run_cli(argv)
    assert heavy == []
    assert (code, out, err) == (2, "", message)


def test_a_command_that_runs_still_loads_torch(tmp_path):
    # The control: the same wrapper sees torch once a command goes past its checks.
    code, out, err, heavy = run_cli(["duel", "--epochs", "1", "--dry_run", "--data_dir", str(tmp_path)])
    assert code == 0, err
    assert "torch" in heavy


CHECK_PACKAGES = """
import json, sys
import spinup_poison.algos.configs, spinup_poison.attacks.config, spinup_poison.defences.config
light = sorted(m for m in ("torch", "gymnasium", "mujoco") if m in sys.modules)
import spinup_poison.algos as algos, spinup_poison.attacks as attacks, spinup_poison.defences as defences
from spinup_poison.algos import train, RunConfig, load_policy
from spinup_poison.attacks import Strategy, build_attacker, ATTACK_NAMES
from spinup_poison.defences import RewardModelFilter
missing = [f"{p.__name__}.{n}" for p in (algos, attacks, defences) for n in p.__all__
           if n not in dir(p) or getattr(p, n) is None]
print(json.dumps({"light": light, "missing": missing, "names": list(ATTACK_NAMES),
                  "submodule": algos.td3.__name__}))
"""


def test_the_lazy_packages_give_every_name_they_list():
    proc = fresh(CHECK_PACKAGES)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert got["light"] == []  # the configs' modules load none of the heavy ones
    assert got["missing"] == []
    assert got["names"] == ["none", "ur", "ae", "ai", "rf", "ap", "va2cp"]
    assert got["submodule"] == "spinup_poison.algos.td3"  # a submodule by attribute, as after an import


def test_an_unknown_name_of_a_lazy_package_is_an_attribute_error():
    import spinup_poison.attacks as attacks

    with pytest.raises(AttributeError, match="module 'spinup_poison.attacks' has no attribute 'nothing'"):
        attacks.nothing  # noqa: B018


REGISTRY_ORDER = """
import json, sys, importlib
importlib.import_module(sys.argv[1])  # a built-in module imported before anything else
from spinup_poison.attacks.registry import AttackEntry, attack_names, register_attack
from spinup_poison.defences.registry import defence_names
register_attack(AttackEntry("mine", "a user's", lambda cfg, parts: None))
print(json.dumps([list(attack_names()), list(defence_names())]))
"""
ATTACK_ORDER = ["none", "ur", "ae", "ai", "rf", "ap", "va2cp", "mine"]
DEFENCE_ORDER = ["none", "clip", "reward_model", "trimmed_td", "drc"]


@pytest.mark.parametrize(
    "first",
    [
        "spinup_poison.attacks.registry",
        "spinup_poison.attacks.strategies",
        "spinup_poison.attacks.va2cp",
        "spinup_poison.defences.trimmed_td",
        "spinup_poison.defences.reward_model",
    ],
)
def test_the_builtin_entries_come_first_in_their_order_whatever_is_imported_first(first):
    proc = fresh(REGISTRY_ORDER, first)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == [ATTACK_ORDER, DEFENCE_ORDER]


def test_a_builtin_name_is_taken_before_the_builtins_were_imported():
    code = (
        "from spinup_poison.attacks.registry import AttackEntry, register_attack\n"
        "register_attack(AttackEntry('ur', 'mine', lambda cfg, parts: None))\n"
    )
    proc = fresh(code)
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1].startswith("ValueError: attack 'ur' is already registered")


def test_the_old_import_paths_give_the_same_objects():
    from spinup_poison.algos import actor_critic, configs, ddpg, dqn, offpolicy, onpolicy, ppo, sac, td3
    from spinup_poison.cli import algo
    from spinup_poison.experiments import grid, grid_flags
    from spinup_poison.utils import files, torch_files

    assert td3.TD3Config is configs.TD3Config and ddpg.DDPGConfig is configs.DDPGConfig
    assert sac.SACConfig is configs.SACConfig and dqn.DQNConfig is configs.DQNConfig
    assert ppo.PPOConfig is configs.PPOConfig and onpolicy.OnPolicyConfig is configs.OnPolicyConfig
    assert offpolicy.OffPolicyConfig is configs.OffPolicyConfig
    assert actor_critic.ActorCriticConfig is configs.ActorCriticConfig
    assert grid.GRID_FLAGS is grid_flags.GRID_FLAGS
    assert algo.algo_help is algo_help
    assert files.read_torch is torch_files.read_torch
    assert files.atomic_torch_save is torch_files.atomic_torch_save
    assert tuple(ppo.ACTIVATIONS) == configs.PPO_ACTIVATIONS  # --activation's choices
