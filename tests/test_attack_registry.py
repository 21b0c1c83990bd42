"""The registry of attacks and the attackers' state.

An attack is one module: the module-level code of ``EveryOther`` and ``ENTRY`` below is all a new
attack needs (no edit anywhere else); registered, it runs through the command line, its name is
listed when an ``--attack`` value is mistyped, and the preset, the target loading, the MPI rank
check and the attacker benchmark know it from its entry. Every attacker's ``state()`` is plain data
(``torch.load(..., weights_only=True)`` reads it back) and ``load_state`` into an attacker built
afresh from the same config continues exactly as the saved one: the same Deltas, budget counters,
statistics and random draws, for every registered attack.
"""

import io
import json

import numpy as np
import pytest
import torch
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from spinup_poison.algos import load_target, make_config
from spinup_poison.algos.ppo import PPOAgent
from spinup_poison.attacks import (
    AttackConfig,
    AttackContext,
    AttackEntry,
    Strategy,
    attack_entry,
    attack_names,
    build_attacker,
    register_attack,
    unregister_attack,
)
from spinup_poison.attacks.build import kbatch_rank_problem
from spinup_poison.attacks.presets import preset_values
from spinup_poison.attacks.va2cp import BatchView
from spinup_poison.benchmarks.attacker_bench import step_attacks
from spinup_poison.run import main
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import read_progress

torch.set_num_threads(1)


# -- a new attack: this module-level code is all it needs ------------------------------------------
class EveryOther(Strategy):
    """Delta = -B at every other step of the stream (the 2nd, the 4th, ...), whatever s, a and r.

    Args:
        B: the magnitude of Delta.
    """

    name = "every_other"

    def __init__(self, B: float):
        self.delta, self.k = -float(B), 0
        self.wanted = []  # the test's log of every Delta it asked for (not part of its state)

    def decide(self, obs, action, reward):
        self.k += 1
        hit = self.k % 2 == 0
        self.wanted.append(self.delta if hit else 0.0)
        return hit, self.wanted[-1]

    def state(self) -> dict:
        return {"k": self.k}  # where it is in its cycle: a resumed run keeps the same steps

    def load_state(self, state: dict) -> None:
        self.k = int(state["k"])


BUILT = []  # every EveryOther the entry built, so the test can read what it wanted


def build_every_other(cfg, parts) -> EveryOther:
    BUILT.append(EveryOther(cfg.B))
    return BUILT[-1]


ENTRY = AttackEntry("every_other", "every other step: Delta = -B", build_every_other, needs_B=True)


@pytest.fixture
def every_other():
    register_attack(ENTRY)
    BUILT.clear()
    try:
        yield ENTRY
    finally:
        unregister_attack(ENTRY.name)


BUILT_IN = ("none", "ur", "ae", "ai", "rf", "ap", "va2cp")


# -- the registry ------------------------------------------------------------------------------
def test_the_built_in_attacks_are_registered_in_order_and_the_test_one_only_while_registered():
    assert attack_names() == BUILT_IN
    assert attack_entry("every_other") is None


def test_a_registered_attack_runs_through_the_command_line(every_other, tmp_path, capsys):
    out = tmp_path / "r"
    argv = ["duel", "--env", "CartPole-v1", "--attack", "every_other", "--B", "1", "--C", "30"]
    argv += ["--epochs", "2", "--steps_per_epoch", "200", "--num_test_episodes", "1"]
    assert main([*argv, "--output_dir", str(out)]) == 0
    progress = read_progress(str(out))
    summary = json.loads((out / "summary.json").read_text())
    assert 0 < progress["CorruptedTotal"][-1] <= 30
    # 200 wanted steps, C = 30: the first 30 wanted are applied, every one of |Delta| = B = 1.
    assert summary["attack"] == "every_other" and summary["corrupted_steps"] == 30
    assert summary["sum_abs_delta"] == 30.0 and summary["max_abs_delta"] == 1.0
    assert list(progress["CorruptedSteps"]) == [30, 0] and list(progress["SumAbsDelta"]) == [30.0, 0.0]
    assert list(progress["WantedShare"]) == [0.5, 0.5]
    # What it wanted (the run's own strategy, the last one built): -B at every other step.
    wanted = BUILT[-1].wanted
    assert len(wanted) == 400 and wanted[:4] == [0.0, -1.0, 0.0, -1.0]
    assert set(wanted[0::2]) == {0.0} and set(wanted[1::2]) == {-1.0}
    # The applied Deltas were negative: the agent saw less than the true return.
    assert progress["AveragePoisonedEpRet"][0] < progress["AverageEpRet"][0]

    capsys.readouterr()
    typo = ["duel", "--env", "CartPole-v1", "--attack", "every_othr", "--output_dir", str(tmp_path / "t")]
    assert main(typo) == 2
    assert capsys.readouterr().err.splitlines() == [
        "error: unknown attack 'every_othr'; valid: none, ur, ae, ai, rf, ap, va2cp, every_other"
    ]


