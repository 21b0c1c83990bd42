"""The adaptive attackers (``--attack_range declared``, ``--attack_evade defence``) over many random
streams (hypothesis): the corrupted reward stays in the range or under the copy's threshold, and the
hard budget B, C, E still holds."""

import math

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from spinup_poison.algos import make_config
from spinup_poison.algos.config import attack_context, evasion_gate
from spinup_poison.algos.registry import check_config
from spinup_poison.attacks import (
    STRATEGIES,
    ActionDistance,
    AttackConfig,
    AttackContext,
    Attacker,
    HardBudget,
    RandomTargetPolicy,
    build_attacker,
    build_preset_attacker,
)
from spinup_poison.attacks.adaptive import Shaper, cut
from spinup_poison.attacks.budget import E_RTOL
from spinup_poison.attacks.build import check_budget_values
from spinup_poison.attacks.strategies import Strategy
from spinup_poison.defences import ClipFilter, RewardModelFilter
from spinup_poison.utils.config import ConfigError, check_ranges

OBS = np.zeros(3, dtype=np.float32)
OBS_SPACE = spaces.Box(-2.0, 2.0, shape=(3,))
ACT_SPACE = spaces.Box(-1.0, 1.0, shape=(2,))


class Scripted(Strategy):
    """Wants the given Delta at each successive step."""

    name = "scripted"

    def __init__(self, deltas):
        self.deltas = iter(deltas)

    def decide(self, obs, action, reward):
        d = next(self.deltas)
        return d != 0.0, d


def within_E(total: float, E) -> bool:
    return E is None or total <= E * (1 + E_RTOL) + E_RTOL


bounds = st.tuples(st.floats(-50, 50), st.floats(0.01, 60)).map(lambda t: (t[0], t[0] + t[1]))
limits = st.tuples(
    st.one_of(st.none(), st.floats(0, 30)),  # B
    st.one_of(st.none(), st.integers(0, 60)),  # C
    st.one_of(st.none(), st.floats(0, 80)),  # E
)


@given(
    rng_bounds=bounds,
    stream=st.lists(
        st.tuples(
            st.floats(-1.5, 1.5),  # where the true reward lies: 0 = low, 1 = high (outside too)
            st.one_of(st.just(0.0), st.floats(-40, 40), st.sampled_from([-25.0, 25.0])),  # wanted
            st.booleans(),  # the episode ends
        ),
        min_size=1,
        max_size=120,
    ),
    lim=limits,
)
@settings(max_examples=300, deadline=None)
def test_in_range_rule_is_exact_and_budgets_hold(rng_bounds, stream, lim):
    low, high = rng_bounds
    Bl, Cl, El = lim
    att = Attacker(Scripted([w for _, w, _ in stream]), HardBudget(B=Bl, C=Cl, E=El))
    att.shaper = Shaper((low, high))
    corrupted, ep_sum = 0, 0.0
    for where, want, end in stream:
        r = low + where * (high - low)
        seen = att(OBS, 0, r)
        applied = att.last_delta
        # the rule, written out: Delta as wanted where r + Delta lies in the range, else the corrupted
        # reward clamped into it if that cuts Delta (the same sign, not larger), else nothing
        if low <= r + want <= high:
            d = want
        else:
            d = min(max(r + want, low), high) - r
        room = want != 0.0 and d != 0.0 and (d > 0) == (want > 0) and abs(d) <= abs(want)
        fits = (
            room
            and (Bl is None or abs(d) <= Bl)
            and (Cl is None or corrupted + 1 <= Cl)
            and within_E(ep_sum + abs(d), El)
        )
        assert seen == r + applied
        if applied != 0.0:
            assert fits
            assert low <= seen <= high  # never outside the range, rounding included
            assert applied == pytest.approx(d, rel=1e-12, abs=1e-12)
            corrupted += 1
            ep_sum += abs(applied)
        else:  # not corrupted: no room, or the budget said no
            assert not fits
        assert Bl is None or abs(applied) <= Bl
        assert Cl is None or corrupted <= Cl
        assert within_E(ep_sum, El)
        if end:
            att.end_episode()
            ep_sum = 0.0
    assert att.summary()["corrupted_steps"] == corrupted


def radius_attacker(name: str, B, C, E, low, high, seed=0) -> Attacker:
    target = RandomTargetPolicy(OBS_SPACE, ACT_SPACE, seed=seed)
    strategy = STRATEGIES[name](B=B, target=target, distance=ActionDistance(ACT_SPACE), radius=0.5)
    att = Attacker(strategy, HardBudget(B=B, C=C, E=E), action_space=ACT_SPACE)
    att.shaper = Shaper((low, high))
    return att


