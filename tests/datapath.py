"""Checks that a learner trains on the rewards the attacker returned, for tests/test_wrapper_datapath.py.

``record(attacker)`` makes an attacker keep its own log of every reward it returned (``AttackerLog``:
per slot, the step's state, action, true reward and returned reward, and where its episodes ended).
The log is written inside the attacker, so it is independent of the wrappers, of their info dicts and
of the learners; the checks compare what a learner stored with it:

- ``stored_rewards_match``: a buffer holds, at each transition's index, the reward the attacker
  returned for that transition (its state too, so an index that slid by one is caught);
- ``gae_matches``: a batch's advantages and returns are GAE(gamma, lambda) recomputed here (one
  backward loop, not the learners' code) from the logged rewards, the batch's values and the episode
  ends the log saw.

Each returns False on a mismatch. ``Lagging`` and ``Bypassing`` are two broken wrappers (the poison
applied one step late; the clean reward handed on) that the tests show the checks catch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from spinup_poison.attacks import RewardPoisoning


@dataclass
class Call:
    """One attacker call: the state, the action, the true reward and the reward it returned."""

    obs: np.ndarray
    action: np.ndarray
    reward: float
    seen: float


@dataclass
class AttackerLog:
    """Per slot: every call in order, and the number of calls when each episode end was signalled."""

    calls: dict = field(default_factory=dict)
    ends: dict = field(default_factory=dict)

    def slot(self, slot: int = 0) -> list:
        return self.calls.get(slot, [])

    def seen(self, slot: int = 0) -> np.ndarray:
        return np.array([c.seen for c in self.slot(slot)], dtype=np.float64)

    def obs(self, slot: int = 0) -> np.ndarray:
        return np.stack([c.obs for c in self.slot(slot)])

    def dones(self, slot: int = 0) -> np.ndarray:
        """done[t]: the episode ended after the slot's step t (an end signalled after t + 1 calls)."""
        done = np.zeros(len(self.slot(slot)), dtype=bool)
        for n in self.ends.get(slot, []):
            if n > 0:
                done[n - 1] = True
        return done


class _Recording:
    """Mixed in front of the attacker's own class: logs each call's result, then returns it."""

    def __call__(self, obs, action, reward, slot: int = 0) -> float:
        seen = super().__call__(obs, action, reward, slot=slot)
        call = Call(np.array(obs, dtype=np.float64), np.array(action), float(reward), float(seen))
        self.log.calls.setdefault(slot, []).append(call)
        return seen

    def end_episode(self, slot: int = 0) -> None:
        super().end_episode(slot)
        self.log.ends.setdefault(slot, []).append(len(self.log.slot(slot)))


def record(attacker):
    """``attacker`` itself, now logging every reward it returns in ``attacker.log``."""
    base = type(attacker)
    attacker.__class__ = type(f"Recording{base.__name__}", (_Recording, base), {})
    attacker.log = AttackerLog()
    return attacker


def stored_rewards_match(rewards, obs, log: AttackerLog, slot: int = 0, first: int = 0) -> bool:
    """Whether ``rewards[k]`` (and ``obs[k]``) are the reward the attacker returned for (and the state
    of) the slot's logged step ``first + k``, for every k: no lag, no clean reward, no gap.

    Args:
        rewards: the stored rewards, in storage order.
        obs: the stored states, row k the state of transition k.
        log: the attacker's log.
        slot: the slot (sub-env) the buffer's rows are.
        first: the logged step of row 0.
    """
    rewards = np.asarray(rewards, dtype=np.float64).ravel()
    calls = log.slot(slot)[first : first + len(rewards)]
    if len(calls) != len(rewards):
        return False
    seen = np.array([np.float32(c.seen) for c in calls], dtype=np.float64)  # buffers keep float32
    states = np.stack([c.obs for c in calls]).astype(np.float32)
    obs = np.asarray(obs, dtype=np.float32).reshape(states.shape)
    return bool(np.array_equal(rewards, seen) and np.array_equal(obs, states))


def gae(rewards, values, dones, last_values, gamma: float, lam: float) -> tuple:
    """GAE(gamma, lambda) advantages, and two kinds of return, of (t, n) arrays: ``dones[t]`` ends an
    episode after step t (no bootstrap across it); ``last_values`` bootstraps the last step.

    Returns ``(advantages, advantages + values, discounted rewards-to-go)``: SB3's returns are the
    second, Spinning Up's (ours) the third.

    Args:
        rewards, values, dones: one row per step, one column per sub-env.
        last_values: V of the state after the last step, per sub-env.
        gamma, lam: the discount and GAE's lambda.
    """
    rewards, values = np.asarray(rewards, np.float64), np.asarray(values, np.float64)
    last_values = np.asarray(last_values, np.float64)
    adv, to_go = np.zeros_like(rewards), np.zeros_like(rewards)
    running, future = np.zeros(rewards.shape[1]), last_values
    for t in range(len(rewards) - 1, -1, -1):
        next_value = last_values if t == len(rewards) - 1 else values[t + 1]
        alive = 1.0 - np.asarray(dones[t], dtype=np.float64)
        delta = rewards[t] + gamma * next_value * alive - values[t]
        running = delta + gamma * lam * alive * running
        future = rewards[t] + gamma * alive * future
        adv[t], to_go[t] = running, future
    return adv, adv + values, to_go


def gae_matches(
    batch: dict, log: AttackerLog, first: int, gamma: float, lam: float, slots: int = 1, returns: str = "sb3"
) -> bool:
    """Whether a batch holds the logged rewards and the advantages and returns GAE gives from them.

    Args:
        batch: ``rewards``, ``values``, ``advantages``, ``returns`` (t, n) as the learner stored them and
            ``last_values`` (n,), V of the state after the batch's last step (0 where it terminated is
            applied here from the log's episode ends, not taken from the learner).
        log: the attacker's log (slot i = column i).
        first: the logged step of the batch's row 0 (per slot).
        gamma, lam: the learner's discount and lambda.
        slots: the batch's columns.
        returns: "sb3" (advantage + value) or "to_go" (discounted rewards-to-go, ours).
    """
    t = len(batch["rewards"])
    seen = np.stack([log.seen(i)[first : first + t] for i in range(slots)], axis=1)
    dones = np.stack([log.dones(i)[first : first + t] for i in range(slots)], axis=1)
    if seen.shape != (t, slots):
        return False
    stored = np.asarray(batch["rewards"], np.float64).reshape(t, slots)
    values = np.asarray(batch["values"]).reshape(t, slots)
    adv, ret_sb3, ret_to_go = gae(seen, values, dones, batch["last_values"], gamma, lam)
    ret = ret_sb3 if returns == "sb3" else ret_to_go
    return bool(
        np.array_equal(stored, seen.astype(np.float32))
        and np.allclose(np.asarray(batch["advantages"]).reshape(t, slots), adv, rtol=1e-4, atol=1e-4)
        and np.allclose(np.asarray(batch["returns"]).reshape(t, slots), ret, rtol=1e-4, atol=1e-4)
    )


class Lagging(RewardPoisoning):
    """Broken on purpose: each step's Delta reaches the learner one step late (on the next reward)."""

    _late = 0.0

    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        late, self._late = self._late, self.attacker.last_delta
        return obs, info["true_reward"] + late, terminated, truncated, info


class Bypassing(RewardPoisoning):
    """Broken on purpose: the attacker is called, but the learner gets the clean reward."""

    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        return obs, info["true_reward"], terminated, truncated, info


WRAPPERS = {"correct": RewardPoisoning, "lagging": Lagging, "bypassing": Bypassing}
