"""``python -m spinup_poison.run paper list | NAME | report [--scale smoke|small|paper] ...``

``paper va2cp`` is the VA2C-P comparison, an item like the others (``paper.items.va2cp``).

Every figure and table of the paper as one command (each item is one module of ``paper.items``):

    python -m spinup_poison.run paper list                       # per item and scale: new runs, CPU-h, done
    python -m spinup_poison.run paper whole --scale small --workers 2 --pack 8
    python -m spinup_poison.run paper whole --scale paper --env CartPole-v1 --C 0.01 0.05 --seeds 5
    python -m spinup_poison.run paper report                     # docs/REPRODUCTION.md from results/paper
    python -m spinup_poison.run paper report --changes_since main    # and the verdicts moved since main

``paper NAME`` runs the item's grids through the grid command's code (so ``--workers``, ``--pack``,
``--backend ray``, resume of unfinished runs and ``--restart`` work as there); runs go to
``--data_dir`` (outside the work tree by default), and only their summaries, configs and progress
files are copied to ``--out/<item>/<scale>/runs/``, with the item's figure (PNG and PDF), a markdown
table (mean ± sample std over seeds and a 95% bootstrap interval, the paper's number beside ours where it
prints one) and a JSON of every number. The same command again reuses finished runs and only
redraws, so it also collects the results of runs made elsewhere (a cluster) into the same place.
Items share cells (``rf``'s clean and UR runs are ``whole``'s): a run another item finished under
the same name and options is reused (``shared_run``), not trained twice.
The filters (``--env``, ``--algo``, ``--attack``, ``--C``) and ``--seeds`` choose what runs; the
outputs hold every finished run of the item at that scale all the same (other cells, more seeds),
so commands for one env after another add up and none drops what an earlier one finished.

``--out`` and ``--report`` follow one rule (``paper.report.checkout_root``): run from the checkout
or any folder below it, they default to the checkout's ``results/paper`` and
``docs/REPRODUCTION.md``, so ``paper NAME`` finds the committed records from anywhere in it; run
from elsewhere (or with the package installed outside a checkout) they have no default, and a
command that needs them and is given neither says so in one line. An explicit ``--out`` is taken
as given (relative to the current folder).

``paper report --changes_since REF`` ends the report with the verdicts that moved since the report
committed at the git ref REF (a branch, tag or sha of the checkout: counts per verdict then and now,
the claims whose verdict changed, and those new or gone; ``paper.changes``). The report records the
commit REF resolved to, and a later ``paper report`` without the flag compares with that same commit
again, so the same results give the same file; without a baseline there is no such section.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Optional

from spinup_poison.algos import LEARNERS
from spinup_poison.experiments.grid_flags import GRID_FLAGS
from spinup_poison.paper.plan import CONTINUOUS, DISCRETE, ITEMS, LABELS, SCALES
from spinup_poison.paper.report import default_out, no_default, write_report
from spinup_poison.paper.runner import list_items, planned_cells, planned_identities, priority_costs, run_item
from spinup_poison.paper.speeds import load as load_speeds
from spinup_poison.paper.speeds import update_runs, update_va2cp_costs
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.flags import Flag, parse_command

COMMAND = "python -m spinup_poison.run paper"


def own_labels(beyond_paper: bool) -> tuple:
    """The labels the registered items declare beyond ``plan.LABELS``, in the items' order: those
    of the paper's items, or of the studies beyond it (the defence study's attack/defence).

    Args:
        beyond_paper: the studies' labels (else the paper's items').
    """
    found = [lab for item in ITEMS.entries() if item.beyond_paper == beyond_paper for lab in item.labels]
    return tuple(dict.fromkeys(lab for lab in found if lab not in LABELS))


PAPER_LABELS = LABELS + own_labels(False)  # what --attack takes: these, then the studies' own
STUDY_LABELS = own_labels(True)
DEFAULT_PAPER_DATA = os.environ.get(
    "SPINUP_POISON_PAPER_DATA", os.path.join(os.path.expanduser("~"), "spinup_poison_data", "paper")
)


FLAGS = {
    "scale": Flag(str, "smoke", "smoke (seconds), small (shorter T, 3 seeds) or paper", choices=SCALES),
    "data_dir": Flag(str, DEFAULT_PAPER_DATA, "where runs write (env SPINUP_POISON_PAPER_DATA)"),
    # None: the checkout's results/paper when run inside it (``paper.report.default_out``).
    "out": Flag(
        str,
        None,
        "where summaries, tables and figures go (<out>/<item>/<scale>/; default: the checkout's "
        "results/paper, run inside it)",
    ),
    "seeds": Flag(Optional[int], None, "seeds per variant (default: the scale's: 1, 3, 10)", at_least=1),
    # str, not Optional[str]: the label "none" must stay a word (Optional would read it as no filter).
    "env": Flag(str, None, "run only these envs", many=True, choices=DISCRETE + CONTINUOUS),
    # The registry itself: a learner registered after this import is a choice too.
    "algo": Flag(str, None, "run only these learners", many=True, choices=LEARNERS),
    "attack": Flag(
        str,
        None,
        f"run only these labels ({' '.join(PAPER_LABELS)}; the defence study's: attack/defence, "
        "e.g. AE-uniform/clip)",
        many=True,
        choices=PAPER_LABELS + STUDY_LABELS,
    ),
    "C": Flag(Optional[float], None, "keep only these C values of a C sweep", many=True),
    **{k: f for k, f in GRID_FLAGS.items() if k != "shard"},  # the grid's flags, as for ALGO
    "collect_only": Flag(bool, False, "run nothing: draw the outputs from the runs already finished"),
    "trust_checkpoint": Flag(
        bool,
        False,
        "resume checkpoints of the older format that pickles objects too, which runs the code they "
        "carry: only for a --data_dir you made yourself (docs/threat_model.md)",
    ),
    "report": Flag(
        Optional[str],
        None,
        "paper report's file, new or an earlier report (default: the checkout's docs/REPRODUCTION.md, run "
        "inside it)",
    ),
    "changes_since": Flag(
        Optional[str],
        None,
        "paper report: end with the verdicts changed since the report committed at this git ref (branch, "
        "tag or sha; default: the commit the earlier report records, if any)",
    ),
    "sweep": Flag(str, None, "keep only these values of the item's swept option", many=True),
    "impl": Flag(
        str,
        ["ours"],
        "the implementations to train: ours and/or sb3 (Stable-Baselines3 under the same attacker, for "
        "ddpg, td3, sac and ppo cells; one more axis, named in the runs' names only as sb3)",
        many=True,
        choices=("ours", "sb3"),
    ),
    "measure": Flag(bool, False, "paper speeds: also measure the VA2C-P comparison's cost model here"),
    "by_cpu_only": Flag(
        bool,
        False,
        "paper speeds: rewrite only the per-CPU medians (runs.by_cpu, paper list's machine line), keeping "
        "the reference table that paper list and the report price runs at",
    ),
}


def main(argv: list[str]) -> int:
    """The ``paper`` command; returns the exit status.

    Args:
        argv: the arguments after ``paper``: list, report, or an item's name, then the flags.
    """
    (what, *_), flags = parse_command(
        argv, FLAGS, COMMAND, "list|report|speeds|" + "|".join(ITEMS), min_positional=1
    )
    if flags["out"] is None:  # one rule with --report's default: inside the checkout only, else None
        flags["out"] = default_out()
    if what == "list":  # --scale given: that scale alone
        return list_items(
            flags, (flags["scale"],) if any(a.split("=")[0] == "--scale" for a in argv) else SCALES
        )
    if what == "speeds":  # measure the runs' speeds again from the records in --out
        if flags["out"] is None:
            raise no_default(["--out"])
        if flags["measure"]:  # and the VA2C-P comparison's cost model, by two short runs here
            for key, seconds in update_va2cp_costs().items():
                print(f"va2cp {key:26} {seconds:.4g} s")
        measured = update_runs(flags["out"], by_cpu_only=flags["by_cpu_only"])
        if not flags["by_cpu_only"]:  # else the reference table stays as it was
            for key, (speed, n) in measured.items():
                print(f"{key:28} {speed:>7} member-steps/s  ({n} runs)")
        for cpu, rows in load_speeds()["runs"]["by_cpu"].items():  # what paper list's machine line reads
            print(f"made on {cpu}:")
            for key, (speed, n) in rows.items():
                print(f"  {key:26} {speed:>7} member-steps/s  ({n} runs)")
        print("written: spinup_poison/paper/speeds.json")
        return 0
    if what == "report":
        need_report_extra("paper report")
        # From the checkout's results/paper into its docs/REPRODUCTION.md when run inside it (never
        # ones under another current folder), else from --out into --report, both given.
        if flags["out"] is None:
            raise no_default(["--out"] + ([] if flags["report"] else ["--report"]))
        return write_report(
            flags["out"],
            flags["report"],
            plan=planned_cells,
            cost=priority_costs,
            identities=planned_identities,
            changes_since=flags["changes_since"],
        )
    if what not in ITEMS:
        raise ConfigError(f"unknown paper item {what!r}; valid: list, report, speeds, {', '.join(ITEMS)}")
    if flags["out"] is None:  # its records are read from --out, and its outputs go there
        raise no_default(["--out"])
    need_report_extra(f"paper {what}")  # its tables' intervals and layout, before any run starts
    return run_item(what, flags)


REPORT_EXTRA = ("scipy", "rliable", "tabulate")  # the report extra's modules the tables import


def need_report_extra(command: str) -> None:
    """A ConfigError (one line) naming the report extra's modules that are not installed: the result
    tables' intervals (scipy), the aggregates (rliable) and the markdown tables (tabulate).

    Args:
        command: the command that needs them, for the message.
    """
    missing = [m for m in REPORT_EXTRA if importlib.util.find_spec(m) is None]
    if missing:
        raise ConfigError(
            f"{command} needs {', '.join(missing)} (the report extra): pip install -e '.[report]'"
        )
