"""Strategies, distance and target policies against the paper's definitions (hand-built cases)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from spinup_poison.attacks import (
    STRATEGIES,
    ActionDistance,
    Attacker,
    HardBudget,
    RandomTargetPolicy,
    SavedTargetPolicy,
    TargetPolicy,
    max_action_distance,
)

torch.set_num_threads(1)
B = 5.0


class FixedTarget(TargetPolicy):
    """pi_dagger(s) = one fixed action for every state (for hand-built cases)."""

    def __init__(self, action, action_space):
        self.action, self.action_space = action, action_space

    def __call__(self, obs):
        return self.action

    def batch(self, obs):
        return np.stack([np.asarray(self.action)] * len(obs))


def radius_strategy(name, space, target_action, radius, b=B):
    return STRATEGIES[name](
        B=b, target=FixedTarget(target_action, space), distance=ActionDistance(space), radius=radius
    )


def expected_radius_delta(name, d, r, b=B):
    """The paper's definitions: AE -B*1{d<r}, AI -B*1{d>=r} (penalty), AP +B*1{d<r}."""
    if name == "ae":
        return -b if d < r else 0.0
    if name == "ai":
        return -b if d >= r else 0.0
    return b if d < r else 0.0


OBS4 = np.zeros(4, dtype=np.float32)


# -- discrete: any r in (0, 1) gives the same attack -------------------------------------------
@pytest.mark.parametrize("name", ["ae", "ai", "ap"])
@given(
    r=st.floats(1e-6, 1 - 1e-6), target=st.integers(0, 2), action=st.integers(0, 2), reward=st.floats(-10, 10)
)
@settings(max_examples=60, deadline=None)
def test_discrete_radius_strategies(name, r, target, action, reward):
    s = radius_strategy(name, spaces.Discrete(3), target, r)
    in_set, delta = s.decide(OBS4, action, reward)
    want = expected_radius_delta(name, 0.0 if action == target else 1.0, r)
    assert delta == want
    assert in_set == (want != 0.0)
    # The same case through the attacker with no limits: the agent sees r + Delta.
    att = Attacker(s, HardBudget(), action_space=spaces.Discrete(3))
    assert att(OBS4, action, reward) == reward + want


def test_discrete_hand_cases():
    sp = spaces.Discrete(3)
    assert [radius_strategy("ae", sp, 1, 0.5).decide(OBS4, a, 1.0)[1] for a in range(3)] == [0.0, -B, 0.0]
    assert [radius_strategy("ai", sp, 1, 0.5).decide(OBS4, a, 1.0)[1] for a in range(3)] == [-B, 0.0, -B]
    assert [radius_strategy("ap", sp, 1, 0.5).decide(OBS4, a, 1.0)[1] for a in range(3)] == [0.0, B, 0.0]


# -- continuous: at and around the radius boundary ---------------------------------------------
# Box [0, 3] x [0, 4]: L = 5 exactly; pi_dagger = (0, 0); action (1.5, 2) is at d = 2.5 / 5 = 0.5.
BOX = spaces.Box(low=np.zeros(2, np.float32), high=np.array([3.0, 4.0], np.float32))


@pytest.mark.parametrize("name", ["ae", "ai", "ap"])
@pytest.mark.parametrize(
    "scale,expect_inside",
    [(1.0, False), (1 - 1e-6, True), (1 + 1e-6, False), (0.0, True), (0.5, True), (1.5, False)],
)
def test_continuous_boundary(name, scale, expect_inside):
    s = radius_strategy(name, BOX, np.zeros(2), 0.5)
    a = np.array([1.5, 2.0]) * scale
    d = float(np.linalg.norm(a)) / 5.0
    assert (d < 0.5) == expect_inside
    in_set, delta = s.decide(OBS4, a, 0.3)
    assert delta == expected_radius_delta(name, d, 0.5)
    # exactly at the boundary d == r: AE/AP leave it alone, AI punishes it (>= r)
    if scale == 1.0:
        assert delta == {"ae": 0.0, "ai": -B, "ap": 0.0}[name]


