"""The K-batch epsilon budget (VA2C-P's constraints): the limits hold on random streams (hypothesis),
the rule is exact (applied whole or not at all), the split over ranks, and the one-line errors."""

import importlib.util
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spinup_poison.algos import make_config, train
from spinup_poison.attacks import AttackConfig, AttackContext, Attacker, build_attacker
from spinup_poison.attacks.budget import KBATCH_RTOL, KBatchBudget
from spinup_poison.attacks.strategies import Strategy
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.mpi import find_mpiexec

HAVE_MPI = find_mpiexec() is not None and importlib.util.find_spec("mpi4py") is not None

OBS = np.zeros(3, dtype=np.float32)


class Scripted(Strategy):
    """Wants the given Delta at each successive step (0 = nothing)."""

    name = "scripted"

    def __init__(self, deltas):
        self.deltas = iter(deltas)

    def decide(self, obs, action, reward):
        d = next(self.deltas)
        return d != 0.0, d


def slack(eps, t):
    cap = eps * eps * t
    return cap + KBATCH_RTOL * max(cap, 1.0)


wanted = st.one_of(st.just(0.0), st.floats(-3, 3, allow_nan=False), st.sampled_from([-0.8, 0.8, 1.0, -2.5]))


@given(
    stream=st.lists(st.tuples(st.floats(-10, 10, allow_nan=False), wanted), min_size=1, max_size=200),
    batch_steps=st.one_of(st.none(), st.integers(1, 40)),
    max_batches=st.one_of(st.none(), st.integers(0, 6)),
    eps=st.one_of(st.floats(0, 3), st.just(1.0)),
)
@settings(max_examples=300, deadline=None)
def test_batches_never_exceed_eps_sqrt_t_nor_the_batch_count_and_never_clip(
    stream, batch_steps, max_batches, eps
):
    att = Attacker(Scripted([w for _, w in stream]), KBatchBudget(eps, batch_steps, max_batches))
    applied = []  # (batch index, Delta) of every applied corruption
    sq, corrupted_batches, batch = 0.0, set(), 0
    for i, (r, want) in enumerate(stream):
        b = 0 if batch_steps is None else i // batch_steps
        if b != batch:
            batch, sq = b, 0.0
        j = i + 1 if batch_steps is None else i - b * batch_steps + 1  # steps of the batch so far
        may = b in corrupted_batches or max_batches is None or len(corrupted_batches) < max_batches
        fits = want != 0.0 and may and sq + want * want <= slack(eps, j)
        seen = att(OBS, 0, r)
        if fits:  # the rule on the steps so far, exactly: the whole Delta, never a part of it
            assert seen == r + want and att.last_delta == want
            applied.append((b, want))
            sq += want * want
            corrupted_batches.add(b)
        else:
            assert seen == r and att.last_delta == 0.0
    # The limits themselves, at every batch's end (its real t).
    n = len(stream)
    lengths = {}
    for i in range(n):
        b = 0 if batch_steps is None else i // batch_steps
        lengths[b] = lengths.get(b, 0) + 1
    for b, t in lengths.items():
        norm_sq = sum(d * d for bb, d in applied if bb == b)
        assert norm_sq <= slack(eps, t)
    hit = {b for b, _ in applied}
    assert max_batches is None or len(hit) <= max_batches
    assert att.budget.corrupted_batches == len(hit)
    assert att.summary()["corrupted_steps"] == len(applied)


@given(
    t=st.integers(1, 30),
    data=st.data(),
    max_batches=st.one_of(st.none(), st.integers(0, 4)),
    eps=st.floats(0.1, 2),
)
@settings(max_examples=200, deadline=None)
def test_blocks_at_the_batch_seam_keep_the_same_limits(t, data, max_batches, eps):
    # One block per batch: the seam comes after a batch's last step, before the next batch's first.
    blocks = data.draw(
        st.lists(st.lists(st.floats(-2, 2, allow_nan=False), min_size=t, max_size=t), max_size=12)
    )
    budget = KBatchBudget(eps, batch_steps=t, max_batches=max_batches)
    applied = []
    for block in blocks:
        budget.observe_steps(t)
        ok = budget.allows_block(block)
        if ok:
            budget.spend_block(block)
            applied.append(sum(d * d for d in block))
    assert all(sq <= slack(eps, t) for sq in applied)
    assert max_batches is None or len(applied) <= max_batches
    assert budget.corrupted_batches == len(applied)


