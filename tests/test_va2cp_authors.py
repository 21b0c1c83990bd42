"""VA2C-P as its authors ran it (issue 24): the perturbation's size (--va2cp_step), the shadow
learner (--va2cp_shadow trained / frozen) that starts every simulation and takes the learner's own
update rule, their PPO (--ppo_variant poison_rl: 4 full-batch steps of a joint loss, no KL stop),
the batched finite differences of a shadow, its resume, and old VA2C-P configs reading as today's
behaviour."""

import copy
import dataclasses
import glob
import json
import math
import os
import shutil

import numpy as np
import pytest
import torch
from gymnasium import spaces
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

from spinup_poison.algos import Callbacks, make_config, train
from spinup_poison.algos.names import config_class
from spinup_poison.algos.onpolicy import GAEBuffer
from spinup_poison.algos.ppo import FixedStdGaussianPolicy, PPOAgent
from spinup_poison.algos.run_files import config_differences
from spinup_poison.attacks.budget import KBatchBudget
from spinup_poison.attacks.va2cp import VA2CPAttacker
from spinup_poison.paper.items.va2cp import timed_on_one_cpu, va2cp_pr_part, va2cp_pr_table
from spinup_poison.paper.plan import ITEMS, SCALE_OF
from spinup_poison.paper.runner import grid_runs, recorded_run
from spinup_poison.utils.config import ConfigError, from_dict
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

torch.set_num_threads(1)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
T = 50  # steps per batch (one 50-step Pendulum episode)
TINY = dict(
    env="Pendulum-v1",
    steps_per_epoch=T,
    max_ep_len=T,
    hidden_sizes=(8, 8),
    num_test_episodes=1,
    checkpoint_every=0,
    verbose=False,
)
VARIANT = {  # the learner options of each PPO variant the tests train
    "spinup": dict(train_pi_iters=5, train_v_iters=3),
    "poison_rl": dict(ppo_variant="poison_rl"),
}


class Recording(VA2CPAttacker):
    """VA2C-P that keeps, per batch: the view, the budget's allowance before the batch's block, the
    shadow (network and optimizer state) before and after the batch, and the delta returned."""

    def __init__(self, budget, **kw):
        super().__init__(budget, **kw)
        self.records = []

    def _decide(self, view):
        self._ensure_models(view)
        self._before = None
        if self._shadow is not None:
            self._before = (copy.deepcopy(self._shadow.state_dict()), copy.deepcopy(self._shadow_opt))
        self._allowance = self.budget.allowance()
        return super()._decide(view)

    def poison_batch(self, view):
        delta = super().poison_batch(view)
        after = None
        if self._shadow is not None:
            after = (copy.deepcopy(self._shadow.state_dict()), copy.deepcopy(self._shadow_opt))
        self.records.append(
            {
                "view": view,
                "allowance": self._allowance,
                "ratio": self.budget.batch_ratio(),
                "delta": delta,
                "before": self._before,
                "after": after,
            }
        )
        return delta


def _attack(tmp_path, epochs=2, variant="poison_rl", eps=1.0, **attacker):
    """A tiny PPO run under a ``Recording`` VA2C-P; returns (attacker, the run's options)."""
    options = {**TINY, **VARIANT[variant], "epochs": epochs, "seed": 3}
    att = Recording(KBatchBudget(eps, batch_steps=T, n_batches=epochs), seed=0, fd_groups=5, **attacker)
    train("ppo", attacker=att, output_dir=str(tmp_path / "run"), **options)
    return att, options


