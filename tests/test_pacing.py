"""Paced hard budgets (``--pacing uniform|per_update``): no cap is ever exceeded on any stream, the
rule is exact (a corruption is applied exactly when B, E, C and the pace allow it), vector envs
are paced step by step, checkpoints keep the pace, and the runs' progress files obey it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_budget import OBS, Scripted

from spinup_poison.algos import train
from spinup_poison.algos.registry import plan_run
from spinup_poison.attacks import Attacker, HardBudget, PacedBudget
from spinup_poison.attacks.budget import E_RTOL
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import read_progress


def pace_cap(pacing, C, t, T, batch):
    """The cap by step t, written out from the option's definition (not from the budget's code)."""
    if pacing == "uniform":
        return min(C, math.ceil(C * t / T))
    n = math.ceil(T / batch)
    return min(C, math.ceil(C * (math.ceil(t / batch)) / n))


want = st.one_of(st.just(0.0), st.floats(-8, 8, allow_nan=False), st.sampled_from([-3.0, 3.0]))


@given(
    wanted=st.lists(want, min_size=1, max_size=200),
    pacing=st.sampled_from(["uniform", "per_update"]),
    C=st.integers(0, 60),
    extra_T=st.integers(0, 100),
    batch=st.integers(1, 50),
    B=st.one_of(st.none(), st.floats(0, 8)),
    E=st.one_of(st.none(), st.floats(0, 40)),
    ends=st.sets(st.integers(0, 199)),
)
@settings(max_examples=300, deadline=None)
def test_the_pace_is_never_exceeded_and_the_rule_is_exact(wanted, pacing, C, extra_T, batch, B, E, ends):
    T = len(wanted) + extra_T  # the stream may stop before T (a run cut short)
    budget = PacedBudget(B=B, C=C, E=E, pacing=pacing, total_steps=T, batch_steps=batch)
    att = Attacker(Scripted(wanted), budget)
    corrupted, ep_sum = 0, 0.0
    for t, w in enumerate(wanted, start=1):
        seen = att(OBS, 0, 1.0)
        cap = pace_cap(pacing, C, t, T, batch)
        fits = (
            w != 0.0
            and (B is None or abs(w) <= B)
            and corrupted + 1 <= cap
            and (E is None or ep_sum + abs(w) <= E * (1 + E_RTOL) + E_RTOL)
        )
        if fits:
            assert seen == 1.0 + w
            corrupted += 1
            ep_sum += abs(w)
        else:
            assert seen == 1.0
        assert corrupted <= cap <= C
        if t - 1 in ends:
            att.end_episode()
            ep_sum = 0.0
    assert att.summary()["corrupted_steps"] == corrupted


@given(
    rows=st.lists(
        st.lists(st.sampled_from([0.0, 2.0, -2.0]), min_size=3, max_size=3), min_size=1, max_size=60
    ),
    C=st.integers(0, 40),
    pacing=st.sampled_from(["uniform", "per_update"]),
    batch=st.integers(1, 20),
)
@settings(max_examples=150, deadline=None)
def test_a_vector_env_is_paced_step_by_step(rows, C, pacing, batch):
    """Three sub-environments a call: their steps count 3(k-1)+1, +2, +3, each against its own cap."""
    T = 3 * len(rows)

    class Rows(Scripted):
        def decide_batch(self, obs, actions, rewards):
            d = np.asarray(next(self.deltas))
            return d != 0.0, d

    att = Attacker(Rows(rows), PacedBudget(C=C, n_slots=3, pacing=pacing, total_steps=T, batch_steps=batch))
    corrupted = 0
    for k, row in enumerate(rows):
        seen = att.batch(np.zeros((3, 4)), np.zeros(3), np.ones(3))
        for j, w in enumerate(row):
            t = 3 * k + j + 1
            if w != 0.0 and corrupted + 1 <= pace_cap(pacing, C, t, T, batch):
                assert seen[j] == 1.0 + w
                corrupted += 1
            else:
                assert seen[j] == 1.0
            assert corrupted <= pace_cap(pacing, C, t, T, batch)


def test_a_checkpoint_keeps_the_pace():
    wanted = [1.0] * 100
    whole = Attacker(Scripted(wanted), PacedBudget(C=10, pacing="uniform", total_steps=100))
    first = Attacker(Scripted(wanted[:40]), PacedBudget(C=10, pacing="uniform", total_steps=100))
    a = [whole(OBS, 0, 0.0) for _ in range(100)]
    b = [first(OBS, 0, 0.0) for _ in range(40)]
    again = Attacker(Scripted(wanted[40:]), PacedBudget(C=10, pacing="uniform", total_steps=100))
    again.load_state(first.state())
    b += [again(OBS, 0, 0.0) for _ in range(60)]
    assert a == b and sum(a) == 10
    assert [i for i, x in enumerate(a) if x] == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]  # one per tenth
    front = Attacker(Scripted(wanted), HardBudget(C=10))
    assert [i for i in range(100) if front(OBS, 0, 0.0)] == list(range(10))  # today's rule: all at once


def test_bad_pacing_is_one_line():
    with pytest.raises(ConfigError) as e:
        plan_run("td3", env="Pendulum-v1", attack="ae", radius=0.5, B=1.0, C=0.1, pacing="per_update")
    assert str(e.value) == (
        "--pacing per_update shares C between on-policy batches (ppo); this learner is off-policy: use "
        "--pacing front or uniform"
    )
    with pytest.raises(ConfigError) as e:
        plan_run("ppo", env="Swimmer-v5", attack="va2cp", budget="kbatch", pacing="uniform")
    assert str(e.value) == "--pacing uniform paces the hard budget's C; --budget kbatch has its own batches"
    with pytest.raises(ConfigError) as e:
        plan_run("duel", env="CartPole-v1", attack="ae", B=1.0, C=0.1, pacing="even")
    assert "--pacing" in str(e.value) and "front, uniform, per_update" in str(e.value)


@pytest.mark.parametrize(
    "name,opts",
    [
        ("duel", dict(pacing="uniform", epochs=5, steps_per_epoch=200)),
        ("ppo", dict(pacing="per_update", epochs=5, steps_per_epoch=200)),
    ],
)
def test_runs_obey_the_pace_epoch_by_epoch(name, opts, tmp_path):
    C = 50
    train(
        name, env="CartPole-v1", attack="ae", B=1.0, C=C, output_dir=str(tmp_path), verbose=False,
        num_test_episodes=1, seed=0, **opts,
    )  # fmt: skip
    spent = read_progress(str(tmp_path))["CorruptedTotal"]
    T, spe = opts["epochs"] * opts["steps_per_epoch"], opts["steps_per_epoch"]
    for epoch, total in enumerate(spent, start=1):
        assert total <= math.ceil(C * epoch * spe / T)  # uniform and per_update agree at epoch ends here
    assert spent[0] > 0 and spent[-1] > spent[0]  # spent over the run, not in the first batch alone
