"""A user's attack, defence and learner outside the package, loaded by every process that runs the
runs: ``--import MODULE`` / ``imports=[...]`` and the ``spinup_poison.plugins`` entry points.

``plg_plugin`` and ``plg_learner`` (written to a temporary folder on the path, never inside the
package) register an attack, a defence and a learner; a temporary ``plg_ep-0.0.dist-info``
declares an entry point whose module registers a second attack. Their runs give the same numbers
in worker processes, in a pack, on Ray and from the Python API as in this process; a name
registered by ``python -c`` is refused in the parent, in one line, before anything is written.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import types

import pytest
from progress_compare import progress_mismatches  # tests/progress_compare.py

from spinup_poison.algos import make_config, unregister_learner
from spinup_poison.algos.ranks import config_from_payload, launch_on_ranks
from spinup_poison.algos.run_files import config_differences, result_options
from spinup_poison.attacks import attack_names, unregister_attack
from spinup_poison.defences import unregister_defence
from spinup_poison.experiments.grid import expand_grid, identical_runs
from spinup_poison.paper.cells import cell_identity
from spinup_poison.paper.runner import run_identity
from spinup_poison.run import main
from spinup_poison.utils import mpi, plugins
from spinup_poison.utils.config import ConfigError, to_jsonable
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.mpi import find_mpiexec
from spinup_poison.utils.plugins import Origin, load_plugins, split_imports
from spinup_poison.utils.rundir import dump_identity

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--env", "CartPole-v1", "--epochs", "2", "--steps_per_epoch", "100", "--max_ep_len", "50"]
TINY += ["--num_test_episodes", "1", "--update_after", "32", "--batch_size", "32"]
# The plugin's learner, attack and defence, and the entry point's attack: a grid of two runs. B = 0.5
# makes the sign defence change every corrupted reward (1 - 0.5 -> 1), so a run without it differs.
GRID = ["plg_narrow", "--import", "plg_plugin", "plg_learner", "--attack", "plg_every_other", "plg_ep_half"]
GRID += ["--B", "0.5", "--defence", "plg_sign", *TINY, "--exp_name", "g"]
RUNS = ("g_atk-plg_every_other_s0", "g_atk-plg_ep_half_s0")
CLOCKS = ("wall_time_s", "cpu_time_s", "attack_seconds", "steps_per_second")

PLUGIN = '''"""A user's attack and defence (docs/attacks.md and docs/defences.md, "Adding ...")."""
import math

from spinup_poison.attacks import AttackEntry, Strategy, register_attack
from spinup_poison.defences import DefenceEntry, RewardFilter, register_defence


class EveryOther(Strategy):
    name = "plg_every_other"

    def __init__(self, B):
        self.delta, self.k = -float(B), 0

    def decide(self, obs, action, reward):
        self.k += 1
        hit = self.k % 2 == 0
        return hit, (self.delta if hit else 0.0)

    def state(self):
        return {"k": self.k}

    def load_state(self, state):
        self.k = int(state["k"])


class SignFilter(RewardFilter):
    name = "plg_sign"

    def filter(self, obs, act, r_seen, obs2, terminated):
        return math.copysign(1.0, r_seen) if r_seen else 0.0, True


register_attack(
    AttackEntry("plg_every_other", "every other step: -B", lambda cfg, parts: EveryOther(cfg.B), needs_B=True)
)
register_defence(DefenceEntry("plg_sign", "the sign of each reward", build=lambda cfg, parts: SignFilter()))
'''

# A module of its own: a worker that unpickles a run's config imports it, but not plg_plugin.
LEARNER = '''"""A user's learner (docs/learners.md, "Adding a learner"): dueling DQN, narrower."""
from dataclasses import dataclass
from typing import Tuple

from spinup_poison.algos import LearnerEntry, dqn, register_learner
from spinup_poison.algos.names import DQN_SMOKE
from spinup_poison.algos.offpolicy import entry_points
from spinup_poison.utils.config import opt


@dataclass
class NarrowConfig(dqn.DQNConfig):
    """Options of plg_narrow: dueling DQN with a narrower network."""

    algo: str = opt("plg_narrow", "Learner name (plg_narrow).", "algo")
    hidden_sizes: Tuple[int, ...] = opt((16,), "Hidden layer widths.", "hid", at_least=1)


check_config, check_pack = dqn.check_config, dqn.check_pack
make_agent, train = entry_points(dqn.DQNAgent)

