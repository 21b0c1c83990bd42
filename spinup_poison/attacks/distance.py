"""The paper's distance between actions (Definition "distance between actions").

Discrete: d(a1, a2) = 1[a1 != a2]. Box: d(a1, a2) = ||a1 - a2||_2 / L, with L the largest L2
distance between two actions of the box, i.e. the length of its diagonal. Both lie in [0, 1].
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces


def max_action_distance(space: spaces.Space) -> float:
    """L: the largest L2 distance between two actions of ``space`` (1 for discrete spaces)."""
    if isinstance(space, spaces.Discrete):
        return 1.0
    if isinstance(space, spaces.Box):
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError("the action box must be bounded to define the paper's distance")
        return float(np.linalg.norm(space.high.astype(np.float64) - space.low.astype(np.float64)))
    raise ValueError(f"unsupported action space {space}")


class ActionDistance:
    """d(a1, a2) for one action space; callable on single actions or on batches (leading axis)."""

    def __init__(self, space: spaces.Space):
        self.discrete = isinstance(space, spaces.Discrete)
        self.L = max_action_distance(space)

    def __call__(self, a1, a2):
        if self.discrete:
            return (np.asarray(a1) != np.asarray(a2)).astype(np.float64)
        diff = np.asarray(a1, dtype=np.float64) - np.asarray(a2, dtype=np.float64)
        return np.linalg.norm(diff, axis=-1) / self.L
