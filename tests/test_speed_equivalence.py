"""Faster formulations give the same losses and gradients as plain autograd references."""
import numpy as np
import pytest
import torch
from gymnasium import spaces

from spinup_poison.algos import make_config
from spinup_poison.algos.dqn import DQNAgent, DuelingQNetwork


def reference_dqn_loss(net, target_net, batch, gamma, double, huber):
    """Textbook (double) dueling DQN loss with nn.Module networks and autograd."""
    q = net(batch["obs"]).gather(1, batch["act"][:, None]).squeeze(1)
    with torch.no_grad():
        qt = target_net(batch["obs2"])
        if double:
            q_next = qt.gather(1, net(batch["obs2"]).argmax(1, keepdim=True)).squeeze(1)
        else:
            q_next = qt.max(1).values
        y = batch["rew"] + gamma * (1 - batch["done"]) * q_next
    if huber:
        return torch.nn.functional.smooth_l1_loss(q, y)
    return ((q - y) ** 2).mean()


@pytest.mark.parametrize("algo", ["duel", "double"])
@pytest.mark.parametrize("huber", [False, True])
@pytest.mark.parametrize("hidden", [(128,), (64, 32)])
def test_dqn_flat_update_matches_autograd(algo, huber, hidden):
    torch.manual_seed(0)
    cfg = make_config(algo, env="CartPole-v1", huber=huber, hidden_sizes=hidden)
    agent = DQNAgent(cfg, spaces.Box(-1, 1, (6,)), spaces.Discrete(3), seed=0)
    ref, ref_t = DuelingQNetwork(6, 3, hidden), DuelingQNetwork(6, 3, hidden)
    ref.load_state_dict(agent.q.state_dict())
    with torch.no_grad():  # a target network different from the online one
        for p in ref_t.parameters():
            p.normal_(0, 0.5)
    agent.q_target.load_state_dict(ref_t.state_dict())
    g = torch.Generator().manual_seed(1)
    batch = {"obs": torch.randn(64, 6, generator=g), "obs2": torch.randn(64, 6, generator=g),
             "act": torch.randint(0, 3, (64,), generator=g), "rew": torch.randn(64, generator=g),
             "done": (torch.rand(64, generator=g) < 0.2).float()}
    loss_ref = reference_dqn_loss(ref, ref_t, batch, cfg.gamma, cfg.double, huber)
    loss_ref.backward()
    loss, _ = agent.loss_and_grad(batch)
    assert loss.item() == pytest.approx(loss_ref.item(), rel=1e-6)
    # Gradients, mapped back to the reference's parameter layout.
    grads = type(agent.q).__new__(type(agent.q))
    grads.__dict__.update(agent.q.__dict__)
    grads.layers = agent.grad_views
    sd = grads.state_dict()
    for name, p in ref.named_parameters():
        torch.testing.assert_close(sd[name], p.grad, rtol=1e-5, atol=1e-6, msg=name)
    # And one optimiser step moves both the same way (Adam's first step is about lr * sign(g), so
    # a gradient component near zero may differ by a little of lr = 3e-3).
    opt_ref = torch.optim.Adam(ref.parameters(), lr=cfg.lr)
    opt_ref.step()
    agent.opt.step()
    for name, w in agent.q.state_dict().items():
        torch.testing.assert_close(w, dict(ref.named_parameters())[name].detach(), rtol=1e-5, atol=2e-5)


def test_dqn_numpy_acting_matches_network():
    torch.manual_seed(0)
    cfg = make_config("duel", env="CartPole-v1")
    agent = DQNAgent(cfg, spaces.Box(-1, 1, (4,)), spaces.Discrete(2), seed=0)
    obs = np.random.default_rng(0).normal(size=(500, 4)).astype(np.float32)
    ref = DuelingQNetwork(4, 2, (128,))
    ref.load_state_dict(agent.q.state_dict())
    with torch.no_grad():
        expect = ref(torch.from_numpy(obs)).argmax(1).numpy()
    assert [agent.act(o) for o in obs] == list(expect)
    np.testing.assert_array_equal(agent.act_batch(obs), expect)