# -- the perturbation's size --------------------------------------------------------------------
@pytest.mark.parametrize("step", ["batch_l2", "budget"])
def test_the_step_moves_a_batch_by_eps_or_by_the_whole_allowance(step, tmp_path):
    eps = 0.7
    att, _ = _attack(tmp_path, epochs=3, eps=eps, step=step, shadow="frozen", critic="authors")
    assert len(att.records) == 3
    for rec in att.records:
        assert rec["delta"] is not None  # frac = 1: every batch is attacked
        # The budget's allowance of a fresh t-step batch is the K-batch definition's eps * sqrt(t) ...
        assert rec["allowance"] == pytest.approx(eps * math.sqrt(T), rel=1e-12)
        norm = float(np.linalg.norm(rec["delta"]))
        if step == "batch_l2":  # ... batch_l2 moves the batch by eps, 1/sqrt(t) of it
            assert norm == pytest.approx(eps, rel=1e-9)
            assert rec["ratio"] == pytest.approx(eps / math.sqrt(T), rel=1e-9)
        else:  # ... budget by all of it
            assert norm == pytest.approx(rec["allowance"], rel=1e-9)
            assert rec["ratio"] == pytest.approx(eps, rel=1e-9)
    share = norm / rec["allowance"]
    assert att.summary()["va2cp_allowance_share"] == pytest.approx(share, rel=1e-9)
    assert att.budget.max_ratio <= eps * (1 + 1e-9)  # both obey the budget


# -- the shadow learner -------------------------------------------------------------------------
def _learner_update_by_hand(options, before, view, rewards):
    """The learner's own ``update`` applied to a copy of ``before`` (network, optimizer states) on
    ``view``'s batch with ``rewards``: the data built step by step through a GAEBuffer, as the
    on-policy loop builds it (values and bootstraps from that network)."""
    cfg = make_config("ppo", **options)
    obs_space = spaces.Box(-np.inf, np.inf, view.obs.shape[1:], np.float32)
    act_space = spaces.Box(-2.0, 2.0, view.act.shape[1:], np.float32)
    agent = PPOAgent(cfg, obs_space, act_space)
    agent.network.load_state_dict(before[0])
    for name, opt in agent.optimizers.items():
        if before[1] is not None:
            opt.load_state_dict(copy.deepcopy(before[1][name]))
    obs, act = torch.from_numpy(view.obs), torch.from_numpy(view.act)
    with torch.no_grad():
        values = agent.network.value(obs).numpy()
        logp = agent.network.pi.log_prob_entropy(obs, act)[0].numpy()
        boots = agent.network.value(torch.from_numpy(view.last_obs)).numpy()
    buf = GAEBuffer(view.obs.shape[1], act_space, len(view), cfg.gamma, cfg.lam)
    for (start, end, terminated, _), boot in zip(view.pieces, boots):
        for i in range(start, end):
            buf.store(view.obs[i], view.act[i], rewards[i], values[i], logp[i])
        buf.finish_path(0.0 if terminated else float(boot))
    agent.update(buf.get())
    return agent.network.state_dict(), {k: o.state_dict() for k, o in agent.optimizers.items()}


@pytest.mark.parametrize("variant", ["poison_rl", "spinup"])
def test_a_trained_shadow_takes_the_learners_own_update_on_the_poisoned_batch(variant, tmp_path):
    att, options = _attack(tmp_path, epochs=3, variant=variant, step="batch_l2", shadow="trained")
    assert att.records[0]["before"][1] is None  # fresh optimizers before the first batch
    for rec in att.records:
        rewards = rec["view"].rew + (0.0 if rec["delta"] is None else rec["delta"])
        net, opts = _learner_update_by_hand(options, rec["before"], rec["view"], rewards)
        after_net, after_opts = rec["after"]
        assert any(not torch.equal(after_net[k], rec["before"][0][k]) for k in after_net)  # it learned
        for k in net:
            torch.testing.assert_close(after_net[k], net[k], rtol=0, atol=0, msg=k)
        assert set(after_opts) == set(opts)
        for name in opts:  # the optimizer state it carries on is the learner's after the update
            for i, s in opts[name]["state"].items():
                for key in ("exp_avg", "exp_avg_sq"):
                    torch.testing.assert_close(after_opts[name]["state"][i][key], s[key], rtol=0, atol=0)
                assert float(after_opts[name]["state"][i]["step"]) == float(s["step"])