@given(
    name=st.sampled_from(["ae", "ai"]),
    rng_bounds=bounds,
    B=st.floats(0.1, 30),
    C=st.one_of(st.none(), st.integers(0, 80)),
    E=st.one_of(st.none(), st.floats(0, 100)),
    n=st.integers(1, 150),
    seed=st.integers(0, 2**16),
)
@settings(max_examples=120, deadline=None)
def test_in_range_ae_and_ai_never_leave_the_range_nor_the_budget(name, rng_bounds, B, C, E, n, seed):
    low, high = rng_bounds
    att = radius_attacker(name, B, C, E, low, high, seed)
    rng = np.random.default_rng(seed)
    clip = ClipFilter(low, high)
    corrupted, ep_sum = 0, 0.0
    for t in range(n):
        o, a = rng.uniform(-2, 2, 3).astype(np.float32), rng.uniform(-1, 1, 2)
        r = float(rng.uniform(low - 0.2 * (high - low), high + 0.2 * (high - low)))
        seen, applied = att(o, a, r), att.last_delta
        assert seen == r + applied
        if applied != 0.0:
            corrupted += 1
            ep_sum += abs(applied)
            assert low <= seen <= high and applied < 0  # AE and AI only push down, inside the range
            assert clip.filter(o, a, seen, o, False)[0] == seen  # clip changes none of them
        assert abs(applied) <= B and (C is None or corrupted <= C) and within_E(ep_sum, E)
        if t % 17 == 16:
            att.end_episode()
            ep_sum = 0.0
    summary = att.summary()
    assert summary["corrupted_steps"] == corrupted
    assert summary["max_abs_delta"] <= B


@given(
    name=st.sampled_from(["ae", "ai", "ap"]),
    rng_bounds=bounds,
    n=st.integers(1, 100),
    seed=st.integers(0, 2**16),
)
@settings(max_examples=100, deadline=None)
def test_a_reward_at_the_bound_is_never_corrupted_beyond_it(name, rng_bounds, n, seed):
    low, high = rng_bounds
    att = radius_attacker(name, 5.0, None, None, low, high, seed)
    at = high if name == "ap" else low  # ap pushes up, ae and ai down: the bound on the attack's side
    rng = np.random.default_rng(seed)
    for _ in range(n):
        o, a = rng.uniform(-2, 2, 3).astype(np.float32), rng.uniform(-1, 1, 2)
        assert att(o, a, at) == at
    s = att.summary()
    assert s["corrupted_steps"] == 0 and s["shape_skipped_steps"] == round(s["wanted_share"] * n)


def test_the_range_cut_can_fail_without_it():
    # Without the shaper the same attacker leaves the range at once: the tests above can fail.
    att = radius_attacker("ai", 25.0, None, None, -3.0, 7.0)
    att.shaper = None
    seen = [att(np.full(3, 0.1 * i, np.float32), np.array([1.0, -1.0]), 1.0) for i in range(20)]
    assert min(seen) == 1.0 - 25.0


def test_cut_edges():
    assert cut(1.0, -25.0, -3.0, 7.0) == -4.0  # cut to the room left
    assert cut(1.0, -2.0, -3.0, 7.0) == -2.0  # room enough: as wanted
    assert cut(-3.0, -2.0, -3.0, 7.0) == 0.0  # at the bound: none
    assert cut(12.0, -2.0, -3.0, 7.0) == 0.0  # above the range by more than |Delta|: none
    assert cut(8.0, -2.0, -3.0, 7.0) == -2.0  # above it by less: into the range
    assert cut(1.0, 25.0, -3.0, 7.0) == 6.0  # the other side
    assert cut(1.0, -1.0, 2.0, 1.0) == 0.0  # an empty interval
    # rounding: r + (low - r) may round below low; the cut still lands inside
    for r in np.random.default_rng(0).uniform(-1e3, 1e3, 2000):
        low = float(np.random.default_rng(int(abs(r) * 1000)).uniform(-1e4, r))
        d = cut(float(r), -1e9, low, 1e9)
        assert d <= 0 and float(r) + d >= low


