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
    # A pack of two members: each member's loss, gradient and Adam step equal its own autograd reference.
    cfg = make_config(algo, env="CartPole-v1", huber=huber, hidden_sizes=hidden)
    agent = DQNAgent(cfg, spaces.Box(-1, 1, (6,)), spaces.Discrete(3), seeds=[0, 1])
    refs, batches = [], []
    g = torch.Generator().manual_seed(1)
    for k in range(2):
        ref, ref_t = DuelingQNetwork(6, 3, hidden), DuelingQNetwork(6, 3, hidden)
        ref.load_state_dict(agent.q.state_dict(k))
        with torch.no_grad():  # a target network different from the online one
            for p in ref_t.parameters():
                p.normal_(0, 0.5, generator=g)
        agent.q_target.load_state_dict(ref_t.state_dict(), k)
        refs.append((ref, ref_t))
        batches.append(
            {
                "obs": torch.randn(64, 6, generator=g),
                "obs2": torch.randn(64, 6, generator=g),
                "act": torch.randint(0, 3, (64,), generator=g),
                "rew": torch.randn(64, generator=g),
                "done": (torch.rand(64, generator=g) < 0.2).float(),
            }
        )
    stacked = {key: torch.stack([b[key] for b in batches]) for key in batches[0]}
    loss, _ = agent.loss_and_grad(stacked)
    # Gradients, mapped back to the reference's parameter layout.
    grads = type(agent.q).__new__(type(agent.q))
    grads.__dict__.update(agent.q.__dict__)
    grads.layers = agent.grad_views
    agent.opt.step()
    for k, ((ref, ref_t), batch) in enumerate(zip(refs, batches)):
        loss_ref = reference_dqn_loss(ref, ref_t, batch, cfg.gamma, cfg.double, huber)
        loss_ref.backward()
        assert loss[k].item() == pytest.approx(loss_ref.item(), rel=1e-6)
        sd = grads.state_dict(k)
        for name, p in ref.named_parameters():
            torch.testing.assert_close(sd[name], p.grad, rtol=1e-5, atol=1e-6, msg=name)
        # And one optimiser step moves both the same way (Adam's first step is about lr * sign(g),
        # so a gradient component near zero may differ by a little of lr = 3e-3).
        torch.optim.Adam(ref.parameters(), lr=cfg.lr).step()
        for name, w in agent.q.state_dict(k).items():
            torch.testing.assert_close(w, dict(ref.named_parameters())[name].detach(), rtol=1e-5, atol=2e-5)


def test_dqn_numpy_acting_matches_network():
    cfg = make_config("duel", env="CartPole-v1")
    agent = DQNAgent(cfg, spaces.Box(-1, 1, (4,)), spaces.Discrete(2), seeds=[0, 1, 2])
    obs = np.random.default_rng(0).normal(size=(500, 4)).astype(np.float32)
    for k in range(3):
        ref = DuelingQNetwork(4, 2, (128,))
        ref.load_state_dict(agent.q.state_dict(k))
        with torch.no_grad():
            expect = ref(torch.from_numpy(obs)).argmax(1).numpy()
        assert [agent.act(o, k) for o in obs] == list(expect)
        np.testing.assert_array_equal(agent.act_batch(obs, k), expect)
    # The pack's one-call greedy actions (one state per member) agree with each member's own.
    for o in obs[:90].reshape(-1, 3, 4):
        assert list(agent.q.greedy(o)) == [agent.act(o[k], k) for k in range(3)]


@pytest.mark.parametrize("space", [spaces.Box(-1, 1, (3,)), spaces.Discrete(4)])
def test_ppo_closed_form_log_probs_match_torch_distributions(space):
    """PPO's hand-written Gaussian log-density and entropy (and its clipped loss) equal the
    torch.distributions reference, values and gradients."""
    import copy

    from spinup_poison.algos.ppo import PPOAgent

    torch.manual_seed(0)
    cfg = make_config("ppo", env="Hopper-v5" if isinstance(space, spaces.Box) else "CartPole-v1")
    agent = PPOAgent(cfg, spaces.Box(-np.inf, np.inf, (5,)), space, seed=0)
    ref_pi = copy.deepcopy(agent.network.pi)
    g = torch.Generator().manual_seed(3)
    n = 256
    obs = torch.randn(n, 5, generator=g)
    act = (
        torch.randn(n, 3, generator=g)
        if isinstance(space, spaces.Box)
        else torch.randint(0, 4, (n,), generator=g)
    )
    data = {
        "obs": obs,
        "act": act,
        "adv": torch.randn(n, generator=g),
        "logp": torch.randn(n, generator=g) - 3.0,
    }
    loss, _ = agent._loss_pi(data)
    loss.backward()
    if isinstance(space, spaces.Box):
        dist = torch.distributions.Normal(ref_pi.mu_net(obs), torch.exp(ref_pi.log_std))
        logp, ent = dist.log_prob(act).sum(-1), dist.entropy().sum(-1)
    else:
        dist = torch.distributions.Categorical(logits=ref_pi.logits_net(obs))
        logp, ent = dist.log_prob(act), dist.entropy()
    got_logp, got_ent = agent.network.pi.log_prob_entropy(obs, act)
    torch.testing.assert_close(got_logp, logp, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(got_ent, ent, rtol=1e-5, atol=1e-5)
    ratio = torch.exp(logp - data["logp"])
    ref_loss = -torch.min(ratio * data["adv"], torch.clamp(ratio, 0.8, 1.2) * data["adv"]).mean()
    ref_loss.backward()
    torch.testing.assert_close(loss, ref_loss, rtol=1e-5, atol=1e-6)
    for a, b in zip(agent.network.pi.parameters(), ref_pi.parameters()):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-4, atol=1e-6)


def test_the_stacked_update_gives_the_same_copies_in_any_chunk_size(monkeypatch):
    """VA2C-P's stacked PPO update (``PPOAgent.update_rule_many``) on 20 copies in one chunk and in
    today's chunks (``ppo.STACKED_ROWS``, 10 copies of a 1000-step batch): the copies are
    independent, so only the kernels' float order may move."""
    import torch

    from spinup_poison.algos import make_config, ppo
    from spinup_poison.algos.ppo import PPOAgent
    from spinup_poison.utils.envs import env_spaces

    cfg = make_config("ppo", env="Swimmer-v5", ppo_variant="poison_rl", seed=0)
    spaces = env_spaces("Swimmer-v5")
    agent = PPOAgent(cfg, *spaces, seed=0)
    net = agent.make_network()
    gen = torch.Generator().manual_seed(0)
    steps, copies = 1000, 20
    obs = torch.randn(steps, spaces[0].shape[0], generator=gen)
    act = torch.randn(steps, spaces[1].shape[0], generator=gen).clamp(-1, 1)
    with torch.no_grad():
        logp = net.pi.log_prob_entropy(obs, act)[0]
    adv, ret = torch.randn(copies, steps, generator=gen), torch.randn(copies, steps, generator=gen)
    data = {"obs": obs, "act": act, "adv": adv, "ret": ret, "logp": logp}
    chunked = agent.update_rule_many(net, None, data, cfg.pr_epochs)
    monkeypatch.setattr(ppo, "STACKED_ROWS", copies * steps)  # one chunk
    whole = agent.update_rule_many(net, None, data, cfg.pr_epochs)
    assert whole.shape == chunked.shape
    assert float((whole - chunked).abs().max()) < 1e-5
