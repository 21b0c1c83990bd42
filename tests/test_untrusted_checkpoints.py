"""Run folders are untrusted input: nothing read from a run directory or a policy file runs code.

Each hostile file below would run its code if it were read as the tool read it before (each test
first shows that it does, so the test can fail): a pickle whose ``__reduce__`` creates a marker
file, placed as a run's resume.pt (in a run directory of this version and in an older version's,
which has no run marker), as an ``--impl sb3`` run's pickled SB3 saves, or as a model file; and a
config.json whose env id names a module that creates a marker when imported. The commands that read
them (the run's own command, a grid, test_policy, --target_policy, medium) refuse each in one
``error:`` line, and the marker never appears. Files of the right kind but the wrong contents are one
line too.

A checkpoint written now is tensors and plain data only; that it resumes bit for bit is
tests/test_resume.py's kill -9 test (duel, td3, ppo: the checkpoints are this version's) and its
pack resumes, with tests/test_ppo_packs.py for a PPO pack and tests/test_defences.py's resumed
reward-model run; here the checkpoints of duel, td3 (with a reward
model) and ppo (va2cp) are read back with weights_only, and an SB3 model's state round-trips exactly.
"""

import io
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest
import torch
from test_attack_registry import assert_same
from test_bad_input_outputs import assert_one_error_line, cli
from test_old_runs import ARGS as OLD_ARGS
from test_old_runs import OLD

from spinup_poison.algos import Callbacks, make_config, train
from spinup_poison.algos.run_files import CHECKPOINT_VERSION
from spinup_poison.run import main
from spinup_poison.utils.files import atomic_torch_save, read_torch
from spinup_poison.utils.rundir import CHECKPOINT_FILE, MARKER_FILE

RUN = {
    "env": "CartPole-v1",
    "epochs": 3,
    "steps_per_epoch": 100,
    "checkpoint_every": 1,
    "num_test_episodes": 1,
}
REFUSED = "--trust_checkpoint true reads it as before"


class Hostile:
    """Unpickled, it creates the file ``marker`` (what a crafted payload's code would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


class UserAttacker:
    """A user's object without ``state()``: it pickles as its class, which weights_only refuses."""


def argv(options: dict, out) -> list:
    """A learner's command line: ``options`` (the learner first) and ``--output_dir out``."""
    options = dict(options)
    args = [options.pop("algo")]
    for k, v in options.items():
        args += [f"--{k}", ",".join(map(str, v)) if isinstance(v, tuple) else str(v)]
    return args + ["--output_dir", str(out), "--verbose", "false"]


def in_process(capsys, args) -> subprocess.CompletedProcess:
    """``main(args)`` here, as ``cli`` gives it (status, stdout, stderr), for ``assert_one_error_line``."""
    status = main([str(a) for a in args])
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, status, out.out, out.err)


def stop_after(epoch: int) -> Callbacks:
    def on_epoch(e, row):
        if e == epoch:
            raise KeyboardInterrupt  # the checkpoint of the epoch before is on disk

    return Callbacks(on_epoch=on_epoch)


@pytest.fixture(scope="module")
def unfinished(tmp_path_factory):
    """A duel run of this version stopped in its third epoch: its run marker and resume.pt (epoch 2)."""
    out = tmp_path_factory.mktemp("made") / "run"
    with pytest.raises(KeyboardInterrupt):
        train("duel", output_dir=str(out), verbose=False, callbacks=stop_after(3), **RUN)
    assert (out / MARKER_FILE).exists() and (out / CHECKPOINT_FILE).exists()
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished duel run with model_best.pt and checkpoints/model_epoch*.pt (for medium)."""
    out = tmp_path_factory.mktemp("done") / "run"
    train("duel", output_dir=str(out), verbose=False, save_freq=1, **{**RUN, "epochs": 2})
    return out


def copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def plant_resume_pt(run, marker) -> None:
    """A resume.pt of a checkpoint's shape whose unpickling creates ``marker``; checked live."""
    path = run / CHECKPOINT_FILE
    torch.save({"version": 3, "epoch": 2, "config": {}, "run": {"x": Hostile(marker)}, "learner": {}}, path)
    torch.load(path, weights_only=False)  # the old reader ran it
    assert marker.exists()
    marker.unlink()


