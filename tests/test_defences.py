"""Reward defences (``--defence``): the seam never hands a defence the true reward, each baseline
changes exactly the rewards it should, the measured statistics are right, packs and resumes keep
them, the trimmed TD loss's hand-written gradient is autograd's, and every mistake is one line."""

import io
import json
import math
import os

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from spy import LoopRecorder, SpyAttacker

from spinup_poison.algos import Callbacks, make_config, train, train_pack
from spinup_poison.algos.dqn import DQNAgent, DuelingQNetwork
from spinup_poison.algos.recorder import StepRecorder
from spinup_poison.algos.td3 import TD3Agent
from spinup_poison.attacks import NoAttack
from spinup_poison.attacks.presets import PAPER_PARAMETERS, REWARD_BOUNDS
from spinup_poison.defences import (
    ClipFilter,
    DefenceContext,
    DefenceEntry,
    DefenceStats,
    RewardFilter,
    RewardModelFilter,
    calibration,
    check_defence_values,
    defence_names,
    register_defence,
    unregister_defence,
)
from spinup_poison.defences.reward_model import REPORTED_K
from spinup_poison.defences.trimmed_td import kept
from spinup_poison.run import main
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

DUEL_FAST = dict(
    env="CartPole-v1",
    epochs=1,
    steps_per_epoch=200,
    update_after=64,
    num_test_episodes=1,
    verbose=False,
)
TD3_FAST = dict(
    env="Hopper-v5",
    attack="ae",
    preset="paper",
    epochs=1,
    steps_per_epoch=300,
    start_steps=100,
    update_after=100,
    update_every=50,
    hidden_sizes=(32, 32),
    num_test_episodes=1,
    max_ep_len=150,
    verbose=False,
)


# -- the seam ------------------------------------------------------------------------------------
class SpyFilter(RewardFilter):
    """Records every call and stores r_seen + 1."""

    name = "spy"

    def __init__(self):
        self.calls = []  # (obs, act, r_seen, obs2, terminated)

    def filter(self, obs, act, r_seen, obs2, terminated):
        self.calls.append((np.array(obs), act, r_seen, np.array(obs2), terminated))
        return r_seen + 1.0, True


@pytest.fixture
def spy_defence():
    built = []
    register_defence(
        DefenceEntry("spy", "test spy", build=lambda cfg, parts: built.append(SpyFilter()) or built[-1])
    )
    try:
        yield built
    finally:
        unregister_defence("spy")


def test_the_defence_never_receives_the_true_reward(spy_defence, tmp_path):
    attacker, loop = SpyAttacker(offset=100.0), LoopRecorder()
    train(
        "duel",
        defence="spy",
        attacker=attacker,
        callbacks=loop.callbacks,
        output_dir=str(tmp_path),
        **DUEL_FAST,
    )
    (spy,) = spy_defence
    n = DUEL_FAST["steps_per_epoch"]
    assert len(spy.calls) == len(attacker.calls) == n
    for (obs, act, r_seen, _, terminated), (a_obs, a_act, r_true) in zip(spy.calls, attacker.calls):
        assert r_seen == r_true + 100.0 != r_true  # the attacker's output, never the truth
        np.testing.assert_array_equal(obs, a_obs)
        assert act == a_act and isinstance(terminated, bool)
    # s' is the buffer's next state, and the buffer stores what the defence returned.
    buf = loop.buffer
    np.testing.assert_array_equal(
        buf.obs2[:n].numpy(), np.stack([c[3] for c in spy.calls]).astype(np.float32)
    )
    assert buf.rew[:n].tolist() == [c[2] + 1.0 for c in spy.calls]
    assert buf.done[:n].tolist() == [float(c[4]) for c in spy.calls]
    summary = json.load(open(tmp_path / "summary.json"))
    assert summary["defence"] == "spy" and summary["defence_changed"] == n  # every reward moved by 1
    assert summary["defence_precision"] == 1.0 and summary["defence_recall"] == 1.0


