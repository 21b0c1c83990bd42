"""Seed packs of DDPG, TD3 and SAC: member k of a pack computes what a pack of one with member k's
seed computes, members are independent, the member-batched networks match plain ones, SAC's
log-probability matches torch.distributions, and a member's policy state is today's saved format."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from gymnasium import spaces
from torch.distributions import Independent, Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from spinup_poison.algos import ddpg as ddpg_mod
from spinup_poison.algos import make_config
from spinup_poison.algos import sac as sac_mod
from spinup_poison.algos import td3 as td3_mod
from spinup_poison.algos.actor_critic import DeterministicActor, SquashedGaussianActor

torch.set_num_threads(1)

MODULES = {"ddpg": ddpg_mod, "td3": td3_mod, "sac": sac_mod}
# (algo, extra options): SAC twice, with a fixed and with a learned (per-member) alpha.
CASES = [("ddpg", {}), ("td3", {}), ("sac", {}), ("sac", {"alpha": "auto"})]
CASE_IDS = ["ddpg", "td3", "sac", "sac-auto"]
OBS_SPACE = spaces.Box(-np.inf, np.inf, (11,), np.float64)  # Hopper-v5's spaces
ACT_SPACE = spaces.Box(-1.0, 1.0, (3,), np.float32)
OBS_DIM, ACT_DIM, BATCH = 11, 3, 100
SEEDS = [3, 5, 7]


def make_agent(algo: str, seeds, **options):
    cfg = make_config(algo, env="Hopper-v5", hidden_sizes=(64, 64), **options)
    return MODULES[algo].make_agent(cfg, OBS_SPACE, ACT_SPACE, seeds)


def member_batch(g: torch.Generator, dtype=torch.float32) -> dict:
    """One member's batch of transitions (distinct per call)."""
    return {
        "obs": torch.randn(BATCH, OBS_DIM, generator=g, dtype=dtype),
        "obs2": torch.randn(BATCH, OBS_DIM, generator=g, dtype=dtype),
        "act": (torch.rand(BATCH, ACT_DIM, generator=g, dtype=dtype) * 2 - 1),
        "rew": torch.randn(BATCH, generator=g, dtype=dtype),
        "done": (torch.rand(BATCH, generator=g) < 0.2).to(dtype),
    }


def stack(batches: list) -> dict:
    return {k: torch.stack([b[k] for b in batches]) for k in batches[0]}


def networks(agent) -> dict:
    return {n: getattr(agent, n) for n in ("pi", "pi_targ", "q", "q_targ") if hasattr(agent, n)}


def member_params(module: torch.nn.Module, k: int, n_members: int) -> torch.Tensor:
    """Member k's parameters flattened: every tensor's leading dim is M (or M x critics), k's block."""
    out = []
    for p in module.parameters():
        rows = p.shape[0] // n_members
        out.append(p.detach()[k * rows : (k + 1) * rows].reshape(-1))
    return torch.cat(out)


def grads_as_module(module: torch.nn.Module) -> torch.nn.Module:
    """A copy of ``module`` whose parameters are its gradients (so that its own member-to-plain
    mapping lays them out like a plain network's)."""
    out = copy.deepcopy(module)
    with torch.no_grad():
        for p, src in zip(out.parameters(), module.parameters()):
            p.copy_(src.grad)
    return out


def plain_actor(algo: str, pack_actor: torch.nn.Module, k: int, dtype=torch.float64):
    """Member k of a pack actor as today's plain module (in ``dtype``)."""
    cls = SquashedGaussianActor if algo == "sac" else DeterministicActor
    actor = cls(OBS_DIM, np.ones(ACT_DIM, np.float32), (64, 64)).to(dtype)
    pack_actor.store_member(k, actor)
    return actor


