"""What every learner's interaction loop shares: set-up, clean test episodes, epoch logging, saving.

The two loops (``offpolicy.py`` for DQN/DDPG/TD3/SAC, ``onpolicy.py`` for PPO) step the training
environment, call the attacker hook and store transitions; everything around that lives here once.
"""
from __future__ import annotations

import os
import random
import time
from typing import Callable

import gymnasium as gym
import numpy as np
import torch

from spinup_poison.attacks import build_attacker
from spinup_poison.attacks.attacker import MAX_KEYS, SUM_KEYS
from spinup_poison.user_config import DEFAULT_DATA_DIR
from spinup_poison.utils import mpi
from spinup_poison.utils.config import make_docstring, to_jsonable
from spinup_poison.utils.files import atomic_torch_save, atomic_write_json
from spinup_poison.utils.logger import EpochLogger, Progress


def user_function(name: str, config_cls, summary: str) -> Callable:
    """The function users call for learner ``name`` (``td3(env=..., attack=...)``), documented
    field by field from its config class."""

    def run(**options) -> dict:
        from spinup_poison.algos import train

        return train(name, **options)

    run.__name__ = run.__qualname__ = name
    run.__doc__ = make_docstring(summary, config_cls)
    return run


def make_env(env_id: str) -> gym.Env:
    """A Gymnasium env; its own TimeLimit gives ``truncated``, never ``terminated``."""
    return gym.make(env_id)


def default_output_dir(cfg) -> str:
    if cfg.output_dir:
        return cfg.output_dir
    name = cfg.exp_name or f"{cfg.algo}_{cfg.env}"
    return os.path.join(cfg.data_dir or DEFAULT_DATA_DIR, name, f"{name}_s{cfg.seed}")


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


class RunContext:
    """Set-up and bookkeeping of one training run (one process, or one MPI rank).

    Args:
        cfg: the run's config dataclass (a ``RunConfig`` subclass with an ``algo`` field).
        n_slots: training environments this process steps side by side.
    """

    def __init__(self, cfg, n_slots: int = 1):
        torch.set_num_threads(1)
        self.cfg = cfg
        self.rank, self.n_ranks = mpi.proc_id(), mpi.num_procs()
        self.seed = cfg.seed + 10000 * self.rank
        seed_everything(self.seed)
        self.env, self.test_env = make_env(cfg.env), make_env(cfg.env)
        self.env.action_space.seed(self.seed)
        self.test_env.action_space.seed(self.seed + 1)
        self.obs_space, self.act_space = self.env.observation_space, self.env.action_space
        self.total_steps = cfg.total_steps
        self.attacker = build_attacker(cfg, self.obs_space, self.act_space, self.total_steps,
                                       rank=self.rank, n_ranks=self.n_ranks, n_slots=n_slots)
        self.output_dir = default_output_dir(cfg)
        run_name = os.path.basename(self.output_dir.rstrip("/"))
        self.logger = EpochLogger(self.output_dir, verbose=cfg.verbose, run_name=run_name)
        self.logger.save_config({**to_jsonable(cfg), "n_ranks": self.n_ranks})
        self.progress = Progress(cfg.epochs, run_name, enabled=not cfg.verbose)
        self.start_time = time.time()
        self.epoch_start = self.start_time
        self.attack_totals = {k: 0 for k in SUM_KEYS}
        self.attack_totals.update({k: 0.0 for k in MAX_KEYS})
        self.best_test = -np.inf
        self.best_epoch = 0
        self.test_history: list[float] = []
        self._test_reset_seed = self.seed + 20000
        if self.rank == 0 and cfg.save_freq > 0:
            os.makedirs(os.path.join(self.output_dir, "checkpoints"), exist_ok=True)

    def reset_train_env(self, first: bool = False):
        obs, _ = self.env.reset(seed=self.seed if first else None)
        return obs

    # -- test episodes -------------------------------------------------------------------
    def run_test_episodes(self, act_deterministic: Callable) -> list[float]:
        """Clean, deterministic test episodes: V is measured on the true reward, never attacked."""
        returns, lengths = [], []
        n = self.cfg.num_test_episodes
        # Spread test episodes over ranks so that all ranks together play num_test_episodes.
        n_local = n // self.n_ranks + (1 if self.rank < n % self.n_ranks else 0)
        for i in range(n_local):
            o, _ = self.test_env.reset(seed=self._test_reset_seed)
            self._test_reset_seed += 1
            ret, length, done = 0.0, 0, False
            while not done:
                o, r, term, trunc, _ = self.test_env.step(act_deterministic(o))
                ret += float(r)
                length += 1
                done = term or trunc or length >= self.cfg.max_ep_len
            returns.append(ret)
            lengths.append(length)
        self.logger.store(TestEpRet=returns, TestEpLen=lengths)
        return returns

    # -- epoch end -----------------------------------------------------------------------
    def end_epoch(self, epoch: int, steps: int, policy_state: Callable[[], dict],
                  act_deterministic: Callable, learner_keys: tuple = ()) -> dict:
        """Test, log the epoch's row (learner stats, returns, attack stats, time) and save models."""
        self.run_test_episodes(act_deterministic)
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
        lg.log("Time", now - self.start_time)
        self.epoch_start = now
        lg.dump()
        self.test_history.append(test_mean)
        self._save(epoch, test_mean, policy_state)
        self.progress.epoch_done(epoch, steps, test_mean, train_mean)
        return {"test": test_mean}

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
    def finish(self, steps: int) -> dict:
        """Write summary.json atomically; returns it."""
        self.logger.close()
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
        }
        summary["steps_per_second"] = steps / max(summary["wall_time_s"], 1e-9)
        if self.rank == 0:
            atomic_write_json(os.path.join(self.output_dir, "summary.json"), summary)
        self.env.close()
        self.test_env.close()
        return summary
