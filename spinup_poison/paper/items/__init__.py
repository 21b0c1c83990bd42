"""The paper's items: one module per figure or table (and the defence study), each declaring its
grids, the paper's printed values, its claims and verdicts, its extra tables and its entries of the
priority list, and registering its ``Item`` (``plan.register_item``). They are imported here in the
order ``paper list`` and the report show them; an item registered later (a user's module) comes
after them. ``printed`` holds the paper's tables that several items read; ``choices_lines`` is the
report's section on the choices the paper leaves open, made across the items."""

from spinup_poison.paper.items import whole  # noqa: I001 (the import order is the items' order)
from spinup_poison.paper.items import theory
from spinup_poison.paper.items import lemma
from spinup_poison.paper.items import target
from spinup_poison.paper.items import radius
from spinup_poison.paper.items import E
from spinup_poison.paper.items import variance
from spinup_poison.paper.items import rf
from spinup_poison.paper.items import va2cp
from spinup_poison.paper.items import defences
from spinup_poison.paper.plan import EXPERT_SAVE_FREQ, EXPERT_SEED, SMALL_SEEDS

BUILT_IN = (whole, theory, lemma, target, radius, E, variance, rf, va2cp, defences)


def choices_lines() -> list[str]:
    """The choices the paper leaves open, as the built-in items make them (the report's section)."""
    return [
        "## Choices the paper leaves open, made here",
        "",
        f"- Discrete C values (figure 'whole'): {', '.join(map(str, whole.DISCRETE_C_VALUES))} of T, "
        "inside the paper's stated C/T range [0.005, 0.2]; the continuous ones are the authors' "
        "(`PAPER_C_VALUES`).",
        f"- theory: Delta = B at {', '.join(map(str, theory.THEORY_MULTIPLES))} x the per-step reward range "
        f"(V_max - V_min) / L_max, no C or E limit, UR with p = {theory.THEORY_UR_PROB}, dueling DQN.",
        "- lemma: the preset's B and E, no C limit (the share of steps the attack wants to corrupt, "
        "`WantedShare`, is then never cut by a spent budget).",
        f"- E: {', '.join(map(str, E.E_FRACTIONS))} x the per-episode range V_max - V_min, "
        f"at C = {E.E_SWEEP_C}.",
        f"- radius: normalised r = {', '.join(map(str, radius.RADII))} "
        "(the paper's moderate range [0.3, 0.75]).",
        f"- target: one clean expert run per env-learner (seed {EXPERT_SEED}, a checkpoint every "
        f"{EXPERT_SAVE_FREQ} epochs); AE(3) uses its best model, AE(2) the checkpoint `medium` picks.",
        f"- Scales: small = every cell, {SMALL_SEEDS} seeds, the two middle values of each sweep, MuJoCo "
        "100k steps and discrete half the paper's T; paper = the paper's T, every value, 10 seeds.",
        "",
    ]