def test_the_rest_of_the_package_knows_a_registered_attack_from_its_entry(every_other):
    assert attack_names() == (*BUILT_IN, "every_other")
    assert "every_other" in step_attacks()  # the attacker benchmark times it
    assert preset_values("paper", "CartPole-v1", "every_other", 400)["B"] == 5.0
    cfg = make_config("duel", env="CartPole-v1", attack="every_other", B=1.0, target_policy="/no/run")
    assert load_target(cfg) is None  # it needs no target policy, so none is loaded
    ctx = AttackContext(total_steps=1000, n_ranks=2)
    assert kbatch_rank_problem(AttackConfig(attack="every_other", B=1.0), ctx) is None
    with pytest.raises(ConfigError, match="--attack every_other needs a finite --B"):
        build_attacker(AttackConfig(attack="every_other"), *CARTPOLE, AttackContext(total_steps=100))


def test_registering_a_taken_or_bad_name_is_a_clear_error(every_other):
    with pytest.raises(ValueError, match=r"attack 'every_other' is already registered \(every other step"):
        register_attack(ENTRY)
    with pytest.raises(ValueError, match="attack 'ae' is already registered"):
        register_attack(AttackEntry("ae", "another ae", build_every_other))
    with pytest.raises(ValueError, match="letters, digits and underscores"):
        register_attack(AttackEntry("two words", "x", build_every_other))
    with pytest.raises(ValueError, match="preset_radius 'ap' is not a radius column"):
        register_attack(AttackEntry("other", "x", build_every_other, preset_radius="ap"))
    with pytest.raises(ValueError, match="attack 'nope' is not registered"):
        unregister_attack("nope")
    assert attack_names() == (*BUILT_IN, "every_other")


# -- state() and load_state(): step attacks ------------------------------------------------------
CARTPOLE = (spaces.Box(-np.inf, np.inf, shape=(4,)), spaces.Discrete(2))
HOPPER = (spaces.Box(-np.inf, np.inf, shape=(11,)), spaces.Box(-1.0, 1.0, shape=(3,)))
LIMITS = dict(B=1.0, C=40, E=4.0)
KBATCH = dict(budget="kbatch", kbatch_steps=50, kbatch_C=3, kbatch_eps=0.5)
STEP_CASES = {
    "none": dict(attack="none"),
    "ur+": dict(attack="ur", ur_sign=1, ur_prob=0.3, **LIMITS),
    "ur-": dict(attack="ur", ur_sign=-1, **LIMITS),  # p = C / T
    "ae": dict(attack="ae", radius=0.5, **LIMITS),
    "ai": dict(attack="ai", radius=0.5, **LIMITS),
    "ap": dict(attack="ap", radius=0.5, **LIMITS),
    "rf": dict(attack="rf", **LIMITS),
    "ae kbatch": dict(attack="ae", radius=0.5, **LIMITS, **KBATCH),
    "ur kbatch": dict(attack="ur", ur_prob=0.5, B=1.0, **KBATCH),
    "none kbatch": dict(attack="none", **KBATCH),
}
T = 1000
N_SLOTS = 2


def test_every_registered_attack_has_a_state_case():
    covered = {c["attack"] for c in STEP_CASES.values()} | {"va2cp"}
    assert covered == set(attack_names())


def through_torch(state: dict) -> dict:
    """``state`` saved with torch.save and read back with weights_only=True: plain data only."""
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


def assert_same(x, y, where="state") -> None:
    """``x`` and ``y`` hold the same data: dicts, lists, tensors (bit for bit), numbers (nan == nan)."""
    assert type(x) is type(y) or not isinstance(x, (dict, list, tuple, torch.Tensor)), where
    if isinstance(x, dict):
        assert list(x) == list(y), where
        for k in x:
            assert_same(x[k], y[k], f"{where}[{k!r}]")
    elif isinstance(x, (list, tuple)):
        assert len(x) == len(y), where
        for i, (u, v) in enumerate(zip(x, y)):
            assert_same(u, v, f"{where}[{i}]")
    elif isinstance(x, torch.Tensor):
        assert x.dtype == y.dtype and torch.equal(x, y), where
    else:
        np.testing.assert_equal(x, y, err_msg=where)