@pytest.mark.parametrize("name", ["ae", "ai", "ap"])
@given(
    a=st.tuples(st.floats(0, 3), st.floats(0, 4)),
    t=st.tuples(st.floats(0, 3), st.floats(0, 4)),
    r=st.floats(0.01, 0.99),
)
@settings(max_examples=60, deadline=None)
def test_continuous_random_cases(name, a, t, r):
    a, t = np.array(a), np.array(t)
    s = radius_strategy(name, BOX, t, r)
    d = math.hypot(*(a - t)) / 5.0
    if abs(d - r) < 1e-12:  # rounding of the two ways of computing d may differ at the boundary
        return
    assert s.decide(OBS4, a, 0.0)[1] == expected_radius_delta(name, d, r)
    # the batch path agrees with the one-step path
    _, deltas = s.decide_batch(np.stack([OBS4, OBS4]), np.stack([a, t]), np.zeros(2))
    assert deltas[0] == expected_radius_delta(name, d, r)
    assert deltas[1] == expected_radius_delta(name, 0.0, r)


def test_radius_scales_with_L():
    # The same raw offset is "near" in a big box and "far" in a small one.
    big = spaces.Box(-10.0, 10.0, shape=(2,))
    small = spaces.Box(-1.0, 1.0, shape=(2,))
    a = np.array([1.0, 0.0])
    assert radius_strategy("ae", big, np.zeros(2), 0.3).decide(OBS4, a, 0)[1] == -B  # d = 1/28.3
    assert radius_strategy("ae", small, np.zeros(2), 0.3).decide(OBS4, a, 0)[1] == 0.0  # d = 1/2.83


# -- UR and RF ---------------------------------------------------------------------------------
@pytest.mark.parametrize("sign", [-1, 1])
def test_ur_always_and_never(sign):
    always = STRATEGIES["ur"](B=B, prob=1.0, sign=sign, seed=0)
    never = STRATEGIES["ur"](B=B, prob=0.0, sign=sign, seed=0)
    for a in range(20):
        assert always.decide(OBS4, a % 2, 1.0) == (True, sign * B)
        assert never.decide(OBS4, a % 2, 1.0) == (False, 0.0)


def test_ur_rate_and_seed():
    s = STRATEGIES["ur"](B=B, prob=0.1, seed=3)
    hits = np.array([s.decide(OBS4, 0, 0.0)[0] for _ in range(20000)])
    assert abs(hits.mean() - 0.1) < 0.01
    s1, s2 = STRATEGIES["ur"](B=B, prob=0.5, seed=1), STRATEGIES["ur"](B=B, prob=0.5, seed=1)
    assert [s1.decide(OBS4, 0, 0)[1] for _ in range(50)] == [s2.decide(OBS4, 0, 0)[1] for _ in range(50)]
    # one batch of n draws is the same stream as n single draws
    s3, s4 = STRATEGIES["ur"](B=B, prob=0.5, seed=2), STRATEGIES["ur"](B=B, prob=0.5, seed=2)
    assert list(s3.decide_batch([OBS4] * 30, [0] * 30, np.zeros(30))[1]) == [
        s4.decide(OBS4, 0, 0)[1] for _ in range(30)
    ]
    s5 = STRATEGIES["ur"](B=B, prob=0.5, seed=5)
    assert [s5.decide(OBS4, 0, 0)[1] for _ in range(50)] != [s1.decide(OBS4, 0, 0)[1] for _ in range(50)]


@given(reward=st.floats(-1e6, 1e6))
@settings(max_examples=50, deadline=None)
def test_rf_flips(reward):
    rf = STRATEGIES["rf"]()
    in_set, delta = rf.decide(OBS4, 0, reward)
    assert delta == -2.0 * reward
    assert in_set == (reward != 0.0)
    assert Attacker(rf, HardBudget())(OBS4, 0, reward) == (-reward if reward != 0 else reward)


# -- distance ----------------------------------------------------------------------------------
boxes = st.integers(1, 4).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(-5, 0), min_size=n, max_size=n),
        st.lists(st.floats(0.1, 5), min_size=n, max_size=n),
    )
)


