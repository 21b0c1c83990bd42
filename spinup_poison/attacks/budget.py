"""Hard attack budgets B, C and E, applied with the paper's rule.

The paper (Experiments, "hard limit"): at step t of episode e the attacker applies no corruption if
``1 + corrupted_so_far > C`` or ``|Delta| + sum_{tau in e} |Delta^tau| > E``; every |Delta| is at most
B. A perturbation that would break any limit is dropped whole, never clipped.

Floating-point sums of |Delta| are compared with E up to a relative slack of ``E_RTOL``
(1e-9), so that, for example, 100 corruptions of 0.8 fit in E = 80 whichever way the sum rounds.

``state()`` is a budget's counters as plain numbers and lists; ``load_state`` puts them back into a
budget built with the same limits (its B, C, E and batches come from the config, not the state).
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

E_RTOL = 1e-9  # relative slack on the per-episode sum (rounding of sums of |Delta|, not a budget)


class HardBudget:
    """Tracks and enforces B (per step), C (corrupted steps over the run) and E (per episode).

    ``counts_steps``: whether the attacker must report every step (``observe_steps``) to it.

    Args:
        B: largest allowed |Delta| at one step; None = no per-step limit.
        C: largest number of corrupted steps over the run (a count, already resolved from a
            fraction); None = no limit. Under MPI each rank gets its exact share (see ``split``).
        E: largest sum of |Delta| within one episode; None = no limit.
        n_slots: number of environments played side by side (a vector env); each has its own
            episode and so its own E, while C is shared.
    """

    counts_steps = False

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

    def allows(self, delta: float, slot: int = 0, step: Optional[int] = None) -> bool:
        """Whether applying ``delta`` now keeps every limit (``delta == 0`` is not a corruption).

        Args:
            delta: the perturbation the strategy wants at this step.
            slot: which side-by-side environment (episode) the step belongs to.
            step: the step's 1-based index in the stream, for a budget that paces C (a vector env's
                steps are counted before they are decided); None = the latest counted step.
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

    # -- checkpoints ----------------------------------------------------------------------
    def state(self) -> dict:
        """The counters: ``corrupted`` (int, this rank's corrupted steps) and ``episode_abs_sum``
        (list of floats, each slot's sum |Delta| in its current episode)."""
        return {"corrupted": int(self.corrupted), "episode_abs_sum": [float(x) for x in self.episode_abs_sum]}

    def load_state(self, state: dict) -> None:
        """Restore the counters of ``state()`` into this budget (built with the same limits and slots).

        Args:
            state: what ``state()`` returned.
        """
        sums = [float(x) for x in state["episode_abs_sum"]]
        if len(sums) != len(self.episode_abs_sum):
            raise ValueError(
                f"a budget state of {len(sums)} slot(s) for a budget of {len(self.episode_abs_sum)}"
            )
        self.corrupted = int(state["corrupted"])
        self.episode_abs_sum = sums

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


PACINGS = ("front", "uniform", "per_update")


