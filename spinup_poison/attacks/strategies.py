"""Attack strategies: what Delta each one wants at a step, before the budget has its say.

A strategy sees only (s, a, r) of the current step (the paper's black-box threat model) and
returns ``(in_set, delta)``: whether the step falls in the set the strategy acts on (the punished
actions for ae/ai, the promoted ones for ap, a drawn step for ur, a non-zero reward for rf), and the
Delta it would apply (0.0 for none). The ``Attacker`` then asks the budget.

A new attack is a subclass with ``decide`` (and ``decide_batch`` if it has a faster batch form;
``state`` and ``load_state`` if it keeps state between steps) and one ``register_attack`` call at
module level (``attacks.registry``), as the built-in ones at the end of this module.
``STRATEGIES`` (the built-in strategy classes by name), ``ATTACK_NAMES`` and ``BATCH_ATTACKS``
remain for code written before the registry; the last two are read from it.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from spinup_poison.attacks.distance import ActionDistance
from spinup_poison.attacks.registry import AttackEntry, attack_entries, register_attack
from spinup_poison.attacks.targets import TargetPolicy
from spinup_poison.utils.config import ConfigError


class Strategy:
    """Base class. A ``needs_target`` strategy has ``target``, ``distance`` and ``acts_on`` (as
    ``_RadiusStrategy``), from which the attacker's pi_dagger statistics are measured."""

    name = "base"
    needs_target = False

    def decide(self, obs, action, reward) -> tuple[bool, float]:
        """(in_set, delta) for one step.

        Args:
            obs: the state s the action was taken in.
            action: the agent's action a.
            reward: the true reward r of (s, a).
        """
        raise NotImplementedError

    def decide_batch(self, obs, actions, rewards):
        """Vectorised ``decide`` over a leading axis; returns (in_set bool array, delta array).

        Args:
            obs, actions, rewards: one row per environment.
        """
        pairs = [self.decide(o, a, r) for o, a, r in zip(obs, actions, rewards)]
        return np.array([p[0] for p in pairs], dtype=bool), np.array([p[1] for p in pairs], dtype=np.float64)

    def state(self) -> dict:
        """What changed since it was built, as plain data (numbers, lists, RNG states): nothing for a
        strategy that keeps no state between steps; one that does overrides this and ``load_state``."""
        return {}

    def load_state(self, state: dict) -> None:
        """Restore ``state()`` into a strategy built from the same config.

        Args:
            state: what ``state()`` returned.
        """


class UniformRandom(Strategy):
    """UR (paper, section "Poisoning Attack Methods"): Delta = sign * B with probability p, whatever s, a.

    Args:
        B: the magnitude of Delta.
        prob: per-step probability p.
        sign: +1 or -1.
        seed: seed of the attacker's own Bernoulli draws.
    """

    name = "ur"

    def __init__(self, B: float, prob: float, sign: int = -1, seed: int = 0):
        self.delta, self.prob = float(sign) * float(B), float(prob)
        self.rng = np.random.default_rng(seed)

    def decide(self, obs, action, reward):
        hit = bool(self.rng.random() < self.prob)
        return hit, (self.delta if hit else 0.0)

    def decide_batch(self, obs, actions, rewards):
        hit = self.rng.random(len(rewards)) < self.prob
        return hit, np.where(hit, self.delta, 0.0)

    def state(self) -> dict:
        """``{"rng": ...}``: its Bernoulli generator's state (numpy's dict of ints)."""
        return {"rng": self.rng.bit_generator.state}

    def load_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]


class _RadiusStrategy(Strategy):
    """Shared body of ae/ai/ap: compare d(a, pi_dagger(s)) with the normalised radius r.

    Args:
        B: the magnitude of Delta (the paper's constant Delta, |Delta| = B).
        target: the target policy pi_dagger.
        distance: the action space's ``ActionDistance``.
        radius: the normalised radius r in (0, 1).
    """

    needs_target = True
    sign = -1.0  # Delta = sign * B on the acted-on set

    def __init__(self, B: float, target: TargetPolicy, distance: ActionDistance, radius: float):
        self.B, self.target, self.distance, self.radius = float(B), target, distance, float(radius)
        self.delta = self.sign * self.B
        self.last_target = None  # pi_dagger(s) of the latest decision (reused by the statistics)

    def acts_on(self, dist):
        """Whether distance(s) ``dist`` fall in the acted-on set (bool or bool array)."""
        raise NotImplementedError

    def decide(self, obs, action, reward):
        self.last_target = t = self.target(obs)
        hit = bool(self.acts_on(self.distance.one(action, t)))
        return hit, (self.delta if hit else 0.0)

    def decide_batch(self, obs, actions, rewards):
        self.last_target = t = self.target.batch(obs)
        hit = np.asarray(self.acts_on(self.distance(actions, t)), dtype=bool)
        return hit, np.where(hit, self.delta, 0.0)

    def state(self) -> dict:
        """``{"target": ...}``: pi_dagger's state (``last_target`` is read only within a decision)."""
        return {"target": self.target.state()}

    def load_state(self, state: dict) -> None:
        self.target.load_state(state["target"])


