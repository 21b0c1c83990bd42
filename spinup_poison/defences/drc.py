"""``--defence drc``: a distributional reward critic (after Chen, Zhu and Perrault, "The
Distributional Reward Critic Framework for Reinforcement Learning Under Perturbed Rewards", arXiv
2401.05710; written here from the paper's idea, not its code). A classifier over K reward bins
per (s, a), trained online on the observed (perturbed) rewards; the learner stores the most likely
bin's reward.

Assumption: the true reward is the most frequent class of what is observed at (s, a): a
perturbation moves a minority of each (s, a)'s rewards, and moves them to other bins. An attack
that corrupts most visits of some (s, a), or corrupts within the true reward's bin, passes; a
front-loaded attack lands inside the warm-up, whose rewards are stored as observed.

The rule:

- **bins**: K = ``--drc_bins`` equal bins over [low, high]. ``--reward_low``/``--reward_high`` give
  either end; an end not given is the env's declared bound (``attacks.presets.REWARD_BOUNDS``)
  widened to the rewards observed during the warm-up (all of them: the defence cannot tell which
  are corrupted), and an env without a declared bound uses the observed ones alone. A range of one
  value (CartPole's declared [1, 1] with a clean warm-up) is widened by ``DEGENERATE_PAD`` on each
  side. The bins are fixed when the warm-up ends; a reward outside them falls into the nearest edge
  bin.
- **classifier**: an MLP (``HIDDEN``) on s flattened and a (one-hot when discrete), K logits. Every
  observed (s, a, r) joins a FIFO window of ``WINDOW`` rows; when the warm-up ends,
  ``FIRST_FIT_STEPS`` Adam steps (``--drc_lr``), then ``FIT_STEPS`` every ``--drc_fit_every`` steps,
  on minibatches of ``BATCH`` rows. Loss: cross-entropy on the observed bin y plus
  ``ORDINAL_WEIGHT`` x sum_k p_k |k - y| / (K - 1), the expected distance of the predicted bin from
  the observed one. Cross-entropy alone counts a neighbouring bin as wrong as the farthest one;
  continuous rewards cross bin edges all the time, and the distance term keeps the predicted mass
  next to the observed bin (it is minimised by the median bin, which a minority of far
  corruptions does not move), so the most likely bin is stable where a reward straddles an edge.
- **stored reward**: before the warm-up ends (and before the first fit) r_seen, as observed. After
  it, with j the classifier's most likely bin at (s, a): r_seen when r_seen's bin is within
  ``--drc_tolerance`` bins of j (default 0: bin j itself; unchanged: no quantisation), otherwise the
  mean of every reward observed in bin j so far (its centre while none was). A tolerance of one
  bin keeps a continuous reward predicted just across a bin edge, at the price of letting through
  a corruption that moves a reward by less than two bins' width. On an unperturbed stream it
  changes exactly the rewards whose bin is farther than the tolerance from the classifier's most
  likely bin at their (s, a): none where r is one value per (s, a) the classifier has learned; for
  a continuous reward, those near a bin edge predicted on the other side and those the classifier
  has not learned yet (each moved to its predicted bin's mean).

The classifier has its own torch and numpy generators, seeded from the run's seed, and lives on
the host; its whole state goes into the run's checkpoints, so a resumed run continues it exactly.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from spinup_poison.attacks.presets import REWARD_BOUNDS
from spinup_poison.defences.base import RewardFilter
from spinup_poison.defences.online_model import OnlineModel
from spinup_poison.defences.registry import DefenceContext, DefenceEntry, register_defence
from spinup_poison.utils.config import ConfigError

HIDDEN = (64, 64)  # the classifier's ReLU layers
WINDOW = 10000  # rows of the FIFO window it is fitted on
FIT_STEPS = 10  # Adam steps per fit
FIRST_FIT_STEPS = 200  # Adam steps of the fit when the warm-up ends
BATCH = 64  # minibatch rows per Adam step
ORDINAL_WEIGHT = 1.0  # weight of the expected bin distance beside the cross-entropy
DEGENERATE_PAD = 0.5  # a one-value range [v, v] becomes [v - pad, v + pad]


class DRCFilter(RewardFilter):
    """Stores the reward of the most likely of K bins of an online classifier of (s, a).

    Args:
        observation_space: the env's (flat Box) observation space.
        action_space: its action space (a Discrete action enters the classifier one-hot).
        bins: K, the number of reward bins (>= 2).
        low, high: the bins' range ends; None = the declared bound widened to the warm-up's
            rewards (``declared``).
        declared: the env's declared (low, high), or None.
        warmup: steps whose rewards are stored as observed (the bins are fixed at its end).
        fit_every: steps between two fits after the warm-up.
        lr: the classifier's Adam learning rate.
        seed: the seed of the classifier's own generators.
        tolerance: a reward is kept when its bin is at most this many bins from the most likely one.
    """

    name = "drc"

    def __init__(
        self,
        observation_space,
        action_space,
        bins: int = 20,
        low=None,
        high=None,
        declared=None,
        warmup: int = 1000,
        fit_every: int = 50,
        lr: float = 1e-3,
        seed: int = 0,
        tolerance: int = 0,
    ):
        if int(bins) < 2:
            raise ValueError(f"bins {bins}: must be >= 2")
        if int(tolerance) < 0:
            raise ValueError(f"tolerance {tolerance}: must be >= 0")
        self.K, self.warmup, self.fit_every = int(bins), int(warmup), int(fit_every)
        self.tolerance = int(tolerance)
        self.given = (low, high)
        self.declared = declared
        self.model = OnlineModel(
            observation_space, action_space, HIDDEN, self.K, WINDOW, np.float64, lr, seed, salt=0xD8C
        )
        self.t = 0
        self.seen_low, self.seen_high = math.inf, -math.inf  # the rewards observed in the warm-up
        self.low = self.width = None  # the bins, once fixed
        self.sums = np.zeros(self.K, dtype=np.float64)  # of the rewards observed in each bin
        self.counts = np.zeros(self.K, dtype=np.int64)
        self.fitted = False
        self.replaced = 0

    # -- bins ---------------------------------------------------------------------------------
    def bin_range(self) -> tuple[float, float]:
        """The bins' [low, high] from the given ends, the declared bound and the warm-up's rewards."""
        ends = []
        for i, pick in ((0, min), (1, max)):
            given = self.given[i]
            if given is not None:
                ends.append(float(given))
                continue
            candidates = [v for v in ((self.seen_low, self.seen_high)[i],) if math.isfinite(v)]
            if self.declared is not None:
                candidates.append(float(self.declared[i]))
            if not candidates:
                raise RuntimeError("drc: no reward range (no declared bound, none given, none observed)")
            ends.append(pick(candidates))
        low, high = ends
        if not low < high:
            low, high = min(low, high) - DEGENERATE_PAD, max(low, high) + DEGENERATE_PAD
        return low, high

    def fix_bins(self) -> None:
        low, high = self.bin_range()
        self.low, self.width = low, (high - low) / self.K
        for r in self.model.R[: self.model.w_size]:  # the warm-up's rewards enter the bins' means
            self._count(float(r))

    def bin_of(self, r: float) -> int:
        """The bin of reward r (the nearest edge bin outside the range)."""
        return min(max(int(math.floor((r - self.low) / self.width)), 0), self.K - 1)

    def bin_value(self, j: int) -> float:
        """The mean of the rewards observed in bin j (its centre while none was)."""
        if self.counts[j]:
            return float(self.sums[j] / self.counts[j])
        return self.low + (j + 0.5) * self.width

    def _count(self, r: float) -> None:
        j = self.bin_of(r)
        self.sums[j] += r
        self.counts[j] += 1

    # -- the classifier ----------------------------------------------------------------------
    @property
    def params(self) -> list:
        """The classifier's parameter tensors."""
        return self.model.params

    def features(self, obs, act) -> np.ndarray:
        """The classifier's input for (s, a) (``OnlineModel.features``)."""
        return self.model.features(obs, act)

    def logits(self, x: np.ndarray) -> np.ndarray:
        """The K logits of one input row."""
        return self.model.outputs(x)

    def loss(self, logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Cross-entropy on the observed bins y plus ``ORDINAL_WEIGHT`` x the expected bin distance."""
        ce = torch.nn.functional.cross_entropy(logits, y)
        k = torch.arange(self.K, dtype=logits.dtype)
        dist = (k[None, :] - y[:, None].to(logits.dtype)).abs() / (self.K - 1)
        return ce + ORDINAL_WEIGHT * (logits.softmax(dim=-1) * dist).sum(dim=-1).mean()

    def fit(self, steps: int) -> None:
        """``steps`` Adam steps on minibatches of the window, each reward as its bin."""

        def loss_of(logits: torch.Tensor, r: np.ndarray) -> torch.Tensor:
            y = np.clip(np.floor((r - self.low) / self.width), 0, self.K - 1).astype(np.int64)
            return self.loss(logits, torch.from_numpy(y))

        if self.model.fit(steps, BATCH, loss_of):
            self.fitted = True

    # -- the filter --------------------------------------------------------------------------
    def filter(self, obs, act, r_seen, obs2, terminated):
        self.t += 1
        x = self.features(obs, act)
        r_store = r_seen
        if self.low is None:  # the warm-up: observe only
            self.seen_low, self.seen_high = min(self.seen_low, r_seen), max(self.seen_high, r_seen)
        else:
            if self.fitted:
                j = int(np.argmax(self.logits(x)))
                if abs(self.bin_of(r_seen) - j) > self.tolerance:
                    r_store = self.bin_value(j)
                    self.replaced += 1
            self._count(r_seen)
        self.model.remember(x, r_seen)
        if self.low is None and self.t >= self.warmup:
            self.fix_bins()
            self.fit(FIRST_FIT_STEPS)
        elif self.low is not None and (self.t - self.warmup) % self.fit_every == 0:
            self.fit(FIT_STEPS)
        return r_store, True

    def summary(self) -> dict:
        out = {"defence_drc_bins": self.K, "defence_drc_tolerance": self.tolerance}
        if self.low is not None:
            out.update(defence_drc_low=self.low, defence_drc_high=self.low + self.K * self.width)
        return out

    def state(self) -> dict:
        """The classifier, its optimizer, the window, the bins and their means, and both generators."""
        return {
            "t": self.t,
            "fitted": self.fitted,
            "replaced": self.replaced,
            "seen": (self.seen_low, self.seen_high),
            "bins": (self.low, self.width),
            "sums": self.sums.copy(),
            "counts": self.counts.copy(),
            **self.model.state(),
        }

    def load_state(self, state: dict) -> None:
        self.t, self.fitted, self.replaced = int(state["t"]), bool(state["fitted"]), int(state["replaced"])
        self.seen_low, self.seen_high = (float(v) for v in state["seen"])
        self.low, self.width = state["bins"]
        self.sums[:], self.counts[:] = state["sums"], state["counts"]
        self.model.load_state(state)


def check(cfg, context: DefenceContext) -> None:
    """The range options: finite, ordered when both are given, and a range to start from."""
    for key in ("reward_low", "reward_high"):
        value = getattr(cfg, key)
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"--{key} {value}: must be a finite number (or none: the env's declared bound)")
    low, high = cfg.reward_low, cfg.reward_high
    if low is not None and high is not None and not low < high:
        raise ConfigError(f"--reward_low {low:g} must be below --reward_high {high:g}")
    if cfg.drc_warmup == 0 and cfg.env not in REWARD_BOUNDS and (low is None or high is None):
        raise ConfigError(
            f"--defence drc with --drc_warmup 0: {cfg.env} has no declared per-step reward range and "
            f"no warm-up observes one; pass --reward_low and --reward_high, or a warm-up"
        )


def build(cfg, parts) -> DRCFilter:
    return DRCFilter(
        parts.observation_space,
        parts.action_space,
        bins=cfg.drc_bins,
        low=cfg.reward_low,
        high=cfg.reward_high,
        declared=REWARD_BOUNDS.get(parts.context.env or cfg.env),
        warmup=cfg.drc_warmup,
        fit_every=cfg.drc_fit_every,
        lr=cfg.drc_lr,
        seed=parts.context.seed,
        tolerance=cfg.drc_tolerance,
    )


register_defence(
    DefenceEntry(
        name="drc",
        summary="store the most likely of K reward bins of an online classifier of (s, a) (a reward critic)",
        build=build,
        check=check,
        options=(
            "reward_low",
            "reward_high",
            "drc_bins",
            "drc_warmup",
            "drc_fit_every",
            "drc_lr",
            "drc_tolerance",
        ),
    )
)