# -- 1. a pack's member k == the pack of one with its seed ---------------------------------------
@pytest.mark.parametrize("algo,options", CASES, ids=CASE_IDS)
def test_pack_members_equal_their_solo_runs(algo, options):
    start = 50
    pack = make_agent(algo, SEEDS, start_steps=start, **options)
    solos = [make_agent(algo, [s], start_steps=start, **options) for s in SEEDS]
    assert pack.n_members == 3 and all(s.n_members == 1 for s in solos)
    rng = np.random.default_rng(0)

    def compare_explore(ts):
        for t in ts:
            obs = rng.normal(size=(3, OBS_DIM))
            a = pack.explore(obs, t)
            assert a.shape == (3, ACT_DIM) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
            for k, solo in enumerate(solos):
                np.testing.assert_allclose(a[k], solo.explore(obs[k : k + 1], t)[0], rtol=0, atol=1e-5)

    compare_explore(range(start))  # uniform warm-up, each member from its own numpy generator
    g = torch.Generator().manual_seed(1)
    for _ in range(100):
        batches = [member_batch(g) for _ in SEEDS]
        pack.update(stack(batches))
        for solo, b in zip(solos, batches):
            solo.update(stack([b]))
    compare_explore(range(start, start + 50))  # the trained policies with each member's own noise

    for name, net in networks(pack).items():
        for k, solo in enumerate(solos):
            theta, ref = member_params(net, k, 3), member_params(getattr(solo, name), 0, 1)
            assert torch.linalg.vector_norm(theta - ref) <= 1e-5 * torch.linalg.vector_norm(ref), (name, k)
    for name in ("pi", "q"):  # the last step's gradients: each member's own, at its own scale
        grads = grads_as_module(getattr(pack, name))
        for k, solo in enumerate(solos):
            got, ref = member_params(grads, k, 3), member_params(grads_as_module(getattr(solo, name)), 0, 1)
            assert torch.linalg.vector_norm(got - ref) <= 1e-4 * torch.linalg.vector_norm(ref), (name, k)
    # The members really are different runs (distinct seeds and batches).
    assert not torch.allclose(member_params(pack.q, 0, 3), member_params(pack.q, 1, 3))

    assert len(pack.stats) == 3
    for k, solo in enumerate(solos):
        assert set(pack.stats[k]) == {key for key, _ in pack.log_keys} == set(solo.stats[0])
        for key, vals in solo.stats[0].items():
            assert len(vals) == len(pack.stats[k][key]) > 0, key
            np.testing.assert_allclose(pack.stats[k][key], vals, rtol=1e-4, atol=1e-6, err_msg=key)
    assert len(pack.stats[0]["LossQ"]) == 100
    assert len(pack.stats[0]["LossPi"]) == (50 if algo == "td3" else 100)

    obs = rng.normal(size=(20, OBS_DIM)).astype(np.float32)
    for k, solo in enumerate(solos):
        got = pack.act_batch(obs, member=k)
        assert got.shape == (20, ACT_DIM)
        np.testing.assert_allclose(got, solo.act_batch(obs), rtol=0, atol=1e-5)
        assert pack.act(obs[0], member=k).shape == (ACT_DIM,)
        np.testing.assert_allclose(pack.act(obs[0], member=k), solo.act(obs[0]), rtol=0, atol=1e-5)


@pytest.mark.parametrize("algo,options", CASES, ids=CASE_IDS)
def test_initial_weights_and_streams_depend_only_on_the_members_seed(algo, options):
    # Member 1 of [11, 5] and member 0 of [5, 9, 2] start from the same weights and draw the same noise.
    a, b = (
        make_agent(algo, [11, 5], start_steps=0, **options),
        make_agent(algo, [5, 9, 2], start_steps=0, **options),
    )
    for name in networks(a):
        assert torch.equal(member_params(getattr(a, name), 1, 2), member_params(getattr(b, name), 0, 3)), name
    obs = np.random.default_rng(0).normal(size=(3, OBS_DIM))
    for t in range(5):
        np.testing.assert_allclose(a.explore(obs[[1, 0]], t)[1], b.explore(obs, t)[0], rtol=0, atol=1e-6)
    assert not torch.equal(member_params(a.q, 0, 2), member_params(a.q, 1, 2))


# -- 2. members are independent ------------------------------------------------------------------
@pytest.mark.parametrize("algo,options", CASES, ids=CASE_IDS)
def test_a_broken_member_leaves_the_others_alone(algo, options):
    clean, broken = make_agent(algo, SEEDS, **options), make_agent(algo, SEEDS, **options)
    g = torch.Generator().manual_seed(2)
    for i in range(3):  # a NaN reward for member 1 first, then clean batches
        batch = stack([member_batch(g) for _ in SEEDS])
        bad = {k: v.clone() for k, v in batch.items()}
        if i == 0:
            bad["rew"][1, 7] = float("nan")
        clean.update(batch)
        broken.update(bad)
    for name, net in networks(broken).items():
        for k in (0, 2):
            theta = member_params(net, k, 3)
            assert torch.isfinite(theta).all(), (name, k)
            assert torch.equal(theta, member_params(getattr(clean, name), k, 3)), (name, k)
    assert not torch.isfinite(member_params(broken.q, 1, 3)).all()  # the NaN did reach member 1
    for k in (0, 2):
        assert broken.stats[k] == clean.stats[k]
    assert np.isnan(broken.stats[1]["LossQ"][0])


