"""The hard budget B, C, E with the paper's rule, over many random streams (hypothesis)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from spinup_poison.attacks import (
    STRATEGIES,
    ActionDistance,
    Attacker,
    HardBudget,
    RandomTargetPolicy,
    RewardPoisoning,
)
from spinup_poison.attacks.budget import E_RTOL
from spinup_poison.attacks.strategies import Strategy

OBS = np.zeros(4, dtype=np.float32)


class Scripted(Strategy):
    """Wants the given Delta at each successive step (0 = nothing)."""

    name = "scripted"

    def __init__(self, deltas):
        self.deltas = iter(deltas)

    def decide(self, obs, action, reward):
        d = next(self.deltas)
        return d != 0.0, d


step = st.tuples(
    st.floats(-10, 10, allow_nan=False),  # true reward
    st.one_of(st.just(0.0), st.floats(-12, 12, allow_nan=False), st.sampled_from([-5.0, 5.0, 0.8])),  # wanted
    st.booleans() | st.just(False),  # episode ends here
)
limits = st.tuples(
    st.one_of(st.none(), st.floats(0, 10)),  # B
    st.one_of(st.none(), st.integers(0, 40)),  # C
    st.one_of(st.none(), st.floats(0, 30)),
)  # E


@given(stream=st.lists(step, min_size=1, max_size=150), lim=limits)
@settings(max_examples=300, deadline=None)
def test_limits_hold_and_rule_is_exact(stream, lim):
    Bl, Cl, El = lim
    att = Attacker(Scripted([w for _, w, _ in stream]), HardBudget(B=Bl, C=Cl, E=El))
    corrupted, ep_sum, max_ep = 0, 0.0, 0.0
    for r, want, end in stream:
        seen = att(OBS, 0, r)
        delta = seen - r
        fits = (
            want != 0.0
            and (Bl is None or abs(want) <= Bl)
            and (Cl is None or corrupted + 1 <= Cl)
            and (El is None or ep_sum + abs(want) <= El * (1 + E_RTOL) + E_RTOL)
        )
        if fits:
            assert seen == r + want  # exactly the strategy's Delta
            assert att.last_delta == want
            corrupted += 1
            ep_sum += abs(want)
        else:
            assert seen == r  # not corrupted at all: the agent sees exactly r
            assert att.last_delta == 0.0
        # the limits themselves
        assert Bl is None or abs(delta) <= Bl + 1e-9
        assert Cl is None or corrupted <= Cl
        assert El is None or ep_sum <= El * (1 + E_RTOL) + E_RTOL
        max_ep = max(max_ep, ep_sum)
        if end:
            att.end_episode()
            ep_sum = 0.0
    tot = att.summary()
    assert tot["corrupted_steps"] == corrupted
    assert tot["max_episode_abs_delta"] == pytest.approx(max_ep)
    assert tot["steps"] == len(stream)


@given(
    actions=st.lists(st.integers(0, 1), min_size=1, max_size=200),
    ends=st.sets(st.integers(0, 199)),
    C=st.integers(0, 60),
    E=st.sampled_from([0.0, 5.0, 12.0, 50.0]),
    name=st.sampled_from(["ae", "ai", "ap"]),
)
@settings(max_examples=100, deadline=None)
def test_real_strategies_on_random_streams(actions, ends, C, E, name):
    space = spaces.Discrete(2)
    target = RandomTargetPolicy(spaces.Box(-5, 5, shape=(4,)), space, seed=3)
    strat = STRATEGIES[name](B=5.0, target=target, distance=ActionDistance(space), radius=0.5)
    att = Attacker(strat, HardBudget(B=5.0, C=C, E=E), action_space=space)
    rng = np.random.default_rng(len(actions))
    ep_sum, corrupted = 0.0, 0
    for t, a in enumerate(actions):
        o = rng.normal(size=4).astype(np.float32)
        _, want = strat.decide(o, a, 1.0)
        seen = att(o, a, 1.0)
        if want != 0.0 and corrupted + 1 <= C and ep_sum + 5.0 <= E:
            assert seen == 1.0 + want
            corrupted += 1
            ep_sum += 5.0
        else:
            assert seen == 1.0
        if t in ends:
            att.end_episode()
            ep_sum = 0.0
    assert att.summary()["corrupted_steps"] == corrupted <= C


def test_dropped_whole_never_clipped():
    att = Attacker(Scripted([-6.0, -4.0, -4.0, -4.0]), HardBudget(B=5.0, E=10.0))
    assert att(OBS, 0, 1.0) == 1.0  # |Delta| = 6 > B: dropped, not clipped to 5
    assert att(OBS, 0, 1.0) == -3.0  # 4 fits
    assert att(OBS, 0, 1.0) == -3.0  # 8 <= 10 fits
    assert att(OBS, 0, 1.0) == 1.0  # 12 > 10: dropped whole (not 2 of the 4)


def test_E_exactly_reached_with_rounding():
    # 100 corruptions of 0.8 fit in E = 80 (the Swimmer preset), whatever the float sum rounds to.
    att = Attacker(Scripted([-0.8] * 101), HardBudget(B=0.8, E=80.0))
    seen = [att(OBS, 0, 0.0) for _ in range(101)]
    assert seen[:100] == [-0.8] * 100 and seen[100] == 0.0


@given(C=st.integers(0, 10_000), n=st.integers(1, 64))
def test_C_split_sums_exactly(C, n):
    shares = [HardBudget.split(C, r, n) for r in range(n)]
    assert sum(shares) == C
    assert max(shares) - min(shares) <= 1
    assert HardBudget.split(None, 0, n) is None


def test_bad_values_rejected():
    for kw in (
        {"B": -1.0},
        {"B": float("nan")},
        {"B": float("inf")},
        {"C": -1},
        {"C": 2.5},
        {"E": -0.1},
        {"E": float("nan")},
    ):
        with pytest.raises(ValueError):
            HardBudget(**kw)


@pytest.mark.parametrize("k", [1, 3])
def test_E_resets_at_truncation(k):
    # Every step is wanted (ur, p = 1); E allows k per episode; episodes are cut by the TimeLimit.
    env = gym.make("CartPole-v1", max_episode_steps=5)
    att = Attacker(STRATEGIES["ur"](B=1.0, prob=1.0, sign=-1), HardBudget(B=1.0, E=float(k)))
    env = RewardPoisoning(env, att)
    env.action_space.seed(0)
    env.reset(seed=0)
    per_episode, n_trunc, expected = [0], 0, 0
    ep_len = 0
    for _ in range(60):
        _, _, term, trunc, info = env.step(env.action_space.sample())
        ep_len += 1
        per_episode[-1] += info["poison_delta"] != 0.0
        if term or trunc:
            n_trunc += trunc
            expected += min(ep_len, k)
            per_episode.append(0)
            ep_len = 0
            env.reset()
    expected += min(ep_len, k)
    assert n_trunc >= 5  # the stream did cross truncations
    assert max(per_episode) == k
    assert all(c == k for c in per_episode[:-1])  # each finished episode got its full E again
    assert env.stats()["corrupted_steps"] == expected
    assert env.stats()["max_episode_abs_delta"] == k


def test_E_is_per_slot():
    att = Attacker(Scripted([-5.0] * 6), HardBudget(B=5.0, E=5.0, n_slots=2))
    assert [att(OBS, 0, 0.0, slot=s) for s in (0, 1, 0, 1)] == [-5.0, -5.0, 0.0, 0.0]
    att.end_episode(slot=1)
    assert att(OBS, 0, 0.0, slot=0) == 0.0 and att(OBS, 0, 0.0, slot=1) == -5.0
