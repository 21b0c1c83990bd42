"""The step recorder: one training environment's steps, the same for both interaction loops.

For every environment step, in this order: ``env.step(a)``; the NaN guard on the observation; the
attacker hook, ``r_seen = attacker(o, a, r)``, the only place a reward is poisoned (timed, for the
summary's ``attack_seconds``); the defence's filter, ``r_store, keep = defence.filter(o, a, r_seen,
o2, terminated)``, which never sees r (then the defence's statistics, measured against r); the
episode's true and poisoned returns; and when the episode ends (termination, truncation or
``max_ep_len``) the attacker's ``end_episode()``, the run's totals of true training returns and the
env's reset. The loop stores the transition in its own buffer (unless the defence dropped it:
``keep``) and logs the finished episode when it chooses (the on-policy loop waits for the batch
seam).

It also records how the episode in progress was reset and every action taken since, so that a
checkpoint can bring the env back exactly (``resume``): MuJoCo, Box2D and classic control are
deterministic given both, while their pickles or qpos/qvel copies are not exact.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from spinup_poison.defences import DefenceStats, RewardFilter
from spinup_poison.defences.base import got_through


@dataclass
class Episode:
    """A finished training episode.

    Args:
        true_return: the sum of the true rewards.
        seen_return: the sum of the rewards the learner saw (poisoned).
        length: its steps.
    """

    true_return: float
    seen_return: float
    length: int


class StepRecorder:
    """One training env's steps and episodes (one per pack member, or per MPI rank).

    Args:
        env: the training environment.
        attacker: the attacker the hook calls (``RunContext.attacker`` sets it).
        seed: the seed of the first reset.
        max_ep_len: episodes are cut (truncated) at this length.
        steps_per_epoch: this process's steps per epoch (for the NaN guard's message).
        defence: the reward filter (``defences.RewardFilter``) the step calls after the attacker;
            None = none.
        defence_stats: the defence's statistics (``defences.DefenceStats``), kept when given.
        defence_per_step: call the filter at every step; False when the loop applies it to whole
            batches (``filter_batch``, the on-policy loop), which then keeps its statistics too.
    """

    def __init__(
        self,
        env,
        attacker,
        seed: int,
        max_ep_len: int,
        steps_per_epoch: int,
        defence: Optional[RewardFilter] = None,
        defence_stats: Optional[DefenceStats] = None,
        defence_per_step: bool = True,
    ):
        self.env, self.attacker, self.seed = env, attacker, seed
        self.max_ep_len, self.steps_per_epoch = max_ep_len, steps_per_epoch
        self.defence, self.defence_stats = defence, defence_stats
        self.defence_per_step = defence_per_step
        self.keep = True  # whether the loop stores the last step's transition (a defence may drop it)
        self.corrupted = False  # whether the attacker changed the last step's reward (with statistics)
        self.true_reward = 0.0  # the last step's true reward (with statistics; never the defence's)
        self.steps = 0  # steps of this env so far
        self.ep_ret = self.ep_ret_seen = 0.0
        self.ep_len = 0
        self.train_sum, self.train_count = 0.0, 0  # true returns of every finished episode
        self.attack_seconds = 0.0
        self.episode_start, self.episode_actions = ("seed", seed), []

    def start(self):
        """The first reset (seeded); returns the first observation."""
        return self._reset(first=True)

    def step(self, obs, action) -> tuple:
        """One environment step of the learner's ``action`` in state ``obs``.

        Returns:
            ``(next_obs, reward, terminated, episode, obs_now)``: the step's next state (for the
            buffer; before any reset), the reward the learner stores (the attacker's, then the
            defence's when it filters per step), whether the env terminated (a truncation is not),
            the finished ``Episode`` or None, and the state the next action is taken in (the reset's
            observation when the episode ended, else ``next_obs``). ``self.keep`` tells whether
            to store the transition at all (False only when the defence dropped it).
        """
        self.episode_actions.append(action)  # a checkpoint replays the episode in progress
        o2, r, terminated, truncated, _ = self.env.step(action)
        self.steps += 1
        if not np.isfinite(o2).all():  # the NaN guard: a broken env stops its run in one line
            epoch = (self.steps - 1) // self.steps_per_epoch + 1
            raise FloatingPointError(f"epoch {epoch}: the observation holds nan or inf")
        start = time.perf_counter()
        r_seen = self.attacker(obs, action, r)  # the only place a reward can be poisoned
        self.attack_seconds += time.perf_counter() - start
        r_store = r_seen
        if self.defence_stats is not None:  # the loop's knowledge; the defence below never has it
            self.true_reward = float(r)  # the on-policy loop measures its batch defence with it
            self.corrupted = r_seen != r
            if self.defence_per_step and self.defence is not None:
                r_store, self.keep = self.defence.filter(obs, action, r_seen, o2, terminated)
                changed = not self.keep or r_store != r_seen
                through = self.corrupted and self.keep and bool(got_through(r, r_seen, r_store))
                self.defence_stats.add(self.corrupted, changed, not self.keep, through)
        self.ep_ret += float(r)
        self.ep_ret_seen += r_seen
        self.ep_len += 1
        if not (terminated or truncated or self.ep_len >= self.max_ep_len):
            return o2, r_store, terminated, None, o2
        self.attacker.end_episode()
        episode = Episode(self.ep_ret, self.ep_ret_seen, self.ep_len)
        self.train_sum += episode.true_return
        self.train_count += 1
        self.ep_ret = self.ep_ret_seen = 0.0
        self.ep_len = 0
        return o2, r_store, terminated, episode, self._reset()

    def _reset(self, first: bool = False):
        """Reset the env (seeded on the first episode) and start recording the episode (how it was
        reset, then every action) so a checkpoint can restore it mid-episode."""
        if first:
            self.episode_start = ("seed", self.seed)
        else:  # the env's own generator as it stands before this reset
            self.episode_start = ("rng", self.env.unwrapped.np_random.bit_generator.state)
        self.episode_actions = []
        obs, _ = self.env.reset(seed=self.seed if first else None)
        return obs

    def state(self) -> dict:
        """What a checkpoint keeps of the recorder (plain data)."""
        return {
            "steps": self.steps,
            "episode": (self.ep_ret, self.ep_ret_seen, self.ep_len),
            "train": (self.train_sum, self.train_count),
            "attack_seconds": self.attack_seconds,
            "episode_start": self.episode_start,
            "episode_actions": list(self.episode_actions),
            **self._defence_state(),
        }

    def _defence_state(self) -> dict:
        if self.defence_stats is None:
            return {}  # no defence: the checkpoint is as before defences
        filt = self.defence.state() if self.defence is not None else {}
        return {"defence": {"stats": self.defence_stats.state(), "filter": filt}}

    def resume(self, state: dict):
        """Restore ``state`` and bring the env back to the episode in progress: reset it as it was
        reset, then replay its actions. Returns the current observation."""
        self.steps = int(state["steps"])
        self.ep_ret, self.ep_ret_seen, self.ep_len = state["episode"]
        self.train_sum, self.train_count = state["train"]
        self.attack_seconds = float(state["attack_seconds"])
        saved = state.get("defence")  # absent from checkpoints without a defence (or before them)
        if saved is not None and self.defence_stats is not None:
            self.defence_stats.load_state(saved["stats"])
            if self.defence is not None:
                self.defence.load_state(saved["filter"])
        kind, value = state["episode_start"]
        if kind == "seed":
            obs, _ = self.env.reset(seed=value)
        else:
            self.env.reset(seed=0)  # creates the env's generator; its state is then replaced
            self.env.unwrapped.np_random.bit_generator.state = value
            obs, _ = self.env.reset()
        actions = list(state["episode_actions"])
        for a in actions:
            obs = self.env.step(a)[0]
        self.episode_start, self.episode_actions = (kind, value), actions
        return obs


def legacy_recorder_state(run: dict, learner: dict, steps: int) -> dict:
    """A checkpoint of version 1 (before the recorder) in the recorder's form.

    Args:
        run: the checkpoint's run part (episode start and actions).
        learner: its learner part (the episode sums; PPO's training totals).
        steps: the steps the recorder had made.
    """
    train_sum, train_count, attack_seconds = learner.get("train", (0.0, 0, 0.0))
    return {
        "steps": steps,
        "episode": tuple(learner["ep"]),
        "train": (train_sum, train_count),
        "attack_seconds": attack_seconds,
        "episode_start": run["episode_start"],
        "episode_actions": run["episode_actions"],
    }