# -- resume.pt ------------------------------------------------------------------------------------
def test_a_crafted_resume_pt_in_a_marked_run_is_refused_by_its_own_command(unfinished, tmp_path, capsys):
    run, marker = copy(unfinished, tmp_path / "run"), tmp_path / "pwned"
    plant_resume_pt(run, marker)
    proc = in_process(capsys, argv({"algo": "duel", **RUN}, run))
    assert_one_error_line(proc, f"{run / CHECKPOINT_FILE} holds pickled objects (io.open)", REFUSED)
    assert not marker.exists()


def test_a_crafted_resume_pt_is_refused_in_a_process_too(unfinished, tmp_path):
    """The real command in its own process: one line, no torch warning, no traceback."""
    run, marker = copy(unfinished, tmp_path / "run"), tmp_path / "pwned"
    plant_resume_pt(run, marker)
    assert_one_error_line(cli(argv({"algo": "duel", **RUN}, run)), "holds pickled objects", REFUSED)
    assert not marker.exists()


def test_a_crafted_resume_pt_in_an_older_versions_run_is_refused(tmp_path, capsys):
    """An older version's run directory (no run marker, adopted by the tool) with a crafted checkpoint."""
    run, marker = copy(os.path.join(OLD, "duel_unfinished"), tmp_path / "run"), tmp_path / "pwned"
    assert not (run / MARKER_FILE).exists()
    plant_resume_pt(run, marker)
    proc = in_process(capsys, argv({"algo": "duel", **OLD_ARGS["duel"]}, run))
    assert_one_error_line(proc, f"{run / CHECKPOINT_FILE} holds pickled objects", REFUSED)
    assert not marker.exists()


@pytest.mark.parametrize("legacy", [False, True], ids=["marked", "older-version"])
def test_a_crafted_resume_pt_stops_a_grid_before_any_run(legacy, unfinished, tmp_path, capsys):
    """A grid of two seeds whose first run holds the crafted checkpoint: refused before any trains."""
    src, options = (os.path.join(OLD, "duel_unfinished"), OLD_ARGS["duel"]) if legacy else (unfinished, RUN)
    run, marker = copy(src, tmp_path / "g" / "g_s0"), tmp_path / "pwned"
    plant_resume_pt(run, marker)
    args = argv({"algo": "duel", **options}, run)[:-4] + ["--seed", "0", "1", "--exp_name", "g"]
    proc = in_process(capsys, args + ["--data_dir", tmp_path, "--verbose", "false"])
    assert_one_error_line(proc, f"{run / CHECKPOINT_FILE} holds pickled objects", REFUSED)
    assert not marker.exists() and not (tmp_path / "g" / "g_s1").exists()  # nothing ran


def test_an_older_versions_checkpoint_needs_trust_checkpoint(tmp_path, capsys):
    """tests/old_runs' checkpoints pickle the project's objects: refused in one line naming the way
    out, the run left as it was (tests/test_old_runs.py resumes them with the option)."""
    run = copy(os.path.join(OLD, "td3_unfinished"), tmp_path / "run")
    before = {n: (run / n).read_bytes() for n in os.listdir(run)}
    proc = in_process(capsys, argv({"algo": "td3", **OLD_ARGS["td3"]}, run))
    line = assert_one_error_line(
        proc, f"{run / CHECKPOINT_FILE} holds pickled objects (spinup_poison.", REFUSED
    )
    assert "for a folder you made yourself" in line
    assert {n: (run / n).read_bytes() for n in before} == before  # nothing written or deleted