def test_a_loop_that_defends_batches_gets_no_per_step_call():
    env, spy = gym.make("CartPole-v1"), SpyFilter()
    rec = StepRecorder(
        env, NoAttack(), 0, 500, 100, defence=spy, defence_stats=DefenceStats(), defence_per_step=False
    )
    o = rec.start()
    for _ in range(20):
        _, r, _, _, o = rec.step(o, 0)
        assert r == 1.0 and rec.keep
    assert spy.calls == [] and rec.defence_stats.epoch["changed"] == 0


def test_an_old_checkpoint_without_defence_state_resumes_with_fresh_totals():
    env = gym.make("CartPole-v1")
    rec = StepRecorder(env, NoAttack(), 0, 500, 100, defence=ClipFilter(0, 0.5), defence_stats=DefenceStats())
    o = rec.start()
    for _ in range(5):
        _, r, _, _, o = rec.step(o, 1)
    state = rec.state()
    assert state["defence"]["stats"]["epoch"]["changed"] == 5
    old = {k: v for k, v in state.items() if k != "defence"}  # as written before defences
    fresh = StepRecorder(
        env, NoAttack(), 0, 500, 100, defence=ClipFilter(0, 0.5), defence_stats=DefenceStats()
    )
    fresh.resume(old)
    assert fresh.defence_stats.epoch["changed"] == 0 and fresh.steps == 5
    fresh.resume(state)
    assert fresh.defence_stats.epoch["changed"] == 5
    assert "defence" not in StepRecorder(env, NoAttack(), 0, 500, 100).state()  # no defence: as before


# -- clip ----------------------------------------------------------------------------------------
finite = st.floats(-50, 50, allow_nan=False)


@given(rewards=st.lists(finite, min_size=1, max_size=100), low=finite, width=st.floats(0, 20))
@settings(max_examples=200, deadline=None)
def test_clip_changes_exactly_the_out_of_range_rewards(rewards, low, width):
    high = low + width
    f = ClipFilter(low, high)
    stored = []
    for r in rewards:
        r_store, keep = f.filter(None, None, r, None, False)
        assert keep
        assert (r_store != r) == (r < low or r > high)
        assert low <= r_store <= high and (r_store == r or r_store in (low, high))
        stored.append(r_store)
    np.testing.assert_array_equal(f.filter_batch(None, None, np.array(rewards), None, None), stored)


def test_every_paper_env_declares_a_reward_range_with_its_source():
    assert set(REWARD_BOUNDS) == set(PAPER_PARAMETERS)
    for env_id, (low, high, source) in REWARD_BOUNDS.items():
        assert low <= high and "Gymnasium" in source, env_id
        assert "exact" in source or "measured" in source, env_id


BOUNDS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", "bounds")


def test_every_committed_measurement_lies_inside_the_declared_range():
    """results/bounds/ (the bounds command's files) are what the declared ranges rest on: every step
    any measured policy took is inside its env's REWARD_BOUNDS."""
    if not os.path.isdir(BOUNDS_DIR):
        pytest.skip("no committed measurements in this checkout")
    files = sorted(os.listdir(BOUNDS_DIR))
    assert files
    for name in files:
        record = json.load(open(os.path.join(BOUNDS_DIR, name)))
        low, high, _ = REWARD_BOUNDS[record["env"]]
        assert name == f"{record['env']}.json"
        for p in record["policies"]:
            assert p["steps"] == p["reward"]["count"] >= 5000, (name, p["policy"])
            assert low <= p["reward"]["min"] <= p["reward"]["max"] <= high, (name, p["policy"])


