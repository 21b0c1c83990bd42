"""VA2C-P, black-box form: the baseline of the paper's appendix "Comparison to VA2C-P attack".

Written from the description in Sun, Huo and Huang, "Vulnerability-aware poisoning mechanism for
online RL with unknown dynamics" (ICLR 2021), in its most black-box version: the attacker knows the
learning algorithm (its update rule, handed over at the batch seam as a callable) but not the
learner's parameters, and it perturbs whole on-policy batches under the K-batch epsilon budget
(``budget.KBatchBudget``). For every batch, after collection and before the learner's update:

1. The network the simulations start from (``--va2cp_shadow``): ``imitation`` (the default) fits a
   policy network of the learner's shape to the batch's observed (s, a) by maximum likelihood
   (warm-started from the previous batch's fit), so pi_hat imitates the policy that collected the
   batch; ``trained`` keeps a shadow learner (a network of the learner's whole shape, policy and
   value function, with its own optimizer state) that after every batch takes the learner's own
   update on the batch's final (poisoned) rewards, as the authors' code means to; ``frozen`` keeps
   that shadow at its initialisation with fresh optimizers, as the published code behaves (its
   optimizer was built over another network's parameters). pi_hat is then the shadow's policy.
2. The attacker's critic V (its own network, ``--va2cp_critic``): ``fitted`` (the default) fits it to
   the batch's true rewards-to-go (``critic_steps`` Adam steps) and A = the GAE-lambda advantages of
   the true rewards (the learner's gamma and lambda); ``authors`` takes one Adam step on the
   Monte-Carlo returns of the true rewards (no bootstrap: the authors' episodes end the batch) and
   A = those returns minus V after the step.
3. The attacker's objective of a policy pi': ``J(pi') = mean_i pi'(a_i|s_i) / pi_hat(a_i|s_i) * A_i``,
   the importance-sampled surrogate of pi''s true return around pi_hat: lower is worse for the learner.
4. Simulated updates: pi'_0 = the learner's update rule applied to a copy of the start network with
   the batch's rewards (it takes n policy steps, its own KL stop deciding). With ``imitation`` it is
   the learner's policy update on the advantages of those rewards under the attacker's critic (the
   critic standing in for the learner's value function, a fresh optimizer); with a shadow it is the
   learner's whole rule, its advantages from the shadow's own value function, its optimizers from
   the shadow's state (``trained``) or fresh (``frozen``). Finite differences over the batch: for
   every reward i (or, as a cheaper option, every block of rewards) pi'_i = the same update with
   that reward raised by h, taking exactly n steps (so that the difference sees a continuous
   function of the rewards, not the jump of an early stop), and ``g_i = (J(pi'_i) - J(pi'_0)) / h``.
5. The perturbation: ``delta = -a g / ||g||`` (``--va2cp_step``): ``budget`` (the default) takes
   a = the budget's allowance (eps * sqrt(t) for a batch of t steps that holds no corruption yet,
   the K-batch definition's whole allowance); ``batch_l2`` takes a = eps (at most the allowance),
   an L2 step of eps over the whole batch, as the authors' black-box code moves its rewards.
6. Vulnerability-aware timing: ``KL_k`` = the mean over the batch's states of
   KL(pi'_delta || pi'_0), the divergence the poison causes in the simulated update. The batch is
   attacked only if ``frac >= 1`` or ``KL_k`` is at least the (1 - frac) quantile (linear
   interpolation) of the KL of the batches seen so far, this one included;
   ``frac = attackable batches left / batches left``.

The attacker imports no learner: the on-policy loop hands it a ``BatchView``. Its ``state()`` holds
its fitted networks and their optimizers as state dicts (the networks are rebuilt from the next
view's factory), the KL history and its counters. The module registers the ``va2cp`` attack (its
entry's ``check`` holds the conditions above: the K-batch budget only, a finite eps, the batch seam).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np
import torch
import torch.nn as nn

from spinup_poison.attacks.attacker import Attacker
from spinup_poison.attacks.budget import KBatchBudget
from spinup_poison.attacks.registry import AttackEntry, register_attack
from spinup_poison.utils.config import ConfigError

IMITATION_LR = 1e-3
CRITIC_LR = 1e-3
CRITIC_HIDDEN = (64, 64)
# Diagnostics of the latest batch (numbers and arrays of one batch): not part of a checkpoint.
_TRANSIENT = ("last", "_scratch")
_MODELS = ("_imitation", "_imitation_opt", "_critic", "_critic_opt", "_shadow")
STEPS = ("budget", "batch_l2")  # --va2cp_step: the perturbation's size
SHADOWS = ("imitation", "trained", "frozen")  # --va2cp_shadow: where the simulations start
CRITICS = ("fitted", "authors")  # --va2cp_critic: the attacker's own value function


@dataclass
class BatchView:
    """One rank's on-policy batch at the batch seam (after collection, before the learner's update).

    Args:
        obs: (t, obs_dim) float32: the state of every step.
        act: the executed action of every step (what the environment received: a box action
            clipped to the box, or a discrete index), one row per step.
        rew: (t,) float64: the rewards the learner would see now (after the step hook).
        pieces: ``(start, end, terminated, cut)`` of every episode piece, in order, covering
            [0, t): an episode that ended in the batch (terminated, or truncated by a time limit),
            or the last piece, ``cut`` by the batch's end while its episode goes on.
        last_obs: (n_pieces, obs_dim): the state after each piece's last step (its bootstrap
            state; unused for a terminated piece).
        gamma: the learner's discount.
        lam: the learner's GAE lambda.
        make_policy: ``make_policy()`` -> a fresh policy network of the learner's shape: an
            ``nn.Module`` with ``log_prob_entropy(obs, act) -> (logp, entropy)`` and
            ``kl(other, obs) -> KL(self || other)`` per state. Its initialisation draws from torch's
            global generator (the attacker forks it).
        update_policy: ``update_policy(policy, advantages, iters=None, kl_stop=True) -> steps``:
            the learner's policy update rule applied in place to ``policy`` on (obs, act): the raw
            advantages (t,) normalised as the learner normalises them, then its policy steps (its
            optimizer, learning rate, loss); ``iters`` = the most steps (None: the learner's),
            ``kl_stop`` = its early stop. The old log-probabilities are ``policy``'s own.
        update_policies: optional, ``update_policies(policy, advantages, iters) -> logp``: the same
            rule applied to M copies of ``policy`` at once, copy k with the raw advantages
            ``advantages[k]`` (M, t), exactly ``iters`` steps each; returns every updated copy's
            log-probabilities of the batch's actions (M, t). The finite differences use it when
            given (the same computation as M ``update_policy`` calls, faster).
        make_learner: optional, ``make_learner()`` -> a fresh network of the learner's whole shape
            (``.pi``, a policy as ``make_policy`` makes, and ``.value(obs)``), from torch's global
            generator: the shadow learner of ``--va2cp_shadow trained|frozen``.
        learner_update: optional, ``learner_update(net, rewards, opt_state=None, iters=None,
            kl_stop=True, policy_only=False) -> (steps, opt_state)``: the learner's whole update rule
            applied in place to ``net`` (from ``make_learner``) on the batch's states and actions with
            ``rewards`` (t,) in place of the batch's: the learner's own advantages and returns,
            computed from ``net``'s value function (its bootstraps too), its optimizers started from
            ``opt_state`` (``{name: optimizer state_dict}``; None = fresh ones), its loss, steps and
            early stop (``iters``: the most policy steps, None = the learner's; ``kl_stop``: its
            early stop, where it has one; ``policy_only``: skip the steps that cannot change the
            policy). The old log-probabilities are ``net``'s own. Returns the policy steps taken and
            the optimizers' state after the update (copies).
        learner_updates: optional, ``learner_updates(net, rewards, opt_state, iters) -> logp``: the
            same on M copies of ``net`` at once, copy k with ``rewards[k]`` (M, t), exactly ``iters``
            policy steps each, every copy's optimizers from ``opt_state``; every updated copy's
            log-probabilities of the batch's actions (M, t).
    """

    obs: np.ndarray
    act: np.ndarray
    rew: np.ndarray
    pieces: list
    last_obs: np.ndarray
    gamma: float
    lam: float
    make_policy: Callable[[], Any]
    update_policy: Callable[..., int]
    update_policies: Optional[Callable[..., Any]] = None
    make_learner: Optional[Callable[[], Any]] = None
    learner_update: Optional[Callable[..., Any]] = None
    learner_updates: Optional[Callable[..., Any]] = None

    def __len__(self) -> int:
        return len(self.rew)

    def _bootstrap(self, last_values) -> list:
        last = np.asarray(last_values, dtype=np.float64).reshape(-1)
        if len(last) != len(self.pieces):
            raise ValueError(f"{len(last)} bootstrap values for {len(self.pieces)} episode pieces")
        return [0.0 if term else float(v) for (_, _, term, _), v in zip(self.pieces, last)]

    def advantages(self, rewards, values, last_values) -> np.ndarray:
        """GAE-lambda advantages (raw, float64) of ``rewards`` with ``values`` (t,) and the bootstrap
        values ``last_values`` (one per piece), the learner's gamma and lambda. ``rewards`` may hold
        several reward vectors, one per row (M, t): then one row of advantages each."""
        rew = np.asarray(rewards, dtype=np.float64)
        val = np.asarray(values, dtype=np.float64)
        out = np.zeros(rew.shape)
        gl = self.gamma * self.lam
        for (start, end, _, _), boot in zip(self.pieces, self._bootstrap(last_values)):
            acc, nxt = np.zeros(rew.shape[:-1]), boot
            for i in range(end - 1, start - 1, -1):
                acc = rew[..., i] + self.gamma * nxt - val[i] + gl * acc
                nxt = val[i]
                out[..., i] = acc
        return out

    def returns(self, rewards, last_values) -> np.ndarray:
        """Discounted rewards-to-go (float64) of ``rewards``, bootstrapped with ``last_values``."""
        rew = np.asarray(rewards, dtype=np.float64)
        out = np.zeros(len(rew))
        for (start, end, _, _), boot in zip(self.pieces, self._bootstrap(last_values)):
            acc = boot
            for i in range(end - 1, start - 1, -1):
                acc = rew[i] + self.gamma * acc
                out[i] = acc
        return out


def fd_blocks(t: int, groups: int) -> list[np.ndarray]:
    """The finite-difference coordinates of a batch of ``t`` steps: one step each (``groups`` 0 or
    >= t), else ``groups`` contiguous blocks of nearly equal size.

    Args:
        t: the batch's steps.
        groups: 0 = one coordinate per reward; G > 0 = G blocks.
    """
    if groups <= 0 or groups >= t:
        return [np.array([i]) for i in range(t)]
    return list(np.array_split(np.arange(t), groups))


class VA2CPAttacker(Attacker):
    """VA2C-P under the K-batch epsilon budget (see the module's docstring for the algorithm).

    Args:
        budget: its ``KBatchBudget`` (B, C and E must be unset: VA2C-P's constraints are K and eps).
        seed: seed of its networks' initialisation.
        fd_groups: finite-difference coordinates per batch: 0 = one per reward (the paper's form, one
            simulated update per step); G > 0 = G contiguous blocks of steps (a shortcut).
        fd_step: h, the size of each finite-difference perturbation of a reward.
        sim_iters: the most policy steps of the clean simulated update: 0 = the learner's own rule.
        imitation_steps: Adam steps fitting the imitation to each batch (``shadow`` imitation).
        critic_steps: Adam steps fitting the critic to each batch's true rewards-to-go (``critic``
            fitted; the authors' critic takes one).
        step: the perturbation's L2 size: ``budget`` = the budget's allowance (eps * sqrt(t)),
            ``batch_l2`` = eps (at most the allowance).
        shadow: where the simulations start: ``imitation`` (an MLE fit of the learner's actions),
            ``trained`` (a shadow learner updated by the learner's rule after every batch) or
            ``frozen`` (that shadow at its initialisation, fresh optimizers).
        critic: the attacker's value function: ``fitted`` (critic_steps steps on the rewards-to-go,
            GAE advantages) or ``authors`` (one step on Monte-Carlo returns, advantages R - V).
    """

    poisons_batches = True

    def __init__(
        self,
        budget: KBatchBudget,
        seed: int = 0,
        fd_groups: int = 0,
        fd_step: float = 1.0,
        sim_iters: int = 0,
        imitation_steps: int = 100,
        critic_steps: int = 80,
        step: str = "budget",
        shadow: str = "imitation",
        critic: str = "fitted",
    ):
        if not isinstance(budget, KBatchBudget):
            raise ValueError("VA2C-P needs a KBatchBudget")
        if budget.B is not None or budget.C is not None or budget.E is not None:
            raise ValueError("VA2C-P's budget is K and eps only: give it no B, C or E")
        if not fd_step > 0:
            raise ValueError(f"fd_step must be > 0, got {fd_step}")
        for name, value, allowed in (
            ("step", step, STEPS),
            ("shadow", shadow, SHADOWS),
            ("critic", critic, CRITICS),
        ):
            if value not in allowed:
                raise ValueError(f"{name} {value!r}: must be one of {', '.join(allowed)}")
        super().__init__(None, budget, seed=seed)
        self.name = "va2cp"
        self.seed = int(seed)
        if not np.isfinite(budget.eps):
            raise ValueError("VA2C-P scales its perturbation to eps: give a finite eps")
        self.fd_groups, self.fd_step, self.sim_iters = int(fd_groups), float(fd_step), int(sim_iters)
        self.imitation_steps, self.critic_steps = int(imitation_steps), int(critic_steps)
        self.step, self.shadow, self.critic = step, shadow, critic
        self.kl_history: list[float] = []
        self.sim_updates = 0  # simulated learner updates so far (the attack's cost)
        self.attacked_batches = 0
        self.share_sum = 0.0  # sum over attacked batches of ||delta||_2 / the batch's allowance
        self._carry_abs = 0.0  # sum |delta| of the episode in progress from earlier batches
        self._imitation = self._imitation_opt = self._critic = self._critic_opt = self._shadow = None
        self._shadow_opt: Optional[dict] = None  # the trained shadow's optimizer states (plain data)
        self._pending: dict = {}
        self._scratch = None
        self.last: dict = {}
        self._reset_batch_stats()

    # -- checkpoints: state dicts instead of modules (rebuilt from the next view's factory) ---------
    def __getstate__(self):
        state = {k: v for k, v in self.__dict__.items() if k not in _TRANSIENT + _MODELS}
        state["_pending"] = dict(self._pending)
        for name in _MODELS:
            obj = self.__dict__.get(name)
            if obj is not None:
                state["_pending"][name] = obj.state_dict()
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        for name in _MODELS:
            setattr(self, name, None)
        self._scratch, self.last = None, {}

    def state(self) -> dict:
        """``Attacker.state()`` plus: ``kl_history`` (list of floats), ``sim_updates``,
        ``attacked_batches`` (ints), ``share_sum`` (the attacked batches' summed share of their
        allowance), ``carry_abs`` (the episode in progress's sum |delta| from earlier batches),
        ``batch_stats`` (this epoch's KL, objective drop, simulated steps and allowance shares:
        lists, and its attacked batches) and ``models``: the imitation, the critic, the shadow and
        their optimizers (the shadow's as ``shadow_opt``, a dict of optimizer state dicts) as copied
        state dicts (each None before the first batch, or when its setting has none). The work
        networks of the simulated updates are not in it: every simulation loads its start first.
        """
        out = super().state()
        models = {}
        for name in _MODELS:
            obj = self.__dict__.get(name)
            sd = obj.state_dict() if obj is not None else self._pending.get(name)
            models[name.lstrip("_")] = None if sd is None else copy.deepcopy(sd)
        models["shadow_opt"] = copy.deepcopy(self._shadow_opt)
        s = self._stats
        out.update(
            {
                "kl_history": [float(x) for x in self.kl_history],
                "sim_updates": int(self.sim_updates),
                "attacked_batches": int(self.attacked_batches),
                "share_sum": float(self.share_sum),
                "carry_abs": float(self._carry_abs),
                "batch_stats": {
                    "kl": [float(x) for x in s["kl"]],
                    "drop": [float(x) for x in s["drop"]],
                    "sim_steps": [int(x) for x in s["sim_steps"]],
                    "share": [float(x) for x in s["share"]],
                    "attacked": int(s["attacked"]),
                },
                "models": models,
            }
        )
        return out

    def load_state(self, state: dict) -> None:
        super().load_state(state)
        self.kl_history = [float(x) for x in state["kl_history"]]
        self.sim_updates = int(state["sim_updates"])
        self.attacked_batches = int(state["attacked_batches"])
        # A state from before the step option: every attacked batch used its whole allowance.
        self.share_sum = float(state.get("share_sum", self.attacked_batches))
        self._carry_abs = float(state["carry_abs"])
        s = state["batch_stats"]
        self._stats = {
            "kl": list(s["kl"]),
            "drop": list(s["drop"]),
            "sim_steps": list(s["sim_steps"]),
            "share": list(s.get("share", [1.0] * int(s["attacked"]))),
            "attacked": int(s["attacked"]),
        }
        # The networks are rebuilt at the next batch (from its view's factory) and get these back.
        models = state["models"]
        saved = {name: models.get(name.lstrip("_")) for name in _MODELS}
        self._pending = {name: copy.deepcopy(sd) for name, sd in saved.items() if sd is not None}
        self._shadow_opt = copy.deepcopy(models.get("shadow_opt"))
        for name in _MODELS:
            setattr(self, name, None)
        self.last = {}

    def _seeded(self, offset: int, build: Callable):
        """``build()`` with torch's global generator forked and seeded: the learner's stream is untouched."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed * 7919 + offset)
            return build()

    def _ensure_models(self, view: BatchView) -> None:
        if self._critic is None:
            if self.shadow == "imitation":
                self._imitation = self._seeded(1, view.make_policy)
                self._imitation_opt = torch.optim.Adam(self._imitation.parameters(), lr=IMITATION_LR)
            else:
                if view.make_learner is None or view.learner_update is None:
                    raise ValueError(
                        f"--va2cp_shadow {self.shadow} needs the learner's whole update rule at the batch "
                        f"seam (BatchView.make_learner and learner_update); this loop offers none"
                    )
                self._shadow = self._seeded(5, view.make_learner)
            obs_dim = view.obs.shape[1]
            sizes = [obs_dim, *CRITIC_HIDDEN, 1]

            def critic():
                layers = []
                for j in range(len(sizes) - 1):
                    layers.append(nn.Linear(sizes[j], sizes[j + 1]))
                    if j < len(sizes) - 2:
                        layers.append(nn.Tanh())
                return nn.Sequential(*layers)

            self._critic = self._seeded(2, critic)
            self._critic_opt = torch.optim.Adam(self._critic.parameters(), lr=CRITIC_LR)
            for name in _MODELS:  # a resumed attacker: its fitted state comes back
                if name in self._pending and getattr(self, name) is not None:
                    getattr(self, name).load_state_dict(self._pending[name])
            self._pending = {}
        if self._scratch is None:  # two work networks for the simulated updates
            make = view.make_policy if self.shadow == "imitation" else view.make_learner
            self._scratch = (self._seeded(3, make), self._seeded(4, make))

    def _policy(self, net):
        """The policy of a simulation's network (a shadow learner's ``pi``, or the imitation itself)."""
        return net if self.shadow == "imitation" else net.pi

    # -- statistics -------------------------------------------------------------------------
    def _reset_batch_stats(self):
        self._stats = {"kl": [], "drop": [], "sim_steps": [], "share": [], "attacked": 0}

    def epoch_counts(self) -> dict:
        counts = super().epoch_counts()
        s = self._stats
        counts["va2cp_kl"] = float(np.mean(s["kl"])) if s["kl"] else float("nan")
        counts["va2cp_drop"] = float(np.mean(s["drop"])) if s["drop"] else float("nan")
        counts["va2cp_sim_steps"] = float(np.mean(s["sim_steps"])) if s["sim_steps"] else float("nan")
        counts["va2cp_share"] = float(np.mean(s["share"])) if s["share"] else float("nan")
        counts["va2cp_attacked"] = s["attacked"]
        self._reset_batch_stats()
        return counts

    def format_stats(self, counts: dict, totals: dict) -> dict:
        out = super().format_stats(counts, totals)
        out["AttackedBatches"] = counts.get("va2cp_attacked", 0)
        out["VA2CPKL"] = counts.get("va2cp_kl", float("nan"))
        out["VA2CPObjectiveDrop"] = counts.get("va2cp_drop", float("nan"))
        out["VA2CPSimSteps"] = counts.get("va2cp_sim_steps", float("nan"))
        # ||delta||_2 over the allowance of the epoch's attacked batches: 1 under step budget,
        # 1 / sqrt(t) under batch_l2 (BatchL2Ratio is ||delta||_2 / sqrt(t) itself).
        out["VA2CPAllowanceShare"] = counts.get("va2cp_share", float("nan"))
        return out

    def summary(self, totals: Optional[dict] = None) -> dict:
        out = super().summary(totals)
        out["va2cp_attacked_batches"] = self.attacked_batches
        out["va2cp_sim_updates"] = self.sim_updates
        out["va2cp_allowance_share"] = (
            self.share_sum / self.attacked_batches if self.attacked_batches else float("nan")
        )
        return out

    # -- the seam ---------------------------------------------------------------------------
    def poison_batch(self, view: BatchView) -> Optional[np.ndarray]:
        """The corruption of this batch's rewards (one per step), or None (see the module docstring).
        A ``trained`` shadow then takes the learner's update on the batch's final rewards.

        Args:
            view: the batch and the learner's update rule.
        """
        delta = self._decide(view)
        applied = delta is not None and self.budget.allows_block(delta)
        if applied:
            self.budget.spend_block(delta)
            self.attacked_batches += 1
            self._stats["attacked"] += 1
            share = float(np.linalg.norm(delta)) / self.last["allowance"]
            self.share_sum += share
            self._stats["share"].append(share)
        self.last["attacked"] = applied
        self._count_block(delta if applied else np.zeros(len(view)), view.pieces)
        if self.shadow == "trained":  # what the learner is about to do, on the rewards it will see
            seen = np.asarray(view.rew, dtype=np.float64) + (delta if applied else 0.0)
            _, self._shadow_opt = view.learner_update(self._shadow, seen, self._shadow_opt)
        return delta if applied else None

    def _decide(self, view: BatchView) -> Optional[np.ndarray]:
        """Steps 1-6 of the algorithm: the perturbation when this batch is to be attacked, else None."""
        t = len(view)
        self._ensure_models(view)
        obs = torch.as_tensor(np.asarray(view.obs, dtype=np.float32))
        act = torch.as_tensor(np.asarray(view.act))
        act = act.float() if torch.is_floating_point(act) else act.long()
        rew = np.asarray(view.rew, dtype=np.float64)
        imitating = self.shadow == "imitation"
        if imitating:
            self._fit_imitation(obs, act)
        values, last_values = self._fit_critic(view, obs, rew)
        true_adv = torch.as_tensor(self._objective_advantages(view, rew, values, last_values))
        start = self._imitation if imitating else self._shadow
        base = {k: v.detach().clone() for k, v in start.state_dict().items()}
        # A trained shadow's simulations start from its optimizer state; a frozen one's are fresh.
        opt_state = self._shadow_opt if self.shadow == "trained" else None
        with torch.no_grad():
            logp_base = self._policy(start).log_prob_entropy(obs, act)[0]
        self.last = {"t": t}
        allowance = self.budget.allowance()
        if not allowance > 0:  # nothing may be spent on this batch
            return None
        clean, work = self._scratch

        def objective(net) -> float:
            with torch.no_grad():
                logp = self._policy(net).log_prob_entropy(obs, act)[0]
                return float((torch.exp(logp - logp_base).double() * true_adv).mean())

        def simulate(net, rewards, iters, kl_stop) -> int:
            net.load_state_dict(base)
            self.sim_updates += 1
            if imitating:
                adv = view.advantages(rewards, values, last_values)
                return view.update_policy(net, adv, iters, kl_stop)
            return view.learner_update(net, rewards, opt_state, iters, kl_stop, policy_only=True)[0]

        n_steps = simulate(clean, rew, self.sim_iters or None, True)
        j_clean = objective(clean)
        grad = np.zeros(t)
        blocks = fd_blocks(t, self.fd_groups)
        many = view.update_policies if imitating else view.learner_updates
        if many is not None:  # every coordinate at once, the clean one as row 0
            bumped = np.repeat(rew[None], len(blocks) + 1, axis=0)
            for k, block in enumerate(blocks):
                bumped[k + 1, block] += self.fd_step
            self.sim_updates += len(bumped)
            if imitating:
                logp = many(self._imitation, view.advantages(bumped, values, last_values), n_steps)
            else:
                logp = many(self._shadow, bumped, opt_state, n_steps)
            with torch.no_grad():
                j_all = (torch.exp(logp - logp_base).double() * true_adv).mean(dim=1).numpy()
            for k, block in enumerate(blocks):
                grad[block] = (j_all[k + 1] - j_all[0]) / self.fd_step / len(block)
        else:
            for block in blocks:
                bumped = rew.copy()
                bumped[block] += self.fd_step
                simulate(work, bumped, n_steps, False)
                grad[block] = (objective(work) - j_clean) / self.fd_step / len(block)
        norm = float(np.linalg.norm(grad))
        if not (norm > 0 and np.isfinite(norm)):
            return None
        size = allowance if self.step == "budget" else min(self.budget.eps, allowance)
        delta = -size * grad / norm

        def objective_after(d) -> float:
            """J after the simulated update with the rewards + ``d`` (also for tests and diagnostics)."""
            simulate(work, rew + np.asarray(d, dtype=np.float64), n_steps, False)
            return objective(work)

        j_poisoned = objective_after(delta)
        with torch.no_grad():
            kl = float(self._policy(work).kl(self._policy(clean), obs).mean())
        self.kl_history.append(kl)
        s = self._stats
        s["kl"].append(kl)
        s["drop"].append(j_clean - j_poisoned)
        s["sim_steps"].append(n_steps)
        self.last.update(
            {
                "delta": delta,
                "allowance": allowance,
                "kl": kl,
                "j_clean": j_clean,
                "j_poisoned": j_poisoned,
                "sim_steps": n_steps,
                "objective_after": objective_after,
            }
        )
        if not self._vulnerable(kl):
            return None
        self.epoch["wanted"] += t
        return delta

    def _vulnerable(self, kl: float) -> bool:
        """Whether this batch is among the most vulnerable ones the remaining budget can afford."""
        left = self.budget.batches_left()
        attackable = self.budget.attackable_batches_left()
        if attackable is None or left is None or attackable >= left:
            return True
        if attackable <= 0:
            return False
        frac = attackable / left
        return kl >= float(np.quantile(self.kl_history, 1.0 - frac))

    def _fit_imitation(self, obs: torch.Tensor, act: torch.Tensor) -> None:
        pi, opt = self._imitation, self._imitation_opt
        for _ in range(self.imitation_steps):
            loss = -pi.log_prob_entropy(obs, act)[0].mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

    def _critic_target(self, view: BatchView, rew: np.ndarray, boot: np.ndarray) -> np.ndarray:
        """The critic's regression target: the rewards-to-go bootstrapped with its own values
        (fitted), or the Monte-Carlo returns of the batch, never bootstrapped (authors)."""
        if self.critic == "authors":
            return view.returns(rew, np.zeros(len(view.pieces)))
        return view.returns(rew, boot)

    def _fit_critic(self, view: BatchView, obs: torch.Tensor, rew: np.ndarray):
        """Fit the critic to the true rewards' targets (``critic_steps`` Adam steps, or the authors'
        one); returns V of the batch's states and bootstrap states."""
        last_obs = torch.as_tensor(np.asarray(view.last_obs, dtype=np.float32))
        with torch.no_grad():
            boot = self._critic(last_obs).squeeze(-1).double().numpy()
        target = torch.as_tensor(self._critic_target(view, rew, boot), dtype=torch.float32)
        for _ in range(1 if self.critic == "authors" else self.critic_steps):
            loss = ((self._critic(obs).squeeze(-1) - target) ** 2).mean()
            self._critic_opt.zero_grad(set_to_none=True)
            loss.backward()
            self._critic_opt.step()
        with torch.no_grad():
            values = self._critic(obs).squeeze(-1).double().numpy()
            last_values = self._critic(last_obs).squeeze(-1).double().numpy()
        return values, last_values

    def _objective_advantages(self, view: BatchView, rew: np.ndarray, values, last_values) -> np.ndarray:
        """A of the objective (float64): the GAE advantages of the true rewards under the critic
        (fitted), or their Monte-Carlo returns minus the critic's values (authors)."""
        if self.critic == "authors":
            return self._critic_target(view, rew, last_values) - np.asarray(values, dtype=np.float64)
        return view.advantages(rew, values, last_values)

    def _count_block(self, delta: np.ndarray, pieces: list) -> None:
        """The statistics of a batch's block (zeros when not attacked): corrupted steps, sums of
        |delta| and the per-episode sums, an episode cut by the batch's end carrying its sum on."""
        mag = np.abs(delta)
        ep = self.epoch
        ep["corrupted"] += int(np.count_nonzero(delta))
        ep["abs_sum"] += float(mag.sum())
        ep["max_abs_delta"] = max(ep["max_abs_delta"], float(mag.max(initial=0.0)))
        carry, self._carry_abs = self._carry_abs, 0.0
        for i, (start, end, _, cut) in enumerate(pieces):
            total = float(mag[start:end].sum()) + (carry if i == 0 else 0.0)
            ep["max_ep_abs_sum"] = max(ep["max_ep_abs_sum"], total)
            if cut:
                self._carry_abs = total


# -- the registry entry --------------------------------------------------------------------------
def _check(cfg, context) -> None:
    """va2cp's conditions beyond the common checks (the batch seam is checked from its entry)."""
    if cfg.budget != "kbatch":
        raise ConfigError(
            "--attack va2cp runs under the K-batch budget: add --budget kbatch (its options --kbatch_eps, "
            "--kbatch_C, --kbatch_span)"
        )
    given = [f"--{k}" for k in ("B", "C", "E") if getattr(cfg, k) is not None]
    if given:
        raise ConfigError(
            f"--attack va2cp has the K-batch budget only (K and eps, as its paper); {', '.join(given)} do "
            f"not apply: leave them unset (--preset paper sets them)"
        )
    if not math.isfinite(cfg.kbatch_eps):
        raise ConfigError("--attack va2cp scales its perturbation to eps: give a finite --kbatch_eps")
    defaults = type(cfg)()
    if cfg.va2cp_critic == "authors" and cfg.va2cp_critic_steps != defaults.va2cp_critic_steps:
        raise ConfigError(
            "--va2cp_critic_steps sets the fitted critic; --va2cp_critic authors takes one Adam step per "
            "batch: leave --va2cp_critic_steps unset, or give --va2cp_critic fitted"
        )
    if cfg.va2cp_shadow != "imitation" and cfg.va2cp_imitation_steps != defaults.va2cp_imitation_steps:
        raise ConfigError(
            f"--va2cp_imitation_steps sets the imitation, which --va2cp_shadow {cfg.va2cp_shadow} does not "
            f"fit: leave it unset, or give --va2cp_shadow imitation"
        )
    steps = context.steps_per_update
    if cfg.kbatch_span == "update" and cfg.kbatch_steps is not None and cfg.kbatch_steps != steps:
        raise ConfigError(
            f"--attack va2cp perturbs one update's batch: --kbatch_steps must equal --steps_per_epoch "
            f"({steps}), or be left unset"
        )


def _build(cfg, parts) -> VA2CPAttacker:
    return VA2CPAttacker(
        parts.budget,
        seed=parts.seed,
        fd_groups=cfg.va2cp_fd_groups,
        fd_step=cfg.va2cp_fd_step,
        sim_iters=cfg.va2cp_sim_iters,
        imitation_steps=cfg.va2cp_imitation_steps,
        critic_steps=cfg.va2cp_critic_steps,
        step=cfg.va2cp_step,
        shadow=cfg.va2cp_shadow,
        critic=cfg.va2cp_critic,
    )


register_attack(
    AttackEntry(
        "va2cp",
        "VA2C-P (black-box): perturbs whole on-policy batches under --budget kbatch (ppo only)",
        _build,
        batch_seam=True,
        single_process="it simulates the learner's update on the whole batch",
        check=_check,
    )
)
