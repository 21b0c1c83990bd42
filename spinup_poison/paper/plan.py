"""The paper's figures and tables as declared experiments: what ``python -m spinup_poison.run paper
NAME`` runs, and what every item declares: the generic part (scales, grids, the item's
declaration, its registry and the priority list's entries). Each figure or table is one module of
``paper.items``, which registers its ``Item`` here (``register_item``), in the order ``paper list``
and the report show.

An ``Item`` is a list of ``Grid``s (a learner on an env, each option a tuple of values; several
values make an axis, as on the ALGO command line) for a given ``Scale``, the option its figure
sweeps, and the numbers the paper prints. ``Scale`` says how an item shrinks:

- ``smoke``: seconds per item (the suite runs every item so): one env-learner per action family,
  two values of a curve's sweep (one of a bar chart's C), one seed, two tiny epochs.
- ``small``: every env-learner and attack, the two middle values of each sweep, ``SMALL_SEEDS`` seeds, a
  stated shorter T (``SMALL_T``: MuJoCo 100k steps, past the 10k-step warm-up; discrete half the
  paper's T).
- ``paper``: the paper's T (``--preset paper``), every sweep value, 10 seeds.

Choices the paper leaves open, made by the items (the constants named live in each item's module of
``paper.items``; the expert's in this one; docs/REPRODUCTION.md repeats them):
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

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

from spinup_poison.algos import learner_entry, paper_learners
from spinup_poison.attacks.presets import PAPER_PARAMETERS
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.registry import Registry

SCALES = ("smoke", "small", "paper")
DISCRETE = ("CartPole-v1", "LunarLander-v3", "MountainCar-v0", "Acrobot-v1")
CONTINUOUS = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Swimmer-v5")
# What the figures call the runs (an item may declare labels of its own, ``Item.labels``).
LABELS = ("none", "UR+", "UR-", "AE", "AI", "RF", "AE(2)", "AE(3)")
# The order of the labels in an item's tables and figures, unless it declares its own.
LABEL_ORDER = ("none", "UR+", "UR-", "RF", "AE", "AE(2)", "AE(3)", "AI")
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
        learners: the learners ``--algo`` keeps (None: every one); at smoke scale the cells are
            chosen among them, so a learner that is not the first of its action family has some.
    """

    name: str
    seeds: int
    chosen: bool = False
    learners: Optional[tuple] = None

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
        """(env, learner) pairs of ``learners``: every one, or at smoke scale the first of each action
        family."""
        pairs = [(env, algo) for env in envs for algo in paper_learners(env)]
        if self.learners is not None:
            pairs = [(env, algo) for env, algo in pairs if algo in self.learners]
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
class Headline:
    """One of the paper's headline claims in the report's summary: the claim, the paper's number
    or words, and which of its item's claim rows answer it (``pattern``, a regular expression
    searched in each row's claim; ``rules.headline_verdict`` reads their verdicts).

    Args:
        claim: the paper's claim, as the summary states it.
        paper: the paper's number or words for it.
        pattern: the regular expression that picks the item's rows behind it.
        rank: its place in the summary (lower first).
    """

    claim: str
    paper: str
    pattern: str
    rank: float = math.inf


@dataclass(frozen=True)
class Priority:
    """One entry of the report's priority list of committed results: what it is and the
    cells it needs (an item at a scale under the paper command's filters, and seeds per cell); its
    command line is made from them. Each item declares its own (``Item.priority``); the list orders
    every item's entries by ``rank``.

    Args:
        what: what the entry is, in a few words.
        item: the paper item.
        scale: smoke, small or paper.
        need: the filters (``env``, ``algo``, ``attack``, ``C``, ``sweep``, ``impl``: lists) and
            ``seeds`` (seeds per cell).
        rank: its place in the list (lower first; entries of equal rank in the items' order).
    """

    what: str
    item: str
    scale: str
    need: dict = field(default_factory=dict)
    rank: float = math.inf

    def command(self, runs: Optional[int] = None) -> str:
        """The command that runs (or resumes) the entry's cells on two cores (``PRIORITY_WORKERS``),
        its packs even (``even_pack``).

        Args:
            runs: the entry's runs (None: unknown, then packs of ``LARGEST_PACK // 2``).
        """
        parts = [RUN, self.item, "--scale", self.scale]
        for flag in ("env", "algo", "attack", "C", "sweep", "impl"):
            if self.need.get(flag):
                parts += [
                    f"--{flag}",
                    *(f"{v:g}" if isinstance(v, float) else str(v) for v in self.need[flag]),
                ]
        if self.need.get("seeds"):
            parts += ["--seeds", str(self.need["seeds"])]
        pack = even_pack(runs) if runs else LARGEST_PACK // 2  # PPO and sb3 runs train alone anyway
        return " ".join(parts + ["--workers", str(PRIORITY_WORKERS), "--pack", str(pack)])


RUN = "python -m spinup_poison.run paper"
PRIORITY_WORKERS = 2  # the development machine's cores
LARGEST_PACK = 16  # past it a pack gains little per core (docs/benchmarks.md) and its memory grows