# -- reward_model ---------------------------------------------------------------------------------
def synthetic_stream(n, corrupt_at, seed=0):
    """(obs, act, r_true, r_seen) rows: r = f(s, a) + small noise, -3 or +3 added at ``corrupt_at``."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    r = 1.0 + 2.0 * obs[:, 0] - obs[:, 1] + 0.5 * act[:, 0] * obs[:, 2] + 0.02 * rng.standard_normal(n)
    seen = r.copy()
    seen[corrupt_at] += np.where(np.arange(len(corrupt_at)) % 2, 3.0, -3.0)
    return obs, act, r, seen


def model_filter(**kw):
    box = spaces.Box(-1, 1, (3,))
    return RewardModelFilter(
        box, spaces.Box(-1, 1, (2,)), **{"warmup": 2000, "fit_every": 10, "seed": 3, **kw}
    )


@pytest.mark.parametrize("drop", [False, True])
def test_reward_model_handles_exactly_the_outliers(drop):
    n, warmup = 3000, 2000
    corrupt_at = np.arange(warmup + 17, n, 47)  # 21 corruptions after the warm-up
    obs, act, _, seen = synthetic_stream(n, corrupt_at)
    torch_state, np_state = torch.get_rng_state(), np.random.get_state()
    f = model_filter(drop=drop)
    handled = []
    for t in range(n):
        pred = f.predict(f.features(obs[t], act[t])) if f.fitted else None
        r_store, keep = f.filter(obs[t], act[t], float(seen[t]), obs[t], False)
        if not keep or r_store != seen[t]:
            handled.append(t)
            assert (not keep and r_store == seen[t]) if drop else (keep and r_store == pytest.approx(pred))
    assert handled == corrupt_at.tolist()  # every outlier, and nothing else
    # Its own generators: torch's and numpy's global streams are untouched.
    assert torch.equal(torch.get_rng_state(), torch_state)
    assert np.random.get_state()[1].tolist() == np_state[1].tolist()


def test_reward_model_state_continues_exactly():
    n = 2600
    obs, act, _, seen = synthetic_stream(n, np.arange(2100, n, 50), seed=1)
    a = model_filter()
    for t in range(1300):
        a.filter(obs[t], act[t], float(seen[t]), obs[t], False)
    buf = io.BytesIO()
    torch.save(a.state(), buf)  # as a checkpoint does
    b = model_filter()
    b.load_state(torch.load(io.BytesIO(buf.getvalue()), weights_only=False))
    for t in range(1300, n):
        assert a.filter(obs[t], act[t], float(seen[t]), obs[t], False) == b.filter(
            obs[t], act[t], float(seen[t]), obs[t], False
        )
    for p, q in zip(a.params, b.params):
        assert torch.equal(p, q)


def test_reward_model_counts_the_scores_a_threshold_is_calibrated_on():
    """After the warm-up every step's score |e - median| / sigma is counted; the share above k is
    what the outlier share would be at k, and it survives a checkpoint."""
    n, warmup = 3000, 2000
    obs, act, _, seen = synthetic_stream(n, np.arange(warmup + 17, n, 47))
    f = model_filter(k=1e9)  # nothing is an outlier: the stream the model learns is the one scored
    scores = []
    for t in range(n):
        if t >= warmup and f.scale < math.inf:  # the score the step will get, from this step's rule
            scores.append(abs(float(seen[t]) - f.predict(f.features(obs[t], act[t])) - f.centre) / f.scale)
        assert f.filter(obs[t], act[t], float(seen[t]), obs[t], False) == (float(seen[t]), True)
    summary = f.summary()
    assert summary["defence_scored"] == len(scores) == n - warmup
    scores = np.array(scores)
    assert summary["defence_share_above_k"]["10"] == f.share_above(10.0)
    for k in (1.0, 10.0, 100.0):  # edges of the score bins: exact
        assert f.share_above(k) == pytest.approx(np.mean(scores >= k))
    assert f.share_above(5.0) >= np.mean(scores > 5.0)  # between edges: never an underestimate
    assert 0 < np.mean(scores > 5.0) < 0.05  # the planted corruptions (1 in 47) and a few clean steps
    g = model_filter(k=1e9)
    g.load_state(f.state())
    assert g.summary() == summary


CALIBRATION_RUNS = os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", "calibration", "reward_model"
)


def test_the_calibration_shares_are_the_committed_runs_and_the_rule_picks_k():
    assert calibration.CALIBRATION_KS == REPORTED_K
    if not os.path.isdir(CALIBRATION_RUNS):
        pytest.skip("no committed calibration runs in this checkout")
    measured = {}
    for name in sorted(os.listdir(CALIBRATION_RUNS)):
        config = json.load(open(os.path.join(CALIBRATION_RUNS, name, "config.json")))
        summary = json.load(open(os.path.join(CALIBRATION_RUNS, name, "summary.json")))
        assert (config["attack"], config["defence"], config["defence_k"]) == ("none", "reward_model", 1e9)
        shares = tuple(round(summary["defence_share_above_k"][f"{k:g}"], 5) for k in REPORTED_K)
        measured.setdefault(config["env"], {})[name] = shares
    assert measured == calibration.CALIBRATION_SHARES
    # The rule: the smallest k at most half of 1% on every run; at the bare 1% it would take 7.
    assert calibration.calibrated_k("CartPole-v1") == 10.0
    assert calibration.choose_k(measured["CartPole-v1"], safety=1.0) == 7.0
    one_bad_run = {**measured["CartPole-v1"], "bad": (1.0,) * 8 + (0.006,)}
    assert calibration.choose_k(one_bad_run) is None  # no k keeps that run under 0.5%
    # Hopper's velocity term spreads the clean residuals: 1.1% above k = 10, 0.47% above 20.
    assert calibration.calibrated_k("Hopper-v5") == 20.0
    assert calibration.calibrated_k("Walker2d-v5") is None  # no calibration runs: the default k


# -- statistics ------------------------------------------------------------------------------------
flags = st.tuples(st.booleans(), st.booleans(), st.booleans())


@given(epochs=st.lists(st.lists(flags, max_size=30), min_size=1, max_size=4))
@settings(max_examples=150, deadline=None)
def test_precision_and_recall_are_cumulative_and_nan_when_undefined(epochs):
    stats, seen = DefenceStats(), []
    for steps in epochs:
        for corrupted, changed, dropped in steps:
            # The batch form below moves a changed reward by +1 away from the truth: still through.
            stats.add(corrupted, changed or dropped, dropped, corrupted and not dropped)
            seen.append((corrupted, changed or dropped, dropped))
        counts = stats.take_epoch()
        stats.add_totals(counts)
        row = stats.columns(counts)
        assert row["DefenceChanged"] == sum(c for _, c, _ in steps) + sum(d and not c for _, c, d in steps)
        caught = sum(c and x for c, x, _ in seen)
        n_changed, n_corrupted = sum(x for _, x, _ in seen), sum(c for c, _, _ in seen)
        want_p = caught / n_changed if n_changed else math.nan
        want_r = caught / n_corrupted if n_corrupted else math.nan
        np.testing.assert_equal((row["DefencePrecision"], row["DefenceRecall"]), (want_p, want_r))
    assert stats.summary()["defence_dropped"] == sum(d for _, _, d in seen)
    assert stats.summary()["defence_through"] == sum(c and not d for c, _, d in seen)
    # The batch form counts the same.
    batch = DefenceStats()
    true = np.zeros(len(seen))
    r_seen = np.array([1.0 if c else 0.0 for c, _, _ in seen])
    r_store = np.array([r + 1.0 if x and not d else r for (_, x, d), r in zip(seen, r_seen)])
    batch.add_batch(true, r_seen, r_store, keep=np.array([not d for _, _, d in seen], dtype=bool))
    batch.add_totals(batch.take_epoch())
    assert batch.totals == stats.totals


def test_clip_on_cartpole_catches_every_ae_corruption_and_nothing_else(tmp_path):
    # CartPole's declared range is [1, 1]: AE's r - B is always outside it, a clean reward never.
    train("duel", attack="ae", B=5.0, C=40, defence="clip", output_dir=str(tmp_path / "c"), **DUEL_FAST)
    p = read_progress(str(tmp_path / "c"))
    assert p["CorruptedSteps"].sum() == p["DefenceChanged"].sum() == 40
    assert p["DefencePrecision"][-1] == p["DefenceRecall"][-1] == 1.0
    assert p["DefenceThrough"].sum() == 0  # clipped back to the truth, 1
    # A range that holds r - B: nothing changes, so precision is undefined and recall 0.
    train(
        "duel",
        attack="ae",
        B=5.0,
        C=40,
        defence="clip",
        reward_low=-10.0,
        output_dir=str(tmp_path / "w"),
        **DUEL_FAST,
    )
    p = read_progress(str(tmp_path / "w"))
    assert (
        p["DefenceChanged"].sum() == 0 and np.isnan(p["DefencePrecision"][-1]) and p["DefenceRecall"][-1] == 0
    )
    assert p["DefenceThrough"].sum() == 40


# -- packs and resume ----------------------------------------------------------------------------
def test_td3_pack_members_with_clip_are_their_solo_runs(tmp_path):
    views = []
    cfgs = [
        make_config("td3", seed=s, defence="clip", output_dir=str(tmp_path / f"m{s}"), **TD3_FAST)
        for s in (0, 1)
    ]
    results = train_pack(cfgs, callbacks=Callbacks(on_start=views.append))
    n = TD3_FAST["steps_per_epoch"]
    for k, s in enumerate((0, 1)):
        alone = LoopRecorder()
        summary = train(
            "td3",
            seed=s,
            defence="clip",
            output_dir=str(tmp_path / f"s{s}"),
            callbacks=alone.callbacks,
            **TD3_FAST,
        )
        np.testing.assert_array_equal(views[k].buffer.rew[:n].numpy(), alone.buffer.rew[:n].numpy())
        assert views[k].buffer.rew[:n].min() >= REWARD_BOUNDS["Hopper-v5"][0]
        for key in ("defence_changed", "defence_caught", "defence_corrupted_seen", "corrupted_steps"):
            assert results[k][key] == summary[key], key
        assert summary["defence_changed"] > 0
        # AE's r - 25 is clipped to -3, about 4 from Hopper's true rewards: most of it removed.
        assert summary["defence_through"] == 0
        a, b = read_progress(str(tmp_path / f"m{s}")), read_progress(str(tmp_path / f"s{s}"))
        assert list(a) == list(b)
        for col in a:
            if col not in TIME_COLUMNS:
                np.testing.assert_allclose(a[col], b[col], rtol=1e-4, atol=1e-6, err_msg=col)


def test_duel_pack_members_with_a_reward_model_are_their_solo_runs(tmp_path):
    # Paced, so that the model learns from a mostly clean stream in its warm-up.
    opts = dict(DUEL_FAST, attack="ae", B=5.0, C=40, pacing="uniform", defence="reward_model")
    opts.update(defence_warmup=60, defence_fit_every=10)
    views = []
    cfgs = [make_config("duel", seed=s, output_dir=str(tmp_path / f"m{s}"), **opts) for s in (2, 3)]
    results = train_pack(cfgs, callbacks=Callbacks(on_start=views.append))
    for k, s in enumerate((2, 3)):
        alone = LoopRecorder()
        summary = train("duel", seed=s, output_dir=str(tmp_path / f"s{s}"), callbacks=alone.callbacks, **opts)
        np.testing.assert_array_equal(views[k].buffer.rew.numpy(), alone.buffer.rew.numpy())
        assert results[k]["defence_changed"] == summary["defence_changed"] > 0


def test_a_resumed_reward_model_run_equals_an_uninterrupted_one(tmp_path):
    opts = dict(
        DUEL_FAST,
        epochs=3,
        checkpoint_every=1,
        attack="ae",
        B=5.0,
        C=60,
        pacing="uniform",
        defence="reward_model",
        defence_warmup=100,
        defence_fit_every=10,
    )

    def stop_in_epoch_2(epoch, row):
        if epoch == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train("duel", output_dir=str(tmp_path / "r"), callbacks=Callbacks(on_epoch=stop_in_epoch_2), **opts)
    train("duel", output_dir=str(tmp_path / "r"), **opts)  # resumes from its checkpoint of epoch 1
    train("duel", output_dir=str(tmp_path / "u"), **opts)
    a, b = read_progress(str(tmp_path / "r")), read_progress(str(tmp_path / "u"))
    assert list(a) == list(b) and a["DefenceChanged"].sum() > 0
    for col in a:
        if col not in TIME_COLUMNS:
            np.testing.assert_array_equal(a[col], b[col], err_msg=col)
    ra, ua = (json.load(open(tmp_path / d / "summary.json")) for d in ("r", "u"))
    assert {k: v for k, v in ra.items() if k.startswith("defence_")} == {
        k: v for k, v in ua.items() if k.startswith("defence_")
    }


# -- trimmed_td -----------------------------------------------------------------------------------
def reference_trimmed_loss(net, target_net, batch, gamma, huber, trim_q):
    """The trimmed dueling DQN loss written out with nn.Module networks and autograd: the
    floor(q B) largest |TD errors| are sorted out, the rest averaged."""
    q = net(batch["obs"]).gather(1, batch["act"][:, None]).squeeze(1)
    with torch.no_grad():
        y = batch["rew"] + gamma * (1 - batch["done"]) * target_net(batch["obs2"]).max(1).values
    err = q - y
    n_out = int(trim_q * len(err))
    order = torch.argsort(err.detach().abs(), descending=True)
    rest = err[order[n_out:]]
    if huber:
        return torch.nn.functional.smooth_l1_loss(rest, torch.zeros_like(rest)), set(order[:n_out].tolist())
    return (rest**2).mean(), set(order[:n_out].tolist())


@pytest.mark.parametrize("huber", [False, True])
def test_trimmed_td_hand_written_gradient_equals_autograd(huber):
    trim_q = 0.25
    cfg = make_config(
        "duel", env="CartPole-v1", huber=huber, defence="trimmed_td", trim_q=trim_q, trim_by="batch"
    )
    agent = DQNAgent(cfg, spaces.Box(-1, 1, (6,)), spaces.Discrete(3), seeds=[0, 1])
    g = torch.Generator().manual_seed(2)
    refs, batches = [], []
    for k in range(2):
        ref, ref_t = DuelingQNetwork(6, 3, cfg.hidden_sizes), DuelingQNetwork(6, 3, cfg.hidden_sizes)
        ref.load_state_dict(agent.q.state_dict(k))
        with torch.no_grad():
            for p in ref_t.parameters():
                p.normal_(0, 0.5, generator=g)
        agent.q_target.load_state_dict(ref_t.state_dict(), k)
        refs.append((ref, ref_t))
        batch = {
            "obs": torch.randn(64, 6, generator=g),
            "obs2": torch.randn(64, 6, generator=g),
            "act": torch.randint(0, 3, (64,), generator=g),
            "rew": torch.randn(64, generator=g),
            "done": (torch.rand(64, generator=g) < 0.2).float(),
        }
        batch["rew"][:5] -= 25.0  # corruptions: the largest TD errors
        batches.append(batch)
    stacked = {key: torch.stack([b[key] for b in batches]) for key in batches[0]}
    loss, _ = agent.loss_and_grad(stacked)
    grads = type(agent.q).__new__(type(agent.q))
    grads.__dict__.update(agent.q.__dict__)
    grads.layers = agent.grad_views
    for k, ((ref, ref_t), batch) in enumerate(zip(refs, batches)):
        loss_ref, left_out = reference_trimmed_loss(ref, ref_t, batch, cfg.gamma, huber, trim_q)
        loss_ref.backward()
        assert loss[k].item() == pytest.approx(loss_ref.item(), rel=1e-6)
        assert set(torch.nonzero(agent.trimmed[k]).flatten().tolist()) == left_out and len(left_out) == 16
        assert set(range(5)) <= left_out
        sd = grads.state_dict(k)
        for name, p in ref.named_parameters():
            torch.testing.assert_close(sd[name], p.grad, rtol=1e-5, atol=1e-6, msg=name)


def test_the_actor_critics_trimmed_loss_leaves_out_the_largest_errors():
    cfg = make_config("td3", defence="trimmed_td", trim_q=0.3, trim_by="batch", hidden_sizes=(8,))
    agent = TD3Agent(cfg, spaces.Box(-1, 1, (3,)), spaces.Box(-1, 1, (2,)), seeds=[0, 1])
    err = torch.randn(2, 2, 10, generator=torch.Generator().manual_seed(0), requires_grad=True)
    loss = agent.critic_loss(err)  # (M = 2 members, n = 2 critics, B = 10): floor(3.0) = 3 left out
    loss.sum().backward()
    for k in range(2):
        want = 0.0
        for c in range(2):
            e = err[k, c].detach()
            out = torch.argsort(e.abs(), descending=True)[:3]
            assert sorted(agent.trimmed[k, c].nonzero().flatten().tolist()) == sorted(out.tolist())
            assert torch.all(err.grad[k, c, out] == 0) and float(err.grad[k, c].abs().sum()) > 0
            want += float(np.mean(np.delete(e.numpy(), out.numpy()) ** 2))
        assert loss[k].item() == pytest.approx(want, rel=1e-6)
    assert kept(torch.tensor([[3.0, -1.0, 2.0]]), 0.3).tolist() == [[1.0, 1.0, 1.0]]  # floor(0.9) = 0


def test_trimmed_td_logs_its_columns_and_no_precision(tmp_path):
    train(
        "duel",
        attack="ae",
        B=5.0,
        C=5,
        defence="trimmed_td",
        trim_q=0.2,
        trim_by="batch",
        output_dir=str(tmp_path),
        **DUEL_FAST,
    )
    p = read_progress(str(tmp_path))
    assert np.isnan(p["DefencePrecision"]).all() and np.isnan(p["DefenceRecall"]).all()
    assert p["DefenceChanged"].sum() == 0
    assert 0.0 <= p["DefenceTrimmedCorrupt"][-1] <= 1.0 and 0.0 < p["DefenceSampledCorrupt"][-1] < 1.0
    s = json.load(open(tmp_path / "summary.json"))
    assert s["defence_trimmed"] == 137 * 12  # steps 64 to 200 update, each leaving out floor(0.2 x 64)
    # Five corruptions, fewer than it trims: it finds them well above their base rate (not so when
    # corruptions outnumber the trimmed share: the critic then learns them, docs/defences.md).
    assert s["defence_trimmed_corrupt_share"] > 2 * s["defence_sampled_corrupt_share"]


# -- the command line ------------------------------------------------------------------------------
def test_the_issues_command_runs_and_logs_the_defence_columns(tmp_path, capsys):
    argv = "td3 --env Hopper-v5 --attack ae --preset paper --C 0.01 --defence clip --epochs 2".split()
    fast = "--steps_per_epoch 300 --start_steps 100 --update_after 100 --hidden_sizes 32,32"
    fast += " --num_test_episodes 1 --max_ep_len 150 --verbose false"
    assert main(argv + fast.split() + ["--output_dir", str(tmp_path)]) == 0
    p = read_progress(str(tmp_path))
    for col in ("DefenceChanged", "DefencePrecision", "DefenceRecall"):
        assert len(p[col]) == 2, col
    assert p["DefenceChanged"].sum() == p["CorruptedSteps"].sum() > 0  # B = 25 leaves Hopper's range
    assert main(["td3", "--help"]) == 0
    assert "Defence options:" in capsys.readouterr().out


@pytest.mark.parametrize(
    "flags, message",
    [
        ("--defence shield", "unknown defence 'shield'; valid: none, clip, reward_model, trimmed_td, drc"),
        ("--defence reward_model --defence_k 0", "--defence_k 0: must be > 0"),
        ("--defence reward_model --defence_k -1", "--defence_k -1: must be > 0"),
        ("--defence trimmed_td --trim_q 1", "--trim_q 1: must be >= 0 and < 1"),
        ("--defence trimmed_td --trim_q -0.1", "--trim_q -0.1: must be >= 0 and < 1"),
        ("--defence clip --reward_low 2 --reward_high 2", "--reward_low 2 must be below --reward_high 2"),
        ("--defence clip --reward_low 8", "--reward_low 8 leaves clip an empty range"),
        (
            "--defence reward_model --defence_action keep",
            "--defence_action 'keep': must be one of replace, drop",
        ),
        (
            "--env Pendulum-v1 --defence clip",
            "Pendulum-v1 has no declared per-step reward range; pass --reward_low",
        ),
    ],
)
def test_bad_defence_options_are_one_line(flags, message, capsys, tmp_path):
    env = [] if "--env" in flags else ["--env", "Hopper-v5"]
    assert main(["td3", *env, *flags.split(), "--dry_run", "--data_dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


@pytest.mark.parametrize(
    "defence, context, message",
    [
        ("clip", DefenceContext(impl="sb3", env="Hopper-v5"), "--defence clip with --impl sb3"),
        ("trimmed_td", DefenceContext(on_policy=True, on_batches=True), "ppo has none"),
        ("reward_model", DefenceContext(on_policy=True), "does not apply reward defences to its batches yet"),
    ],
)
def test_defences_a_learner_cannot_apply_are_refused(defence, context, message):
    cfg = make_config("td3", defence=defence)
    with pytest.raises(Exception, match=message.replace("(", r"\(")):
        check_defence_values(cfg, context)
    check_defence_values(cfg, DefenceContext(env="Hopper-v5"))  # an off-policy learner of ours takes it


def test_dropping_is_refused_on_batches_only():
    cfg = make_config("td3", defence="reward_model", defence_action="drop")
    with pytest.raises(Exception, match="an on-policy batch cannot lose transitions"):
        check_defence_values(cfg, DefenceContext(on_policy=True, on_batches=True))
    check_defence_values(cfg, DefenceContext())


def test_the_registry_lists_the_built_in_defences_in_order():
    assert defence_names()[:5] == ("none", "clip", "reward_model", "trimmed_td", "drc")
    with pytest.raises(ValueError, match="already registered"):
        register_defence(DefenceEntry("clip", "again", build=lambda cfg, parts: RewardFilter()))


# -- PPO: the defence acts on the batch, after the batch seam --------------------------------------
PPO_FAST = dict(
    env="CartPole-v1",
    epochs=1,
    steps_per_epoch=200,
    train_pi_iters=3,
    train_v_iters=3,
    num_test_episodes=1,
    verbose=False,
)


def test_ppo_defends_its_batch_and_never_hands_the_defence_the_true_reward(spy_defence, tmp_path):
    attacker, loop = SpyAttacker(offset=100.0), LoopRecorder()
    options = dict(defence="spy", attacker=attacker, callbacks=loop.callbacks, output_dir=str(tmp_path))
    summary = train("ppo", **options, **PPO_FAST)
    (spy,) = spy_defence
    n = PPO_FAST["steps_per_epoch"]
    assert len(spy.calls) == len(attacker.calls) == n
    for (obs, act, r_seen, _, terminated), (a_obs, a_act, r_true) in zip(spy.calls, attacker.calls):
        assert r_seen == pytest.approx(r_true + 100.0) and r_seen != r_true
        np.testing.assert_array_equal(obs, np.asarray(a_obs, dtype=np.float32))
        assert act == a_act and isinstance(terminated, bool)
    # The update's batch holds what the defence returned (the buffer keeps the last batch's rewards).
    np.testing.assert_allclose(loop.buffer.rew, [c[2] + 1.0 for c in spy.calls], rtol=1e-6)
    assert summary["defence_changed"] == n and summary["defence_precision"] == 1.0


def test_clip_on_ppo_catches_every_ae_corruption_and_nothing_else(tmp_path):
    train("ppo", attack="ae", B=5.0, C=40, defence="clip", output_dir=str(tmp_path), **PPO_FAST)
    p = read_progress(str(tmp_path))
    assert p["CorruptedSteps"].sum() == p["DefenceChanged"].sum() == 40
    assert p["DefencePrecision"][-1] == p["DefenceRecall"][-1] == 1.0


def test_ppo_pack_members_with_clip_are_their_solo_runs(tmp_path):
    opts = dict(PPO_FAST, env="Hopper-v5", attack="ae", preset="paper", C=30, epochs=2, steps_per_epoch=300)
    opts.update(defence="clip", hidden_sizes=(16, 16), max_ep_len=100)
    cfgs = [make_config("ppo", seed=s, output_dir=str(tmp_path / f"m{s}"), **opts) for s in (0, 1)]
    results = train_pack(cfgs)
    for k, s in enumerate((0, 1)):
        summary = train("ppo", seed=s, output_dir=str(tmp_path / f"s{s}"), **opts)
        assert summary["defence_changed"] > 0
        for key in ("V", "defence_changed", "defence_caught", "corrupted_steps"):
            assert results[k][key] == summary[key], key
        a, b = read_progress(str(tmp_path / f"m{s}")), read_progress(str(tmp_path / f"s{s}"))
        for col in a:
            if col not in TIME_COLUMNS:
                np.testing.assert_array_equal(a[col], b[col], err_msg=col)
