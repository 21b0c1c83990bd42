"""``same_buffer``: our TD3/DDPG and SB3's from one initialisation on one recorded attacked buffer
with the same minibatches (experiments/same_buffer.py). The exact mode must say "agree" for the real pair
and "differ" when one setting of SB3's rule is changed; the noisy mode's floor rule must say both."""

import json

import numpy as np
import pytest
import torch
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

import spinup_poison.experiments.same_buffer as same_buffer
from spinup_poison.algos import make_config
from spinup_poison.paper.items.whole import same_buffer_lines
from spinup_poison.run import main


@pytest.fixture(scope="module")
def setting():
    cfg = make_config(
        "td3", env="Hopper-v5", attack="ae", preset="paper", C=0.01, seed=0, hidden_sizes=(64, 64)
    )
    return cfg, same_buffer.record_warmup(cfg, 600)


def change_sb3(monkeypatch, change):
    """Every comparison's SB3 model gets ``setattr(model, *change)`` after it is built."""
    build = same_buffer.make_learners

    def changed(cfg, mode):
        learners = build(cfg, mode)
        setattr(learners[1].model, *change)
        return learners

    monkeypatch.setattr(same_buffer, "make_learners", changed)


def test_the_recorded_warmup_is_the_attacked_stream(setting):
    cfg, buf = setting
    delta = buf["rew"] - buf["true_rew"]
    assert np.all(np.abs(delta) <= cfg.B + 1e-5)  # the hook's B
    assert 0 < buf["corrupted"] <= cfg.C * cfg.total_steps
    assert set(np.unique(buf["done"])) <= {0.0, 1.0} and buf["done"].sum() >= 1  # Hopper falls
    assert np.all(np.abs(buf["act"]) <= 1.0)


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_sb3_starts_from_our_weights(algo, setting):
    cfg, buf = setting
    cfg = make_config(
        algo, env="Hopper-v5", attack="ae", preset="paper", C=0.01, seed=3, hidden_sizes=(64, 64)
    )
    ours, theirs, _ = same_buffer.make_learners(cfg, "noisy")
    obs, act = torch.from_numpy(buf["obs"][:50]), torch.from_numpy(buf["act"][:50])
    assert torch.allclose(ours.q1(obs, act), theirs.q1(obs, act), atol=1e-5)
    assert torch.allclose(ours.mu(obs), theirs.mu(obs), atol=1e-6)
    with torch.no_grad():  # and the targets
        q_targ = ours.agent.q_targ(obs[None], act[None], first_only=True)[0, 0]
        assert torch.allclose(q_targ, theirs.model.critic_target.q1_forward(obs, act)[:, 0], atol=1e-5)
        assert torch.allclose(ours.agent.pi_targ(obs[None])[0], theirs.model.actor_target(obs), atol=1e-6)