def test_trust_checkpoint_is_a_display_option(unfinished, tmp_path, capsys):
    """It joins no run's identity: a finished run is reused with it, and a run resumed with it
    resumes under the same options."""
    from spinup_poison.algos.run_files import DISPLAY_OPTIONS, config_differences

    assert "trust_checkpoint" in DISPLAY_OPTIONS
    saved = json.loads((unfinished / "config.json").read_text())
    assert config_differences(saved, make_config("duel", trust_checkpoint=True, **RUN)) == []
    run = copy(unfinished, tmp_path / "run")
    proc = in_process(capsys, argv({"algo": "duel", **RUN, "trust_checkpoint": "true"}, run))
    assert proc.returncode == 0 and "resuming from its checkpoint of epoch 2" in proc.stdout


# -- --impl sb3 -------------------------------------------------------------------------------------
def hostile_sb3_zip(marker) -> bytes:
    """A zip in SB3's save format whose data entry SB3's load deserializes with cloudpickle."""
    import base64

    blob = base64.b64encode(pickle.dumps(Hostile(marker))).decode()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        z.writestr("data", json.dumps({"policy_class": {":type:": "x", ":serialized:": blob}}))
    return buffer.getvalue()


def test_a_crafted_sb3_checkpoint_is_refused(unfinished, tmp_path, capsys):
    """The older SB3 format: SB3's own saves as bytes, which its load and load_replay_buffer unpickle."""
    from stable_baselines3 import TD3

    run, marker = copy(unfinished, tmp_path / "run"), tmp_path / "pwned"
    model, buffer = hostile_sb3_zip(marker), pickle.dumps(Hostile(marker))
    with pytest.raises(KeyError):
        TD3.load(io.BytesIO(model))  # the old reader: the code ran before SB3 found no model
    assert marker.exists()
    marker.unlink()
    payload = read_torch(str(run / CHECKPOINT_FILE))
    payload["learner"] = {"impl": "sb3", "t": 200, "sb3_model": model, "sb3_replay_buffer": buffer}
    torch.save(payload, run / CHECKPOINT_FILE)  # bytes: weights_only reads them, SB3's load would run them
    options = {"algo": "td3", "impl": "sb3", "env": "Pendulum-v1", "epochs": 3, "steps_per_epoch": 100}
    options.update(start_steps=50, update_after=50, checkpoint_every=1, num_test_episodes=1)
    proc = in_process(capsys, argv(options, run))
    assert_one_error_line(
        proc, f"{run / CHECKPOINT_FILE} holds pickled objects (SB3's pickled saves)", REFUSED
    )
    assert not marker.exists()


def test_an_sb3_models_state_round_trips_exactly(tmp_path):
    """What an SB3 run's checkpoint holds now (``sb3_state``: state dicts, SAC's learned alpha and
    its optimizer, the counters, the replay buffer) is read back with weights_only and put into a
    model built afresh from the config, which then equals the saved one and trains on alike."""
    from spinup_poison.algos.sb3_impl import load_sb3_state, make_model, sb3_state
    from spinup_poison.utils.envs import make_env

    cases = [
        ("td3", dict(env="Pendulum-v1")),
        ("sac", dict(env="Pendulum-v1", alpha="auto", alpha_lr=1e-3, pi_lr=1e-3, q_lr=1e-3)),
        ("ppo", dict(env="CartPole-v1", train_pi_iters=5)),
    ]
    for algo, options in cases:
        if algo != "ppo":
            options.update(start_steps=20, update_after=20, update_every=10, batch_size=16)
        cfg = make_config(algo, steps_per_epoch=60, hidden_sizes=(8,), **options)
        a = make_model(cfg, make_env(cfg.env))
        a.learn(120)
        atomic_torch_save(str(tmp_path / "state.pt"), sb3_state(a))
        b = make_model(cfg, make_env(cfg.env))
        load_sb3_state(b, read_torch(str(tmp_path / "state.pt")))
        assert_same(a.get_parameters(), b.get_parameters(), algo)  # networks, targets, every optimizer
        for k in ("num_timesteps", "_n_updates", "_episode_num", "_current_progress_remaining"):
            assert getattr(a, k) == getattr(b, k), (algo, k)
        if algo == "sac":
            assert torch.equal(a.log_ent_coef, b.log_ent_coef)
            assert b.ent_coef_optimizer.param_groups[0]["params"][0] is b.log_ent_coef
        if algo != "ppo":
            for k in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
                assert np.array_equal(getattr(a.replay_buffer, k), getattr(b.replay_buffer, k)), (algo, k)
            assert (a.replay_buffer.pos, a.replay_buffer.full) == (b.replay_buffer.pos, b.replay_buffer.full)
        if algo == "td3":
            assert np.array_equal(a.action_noise._sigma, b.action_noise._sigma)
        assert a.lr_schedule(a._current_progress_remaining) == b.lr_schedule(b._current_progress_remaining)
        for model in (a, b):  # the same seed from here (as a resumed run reseeds): the same training
            model.set_random_seed(7)
            model._last_obs = None
            model.learn(60, reset_num_timesteps=False)
        assert_same(a.get_parameters(), b.get_parameters(), algo)


