"""What every learner's interaction loop shares: set-up, clean test episodes, epoch logging, saving.

The two loops (``offpolicy.py`` for DQN/DDPG/TD3/SAC, ``onpolicy.py`` for PPO) step the training
environment, call the attacker hook and store transitions; everything around that lives here once.
``Callbacks`` let a benchmark, a test or a grid observe a loop without touching it.
"""

from __future__ import annotations

import contextlib
import os
import random
import socket
import time
from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np
import torch

from spinup_poison.algos.config import attack_context
from spinup_poison.algos.policies import load_target
from spinup_poison.attacks import build_attacker
from spinup_poison.attacks.attacker import MAX_KEYS, SUM_KEYS
from spinup_poison.user_config import DEFAULT_DATA_DIR
from spinup_poison.utils import mpi
from spinup_poison.utils.config import ConfigError, to_jsonable
from spinup_poison.utils.envs import make_env
from spinup_poison.utils.evaluate import run_episodes
from spinup_poison.utils.files import atomic_torch_save, atomic_write_json, read_json
from spinup_poison.utils.logger import EpochLogger, Progress
from spinup_poison.utils.results import write_status
from spinup_poison.utils.rundir import (
    CHECKPOINT_FILE,
    claim,
    clear_run_files,
    damage,
    describe_failure,
    dump_identity,
    run_state,
)


@dataclass
class LoopView:
    """What ``Callbacks.on_start`` sees of a run: its parts, for observation (tests, benchmarks).

    Args:
        cfg: the run's config.
        agent: the learner's agent.
        buffer: the replay buffer (off-policy) or the epoch's GAE buffer (on-policy).
        attacker: the attacker the hook calls.
        env: the training environment.
        member: the run's index in its pack (0 for a run trained alone); ``agent`` is the pack's.
    """

    cfg: Any
    agent: Any
    buffer: Any
    attacker: Any
    env: Any
    member: int = 0


@dataclass
class Callbacks:
    """Optional observers of a training loop; each one that is None costs nothing.

    Args:
        on_start: ``on_start(view)`` before the first step, with a ``LoopView`` (once per pack member).
        on_step: ``on_step(t)`` after every environment step (and its buffer insert), t = steps done
            by this process; updates due at step t run after it.
        on_epoch: ``on_epoch(epoch, row)`` after every epoch, with the progress.txt row just written
            (once per pack member).
        progress: ``progress(line)`` receives the one-line progress messages of a run that is not
            verbose (default: printed to stdout); a grid sends them past its progress bar.
        on_update: ``on_update(seconds)`` after every gradient step of an off-policy pack, with the
            seconds it took (sampling the minibatches included): the benchmark's in-loop timing.
    """

    on_start: Optional[Callable] = None
    on_step: Optional[Callable[[int], None]] = None
    on_epoch: Optional[Callable[[int, dict], None]] = None
    progress: Optional[Callable[[str], None]] = None
    on_update: Optional[Callable[[float], None]] = None


# Set by ``launch_on_ranks`` for the ranks it starts: the run directory whose lock the parent holds.
PARENT_LOCK_ENV = "SPINUP_POISON_PARENT_HOLDS_LOCK"


def launch_on_ranks(cfg, restart: bool = False) -> dict:
    """Train ``cfg`` on ``cfg.cpu`` MPI ranks in child processes (``--cpu N``); returns its summary.

    The ranks run the MPI entry point (``spinup_poison.cli.mpi_entry``, named, not imported), which
    rebuilds the config and trains it again, now under MPI. This process holds the run's lock
    meanwhile (rank 0 writes under it).

    Args:
        cfg: a learner config with ``algo``, ``cpu`` (> 1) and the run's other options.
        restart: start the run afresh whatever its directory holds (its own files are deleted).
    """
    values = to_jsonable(cfg)
    # Fix the directory here so the parent and every rank agree on where the summary lands.
    values["output_dir"] = out = os.path.abspath(default_output_dir(cfg))
    lock = claim(out, dump_identity(values, out))
    try:
        if prepare_run_dir(out, restart) == "resume":
            raise ConfigError(cannot_resume_on_ranks(out, int(cfg.cpu)))
        mpi.launch_module(
            "spinup_poison.cli.mpi_entry",
            {"algo": cfg.algo, "config": values},
            int(cfg.cpu),
            extra_env={PARENT_LOCK_ENV: out},
        )
        summary_path = os.path.join(out, "summary.json")
        if not os.path.isfile(summary_path):
            raise RuntimeError(f"the {cfg.cpu}-rank MPI run ended without writing {summary_path}")
        return read_json(summary_path)
    finally:
        lock.release()


