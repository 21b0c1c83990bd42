"""duel and double: learning, the hook's placement, bootstrapping, determinism, save/load."""

import numpy as np
import pytest
import torch
from spy import LoopRecorder, SpyAttacker

from spinup_poison.algos import load_policy, make_config, train
from spinup_poison.algos.dqn import DQNAgent
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress


@pytest.mark.learning
@pytest.mark.parametrize("algo", ["duel", "double"])
def test_learns_cartpole(algo, tmp_path):
    # Authors' defaults; 6 epochs x 800 steps, seed 0 (each run takes ~6 s on one core).
    s = train(algo, env="CartPole-v1", epochs=6, seed=0, verbose=False, output_dir=str(tmp_path))
    assert s["V"] >= 195, s


def test_spy_sees_every_training_transition_once_in_order(tmp_path, fast_dqn):
    spy, rec = SpyAttacker(offset=100.0), LoopRecorder()
    s = train("duel", attacker=spy, callbacks=rec.callbacks, output_dir=str(tmp_path), **fast_dqn)
    T = fast_dqn["epochs"] * fast_dqn["steps_per_epoch"]
    # Test episodes (10 x up to 500 steps) never reach the attacker: exactly T calls.
    assert len(spy.calls) == T == s["total_steps"]
    # The agent stored exactly what the spy saw, in the same order, with the poisoned reward.
    buf = rec.buffer
    np.testing.assert_array_equal(buf.obs[:T].numpy(), np.stack([c[0] for c in spy.calls]).astype(np.float32))
    np.testing.assert_array_equal(buf.act[:T].numpy(), np.array([c[1] for c in spy.calls]))
    np.testing.assert_allclose(buf.rew[:T].numpy(), np.array([c[2] for c in spy.calls]) + 100.0)
    # Successive stored transitions chain: obs2[t] == obs[t+1] except across episode ends.
    ends = set(spy.episode_ends)
    for t in range(T - 1):
        if t + 1 not in ends:
            np.testing.assert_array_equal(buf.obs2[t].numpy(), buf.obs[t + 1].numpy())


def test_logged_true_and_poisoned_returns(tmp_path, fast_dqn):
    spy = SpyAttacker(offset=1.0)
    train("duel", attacker=spy, output_dir=str(tmp_path), **fast_dqn)
    prog = read_progress(str(tmp_path))
    # Episode returns of the episodes that ended in epoch 1, from the spy's own record.
    spe = fast_dqn["steps_per_epoch"]
    starts = [0] + spy.episode_ends[:-1]
    rets, lens = [], []
    for a, b in zip(starts, spy.episode_ends):
        if b <= spe:
            rets.append(sum(c[2] for c in spy.calls[a:b]))
            lens.append(b - a)
    assert rets, "no episode ended in the first epoch"
    assert prog["AverageEpRet"][0] == pytest.approx(np.mean(rets))
    assert prog["AveragePoisonedEpRet"][0] == pytest.approx(np.mean(rets) + np.mean(lens))


def test_termination_not_truncation_stops_bootstrap(tmp_path):
    # CartPole: poles fall (termination, done=1); max_ep_len 20 cuts episodes (truncation, done=0).
    spy, rec = SpyAttacker(offset=0.0), LoopRecorder()
    train(
        "duel",
        env="CartPole-v1",
        epochs=1,
        steps_per_epoch=400,
        max_ep_len=20,
        num_test_episodes=1,
        verbose=False,
        output_dir=str(tmp_path),
        seed=3,
        attacker=spy,
        callbacks=rec.callbacks,
    )
    buf = rec.buffer
    done = buf.done[:400].numpy()
    obs2 = buf.obs2[:400].numpy()
    # A terminal CartPole state has |x| > 2.4 or |theta| > 0.2095; nothing else may be marked done.
    fell = (np.abs(obs2[:, 0]) > 2.4) | (np.abs(obs2[:, 2]) > 0.2095)
    np.testing.assert_array_equal(done.astype(bool), fell)
    # Both kinds of episode end happened, so the test has teeth.
    assert 0 < done.sum() < len(spy.episode_ends)


def test_double_target_differs_from_max_target():
    from gymnasium import spaces

    from spinup_poison.algos.dqn import DuelingQNetwork

    agent = DQNAgent(
        make_config("double", env="CartPole-v1"), spaces.Box(-1, 1, (4,)), spaces.Discrete(2), seeds=[0]
    )
    torch.manual_seed(1)
    online, target = DuelingQNetwork(4, 2), DuelingQNetwork(4, 2)
    agent.q.load_state_dict(online.state_dict())
    agent.q_target.load_state_dict(target.state_dict())
    batch = {"obs2": torch.randn(64, 4), "rew": torch.randn(64), "done": (torch.rand(64) < 0.3).float()}
    packed = {k: v.unsqueeze(0) for k, v in batch.items()}  # a pack of one: a leading member axis
    with torch.no_grad():
        q_next_t = target(batch["obs2"])
        a_online = online(batch["obs2"]).argmax(1)
        not_done = 0.99 * (1 - batch["done"])
        expect_double = batch["rew"] + not_done * q_next_t.gather(1, a_online[:, None]).squeeze(1)
        expect_max = batch["rew"] + not_done * q_next_t.max(1).values
    torch.testing.assert_close(agent.td_target(packed)[0], expect_double)
    agent.cfg = make_config("duel", env="CartPole-v1")
    torch.testing.assert_close(agent.td_target(packed)[0], expect_max)
    assert not torch.allclose(expect_double, expect_max)


def test_same_seed_same_progress(tmp_path, fast_dqn):
    a, b = tmp_path / "a", tmp_path / "b"
    train("double", output_dir=str(a), attack="ae", B=5.0, C=100, E=50.0, **fast_dqn)
    train("double", output_dir=str(b), attack="ae", B=5.0, C=100, E=50.0, **fast_dqn)
    pa, pb = read_progress(str(a)), read_progress(str(b))
    assert pa.keys() == pb.keys()
    for k in pa:
        if k not in TIME_COLUMNS:
            np.testing.assert_array_equal(pa[k], pb[k], err_msg=k)
    c = tmp_path / "c"
    train("double", output_dir=str(c), attack="ae", B=5.0, C=100, E=50.0, **{**fast_dqn, "seed": 1})
    assert not np.array_equal(read_progress(str(c))["AverageEpRet"], pa["AverageEpRet"])


def test_save_load_round_trip(tmp_path, fast_dqn):
    train("duel", output_dir=str(tmp_path), save_freq=1, **fast_dqn)
    best = torch.load(tmp_path / "model_best.pt", weights_only=True)
    policy = load_policy(str(tmp_path), "best")
    assert policy.epoch == best["epoch"]
    obs = np.random.default_rng(0).normal(size=(256, 4)).astype(np.float32)
    from spinup_poison.algos.dqn import DuelingQNetwork

    net = DuelingQNetwork(4, 2, (128,))
    net.load_state_dict(best["policy"]["q"])
    with torch.no_grad():
        expect = net(torch.from_numpy(obs)).argmax(1).numpy()
    np.testing.assert_array_equal(policy.act_batch(obs), expect)
    assert [policy.act(o) for o in obs[:20]] == list(expect[:20])
    # Every epoch's checkpoint is there for medium target policies.
    assert load_policy(str(tmp_path), "2").epoch == 2
