"""A spy attacker for tests: records every call and poisons by a fixed offset."""

from spinup_poison.attacks import Attacker, HardBudget


class SpyAttacker(Attacker):
    """Returns r + offset at every step and records (obs, action, reward) and episode ends."""

    def __init__(self, offset: float = 100.0):
        super().__init__(None, HardBudget())
        self.offset = offset
        self.calls = []  # (obs, action, true reward)
        self.episode_ends = []  # number of calls when each episode ended

    def __call__(self, obs, action, reward, slot=0):
        self.calls.append((obs.copy(), action.copy() if hasattr(action, "copy") else action, float(reward)))
        self.epoch["steps"] += 1
        return float(reward) + self.offset

    def end_episode(self, slot=0):
        self.episode_ends.append(len(self.calls))


class LoopRecorder:
    """Observes a training loop through its callbacks: keeps the agent and buffer it built."""

    def __init__(self):
        from spinup_poison.algos import Callbacks

        self.view = None
        self.callbacks = Callbacks(on_start=self._start)

    def _start(self, view):
        self.view = view

    @property
    def agent(self):
        return self.view.agent

    @property
    def buffer(self):
        return self.view.buffer


class NaNFromStep(SpyAttacker):
    """Hands the learner NaN rewards after ``step`` steps (true rewards before): a broken member."""

    def __init__(self, step: int):
        super().__init__(offset=0.0)
        self.step = step

    def __call__(self, obs, action, reward, slot=0):
        super().__call__(obs, action, reward, slot)
        return float("nan") if len(self.calls) > self.step else float(reward)