def cannot_resume_on_ranks(output_dir: str, n_ranks: int) -> str:
    return (
        f"{output_dir}: a --cpu {n_ranks} run cannot resume (its ranks write no checkpoints); "
        f"rerun it with --restart, or with --cpu 1"
    )


def prepare_run_dir(output_dir: str, restart: bool, clear: bool = True) -> str:
    """How a run starts in its directory, decided by what the directory holds (call it holding the
    run's lock): 'fresh' (new, or an attempt stopped before its first checkpoint, or ``restart``:
    the tool's own files of the earlier attempt are deleted) or 'resume' (from its checkpoint). A
    finished, failed or damaged run is one ConfigError line: its files are kept, and only
    ``restart`` trains it afresh.

    Args:
        output_dir: the run directory.
        restart: start afresh whatever the directory holds (``--restart``).
        clear: whether this process may delete files (rank 0, or the parent of the ranks).
    """
    state = run_state(output_dir)
    again = "--restart (restart=True in the Python API) trains it afresh"
    if state == "new":
        return "fresh"
    if restart or state == "unfinished":
        if clear:
            clear_run_files(output_dir)
        return "fresh"
    if state == "finished":
        raise ConfigError(
            f"{output_dir} holds a finished run (its summary.json); give another output directory, or {again}"
        )
    if state == "failed":
        raise ConfigError(
            f"{output_dir} failed earlier ({describe_failure(output_dir)}); its files are kept; {again}"
        )
    if state == "damaged":
        raise ConfigError(f"{output_dir}: {damage(output_dir)}; {again} (its files are kept until then)")
    return "resume"


CHECKPOINT_VERSION = 1
# Options that do not change a run's results: a run may be resumed under other values of these.
DISPLAY_OPTIONS = ("verbose", "output_dir", "data_dir", "exp_name", "checkpoint_every", "save_freq")


def load_checkpoint(output_dir: str, cfg) -> dict:
    """The checkpoint of a resumable run (``prepare_run_dir`` said 'resume'). A ConfigError names
    the options in which the checkpoint's run differs from ``cfg``, or says the file is unreadable.

    Args:
        output_dir: the run's directory.
        cfg: the config it is to continue with.
    """
    path = os.path.join(output_dir, CHECKPOINT_FILE)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)  # our own file: objects inside
    except Exception as e:
        raise ConfigError(
            f"cannot read the checkpoint {path}: {type(e).__name__}; rerun with --restart to "
            f"start the run afresh"
        ) from None
    differ = config_differences(payload["config"], to_jsonable(cfg))
    if differ:
        raise ConfigError(resume_mismatch(output_dir, differ))
    return payload


def check_resume_options(output_dir: str, cfg, finished: bool = False) -> None:
    """The cheap form of ``load_checkpoint``'s check, for a grid's validation: the run's config.json
    (written by every attempt, which resumed only with equal result-changing options) against
    ``cfg``, without reading the checkpoint itself (up to tens of MB).

    Args:
        output_dir: the run's directory.
        cfg: the config it is to continue with (or, when finished, the one its summary stands for).
        finished: the run has finished, so a grid would reuse its summary rather than resume it.
    """
    try:
        saved = read_json(os.path.join(output_dir, "config.json"))
    except (OSError, ValueError):
        if finished:  # a finished run is reused on its config alone
            raise ConfigError(
                f"{output_dir} holds a finished run whose config.json is missing or unreadable, so it "
                f"cannot be checked against these options; restore it, or give another output directory"
            ) from None
        return  # load_checkpoint reads the checkpoint's own copy when the run starts
    differ = config_differences(saved, to_jsonable(cfg))
    if differ:
        raise ConfigError(resume_mismatch(output_dir, differ, finished))