# -- 3. member k's stacked critics == plain nn.Sequential critics --------------------------------
def double_pack(algo: str, **options):
    """A pack of 3 with every network in float64 and the targets moved off the online networks."""
    agent = make_agent(algo, SEEDS, **options)
    for net in networks(agent).values():
        net.double()
    g = torch.Generator().manual_seed(9)
    with torch.no_grad():
        for name in ("q_targ", "pi_targ"):
            for p in getattr(agent, name).parameters() if hasattr(agent, name) else ():
                p.add_(0.05 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    return agent


def assert_close_list(actual, expected, rtol=1e-10, atol=1e-12):
    assert len(actual) == len(expected) > 0
    for a, e in zip(actual, expected):
        torch.testing.assert_close(a, e, rtol=rtol, atol=atol)


def seq_grads(seqs) -> list:
    return [p.grad for seq in seqs for p in seq.parameters()]


def seq_params(seqs) -> list:
    return [p.detach() for seq in seqs for p in seq.parameters()]


def continued(agent, k: int) -> torch.Generator:
    """A generator in member k's current state (the agent's own is left untouched)."""
    g = torch.Generator()
    g.set_state(agent.generators[k].get_state())
    return g


def reference_sac_sample(actor: SquashedGaussianActor, obs: torch.Tensor, g: torch.Generator):
    """SAC's sample through torch.distributions: a Normal squashed by TanhTransform, whose log_prob
    is torch's own (independent of the agent's closed form), at the agent's draw u."""
    h = actor.net(obs)
    mu, log_std = actor.mu_layer(h), actor.log_std_layer(h).clamp(-20, 2)
    std = log_std.exp()
    u = mu + std * torch.randn(mu.shape, generator=g, dtype=mu.dtype)
    tanh = TanhTransform(cache_size=1)  # the cache hands log_prob u itself, not atanh(tanh(u))
    dist = TransformedDistribution(Independent(Normal(mu, std), 1), [tanh])
    a = tanh(u)
    return a, dist.log_prob(a)


@pytest.mark.parametrize("algo,options", CASES, ids=CASE_IDS)
def test_member_critics_match_plain_critics(algo, options):
    agent = double_pack(algo, **options)
    if algo == "sac":
        agent.alpha = torch.tensor([0.1, 0.3, 0.2])
    g = torch.Generator().manual_seed(4)
    batches = [member_batch(g, torch.float64) for _ in SEEDS]
    batch = stack(batches)
    cfg = agent.cfg
    refs = [
        dict(
            q=agent.q.to_sequential(k),
            q_targ=agent.q_targ.to_sequential(k),
            pi=plain_actor(algo, agent.pi, k),
            pi_targ=None if algo == "sac" else plain_actor(algo, agent.pi_targ, k),
            gen=continued(agent, k),
        )
        for k in range(3)
    ]
    # Member 1's critic target differs from member 0's: a member mix-up would show.
    assert not torch.allclose(seq_params(refs[0]["q_targ"])[0], seq_params(refs[1]["q_targ"])[0])

    loss_q, _ = agent.loss_q(batch)
    assert loss_q.shape == (3,)
    loss_q.sum().backward()
    q_grads = grads_as_module(agent.q)
    for k, (ref, b) in enumerate(zip(refs, batches)):
        with torch.no_grad():
            if algo == "sac":
                a2, logp2 = reference_sac_sample(ref["pi"], b["obs2"], ref["gen"])
                a2 = a2 * ref["pi"].act_limit.double()
            else:
                a2 = ref["pi_targ"](b["obs2"])
                if algo == "td3":
                    eps = torch.randn(a2.shape, generator=ref["gen"], dtype=a2.dtype) * cfg.target_noise
                    a2 = (a2 + eps.clamp(-cfg.noise_clip, cfg.noise_clip)).clamp(-1.0, 1.0)
            x2 = torch.cat([b["obs2"], a2], 1)
            q_next = torch.stack([s(x2).squeeze(1) for s in ref["q_targ"]]).min(dim=0).values
            if algo == "sac":
                q_next = q_next - float(agent.alpha[k]) * logp2
            y = b["rew"] + cfg.gamma * (1 - b["done"]) * q_next
        x = torch.cat([b["obs"], b["act"]], 1)
        ref_loss = sum(((s(x).squeeze(1) - y) ** 2).mean() for s in ref["q"])
        ref_loss.backward()
        torch.testing.assert_close(loss_q[k], ref_loss, rtol=1e-10, atol=1e-12)
        assert_close_list(seq_params(q_grads.to_sequential(k)), seq_grads(ref["q"]))

    agent.q.zero_grad(set_to_none=True)
    for k, ref in enumerate(refs):
        for seq in ref["q"]:
            seq.zero_grad(set_to_none=True)
        ref["gen"] = continued(agent, k)
    out = agent.loss_pi(batch)
    loss_pi, logp = out if algo == "sac" else (out, None)
    loss_pi.sum().backward()
    assert all(p.grad is None for p in agent.q.parameters())  # the actor loss builds no critic grads
    pi_grads = grads_as_module(agent.pi)
    for k, (ref, b) in enumerate(zip(refs, batches)):
        if algo == "sac":
            a, ref_logp = reference_sac_sample(ref["pi"], b["obs"], ref["gen"])
            xa = torch.cat([b["obs"], a], 1)
            q_pi = torch.stack([s(xa).squeeze(1) for s in ref["q"]]).min(dim=0).values
            ref_pi = (float(agent.alpha[k]) * ref_logp - q_pi).mean()
            torch.testing.assert_close(logp[k], ref_logp, rtol=1e-10, atol=1e-10)
        else:
            ref_pi = -ref["q"][0](torch.cat([b["obs"], ref["pi"](b["obs"])], 1)).mean()
        ref_pi.backward()
        torch.testing.assert_close(loss_pi[k], ref_pi, rtol=1e-10, atol=1e-12)
        grads = plain_actor(algo, pi_grads, k)
        assert_close_list([p.detach() for p in grads.parameters()], [p.grad for p in ref["pi"].parameters()])


# -- 4. SAC's log-probability against torch.distributions ----------------------------------------
@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-10), (torch.float32, 1e-4)])
def test_sac_log_prob_matches_torch_distributions(dtype, tol):
    agent = make_agent("sac", SEEDS)
    agent.pi.to(dtype)
    g = torch.Generator().manual_seed(5)
    obs = 3.0 * torch.randn(3, 256, OBS_DIM, generator=g, dtype=dtype)  # wide: some tanh near saturation
    gens = [continued(agent, k) for k in range(3)]
    a, logp = agent.pi(obs, agent.generators)
    assert a.shape == (3, 256, ACT_DIM) and logp.shape == (3, 256)
    for k in range(3):
        ref_a, ref_logp = reference_sac_sample(plain_actor("sac", agent.pi, k, dtype), obs[k], gens[k])
        torch.testing.assert_close(a[k], ref_a, rtol=tol, atol=tol)
        torch.testing.assert_close(logp[k], ref_logp, rtol=tol, atol=tol)
    assert not torch.allclose(logp[0], logp[1])


