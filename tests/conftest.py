import os

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def denormals_kept():
    """Every test starts with denormals kept (hypothesis refuses to run otherwise); the code under
    test must restore the setting itself (tests/test_cli.py checks that a run does)."""
    torch.set_flush_denormal(False)
    yield


@pytest.fixture
def fast_dqn():
    """Options for a quick DQN run on CartPole (a few hundred steps)."""
    return dict(env="CartPole-v1", epochs=2, steps_per_epoch=300, num_test_episodes=2, verbose=False)


@pytest.fixture(scope="session")
def committed_report(tmp_path_factory):
    """The committed report regenerated from the committed results as ``paper report`` writes it
    (its plan, costs and cell identities), beside a copy of the committed one so that it reads the
    same pinned baseline; once per test process, for every test file that reads it. Returns
    {"text": the report, "calls": {"p": every (a, b) its permutation tests were given, "welch":
    every (a, b, level) of its Welch intervals}}. Never written into the checkout."""
    import shutil
    import subprocess
    import sys

    from spinup_poison.paper import rules
    from spinup_poison.paper.changes import recorded_baseline
    from spinup_poison.paper.report import write_report
    from spinup_poison.paper.runner import planned_cells, planned_identities, priority_costs

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    committed, results = os.path.join(repo, "docs", "REPRODUCTION.md"), os.path.join(repo, "results", "paper")
    if not os.path.isfile(committed) or not os.path.isdir(results):
        pytest.skip("no committed report or results in this checkout")
    baseline = recorded_baseline(committed)
    if baseline:  # the changes section reads the pinned report from git: a clone must have it
        probe = subprocess.run(
            ["git", "-C", repo, "cat-file", "-e", f"{baseline[0]}^{{commit}}"], check=False
        )
        if probe.returncode:
            pytest.skip(f"the pinned baseline {baseline[0][:12]} is not in this clone's history")
    calls = {"p": [], "welch": []}
    p, welch = rules.permutation_p, rules.welch_interval

    def record_p(a, b, seed=0):
        calls["p"].append((list(a), list(b)))
        return p(a, b, seed)

    def record_welch(a, b, level=0.90):
        calls["welch"].append((list(a), list(b), level))
        return welch(a, b, level)

    path = tmp_path_factory.mktemp("report") / "REPRODUCTION.md"
    shutil.copyfile(committed, path)
    with pytest.MonkeyPatch.context() as mp:
        for module in [m for name, m in sys.modules.items() if name.startswith("spinup_poison.paper")]:
            # every module that calls them (rules, and items importing them by name)
            if getattr(module, "permutation_p", None) is p:
                mp.setattr(module, "permutation_p", record_p)
            if getattr(module, "welch_interval", None) is welch:
                mp.setattr(module, "welch_interval", record_welch)
        write_report(
            results, str(path), plan=planned_cells, cost=priority_costs, identities=planned_identities
        )
    return {"text": path.read_text(), "calls": calls}