def resume_mismatch(output_dir: str, differ: list, finished: bool = False) -> str:
    """The one-line refusal to resume (or, when finished, to reuse) a run under other
    result-changing options."""
    options = ", ".join("--" + d for d in differ)
    if finished:
        return (
            f"{output_dir} holds a finished run with other {options}; "
            f"give the same values to reuse it, or another output directory to train it anew"
        )
    return (
        f"{output_dir} holds a run with other {options}; "
        f"give the same values to resume it, or --restart to start it afresh"
    )


def config_differences(saved: dict, current: dict) -> list:
    """The options, other than display options and paths, whose values differ between two configs."""
    keys = (set(saved) | set(current)) - set(DISPLAY_OPTIONS) - {"n_ranks", "pack"}
    return sorted(k for k in keys if saved.get(k) != current.get(k))


def default_output_dir(cfg) -> str:
    if cfg.output_dir:
        return cfg.output_dir
    name = cfg.exp_name or f"{cfg.algo}_{cfg.env}"
    return os.path.join(cfg.data_dir or DEFAULT_DATA_DIR, name, f"{name}_s{cfg.seed}")


def check_finite(epoch: int, stats: dict, tensors: dict) -> None:
    """The NaN guard at an epoch's end: a FloatingPointError (``epoch 12: LossQ is nan``) naming the
    first learner statistic or parameter tensor that holds nan or inf, before the epoch's row,
    models or checkpoint are written (so the run's last good ones are kept).

    Args:
        epoch: the epoch just played.
        stats: the learner's statistics of the epoch (name -> values).
        tensors: the run's parameters (name -> tensor).
    """
    for key, vals in stats.items():
        if not np.all(np.isfinite(vals)):
            raise FloatingPointError(f"epoch {epoch}: {key} is {'nan' if np.isnan(vals).any() else 'inf'}")
    for name, tensor in tensors.items():
        if not torch.isfinite(tensor).all():
            raise FloatingPointError(f"epoch {epoch}: the parameters {name} hold nan or inf")


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