def _ceil_div(a: int, b: int) -> int:
    return -(-a // b)


class PacedBudget(HardBudget):
    """The hard budget with C released over the run instead of all at once (``--pacing``).

    - ``uniform``: at most ceil(C t / T) corruptions by step t (the t-th step of this process's
      stream, 1-based), so a run spends C no faster than evenly;
    - ``per_update``: each learner batch of ``batch_steps`` steps gets an equal share: at most
      ceil(C b / N) corruptions by the end of batch b of the run's N = ceil(T / batch_steps).

    ``front`` (the paper's rule: corrupt whenever C allows) is ``HardBudget`` itself. B and E hold as
    there; a corruption the pace does not allow yet is dropped whole, like any other.

    Args:
        B, C, E, n_slots: as ``HardBudget`` (C this process's share).
        pacing: uniform or per_update.
        total_steps: T, this process's steps over the run (every slot's together).
        batch_steps: this process's steps of one learner batch (per_update).
    """

    counts_steps = True

    def __init__(
        self,
        B: Optional[float] = None,
        C: Optional[int] = None,
        E: Optional[float] = None,
        n_slots: int = 1,
        pacing: str = "uniform",
        total_steps: int = 1,
        batch_steps: Optional[int] = None,
    ):
        super().__init__(B=B, C=C, E=E, n_slots=n_slots)
        if pacing not in PACINGS[1:]:
            raise ValueError(f"pacing must be one of {', '.join(PACINGS[1:])}, got {pacing!r}")
        if int(total_steps) < 1:
            raise ValueError(f"total_steps must be >= 1, got {total_steps}")
        if pacing == "per_update" and (batch_steps is None or int(batch_steps) < 1):
            raise ValueError(f"per_update pacing needs batch_steps >= 1, got {batch_steps}")
        self.pacing, self.total_steps = pacing, int(total_steps)
        self.batch_steps = None if batch_steps is None else int(batch_steps)
        self.steps_seen = 0

    def observe_steps(self, n: int = 1) -> None:
        """Count ``n`` steps of the stream (every step; the hook calls it before deciding)."""
        self.steps_seen += n

    def cap(self, step: Optional[int] = None) -> Optional[int]:
        """The most corruptions allowed by ``step`` (default: the latest counted step); None = no C.

        Args:
            step: a 1-based step index of this process's stream.
        """
        if self.C is None:
            return None
        t = max(1, self.steps_seen if step is None else int(step))
        if self.pacing == "uniform":
            return min(self.C, _ceil_div(self.C * t, self.total_steps))
        n_batches = _ceil_div(self.total_steps, self.batch_steps)
        batch = (t - 1) // self.batch_steps + 1
        return min(self.C, _ceil_div(self.C * batch, n_batches))

    def allows(self, delta: float, slot: int = 0, step: Optional[int] = None) -> bool:
        if not super().allows(delta, slot):
            return False
        cap = self.cap(step)
        return cap is None or self.corrupted + 1 <= cap

    def state(self) -> dict:
        """``HardBudget.state()`` and ``steps_seen`` (the stream's steps so far)."""
        return {**super().state(), "steps_seen": int(self.steps_seen)}

    def load_state(self, state: dict) -> None:
        super().load_state(state)
        self.steps_seen = int(state.get("steps_seen", 0))


KBATCH_RTOL = 1e-9  # relative slack on a batch's squared L2 sum (rounding of sums of squares, not a budget)


class KBatchBudget(HardBudget):
    """The K-batch epsilon budget of VA2C-P (Sun, Huo, Huang, ICLR 2021), used by the paper's appendix
    "Comparison to VA2C-P attack": training is split into batches (one per learner update); at most
    ``max_batches`` of them may be corrupted, and a corrupted batch of t steps keeps
    ``||delta r||_2 / sqrt(t) <= eps``.

    The check on the steps so far: t is only known when a batch ends, so a corruption at the j-th
    step of its batch (the steps counted by ``observe_steps``, this one included) is applied only if
    ``S + delta^2 <= eps^2 * j``, S being the batch's sum of squared corruptions before it. j only
    grows afterwards and S only grows under the same check, so every batch ends with
    ``||delta r||_2 <= eps * sqrt(t)``, whatever t turns out to be; early in a batch the rule is
    stricter than the end-of-batch limit (it never lends from steps still to come). A corruption
    that would break a limit is not applied at all (the paper's rule), never clipped. A block of
    corruptions for the steps already counted (the batch seam, ``allows_block``) is checked the
    same way with its whole squared norm.

    B, C and E still apply when given (``HardBudget``); the VA2C-P paper's constraints are K and
    epsilon only, so the comparison gives none of C and E, and B is the size of AE's |Delta|.

    Args:
        eps: epsilon >= 0 (inf = no L2 limit).
        batch_steps: steps of one batch on this process (its share of one learner update); a batch
            ends once that many steps were counted, at the first step of the next one. None = the
            whole run is one batch.
        max_batches: how many batches may be corrupted; None = every batch.
        n_batches: the run's number of batches (for the attacker's timing and the statistics;
            None = not known).
        B, C, E, n_slots: as ``HardBudget``.
    """

    counts_steps = True

    def __init__(
        self,
        eps: float,
        batch_steps: Optional[int] = None,
        max_batches: Optional[int] = None,
        n_batches: Optional[int] = None,
        B: Optional[float] = None,
        C: Optional[int] = None,
        E: Optional[float] = None,
        n_slots: int = 1,
    ):
        super().__init__(B=B, C=C, E=E, n_slots=n_slots)
        if math.isnan(eps) or eps < 0:
            raise ValueError(f"eps must be >= 0, got {eps}")
        if batch_steps is not None and (int(batch_steps) != batch_steps or batch_steps < 1):
            raise ValueError(f"batch_steps must be a whole number >= 1, got {batch_steps}")
        if max_batches is not None and (int(max_batches) != max_batches or max_batches < 0):
            raise ValueError(f"max_batches must be a whole number >= 0, got {max_batches}")
        self.eps = float(eps)
        self._eps_sq = self.eps * self.eps
        self.batch_steps = None if batch_steps is None else int(batch_steps)
        self.max_batches = None if max_batches is None else int(max_batches)
        self.n_batches = None if n_batches is None else int(n_batches)
        self.batch_index = 0  # the batch in progress (0 = the first)
        self.batch_seen = 0  # steps of the batch in progress counted so far (j)
        self.batch_sq_sum = 0.0  # S: the sum of squared corruptions in the batch in progress
        self.batch_corrupted = False  # whether the batch in progress holds a corruption
        self.corrupted_batches = 0  # batches corrupted so far, the one in progress included
        self._closed_max_ratio = 0.0  # the largest ||delta r||_2 / sqrt(t) of a finished batch
        self._unreported_max_ratio = 0.0  # the same over finished batches the statistics did not take
        self._open_reported = False  # the batch in progress was taken as it stands (nothing since)

    # -- the batches ----------------------------------------------------------------------
    def observe_steps(self, n: int = 1) -> None:
        """Count ``n`` steps of the stream (every step, corrupted or not; the hook calls it first).

        A batch that already holds ``batch_steps`` steps ends here, so that the batch seam, which
        comes after a batch's last step and before the next one, still sees it open.

        Args:
            n: the number of steps (sub-environments of a vector env count one each).
        """
        if self.batch_steps is not None and self.batch_seen >= self.batch_steps:
            self._close_batch()
        self.batch_seen += n

    def _close_batch(self) -> None:
        ratio = self.batch_ratio()
        self._closed_max_ratio = max(self._closed_max_ratio, ratio)
        if not self._open_reported:
            self._unreported_max_ratio = max(self._unreported_max_ratio, ratio)
        self._open_reported = False
        self.batch_index += 1
        self.batch_seen = 0
        self.batch_sq_sum = 0.0
        self.batch_corrupted = False

    def may_corrupt_batch(self) -> bool:
        """Whether the batch in progress may hold corruptions (it already does, or batches are left)."""
        return self.batch_corrupted or self.max_batches is None or self.corrupted_batches < self.max_batches

    def batches_left(self) -> Optional[int]:
        """Batches still to come, the one in progress included (None when n_batches is not known)."""
        return None if self.n_batches is None else max(self.n_batches - self.batch_index, 0)

    def attackable_batches_left(self) -> Optional[int]:
        """Batches that may still be corrupted, the one in progress included (None = no limit)."""
        if self.max_batches is None:
            return None
        return self.max_batches - self.corrupted_batches + (1 if self.batch_corrupted else 0)

    def allowance(self) -> float:
        """The largest L2 norm a block of corruptions for the steps counted so far may have now."""
        if not self.may_corrupt_batch():
            return 0.0
        if math.isinf(self.eps):
            return math.inf
        return math.sqrt(max(self._eps_sq * self.batch_seen - self.batch_sq_sum, 0.0))

    def _fits(self, added_sq: float) -> bool:
        if not self.may_corrupt_batch():
            return False
        if math.isinf(self.eps):
            return True
        cap = self._eps_sq * self.batch_seen
        return self.batch_sq_sum + added_sq <= cap + KBATCH_RTOL * max(cap, 1.0)

    # -- one step -------------------------------------------------------------------------
    def allows(self, delta: float, slot: int = 0, step: Optional[int] = None) -> bool:
        """Whether ``delta`` at the latest counted step keeps B, C, E and the batch's limits.

        Args:
            delta: the perturbation the strategy wants at this step.
            slot: which side-by-side environment (episode) the step belongs to.
            step: unused (the batch's own counter decides).
        """
        return super().allows(delta, slot) and self._fits(delta * delta)

    def spend(self, delta: float, slot: int = 0) -> None:
        """Record an applied corruption ``delta`` (call only after ``allows``)."""
        super().spend(delta, slot)
        self._spend_sq(delta * delta)

    def _spend_sq(self, added_sq: float) -> None:
        self.batch_sq_sum += added_sq
        self._open_reported = False
        if not self.batch_corrupted:
            self.batch_corrupted = True
            self.corrupted_batches += 1

    # -- a block (the batch seam) ------------------------------------------------------------
    def allows_block(self, deltas) -> bool:
        """Whether the corruptions ``deltas`` of steps already counted in this batch keep its limits.

        B, C and E are not checked here: the batch-level attack (va2cp) runs without them.

        Args:
            deltas: one corruption per step (zeros are no corruption).
        """
        d = np.asarray(deltas, dtype=np.float64)
        sq = float(np.dot(d, d))
        return sq > 0.0 and math.isfinite(sq) and self._fits(sq)

    def spend_block(self, deltas) -> None:
        """Record the applied block ``deltas`` (call only after ``allows_block``)."""
        d = np.asarray(deltas, dtype=np.float64)
        self.corrupted += int(np.count_nonzero(d))
        self._spend_sq(float(np.dot(d, d)))

    def batch_ratio(self) -> float:
        """``||delta r||_2 / sqrt(t)`` of the batch in progress, t = its steps counted so far."""
        return math.sqrt(self.batch_sq_sum / max(self.batch_seen, 1))

    @property
    def max_ratio(self) -> float:
        """The largest ``||delta r||_2 / sqrt(t)`` of a batch so far (at most eps)."""
        return max(self._closed_max_ratio, self.batch_ratio())

    def take_epoch_ratio(self) -> float:
        """The largest batch ratio since the last call, the batch in progress as it stands (the
        epoch's statistic: the on-policy loop takes it after a batch's last step, so at its real t)."""
        r = max(self._unreported_max_ratio, self.batch_ratio())
        self._unreported_max_ratio = 0.0
        self._open_reported = True
        return r

    # -- checkpoints ----------------------------------------------------------------------
    # (attribute, type) of the batch counters; the state's keys drop the leading underscore.
    _BATCH_COUNTERS = (
        ("batch_index", int),
        ("batch_seen", int),
        ("batch_sq_sum", float),
        ("batch_corrupted", bool),
        ("corrupted_batches", int),
        ("_closed_max_ratio", float),
        ("_unreported_max_ratio", float),
        ("_open_reported", bool),
    )

    def state(self) -> dict:
        """``HardBudget.state()`` plus the batch counters, as numbers and bools: ``batch_index``,
        ``batch_seen`` (j), ``batch_sq_sum`` (S), ``batch_corrupted``, ``corrupted_batches`` and the
        ratio statistics ``closed_max_ratio``, ``unreported_max_ratio``, ``open_reported``."""
        out = super().state()
        out.update({attr.lstrip("_"): kind(getattr(self, attr)) for attr, kind in self._BATCH_COUNTERS})
        return out

    def load_state(self, state: dict) -> None:
        """Restore ``state()`` into this budget (built with the same eps, batches and limits).

        Args:
            state: what ``state()`` returned.
        """
        super().load_state(state)
        for attr, kind in self._BATCH_COUNTERS:
            setattr(self, attr, kind(state[attr.lstrip("_")]))

    @staticmethod
    def split_steps(batch_steps: Optional[int], n_ranks: int) -> Optional[int]:
        """Each rank's share of a batch's steps: a rank that keeps its share's limit keeps the batch's.

        With ``||d_k||^2 <= eps^2 t_k`` on every rank k, ``||d||^2 = sum_k ||d_k||^2 <= eps^2 t``,
        so epsilon needs no communication between ranks; the steps must split evenly.

        Args:
            batch_steps: the steps of one batch, all ranks together (None = the whole run).
            n_ranks: the number of ranks.
        """
        if batch_steps is None:
            return None
        if batch_steps % n_ranks:
            raise ValueError(f"a batch of {batch_steps} steps does not split evenly over {n_ranks} ranks")
        return batch_steps // n_ranks
