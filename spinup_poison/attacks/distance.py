"""The paper's distance between actions (Definition "distance between actions").

Discrete: d(a1, a2) = 1[a1 != a2]. Box: d(a1, a2) = ||a1 - a2||_2 / L, with L the largest L2
distance between two actions of the box, i.e. the length of its diagonal. Both lie in [0, 1]
for actions inside the space.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces


def max_action_distance(space: spaces.Space) -> float:
    """L: the largest L2 distance between two actions of ``space`` (1 for discrete spaces).

    Args:
        space: a Discrete or a bounded Box action space.
    """
    if isinstance(space, spaces.Discrete):
        return 1.0
    if isinstance(space, spaces.Box):
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError("the action box must be bounded to define the paper's distance")
        return float(np.linalg.norm((space.high.astype(np.float64) - space.low.astype(np.float64)).ravel()))
    raise ValueError(f"unsupported action space {space}")


class ActionDistance:
    """d(a1, a2) for one action space.

    ``dist(a1, a2)`` works on single actions or on batches (a leading axis; broadcasting one
    action against many is allowed); ``dist.one(a1, a2)`` is the fast path for two single actions.

    Args:
        space: the action space (Discrete or bounded Box of any shape; box actions are flattened).
    """

    def __init__(self, space: spaces.Space):
        self.discrete = isinstance(space, spaces.Discrete)
        self.L = max_action_distance(space)
        self._ndim = 0 if self.discrete else len(space.shape)
        self._dim = 1 if self.discrete else int(np.prod(space.shape))

    def __call__(self, a1, a2):
        if self.discrete:
            return (np.asarray(a1) != np.asarray(a2)).astype(np.float64)
        diff = np.asarray(a1, dtype=np.float64) - np.asarray(a2, dtype=np.float64)
        lead = diff.shape[: diff.ndim - self._ndim]
        return np.sqrt(np.einsum("...i,...i->...", *(diff.reshape(lead + (self._dim,)),) * 2)) / self.L

    def one(self, a1, a2) -> float:
        """d for two single actions, as a Python float (no array allocation for discrete spaces)."""
        if self.discrete:
            return 0.0 if int(a1) == int(a2) else 1.0
        diff = np.subtract(a1, a2, dtype=np.float64).ravel()
        return math.sqrt(float(diff @ diff)) / self.L