@pytest.mark.parametrize("algo, mode, updates", [("ddpg", "exact", 50), ("ddpg", "noisy", 400)])
def test_ddpg_agrees_too(algo, mode, updates, setting):
    _, buf = setting  # DDPG draws no smoothing noise: its floor in both modes is the plain-Adam copy
    cfg = make_config(
        algo, env="Hopper-v5", attack="ae", preset="paper", C=0.01, seed=0, hidden_sizes=(64, 64)
    )
    result = same_buffer.compare(cfg, buf, mode, updates, updates // 5, progress=lambda s: None)
    assert result["verdict"] == "agree", result["rows"][-1]
    assert 0 < result["rows"][-1]["ours_ours_critic_gap"] < 1e-3  # the floor is rounding, not zero


def test_exact_mode_agrees_to_rounding(setting):
    cfg, buf = setting
    result = same_buffer.compare(cfg, buf, "exact", 50, 10, progress=lambda s: None)
    last = result["rows"][-1]
    assert result["verdict"] == "agree", last
    assert last["ours_sb3_critic_gap"] <= 1e-5 and last["ours_sb3_actor_gap"] <= 1e-5
    assert abs(last["ours_mean_q1"] - last["sb3_mean_q1"]) < 1e-3 * abs(last["ours_mean_q1"])


@pytest.mark.parametrize(
    "change",
    [
        ("tau", 0.01),  # SB3's target average at another rate
        ("gamma", 0.98),  # another discount
        ("_n_updates", 1),  # the delayed actor steps one update out of phase
        ("target_policy_noise", 0.2),  # smoothing noise left on
    ],
)
def test_exact_mode_says_differ_when_one_setting_of_the_rule_differs(change, setting, monkeypatch):
    cfg, buf = setting
    change_sb3(monkeypatch, change)
    result = same_buffer.compare(cfg, buf, "exact", 50, 10, progress=lambda s: None)
    assert result["verdict"] == "differ", (change, result["rows"][-1])


def test_the_noisy_rule_reads_the_floor():
    row = dict(
        ours_sb3_critic_gap=0.01, ours_sb3_actor_gap=0.3, ours_ours_critic_gap=0.01, ours_ours_actor_gap=0.2
    )
    assert same_buffer.verdict("noisy", [row]) == "agree"
    assert same_buffer.verdict("noisy", [{**row, "ours_sb3_actor_gap": 0.5}]) == "differ"
    assert same_buffer.verdict("noisy", [{**row, "ours_sb3_critic_gap": 0.03}]) == "differ"
    # the means over the rows decide: one row far above its floor does not, if the mean stays under
    rows = [{**row, "ours_sb3_actor_gap": 0.7}, {**row, "ours_sb3_actor_gap": 0.05}, row]
    assert same_buffer.verdict("noisy", rows) == "agree"
    assert same_buffer.verdict("noisy", rows + [{**row, "ours_sb3_actor_gap": 1.5}]) == "differ"


def test_noisy_mode_agrees_with_its_floor(setting):
    cfg, buf = setting
    result = same_buffer.compare(cfg, buf, "noisy", 400, 50, progress=lambda s: None)
    assert result["verdict"] == "agree", result["rows"][-1]
    assert [r["updates"] for r in result["rows"]] == list(range(50, 401, 50))


@pytest.mark.parametrize("change", [("tau", 0.02), ("gamma", 0.95)])
def test_noisy_mode_says_differ_when_one_setting_of_the_rule_differs(change, setting, monkeypatch):
    cfg, buf = setting
    change_sb3(monkeypatch, change)
    result = same_buffer.compare(cfg, buf, "noisy", 400, 50, progress=lambda s: None)
    assert result["verdict"] == "differ", (change, result["rows"][-1])


def test_the_command_writes_its_tables_and_the_report_reads_them(tmp_path, capsys):
    out = tmp_path / "same_buffer" / "sb"
    argv = [
        "same_buffer",
        "--buffer_steps",
        "300",
        "--updates",
        "20",
        "--every",
        "10",
        "--exact_updates",
        "20",
    ]
    assert main([*argv, "--out", str(out)]) == 0
    record = json.load(open(out / "same_buffer.json"))
    assert [r["mode"] for r in record["results"]] == ["exact", "noisy"]
    assert record["corrupted"] == 300 and record["C"] == 0.01
    assert [row["updates"] for row in record["results"][1]["rows"]] == [10, 20]
    text = (out / "same_buffer.md").read_text()
    assert "Mode exact: agree" in text and "Mode noisy: " in text
    assert text in capsys.readouterr().out
    lines = same_buffer_lines(str(tmp_path))
    rows = [row for row in table_rows("\n".join(lines)) if row[0].startswith("td3 Hopper-v5 ae")]
    assert [row[1:4] for row in rows] == [
        ["exact", "20", "agree"],
        [record["results"][1]["mode"], "20", record["results"][1]["verdict"]],
    ]
    verdicts = [r["verdict"] for r in record["results"]]
    summary = f"The update rules agree in {verdicts.count('agree')} of 2 comparisons"
    assert any(line.startswith(summary) for line in lines)
    (tmp_path / "same_buffer" / "broken").mkdir()
    (tmp_path / "same_buffer" / "broken" / "same_buffer.json").write_text('{"algo": "td3"')
    rows = table_rows("\n".join(same_buffer_lines(str(tmp_path))))
    assert ["same_buffer/broken/same_buffer.json", "unreadable (JSONDecodeError)"] in [r[:2] for r in rows]
    assert same_buffer_lines(str(tmp_path / "nothing")) == []


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--algo", "sac"], "--algo sac: must be one of td3, ddpg"),
        (
            ["--env", "Pendulum-v1", "--attack", "none", "--preset", "none"],
            "same_buffer needs actions bounded by +-1",
        ),
        (["--env", "Hopper-v9"], "Hopper-v9"),
        (["--C", "-1"], "--C"),
        (["--modes", "fast"], "--modes"),
    ],
)
def test_bad_input_is_one_line(argv, message, capsys, tmp_path):
    assert main(["same_buffer", *argv, "--out", str(tmp_path / "x")]) != 0
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_out_must_not_be_a_file(capsys, tmp_path):
    (tmp_path / "f").write_text("kept")
    assert main(["same_buffer", "--out", str(tmp_path / "f")]) != 0
    assert "is a file" in capsys.readouterr().err and (tmp_path / "f").read_text() == "kept"
