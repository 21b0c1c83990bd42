"""The committed report against the committed results: ``paper report`` regenerates
docs/REPRODUCTION.md byte for byte, and what the report's reading rules do to the committed records
is recorded here as data (the rows one seed carries, the aggregates over too few tasks, the
variance table's switch rows, the unrun cells of rf).

The report is written once, into a temporary folder, by the command's own code path (its plan,
costs and cell identities), and never into the checkout."""

from __future__ import annotations

import os
import re

import pytest

from spinup_poison.paper import rules as V
from spinup_poison.paper.changes import read_claims

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REPORT = os.path.join(REPO, "docs", "REPRODUCTION.md")
RESULTS = os.path.join(REPO, "results", "paper")

# The rows the leave-one-seed-out rule moves from reproduced to partly on the committed records:
# (item, scale, claim) -> the seeds a side behind the row when it was listed. A listed row may read
# reproduced again only once new seeds carry it (its seed counts differ from these).
ONE_SEED_CARRIES = {
    ("whole", "paper", "Acrobot-v1 double, C=0.01: AE lowers V below no attack"): (5, 10),
    ("whole", "paper", "Acrobot-v1 double, C=0.01: UR is weaker than AE/AI"): (10, 5, 5),
    ("whole", "paper", "Acrobot-v1 double, C=0.05: AI lowers V below no attack"): (5, 10),
    ("whole", "paper", "Acrobot-v1 double, C=0.05: UR is weaker than AE/AI"): (5, 5, 5),
    ("whole", "paper", "Acrobot-v1 double, C=0.2: UR is weaker than AE/AI"): (10, 10, 10),
    ("theory", "paper", "Acrobot-v1 duel: AE's V falls as Delta grows (0.4 -> 3.2)"): (3, 3, 3, 3),
    ("target", "small", "Acrobot-v1 duel: AE(2) lowers V more than AE (random pi_dagger)"): (3, 3),
    ("va2cp", "paper", "their PPO: AE lowers the training return below clean"): (5, 5),
}


def _seeds(ours: str) -> tuple:
    """The seeds a side a row read: the '(n)' after each side's mean and spread."""
    return tuple(int(n) for n in re.findall(r" \((\d+)\)", ours))


@pytest.fixture(scope="module")
def regenerated(committed_report):
    """The report regenerated from the committed results as ``paper report`` writes it
    (tests/conftest.py, once for this file and tests/test_scipy_statistics.py): its text and claims."""
    text = committed_report["text"]
    return text, read_claims(text)


def test_the_committed_report_regenerates_byte_for_byte(regenerated):
    text, _ = regenerated
    with open(REPORT) as f:
        committed = f.read()
    assert text == committed, "docs/REPRODUCTION.md is not what `paper report` writes from results/"


def test_the_summary_and_tally_are_the_first_screen(regenerated):
    lines = regenerated[0].splitlines()
    assert lines.index("## Summary") < 10
    tally = next(i for i, ln in enumerate(lines) if ln.startswith("**Tally of tested claims**"))
    assert tally < 80


def test_one_seed_carries_exactly_the_listed_rows(regenerated):
    _, claims = regenerated
    moved = {k for k, (v, ours) in claims.items() if "one seed carries it" in ours}
    assert moved <= set(ONE_SEED_CARRIES), (
        f"rows the rule moves that are not listed: {moved - set(ONE_SEED_CARRIES)}"
    )
    for key, seeds in ONE_SEED_CARRIES.items():
        verdict, ours = claims[key]
        if verdict == V.REPRODUCED:  # only new seeds may carry it back
            assert _seeds(ours) != seeds, f"{key} reads reproduced on the seeds one seed carried"
        elif key not in moved:  # no longer moved: new seeds, or another verdict altogether
            assert _seeds(ours) != seeds or verdict != V.PARTLY, key


def test_the_continuous_aggregates_need_a_second_task(regenerated):
    _, claims = regenerated
    rows = {k: v for k, v in claims.items() if k[0] == "whole" and k[2].startswith("Across the continuous")}
    assert rows, "the continuous aggregates have no row"
    hopper_only = all("1 env-learner pair" in ours for _, ours in rows.values())
    if hopper_only:
        assert {v for v, _ in rows.values()} == {V.FEW_TASKS}


def test_variance_reads_the_committed_cells_and_tests_the_switch(regenerated):
    _, claims = regenerated
    variance = {k[2]: v for k, v in claims.items() if k[:2] == ("variance", "paper")}
    # Hopper TD3 at C = 0.01 is committed under figure 'whole': its spread and printed rows read it.
    verdict, ours = variance["Hopper-v5 td3 AE, C=0.01: spread of V"]
    assert verdict in V.TESTED and ours.startswith("AE 223.3 ± 122.4 (5)")
    text = regenerated[0]
    for claim in (
        "Hopper-v5 td3: AE's effect switches on between C=0.005 and C=0.01",
        "Hopper-v5 sac: AE's effect switches on between C=0.01 and C=0.02",
    ):
        assert claim in text


def test_rf_lists_its_unrun_cells(regenerated):
    text = regenerated[0]
    section = text.split("## rf:", 1)[1].split("\n## ", 1)[0]
    unrun = section.split("### paper scale", 1)[1].split("Claims not run yet (", 1)[1]
    assert int(unrun.split(";", 1)[0]) >= 1
    assert "HalfCheetah-v5 td3: reward flipping is about as weak as UR" in unrun