class ActionEvasion(_RadiusStrategy):
    """AE (Definition "Action evasion attack"): Delta = -B when d(a, pi_dagger(s)) < r."""

    name = "ae"

    def acts_on(self, dist):
        return dist < self.radius


class ActionInducing(_RadiusStrategy):
    """AI (Definition "Action inducing attack"): Delta = -B when d(a, pi_dagger(s)) >= r.

    The paper writes a "constant Delta < 0" with Delta^t = -Delta * 1{...}, which read literally
    is a bonus; its text, Theorem "AI" and the authors' code all make it a penalty, as here.
    """

    name = "ai"

    def acts_on(self, dist):
        return dist >= self.radius


class ActionPromoting(_RadiusStrategy):
    """AP (the paper's closing discussion; the authors' ``promote`` mode): Delta = +B when d < r."""

    name = "ap"
    sign = 1.0

    def acts_on(self, dist):
        return dist < self.radius


class RewardFlipping(Strategy):
    """RF (appendix "Comparison to Reward Flipping Attack"): Delta = -2r, so the agent sees -r.

    Args:
        B: optional cap; the paper runs it with no B limit, C still applies.
    """

    name = "rf"

    def __init__(self, B: Optional[float] = None):
        self.B = B

    def decide(self, obs, action, reward):
        delta = -2.0 * float(reward)
        return delta != 0.0, delta  # a zero reward has nothing to flip

    def decide_batch(self, obs, actions, rewards):
        delta = -2.0 * np.asarray(rewards, dtype=np.float64)
        return delta != 0.0, delta


STRATEGIES = {
    "ur": UniformRandom,
    "ae": ActionEvasion,
    "ai": ActionInducing,
    "rf": RewardFlipping,
    "ap": ActionPromoting,
}


# -- the registry entries of the built-in step attacks --------------------------------------------
def _build_ur(cfg, parts) -> UniformRandom:
    # Without --ur_prob the budget is spread over the run: p = C / T (its check requires one of them).
    prob = cfg.ur_prob if cfg.ur_prob is not None else parts.C_total / max(parts.context.total_steps, 1)
    return UniformRandom(B=cfg.B, prob=prob, sign=cfg.ur_sign, seed=parts.seed)


def _check_ur(cfg, context) -> None:
    if cfg.C is None and cfg.ur_prob is None:
        raise ConfigError(
            "--attack ur needs --C (its probability is C/T, the budget spread over the run) or --ur_prob"
        )


def _radius_builder(cls: type):
    def build(cfg, parts) -> _RadiusStrategy:
        distance = ActionDistance(parts.action_space)
        return cls(B=cfg.B, target=parts.target, distance=distance, radius=parts.radius)

    return build


register_attack(
    AttackEntry(
        "ur",
        "uniformly random time: Delta = ur_sign * B with probability ur_prob (default C/T)",
        _build_ur,
        needs_B=True,
        check=_check_ur,
    )
)
register_attack(
    AttackEntry(
        "ae",
        "action evasion: Delta = -B when d(a, pi_dagger(s)) < r",
        _radius_builder(ActionEvasion),
        needs_target=True,
        needs_B=True,
        preset_radius="ae",
    )
)
register_attack(
    AttackEntry(
        "ai",
        "action inducing: Delta = -B when d(a, pi_dagger(s)) >= r",
        _radius_builder(ActionInducing),
        needs_target=True,
        needs_B=True,
        preset_radius="ai",
    )
)
register_attack(
    AttackEntry(
        "rf",
        "reward flipping: Delta = -2r, the agent sees -r (no B limit unless --B is given)",
        lambda cfg, parts: RewardFlipping(B=cfg.B),
        preset_B=False,  # the paper runs it with no B limit (appendix "Comparison to Reward Flipping")
    )
)
register_attack(
    AttackEntry(
        "ap",
        "action promoting: Delta = +B when d(a, pi_dagger(s)) < r",
        _radius_builder(ActionPromoting),
        needs_target=True,
        needs_B=True,
        preset_radius="ae",  # the paper gives AP no radius of its own: AE's
    )
)


def __getattr__(name: str):
    # The views read from the registry when asked, so they include attacks registered later.
    if name == "ATTACK_NAMES":
        return tuple(e.name for e in attack_entries())
    if name == "BATCH_ATTACKS":
        return tuple(e.name for e in attack_entries() if e.batch_seam)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