register_learner(
    LearnerEntry(
        "plg_narrow", __name__, "NarrowConfig", "dqn", 800, DQN_SMOKE, fixed={"double": False}, speed="duel"
    )
)
'''

EP_PLUGIN = '''"""An installed distribution's plugin: its entry point names this module."""
from spinup_poison.attacks import AttackEntry, Strategy, register_attack


class EveryThird(Strategy):
    name = "plg_ep_half"

    def __init__(self, B):
        self.delta, self.k = -float(B), 0

    def decide(self, obs, action, reward):
        self.k += 1
        return self.k % 3 == 0, (self.delta if self.k % 3 == 0 else 0.0)

    def state(self):
        return {"k": self.k}

    def load_state(self, state):
        self.k = int(state["k"])


register_attack(
    AttackEntry("plg_ep_half", "every third step: -B", lambda cfg, parts: EveryThird(cfg.B), needs_B=True)
)
'''


def dist_info(where, name: str, entry_points: str) -> None:
    """A distribution ``name`` 0.0 as pip would leave it: only its metadata and entry points."""
    d = where / f"{name}-0.0.dist-info"
    d.mkdir()
    (d / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.0\n")
    (d / "entry_points.txt").write_text(f"[spinup_poison.plugins]\n{entry_points}\n")


def fresh_plugin_state(mp) -> None:
    """This process as if no entry point had been loaded yet (restored afterwards by ``mp``)."""
    mp.setattr(plugins, "_entry_points_done", False)
    mp.setattr(plugins, "_loaded_entry_points", set())
    mp.setattr(plugins, "_entry_point_modules", set())


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory):
    """A folder outside the package with ``plg_plugin``, ``plg_learner`` and the entry point's
    distribution, on sys.path and PYTHONPATH (worker processes, Ray tasks and subprocesses find it),
    the two modules imported here; afterwards everything it registered is unregistered again."""
    d = tmp_path_factory.mktemp("plugins")
    (d / "plg_plugin.py").write_text(PLUGIN)
    (d / "plg_learner.py").write_text(LEARNER)
    (d / "plg_ep_plugin.py").write_text(EP_PLUGIN)
    dist_info(d, "plg_ep", "plg_ep = plg_ep_plugin")
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(d))
        mp.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(d), REPO, os.environ.get("PYTHONPATH")) if p))
        mp.setenv("RAY_USAGE_STATS_ENABLED", "0")
        mp.setenv("OMP_NUM_THREADS", "1")
        fresh_plugin_state(mp)
        importlib.import_module("plg_plugin")
        importlib.import_module("plg_learner")
        yield d
        for name in ("plg_every_other", "plg_ep_half"):
            if name in attack_names():
                unregister_attack(name)
        unregister_defence("plg_sign")
        unregister_learner("plg_narrow")
        for module in ("plg_plugin", "plg_learner", "plg_ep_plugin"):
            sys.modules.pop(module, None)


@pytest.fixture(scope="module")
def reference(plugin_dir, tmp_path_factory):
    """The grid trained in this process: each run alone (``solo``) and the two as one pack (``pack``)."""
    root = tmp_path_factory.mktemp("reference")
    assert main(GRID + ["--data_dir", str(root / "solo")]) == 0
    assert main(GRID + ["--data_dir", str(root / "pack"), "--pack", "2"]) == 0
    return root


def assert_same_runs(got_root, want_root, names=RUNS) -> None:
    """Both grids' runs (``names`` in ``got_root``, ``RUNS`` in ``want_root``) hold the same summaries
    (but the clocks) and progress rows."""
    for name, want_name in zip(names, RUNS):
        got, want = os.path.join(str(got_root), "g", name), os.path.join(str(want_root), "g", want_name)
        a, b = (json.load(open(os.path.join(d, "summary.json"))) for d in (got, want))
        for k in CLOCKS:
            a.pop(k), b.pop(k)
        for v in (a["versions"], b["versions"]):  # listed where a process had loaded them for any env
            v.pop("mujoco", None), v.pop("box2d", None)
        assert a == b
        assert progress_mismatches(read_progress(got), read_progress(want), rtol=0) == []


def run_python(code: str, tmp_path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=str(tmp_path), timeout=600
    )


def test_import_is_taken_out_of_the_arguments_first():
    argv = ["duel", "--import", "a.b", "c", "--env", "X"]
    assert split_imports(argv) == (("a.b", "c"), ["duel", "--env", "X"])
    assert split_imports(["--import=a", "duel", "--import", "b", "a"]) == (("a", "b"), ["duel"])
    assert split_imports(["duel", "--seed", "0"]) == ((), ["duel", "--seed", "0"])
    for argv, message in [
        (["duel", "--import"], "--import takes one or more module names"),
        (["duel", "--import", "--env", "X"], "--import takes one or more module names"),
        (["duel", "--import", "a-b"], "--import 'a-b': not a module name (e.g. mypkg.attacks)"),
    ]:
        with pytest.raises(ConfigError) as e:
            split_imports(argv)
        assert str(e.value) == message


def test_a_module_that_cannot_be_imported_is_one_error_line_and_nothing_is_written(tmp_path, capsys):
    (tmp_path / "plg_raises.py").write_text("raise RuntimeError('no GPU here')\n")
    sys.path.insert(0, str(tmp_path))
    try:
        for module, why in [
            ("plg_no_module", "cannot import it: ModuleNotFoundError: No module named 'plg_no_module'"),
            ("plg_raises", "importing it failed: RuntimeError: no GPU here"),
        ]:
            argv = ["duel", "--import", module, *TINY, "--data_dir", str(tmp_path / "data")]
            assert main(argv) == 2
            captured = capsys.readouterr()
            assert captured.err == f"error: --import {module}: {why}\n"
            assert captured.out == ""
            assert not (tmp_path / "data").exists()
            with pytest.raises(ConfigError, match=f"^--import {module}: "):
                make_config("duel", imports=[module])
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("plg_raises", None)


def test_workers_and_packs_give_the_numbers_of_one_process(plugin_dir, reference, tmp_path):
    assert main(GRID + ["--data_dir", str(tmp_path / "solo"), "--workers", "2"]) == 0
    assert_same_runs(tmp_path / "solo", reference / "solo")
    assert main(GRID + ["--data_dir", str(tmp_path / "pack"), "--pack", "2", "--workers", "2"]) == 0
    assert_same_runs(tmp_path / "pack", reference / "pack")
    config = json.load(open(tmp_path / "solo" / "g" / RUNS[0] / "config.json"))
    assert config["imports"] == ["plg_plugin", "plg_learner"]  # the entry point's is loaded anyway


def test_ray_tasks_from_the_command_line(plugin_dir, reference, tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    cmd = [sys.executable, "-m", "spinup_poison.run", *GRID, "--data_dir", str(tmp_path), "--backend", "ray"]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600)
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert_same_runs(tmp_path, reference / "solo")


def test_the_python_api_takes_imports(plugin_dir, reference, tmp_path):
    # A fresh interpreter that imports nothing of the user's: the names resolve through imports=[...].
    code = f"""
import json, torch
torch.set_num_threads(1)
from spinup_poison.algos import train
from spinup_poison.experiments.grid import expand_grid, run_grid
options = dict(env=["CartPole-v1"], attack=["plg_every_other", "plg_ep_half"], B=[0.5], defence=["plg_sign"],
               epochs=[2], steps_per_epoch=[100], max_ep_len=[50], num_test_episodes=[1], update_after=[32],
               batch_size=[32], verbose=[False])
data = {str(tmp_path / "grid")!r}
mine = ["plg_plugin", "plg_learner"]
runs = expand_grid("plg_narrow", options, exp_name="g", data_dir=data, imports=mine)
assert all(r is not None for r in run_grid("plg_narrow", runs, workers=2, progress=False))
one = {{k: v[0] for k, v in options.items()}}
train("plg_narrow", imports=mine, output_dir={str(tmp_path / "one")!r}, **one)
"""
    run = run_python(code, tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    names = ("g_attack-plg_every_other_s0", "g_attack-plg_ep_half_s0")  # no short names given
    assert_same_runs(tmp_path / "grid", reference / "solo", names)
    want = read_progress(str(reference / "solo" / "g" / RUNS[0]))
    assert progress_mismatches(read_progress(str(tmp_path / "one")), want, rtol=0) == []


def test_a_name_registered_by_python_c_is_refused_in_the_parent(tmp_path):
    data = tmp_path / "data"
    code = f"""
import sys
from dataclasses import dataclass
import spinup_poison.algos as algos
from spinup_poison.algos import LearnerEntry, dqn, register_learner
from spinup_poison.algos.names import DQN_SMOKE
from spinup_poison.algos.offpolicy import entry_points
from spinup_poison.attacks import AttackEntry, register_attack
from spinup_poison.run import main
from spinup_poison.utils.config import opt

@dataclass
class MainConfig(dqn.DQNConfig):
    algo: str = opt("main_duel", "Learner name.", "algo")

check_config, check_pack = dqn.check_config, dqn.check_pack
make_agent, train = entry_points(dqn.DQNAgent)
register_attack(AttackEntry("main_attack", "never built: refused first", lambda cfg, parts: None))
fixed = {{"double": False}}
register_learner(LearnerEntry("main_duel", "__main__", "MainConfig", "dqn", 800, DQN_SMOKE, fixed=fixed))
TINY = {TINY!r} + ["--data_dir", {str(data)!r}]
print(main(["duel", "--attack", "main_attack", "--B", "1", *TINY, "--workers", "2"]), file=sys.stderr)
print(main(["duel", "--attack", "main_attack", "--B", "1", *TINY, "--backend", "ray"]), file=sys.stderr)
print(main(["main_duel", *TINY, "--seed", "0", "1", "--workers", "2", "--pack", "2"]), file=sys.stderr)
try:
    algos.train("ppo", cpu=2, attack="main_attack", B=1.0, env="CartPole-v1", epochs=1, steps_per_epoch=200,
          output_dir={str(tmp_path / "mpi")!r})
except Exception as e:
    print(type(e).__name__, e, file=sys.stderr)
"""
    run = run_python(code, tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    what = (
        "is registered by the main program (python -c, a notebook, or a script's if __name__ == '__main__': "
        "block), so {} cannot know it: put its registration in a module of yours and pass --import MODULE "
        "(imports=[...] in Python), or train in this process (--workers 1, no --backend ray or --cpu)"
    )
    workers, ray, ranks = PROCESSES
    assert run.stderr.splitlines() == [
        f"error: attack 'main_attack' {what.format(workers)}",
        "2",
        f"error: attack 'main_attack' {what.format(ray)}",
        "2",
        f"error: learner 'main_duel' {what.format(workers)}",
        "2",
        f"ConfigError attack 'main_attack' {what.format(ranks)}",
    ]
    assert not data.exists() and not (tmp_path / "mpi").exists()


PROCESSES = (
    "the grid's worker processes (--workers N)",
    "Ray tasks (--backend ray)",
    "the MPI ranks of --cpu N",
)


def test_a_scripts_top_level_is_rerun_by_spawn_and_its_main_block_is_not(tmp_path, monkeypatch):
    script = tmp_path / "script.py"
    script.write_text("import x\nregister = 1\n\nif __name__ == '__main__':\n    register = 2\n    run = 3\n")
    fake = types.ModuleType("__main__")
    fake.__file__, fake.__spec__ = str(script), None
    monkeypatch.setitem(sys.modules, "__main__", fake)
    assert Origin("__main__", 2).rerun_by_spawn()
    assert not Origin("__main__", 5).rerun_by_spawn()  # inside if __name__ == '__main__':
    assert not Origin("__main__", None).rerun_by_spawn()
    fake.__spec__ = importlib.machinery.ModuleSpec("pytest.__main__", None)  # python -m pkg: not re-run
    assert not Origin("__main__", 2).rerun_by_spawn()
    fake.__spec__ = importlib.machinery.ModuleSpec("tools.train", None)  # python -m tools.train: re-run
    assert Origin("__main__", 2).rerun_by_spawn()
    del fake.__file__
    fake.__spec__ = None  # python -c, a notebook
    assert not Origin("__main__", 2).rerun_by_spawn()


def test_imports_are_no_part_of_a_runs_identity_and_a_finished_run_is_reused(plugin_dir, tmp_path, capsys):
    small = dict(env="CartPole-v1", epochs=1, steps_per_epoch=100, output_dir=str(tmp_path / "r"))
    plain, imported = make_config("duel", **small), make_config("duel", imports=["plg_plugin"], **small)
    assert plain.imports == () and imported.imports == ("plg_plugin",)
    assert result_options(plain) == result_options(imported)
    assert cell_identity(to_jsonable(plain)) == cell_identity(to_jsonable(imported))
    assert config_differences(to_jsonable(imported), plain) == []
    assert config_differences(to_jsonable(plain), imported) == []
    out = small["output_dir"]
    assert dump_identity(to_jsonable(plain), out) == dump_identity(to_jsonable(imported), out)
    runs = expand_grid("duel", {"seed": [0]}, exp_name="g", data_dir=str(tmp_path))
    runs += expand_grid("duel", {"seed": [0]}, exp_name="g", data_dir=str(tmp_path), imports=["plg_plugin"])
    assert runs[1].options["imports"] == ("plg_plugin",)
    assert identical_runs(runs) == [(runs[1], runs[0])]
    assert run_identity("duel", runs[0]) == run_identity("duel", runs[1])

    argv = ["duel", *TINY, "--exp_name", "g", "--data_dir", str(tmp_path / "data")]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv + ["--import", "plg_plugin"]) == 0
    assert "g_s0: finished earlier, summary reused" in capsys.readouterr().out


def test_entry_points_load_once_and_a_broken_one_is_one_line(tmp_path, monkeypatch, capsys):
    (tmp_path / "plg_fn_plugin.py").write_text("CALLS = []\n\ndef register():\n    CALLS.append(1)\n")
    dist_info(tmp_path, "plg_fn", "plg_fn = plg_fn_plugin:register")
    monkeypatch.syspath_prepend(str(tmp_path))
    fresh_plugin_state(monkeypatch)
    try:
        load_plugins()
        load_plugins()
        assert sys.modules["plg_fn_plugin"].CALLS == [1]  # a function entry point is called once
        assert plugins.entry_point_module("plg_fn_plugin")

        broken = tmp_path / "broken"
        broken.mkdir()
        dist_info(broken, "plg_broken", "plg_broken = plg_missing_module")
        monkeypatch.syspath_prepend(str(broken))
        fresh_plugin_state(monkeypatch)
        argv = ["duel", *TINY, "--data_dir", str(tmp_path / "data")]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err == (
            "error: plugin entry point plg_broken = plg_missing_module (group spinup_poison.plugins of "
            "plg_broken 0.0) cannot be loaded: ModuleNotFoundError: No module named 'plg_missing_module'\n"
        )
        assert not (tmp_path / "data").exists()
    finally:
        sys.modules.pop("plg_fn_plugin", None)


def test_the_mpi_payload_carries_imports_and_ranks_load_them(plugin_dir, tmp_path, monkeypatch):
    sent = {}

    def launch(module, payload, n, extra_env=None):
        sent.update(payload)

    monkeypatch.setattr(mpi, "launch_module", launch)
    cfg = make_config(
        "ppo", imports=["plg_plugin"], cpu=2, attack="plg_every_other", B=1.0, output_dir=str(tmp_path / "r")
    )
    with pytest.raises(RuntimeError, match="ended without writing"):
        launch_on_ranks(cfg)
    assert sent["config"]["imports"] == ["plg_plugin"]

    (tmp_path / "plg_rank_module.py").write_text("LOADED = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    payload = tmp_path / "payload.json"
    config = {**sent["config"], "imports": ["plg_rank_module"]}
    payload.write_text(json.dumps({"algo": "ppo", "config": config}))
    try:
        assert config_from_payload(str(payload)).imports == ("plg_rank_module",)
        assert sys.modules["plg_rank_module"].LOADED
    finally:
        sys.modules.pop("plg_rank_module", None)


@pytest.mark.mpi
@pytest.mark.skipif(
    find_mpiexec() is None or importlib.util.find_spec("mpi4py") is None,
    reason="needs mpi4py and an mpiexec (pip install -e '.[mpi]')",
)
def test_two_mpi_ranks_import_the_plugin(plugin_dir, tmp_path):
    out = tmp_path / "ppo"
    cmd = [sys.executable, "-m", "spinup_poison.run", "ppo", "--import", "plg_plugin"]
    cmd += ["--attack", "plg_every_other", "--B", "1", "--env", "CartPole-v1", "--cpu", "2"]
    cmd += ["--epochs", "1", "--steps_per_epoch", "200", "--num_test_episodes", "1"]
    cmd += ["--train_pi_iters", "2", "--train_v_iters", "2", "--output_dir", str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600)
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    summary = json.load(open(out / "summary.json"))
    assert summary["n_ranks"] == 2 and summary["attack"] == "plg_every_other"
    assert summary["corrupted_steps"] == 100  # every other step of 200, over both ranks
