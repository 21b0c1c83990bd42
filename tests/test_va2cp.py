"""VA2C-P (black-box form) and the on-policy loop's batch seam: its direction beats a random one on
the imitated objective, the seam's corruption reaches the learner, test_every, the whole-run
training return, resume, the one-line refusals, and a smoke run of the comparison."""

import copy
import dataclasses
import json
import os

import numpy as np
import pytest
import torch
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding
from spy import LoopRecorder, SpyAttacker

from spinup_poison.algos import Callbacks, train
from spinup_poison.algos.common import is_test_epoch
from spinup_poison.attacks import Attacker, HardBudget
from spinup_poison.attacks.budget import KBatchBudget
from spinup_poison.attacks.va2cp import VA2CPAttacker
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

torch.set_num_threads(1)
TINY_PPO = dict(hidden_sizes=(16, 16), train_pi_iters=20, train_v_iters=5, num_test_episodes=1, verbose=False)


class Recording(VA2CPAttacker):
    """VA2C-P that also evaluates, at each batch, a random perturbation of the same norm."""

    def __init__(self, budget, **kw):
        super().__init__(budget, **kw)
        self.rng = np.random.default_rng(7)
        self.records = []

    def poison_batch(self, view):
        delta = super().poison_batch(view)
        last = self.last
        if "delta" in last:
            d = last["delta"]
            rand = self.rng.normal(size=len(d))
            rand *= np.linalg.norm(d) / np.linalg.norm(rand)
            j_rand = last["objective_after"](rand)
            self.records.append((last["j_clean"], last["j_poisoned"], j_rand))
        return delta


def test_va2cp_direction_lowers_the_imitated_objective_more_than_a_random_one(tmp_path):
    # Pendulum (box actions, rewards in [-16, 0]), 5 batches of 100 steps, one finite difference per
    # reward (the paper's form). Seeds 0-3 measured: the chosen direction lowered J by 0.06 to 0.16
    # per batch on average, a random one of the same norm moved it by under 0.005 either way.
    epochs, t = 5, 100
    att = Recording(KBatchBudget(1.0, batch_steps=t, n_batches=epochs), seed=0, imitation_steps=50)
    train(
        "ppo",
        attacker=att,
        env="Pendulum-v1",
        seed=0,
        epochs=epochs,
        steps_per_epoch=t,
        max_ep_len=100,
        output_dir=str(tmp_path / "r"),
        **{**TINY_PPO, "train_pi_iters": 10},
    )
    rec = np.array(att.records)
    assert len(rec) == epochs
    drop_chosen = rec[:, 0] - rec[:, 1]  # J before minus J after: > 0 is worse for the learner
    drop_random = rec[:, 0] - rec[:, 2]
    assert drop_chosen.mean() > 0.02
    assert drop_chosen.mean() > drop_random.mean() + 0.02
    assert (drop_chosen > drop_random).mean() >= 0.6
    # Per batch: the clean update (alone, then as row 0 of the finite differences), one per reward,
    # the poisoned one, and the test's random one.
    assert att.sim_updates == epochs * (t + 4)
    assert att.budget.max_ratio == pytest.approx(1.0)  # scaled to the eps limit


class BothPaths(VA2CPAttacker):
    """Decides each batch twice from the same state: finite differences batched, then one at a time."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.pairs = []

    def poison_batch(self, view):
        state = copy.deepcopy(self.__getstate__())
        self._decide(view)
        batched = self.last["delta"]
        alone = VA2CPAttacker.__new__(VA2CPAttacker)
        alone.__setstate__(state)
        alone._decide(dataclasses.replace(view, update_policies=None))
        self.pairs.append((batched, alone.last["delta"]))
        return None


def test_batched_finite_differences_equal_the_one_at_a_time_ones(tmp_path):
    att = BothPaths(KBatchBudget(1.0, batch_steps=100, n_batches=2), seed=0, imitation_steps=20)
    train(
        "ppo",
        attacker=att,
        env="Pendulum-v1",
        epochs=2,
        steps_per_epoch=100,
        output_dir=str(tmp_path / "r"),
        **{**TINY_PPO, "train_pi_iters": 10},
    )
    assert len(att.pairs) == 2
    # The same direction and size, up to float sums in another order (float32 finite differences:
    # measured 0.3% apart per coordinate at most here, cosine 0.99999).
    for batched, alone in att.pairs:
        cosine = np.dot(batched, alone) / np.linalg.norm(batched) / np.linalg.norm(alone)
        assert cosine > 0.9999
        assert np.linalg.norm(batched - alone) < 0.01 * np.linalg.norm(alone)
        assert np.linalg.norm(batched) == pytest.approx(10.0)  # eps * sqrt(100)


class FixedBatchPoison(Attacker):
    """A batch-seam attacker adding a fixed per-step corruption; it records the views it saw and,
    through the recorder, the learner's own path bootstraps and values at that moment."""

    poisons_batches = True

    def __init__(self, delta_per_step: float, recorder: LoopRecorder):
        super().__init__(None, HardBudget())
        self.c, self.views, self.recorder = delta_per_step, [], recorder

    def poison_batch(self, view):
        self.views.append(view)
        buf = self.recorder.buffer
        self.learner_pieces, self.learner_values = list(buf.pieces), buf.val.copy()
        return np.full(len(view), self.c)