# -- 5. a member's policy state is today's saved format ------------------------------------------
@pytest.mark.parametrize("algo,options", CASES, ids=CASE_IDS)
def test_policy_state_is_the_plain_actors_format(algo, options):
    agent = make_agent(algo, SEEDS, **options)
    g = torch.Generator().manual_seed(6)
    for _ in range(5):  # move the members off their initial weights
        agent.update(stack([member_batch(g) for _ in SEEDS]))
    obs = np.random.default_rng(1).normal(size=(32, OBS_DIM)).astype(np.float32)
    cls = SquashedGaussianActor if algo == "sac" else DeterministicActor
    plain_act = (lambda m, x: m(x, deterministic=True)[0]) if algo == "sac" else (lambda m, x: m(x))
    for k in range(3):
        state = agent.policy_state(member=k)
        actor = cls(OBS_DIM, agent.act_limit, (64, 64))
        assert set(state) == {"pi"} and list(state["pi"]) == list(actor.state_dict())
        actor.load_state_dict(state["pi"])  # strict: same keys and shapes
        with torch.no_grad():
            expected = plain_act(actor, torch.from_numpy(obs)).numpy()
        np.testing.assert_allclose(agent.act_batch(obs, member=k), expected, rtol=0, atol=1e-5)
    assert not np.allclose(agent.act_batch(obs, member=0), agent.act_batch(obs, member=1))

    # Loading: member k's state into member 2 of another pack; its other members stay as they were.
    other = make_agent(algo, [1, 2, 4], **options)
    before = [other.act_batch(obs, member=j) for j in range(3)]
    other.load_policy_state(agent.policy_state(member=1), member=2)
    np.testing.assert_array_equal(other.act_batch(obs, member=2), agent.act_batch(obs, member=1))
    for j in (0, 1):
        np.testing.assert_array_equal(other.act_batch(obs, member=j), before[j])
    # A model file written by a plain actor (today's runs) loads too.
    actor = cls(OBS_DIM, agent.act_limit, (64, 64))
    other.load_policy_state({"pi": actor.state_dict()}, member=0)
    with torch.no_grad():
        expected = plain_act(actor, torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(other.act_batch(obs, member=0), expected, rtol=0, atol=1e-5)


# -- small checks --------------------------------------------------------------------------------
@pytest.mark.parametrize("algo,options", CASES, ids=CASE_IDS)
def test_nothing_uses_torchs_global_generator(algo, options):
    torch.manual_seed(123)
    state = torch.get_rng_state()
    agent = make_agent(algo, SEEDS, start_steps=2, **options)
    g = torch.Generator().manual_seed(7)
    obs = np.random.default_rng(2).normal(size=(3, OBS_DIM))
    for t in range(4):
        agent.explore(obs, t)
        agent.update(stack([member_batch(g) for _ in SEEDS]))
    agent.act(obs[0], member=1)
    agent.policy_state(member=2)
    assert torch.equal(torch.get_rng_state(), state)


@pytest.mark.parametrize("algo,options", CASES, ids=CASE_IDS)
def test_one_conversion_to_floats_per_update(algo, options, monkeypatch):
    agent = make_agent(algo, SEEDS, **options)
    batch = stack([member_batch(torch.Generator().manual_seed(8)) for _ in SEEDS])
    calls = []
    tolist = torch.Tensor.tolist
    monkeypatch.setattr(torch.Tensor, "tolist", lambda self: calls.append(1) or tolist(self))
    for _ in range(2):  # TD3: one step with and one without the actor
        agent.update(batch)
    assert len(calls) == 2
    assert all(len(s["LossQ"]) == 2 for s in agent.stats)


def test_sac_alpha_per_member():
    agent = make_agent("sac", SEEDS, alpha="auto")
    assert agent.log_alpha.shape == (3,) and agent.target_entropy == -3.0
    assert torch.equal(agent.alpha, torch.ones(3))
    start = torch.tensor([0.5, -0.2, 0.1])
    with torch.no_grad():
        agent.log_alpha.copy_(start)
        agent.alpha = start.exp()
    g = torch.Generator().manual_seed(3)
    agent.update(stack([member_batch(g) for _ in SEEDS]))
    for k, stats in enumerate(agent.stats):
        # Member k's own loss -log_alpha_k (mean log pi_k + target entropy), and its own Adam step
        # (the first moves by lr against the gradient's sign).
        expected_loss = -float(start[k]) * (stats["LogPi"][0] + agent.target_entropy)
        assert stats["LossAlpha"][0] == pytest.approx(expected_loss, rel=1e-5)
        sign = np.sign(-(stats["LogPi"][0] + agent.target_entropy))
        assert float(agent.log_alpha.detach()[k]) == pytest.approx(float(start[k]) - 1e-3 * sign, abs=1e-6)
        assert stats["Alpha"][0] == pytest.approx(float(agent.log_alpha.detach()[k].exp()), rel=1e-6)
    fixed = make_agent("sac", SEEDS, alpha="0.1")
    assert not hasattr(fixed, "log_alpha") and torch.allclose(fixed.alpha, torch.full((3,), 0.1))


def test_an_int_seed_is_a_pack_of_one():
    agent = make_agent("td3", 5)
    assert agent.n_members == 1 and agent.seeds == [5]
    with pytest.raises(ValueError, match="at least one seed"):
        make_agent("td3", [])
