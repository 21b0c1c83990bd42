"""Hard attack budgets B, C and E, applied with the paper's rule.

The paper (Experiments, "hard limit"): at step t of episode e the attacker applies no corruption if
``1 + corrupted_so_far > C`` or ``|Delta| + sum_{tau in e} |Delta^tau| > E``; every |Delta| is at most
B. A perturbation that would break any limit is dropped whole, never clipped.

Floating-point sums of |Delta| are compared with E up to a relative slack of ``E_RTOL``
(1e-9), so that, for example, 100 corruptions of 0.8 fit in E = 80 whichever way the sum rounds.
"""

from __future__ import annotations

import math
from typing import Optional

E_RTOL = 1e-9  # relative slack on the per-episode sum (rounding of sums of |Delta|, not a budget)


class HardBudget:
    """Tracks and enforces B (per step), C (corrupted steps over the run) and E (per episode).

    Args:
        B: largest allowed |Delta| at one step; None = no per-step limit.
        C: largest number of corrupted steps over the run (a count, already resolved from a
            fraction); None = no limit. Under MPI each rank gets its exact share (see ``split``).
        E: largest sum of |Delta| within one episode; None = no limit.
        n_slots: number of environments played side by side (a vector env); each has its own
            episode and so its own E, while C is shared.
    """

    def __init__(
        self, B: Optional[float] = None, C: Optional[int] = None, E: Optional[float] = None, n_slots: int = 1
    ):
        if B is not None and (not math.isfinite(B) or B < 0):
            raise ValueError(f"B must be a finite number >= 0, got {B}")
        if C is not None and (int(C) != C or C < 0):
            raise ValueError(f"C must be a whole number of steps >= 0, got {C}")
        if E is not None and (math.isnan(E) or E < 0):
            raise ValueError(f"E must be >= 0, got {E}")
        if n_slots < 1:
            raise ValueError(f"n_slots must be >= 1, got {n_slots}")
        self.B, self.C, self.E = B, (None if C is None else int(C)), E
        self._E_cap = None if E is None else E + E_RTOL * max(E, 1.0)
        self.corrupted = 0  # corrupted steps so far (this rank)
        self.episode_abs_sum = [0.0] * n_slots  # sum |Delta| in each slot's current episode

    def allows(self, delta: float, slot: int = 0) -> bool:
        """Whether applying ``delta`` now keeps every limit (``delta == 0`` is not a corruption).

        Args:
            delta: the perturbation the strategy wants at this step.
            slot: which side-by-side environment (episode) the step belongs to.
        """
        mag = abs(delta)
        if not mag > 0.0:  # zero is no corruption; NaN is never applied
            return False
        if self.B is not None and mag > self.B:
            return False
        if self.C is not None and self.corrupted + 1 > self.C:
            return False
        if self._E_cap is not None and self.episode_abs_sum[slot] + mag > self._E_cap:
            return False
        return True

    def spend(self, delta: float, slot: int = 0) -> None:
        """Record an applied corruption ``delta`` in ``slot``'s episode (call only after ``allows``)."""
        self.corrupted += 1
        self.episode_abs_sum[slot] += abs(delta)

    def end_episode(self, slot: int = 0) -> None:
        """``slot``'s episode ended (termination or truncation): its E starts afresh."""
        self.episode_abs_sum[slot] = 0.0

    @staticmethod
    def split(C: Optional[int], rank: int, n_ranks: int) -> Optional[int]:
        """Rank ``rank``'s exact share of C so that the shares add up to C over ``n_ranks`` ranks.

        Args:
            C: the run's C as a count of steps (None = unlimited, and so is every share).
            rank: this rank, 0 <= rank < n_ranks.
            n_ranks: the number of ranks.
        """
        if C is None:
            return None
        base, extra = divmod(int(C), n_ranks)
        return base + (1 if rank < extra else 0)