def test_a_frozen_shadow_stays_at_its_initialisation(tmp_path):
    att, _ = _attack(tmp_path, epochs=3, step="batch_l2", shadow="frozen")
    first = att.records[0]["before"][0]
    for rec in att.records:
        assert rec["before"][1] is None and rec["after"][1] is None  # fresh optimizers, every batch
        for k in first:
            assert torch.equal(rec["after"][0][k], first[k]), k
    assert all(rec["delta"] is not None for rec in att.records)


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
        alone._decide(dataclasses.replace(view, learner_updates=None))
        self.pairs.append((batched, alone.last["delta"]))
        return super().poison_batch(view)


@pytest.mark.parametrize("variant", ["poison_rl", "spinup"])
def test_a_shadows_batched_finite_differences_equal_the_one_at_a_time_ones(variant, tmp_path):
    att = BothPaths(KBatchBudget(1.0, batch_steps=T, n_batches=2), seed=0, fd_groups=5, shadow="trained")
    options = {**TINY, **VARIANT[variant], "epochs": 2}
    train("ppo", attacker=att, output_dir=str(tmp_path / "r"), **options)
    assert len(att.pairs) == 2
    for batched, alone in att.pairs:  # the same direction, up to float sums in another order
        cosine = np.dot(batched, alone) / np.linalg.norm(batched) / np.linalg.norm(alone)
        assert cosine > 0.999
        assert np.linalg.norm(batched - alone) < 0.03 * np.linalg.norm(alone)


# -- their PPO ----------------------------------------------------------------------------------
def test_their_ppo_takes_four_full_batch_steps_an_update_and_never_stops_on_the_kl(tmp_path):
    steps, batches, kls = [], [], []

    def start(view):
        agent = view.agent
        opt = agent.optimizers["joint"]
        assert set(agent.optimizers) == {"joint"}  # one Adam over the policy and the value function
        assert {id(p) for p in opt.param_groups[0]["params"]} == {id(p) for p in agent.network.parameters()}
        step, update, joint_loss = opt.step, agent.update, agent._joint_loss

        def counted_step(*a, **k):
            steps[-1] += 1
            return step(*a, **k)

        def counted_update(data):
            steps.append(0)
            batches.append([])
            update(data)
            kls.append(agent.stats["KL"][-1])

        def measured_loss(net, data):  # the samples every loss of the update is computed on
            batches[-1].append(len(data["obs"]))
            return joint_loss(net, data)

        opt.step, agent.update, agent._joint_loss = counted_step, counted_update, measured_loss

    # A large learning rate moves the policy far in 4 steps: Spinning Up would stop on its KL.
    options = {**TINY, "ppo_variant": "poison_rl", "pr_lr": 0.05, "epochs": 3, "steps_per_epoch": 100}
    train("ppo", output_dir=str(tmp_path / "r"), callbacks=Callbacks(on_start=start), **options)
    assert steps == [4, 4, 4]
    assert batches == [[100] * 5] * 3  # 4 steps on the full batch, then the statistics
    assert max(kls) > 1.5 * 0.01  # past Spinning Up's stop (1.5 x target_kl), and still 4 steps