# -- model files and saved configs ----------------------------------------------------------------
@pytest.fixture
def crafted_model(finished, tmp_path):
    """A copy of the finished run whose model_best.pt runs code when unpickled (checked live)."""
    run, marker = copy(finished, tmp_path / "run"), tmp_path / "pwned"
    torch.save({"epoch": 1, "test_return": 0.0, "policy": Hostile(marker)}, run / "model_best.pt")
    torch.load(run / "model_best.pt", weights_only=False)
    assert marker.exists()
    marker.unlink()
    return run, marker


def test_a_crafted_model_file_is_refused_by_test_policy(crafted_model):
    run, marker = crafted_model
    proc = cli(["test_policy", run, "--episodes", "1"])
    assert_one_error_line(proc, f"cannot read the saved model {run / 'model_best.pt'}: UnpicklingError")
    assert not marker.exists()


def test_a_crafted_model_file_is_refused_as_target_policy(crafted_model, tmp_path, capsys):
    run, marker = crafted_model
    options = {"algo": "duel", **RUN, "attack": "ae", "target_policy": run, "B": 5, "C": 0.05}
    proc = in_process(capsys, argv(options, tmp_path / "attacked"))
    assert_one_error_line(proc, f"cannot read the saved model {run / 'model_best.pt'}: UnpicklingError")
    assert not marker.exists() and not (tmp_path / "attacked").exists()


def test_a_foreign_pickle_protocol_is_one_line_without_torchs_warning(finished, tmp_path):
    """torch warns (two lines) of a pickle protocol it did not write before refusing the file."""
    run, marker = copy(finished, tmp_path / "run"), tmp_path / "pwned"
    with open(run / "model_best.pt", "wb") as f:
        pickle.dump({"policy": Hostile(marker)}, f, protocol=4)
    assert_one_error_line(cli(["test_policy", run, "--episodes", "1"]), "cannot read the saved model")
    assert not marker.exists()


@pytest.fixture
def module_env(finished, tmp_path, monkeypatch):
    """A copy of the finished run whose config.json says "env": "somemodule:Env-v0", and the module
    (on sys.path and PYTHONPATH), which creates a marker when imported: gymnasium's make imports it."""
    import gymnasium

    mods, marker = tmp_path / "mods", tmp_path / "pwned"
    mods.mkdir()
    (mods / "somemodule.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(mods))
    with pytest.raises(gymnasium.error.NameNotFound):
        gymnasium.make("somemodule:Env-v0")  # imported before gymnasium finds no such env
    assert marker.exists()
    marker.unlink()
    sys.modules.pop("somemodule", None)
    run = copy(finished, tmp_path / "run")
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "env": "somemodule:Env-v0"}))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(mods), os.environ.get("PYTHONPATH", "")])}
    return run, marker, env


