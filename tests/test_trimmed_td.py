"""``--trim_by``: which TD errors ``trimmed_td`` leaves out. On hand-made minibatches whose terminal
errors are the largest (CartPole's: target r with no bootstrap against Q near 1/(1-gamma)), ``kind``
and ``robust`` keep every terminal transition and trim the planted outliers among the others, never
more than floor(q B); ``batch`` (the first rule) trims the terminals, which is what broke clean
learning."""

import glob
import json
import math
import os

import pytest
import torch
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from spinup_poison.algos import make_config
from spinup_poison.algos.dqn import DQNAgent
from spinup_poison.algos.td3 import TD3Agent
from spinup_poison.defences.trimmed_td import ROBUST_MIN_KIND, TRIM_BY, kept
from spinup_poison.run import main

B = 64
TERMINAL = (3, 17, 40, 55)  # 4 of 64, about CartPole's early share
OUTLIERS = (5, 30)  # planted among the non-terminals (corrupted rewards)


def cartpole_like(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(|TD errors| (2, B), done (2, B)): non-terminal errors about 1, two planted outliers of 20 and
    15 among them, and terminal errors of about 99, the largest of the batch."""
    g = torch.Generator().manual_seed(seed)
    err = torch.rand(2, B, generator=g) + 0.5
    done = torch.zeros(2, B)
    for i in TERMINAL:
        done[:, i] = 1.0
        err[:, i] = 99.0 + torch.rand(2, generator=g)
    err[:, OUTLIERS[0]], err[:, OUTLIERS[1]] = 20.0, 15.0
    return err, done


def left_out(mask: torch.Tensor, row: int = 0) -> set:
    return set((mask[row] == 0).nonzero().flatten().tolist())


@pytest.mark.parametrize("trim_by", ["kind", "robust"])
def test_terminal_transitions_are_kept_when_their_errors_are_the_largest(trim_by):
    err, done = cartpole_like()
    mask = kept(err, 0.1, done, trim_by)
    for row in range(2):
        out = left_out(mask, row)
        assert not out & set(TERMINAL)  # no terminal transition trimmed
        assert set(OUTLIERS) <= out  # the planted outliers are
        assert len(out) <= math.floor(0.1 * B)
    if trim_by == "robust":  # only what is beyond the threshold: nothing else of the bulk
        assert left_out(mask) == set(OUTLIERS)


def test_the_batch_rule_trims_the_terminal_transitions():
    # The first rule: the floor(q B) = 6 largest of the whole minibatch, the terminals among them.
    err, done = cartpole_like()
    out = left_out(kept(err, 0.1, done, "batch"))
    assert out == set(TERMINAL) | set(OUTLIERS)
    with pytest.raises(AssertionError):  # the property the new rules hold fails for it
        assert not out & set(TERMINAL)


def test_kind_ranks_each_kind_among_itself():
    # 20 terminals: floor(0.1 x 20) = 2 of them, the largest two terminal errors; and floor(0.1 x 44)
    # = 4 of the others.
    err = torch.arange(B, dtype=torch.float32).flip(0)[None]  # descending: index 0 is the largest
    done = torch.zeros(1, B)
    done[0, 10:30] = 1.0
    out = left_out(kept(err, 0.1, done, "kind"))
    assert out == {10, 11, 0, 1, 2, 3}


def test_robust_leaves_a_small_kind_alone_and_caps_at_floor_qb():
    err, done = cartpole_like()
    err[:, 0] = 1000.0  # an enormous terminal error, but only 5 terminals: no median to judge by
    done[:, 0] = 1.0
    assert 5 < ROBUST_MIN_KIND and 0 not in left_out(kept(err, 0.1, done, "robust"))
    many = err.clone()
    many[:, 6:16] = 50.0  # 12 outliers in all: only floor(0.1 x 64) = 6 may go, the farthest first
    out = left_out(kept(many, 0.1, done, "robust"))
    assert len(out) == 6 and out <= set(range(6, 16))
    assert left_out(kept(err, 0.01, done, "robust")) == set()  # floor(0.64) = 0: nothing


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 200),
    st.floats(0.0, 0.99),
    st.sampled_from(["batch", "kind", "robust"]),
    st.integers(0, 2**31 - 1),
    st.floats(0.0, 1.0),
)
def test_never_more_than_floor_qb_are_left_out(n, q, trim_by, seed, p_done):
    g = torch.Generator().manual_seed(seed)
    err = torch.randn(3, n, generator=g).abs() * torch.rand(3, 1, generator=g) * 100
    err[:, : n // 7] *= 50  # heavy tails
    done = (torch.rand(3, n, generator=g) < p_done).float()
    mask = kept(err, q, done, trim_by)
    assert set(mask.unique().tolist()) <= {0.0, 1.0}
    out = (mask == 0).sum(dim=-1)
    assert (out <= math.floor(q * n)).all()
    if trim_by == "batch":
        assert (out == int(q * n)).all()
    if trim_by == "kind":  # exactly floor(q n_kind) of each kind
        for kind in (done.bool(), ~done.bool()):
            want = (kind.sum(-1) * q).floor()
            assert torch.equal(((mask == 0) & kind).sum(-1).float(), want)


def test_the_learners_pass_their_terminal_flags():
    err, done = cartpole_like()
    # TD3: (M, n critics, B) errors, the flags (M, B) of the minibatch.
    cfg = make_config("td3", defence="trimmed_td", trim_q=0.1, hidden_sizes=(8,))
    assert cfg.trim_by == "robust"  # the default
    agent = TD3Agent(cfg, spaces.Box(-1, 1, (3,)), spaces.Box(-1, 1, (2,)), seeds=[0, 1])
    signed = torch.stack([err, -err], dim=1).requires_grad_()  # two critics, opposite signs
    loss = agent.critic_loss(signed, done)
    loss.sum().backward()
    for k in range(2):
        for c in range(2):
            assert set(agent.trimmed[k, c].nonzero().flatten().tolist()) == set(OUTLIERS)
            assert torch.all(signed.grad[k, c, list(OUTLIERS)] == 0)
        kept_rows = [i for i in range(B) if i not in OUTLIERS]
        want = 2 * float((err[k, kept_rows] ** 2).mean())  # the mean over the 62 kept, per critic
        assert loss[k].item() == pytest.approx(want, rel=1e-6)
    # dueling DQN: the hand-written gradient's mask from the minibatch's done.
    cfg = make_config("duel", env="CartPole-v1", defence="trimmed_td", trim_q=0.1, trim_by="kind")
    dqn = DQNAgent(cfg, spaces.Box(-1, 1, (6,)), spaces.Discrete(3), seeds=[0, 1])
    loss, grad = dqn._trimmed_loss(err, done)
    for k in range(2):
        assert not set(dqn.trimmed[k].nonzero().flatten().tolist()) & set(TERMINAL)
        n_kept = B - int(dqn.trimmed[k].sum())
        assert grad[k].tolist() == pytest.approx((err[k] * (~dqn.trimmed[k]) * (2.0 / n_kept)).tolist())


def test_a_bad_trim_by_is_one_line(capsys, tmp_path):
    argv = ["duel", "--defence", "trimmed_td", "--trim_by", "half", "--dry_run", "--data_dir", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trim_by 'half': must be one of robust, kind, batch" in err, err


def test_the_committed_trimmed_td_records_say_how_they_trimmed():
    # Records made before --trim_by (they predate the config's spinup_poison_version too) trimmed by
    # batch; without the key they would read as today's default (robust) and be reused for runs they
    # never were. Records made since say which rule they ran.
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results")
    configs = glob.glob(os.path.join(root, "paper", "*", "*", "runs", "*", "config.json"))
    records = (json.load(open(c)) for c in configs)
    trimmed = [c for c in records if c.get("defence") == "trimmed_td"]
    if not trimmed:
        pytest.skip("no committed trimmed_td records in this checkout")
    assert all(c.get("trim_by") in TRIM_BY for c in trimmed)
    old = [c for c in trimmed if "spinup_poison_version" not in c]
    # (the study's last such records, Hopper's, were replaced by runs at --trim_by robust on
    # 2026-12-25; any left must still say batch)
    assert {c["trim_by"] for c in old} <= {"batch"}