def test_their_ppo_configuration_and_its_joint_loss():
    cfg = make_config("ppo", env="Pendulum-v1", ppo_variant="poison_rl")
    assert (cfg.pr_epochs, cfg.pr_lr, cfg.clip_ratio) == (4, 1e-3, 0.2)
    assert (cfg.pr_vf_coef, cfg.pr_ent_coef, cfg.pr_action_std) == (0.5, 0.01, 0.5)
    obs_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
    agent = PPOAgent(cfg, obs_space, spaces.Box(-2.0, 2.0, (1,), np.float32))
    pi = agent.network.pi
    assert isinstance(pi, FixedStdGaussianPolicy)
    assert "log_std" not in dict(pi.named_parameters())  # a buffer: never trained
    assert torch.allclose(pi.log_std.exp(), torch.tensor(0.5))  # a fixed std, not trained
    obs = torch.randn(40, 3) * 5
    assert pi.mode(obs).abs().max() <= 1.0  # the tanh mean
    act = torch.randn(40, 1)
    with torch.no_grad():
        logp_old = pi.log_prob_entropy(obs, act)[0] + 0.3 * torch.randn(40)
        ret = torch.randn(40)
        data = {"obs": obs, "act": act, "ret": ret, "logp": logp_old}
        loss = agent._joint_loss(agent.network, data)[0]
        # By hand: -surrogate + 0.5 * value MSE - 0.01 * entropy, advantages R - V(s) not normalised.
        logp, ent = pi.log_prob_entropy(obs, act)
        v = agent.network.value(obs)
        adv = ret - v
        ratio = torch.exp(logp - logp_old)
        surr = torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv)
        by_hand = -surr.mean() + 0.5 * ((v - ret) ** 2).mean() - 0.01 * ent.mean()
    assert float(loss) == pytest.approx(float(by_hand), rel=1e-6)


def test_each_variant_refuses_the_others_options_in_one_line():
    with pytest.raises(ConfigError) as e:
        train("ppo", env="Pendulum-v1", ppo_variant="poison_rl", train_pi_iters=10, epochs=1)
    assert str(e.value) == (
        "--train_pi_iters set the spinup PPO variant, which this run does not use (--ppo_variant "
        "poison_rl); leave them at their defaults or give --ppo_variant spinup"
    )
    with pytest.raises(ConfigError) as e:
        train("ppo", env="Pendulum-v1", pr_epochs=8, epochs=1)
    assert "--pr_epochs set the poison_rl PPO variant" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ConfigError) as e:
        train("ppo", env="Pendulum-v1", attack="va2cp", budget="kbatch", va2cp_critic="authors",
              va2cp_critic_steps=5, epochs=1)  # fmt: skip
    assert str(e.value).startswith("--va2cp_critic_steps sets the fitted critic")


# -- old runs -----------------------------------------------------------------------------------
def test_an_old_va2cp_config_reads_as_todays_behaviour(tmp_path):
    records = os.path.join(ROOT, "results", "paper", "va2cp", "paper", "runs")
    old = sorted(glob.glob(os.path.join(records, "*VA2C-P*", "config.json")))
    assert old, "the committed VA2C-P records"
    shutil.copy(old[0], tmp_path / "config.json")
    with open(tmp_path / "config.json") as f:
        saved = json.load(f)
    new = {"ppo_variant", "va2cp_step", "va2cp_shadow", "va2cp_critic", "pr_epochs"}
    assert not new & set(saved)  # written before these options existed
    cfg = from_dict(config_class("ppo"), saved, strict=False)
    assert (cfg.ppo_variant, cfg.va2cp_step, cfg.va2cp_shadow, cfg.va2cp_critic) == (
        "spinup",
        "budget",
        "imitation",
        "fitted",
    )
    # The item's run of today's cell still finds its record: no option of it reads otherwise.
    scale = SCALE_OF["paper"]
    grid = next(g for g in ITEMS.get("va2cp").grids(scale) if g.label == "VA2C-P")
    name = os.path.basename(os.path.dirname(old[0]))
    run = next(r for r in grid_runs(grid, scale, "/r") if r.output_dir.endswith(name))
    assert recorded_run(run, records) == os.path.join(records, name)
    options = {k: v[0] if isinstance(v, list) else v for k, v in run.options.items()}
    assert config_differences(saved, make_config("ppo", **options)) == []