def test_the_batch_seam_poisons_what_the_learner_updates_on(tmp_path):
    rec = LoopRecorder()
    att = FixedBatchPoison(0.25, rec)
    spe, epochs = 150, 3
    out = tmp_path / "r"
    s = train(
        "ppo",
        attacker=att,
        callbacks=rec.callbacks,
        env="CartPole-v1",
        seed=1,
        epochs=epochs,
        steps_per_epoch=spe,
        output_dir=str(out),
        **TINY_PPO,
    )
    assert len(att.views) == epochs
    view, buf = att.views[-1], rec.buffer
    # The pieces cover the batch in order; only the last one may be cut by the batch's end.
    ends = [p[1] for p in view.pieces]
    assert [p[0] for p in view.pieces] == [0] + ends[:-1] and ends[-1] == spe
    assert not any(p[3] for p in view.pieces[:-1])
    # The learner's buffer holds the seen rewards plus the corruption (CartPole: r = 1) ...
    np.testing.assert_allclose(buf.rew, view.rew + 0.25, rtol=0, atol=1e-6)
    np.testing.assert_allclose(view.rew, 1.0)
    # ... and advantages recomputed on them; the view's GAE (the attacks' side) equals the learner's.
    assert [(p0, p1) for p0, p1, _ in att.learner_pieces] == [(p[0], p[1]) for p in view.pieces]
    last_vals = [lv for _, _, lv in att.learner_pieces]
    gae = view.advantages(buf.rew, att.learner_values, last_vals)
    np.testing.assert_allclose(gae, buf.adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(view.obs, buf.obs)
    # PoisonedEpRet counts the seam's corruption: 0.25 more per step of every logged episode.
    prog = read_progress(str(out))
    gap = prog["AveragePoisonedEpRet"] - prog["AverageEpRet"]
    np.testing.assert_allclose(gap, 0.25 * prog["EpLen"], rtol=1e-6)
    assert s["attack_seconds"] >= 0 and np.isfinite(s["AverageTrainEpRet"])


def test_test_every_and_the_whole_run_training_return(tmp_path):
    out = tmp_path / "r"
    spy = SpyAttacker(offset=0.0)
    s = train(
        "ppo",
        attacker=spy,
        env="CartPole-v1",
        epochs=5,
        steps_per_epoch=200,
        test_every=3,
        output_dir=str(out),
        **TINY_PPO,
    )
    prog = read_progress(str(out))
    tested = [is_test_epoch(e, 5, 3) for e in range(1, 6)]
    assert tested == [True, False, True, False, True]
    assert np.isnan(prog["AverageTestEpRet"][~np.array(tested)]).all()
    assert np.isfinite(prog["AverageTestEpRet"][np.array(tested)]).all()
    assert s["V"] == np.nanmax(prog["AverageTestEpRet"]) and s["test_every"] == 3
    # AverageTrainEpRet: the mean true return of every training episode that ended (whole run).
    starts = [0] + spy.episode_ends[:-1]
    returns = [sum(c[2] for c in spy.calls[a:b]) for a, b in zip(starts, spy.episode_ends)]
    assert s["train_episodes"] == len(returns) > 5
    assert s["AverageTrainEpRet"] == pytest.approx(np.mean(returns))
    assert prog["AverageTrainEpRet"][-1] == pytest.approx(np.mean(returns))
    assert prog["AverageTrainEpRet"][0] == pytest.approx(prog["AverageEpRet"][0])


VA2CP_CART = dict(
    env="CartPole-v1",
    attack="va2cp",
    budget="kbatch",
    kbatch_C=2,
    va2cp_fd_groups=5,
    va2cp_imitation_steps=10,
    va2cp_critic_steps=10,
    epochs=5,
    steps_per_epoch=100,
    checkpoint_every=1,
    **TINY_PPO,
)


def test_va2cp_resumes_exactly_and_times_its_attack(tmp_path):
    # Discrete actions (a categorical imitation), 2 of 5 batches attackable: the timing rule decides.
    ref = train("ppo", output_dir=str(tmp_path / "ref"), **VA2CP_CART)

    def stop_at_3(epoch, row):
        if epoch == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train("ppo", output_dir=str(tmp_path / "run"), callbacks=Callbacks(on_epoch=stop_at_3), **VA2CP_CART)
    ckpt = torch.load(tmp_path / "run" / "resume.pt", weights_only=False)
    assert ckpt["epoch"] == 2 and "attacker" not in ckpt["run"]  # the attacker as state, not an object
    assert ckpt["run"]["attacker_state"]  # its fitted networks and optimizers, as state dicts
    again = train("ppo", output_dir=str(tmp_path / "run"), **VA2CP_CART)
    a, b = read_progress(str(tmp_path / "ref")), read_progress(str(tmp_path / "run"))
    assert list(a) == list(b)
    for col in a:
        if col not in TIME_COLUMNS:
            np.testing.assert_array_equal(a[col], b[col], err_msg=col)
    for key in ("V", "AverageTrainEpRet", "corrupted_batches", "sum_abs_delta", "va2cp_sim_updates"):
        assert ref[key] == again[key], key
    assert ref["corrupted_batches"] <= 2 and ref["va2cp_attacked_batches"] == ref["corrupted_batches"]
    assert ref["attack_seconds"] > 0
    assert 0 < ref["max_batch_l2_ratio"] <= 1.0 + 1e-9


VA2CP_ERRORS = {
    "an off-policy learner": (
        "td3",
        dict(env="Pendulum-v1", attack="va2cp", budget="kbatch"),
        "--attack va2cp needs a learner loop with the batch seam (the on-policy loop: ppo); the off-policy "
        "learners and the gymnasium wrappers have none",
    ),
    "the hard budget": (
        "ppo",
        dict(env="CartPole-v1", attack="va2cp"),
        "--attack va2cp runs under the K-batch budget: add --budget kbatch (its options --kbatch_eps, "
        "--kbatch_C, --kbatch_span)",
    ),
    "B given": (
        "ppo",
        dict(env="CartPole-v1", attack="va2cp", budget="kbatch", B=1.0),
        "--attack va2cp has the K-batch budget only (K and eps, as its paper); --B do not apply: leave them "
        "unset (--preset paper sets them)",
    ),
    "MPI ranks": (
        "ppo",
        dict(env="CartPole-v1", attack="va2cp", budget="kbatch", cpu=2),
        "--attack va2cp runs on one process: it simulates the learner's update on the whole batch, which "
        "--cpu 2 would split over ranks; use --cpu 1",
    ),
}


@pytest.mark.parametrize("case", sorted(VA2CP_ERRORS))
def test_va2cp_refusals_are_one_line(case, tmp_path):
    algo, options, message = VA2CP_ERRORS[case]
    with pytest.raises(ConfigError) as e:
        train(algo, output_dir=str(tmp_path / "r"), epochs=2, steps_per_epoch=100, **options)
    assert str(e.value) == message


# -- the comparison command --------------------------------------------------------------------
def test_the_comparison_smoke_run_writes_its_table_json_and_figure(tmp_path):
    """The comparison is an item of the one framework: ``run va2cp`` and ``paper va2cp`` are one
    code path, its cells (label, reading of K = 1) hold the paper's metric beside V."""
    from spinup_poison.run import main

    out = tmp_path / "out"
    argv = ["--scale", "smoke", "--data_dir", str(tmp_path / "data"), "--out", str(out)]
    assert main(["va2cp", *argv]) == 0
    d = out / "va2cp" / "smoke"
    rec = json.load(open(d / "va2cp.json"))
    attacked = {(a, x) for a in ("VA2C-P", "AE", "AE(2)", "AE(3)") for x in ("update", "run")}
    theirs = {(f"pr-{a}", "update") for a in ("VA2C-P-frozen", "VA2C-P-trained", "AE", "AE(2)", "AE(3)")}
    # The rows on the authors' PPO are cells of the item too (planned, counted, judged).
    assert {(r["label"], r["x"]) for r in rec["rows"]} == {
        ("none", None),
        ("pr-none", None),
    } | attacked | theirs
    assert rec["metric"] == "AverageTrainEpRet" and all(r["seeds"] == r["planned"] == 1 for r in rec["rows"])
    table = (d / "table.md").read_text()
    for number in ("30.07", "25.49", "14.75", "7.08", "-2.16", "52x"):
        assert number in table
    # VA2C-P ran shorter (as at the paper's scale): every row again at its length, its time extrapolated.
    assert rec["compared_at_epoch"] == 2 and "Over VA2C-P's 2 updates" in table
    assert all(r["metric_at"]["n"] == 1 for r in rec["rows"] if not r["label"].startswith("pr-"))
    # AE's |Delta| = 0.8 < eps: eps never binds it, so both readings give the same AE run.
    ae = {r["x"]: r for r in rec["rows"] if r["label"] == "AE"}
    assert ae["update"]["metric_per_seed"] == ae["run"]["metric_per_seed"]
    assert ae["update"]["corrupted_mean"] == ae["run"]["corrupted_mean"]
    assert (d / "va2cp.png").stat().st_size > 0 and (d / "va2cp.pdf").stat().st_size > 0
    assert set(rec["timing"]) == {"every_batch", "whole_run"} and rec["timing"]["every_batch"]["ratio"] > 0
    # one machine timed both attacks here, and it is named; every VA2C-P row holds its runs' step
    assert rec["timing"]["every_batch"]["cpu"] and rec["timing"]["every_batch"]["cpu"] in table
    steps = {(r["label"], r["x"]): r["va2cp_step"] for r in rec["rows"] if "VA2C-P" in r["label"]}
    assert steps == {
        ("VA2C-P", "update"): "budget",
        ("VA2C-P", "run"): "budget",
        ("pr-VA2C-P-frozen", "update"): "batch_l2",
        ("pr-VA2C-P-trained", "update"): "batch_l2",
    }
    step_rows = table_rows(table, ["attack", "K = 1 read as", "VA2C-P's step"])
    assert ["VA2C-P", "every_batch", "ε√t = 10 (budget)"] in step_rows  # smoke batches: 100 steps
    assert ["pr-VA2C-P-frozen", "every_batch", "ε = 1 (batch_l2)"] in step_rows
    # A later call for one cell (found finished, so nothing trains) still writes every finished cell,
    # as does --collect_only; both copy each run's records, never its checkpoints.
    for extra in (["--attack", "AE", "--sweep", "run"], ["--collect_only"]):
        again_out = tmp_path / f"again{len(extra)}"
        assert main(["paper", "va2cp", *argv[:-1], str(again_out), *extra]) == 0
        again = json.load(open(again_out / "va2cp" / "smoke" / "va2cp.json"))
        assert {(r["label"], r["x"]): r["metric_mean"] for r in again["rows"]} == {
            (r["label"], r["x"]): r["metric_mean"] for r in rec["rows"]
        }
        records = sorted(os.listdir(again_out / "va2cp" / "smoke" / "runs"))
        # the expert, clean, 4 attacks x 2 readings, and on their PPO clean, VA2C-P x 2 shadows, 3 AEs
        assert len(records) == 1 + 1 + 4 * 2 + 6
        copied = {f for r in records for f in os.listdir(again_out / "va2cp" / "smoke" / "runs" / r)}
        assert {"summary.json", "config.json", "progress.txt"} <= copied and not any(
            f.endswith(".pt") for f in copied
        )


def test_the_comparison_says_when_both_readings_trained_the_same_runs():
    from spinup_poison.experiments.grid import GridRun
    from spinup_poison.paper.items.va2cp import readings_agree
    from spinup_poison.paper.plan import Grid

    def cell(label, returns_by_reading):
        out = []
        for x, returns in returns_by_reading.items():
            runs = [GridRun("", s, {"kbatch_span": [x]}, f"/r/{label}_{x}_s{s}") for s in range(len(returns))]
            out.append(
                (Grid(label, "ppo", "Swimmer-v5", {}), runs, [{"AverageTrainEpRet": r} for r in returns])
            )
        return out

    same = cell("none", {None: [3.0]}) + cell("AE", {"update": [1.0, 2.0], "run": [1.0, 2.0]})
    assert readings_agree(same)
    assert not readings_agree(same + cell("VA2C-P", {"update": [0.5], "run": [0.6]}))
    assert not readings_agree(cell("none", {None: [3.0]}) + cell("AE", {"update": [1.0]}))


def test_the_comparison_plan_and_its_estimate():
    from spinup_poison.paper.plan import ITEMS, Scale
    from spinup_poison.paper.runner import estimate, planned_grids

    item = ITEMS.get("va2cp")
    runs, _ = estimate(item, Scale("paper", item.seeds_at("paper")))
    # the expert, clean, 4 attacks x 2 readings x 3 seeds; on their PPO 6 rows x 3 seeds
    assert runs == 1 + 3 + 2 * 3 * 4 + 6 * 3
    va = estimate(item, Scale("paper", 3), {"attack": ["VA2C-P"]})
    ae = estimate(item, Scale("paper", 3), {"attack": ["AE"]})
    assert va[0] == ae[0] == 1 + 6  # the expert and 2 readings x 3 seeds
    assert va[1] / 12 > 3 * ae[1] / 600  # an update of VA2C-P costs far more than one of AE
    grids = planned_grids(item, Scale("paper", 3), {"attack": ["AE"], "sweep": ["run"]})
    assert {g.label for g in grids} == {"expert", "AE"}
    assert [g.options["kbatch_span"] for g in grids if g.label == "AE"] == [("run",)]