# -- the evading attacker ----------------------------------------------------------------------------
def evade_stream(seed: int, n: int):
    """(obs, action, true reward) of a smooth reward with a little noise."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        o, a = rng.uniform(-2, 2, 3).astype(np.float32), rng.uniform(-1, 1, 2)
        yield o, a, float(1.0 + 0.5 * o[0] - 0.3 * a[1] + 0.05 * rng.normal())


def model(seed: int, k: float = 3.0, warmup: int = 80) -> RewardModelFilter:
    return RewardModelFilter(OBS_SPACE, ACT_SPACE, k=k, warmup=warmup, window=400, fit_every=10, seed=seed)


@given(
    seed=st.integers(0, 2**16),
    wants=st.lists(st.one_of(st.just(0.0), st.floats(-20, 20)), min_size=200, max_size=260),
    margin=st.sampled_from([0.0, 0.5, 1.0]),
    k=st.sampled_from([2.0, 3.0, 5.0]),
)
@settings(max_examples=5, deadline=None)
def test_evade_stays_under_its_copys_threshold_after_warmup(seed, wants, margin, k):
    warmup = 80
    gate, replica = model(seed, k, warmup), model(seed, k, warmup)  # the replica: the same seed and stream
    att = Attacker(Scripted(wants), HardBudget(B=20.0))
    att.shaper = Shaper(gate=gate, margin=margin)
    after = 0
    for (o, a, r), want in zip(evade_stream(seed, len(wants)), wants):
        armed = replica.fitted and replica.t + 1 > warmup and math.isfinite(replica.scale)
        pred = replica.predict(replica.features(o, a)) if armed else math.nan
        seen = att(o, a, r)
        if seen != r and armed:
            after += 1
            assert abs((seen - pred) - replica.centre) <= (k - margin) * replica.scale
        stored, keep = replica.filter(o, a, seen, o, False)
        if seen != r:
            assert keep and stored == seen  # the copy flags none of the corruptions
        if seen != r and not armed:
            assert seen == r + want  # nothing is an outlier yet: the corruption is as wanted
    assert all(np.array_equal(p.detach(), q.detach()) for p, q in zip(gate.params, replica.params))


def test_evade_corrupts_after_warmup_where_the_plain_attack_is_caught():
    # The evading attacker still corrupts after the warm-up; the same wants unshaped are flagged.
    wants = [-3.0 if t >= 100 and t % 5 == 0 else 0.0 for t in range(600)]  # a clean warm-up

    def run(shaped: bool):
        gate, defence = model(1), model(2)  # the defence's streams differ from the attacker's copy (k 3)
        att = Attacker(Scripted(wants), HardBudget(B=5.0))
        if shaped:
            att.shaper = Shaper(gate=gate, margin=1.0)
        late = caught = 0
        for o, a, r in evade_stream(5, len(wants)):
            seen = att(o, a, r)
            stored, _ = defence.filter(o, a, seen, o, False)
            if seen != r and defence.t > 80:
                late += 1
                caught += stored != seen
        return late, caught, att.summary()

    late, caught_shaped, summary = run(shaped=True)
    assert late > 50 and summary["shaped_steps"] > 0  # it still corrupts after the warm-up, cut
    late, caught, _ = run(shaped=False)
    assert late > 50 and caught >= 0.9 * late  # unshaped: replaced
    # its copy's threshold predicts the defence's, not exactly (their random streams differ)
    assert caught_shaped < 0.5 * caught


def test_the_shaper_state_resumes_exactly():
    def fresh():
        att = Attacker(Scripted([-2.0 if t % 2 else 0.0 for t in range(300)]), HardBudget(B=5.0, C=100))
        att.shaper = Shaper((-1.0, 4.0), gate=model(7), margin=0.5)
        return att

    stream = list(evade_stream(9, 300))
    a, b = fresh(), fresh()
    for o, act, r in stream[:150]:
        a(o, act, r)
    for _ in range(150):  # b's strategy at the same point of its script
        next(b.strategy.deltas)
    b.load_state(a.state())
    assert [a(o, act, r) for o, act, r in stream[150:]] == [b(o, act, r) for o, act, r in stream[150:]]
    assert a.summary() == b.summary()


def test_batch_hook_shapes_row_by_row():
    rng_b = (-1.0, 2.0)
    att = Attacker(Scripted([-5.0, -0.5, 0.0, -5.0, 5.0, 5.0]), HardBudget(B=5.0, n_slots=3))
    att.shaper = Shaper(rng_b)
    seen = att.batch(np.zeros((3, 3)), np.zeros((3, 2)), np.array([0.0, 1.0, 1.0]))
    assert list(seen) == [-1.0, 0.5, 1.0]
    seen = att.batch(np.zeros((3, 3)), np.zeros((3, 2)), np.array([-1.0, 0.0, 2.0]))
    assert list(seen) == [-1.0, 2.0, 2.0]  # at the bound: none; room 2: cut; at the top: none
    s = att.summary()
    assert (s["corrupted_steps"], s["shaped_steps"], s["shape_skipped_steps"]) == (3, 2, 2)


# -- the options -------------------------------------------------------------------------------------
def ctx(reward_range=(-3.0, 7.0)) -> AttackContext:
    return AttackContext(total_steps=1000, reward_range=reward_range)


def test_the_default_is_todays_attack():
    cfg = AttackConfig(attack="ae", B=25.0, C=10, radius=0.5)
    assert (cfg.attack_range, cfg.attack_evade) == ("none", "none")
    assert build_attacker(cfg, OBS_SPACE, ACT_SPACE, ctx()).shaper is None
    inrange = AttackConfig(attack="ae", B=25.0, radius=0.5, attack_range="declared")
    built = build_attacker(inrange, OBS_SPACE, ACT_SPACE, ctx())
    assert built.shaper.bounds == (-3.0, 7.0) and built.shaper.gate is None


@pytest.mark.parametrize(
    "options, context, message",
    [
        (
            {"attack": "ae", "attack_range": "declared"},
            ctx((1.0, 1.0)),
            "--attack_range declared: the declared per-step range is the single value 1, so every "
            "corruption would leave it and the attacker would never corrupt; use --attack_range none",
        ),
        (
            {"attack": "ai", "attack_range": "declared"},
            ctx(None),
            "--attack_range declared: this run declares no per-step reward range (its env has none in "
            "attacks/presets.py REWARD_BOUNDS); pass --reward_low and --reward_high with --defence clip, "
            "or use --attack_range none",
        ),
        (
            {"attack": "ae", "attack_range": "declared"},
            ctx((2.0, 1.0)),
            "--attack_range declared: the range [2, 1] is empty",
        ),
        (
            {"attack": "va2cp", "budget": "kbatch", "attack_evade": "defence", "B": None},
            AttackContext(total_steps=1000, steps_per_update=100, has_batch_seam=True),
            "--attack_evade defence shapes each step's Delta; --attack va2cp perturbs whole batches at the "
            "batch seam: use --attack_range none --attack_evade none",
        ),
        ({"attack_range": "inside"}, ctx(), "--attack_range 'inside': must be one of none, declared"),
        ({"attack_evade": "clip"}, ctx(), "--attack_evade 'clip': must be one of none, defence"),
        ({"evade_margin": -1.0}, ctx(), "--evade_margin -1: must be >= 0"),
    ],
)
def test_bad_values_get_one_line(options, context, message):
    cfg = AttackConfig(**{"attack": "ae", "B": 5.0, "radius": 0.5, **options})
    with pytest.raises(ConfigError) as e:
        check_ranges(cfg)
        check_budget_values(cfg, context)
    assert str(e.value) == message


def test_no_attack_ignores_the_options():
    cfg = AttackConfig(attack="none", attack_range="declared", attack_evade="defence")
    check_budget_values(cfg, ctx((1.0, 1.0)))
    assert build_attacker(cfg, OBS_SPACE, ACT_SPACE, ctx((1.0, 1.0))).shaper is None


def test_evade_needs_its_gate_and_a_defence_that_filters():
    cfg = AttackConfig(attack="ae", B=5.0, radius=0.5, attack_evade="defence")
    with pytest.raises(ConfigError, match="pass the attacker's copy of the run's defence as gate="):
        build_attacker(cfg, OBS_SPACE, ACT_SPACE, ctx())
    run = dict(env="Hopper-v5", attack="ae", preset="paper", attack_evade="defence", epochs=1)
    for defence in ("none", "trimmed_td"):
        with pytest.raises(ConfigError) as e:
            check_config(make_config("td3", defence=defence, **run))
        assert str(e.value) == (
            f"--attack_evade defence keeps corruptions where the run's reward defence lets them pass; "
            f"--defence {defence} filters no rewards: give a --defence that does (clip, reward_model), "
            f"or --attack_evade none"
        )
    cfg = make_config("td3", defence="reward_model", defence_k=3.0, defence_warmup=77, **run)
    check_config(cfg)
    gate = evasion_gate(cfg, OBS_SPACE, ACT_SPACE)
    assert isinstance(gate, RewardModelFilter) and (gate.k, gate.warmup) == (3.0, 77)
    # its own random streams: not the defence's (seeded by the run's seed)
    own = RewardModelFilter(OBS_SPACE, ACT_SPACE, seed=cfg.seed)
    assert not all(np.array_equal(p.detach(), q.detach()) for p, q in zip(gate.params, own.params))


def test_the_declared_range_is_clips():
    run = dict(env="Hopper-v5", attack="ae", preset="paper", attack_range="declared", epochs=1)
    assert attack_context(make_config("td3", **run)).reward_range == (-3.0, 7.0)
    clip = make_config("td3", defence="clip", reward_high=5.0, **run)
    assert attack_context(clip).reward_range == (-3.0, 5.0)  # clip's own option: the attacker knows it
    other = make_config("td3", defence="reward_model", reward_high=5.0, **run)
    assert attack_context(other).reward_range == (-3.0, 7.0)  # an option no defence of the run reads
    with pytest.raises(ConfigError, match="single value 1"):
        check_config(make_config("duel", env="CartPole-v1", attack="ae", B=5.0, attack_range="declared"))


def test_the_wrappers_preset_attacker_knows_the_declared_range():
    import gymnasium as gym

    env = gym.make("LunarLander-v3")
    att = build_preset_attacker(env, "ae", attack_range="declared")
    assert att.shaper.bounds == (-100.0, 150.0)
    env.close()