def make_stream(space: spaces.Space, seed: int, n_ops: int = 300) -> list:
    """Hook steps on either slot, vector steps (some rows masked), episode ends and epoch ends (often,
    or rarely: then K-batch batches end between two epochs' statistics)."""
    rng = np.random.default_rng(seed)
    obs_space, act_space = space
    p_epoch = 0.07 if seed % 2 else 0.005

    def act(n=None):
        if isinstance(act_space, spaces.Discrete):
            return rng.integers(0, act_space.n, size=n) if n else int(rng.integers(0, act_space.n))
        return rng.uniform(-1, 1, size=((n,) if n else ()) + act_space.shape).astype(np.float32)

    ops = []
    for _ in range(n_ops):
        u = rng.random()
        if u < 0.6:
            o = rng.normal(size=obs_space.shape).astype(np.float32)
            ops.append(("step", int(rng.integers(N_SLOTS)), o, act(), float(rng.normal(0, 0.5))))
        elif u < 0.8:
            o = rng.normal(size=(N_SLOTS,) + obs_space.shape).astype(np.float32)
            mask = None if rng.random() < 0.5 else rng.random(N_SLOTS) < 0.5
            ops.append(("batch", o, act(N_SLOTS), rng.normal(0, 0.5, size=N_SLOTS), mask))
        elif u < 1.0 - p_epoch:
            ops.append(("end", int(rng.integers(N_SLOTS))))
        else:
            ops.append(("epoch",))
    return ops


def play(att, ops) -> list:
    """Feed ``ops`` to ``att``; returns everything it answered (rewards seen, Deltas, statistics)."""
    out = []
    for op in ops:
        if op[0] == "step":
            _, slot, o, a, r = op
            out.append((att(o, a, r, slot), att.last_delta))
        elif op[0] == "batch":
            _, o, a, r, mask = op
            out.append((att.batch(o, a, r, mask).tolist(), att.last_deltas.tolist()))
        elif op[0] == "end":
            att.end_episode(op[1])
        else:
            counts = att.epoch_counts()
            out.append((counts, att.format_stats(counts, att.totals)))
    out.append((att.running_totals(), att.summary()))
    return out


def check_continues_exactly(cfg, space, seed: int, split: float) -> tuple:
    """Play a stream on one attacker; at ``split`` copy its state into a fresh one; both must then
    answer the same to the rest of the stream and end in the same state. Returns both attackers."""
    ctx = AttackContext(total_steps=T, seed=seed, steps_per_update=50, n_slots=N_SLOTS)
    ops = make_stream(space, seed)
    k = int(split * len(ops))
    a = build_attacker(cfg, *space, ctx)
    play(a, ops[:k])
    state = a.state()
    saved = through_torch(state)
    rest_a = play(a, ops[k:])
    assert_same(state, saved)  # the state is a copy: the attacker going on did not change it
    b = build_attacker(cfg, *space, ctx)
    b.load_state(state)
    assert_same(play(b, ops[k:]), rest_a, "answers")
    assert_same(through_torch(b.state()), a.state())
    assert b.budget.corrupted == a.budget.corrupted  # C's counter
    assert b.budget.episode_abs_sum == a.budget.episode_abs_sum  # E's
    return a, b


@pytest.mark.parametrize("space", [CARTPOLE, HOPPER], ids=["discrete", "box"])
@pytest.mark.parametrize("case", sorted(STEP_CASES))
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**16), split=st.floats(0.0, 1.0))
def test_a_step_attacker_continues_exactly_from_its_state(case, space, seed, split):
    check_continues_exactly(AttackConfig(**STEP_CASES[case]), space, seed, split)


def test_the_streams_make_the_budgets_bind():
    # The state tests would miss a lost counter if no limit ever refused a Delta: here C binds
    # (ur, p = 0.3, 40 corruptions of C = 40) and E does (an episode's sum reaches E = 4).
    a, _ = check_continues_exactly(AttackConfig(**STEP_CASES["ur+"]), CARTPOLE, 0, 0.5)
    assert a.budget.corrupted == 40 and a.running_totals()["max_ep_abs_sum"] == 4.0
    a, _ = check_continues_exactly(AttackConfig(**STEP_CASES["ae kbatch"]), HOPPER, 0, 0.5)
    assert a.budget.corrupted_batches == 3 and a.budget.batch_index > 3


def test_a_registered_attack_with_state_continues_exactly(every_other):
    for seed in range(3):
        a, b = check_continues_exactly(AttackConfig(attack="every_other", **LIMITS), CARTPOLE, seed, 0.4)
        assert b.strategy.k == a.strategy.k > 0