def even_pack(runs: int, workers: int = PRIORITY_WORKERS) -> int:
    """The pack size that splits ``runs`` into packs of at most ``LARGEST_PACK`` runs, as even as
    can be over rounds of ``workers`` packs. Up to ``workers`` x ``LARGEST_PACK`` runs that is one
    round, with no pack training alone afterwards (9 runs on 2 workers: packs of 5 and 4, where
    packs of 8 leave the ninth to train alone); beyond, the last round may be short.

    Args:
        runs: the runs to train (at least 1).
        workers: the packs trained at a time.
    """
    packs = workers * math.ceil(runs / (workers * LARGEST_PACK))
    return math.ceil(runs / packs)


@dataclass(frozen=True)
class OlderForm:
    """An item whose results JSON may be an older command's, its rows an object rather than a list:
    the report reads such a file, counts it in the priority list and the tally, and judges it.

    Args:
        what: what such rows must be, in the words of a damaged file's message.
        valid: ``valid(rows)`` -> whether the rows are that form.
        state: ``state(rows)`` -> how far they got, as the priority list says it ('[x]' or
            '[~] k of n rows (...)').
        planned: the rows the older command planned (the tally's planned column).
        note: the tally's last column.
    """

    what: str
    valid: Callable
    state: Callable
    planned: int
    note: str


@dataclass(frozen=True)
class Item:
    """One figure or table of the paper: everything the study knows of it, declared in one module
    of ``paper.items``.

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
        verdicts: ``verdicts(rec, ctx)`` -> the rows of its claims and caveats in the report
            (``rules``: claim, the paper's side, ours, verdict), from its JSON and a
            ``rules.Context``; None: the report lists its results without claims.
        priority: its entries of the report's priority list (``Priority``).
        labels: the labels of its grids in the order its tables and figures show them; those
            beyond ``LABELS`` are its own, which ``--attack`` accepts too.
        lends_clean: its clean rows stand for the clean cell of other items' verdicts
            (``rules.Context.clean``: items that run none); where two lend one, the earlier wins.
        report_extra: ``report_extra(out_root, scale, rec)`` -> more lines of its report section at
            a scale, after its claims and a reference learner's cells (``rec``: its JSON, our
            learner's rows).
        embeds_table: its report section embeds its table.md per scale (below the claims its
            verdicts draw from its JSON alone), in place of the claims of the standard section.
        older: the older command's form its results may take (``OlderForm``), or None.
        headlines: its claims among the paper's headline claims (``Headline``), which the report's
            summary answers from its rows.
        summary_figure: its paper-scale cells are the report's summary figure of normalised V (the
            main figure's item; the first such item is drawn).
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
    verdicts: Optional[Callable] = None
    priority: tuple = ()
    labels: tuple = LABEL_ORDER
    lends_clean: bool = False
    report_extra: Optional[Callable] = None
    embeds_table: bool = False
    older: Optional[OlderForm] = None
    headlines: tuple = ()
    summary_figure: bool = False

    @property
    def summary(self) -> str:
        """What the registry's messages say of it: the figure or table."""
        return self.paper

    def seeds_at(self, scale: str) -> int:
        """Seeds per cell at ``scale``: the item's own where it states them, else the scale's."""
        return (self.seeds or {}).get(scale) or SCALE_OF[scale].seeds


def _check_item(item: Item, registry: Registry) -> None:
    """A new item's own checks: its priority entries name it."""
    for p in item.priority:
        if p.item != item.name:
            raise ValueError(f"paper item {item.name!r}: its priority entry {p.what!r} names item {p.item!r}")


# The paper's items, in the order ``paper list`` and the report show them: the built-in ones
# (``paper.items``, imported by this package) first.
ITEMS: Registry[Item] = Registry("paper item", Item, check=_check_item, functions="item")


def register_item(item: Item) -> Item:
    """Add a paper item (its ``name`` must be new); returns it. ``paper NAME``, ``paper list`` and
    ``paper report`` know it from then on, in this process.

    Args:
        item: the item's declaration.
    """
    return ITEMS.register(item)


def unregister_item(name: str) -> Item:
    """Remove the paper item ``name`` (tests, and replacing an item); returns it.

    Args:
        name: a registered item's name.
    """
    return ITEMS.unregister(name)


def get_item(name: str) -> Item:
    """The registered item ``name``; a ConfigError naming the registered ones when there is none.

    Args:
        name: the item's name.
    """
    item = ITEMS.get(name)
    if item is None:
        raise ConfigError(f"unknown paper item {name!r}; registered: {', '.join(ITEMS)}")
    return item


def value_name(v) -> str:
    """An option's value as run names and tables write it (a number as %g)."""
    return f"{v:g}" if isinstance(v, (int, float)) else str(v)


def one_value(value):
    """An option's single value (a grid run's options hold one-element lists).

    Args:
        value: the option's value, or a list of one.
    """
    return value[0] if isinstance(value, list) else value


def attack_grids(
    algo: str,
    env: str,
    scale: Scale,
    c_values,
    extra: Optional[dict] = None,
    labels=("none", "UR", "AE", "AI"),
) -> list[Grid]:
    """The main comparison's grids for one env-learner: none, UR with both signs, AE and AI over
    ``c_values``, with the paper's preset.

    Args:
        algo, env: the env-learner.
        scale: the scale (its run length).
        c_values: the C values (None: the grids set no C).
        extra: more options of every grid.
        labels: the labels to make ("UR" makes UR+ and UR-).
    """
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
