"""The benchmark runs end to end in a tiny configuration. Its speed figures are not compared with
targets (no timed tests), but the report's structure is, and every figure must be a finite,
positive measurement: a benchmark that measures nothing fails here.

SB3 is the benchmark's reference, not a test dependency (the ``bench`` extra installs it), so this
test runs with ``--no_sb3`` and checks that the SB3 columns are then empty."""

import json
import math

from spinup_poison.benchmarks.bench import dqn_matmuls, main, mlp_matmuls, update_matmuls

LEARNER_KEYS = {"algo", "env", "pack", "device", "steps_per_s", "sb3_steps_per_s", "reference_grad_step_us",
                "ratio_vs_sb3", "target_ratio", "loop_grad_step_us", "grad_step_us", "sb3_grad_step_us",
                "floor_us", "ratio_vs_floor"}  # fmt: skip


def positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_bench_tiny_end_to_end(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert (
        main(["--tiny", "--no_sb3", "--only", "duel", "td3", "ppo", "--pack", "1", "2", "--out", str(out)])
        == 0
    )
    text = capsys.readouterr().out
    from spinup_poison.algos.nets import flushing_denormals

    assert not flushing_denormals()  # the bench flushed denormals while it measured, then restored them
    assert "| duel | CartPole-v1 | 1 |" in text and "| td3 | Hopper-v5 | 2 |" in text and "speedup" in text
    rep = json.load(open(out))
    assert set(rep) == {"machine", "learners", "attacker", "workers"}
    got = [(r["algo"], r["pack"]) for r in rep["learners"]]  # PPO in packs too
    assert got == [("td3", 1), ("td3", 2), ("ppo", 1), ("ppo", 2), ("duel", 1), ("duel", 2)]
    for r in rep["learners"]:
        assert set(r) == LEARNER_KEYS
        for key in ("steps_per_s", "grad_step_us", "floor_us", "ratio_vs_floor"):
            assert positive(r[key]), (r["algo"], key, r[key])
        # the in-loop gradient step is measured for the off-policy learners (PPO's is its isolated one)
        assert positive(r["loop_grad_step_us"]) == (r["algo"] != "ppo")
        in_loop = r["loop_grad_step_us"] if r["algo"] != "ppo" else r["grad_step_us"]
        assert r["ratio_vs_floor"] == in_loop / r["floor_us"]
        assert (r["target_ratio"] is not None) == (r["pack"] == 1)  # no targets at pack 2
        assert r["sb3_steps_per_s"] is None and r["ratio_vs_sb3"] is None  # --no_sb3: null, JSON's nan
        assert positive(r["reference_grad_step_us"]) == (r["algo"] == "duel" and r["pack"] == 1)
    assert {r["attack"] for r in rep["attacker"]} == {"ur", "ae", "ai", "rf", "ap"}
    assert {r["algo"] for r in rep["attacker"]} == {"td3", "duel"}
    for r in rep["attacker"]:
        assert positive(r["attacker_us"]) and positive(r["step_us"]) and 0 < r["share"] < 1
    w = rep["workers"]
    assert positive(w["one_worker_s"]) and positive(w["two_workers_s"])
    assert w["speedup"] == w["one_worker_s"] / w["two_workers_s"]


def test_bench_rejects_unknown_learner(capsys):
    assert main(["--only", "dqn"]) == 2
    assert "--only dqn: must be one of td3, sac, ddpg, ppo, duel, double" in capsys.readouterr().err


def test_matmul_counts():
    # One Linear layer of a batch of 8: a forward product, a weight-gradient product, no input gradient.
    assert mlp_matmuls([3, 5], 8, True, False) == [(8, 3, 5), (5, 8, 3)]
    assert len(mlp_matmuls([3, 5, 2], 8, True, False)) == 2 + 2 + 1
    # TD3 does half a policy step per gradient step; SAC a whole one.
    td3, sac = update_matmuls("td3", 11, 3), update_matmuls("sac", 11, 3)
    assert any(s[0] == "half" for s in td3) and not any(s[0] == "half" for s in sac)
    assert len(dqn_matmuls(4, 2, double=True)) == len(dqn_matmuls(4, 2)) + 3
