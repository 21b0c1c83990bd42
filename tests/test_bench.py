"""The benchmark runs end to end in a tiny configuration (its numbers are not asserted: no timed tests)."""
import json

from spinup_poison.bench import dqn_matmuls, main, mlp_matmuls, update_matmuls


def test_bench_tiny_end_to_end(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["--tiny", "--no_sb3", "--only", "duel", "td3", "ppo", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| duel | CartPole-v1 |" in text and "| td3 | Hopper-v5 |" in text and "speedup" in text
    rep = json.load(open(out))
    assert [r["algo"] for r in rep["learners"]] == ["td3", "ppo", "duel"]
    for r in rep["learners"]:
        assert r["steps_per_s"] > 0 and r["grad_step_us"] > 0
    assert {r["attack"] for r in rep["attacker"]} == {"ur", "ae", "ai", "rf", "ap"}
    assert rep["workers"]["one_worker_s"] > 0 and rep["workers"]["two_workers_s"] > 0


def test_bench_rejects_unknown_learner(capsys):
    assert main(["--only", "dqn"]) == 2
    assert "--only dqn: valid learners are td3, sac, ddpg, ppo, duel, double" in capsys.readouterr().err


def test_matmul_counts():
    # One Linear layer of a batch of 8: a forward product, a weight-gradient product, no input gradient.
    assert mlp_matmuls([3, 5], 8, True, False) == [(8, 3, 5), (5, 8, 3)]
    assert len(mlp_matmuls([3, 5, 2], 8, True, False)) == 2 + 2 + 1
    # TD3 does half a policy step per gradient step; SAC a whole one.
    td3, sac = update_matmuls("td3", 11, 3), update_matmuls("sac", 11, 3)
    assert any(s[0] == "half" for s in td3) and not any(s[0] == "half" for s in sac)
    assert len(dqn_matmuls(4, 2, double=True)) == len(dqn_matmuls(4, 2)) + 3