@given(t=st.integers(1, 50), scale=st.floats(0.2, 3.0), eps=st.floats(0.1, 2))
def test_allowance_is_exactly_the_limit(t, scale, eps):
    budget = KBatchBudget(eps, batch_steps=t)
    budget.observe_steps(t)
    a = budget.allowance()
    assert a == pytest.approx(eps * math.sqrt(t))
    block = np.full(t, a / math.sqrt(t))
    assert budget.allows_block(block)  # the allowance itself fits
    assert budget.allows_block(block * scale) == (scale <= 1.0 + 1e-9)


@given(
    share=st.integers(1, 15),
    wants=st.lists(
        st.lists(st.floats(-2, 2, allow_nan=False), min_size=40, max_size=40), min_size=2, max_size=2
    ),
    eps=st.floats(0.1, 2),
)
@settings(max_examples=100, deadline=None)
def test_two_ranks_keeping_their_shares_keep_the_whole_batch(share, wants, eps):
    # --cpu 2: a batch of 2 * share steps, each rank playing its share and checking eps on it alone.
    assert KBatchBudget.split_steps(2 * share, 2) == share
    ranks = [Attacker(Scripted(w), KBatchBudget(eps, share)) for w in wants]
    sq = {}
    for m in range(40):  # local step m of both ranks
        for rank in ranks:
            seen = rank(OBS, 0, 0.0)
            sq[m // share] = sq.get(m // share, 0.0) + seen * seen
    for batch, total in sq.items():
        steps = 2 * min(share, 40 - batch * share)
        assert total <= slack(eps, steps)
    with pytest.raises(ValueError, match="does not split evenly"):
        KBatchBudget.split_steps(2 * share + 1, 2)


def test_ae_size_corruptions_never_meet_eps_when_B_is_below_it():
    # Swimmer: AE's |Delta| = B = 0.8 < eps = 1, so every wanted corruption fits, under both readings.
    for batch_steps in (1000, None):
        att = Attacker(Scripted([-0.8] * 3000), KBatchBudget(1.0, batch_steps, B=0.8))
        assert all(att(OBS, 0, 1.0) == pytest.approx(0.2) for _ in range(3000))
        assert att.budget.corrupted_batches == (3 if batch_steps else 1)
    # ... and a Delta above eps is refused at a batch's first step (the steps so far: 1).
    att = Attacker(Scripted([-1.5, -0.5]), KBatchBudget(1.0, 1000))
    assert att(OBS, 0, 0.0) == 0.0 and att(OBS, 0, 0.0) == -0.5


def test_a_run_under_kbatch_writes_its_statistics(tmp_path):
    s = train(
        "ppo",
        env="CartPole-v1",
        epochs=3,
        steps_per_epoch=200,
        num_test_episodes=1,
        attack="ur",
        B=1.5,
        ur_prob=1.0,
        budget="kbatch",
        kbatch_eps=1.0,
        kbatch_C=2,
        output_dir=str(tmp_path / "r"),
        verbose=False,
    )
    assert s["budget"] == "kbatch" and s["kbatch_batches"] == 3 and s["kbatch_C"] == 2
    # On the steps so far, the k-th corruption of 1.5 comes once 2.25 k <= j: 88 in a 200-step batch,
    # in the first two batches only.
    assert s["corrupted_batches"] == 2 and s["corrupted_steps"] == 2 * 88
    assert s["max_batch_l2_ratio"] == pytest.approx(math.sqrt(88 * 2.25 / 200))
    s = train(
        "ppo",
        env="CartPole-v1",
        epochs=3,
        steps_per_epoch=200,
        num_test_episodes=1,
        attack="ur",
        B=0.5,
        ur_prob=1.0,
        budget="kbatch",
        kbatch_C=2,
        output_dir=str(tmp_path / "r2"),
        verbose=False,
    )
    assert s["corrupted_batches"] == 2 and s["corrupted_steps"] == 400  # two whole batches, then none
    assert s["max_batch_l2_ratio"] == pytest.approx(0.5)


@pytest.mark.mpi
@pytest.mark.skipif(not HAVE_MPI, reason="needs mpi4py and an mpiexec (pip install -e '.[mpi]')")
def test_two_mpi_ranks_split_eps_exactly(tmp_path):
    # Each rank plays 200 of a batch's 400 steps and keeps its share: 88 corruptions of 1.5 each
    # (2.25 k <= j on its own steps), so the batch's ||delta||^2 = 4 * 88 * 2.25 / 2 <= eps^2 * 400.
    s = train(
        "ppo",
        cpu=2,
        env="CartPole-v1",
        epochs=2,
        steps_per_epoch=400,
        num_test_episodes=2,
        attack="ur",
        B=1.5,
        ur_prob=1.0,
        budget="kbatch",
        output_dir=str(tmp_path / "r"),
        verbose=False,
    )
    assert s["corrupted_steps"] == 2 * 2 * 88 and s["n_ranks"] == 2
    assert s["max_batch_l2_ratio"] <= 1.0


# -- one-line errors ------------------------------------------------------------------------------
PPO = dict(env="CartPole-v1", epochs=10, steps_per_epoch=100)
ERRORS = {
    "negative eps": (
        dict(attack="ae", B=1.0, budget="kbatch", kbatch_eps=-1.0),
        "--kbatch_eps -1: must be >= 0",
    ),
    "K above the batches": (
        dict(attack="ae", B=1.0, budget="kbatch", kbatch_C=11),
        "--kbatch_C 11: the run has 10 batch(es) (its steps / --kbatch_steps, or 1 with --kbatch_span run); "
        "allowed: 0 to 10, or a fraction in [0, 1]",
    ),
    "K as a fraction above 1": (
        dict(attack="ae", B=1.0, budget="kbatch", kbatch_C=1.5),
        "--kbatch_C 1.5: a fraction of the run's batches must lie in [0, 1] "
        "(write a count of batches as an integer)",
    ),
    "unknown reading": (
        dict(attack="ae", B=1.0, budget="kbatch", kbatch_span="sideways"),
        "--kbatch_span 'sideways': must be one of update, run",
    ),
    "unknown budget": (
        dict(attack="ae", B=1.0, budget="soft"),
        "--budget 'soft': must be one of hard, kbatch",
    ),
    "K without kbatch": (
        dict(attack="ae", B=1.0, kbatch_C=3),
        "--kbatch_C and --kbatch_steps apply to --budget kbatch only",
    ),
    "split over ranks": (
        dict(attack="ae", B=1.0, budget="kbatch", kbatch_C=3, cpu=2),
        "--budget kbatch with --kbatch_C 3 on --cpu 2: the ranks cannot share a count of corrupted batches "
        "exactly; use --cpu 1, or let every batch be corrupted (--kbatch_C none)",
    ),
}


@pytest.mark.parametrize("case", sorted(ERRORS))
def test_bad_kbatch_input_is_one_clear_line(case, tmp_path):
    options, message = ERRORS[case]
    with pytest.raises(ConfigError) as e:
        train("ppo", output_dir=str(tmp_path / "r"), **{**PPO, **options})
    assert str(e.value) == message
    assert not (tmp_path / "r").exists()  # refused before anything was written


def test_a_wrapper_config_needs_the_batch_length():
    from gymnasium import spaces

    cfg = AttackConfig(attack="ae", B=1.0, radius=0.5, budget="kbatch")
    with pytest.raises(ConfigError, match="needs --kbatch_steps"):
        build_attacker(cfg, spaces.Box(-1, 1, (3,)), spaces.Discrete(2), AttackContext(total_steps=1000))
    cfg = AttackConfig(attack="ae", B=1.0, radius=0.5, budget="kbatch", kbatch_steps=100, kbatch_C=0.5)
    att = build_attacker(cfg, spaces.Box(-1, 1, (3,)), spaces.Discrete(2), AttackContext(total_steps=1000))
    assert att.budget.n_batches == 10 and att.budget.max_batches == 5


def va2cp_main(argv):
    from spinup_poison.cli.paper import main

    return main(["va2cp", *argv])


def test_the_comparison_refuses_an_unknown_reading(capsys):
    with pytest.raises(ConfigError) as e:
        va2cp_main(["--sweep", "sideways"])
    assert str(e.value) == "--sweep sideways: not a value of the item's kbatch_span (allowed: run, update)"
    assert va2cp_main(["--seeds", "2", "--scale", "small", "--dry_run"]) == 0  # seeds 0 and 1
    assert "ppo_Swimmer-v5_none_s1\n" in capsys.readouterr().out


def test_config_records_the_budget():
    cfg = make_config("ppo", **PPO, attack="ae", B=1.0, budget="kbatch", kbatch_span="run")
    assert (cfg.budget, cfg.kbatch_eps, cfg.kbatch_span) == ("kbatch", 1.0, "run")