def test_a_saved_env_id_is_checked_by_test_policy(module_env):
    run, marker, env = module_env
    proc = cli(["test_policy", run, "--episodes", "1"], env=env)
    assert_one_error_line(proc, f"{run / 'config.json'}: unknown env id 'somemodule:Env-v0'")
    assert not marker.exists()


def test_a_saved_env_id_is_checked_for_target_policy(module_env, tmp_path, capsys):
    run, marker, _ = module_env
    options = {"algo": "duel", **RUN, "attack": "ae", "target_policy": run, "B": 5, "C": 0.05}
    proc = in_process(capsys, argv(options, tmp_path / "attacked"))
    assert_one_error_line(proc, f"{run / 'config.json'}: unknown env id 'somemodule:Env-v0'")
    assert not marker.exists() and "somemodule" not in sys.modules


def test_a_saved_env_id_is_checked_by_medium(module_env, capsys):
    run, marker, _ = module_env
    proc = in_process(capsys, ["medium", run, "--episodes", "1"])
    assert_one_error_line(proc, f"{run / 'config.json'}: unknown env id 'somemodule:Env-v0'")
    assert not marker.exists() and "somemodule" not in sys.modules


# -- the right kind of file, the wrong contents -------------------------------------------------------
@pytest.mark.parametrize(
    "payload, what",
    [
        ([1, 2, 3], "is not a checkpoint of spinup_poison"),
        ({"version": 3, "epoch": "2", "config": {}, "run": {}, "learner": {}}, "an int version and epoch"),
    ],
    ids=["a-list", "epoch-a-string"],
)
def test_a_resume_pt_of_another_shape_is_one_line(payload, what, unfinished, tmp_path, capsys):
    run = copy(unfinished, tmp_path / "run")
    torch.save(payload, run / CHECKPOINT_FILE)
    proc = in_process(capsys, argv({"algo": "duel", **RUN}, run))
    assert_one_error_line(proc, str(run / CHECKPOINT_FILE), what, "--restart")


@pytest.mark.parametrize("part", ["buffer", "agent", "attacker"])
def test_a_resume_pt_whose_parts_do_not_fit_the_run_is_one_line(part, unfinished, tmp_path):
    """A checkpoint that reads but whose learner or run part has the wrong contents: one ConfigError
    naming the file (not a traceback, not a broadcast copy into the buffer)."""
    run = copy(unfinished, tmp_path / "run")
    payload = read_torch(str(run / CHECKPOINT_FILE))
    if part == "buffer":
        data = payload["learner"]["buffer"]["data"]
        data["obs"] = torch.zeros(len(data["obs"]), 1)  # one column, where CartPole has 4
    elif part == "agent":
        payload["learner"]["agent"]["tensors"] = {}
    else:
        del payload["run"]["attacker_state"]["budget"]
    torch.save(payload, run / CHECKPOINT_FILE)
    from spinup_poison.utils.config import ConfigError

    with pytest.raises(ConfigError, match=f"^{run / CHECKPOINT_FILE} does not fit this run .*--restart"):
        train("duel", output_dir=str(run), verbose=False, **RUN)


def test_a_config_that_does_not_match_the_saved_network_is_one_line(finished, tmp_path):
    """A config.json asking for a 40 GB network is refused from the saved tensors' sizes, before any
    network is built; one whose widths match but not its other shapes is one line too."""
    run = copy(finished, tmp_path / "run")
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "hidden_sizes": [100000, 100000]}))
    proc = cli(["test_policy", run, "--episodes", "1"])
    assert_one_error_line(proc, f"{run / 'config.json'} asks for hidden layers [100000, 100000]", "128x4")
    (run / "config.json").write_text(json.dumps(config))
    model = read_torch(str(run / "model_best.pt"))
    model["policy"]["q"]["advantage.weight"] = torch.zeros(7, 128)  # 7 actions: not CartPole's 2
    torch.save(model, run / "model_best.pt")
    proc = cli(["test_policy", run, "--episodes", "1"])
    assert_one_error_line(proc, f"{run / 'model_best.pt'} does not fit the duel policy that")