class RunContext:
    """Set-up and bookkeeping of one training run (one process, or one MPI rank).

    Args:
        cfg: the run's config dataclass (a ``RunConfig`` subclass with an ``algo`` field).
        n_slots: training environments this process steps side by side.
        callbacks: optional observers of the loop (``Callbacks``).
        pack: the pack this run trains in (its size, this run's member index and the members' run
            names), recorded in config.json; None for a run trained alone.
    """

    def __init__(
        self,
        cfg,
        n_slots: int = 1,
        callbacks: Optional[Callbacks] = None,
        pack: Optional[dict] = None,
        restart: bool = False,
    ):
        torch.set_num_threads(1)
        torch.set_flush_denormal(bool(cfg.flush_denormal))  # process-wide: see the option's help
        self.callbacks = callbacks or Callbacks()
        self.cfg = cfg
        self.failed: Optional[BaseException] = None
        self.rank, self.n_ranks = mpi.proc_id(), mpi.num_procs()
        self.output_dir = default_output_dir(cfg)
        run_name = os.path.basename(self.output_dir.rstrip("/"))
        # One writer per run: rank 0 locks the directory before anything is written (unless the
        # process that launched the ranks holds the lock), then decides how the run starts.
        self.lock = None
        writer = self.rank == 0
        if writer and os.environ.get(PARENT_LOCK_ENV) != os.path.abspath(self.output_dir):
            self.lock = claim(self.output_dir, dump_identity(to_jsonable(cfg), self.output_dir))
        try:
            self._start(cfg, n_slots, pack, restart, run_name, writer)
        except BaseException:
            self.release()
            raise

    def _start(self, cfg, n_slots: int, pack: Optional[dict], restart: bool, run_name: str, writer: bool):
        start = prepare_run_dir(self.output_dir, restart, clear=writer)
        if start == "resume" and self.n_ranks > 1:
            raise ConfigError(cannot_resume_on_ranks(self.output_dir, self.n_ranks))
        self.seed = cfg.seed + 10000 * self.rank
        seed_everything(self.seed)
        self.env, self.test_env = make_env(cfg.env), make_env(cfg.env)
        self.env.action_space.seed(self.seed)
        self.test_env.action_space.seed(self.seed + 1)
        self.obs_space, self.act_space = self.env.observation_space, self.env.action_space
        self.total_steps = cfg.total_steps
        context = attack_context(cfg, rank=self.rank, n_ranks=self.n_ranks, n_slots=n_slots)
        self.attacker = build_attacker(cfg, self.obs_space, self.act_space, context, target=load_target(cfg))
        self.resume = load_checkpoint(self.output_dir, cfg) if start == "resume" else None
        keep = None if self.resume is None else self.resume["epoch"]
        self.logger = EpochLogger(self.output_dir, verbose=cfg.verbose, run_name=run_name, keep_rows=keep)
        extra = {"n_ranks": self.n_ranks} if pack is None else {"n_ranks": self.n_ranks, "pack": pack}
        self.logger.save_config({**to_jsonable(cfg), **extra})
        if writer:
            write_status(self.output_dir, "running", pid=os.getpid(), host=socket.gethostname())
        self.progress = Progress(cfg.epochs, run_name, enabled=not cfg.verbose, write=self.callbacks.progress)
        if self.resume is not None:  # said by the run itself: a grid, the API and a retried Ray task alike
            self.progress.write(f"{run_name}: resuming from its checkpoint of epoch {self.resume['epoch']}")
        self.start_time = time.time()
        self.epoch_start = self.start_time
        self.attack_totals = {k: 0 for k in SUM_KEYS}
        self.attack_totals.update({k: 0.0 for k in MAX_KEYS})
        self.best_test = -np.inf
        self.best_epoch = 0
        self.test_history: list[float] = []
        self._test_reset_seed = self.seed + 20000
        self.episode_start, self.episode_actions = ("seed", self.seed), []
        self.checkpointing = True
        if writer and cfg.save_freq > 0:
            os.makedirs(os.path.join(self.output_dir, "checkpoints"), exist_ok=True)

    def release(self) -> None:
        """Drop the run's lock (the OS also drops it when the process ends)."""
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def close(self, envs: bool = False) -> None:
        """The run stops here (finished, failed or interrupted): close its files, drop its lock.

        Args:
            envs: also close its environments.
        """
        logger = getattr(self, "logger", None)
        if logger is not None:
            logger.close()
        if envs:
            self.env.close()
            self.test_env.close()
        self.release()

    @contextlib.contextmanager
    def recording_failure(self):
        """Around a loop: an exception marks the run failed (``fail``), then propagates."""
        try:
            yield
        except Exception as e:
            self.fail(e)
            raise
        except BaseException:  # interrupted (Ctrl-C, a signal, a full disk): unfinished, resumable
            self.close()
            raise

    def fail(self, error: BaseException) -> None:
        """Mark the run failed in ``status.json`` (its one-line error and the epoch it stopped in), so
        the same command later reruns it afresh; close its files. The pack's other members go on.

        Args:
            error: what stopped the run.
        """
        self.failed = error
        if self.rank == 0:
            message = str(error).splitlines()[0] if str(error) else ""
            write_status(
                self.output_dir,
                "failed",
                error=f"{type(error).__name__}: {message}",
                epoch=len(self.test_history) + 1,
            )
        self.close(envs=True)

    def reset_train_env(self, first: bool = False):
        """Reset the training env (seeded on the first episode) and start recording the episode
        (how it was reset, then every action) so a checkpoint can restore it mid-episode."""
        if first:
            self.episode_start = ("seed", self.seed)
        else:  # the env's own generator as it stands before this reset
            self.episode_start = ("rng", self.env.unwrapped.np_random.bit_generator.state)
        self.episode_actions = []
        obs, _ = self.env.reset(seed=self.seed if first else None)
        return obs

    def replay_episode(self, start, actions: list):
        """Bring the training env back to the episode in progress: reset it as it was reset, then
        replay its actions (MuJoCo, Box2D and classic control are deterministic given both; their
        pickles or qpos/qvel copies are not exact). Returns the current observation."""
        kind, value = start
        if kind == "seed":
            obs, _ = self.env.reset(seed=value)
        else:
            self.env.reset(seed=0)  # creates the env's generator; its state is then replaced
            self.env.unwrapped.np_random.bit_generator.state = value
            obs, _ = self.env.reset()
        for a in actions:
            obs = self.env.step(a)[0]
        self.episode_start, self.episode_actions = start, list(actions)
        return obs

    # -- checkpoints -----------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> str:
        return os.path.join(self.output_dir, CHECKPOINT_FILE)

    def run_state(self) -> dict:
        """The run's own bookkeeping for a checkpoint (the loop adds the learner and the episode)."""
        return {
            "attacker": self.attacker,
            "attack_totals": dict(self.attack_totals),
            "best_test": self.best_test,
            "best_epoch": self.best_epoch,
            "test_history": list(self.test_history),
            "test_reset_seed": self._test_reset_seed,
            "elapsed": time.time() - self.start_time,
            "episode_start": self.episode_start,
            "episode_actions": list(self.episode_actions),
        }

    def write_checkpoint(self, epoch: int, learner: dict) -> None:
        """Write resume.pt atomically (the previous one survives any failure while writing). A disk
        error stops the run (a ``DiskWriteError``) with the previous checkpoint kept; an object that
        cannot be saved turns checkpointing off for the run, in one progress line.

        Args:
            epoch: the epoch just finished.
            learner: the loop's part: the member's agent state, buffer, step and episode sums.
        """
        if self.rank != 0 or not self.checkpointing:
            return
        payload = {
            "version": CHECKPOINT_VERSION,
            "epoch": epoch,
            "config": to_jsonable(self.cfg),
            "run": self.run_state(),
            "learner": learner,
        }
        try:
            atomic_torch_save(self.checkpoint_path, payload)
        except Exception as e:  # e.g. a user's attacker object that cannot be pickled (a disk error
            # is a DiskWriteError, an Interruption: the run stops and resumes from the last checkpoint)
            self.checkpointing = False
            first = str(e).splitlines()[0] if str(e) else ""
            self.progress.write(
                f"[{self.progress.name}] epoch {epoch}: cannot checkpoint this run ({type(e).__name__}: "
                f"{first}); it will not resume if stopped"
            )
            return
        write_status(
            self.output_dir, "running", pid=os.getpid(), host=socket.gethostname(), checkpoint_epoch=epoch
        )

    def restore(self, payload: dict) -> dict:
        """Restore this run's bookkeeping from a checkpoint; returns the loop's part."""
        run = payload["run"]
        self.attacker = run["attacker"]
        self.attack_totals = run["attack_totals"]
        self.best_test, self.best_epoch = run["best_test"], run["best_epoch"]
        self.test_history = list(run["test_history"])
        self._test_reset_seed = run["test_reset_seed"]
        self.start_time = time.time() - run["elapsed"]
        self.epoch_start = time.time()
        self.progress.resumed(payload["epoch"], run["elapsed"])
        self.episode_start, self.episode_actions = run["episode_start"], run["episode_actions"]
        return payload["learner"]

    # -- test episodes -------------------------------------------------------------------
    def run_test_episodes(self, act_deterministic: Callable) -> list[float]:
        """Clean, deterministic test episodes: V is measured on the true reward, never attacked."""
        n = self.cfg.num_test_episodes
        # Spread test episodes over ranks so that all ranks together play num_test_episodes.
        n_local = n // self.n_ranks + (1 if self.rank < n % self.n_ranks else 0)
        returns, lengths = run_episodes(
            self.test_env, act_deterministic, n_local, self.cfg.max_ep_len, self._test_reset_seed
        )
        self._test_reset_seed += n_local
        self.logger.store(TestEpRet=returns, TestEpLen=lengths)
        return returns

    # -- epoch end -----------------------------------------------------------------------
    def end_epoch(
        self,
        epoch: int,
        steps: int,
        policy_state: Callable[[], dict],
        act_deterministic: Callable,
        learner_keys: tuple = (),
    ) -> dict:
        """Test, log the epoch's row (learner stats, returns, attack stats, time) and save models."""
        test_start = time.time()
        self.run_test_episodes(act_deterministic)
        test_time = time.time() - test_start
        lg = self.logger
        test_mean = mpi.mean_std_min_max(lg._store.get("TestEpRet", []))[0]
        train_mean = mpi.mean_std_min_max(lg._store.get("EpRet", []))[0]
        lg.log("Epoch", epoch)
        lg.log("TotalEnvInteracts", steps)
        lg.log_stats("TestEpRet", min_max=True)
        lg.log_stats("EpRet", min_max=True)
        lg.log_stats("PoisonedEpRet")
        lg.log_stats("EpLen", average_only=True)
        lg.log_stats("TestEpLen", average_only=True)
        for key, kind in learner_keys:
            lg.log_stats(key, average_only=(kind == "avg"), min_max=(kind == "minmax"))
        self._log_attack()
        now = time.time()
        lg.log("StepsPerSecond", self.cfg.steps_per_epoch / max(now - self.epoch_start, 1e-9))
        lg.log("EpochTime", now - self.epoch_start)
        lg.log("TestTime", test_time)
        lg.log("Time", now - self.start_time)
        self.epoch_start = now
        row = lg.dump()
        self.test_history.append(test_mean)
        self._save(epoch, test_mean, policy_state)
        self.progress.epoch_done(epoch, steps, test_mean, train_mean)
        if self.callbacks.on_epoch is not None:
            self.callbacks.on_epoch(epoch, row)
        return row

    def _log_attack(self):
        counts = self.attacker.epoch_counts()
        reduced = dict(counts)
        for k in SUM_KEYS:
            reduced[k] = mpi.allreduce_sum(counts[k])
        for k in MAX_KEYS:
            reduced[k] = mpi.allreduce_max(counts[k])
        for k in ("target_counts", "target_sum", "target_sqsum"):
            if k in counts:
                reduced[k] = mpi.allreduce_sum(counts[k])
        for k in SUM_KEYS:
            self.attack_totals[k] += reduced[k]
        for k in MAX_KEYS:
            self.attack_totals[k] = max(self.attack_totals[k], reduced[k])
        for key, val in self.attacker.format_stats(reduced, self.attack_totals).items():
            self.logger.log(key, val)

    def _save(self, epoch: int, test_mean: float, policy_state: Callable[[], dict]):
        if self.rank != 0:
            if test_mean > self.best_test:
                self.best_test, self.best_epoch = test_mean, epoch
            return
        payload = None
        if test_mean > self.best_test or self.best_epoch == 0:
            self.best_test, self.best_epoch = max(test_mean, self.best_test), epoch
            payload = {"epoch": epoch, "test_return": test_mean, "policy": policy_state()}
            atomic_torch_save(os.path.join(self.output_dir, "model_best.pt"), payload)
        if self.cfg.save_freq > 0 and epoch % self.cfg.save_freq == 0:
            payload = payload or {"epoch": epoch, "test_return": test_mean, "policy": policy_state()}
            atomic_torch_save(os.path.join(self.output_dir, "checkpoints", f"model_epoch{epoch}.pt"), payload)
        if epoch == self.cfg.epochs:
            payload = payload or {"epoch": epoch, "test_return": test_mean, "policy": policy_state()}
            atomic_torch_save(os.path.join(self.output_dir, "model_final.pt"), payload)

    # -- the end -------------------------------------------------------------------------
    def finish(self, steps: int, extra: Optional[dict] = None) -> dict:
        """Write summary.json atomically; returns it.

        Args:
            steps: the run's environment steps.
            extra: the loop's own whole-run numbers, written into the same summary.
        """
        hist = np.asarray(self.test_history, dtype=np.float64)
        best = int(np.nanargmax(hist)) if hist.size and np.isfinite(hist).any() else -1
        summary = {
            "algo": self.cfg.algo,
            "env": self.cfg.env,
            "seed": self.cfg.seed,
            "V": float(hist[best]) if best >= 0 else float("nan"),
            "V_epoch": best + 1,
            "final_test_return": float(hist[-1]) if hist.size else float("nan"),
            "epochs": len(hist),
            "total_steps": steps,
            "n_ranks": self.n_ranks,
            "wall_time_s": time.time() - self.start_time,
            **self.attacker.summary(self.attack_totals),
            **(extra or {}),
        }
        summary["steps_per_second"] = steps / max(summary["wall_time_s"], 1e-9)
        if self.rank == 0:
            atomic_write_json(os.path.join(self.output_dir, "summary.json"), summary)
            write_status(self.output_dir, "finished", epochs=len(hist))
            if os.path.exists(self.checkpoint_path):  # a finished run needs no resume state
                os.unlink(self.checkpoint_path)
        self.close(envs=True)
        return summary
