"""What every learner's interaction loop shares: the run around it (``RunContext``), the NaN guard,
the epoch's end, and the observers of a loop.

The two loops (``offpolicy.py`` for DQN/DDPG/TD3/SAC, ``onpolicy.py`` for PPO) step their training
environments through ``recorder.StepRecorder`` (env step, NaN guard, attacker hook, returns,
episodes) and store transitions in their own buffers; the run's files are ``run_files.RunFiles``;
everything around them (test episodes, epoch logging, saving, the summary) lives here once.
``Callbacks`` let a benchmark, a test or a grid observe a loop without touching it.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import random
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Optional

import gymnasium
import numpy as np
import torch

from spinup_poison import __version__
from spinup_poison.algos.config import attack_context, defence_context, evasion_gate
from spinup_poison.algos.policies import load_target
from spinup_poison.algos.recorder import Episode, StepRecorder, legacy_recorder_state
from spinup_poison.algos.run_files import RunFiles, bad_checkpoint
from spinup_poison.attacks import build_attacker
from spinup_poison.attacks.attacker import MAX_KEYS, SUM_KEYS
from spinup_poison.defences import build_defence, defence_stats
from spinup_poison.defences.base import STAT_KEYS
from spinup_poison.utils import mpi
from spinup_poison.utils.config import ConfigError, to_jsonable
from spinup_poison.utils.envs import make_env
from spinup_poison.utils.evaluate import TEST_SEED_OFFSET, is_test_epoch, run_episodes
from spinup_poison.utils.logger import EpochLogger, Progress
from spinup_poison.utils.tracking import make_trackers


def cpu_model(cpuinfo: str = "/proc/cpuinfo") -> str:
    """This machine's CPU: the kernel's model name (``/proc/cpuinfo``) with its family and model
    numbers where the kernel gives them, else ``platform``'s guess. The numbers are kept because a
    virtual machine's name can be generic: two 2-vCPU machines both named "AMD EPYC" (an AVX2 kind
    and a family-26 AVX-512 kind) train the same runs 2.4 to 3.2 times apart per CPU-second, and
    ``paper list`` and the VA2C-P timings compare runs by this string.

    Args:
        cpuinfo: the file to read (the kernel's; a test's own).
    """
    fields: dict = {}
    try:
        with open(cpuinfo) as f:
            for line in f:
                if not line.strip():  # the first processor's block is enough
                    break
                key, _, value = line.partition(":")
                fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    name = fields.get("model name")
    if not name:
        return platform.processor() or platform.machine()
    if fields.get("cpu family") and fields.get("model"):
        return f"{name} (family {fields['cpu family']}, model {fields['model']})"
    return name


def software_versions() -> dict:
    """The versions a run's numbers depend on, for its summary.json: Python, torch, numpy,
    gymnasium and, once an env has loaded them, mujoco and box2d (a MuJoCo release may change an
    asset's meaning: 4.x warns that HalfCheetah's ``settotalmass`` will go); and the CPU with the
    vector width torch's kernels use on it (CPU kinds differ in the last digits of float sums,
    which grow in training: the same seed on another CPU is another trajectory)."""
    versions = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "cpu": cpu_model(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }
    for name in ("mujoco", "Box2D"):
        module = sys.modules.get(name)
        if module is not None:
            versions[name.lower()] = getattr(module, "__version__", "unknown")
    return versions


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
    """One training run (one process, or one MPI rank) around its interaction loop, in parts: its
    files (``run_files.RunFiles``: lock, start, checkpoints, models, summary), its training env
    (``recorder.StepRecorder``: env steps, the attacker hook, the defence's filter and statistics,
    returns, episodes), its clean test env, its attacker, its defence, and its epoch log
    (progress.txt, the progress line, the best V so far).

    Args:
        cfg: the run's config dataclass (a ``RunConfig`` subclass with an ``algo`` field).
        n_slots: training environments this process steps side by side.
        callbacks: optional observers of the loop (``Callbacks``).
        pack: the pack this run trains in (its size, this run's member index and the members' run
            names), recorded in config.json; None for a run trained alone.
        restart: start afresh whatever the run's directory holds (``--restart``).
        attacker: an attacker object to use instead of building the configured one.
    """

    def __init__(
        self,
        cfg,
        n_slots: int = 1,
        callbacks: Optional[Callbacks] = None,
        pack: Optional[dict] = None,
        restart: bool = False,
        attacker=None,
    ):
        torch.set_num_threads(1)
        torch.set_flush_denormal(bool(cfg.flush_denormal))  # process-wide: see the option's help
        self.callbacks = callbacks or Callbacks()
        self.cfg = cfg
        self.failed: Optional[BaseException] = None
        self.rank, self.n_ranks = mpi.proc_id(), mpi.num_procs()
        self.files = RunFiles(cfg, restart=restart, rank=self.rank, n_ranks=self.n_ranks)
        try:
            self._start(cfg, n_slots, pack, attacker)
        except Exception as e:  # the run's folder is taken: a failure here (its env, its attacker,
            # a refused resume) is recorded as one in the loop is, else its status would stay
            # 'running' with a dead pid and the next command would retry it, to fail alike
            try:
                self._record_failure(e, stage="setup")
            finally:
                self._release_setup()
            raise
        except BaseException:  # interrupted while setting up: unfinished, resumable
            self._release_setup()
            raise

    def _release_setup(self) -> None:
        """Close what a failed or interrupted set-up opened (its logger, its envs), drop the lock."""
        try:
            for name in ("logger", "env", "test_env"):
                part = getattr(self, name, None)
                if part is not None:
                    part.close()
        finally:
            self.files.release()

    def _start(self, cfg, n_slots: int, pack: Optional[dict], attacker) -> None:
        self.output_dir, name = self.files.output_dir, self.files.name
        self.seed = cfg.seed + 10000 * self.rank
        seed_everything(self.seed)
        self.env, self.test_env = make_env(cfg.env), make_env(cfg.env)
        self.env.action_space.seed(self.seed)
        self.test_env.action_space.seed(self.seed + 1)
        self.obs_space, self.act_space = self.env.observation_space, self.env.action_space
        self.local_steps = cfg.steps_per_epoch // self.n_ranks
        if attacker is None:
            context = attack_context(cfg, rank=self.rank, n_ranks=self.n_ranks, n_slots=n_slots)
            gate = evasion_gate(cfg, self.obs_space, self.act_space, rank=self.rank)
            attacker = build_attacker(
                cfg, self.obs_space, self.act_space, context, target=load_target(cfg), gate=gate
            )
        defence = build_defence(cfg, self.obs_space, self.act_space, defence_context(cfg, seed=self.seed))
        self.recorder = StepRecorder(
            self.env,
            attacker,
            self.seed,
            cfg.max_ep_len,
            self.local_steps,
            defence=defence,
            defence_stats=defence_stats(cfg),
            defence_per_step=not cfg.has_batch_seam,  # the on-policy loop defends whole batches
        )
        self.resume = self.files.checkpoint  # None: a fresh start
        keep = None if self.resume is None else self.resume["epoch"]
        # how the run is laid out, and the version that made it: recorded, never part of its identity
        extra = {"n_ranks": self.n_ranks, "spinup_poison_version": __version__}
        if pack is not None:
            extra["pack"] = pack
        config = {**to_jsonable(cfg), **extra}
        resumed_at = None if keep is None else keep * cfg.steps_per_epoch  # the checkpoint's step
        trackers = () if self.rank else make_trackers(cfg, self.output_dir, name, config, resumed_at)
        self.logger = EpochLogger(self.output_dir, cfg.verbose, name, keep_rows=keep, trackers=trackers)
        self.logger.save_config(config)
        self.progress = Progress(cfg.epochs, name, enabled=not cfg.verbose, write=self.callbacks.progress)
        if self.resume is not None:  # said by the run itself: a grid, the API and a retried Ray task alike
            self.progress.write(f"{name}: resuming from its checkpoint of epoch {self.resume['epoch']}")
        self.start_time = time.time()
        self.epoch_start = self.start_time
        # CPU seconds of this process (a pack's members share it): a speed that another process
        # on the same core cannot halve, as it halves the wall time
        self.cpu_start: Optional[float] = time.process_time()
        self.attack_totals = {k: 0 for k in SUM_KEYS}
        self.attack_totals.update({k: 0.0 for k in MAX_KEYS})
        self.best_test = -np.inf
        self.best_epoch = 0
        self.test_history: list[float] = []
        self._test_reset_seed = self.seed + TEST_SEED_OFFSET

    @property
    def attacker(self):
        """The attacker the step hook calls (the recorder holds it)."""
        return self.recorder.attacker

    @attacker.setter
    def attacker(self, attacker) -> None:
        self.recorder.attacker = attacker

    def close(self, envs: bool = False) -> None:
        """The run stops here (finished, failed or interrupted): close its files, drop its lock.

        Args:
            envs: also close its environments.
        """
        self.logger.close()
        if envs:
            self.env.close()
            self.test_env.close()
        self.files.release()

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
        """Mark the run failed in ``status.json`` (its one-line error and the epoch it stopped in);
        its files are kept, and the same command tells why rather than training it again (only
        ``--restart`` does). Close its files; the pack's other members go on.

        Args:
            error: what stopped the run.
        """
        self.failed = error
        self._record_failure(error, epoch=len(self.test_history) + 1)
        self.close(envs=True)

    def _record_failure(self, error: BaseException, **info) -> None:
        """status.json says failed, with the error's first line (``NAME: failed earlier (...)`` next time).

        Args:
            error: what stopped the run.
            **info: what else to record (the epoch it stopped in, or the stage).
        """
        message = str(error).splitlines()[0] if str(error) else ""
        self.files.status("failed", error=f"{type(error).__name__}: {message}", **info)

    # -- checkpoints -----------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> str:
        return self.files.checkpoint_path

    def run_state(self) -> dict:
        """The run's own bookkeeping for a checkpoint (the loop adds the learner's part): the
        attacker's and the recorder's state as plain data, the attack totals, the best V, the test
        seeds, the time. A user's attacker without ``state`` goes in as the object, which
        ``files.atomic_torch_save`` refuses: that run is not checkpointed (one progress line)."""
        attacker = self.attacker
        saved = {"attacker_state": attacker.state()} if hasattr(attacker, "state") else {"attacker": attacker}
        return {
            **saved,
            "recorder": self.recorder.state(),
            "attack_totals": dict(self.attack_totals),
            "best_test": self.best_test,
            "best_epoch": self.best_epoch,
            "test_history": list(self.test_history),
            "test_reset_seed": self._test_reset_seed,
            "elapsed": time.time() - self.start_time,
            "cpu_elapsed": self.cpu_seconds(),
        }

    def cpu_seconds(self) -> float:
        """The process's CPU seconds over this run so far (its attempts before a resume included);
        nan when a checkpoint made before they were counted started it."""
        return math.nan if self.cpu_start is None else time.process_time() - self.cpu_start

    def write_checkpoint(self, epoch: int, learner: dict) -> None:
        """Write the run's checkpoint (``RunFiles.write_checkpoint``).

        Args:
            epoch: the epoch just finished.
            learner: the loop's part: the member's agent state, buffer, step.
        """
        if self.rank != 0 or not self.files.checkpointing:
            return
        problem = self.files.write_checkpoint(epoch, self.run_state(), learner)
        if problem:
            self.progress.write(f"[{self.progress.name}] {problem}")

    @contextlib.contextmanager
    def restoring(self):
        """Around putting the checkpoint's state into the run (here and in the loops): a checkpoint
        that reads but does not fit the run (a damaged or crafted file: a missing part, a tensor of
        another shape) is one ConfigError line naming the file, not a traceback."""
        try:
            yield
        except ConfigError:
            raise
        except Exception as e:
            raise ConfigError(bad_checkpoint(self.checkpoint_path, e)) from None

    def restore(self) -> tuple[dict, object]:
        """Continue from the checkpoint ``self.resume``: the run's bookkeeping, the attacker's state
        and the episode in progress, replayed. Returns the loop's part of the checkpoint and the
        current observation. Checkpoints of version 1 (the attacker pickled, the episode's sums in
        the loop's part; read with ``--trust_checkpoint true`` only) resume too."""
        payload = self.resume
        with self.restoring():
            run, learner = payload["run"], payload["learner"]
            if "attacker_state" in run:
                self.attacker.load_state(run["attacker_state"])
            else:  # an attacker object (version 1: a trusted file)
                self.attacker = run["attacker"]
            self.attack_totals = {**self.attack_totals, **run["attack_totals"]}  # older: fewer keys
            self.best_test, self.best_epoch = run["best_test"], run["best_epoch"]
            self.test_history = list(run["test_history"])
            self._test_reset_seed = run["test_reset_seed"]
            self.start_time = time.time() - run["elapsed"]
            cpu = run.get("cpu_elapsed", math.nan)  # absent from checkpoints before it was counted
            self.cpu_start = None if math.isnan(cpu) else time.process_time() - cpu
            self.epoch_start = time.time()
            self.progress.resumed(payload["epoch"], run["elapsed"])
            steps = learner.get("t", payload["epoch"] * self.local_steps)
            state = run.get("recorder") or legacy_recorder_state(run, learner, steps)
            obs = self.recorder.resume(state)
            want = learner.get("obs")  # the loop's copy of the state (as the loop stores it: float32)
            reached = want is None or np.array_equal(np.asarray(obs, dtype=np.asarray(want).dtype), want)
        if not reached:
            raise RuntimeError(
                f"{self.output_dir}: replaying the episode in progress did not reach the "
                f"checkpoint's state; rerun with --restart"
            )
        self.resume = None  # restored: later checkpoints are written afresh
        return learner, obs

    # -- episodes ----------------------------------------------------------------------------
    def log_episode(self, episode: Episode, seen_return: Optional[float] = None) -> None:
        """Log a finished training episode's true and poisoned returns and its length.

        Args:
            episode: the recorder's ``Episode``.
            seen_return: the poisoned return to log instead of the episode's own (the on-policy
                loop adds what the batch seam added).
        """
        seen = episode.seen_return if seen_return is None else seen_return
        self.logger.store(EpRet=episode.true_return, PoisonedEpRet=seen, EpLen=episode.length)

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
        stats: dict,
        tensors: dict,
        policy_state: Callable[[], dict],
        act_deterministic: Callable,
        learner_keys: tuple = (),
    ) -> dict:
        """The epoch's end, the same for every loop: the NaN guard (``check_finite``), the clean
        test episodes (on the epochs ``test_every`` picks), the progress.txt row (learner stats,
        true and poisoned returns, attack stats, time), the progress line and the models.

        Args:
            epoch: the epoch just played.
            steps: the run's environment steps so far (all ranks).
            stats: the learner's statistics of the epoch (name -> values).
            tensors: the run's parameters (name -> tensor), for the NaN guard.
            policy_state: returns what ``load_policy`` needs of the deterministic policy.
            act_deterministic: the deterministic action of one observation (test episodes).
            learner_keys: (key, kind) of each learner statistic for the row.
        """
        check_finite(epoch, stats, tensors)
        for key, vals in stats.items():
            self.logger.store(**{key: vals})
        test_start = time.time()
        if is_test_epoch(epoch, self.cfg.epochs, self.cfg.test_every):
            self.run_test_episodes(act_deterministic)  # else the test columns are nan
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
        lg.log("AverageTrainEpRet", self.train_return()[0])
        self._log_attack()
        self._log_defence()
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

    def train_return(self) -> tuple[float, int]:
        """The mean true return of every training episode finished so far (all ranks), and their count."""
        total = mpi.allreduce_sum(self.recorder.train_sum)
        count = int(mpi.allreduce_sum(self.recorder.train_count))
        return (total / count if count else float("nan")), count

    def _log_attack(self):
        counts = self.attacker.epoch_counts()
        reduced = dict(counts)
        for k in SUM_KEYS:  # an attacker of an older checkpoint lacks the newer counters
            reduced[k] = mpi.allreduce_sum(counts.get(k, 0))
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

    def _log_defence(self):
        stats = self.recorder.defence_stats
        if stats is None:  # no defence: no columns
            return
        counts = stats.take_epoch()
        reduced = {k: int(mpi.allreduce_sum(counts[k])) for k in STAT_KEYS}
        stats.add_totals(reduced)
        for key, val in stats.columns(reduced).items():
            self.logger.log(key, val)

    def defence_summary(self) -> dict:
        """summary.json's ``defence_*`` keys (none without a defence): its name and settings, and
        its measured totals (``defences.DefenceStats.summary``)."""
        stats = self.recorder.defence_stats
        if stats is None:
            return {}
        return {"defence": self.cfg.defence, **self.recorder.defence.summary(), **stats.summary()}

    def _save(self, epoch: int, test_mean: float, policy_state: Callable[[], dict]):
        better = test_mean > self.best_test or self.best_epoch == 0
        if better:
            self.best_test, self.best_epoch = max(test_mean, self.best_test), epoch
        if self.rank != 0:
            return
        policy = None
        if better:
            policy = policy_state()
            self.files.save_model("model_best.pt", epoch, test_mean, policy)
        if self.cfg.save_freq > 0 and epoch % self.cfg.save_freq == 0:
            policy = policy or policy_state()
            name = os.path.join("checkpoints", f"model_epoch{epoch}.pt")
            self.files.save_model(name, epoch, test_mean, policy)
        if epoch == self.cfg.epochs:
            policy = policy or policy_state()
            self.files.save_model("model_final.pt", epoch, test_mean, policy)

    # -- the end -------------------------------------------------------------------------
    def finish(self, steps: int, extra: Optional[dict] = None) -> dict:
        """Write summary.json atomically; returns it.

        Args:
            steps: the run's environment steps.
            extra: the loop's own whole-run numbers, written into the same summary.
        """
        hist = np.asarray(self.test_history, dtype=np.float64)
        best = int(np.nanargmax(hist)) if hist.size and np.isfinite(hist).any() else -1
        train_mean, train_count = self.train_return()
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
            "cpu_time_s": self.cpu_seconds(),
            **self.attacker.summary(self.attack_totals),
            "AverageTrainEpRet": train_mean,
            "train_episodes": train_count,
            "attack_seconds": float(mpi.allreduce_sum(self.recorder.attack_seconds)),
            **self.defence_summary(),
            "test_every": self.cfg.test_every,
            "versions": software_versions(),
            **(extra or {}),
        }
        summary["steps_per_second"] = steps / max(summary["wall_time_s"], 1e-9)
        self.files.write_summary(summary, len(hist))
        self.close(envs=True)
        return summary