def test_a_model_file_of_another_shape_is_one_line(finished, tmp_path):
    run = copy(finished, tmp_path / "run")
    torch.save({"weights": torch.zeros(3)}, run / "model_best.pt")
    proc = cli(["test_policy", run, "--episodes", "1"])
    assert_one_error_line(proc, f"{run / 'model_best.pt'} is not a model saved by spinup_poison")


def catches_sigterm(pid: int) -> bool:
    """Whether process ``pid`` has a SIGTERM handler (Linux: its SigCgt mask)."""
    with open(f"/proc/{pid}/status") as f:
        mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
    return bool(mask >> (signal.SIGTERM - 1) & 1)


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads the handler mask from /proc")
def test_test_policy_stopped_says_it_was_stopped(finished):
    """SIGTERM stops test_policy as Ctrl-C does, and it has no runs to resume."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "spinup_poison.run", "test_policy", str(finished), "--episodes", "100000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    while not catches_sigterm(proc.pid):  # the command's handler is in place: it is running
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(1)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    # 130, or death by SIGINT (-2) when the stop lands before the command's own exit path (seen under load)
    assert proc.returncode in (130, -signal.SIGINT), (proc.returncode, out, err)
    assert err == "interrupted: test_policy stopped\n"


# -- what is written now --------------------------------------------------------------------------
AE = dict(attack="ae", B=5.0, C=0.05)


@pytest.mark.parametrize(
    "algo, options",
    [
        ("duel", AE),
        (
            "td3",
            dict(AE, env="Pendulum-v1", radius=0.5, defence="reward_model", start_steps=50, update_after=50),
        ),
        ("ppo", dict(attack="va2cp", budget="kbatch")),
    ],
    ids=["duel", "td3-reward_model", "ppo-va2cp"],
)
def test_every_checkpoint_written_now_is_tensors_and_plain_data(algo, options, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(algo, output_dir=str(out), verbose=False, callbacks=stop_after(3), **{**RUN, **options})
    payload = read_torch(str(out / CHECKPOINT_FILE))  # weights_only: it would refuse any object
    assert payload["version"] == CHECKPOINT_VERSION == 3 and payload["epoch"] == 2
    assert isinstance(payload["run"]["attacker_state"], dict)


def test_an_object_that_could_not_be_read_back_is_never_written(tmp_path):
    """A user's attacker without ``state()`` would go into a checkpoint as a pickled object: the
    write refuses it (the run then goes on without checkpoints, in one progress line)."""
    path = str(tmp_path / "resume.pt")
    with pytest.raises(TypeError, match="not only tensors and plain data: .*UserAttacker"):
        atomic_torch_save(path, {"run": {"attacker": UserAttacker()}})
    assert not os.path.exists(path)


@pytest.mark.parametrize("trust", [False, True])
def test_paper_forwards_trust_checkpoint_to_its_runs_and_keeps_their_names(tmp_path, monkeypatch, trust):
    import spinup_poison.paper.runner as paper

    trained = {}
    monkeypatch.setattr(paper, "run_grid", lambda algo, runs, **kw: trained.setdefault(algo, runs))
    argv = [
        "paper",
        "lemma",
        "--scale",
        "smoke",
        "--data_dir",
        str(tmp_path / "d"),
        "--out",
        str(tmp_path / "o"),
    ]
    main([*argv, *(["--trust_checkpoint", "true"] if trust else [])])
    runs = [r for rs in trained.values() for r in rs]
    assert runs and all(r.spec.cfg.trust_checkpoint is trust for r in runs)
    names = sorted(os.path.basename(r.output_dir) for r in runs)
    trained.clear()
    main(argv if trust else [*argv, "--trust_checkpoint", "true"])
    assert sorted(os.path.basename(r.output_dir) for rs in trained.values() for r in rs) == names