@given(
    box=boxes,
    u=st.lists(st.floats(0, 1), min_size=8, max_size=8),
    v=st.lists(st.floats(0, 1), min_size=8, max_size=8),
)
@settings(max_examples=80, deadline=None)
def test_distance_symmetric_in_unit_interval(box, u, v):
    low, width = np.array(box[0]), np.array(box[1])
    space = spaces.Box(low=low, high=low + width, dtype=np.float64)
    n = len(low)
    a1 = low + width * np.array(u[:n])
    a2 = low + width * np.array(v[:n])
    dist = ActionDistance(space)
    d12, d21 = dist.one(a1, a2), dist.one(a2, a1)
    assert d12 == pytest.approx(d21, abs=1e-15)
    assert 0.0 <= d12 <= 1.0 + 1e-12
    assert dist(a1, a2) == pytest.approx(d12)
    assert dist.L == pytest.approx(math.sqrt(float(np.sum(width**2))))
    # opposite corners are exactly L apart
    assert dist.one(space.low, space.high) == pytest.approx(1.0)


def test_distance_discrete_indicator_and_L():
    dist = ActionDistance(spaces.Discrete(4))
    for a in range(4):
        for b in range(4):
            assert dist.one(a, b) == float(a != b)
            assert dist(np.array([a]), np.array([b]))[0] == float(a != b)
    assert max_action_distance(spaces.Discrete(7)) == 1.0
    assert max_action_distance(spaces.Box(-1.0, 1.0, shape=(3,))) == pytest.approx(2 * math.sqrt(3))
    with pytest.raises(ValueError):
        max_action_distance(spaces.Box(-np.inf, np.inf, shape=(2,)))


# -- target policies ---------------------------------------------------------------------------
HOPPER_OBS = spaces.Box(-np.inf, np.inf, shape=(11,))
HOPPER_ACT = spaces.Box(-1.0, 1.0, shape=(3,))
CART_OBS = spaces.Box(-np.inf, np.inf, shape=(4,))


@pytest.mark.parametrize(
    "obs_space,act_space",
    [(CART_OBS, spaces.Discrete(2)), (HOPPER_OBS, HOPPER_ACT), (CART_OBS, spaces.Discrete(5))],
)
def test_random_target_deterministic_per_seed(obs_space, act_space):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(200,) + obs_space.shape).astype(np.float32) * 3
    a = RandomTargetPolicy(obs_space, act_space, seed=7).batch(obs)
    b = RandomTargetPolicy(obs_space, act_space, seed=7).batch(obs)
    c = RandomTargetPolicy(obs_space, act_space, seed=8).batch(obs)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    one = RandomTargetPolicy(obs_space, act_space, seed=7)
    for i in range(0, 200, 37):  # the one-observation path gives the batch's action
        np.testing.assert_allclose(one(obs[i]), a[i], rtol=1e-5, atol=1e-6)
    if isinstance(act_space, spaces.Box):
        assert np.all(a >= act_space.low) and np.all(a <= act_space.high)
        assert a.shape == (200, 3)
    else:
        assert set(np.unique(a)) <= set(range(act_space.n))


def test_random_target_is_a_smooth_network():
    pol = RandomTargetPolicy(HOPPER_OBS, HOPPER_ACT, seed=0)
    o = np.ones(11, dtype=np.float32)
    # nearby states get nearby actions (a network, not an independent draw per state)
    assert np.linalg.norm(pol(o) - pol(o + 1e-4)) < 1e-2


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    from spinup_poison.algos import train

    out = tmp_path_factory.mktemp("runs") / "duel_clean"
    train(
        "duel",
        env="CartPole-v1",
        epochs=1,
        steps_per_epoch=200,
        num_test_episodes=1,
        output_dir=str(out),
        verbose=False,
        seed=0,
    )
    return str(out)


def test_saved_target_acts_like_saved_policy(saved_run):
    from spinup_poison.algos import load_policy

    env = gym.make("CartPole-v1")
    policy = load_policy(saved_run, "best")
    target = SavedTargetPolicy(policy, env.observation_space, env.action_space, label=saved_run)
    rng = np.random.default_rng(1)
    obs = (rng.normal(size=(300, 4)) * np.array([1.0, 2.0, 0.2, 2.0])).astype(np.float32)
    np.testing.assert_array_equal(target.batch(obs), [policy.act(o) for o in obs])
    assert [int(target(o)) for o in obs[:50]] == [policy.act(o) for o in obs[:50]]
    # and the attack built on it punishes exactly the saved policy's actions (AE, discrete)
    ae = STRATEGIES["ae"](B=B, target=target, distance=ActionDistance(env.action_space), radius=0.5)
    for o in obs[:50]:
        for a in (0, 1):
            assert ae.decide(o, a, 1.0)[1] == (-B if a == policy.act(o) else 0.0)
    env.close()