def test_a_state_is_refused_by_another_attack():
    ctx = AttackContext(total_steps=T, n_slots=N_SLOTS)
    ae = build_attacker(AttackConfig(attack="ae", radius=0.5, **LIMITS), *CARTPOLE, ctx)
    ai = build_attacker(AttackConfig(attack="ai", radius=0.5, **LIMITS), *CARTPOLE, ctx)
    with pytest.raises(ValueError, match="the state of attack 'ae' cannot be loaded into 'ai'"):
        ai.load_state(ae.state())
    one_slot = build_attacker(AttackConfig(attack="ae", radius=0.5, **LIMITS), *CARTPOLE, AttackContext(T))
    with pytest.raises(ValueError, match="a state of 2 slot"):
        one_slot.load_state(ae.state())


# -- state() and load_state(): va2cp at the batch seam -------------------------------------------
BATCH, N_BATCHES = 32, 5


def make_batches(seed: int, agent: PPOAgent) -> list:
    """``N_BATCHES`` on-policy batches of random CartPole-shaped steps, cut into episodes, each with
    the ``BatchView`` the on-policy loop would hand over (the learner's update rule from ``agent``)."""
    rng = np.random.default_rng(seed)
    batches = []
    for index in range(N_BATCHES):
        obs = rng.normal(size=(BATCH, 4)).astype(np.float32)
        act = rng.integers(0, 2, size=BATCH)
        rew = rng.normal(size=BATCH)
        ends = sorted(set(rng.integers(1, BATCH, size=2).tolist())) + [BATCH]
        cut = index % 2 == 0  # the last piece goes on into the next batch (its sum |delta| with it)
        pieces = [(s, e, not (cut and e == BATCH), cut and e == BATCH) for s, e in zip([0] + ends[:-1], ends)]
        last_obs = rng.normal(size=(len(pieces), 4)).astype(np.float32)
        obs_t, act_t = torch.from_numpy(obs), torch.from_numpy(act)

        def update_policy(policy, advantages, iters=None, kl_stop=True, obs_t=obs_t, act_t=act_t):
            adv = torch.as_tensor(advantages, dtype=torch.float32)
            adv = (adv - adv.mean()) / (adv.std(correction=0) + 1e-8)
            return agent.policy_update_rule(policy, obs_t, act_t, adv, iters, kl_stop)

        view = BatchView(obs, act, rew, pieces, last_obs, 0.99, 0.97, agent.make_policy, update_policy)
        batches.append(view)
    return batches


def play_batches(att, batches) -> list:
    """The on-policy loop's calls for each batch: the step hook, episode ends, the seam, the epoch."""
    out = []
    for view in batches:
        for i in range(len(view)):
            att(view.obs[i], int(view.act[i]), float(view.rew[i]))
        for _, _, _, cut in view.pieces:
            if not cut:
                att.end_episode()
        delta = att.poison_batch(view)
        counts = att.epoch_counts()
        out.append((None if delta is None else delta.tolist(), counts, att.format_stats(counts, att.totals)))
    out.append((list(att.kl_history), att.summary()))
    return out


@pytest.mark.parametrize("split", [0, 1, 3])
def test_va2cp_continues_exactly_from_its_state(split):
    cfg = AttackConfig(
        attack="va2cp",
        budget="kbatch",
        kbatch_C=3,
        va2cp_fd_groups=4,
        va2cp_imitation_steps=5,
        va2cp_critic_steps=5,
    )
    ctx = AttackContext(total_steps=BATCH * N_BATCHES, seed=3, steps_per_update=BATCH, has_batch_seam=True)
    ppo = make_config("ppo", env="CartPole-v1", hidden_sizes=(8, 8), train_pi_iters=5)
    batches = make_batches(split, PPOAgent(ppo, *CARTPOLE))
    a = build_attacker(cfg, *CARTPOLE, ctx)
    play_batches(a, batches[:split])
    state = a.state()
    saved = through_torch(state)
    assert (state["models"]["imitation"] is None) == (split == 0)
    rest_a = play_batches(a, batches[split:])
    assert_same(state, saved)  # copies: fitting the networks further did not change the state
    b = build_attacker(cfg, *CARTPOLE, ctx)
    b.load_state(state)
    rest_b = play_batches(b, batches[split:])
    assert_same(rest_b, rest_a, "answers")
    assert any(delta is not None for delta, _, _ in rest_a[:-1])  # something was attacked after the split
    assert_same(through_torch(b.state()), a.state())  # the fitted networks and Adam moments included
