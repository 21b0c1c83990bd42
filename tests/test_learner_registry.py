"""The registry of learners: a learner defined outside the package is its module and one entry.

This module is such a learner's module: ``ToyConfig`` and the four functions below (dueling DQN
with a narrower network, under the name ``toy_duel``) and ``ENTRY``. Registered, the learner trains
through the command line's grid, its runs' policies load like any other's, and the paper's command
takes its name; unregistered, it is unknown again. The registry's messages are one line each.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass
from typing import Tuple

import pytest
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

from spinup_poison.algos import (
    LearnerEntry,
    config_class,
    dqn,
    fixed_options,
    learner_entry,
    learner_names,
    load_policy,
    register_learner,
    sb3_learners,
    unregister_learner,
)
from spinup_poison.algos.names import DQN_SMOKE
from spinup_poison.algos.offpolicy import entry_points
from spinup_poison.algos.registry import trains_in_packs
from spinup_poison.paper.plan import SCALE_OF
from spinup_poison.paper.speeds import run_speed
from spinup_poison.run import main
from spinup_poison.utils.config import ConfigError, opt

TOY = "toy_duel"
BUILT_IN = ("duel", "double", "ddpg", "td3", "sac", "ppo")


@dataclass
class ToyConfig(dqn.DQNConfig):
    """Options of ``toy_duel``: dueling DQN with a narrower network."""

    algo: str = opt(TOY, "Learner name (toy_duel).", "algo")
    hidden_sizes: Tuple[int, ...] = opt((16,), "Hidden layer widths of the feature MLP.", "hid", at_least=1)


check_config, check_pack = dqn.check_config, dqn.check_pack
make_agent, train = entry_points(dqn.DQNAgent)

# duel's family facts; its speeds estimate the toy's CPU-hours (it has no measured speed of its own).
ENTRY = LearnerEntry(
    TOY,
    __name__,
    "ToyConfig",
    "dqn",
    800,
    DQN_SMOKE,
    fixed={"double": False},
    summary="a narrow dueling DQN (a test's)",
    speed="duel",
)


@pytest.fixture
def toy():
    """``toy_duel`` registered for one test, unregistered after it."""
    register_learner(ENTRY)
    try:
        yield ENTRY
    finally:
        unregister_learner(TOY)


def test_the_built_in_learners_are_registered_in_order_and_the_toy_only_while_registered(toy):
    assert learner_names() == (*BUILT_IN, TOY)
    assert sb3_learners() == ("ddpg", "td3", "sac", "ppo")
    unregister_learner(TOY)
    try:
        assert learner_names() == BUILT_IN
        with pytest.raises(ConfigError, match="unknown algorithm 'toy_duel'"):
            config_class(TOY)
    finally:
        register_learner(ENTRY)  # for the fixture's unregister


def test_the_package_reads_a_registered_learner_from_its_entry(toy):
    assert config_class(TOY) is ToyConfig
    assert fixed_options(TOY) == {"algo": TOY, "double": False}
    assert trains_in_packs(TOY) and not trains_in_packs(TOY, "sb3")
    assert SCALE_OF["smoke"].length(TOY, "CartPole-v1") == DQN_SMOKE
    assert SCALE_OF["small"].length(TOY, "CartPole-v1") == SCALE_OF["small"].length("duel", "CartPole-v1")
    assert run_speed(TOY, "CartPole-v1") == run_speed("duel", "CartPole-v1")  # by its entry's speed
    unregister_learner(TOY)
    register_learner(dataclasses.replace(ENTRY, paper_envs=("CartPole-v1",)))  # the paper's tasks
    assert SCALE_OF["small"].cells(("CartPole-v1",)) == [("CartPole-v1", a) for a in ("duel", "double", TOY)]


def test_a_registered_learner_trains_through_the_command_line(toy, tmp_path):
    argv = [TOY, "--env", "CartPole-v1", "--epochs", "2", "--steps_per_epoch", "100", "--seed", "0", "1"]
    assert main([*argv, "--workers", "1", "--data_dir", str(tmp_path)]) == 0
    exp = tmp_path / f"{TOY}_CartPole-v1"
    for seed in (0, 1):
        run = exp / f"{TOY}_CartPole-v1_s{seed}"
        config = json.loads((run / "config.json").read_text())
        assert (config["algo"], config["hidden_sizes"], config["seed"]) == (TOY, [16], seed)
        assert json.loads((run / "summary.json").read_text())["total_steps"] == 200
        policy = load_policy(str(run))  # its saved policy loads as any learner's
        assert policy.config["algo"] == TOY and policy.agent.q.sizes == [4, 16]


def test_the_paper_command_takes_a_registered_learner(toy, tmp_path, capsys):
    dirs = ["--data_dir", str(tmp_path / "data"), "--out", str(tmp_path / "out")]
    assert main(["paper", "list", "--scale", "smoke", "--algo", TOY, *dirs]) == 0
    assert main(["paper", "list", "--scale", "smoke", "--algo", "nope", *dirs]) == 2
    assert f"--algo nope: must be one of {', '.join(BUILT_IN)}, {TOY}" in capsys.readouterr().err


def test_a_paper_item_plans_and_trains_a_registered_learner(toy, tmp_path, capsys):
    # whole takes its cells from the learners' paper_envs; at smoke scale the first cell of each
    # action family is chosen among the learners --algo keeps
    unregister_learner(TOY)
    register_learner(dataclasses.replace(ENTRY, paper_envs=("CartPole-v1",)))
    dirs = ["--data_dir", str(tmp_path / "data"), "--out", str(tmp_path / "out")]
    argv = ["paper", "whole", "--scale", "smoke", "--algo", TOY, "--attack", "none", "AE", *dirs]
    assert main([*argv, "--dry_run"]) == 0
    planned = capsys.readouterr().out.split()
    assert planned and all(os.path.basename(p).startswith(f"{TOY}_CartPole-v1_") for p in planned)
    assert main(argv) == 0  # trained through the paper's grid, and collected into its table
    table = (tmp_path / "out" / "whole" / "smoke" / "table.md").read_text()
    assert any(row[:2] == ["CartPole-v1", TOY] for row in table_rows(table))


def test_the_registrys_messages_are_one_line(toy):
    with pytest.raises(ConfigError) as err:
        learner_entry("duell")
    assert str(err.value) == f"unknown algorithm 'duell'; valid: {', '.join(BUILT_IN)}, {TOY}"
    with pytest.raises(ValueError) as err:
        register_learner(ENTRY)
    assert str(err.value) == (
        "learner 'toy_duel' is already registered (a narrow dueling DQN (a test's)); pick another name, "
        "or unregister_learner('toy_duel') first"
    )
    bad = {
        "learner name 'two words': use letters, digits and underscores only": {"name": "two words"},
        "learner 'other': family 'dqm' is not one of dqn, actor_critic, on_policy": {
            "name": "other",
            "family": "dqm",
        },
        "learner 'other': fixed sets algo itself (to the name); leave it out": {
            "name": "other",
            "fixed": {"algo": "other"},
        },
        "learner 'other': steps_per_epoch must be a positive int": {"name": "other", "steps_per_epoch": 0},
    }
    for message, change in bad.items():
        with pytest.raises(ValueError) as err:
            register_learner(dataclasses.replace(ENTRY, **change))
        assert str(err.value) == message
    with pytest.raises(ValueError) as err:
        unregister_learner("nope")
    assert str(err.value) == f"learner 'nope' is not registered; registered: {', '.join(BUILT_IN)}, {TOY}"
    with pytest.raises(TypeError, match="register_learner takes a LearnerEntry, got dict"):
        register_learner({"name": "x"})
    assert "\n" not in str(err.value)