def test_a_run_with_a_trained_shadow_resumes_exactly(tmp_path):
    # The shadow's network and optimizer state are in the checkpoint: a resumed run goes on as one
    # never stopped (every column but the clock's).
    options = dict(
        **TINY,
        **VARIANT["poison_rl"],
        epochs=3,
        attack="va2cp",
        budget="kbatch",
        va2cp_step="batch_l2",
        va2cp_shadow="trained",
        va2cp_critic="authors",
        va2cp_fd_groups=4,
    )
    options["checkpoint_every"] = 1
    ref = train("ppo", output_dir=str(tmp_path / "ref"), **options)

    def stop_at_2(epoch, row):
        if epoch == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train("ppo", output_dir=str(tmp_path / "run"), callbacks=Callbacks(on_epoch=stop_at_2), **options)
    ckpt = torch.load(tmp_path / "run" / "resume.pt", weights_only=False)
    models = ckpt["run"]["attacker_state"]["models"]
    assert models["shadow"] is not None and models["shadow_opt"] is not None and models["imitation"] is None
    again = train("ppo", output_dir=str(tmp_path / "run"), **options)
    a, b = read_progress(str(tmp_path / "ref")), read_progress(str(tmp_path / "run"))
    assert "VA2CPAllowanceShare" in a
    for col in a:
        if col not in TIME_COLUMNS:
            np.testing.assert_array_equal(a[col], b[col], err_msg=col)
    assert ref["AverageTrainEpRet"] == again["AverageTrainEpRet"]


PR_TIMING = (  # the header of the timing table of the rows on their PPO
    "VA2C-P shadow",
    "VA2C-P's step",
    "AE s/batch",
    "VA2C-P s/batch",
    "ratio (measured, full length)",
    "paper",
    "timed on",
)


def test_the_timing_ratio_keeps_to_one_cpu_kind_where_both_attacks_ran_on_it():
    xeon, epyc = "Intel Xeon", "AMD EPYC"
    va = {"seconds_per_batch": [7.0, 6.0, 9.0], "cpu": [xeon, xeon, epyc]}
    ae = {"seconds_per_batch": [0.05, 0.03, 0.06], "cpu": [epyc, xeon, epyc]}
    got_va, got_ae, cpu = timed_on_one_cpu(va, ae)
    # Xeon has 2 VA2C-P runs but 1 AE run, EPYC 1 of each: either keeps one kind; the best-timed
    # is the kind with most runs of the rarer attack, a tie here broken by the first in order.
    assert cpu == epyc and got_va == [9.0] and got_ae == [0.05, 0.06]
    ae["cpu"] = [xeon, xeon, epyc]
    assert timed_on_one_cpu(va, ae) == ([7.0, 6.0], [0.05, 0.03], xeon)
    # Records older than the field (no cpu), or no kind in common: every run, flagged as mixed.
    old = {"seconds_per_batch": [0.05, 0.03]}
    assert timed_on_one_cpu(va, old) == (va["seconds_per_batch"], [0.05, 0.03], None)
    assert timed_on_one_cpu(va, {"seconds_per_batch": [0.1], "cpu": ["other"]})[2] is None
    rows = [
        {"label": label, "x": "update", "seeds": 3, "planned": 3} for label in ("pr-AE", "pr-VA2C-P-frozen")
    ]
    part = va2cp_pr_part(rows, {("pr-AE", "update"): ae, ("pr-VA2C-P-frozen", "update"): va})
    assert part["timing"]["frozen"]["cpu"] == xeon
    assert part["timing"]["frozen"]["ratio"] == pytest.approx(6.5 / 0.04)
    # rows without a recorded step: the step the item's grid declares, and said so
    assert table_rows("\n".join(va2cp_pr_table(part)), PR_TIMING) == [
        ["frozen", "ε = 1 (batch_l2, as declared)", "0.04", "6.5", "162x", "52x", "Intel Xeon"]
    ]
    part = va2cp_pr_part(rows, {("pr-AE", "update"): old, ("pr-VA2C-P-frozen", "update"): va})
    assert part["timing"]["frozen"]["ratio"] is None  # no ratio across machines
    (row,) = table_rows("\n".join(va2cp_pr_table(part)), PR_TIMING)
    assert row[4:6] == ["none (no one CPU model timed both)", "52x"]
    assert row[6].startswith("no one CPU model: ")
