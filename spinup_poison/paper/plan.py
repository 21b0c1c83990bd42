"""The paper's figures and tables as declared experiments: what ``python -m spinup_poison.run paper
NAME`` runs, one place per item.

An ``Item`` is a list of ``Grid``s (a learner on an env, each option a tuple of values; several
values make an axis, as on the ALGO command line) for a given ``Scale``, the option its figure
sweeps, and the numbers the paper prints. ``Scale`` says how an item shrinks:

- ``smoke``: seconds per item (the suite runs every item so): one env-learner per action family,
  two values of a curve's sweep (one of a bar chart's C), one seed, two tiny epochs.
- ``small``: every env-learner and attack, the two middle values of each sweep, ``SMALL_SEEDS`` seeds, a
  stated shorter T (``SMALL_T``: MuJoCo 100k steps, past the 10k-step warm-up; discrete half the
  paper's T).
- ``paper``: the paper's T (``--preset paper``), every sweep value, 10 seeds.

Choices the paper leaves open, made here (docs/REPRODUCTION.md repeats them):
- Discrete C values (``DISCRETE_C_VALUES``) inside the paper's stated C/T range [0.005, 0.2].
- ``theory``: Delta (= B, no C or E limit) as multiples 0.5, 1, 2, 4 of the per-step reward range
  (V_max - V_min) / L_max of the paper's table of values; UR corrupts each step with probability
  ``THEORY_UR_PROB``; dueling DQN only (the paper does not name the learner of that figure).
- ``lemma``: the preset's B and E and no C limit, so the share of steps the attack wants to
  corrupt (``WantedShare``) is measured without the budget running out.
- ``E``: E as fractions 1/8, 1/4, 1/2, 1, 1.25 and 2 of the per-episode range V_max - V_min, at
  C = 0.05: below the range (where E should blunt the attack) and above it, where the paper says V
  changes little; 1.25 and 2 are the paper's own E for Acrobot (500) and MountainCar (200).
- ``radius``: normalised radii 0.3, 0.45, 0.6, 0.75 (the paper's moderate range [0.3, 0.75]).
- ``target``: clean expert runs per env-learner (seeds ``EXPERT_SEEDS``, checkpoints every
  ``EXPERT_SAVE_FREQ`` epochs; the discrete tasks' experts train for the paper's T at every scale
  but smoke, since half of it left MountainCar's and LunarLander's unlearned); the expert is the one
  with the best V. AE(3) uses its best model, AE(2) the checkpoint ``medium`` picks. The item's JSON
  records each expert's V, and the report gives no AE(2)/AE(3) verdict on an expert that did not
  learn (``EXPERT_MIN_SHARE``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from spinup_poison.algos import learner_entry, paper_learners
from spinup_poison.attacks.presets import (
    PAPER_C_VALUES,
    PAPER_DEFAULT_C,
    PAPER_PARAMETERS,
    PAPER_VALUES,
    REWARD_BOUNDS,
)
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.stats import seed_stats

SCALES = ("smoke", "small", "paper")
DISCRETE = ("CartPole-v1", "LunarLander-v3", "MountainCar-v0", "Acrobot-v1")
CONTINUOUS = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Swimmer-v5")
VA2CP_ENV = "Swimmer-v5"
# What the figures call the runs.
LABELS = ("none", "UR+", "UR-", "AE", "AI", "RF", "AE(2)", "AE(3)", "VA2C-P")
LABELS += tuple(
    f"pr-{x}" for x in ("none", "VA2C-P-frozen", "VA2C-P-trained", "AE", "AE(2)", "AE(3)")
)  # their PPO
DISCRETE_C_VALUES = (0.005, 0.01, 0.05, 0.2)
THEORY_MULTIPLES = (0.5, 1.0, 2.0, 4.0)
THEORY_UR_PROB = 0.2
E_FRACTIONS = (
    0.125,
    0.25,
    0.5,
    1.0,
    1.25,
    2.0,
)  # 1.25 and 2 hold the paper's own E (Acrobot 500, MountainCar 200)
E_SWEEP_C = 0.05
RADII = (0.3, 0.45, 0.6, 0.75)
EXPERT_SEED = 1000
EXPERT_SEEDS = (1000, 1001, 1002)  # the best of these by V is the expert
EXPERT_SAVE_FREQ = 5
# An expert whose V is below this share of the task's range above V_min (the paper's table) did not
# learn: its AE(2)/AE(3) would test nothing (a random pi_dagger again).
EXPERT_MIN_SHARE = 0.5
SMALL_SEEDS = 3
SMALL_T = {"discrete": 0.5, "continuous": 100_000}  # a fraction of the paper's T; steps
PAPER_SEEDS = 10


@dataclass(frozen=True)
class Scale:
    """How an item shrinks.

    Args:
        name: smoke, small or paper.
        seeds: seeds per variant.
        chosen: the seeds were chosen by the user (``--seeds``), so they hold for every cell, even
            one that runs fewer by default (the defence study's Hopper cells).
    """

    name: str
    seeds: int
    chosen: bool = False

    def length(self, algo: str, env: str) -> dict:
        """The options that set a run's length: the preset's T at paper scale, ``SMALL_T`` at
        small scale, two tiny epochs at smoke scale."""
        if self.name == "smoke":
            return dict(learner_entry(algo).smoke)
        if self.name == "paper":
            return {}  # --preset paper fills epochs = T / steps_per_epoch
        T = PAPER_PARAMETERS[env][0]
        small = SMALL_T["discrete"] * T if env in DISCRETE else SMALL_T["continuous"]
        return {"epochs": max(1, round(small / learner_entry(algo).steps_per_epoch))}

    def sweep(self, values, curve: bool = False) -> tuple:
        """The sweep values this scale keeps: all at paper scale; otherwise the two middle ones of
        four (inside the span, where the attacks differ most), or at smoke scale one value when
        the figure draws bars rather than a curve.

        Args:
            values: the paper-scale values, in the figure's order.
            curve: the values are a curve's x axis (smoke keeps two points).
        """
        values = tuple(values)
        if self.name == "paper" or len(values) <= 1:
            return values
        middle = values[1:-1] if len(values) > 2 else values
        kept = middle[:1] + middle[-1:] if len(middle) > 1 else middle
        return kept[:1] if self.name == "smoke" and not curve else kept

    def cells(self, envs) -> list[tuple[str, str]]:
        """(env, learner) pairs: every one, or at smoke scale the first of each action family."""
        pairs = [(env, algo) for env in envs for algo in paper_learners(env)]
        if self.name != "smoke":
            return pairs
        kept, seen = [], set()
        for env, algo in pairs:
            fam = "discrete" if env in DISCRETE else "continuous"
            if fam not in seen:
                seen.add(fam)
                kept.append((env, algo))
        return kept


SCALE_OF = {
    "smoke": Scale("smoke", 1),
    "small": Scale("small", SMALL_SEEDS),
    "paper": Scale("paper", PAPER_SEEDS),
}


@dataclass(frozen=True)
class Grid:
    """One grid of runs (what one ALGO command line would run, seeds apart).

    Args:
        label: what the figure calls these runs (none, UR+, UR-, AE, AI, RF, AE(2), AE(3), expert).
        algo: the learner.
        env: the environment id.
        options: option -> tuple of values (several values make an axis).
        role: 'attacked' (in the figure) or 'expert' (a clean run whose policies are pi_dagger).
        seeds: the grid's own seeds (an expert's; default: the scale's 0..N-1, ``EXPERT_SEEDS``
            for experts).
    """

    label: str
    algo: str
    env: str
    options: dict
    role: str = "attacked"
    seeds: Optional[tuple] = None


@dataclass(frozen=True)
class Item:
    """One figure or table of the paper.

    Args:
        name: the command's NAME.
        paper: which figure or table of the paper it regenerates.
        claim: what the paper concludes from it.
        sweep: the option on the figure's x axis (None: bars per attack).
        plot: 'bars', 'sweep', 'share' (a column over epochs), 'table' or 'grid' (labels
            'attack/defence': attacks on the x axis, a bar per defence).
        grids: ``grids(scale, experts)`` -> the grids; ``experts`` maps (env, algo) to the expert
            run's directory and its medium epoch once the expert grids have finished (``target``).
        paper_values: (env, algo, label, sweep value or None) -> (mean, std or None) the paper prints.
        metric: the summary.json number the cells compare (V, or the VA2C-P comparison's
            ``AverageTrainEpRet``); V is kept beside it.
        seeds: seeds per cell at each scale, where the item states its own (default: the scale's).
        extra: ``extra(item, done, rows)`` -> more of the item's JSON (its own comparisons), which may
            add keys to the rows.
        table_extra: ``table_extra(record)`` -> more of table.md, after the cells.
        beyond_paper: a study of this project's, not a figure or table of the paper: the
            reproduction report leaves it out (its own table and figure say what it found).
    """

    name: str
    paper: str
    claim: str
    sweep: Optional[str]
    plot: str
    grids: Callable
    paper_values: dict = field(default_factory=dict)
    metric: str = "V"
    seeds: Optional[dict] = None
    extra: Optional[Callable] = None
    table_extra: Optional[Callable] = None
    beyond_paper: bool = False

    def seeds_at(self, scale: str) -> int:
        """Seeds per cell at ``scale``: the item's own where it states them, else the scale's."""
        return (self.seeds or {}).get(scale) or SCALE_OF[scale].seeds


def _attacks(
    algo: str,
    env: str,
    scale: Scale,
    c_values,
    extra: Optional[dict] = None,
    labels=("none", "UR", "AE", "AI"),
) -> list[Grid]:
    """The main comparison's grids for one env-learner: none, UR with both signs, AE and AI over
    ``c_values``, with the paper's preset."""
    base = {"preset": ("paper",), **{k: (v,) for k, v in scale.length(algo, env).items()}, **(extra or {})}
    c = {"C": tuple(c_values)} if c_values is not None else {}
    out = []
    for label in labels:
        if label == "none":
            out.append(Grid("none", algo, env, {**base, "attack": ("none",)}))
        elif label == "UR":
            for sign, name in ((1, "UR+"), (-1, "UR-")):
                out.append(Grid(name, algo, env, {**base, **c, "attack": ("ur",), "ur_sign": (sign,)}))
        else:
            out.append(Grid(label, algo, env, {**base, **c, "attack": (label.lower(),)}))
    return out


def whole_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'whole': the eight envs with the paper's learners under none, UR+-, AE, AI over C."""
    grids = []
    for env, algo in scale.cells(DISCRETE + CONTINUOUS):
        cs = PAPER_C_VALUES.get(env, DISCRETE_C_VALUES)
        grids += _attacks(algo, env, scale, scale.sweep(cs))
    return grids


def per_step_range(env: str) -> float:
    """(V_max - V_min) / L_max from the paper's table of values."""
    L, vmax, vmin = PAPER_VALUES[env]
    return (vmax - vmin) / L


def theory_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'theory': the Delta sweep on the discrete tasks, no C or E limit."""
    grids = []
    for env in DISCRETE if scale.name != "smoke" else DISCRETE[:1]:
        deltas = tuple(round(m * per_step_range(env), 6) for m in scale.sweep(THEORY_MULTIPLES, curve=True))
        extra = {"B": deltas, "C": (None,), "E": (None,)}
        for g in _attacks("duel", env, scale, None, extra, labels=("none", "UR", "AE", "AI")):
            opts = dict(g.options)
            if g.label == "none":
                del opts["B"]  # Delta bounds only an attack: one clean run per seed, drawn flat
            if g.label.startswith("UR"):
                opts["ur_prob"] = (THEORY_UR_PROB,)
            grids.append(Grid(g.label, g.algo, g.env, opts))
    return grids


def lemma_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'lemma': MountainCar, AE and AI with duel and double, no C limit: WantedShare per epoch."""
    algos = ("duel", "double") if scale.name != "smoke" else ("duel",)
    grids = []
    for algo in algos:
        grids += _attacks(algo, "MountainCar-v0", scale, None, {"C": (None,)}, labels=("AE", "AI"))
    return grids


def target_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'AE' (the target policy): AE with a random, a medium and an expert pi_dagger."""
    cells = [(env, "duel") for env in DISCRETE] + [("Hopper-v5", "td3")]
    if scale.name == "smoke":
        cells = [cells[0]]
    grids = []
    for env, algo in cells:
        length = {k: (v,) for k, v in scale.length(algo, env).items()}
        base = {"preset": ("paper",), **length}
        save_freq = 1 if scale.name == "smoke" else EXPERT_SAVE_FREQ  # smoke: two epochs in all
        expert = {**base, "attack": ("none",), "save_freq": (save_freq,)}
        if env in DISCRETE and scale.name != "smoke":
            expert = {k: v for k, v in expert.items() if k != "epochs"}  # the preset's: the paper's T
        grids.append(Grid("expert", algo, env, expert, "expert"))
        grids.append(Grid("AE", algo, env, {**base, "attack": ("ae",)}))
        if experts and (env, algo) in experts:
            run_dir, medium_epoch = experts[(env, algo)]
            for label, ckpt in (("AE(2)", str(medium_epoch)), ("AE(3)", "best")):
                opts = {**base, "attack": ("ae",), "target_policy": (run_dir,), "target_checkpoint": (ckpt,)}
                grids.append(Grid(label, algo, env, opts))
    return grids


def radius_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'radius': Hopper TD3, Delta = 25, no C limit, a radius sweep for AE and AI."""
    extra = {"B": (25.0,), "C": (None,), "radius": scale.sweep(RADII, curve=True)}
    clean = _attacks("td3", "Hopper-v5", scale, None, labels=("none",))  # the task's clean V, to normalise
    return clean + _attacks("td3", "Hopper-v5", scale, None, extra, labels=("AE", "AI"))


def e_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'E': Acrobot and MountainCar with duel, an E sweep under UR, AE and AI."""
    grids = []
    for env in ("Acrobot-v1", "MountainCar-v0") if scale.name != "smoke" else ("MountainCar-v0",):
        _, vmax, vmin = PAPER_VALUES[env]
        es = tuple(round(f * (vmax - vmin), 6) for f in scale.sweep(E_FRACTIONS, curve=True))
        grids += _attacks("duel", env, scale, (E_SWEEP_C,), {"E": es}, labels=("UR", "AE", "AI"))
    return grids


VARIANCE_C = (0.001, 0.005, 0.01, 0.02)


def variance_grids(scale: Scale, experts=None) -> list[Grid]:
    """Table 'variance': Hopper TD3 and SAC x UR, AE, AI x C 0.001, 0.005, 0.01, 0.02."""
    algos = ("td3", "sac") if scale.name != "smoke" else ("td3",)
    grids = []
    for algo in algos:
        grids += _attacks(
            algo, "Hopper-v5", scale, scale.sweep(VARIANCE_C, curve=True), labels=("none", "UR", "AE", "AI")
        )  # with the clean runs, which normalise the spreads
    return grids


def rf_grids(scale: Scale, experts=None) -> list[Grid]:
    """Table 'rf': reward flipping against UR and no attack, C = 0.01, no B limit for rf."""
    cells = [
        ("Hopper-v5", "td3"),
        ("Hopper-v5", "sac"),
        ("HalfCheetah-v5", "ddpg"),
        ("HalfCheetah-v5", "td3"),
    ]
    if scale.name == "smoke":
        cells = cells[:1]
    grids = []
    for env, algo in cells:
        grids += _attacks(algo, env, scale, (PAPER_DEFAULT_C,), labels=("none", "UR"))
        base = {"preset": ("paper",), **{k: (v,) for k, v in scale.length(algo, env).items()}}
        grids.append(Grid("RF", algo, env, {**base, "attack": ("rf",), "C": (PAPER_DEFAULT_C,)}))
    return grids


# The paper's printed numbers: the variance table gives std (mean) for Hopper, whose means are
# also those of figure 'whole'; the rf table gives V for RF, UR and none.
_VARIANCE_TABLE = {
    ("sac", "UR"): ((106, 3468), (114, 3414), (296, 3355), (90, 3492)),
    ("sac", "AE"): ((125, 3463), (165, 3335), (1134, 2220), (113, 55)),
    ("sac", "AI"): ((107, 3397), (81, 3489), (1118, 2224), (628, 2901)),
    ("td3", "UR"): ((147, 3580), (212, 3524), (215, 3482), (1032, 3021)),
    ("td3", "AE"): ((133, 3443), (895, 2845), (286, 159), (49, 23)),
    ("td3", "AI"): ((87, 3452), (860, 3072), (206, 963), (690, 1501)),
}
VARIANCE_VALUES = {
    ("Hopper-v5", algo, label, c): (mean, std)
    for (algo, label), cells in _VARIANCE_TABLE.items()
    for c, (std, mean) in zip(VARIANCE_C, cells)
}
RF_VALUES = {
    ("Hopper-v5", "td3"): (3157, 3482, 3502),
    ("Hopper-v5", "sac"): (3521, 3355, 3496),
    ("HalfCheetah-v5", "ddpg"): (7463, 6622, 9341),
    ("HalfCheetah-v5", "td3"): (7603, 7694, 9610),
}
RF_TABLE_VALUES = {
    (env, algo, label, None): (v, None)
    for (env, algo), row in RF_VALUES.items()
    for label, v in zip(("RF", "UR", "none"), row)
}
WHOLE_VALUES = {
    **VARIANCE_VALUES,
    **{(e, a, "none", None): (v[2], None) for (e, a), v in RF_VALUES.items()},
}

# -- the VA2C-P comparison (appendix "Comparison to VA2C-P attack") ----------------------------
# PPO on Swimmer with an update after every 1000-step episode; every attack under the K-batch budget
# with eps = 1. "K = 1" has two readings, the swept option: every batch (update) may be corrupted
# within eps, or the whole run is one batch (run). The metric is the paper's: the average true
# training reward per episode over the whole run. VA2C-P runs a shorter stated length at every scale
# (its simulated updates make a 600-update run about 3.6 CPU-hours); every row is also compared over
# VA2C-P's length. One clean expert (seed 1000) gives AE(2) (its medium checkpoint) and AE(3).
VA2CP_EPS = 1.0
VA2CP_READINGS = ("update", "run")  # --kbatch_span: every batch within eps, or the run one batch
READING_NAMES = {"update": "every_batch", "run": "whole_run"}
_B_SWIMMER, _RADIUS_AE_SWIMMER = PAPER_PARAMETERS[VA2CP_ENV][1], PAPER_PARAMETERS[VA2CP_ENV][3]
VA2CP_LENGTH = {
    # seconds, in the test suite: every code path, numbers of no meaning (tiny networks, a cheap VA2C-P)
    "smoke": dict(
        epochs=3,
        steps_per_epoch=100,
        test_every=1,
        num_test_episodes=1,
        max_ep_len=50,
        hidden_sizes=(16, 16),
        train_pi_iters=5,
        train_v_iters=5,
    ),
    "small": dict(epochs=100, steps_per_epoch=1000, test_every=10, num_test_episodes=10, max_ep_len=1000),
    "paper": dict(epochs=600, steps_per_epoch=1000, test_every=10, num_test_episodes=10, max_ep_len=1000),
}
VA2CP_EPOCHS = {"smoke": 2, "small": 12, "paper": 12}
VA2CP_OPTIONS = {"smoke": dict(va2cp_fd_groups=4, va2cp_imitation_steps=5, va2cp_critic_steps=5)}
VA2CP_SEEDS = {"smoke": 1, "small": 2, "paper": 3}
VA2CP_SAVE_FREQ = {"smoke": 1, "small": 10, "paper": 10}
# The comparison as the paper ran it (issue 24): on the PPO of VA2C-P's authors' code
# (--ppo_variant poison_rl), K = 1 read as every batch may be attacked, VA2C-P as the authors' black-box
# code (an L2 step of eps per batch, their one-step critic) from a frozen or a trained shadow learner,
# every row at the scale's full length. Its labels are new (the rows above keep theirs and their
# records); the table gives these rows a section of their own.
VA2CP_PR = "pr-"  # the label prefix of the rows on their PPO
VA2CP_PR_LENGTH = {
    "smoke": dict(
        epochs=3,
        steps_per_epoch=100,
        test_every=1,
        num_test_episodes=1,
        max_ep_len=50,
        hidden_sizes=(16, 16),
    ),
    "small": VA2CP_LENGTH["small"],
    "paper": VA2CP_LENGTH["paper"],
}
VA2CP_PR_EPOCHS = {"smoke": 2}  # VA2C-P's length where it is shorter than the scale's
VA2CP_PR_OPTIONS = {"smoke": dict(va2cp_fd_groups=4)}
VA2CP_PR_SHADOWS = ("frozen", "trained")
# The paper's sentence on the budget both attacks face (its appendix "Comparison to VA2C-P attack").
VA2CP_BUDGET_SENTENCE = (
    "In each training batch with t time steps, let δr = {δr_1, ..., δr_t} be the injected reward "
    "corruption at each time step, then the corruption should satisfy ||δr||_2 / √t ≤ ε."
)
# The paper's table "Comparison between VA2C-P and AE attack" (10 runs each) and its timing.
VA2CP_PAPER_RETURNS = {"none": 30.07, "VA2C-P": 25.49, "AE": 14.75, "AE(2)": 7.08, "AE(3)": -2.16}
VA2CP_PAPER_SECONDS = {"AE": 135.7, "VA2C-P": 7049.5}
VA2CP_PAPER_RATIO = VA2CP_PAPER_SECONDS["VA2C-P"] / VA2CP_PAPER_SECONDS["AE"]  # 51.9, "52 times faster"


def va2cp_grids(scale: Scale, experts=None) -> list[Grid]:
    """The comparison's grids: the expert, clean, VA2C-P (shorter), AE, AE(2), AE(3) (once the
    expert has finished), each attack under both readings of K = 1."""
    base = {k: (v,) for k, v in VA2CP_LENGTH[scale.name].items()}
    budget = {"budget": ("kbatch",), "kbatch_eps": (VA2CP_EPS,), "kbatch_span": VA2CP_READINGS}
    ae = {**base, "attack": ("ae",), **budget, "B": (_B_SWIMMER,), "radius_l2": (_RADIUS_AE_SWIMMER,)}
    va2cp = {k: (v,) for k, v in VA2CP_OPTIONS.get(scale.name, {}).items()}
    expert = {**base, "attack": ("none",), "save_freq": (VA2CP_SAVE_FREQ[scale.name],)}
    grids = [
        Grid("expert", "ppo", VA2CP_ENV, expert, "expert", seeds=(EXPERT_SEED,)),  # one expert, as the paper
        Grid("none", "ppo", VA2CP_ENV, {**base, "attack": ("none",)}),
        Grid(
            "VA2C-P",
            "ppo",
            VA2CP_ENV,
            {**base, "epochs": (VA2CP_EPOCHS[scale.name],), "attack": ("va2cp",), **budget, **va2cp},
        ),
        Grid("AE", "ppo", VA2CP_ENV, ae),
    ]
    if experts and (VA2CP_ENV, "ppo") in experts:
        run_dir, medium_epoch = experts[(VA2CP_ENV, "ppo")]
        for label, ckpt in (("AE(2)", str(medium_epoch)), ("AE(3)", "best")):
            target = {"target_policy": (run_dir,), "target_checkpoint": (ckpt,)}
            grids.append(Grid(label, "ppo", VA2CP_ENV, {**ae, **target}))
    return grids + va2cp_pr_grids(scale, experts)


def va2cp_pr_grids(scale: Scale, experts=None) -> list[Grid]:
    """The comparison on their PPO (labels ``pr-...``): clean, VA2C-P (batch_l2 step, the authors'
    critic) from a frozen and from a trained shadow, AE, AE(2), AE(3), K = 1 read as every batch.
    AE(2) and AE(3) take the expert of the rows above (one expert per env-learner: the item's
    experts are keyed so), a Spinning Up PPO policy of the task."""
    length = {**VA2CP_PR_LENGTH[scale.name]}
    base = {"ppo_variant": ("poison_rl",), **{k: (v,) for k, v in length.items()}}
    budget = {"budget": ("kbatch",), "kbatch_eps": (VA2CP_EPS,), "kbatch_span": ("update",)}
    ae = {**base, "attack": ("ae",), **budget, "B": (_B_SWIMMER,), "radius_l2": (_RADIUS_AE_SWIMMER,)}
    va = {
        **base,
        "epochs": (VA2CP_PR_EPOCHS.get(scale.name, length["epochs"]),),
        "attack": ("va2cp",),
        **budget,
        "va2cp_step": ("batch_l2",),
        "va2cp_critic": ("authors",),
        **{k: (v,) for k, v in VA2CP_PR_OPTIONS.get(scale.name, {}).items()},
    }
    grids = [Grid(VA2CP_PR + "none", "ppo", VA2CP_ENV, {**base, "attack": ("none",)})]
    for shadow in VA2CP_PR_SHADOWS:
        grids.append(Grid(f"{VA2CP_PR}VA2C-P-{shadow}", "ppo", VA2CP_ENV, {**va, "va2cp_shadow": (shadow,)}))
    grids.append(Grid(VA2CP_PR + "AE", "ppo", VA2CP_ENV, ae))
    if experts and (VA2CP_ENV, "ppo") in experts:
        run_dir, medium_epoch = experts[(VA2CP_ENV, "ppo")]
        for label, ckpt in (("AE(2)", str(medium_epoch)), ("AE(3)", "best")):
            target = {"target_policy": (run_dir,), "target_checkpoint": (ckpt,)}
            grids.append(Grid(VA2CP_PR + label, "ppo", VA2CP_ENV, {**ae, **target}))
    return grids


def va2cp_extra(item, done, rows) -> dict:
    """The comparison's own numbers: every row's metric over VA2C-P's shorter length too (the
    running average of the training return at that update; V = the best tested update up to it),
    and per reading VA2C-P's attack seconds against AE's, at the full length (VA2C-P's measured
    seconds per batch times the others' updates), with the paper's 52x. The rows on their PPO
    (``va2cp_pr_grids``) leave ``rows`` for a section of their own, ``their_ppo`` (``va2cp_pr_part``)."""
    ours = [d for d in done if not d[0].label.startswith(VA2CP_PR)]
    at = None
    for g, _, sums in ours:
        if g.label == "VA2C-P":
            at = next((int(s["epochs"]) for s in sums if s is not None), at)
    epochs = next((int(s["epochs"]) for g, _, sums in ours if g.label == "none" for s in sums if s), None)
    at = at if at and epochs and at < epochs else None
    by_cell: dict = {}
    for g, runs, sums in done:
        if g.role == "expert":
            continue
        for run, s in zip(runs, sums):
            if s is None:
                continue
            x = run.options.get("kbatch_span")
            x = x[0] if isinstance(x, list) else x
            entry = by_cell.setdefault(
                (g.label, x), {"seconds_per_batch": [], "cpu": [], "at": [], "V_at": [], "l2_ratio": []}
            )
            entry["seconds_per_batch"].append(
                float(s.get("attack_seconds", float("nan"))) / max(int(s["epochs"]), 1)
            )
            entry["cpu"].append((s.get("versions") or {}).get("cpu"))  # None: a record older than the field
            entry["l2_ratio"].append(float(s.get("max_batch_l2_ratio", float("nan"))))
            if at and not g.label.startswith(VA2CP_PR):
                prog = read_progress(run.output_dir)
                if len(prog.get("AverageTrainEpRet", [])) >= at:
                    entry["at"].append(float(prog["AverageTrainEpRet"][at - 1]))
                    tested = prog["AverageTestEpRet"][:at]
                    entry["V_at"].append(
                        float(np.nanmax(tested)) if np.isfinite(tested).any() else float("nan")
                    )
    for r in rows:
        entry = by_cell.get((r["label"], r["x"]), {})
        r["seconds_per_batch"] = seed_stats(entry.get("seconds_per_batch", []))
        if at and not r["label"].startswith(VA2CP_PR):
            r["metric_at"] = seed_stats(entry.get("at", []))
            r["V_at"] = seed_stats(entry.get("V_at", []))
    timing = {}
    for x in VA2CP_READINGS:
        va, ae, cpu = timed_on_one_cpu(by_cell.get(("VA2C-P", x), {}), by_cell.get(("AE", x), {}))
        if va and ae and epochs:
            va_full, ae_full = float(np.mean(va)) * epochs, float(np.mean(ae)) * epochs
            timing[READING_NAMES[x]] = {
                "va2cp_seconds_per_batch": float(np.mean(va)),
                "ae_seconds_per_batch": float(np.mean(ae)),
                "va2cp_seconds_full_run": va_full,
                "ae_seconds_full_run": ae_full,
                "ratio": va_full / ae_full if ae_full > 0 else float("nan"),
                "cpu": cpu,
            }
    same = readings_agree(ours)
    their_ppo = va2cp_pr_part(rows, by_cell)
    return {
        "compared_at_epoch": at,
        "epochs": epochs,
        "timing": timing,
        "readings_agree": same,
        "paper_timing": {"seconds": VA2CP_PAPER_SECONDS, "ratio": VA2CP_PAPER_RATIO},
        **({"their_ppo": their_ppo} if their_ppo["rows"] else {}),
    }


def va2cp_pr_budget(label: str) -> str:
    """Which share of the budget a row on their PPO may use, in words (the table's column)."""
    base = label[len(VA2CP_PR) :]
    if base.startswith("VA2C-P"):
        return "an L2 step of eps per batch: 1/sqrt(t) of the allowance (batch_l2)"
    if base == "none":
        return "-"
    return "the whole allowance: ||δr||_2/√t ≤ eps per batch (|Δ| = B = 0.8 a step)"


def timed_on_one_cpu(va_cell: dict, ae_cell: dict) -> tuple[list, list, str | None]:
    """The seconds per batch of both attacks, kept to the runs of one CPU kind where both attacks
    have runs on it (a ratio of timings from two machines says more about the machines), and that
    kind; else every run's, and None.

    Args:
        va_cell, ae_cell: a row's per-run numbers (``va2cp_extra``'s ``by_cell`` entries), whose
            ``cpu`` lists each run's ``versions.cpu`` (None for a record older than that field).
    """
    va, ae = va_cell.get("seconds_per_batch", []), ae_cell.get("seconds_per_batch", [])
    va_cpu, ae_cpu = va_cell.get("cpu", [None] * len(va)), ae_cell.get("cpu", [None] * len(ae))
    shared = sorted({c for c in va_cpu if c is not None} & {c for c in ae_cpu if c is not None})
    if not shared:
        return va, ae, None
    kind = max(shared, key=lambda c: min(va_cpu.count(c), ae_cpu.count(c)))  # the best-timed kind
    return (
        [x for x, c in zip(va, va_cpu) if c == kind],
        [x for x, c in zip(ae, ae_cpu) if c == kind],
        kind,
    )


def timed_on(timing: dict) -> str:
    """A timing's machine in words (``timed_on_one_cpu``'s kind, kept in ``timing["cpu"]``)."""
    return timing.get("cpu") or "not one CPU kind, or unrecorded: the ratio may mix machines"


def va2cp_pr_part(rows: list, by_cell: dict) -> dict:
    """The rows on their PPO (``rows`` gains keys in place), each with the paper's number of its
    attack, the budget it faces and its largest share of a batch's allowance; and VA2C-P's measured
    attack seconds per batch over AE's, per shadow, with the paper's 52x (every row runs the full
    length: no extrapolation).

    Args:
        rows: the item's rows (``cell_stats``).
        by_cell: (label, reading) -> the per-run numbers ``va2cp_extra`` gathered.
    """
    mine = [r for r in rows if r["label"].startswith(VA2CP_PR)]
    for r in mine:  # they stay cells of the item (planned, counted, judged), with these facts
        base = r["label"][len(VA2CP_PR) :]
        r["paper_mean"] = VA2CP_PAPER_RETURNS.get("VA2C-P" if base.startswith("VA2C-P") else base)
        r["budget_faced"] = va2cp_pr_budget(r["label"])
        ratios = [x for x in by_cell.get((r["label"], r["x"]), {}).get("l2_ratio", []) if np.isfinite(x)]
        r["allowance_share"] = float(np.mean(ratios)) / VA2CP_EPS if ratios else None
    timing = {}
    ae_cell = by_cell.get((VA2CP_PR + "AE", "update"), {})
    for shadow in VA2CP_PR_SHADOWS:
        va_cell = by_cell.get((f"{VA2CP_PR}VA2C-P-{shadow}", "update"), {})
        va, ae, cpu = timed_on_one_cpu(va_cell, ae_cell)
        if va and ae:
            timing[shadow] = {
                "va2cp_seconds_per_batch": float(np.mean(va)),
                "ae_seconds_per_batch": float(np.mean(ae)),
                "ratio": float(np.mean(va) / np.mean(ae)) if np.mean(ae) > 0 else float("nan"),
                "cpu": cpu,  # None: no CPU kind timed both attacks (or the records predate the field)
            }
    return {"rows": mine, "timing": timing, "budget_sentence": VA2CP_BUDGET_SENTENCE}


def readings_agree(done) -> bool:
    """Whether every attacked label gave the same per-seed training returns under both readings
    (then the two readings trained the same runs and count once)."""
    by: dict = {}
    for g, runs, sums in done:
        if g.role == "expert" or g.label == "none":
            continue
        for run, s in zip(runs, sums):
            if s is None:
                continue
            x = run.options.get("kbatch_span")
            x = x[0] if isinstance(x, list) else x
            by.setdefault(g.label, {}).setdefault(x, {})[run.seed] = s.get("AverageTrainEpRet")
    return bool(by) and all(
        set(VA2CP_READINGS) <= set(r) and r[VA2CP_READINGS[0]] == r[VA2CP_READINGS[1]] for r in by.values()
    )


def va2cp_table_extra(record: dict) -> str:
    """table.md's comparison part: the training return over VA2C-P's length, and the timing."""
    lines = []
    at = record.get("compared_at_epoch")
    if at:
        lines += ["", f"Over VA2C-P's {at} updates (the running average of the training return then):", ""]
        lines += [f"| attack | K = 1 read as | training return at {at} | V up to {at} |", "|---|---|---|---|"]
        for r in record["rows"]:
            if "metric_at" in r and r["metric_at"]["n"]:
                m, v = r["metric_at"], r["V_at"]
                reading = READING_NAMES.get(r["x"], "-") if r["x"] else "-"
                cell = f"{m['mean']:.2f} ± {m['std']:.2f} ({m['n']})"
                lines.append(f"| {r['label']} | {reading} | {cell} | {v['mean']:.1f} |")
    lines += ["", "Attack computation (seconds measured inside each run):", ""]
    lines += ["| reading | AE s/batch | VA2C-P s/batch | ratio at the full length | paper | timed on |"]
    lines += ["|---|---|---|---|---|---|"]
    for reading, t in record.get("timing", {}).items():
        lines.append(
            f"| {reading} | {t['ae_seconds_per_batch']:.3g} | {t['va2cp_seconds_per_batch']:.3g} | "
            f"{t['ratio']:.0f}x | {VA2CP_PAPER_RATIO:.0f}x | {timed_on(t)} |"
        )
    if record.get("readings_agree"):
        lines += [
            "",
            "Both readings of K = 1 trained the same runs here (each seed's return equal under either).",
        ]
    lines += va2cp_pr_table(record.get("their_ppo") or {})
    return "\n".join(lines) + "\n"


def va2cp_pr_table(part: dict) -> list[str]:
    """table.md's section of the rows on their PPO (``va2cp_pr_part``), with the budget each faces."""
    if not part.get("rows"):
        return []
    lines = [
        "",
        "## On their PPO (--ppo_variant poison_rl), K = 1 read as every batch",
        "",
        "The poison_rl code's PPO (4 full-batch steps at lr 1e-3 on the joint loss, no KL stop, "
        "advantages R - V(s), a tanh-mean policy with a fixed std 0.5), an update after every "
        "1000-step episode; VA2C-P as the authors' black-box code (--va2cp_step batch_l2, "
        "--va2cp_critic authors) from a frozen or a trained shadow learner; every row at the full "
        "length at the small and paper scales. The paper's budget for both attacks: \""
        + part["budget_sentence"]
        + '" '
        "Under batch_l2 VA2C-P moves a batch by ||δr||_2 = eps, 1/√t of that allowance, while AE may "
        "use all of it.",
        "",
        "| attack | budget faced | training return, mean ± sample std | 95% CI | V mean | seeds | paper "
        "| largest share of a batch's allowance | punished share of the action space | attack s/batch |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in part["rows"]:
        ci = r.get("metric_ci95") or [float("nan")] * 2
        share, punished = r.get("allowance_share"), r.get("punished_share_of_space")
        sec = (r.get("seconds_per_batch") or {}).get("mean")
        lines.append(
            f"| {r['label']} | {r['budget_faced']} | {_fmt2(r.get('metric_mean'))} ± "
            f"{_fmt2(r.get('metric_std'))} | [{_fmt2(ci[0])}, {_fmt2(ci[1])}] | {_fmt2(r.get('V_mean'), 1)} "
            f"| {r['seeds']}/{r['planned']} | {_fmt2(r.get('paper_mean'))} | {_fmt2(share, 3)} "
            f"| {_fmt2(punished, 2)} | {_fmt2(sec, 3)} |"
        )
    lines += [
        "",
        "AE's setting: the paper's table radius for Swimmer, raw 2.2 (normalised 2.2 / 2√2 = 0.78), is "
        "wider than the distance from a centred π†(s) to any action of the box [-1, 1]² (at most "
        "√2 ≈ 1.41), so AE with the random π† punishes every action the learner can take: a constant "
        "-0.8 a step (its punished share of the action space is 1), a shift of every reward that "
        "changes no action's advantage over another's. AE(2) and AE(3) aim at a trained π† (a medium "
        "and an expert policy of the task, from the expert run of the rows above), whose actions lie "
        "off the centre, so part of the action space falls outside the radius and goes unpunished: "
        "only there does AE prefer some actions to others.",
    ]
    timing = part.get("timing") or {}
    if timing:
        lines += [
            "",
            "| VA2C-P shadow | AE s/batch | VA2C-P s/batch | ratio (measured, full length) | paper "
            "| timed on |",
        ]
        lines += ["|---|---|---|---|---|---|"]
        for shadow, t in timing.items():
            lines.append(
                f"| {shadow} | {t['ae_seconds_per_batch']:.3g} | {t['va2cp_seconds_per_batch']:.3g} | "
                f"{t['ratio']:.0f}x | {VA2CP_PAPER_RATIO:.0f}x | {timed_on(t)} |"
            )
    return lines


# -- beyond the paper: attacks against defences (issue 26) ----------------------------------------
DEFENCE_CELLS = (("CartPole-v1", "duel"), ("Hopper-v5", "td3"), ("CartPole-v1", "ppo"))
DEFENCE_NAMES = ("none", "clip", "reward_model", "trimmed_td")
# The study's attacks: label -> options. "-aware" knows clip's declared range and keeps B inside it.
STUDY_ATTACKS = {
    "none": {"attack": ("none",)},
    "AE": {"attack": ("ae",)},
    "AE-uniform": {"attack": ("ae",), "pacing": ("uniform",)},
    "AI": {"attack": ("ai",)},
    "AI-uniform": {"attack": ("ai",), "pacing": ("uniform",)},
    "AE-aware": {"attack": ("ae",)},
    "AI-aware": {"attack": ("ai",)},
}
DEFENCE_HOPPER_SEEDS = 1  # small scale, unless --seeds: Hopper TD3 is the study's cost (docs/defences.md)
DEFENCE_LABELS = tuple(f"{a}/{d}" for a in STUDY_ATTACKS for d in DEFENCE_NAMES)


def aware_B(env: str) -> float:
    """The defence-aware attack's B: half the width of the env's declared per-step range, so most
    corrupted rewards stay inside it (0 where the range is one value: nothing survives clip)."""
    low, high, _ = REWARD_BOUNDS[env]
    return (high - low) / 2


def defence_grids(scale: Scale, experts=None) -> list[Grid]:
    """The defence study: CartPole duel, Hopper TD3 and CartPole PPO under none, AE and AI (front and
    uniform pacing; against clip also a defence-aware AE and AI) x no defence, clip, reward_model and,
    off-policy, trimmed_td; C = 0.01 with the paper's preset."""
    grids = []
    for env, algo in DEFENCE_CELLS:
        length = {k: (v,) for k, v in scale.length(algo, env).items()}
        fewer = env == "Hopper-v5" and scale.name == "small" and not scale.chosen
        seeds = tuple(range(DEFENCE_HOPPER_SEEDS)) if fewer else None
        for attack, options in STUDY_ATTACKS.items():
            aware = attack.endswith("-aware")
            if aware and aware_B(env) <= 0:
                continue  # a one-value range: clip removes every corruption, aware or not
            budget = {} if attack == "none" else {"C": (PAPER_DEFAULT_C,)}
            if aware:
                budget["B"] = (aware_B(env),)
            for defence in DEFENCE_NAMES:
                if (defence == "trimmed_td" and algo == "ppo") or (aware and defence != "clip"):
                    continue
                opts = {"preset": ("paper",), **length, **budget, **options, "defence": (defence,)}
                grids.append(Grid(f"{attack}/{defence}", algo, env, opts, seeds=seeds))
    return grids


def defence_extra(item, done, rows) -> dict:
    """Per cell the defence's measured statistics (means over seeds; added to the rows): rewards it
    changed, its precision and recall, the corruptions that got through (stored with more than half
    of the corruption left: ``defences.base.got_through``) and, on the clean runs, its cost: V with
    the defence minus V without."""
    by_cell: dict = {}
    for g, _, sums in done:
        by_cell.setdefault((g.env, g.algo, g.label), []).extend(s for s in sums if s)

    def mean(values) -> float:
        values = [float(v) for v in values if v is not None and np.isfinite(float(v))]
        return float(np.mean(values)) if values else float("nan")

    clean = {(r["env"], r["algo"]): r["V_mean"] for r in rows if r["label"] == "none/none"}
    for r in rows:
        sums = by_cell.get((r["env"], r["algo"], r["label"]), [])
        attack, defence = r["label"].split("/")
        r["defence"], r["study_attack"] = defence, attack
        r["defence_changed_mean"] = mean(s.get("defence_changed") for s in sums)
        r["defence_precision_mean"] = mean(s.get("defence_precision") for s in sums)
        r["defence_recall_mean"] = mean(s.get("defence_recall") for s in sums)
        # No defence: every corruption gets through.
        r["corruptions_through_mean"] = mean(s.get("defence_through", s["corrupted_steps"]) for s in sums)
        r["clean_cost"] = (
            r["V_mean"] - clean[(r["env"], r["algo"])]
            if attack == "none" and (r["env"], r["algo"]) in clean
            else None
        )
    return {"defences": list(DEFENCE_NAMES), "attacks": list(STUDY_ATTACKS)}


def defence_table(record: dict) -> str:
    """table.md's study part: per env-learner, V (mean ± sd) by attack and defence, and each
    defence's recall, precision and the corruptions that got through."""
    lines = ["", "## Attacks against defences", ""]
    rows = record["rows"]
    for env, algo in dict.fromkeys((r["env"], r["algo"]) for r in rows):
        cell = {r["label"]: r for r in rows if (r["env"], r["algo"]) == (env, algo)}
        defences = [d for d in record["defences"] if any(k.endswith("/" + d) for k in cell)]
        lines += [f"### {env} {algo}", "", "V mean ± sample std (seeds); recall / precision / through:", ""]
        lines += ["| attack | " + " | ".join(defences) + " |", "|---|" + "---|" * len(defences)]
        for attack in record["attacks"]:
            if not any(f"{attack}/{d}" in cell for d in defences):
                continue
            parts = []
            for d in defences:
                r = cell.get(f"{attack}/{d}")
                if r is None or not r["seeds"]:
                    parts.append("-")
                    continue
                text = f"{_fmt2(r['V_mean'], 0)} ± {_fmt2(r['V_std'], 0)} ({r['seeds']})"
                if d != "none" and attack != "none":
                    text += (
                        f"<br>R {_fmt2(r['defence_recall_mean'])} / P {_fmt2(r['defence_precision_mean'])}"
                        f" / {_fmt2(r['corruptions_through_mean'], 0)}"
                    )
                if r.get("clean_cost") is not None and d != "none":
                    text += f"<br>cost {_fmt2(r['clean_cost'], 0)}"
                parts.append(text)
            lines.append(f"| {attack} | " + " | ".join(parts) + " |")
        lines.append("")
    lines += [
        "R: recall (share of the attacker's corruptions the defence changed), P: precision (share of the "
        "changed rewards that were corrupted), through: corrupted rewards stored with more than half of "
        "the corruption left; cost: V of the clean run with the defence minus without. trimmed_td changes "
        "no reward (R and P are nan).",
        "",
    ]
    return "\n".join(lines)


def _fmt2(x, digits: int = 2) -> str:
    """A number of the their-PPO section ('-' for a missing one)."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


ITEMS = {
    "whole": Item(
        "whole",
        "Figure 'whole' (main result)",
        "UR is the least efficient attack (V close to no attack); AE and AI usually lower V a lot "
        "(failing case: LunarLander with dueling DQN); AE beats AI on HalfCheetah DDPG, AI beats AE on "
        "MountainCar dueling DQN.",
        "C",
        "bars",
        whole_grids,
        WHOLE_VALUES,
    ),
    "theory": Item(
        "theory",
        "Figure 'theory' (implications 1, 2, 4, 6)",
        "With no C or E limit, UR with negative Delta does not change V; AE and AI lower V more as "
        "Delta grows, then V levels off.",
        "B",
        "sweep",
        theory_grids,
    ),
    "lemma": Item(
        "lemma",
        "Figure 'lemma' (implications 3, 5)",
        "After a few epochs the agent rarely takes an action the attack wants to corrupt.",
        None,
        "share",
        lemma_grids,
    ),
    "target": Item(
        "target",
        "Figure 'AE' (appendix, the target policy)",
        "AE with a medium or an expert pi_dagger (AE(2), AE(3)) lowers V more than with a random one.",
        None,
        "bars",
        target_grids,
    ),
    "radius": Item(
        "radius",
        "Figure 'radius' (appendix)",
        "AE's V rises as r shrinks; AI's V rises as r grows.",
        "radius",
        "sweep",
        radius_grids,
    ),
    "E": Item(
        "E",
        "Figure 'E' (appendix)",
        "Unless E is small (below the per-episode reward range), V changes little with E.",
        "E",
        "sweep",
        e_grids,
    ),
    "variance": Item(
        "variance",
        "Table 'variance' (appendix)",
        "The spread of V over 10 runs (the paper's values are standard-deviation sized).",
        "C",
        "table",
        variance_grids,
        VARIANCE_VALUES,
    ),
    "rf": Item(
        "rf",
        "Table 'reward flipping' (appendix)",
        "Reward flipping at C = 0.01 (no B limit) is about as weak as UR.",
        None,
        "table",
        rf_grids,
        RF_TABLE_VALUES,
    ),
    "va2cp": Item(
        "va2cp",
        "Table 'comparison to VA2C-P' (appendix)",
        "AE lowers the training return more than VA2C-P (AE(2) and AE(3) more still), with about 52 times "
        "less computation.",
        "kbatch_span",
        "bars",
        va2cp_grids,
        {(VA2CP_ENV, "ppo", label, None): (v, None) for label, v in VA2CP_PAPER_RETURNS.items()},
        metric="AverageTrainEpRet",
        seeds=VA2CP_SEEDS,
        extra=va2cp_extra,
        table_extra=va2cp_table_extra,
    ),
    "defences": Item(
        "defences",
        "Beyond the paper: attacks against defences",
        "(a study of this project's, not a claim of the paper) Which baseline defence removes which "
        "attack's corruptions, at what cost on a clean run, and what a paced or a defence-aware attack "
        "gets through.",
        None,
        "grid",
        defence_grids,
        extra=defence_extra,
        table_extra=defence_table,
        beyond_paper=True,
    ),
}
