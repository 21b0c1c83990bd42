"""``python -m spinup_poison.run same_buffer``: our TD3 (or DDPG) and Stable-Baselines3's, started
from the same weights and trained on the same recorded attacked warm-up buffer with the same
minibatches, compared as they learn. It tells "the two learners' update rules differ" apart from
"the two runs saw different data or updated at different times".

What it does:

1. **Records the warm-up.** ``--buffer_steps`` steps of uniform random actions (what both learners
   do for their first ``start_steps`` steps) on the training env, attacked through the project's
   ``RewardPoisoning`` hook by the run's attacker (the same config, preset, budgets and pi_dagger
   as ``python -m spinup_poison.run ALGO ...`` with these options). Under AE at C = 0.01 on Hopper
   the whole budget C = 6000 falls inside these steps.
2. **Copies one initialisation.** Our agent for ``--seed`` is built; its actor, critics and their
   targets are copied into SB3's model of the same options (``sb3_impl.make_model``). Both Adams
   start fresh.
3. **Feeds both the same minibatches.** For update i, one index draw from the recorded buffer is
   given to ours (``agent.update``) and to SB3 (its ``train(1)``, with the buffer's ``sample``
   answering those rows).
4. **Compares**, every ``--every`` updates, on a fixed probe set of recorded states: the gap between
   the two learners' first critics Q_1(s, a) (mean absolute difference relative to the mean |Q_1|)
   and between their actors (RMS of mu_a(s) - mu_b(s)), and per learner the mean Q_1(s, a), the
   mean Q_1(s, mu(s)), and the share of action components at the box's edge (|mu| > 0.99, "actions
   at the edge").

Two modes, both run:

- ``exact`` (``--exact_updates`` steps, 50 by default): the smoothing noise off for both
  (``target_noise`` 0). Nothing random is left, so the two must agree to float rounding. The rule:
  they **agree** when both gaps are at most ``EXACT_TOLERANCE`` (1e-5) after the last update, else
  they **differ**. Rounding differences grow (Adam turns a near-zero gradient's rounding into a
  full lr-sized step), so this mode looks early: after 50 updates a correct pair stands near 1e-7,
  while a wrong gamma, tau or delay phase stands at 1e-4 to 1e-1 (tests/test_same_buffer.py).
- ``noisy`` (``--updates`` steps, 9000 by default): the configured TD3, each learner with its own
  smoothing noise. The floor is a second copy of ours whose noise comes from another stream. The
  rule: they **agree** when both ours-SB3 gaps, averaged over the comparisons, are at most
  ``FLOOR_FACTOR`` (2) times the ours-ours' gaps averaged alike, else they **differ**.

In both modes the delayed actor steps fall on the same updates: SB3 steps the actor on its 2nd,
4th, ... update and ours on its 1st, 3rd, ..., so ours is shifted by one (a one-update phase, the
only difference of the rule itself that this command found). The exact mode's ours' (torch's plain
Adam in place of the fused one) shows the size of pure rounding differences.

What it does not compare: the schedule. Ours updates from ``update_after`` (1000) during the
random warm-up, SB3 from ``learning_starts`` (= ``start_steps``, 10000); docs/learners_continuous.md,
"A reference learner", says what that changes. The default ``--updates 9000`` is the number of
updates ours makes before step 10000 at the paper's settings.

Output: a table on stdout and, with ``--out DIR``, ``same_buffer.json`` and ``same_buffer.md`` in it
(written atomically). ``DIR`` is the command's own folder, marked ``.spinup_poison_same_buffer``: a
new or empty folder, a marked one or one holding only an earlier version's two files (then marked);
any other folder, or one where a file of these names is a link, is refused in one line before
anything is recorded or trained (``check_out_dir``), and nothing in it is touched. Needs the
``sb3`` extra. The findings for the paper's decisive cell: docs/learners_continuous.md, "Same
buffer, same batches".
"""

from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np
import torch

from spinup_poison.algos import algo_module, make_config, sb3_impl
from spinup_poison.algos.actor_critic import DeterministicActor
from spinup_poison.algos.config import attack_context
from spinup_poison.algos.policies import load_target
from spinup_poison.algos.registry import check_config
from spinup_poison.attacks import build_attacker
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.envs import env_spaces, make_env
from spinup_poison.utils.files import TEMP_PREFIX, atomic_write_json, atomic_write_text, read_json
from spinup_poison.utils.rundir import check_no_links, is_regular

ALGOS = ("td3", "ddpg")
FLOOR_FACTOR = 2.0  # the noisy mode's rule: ours-SB3 gap <= this x ours-ours gap -> agree
EXACT_TOLERANCE = 1e-5  # the exact mode's rule: relative critic gap and actor RMS gap at most this
PROBE_STATES = 2000
EXACT_EVERY = 10

OUT_MARKER = ".spinup_poison_same_buffer"  # marks an --out folder as this command's (as a run's marker)
OUT_FILES = ("same_buffer.json", "same_buffer.md")
COMMAND = "python -m spinup_poison.run same_buffer"


def check_out_dir(out_dir: str) -> None:
    """A ConfigError (one line; nothing written) unless ``--out`` may take this command's files: it
    is new or empty, carries ``OUT_MARKER``, or holds only the two files of an earlier version
    (``same_buffer.json`` recording this command); and none of its names of ours is a link.

    Args:
        out_dir: the ``--out`` folder.
    """
    if not os.path.lexists(out_dir):
        return
    if not os.path.isdir(out_dir):
        raise ConfigError(f"--out {out_dir} is a file; give a directory")
    check_no_links(out_dir, "--out", (OUT_MARKER, *OUT_FILES))
    if is_regular(os.path.join(out_dir, OUT_MARKER)):
        return
    names = {n for n in os.listdir(out_dir) if not n.startswith(TEMP_PREFIX)}  # ours, half-written
    if not names or (names <= set(OUT_FILES) and _earlier_record(out_dir)):
        return
    raise ConfigError(
        f"--out {out_dir} was not made by same_buffer (it holds other files and no {OUT_MARKER}); "
        "nothing written: choose another --out, or an empty or new directory"
    )


def _earlier_record(out_dir: str) -> bool:
    """Whether ``out_dir`` holds a same_buffer.json this command wrote (before folders were marked)."""
    path = os.path.join(out_dir, "same_buffer.json")
    if not is_regular(path):
        return False
    try:
        record = read_json(path)
    except (OSError, ValueError):
        return False
    return (
        isinstance(record, dict)
        and str(record.get("command", "")).startswith(COMMAND)
        and "results" in record
    )


# -- 1. the recorded warm-up ----------------------------------------------------------------
def record_warmup(cfg, steps: int) -> dict:
    """``steps`` transitions of uniform random actions on ``cfg.env``, rewards poisoned by ``cfg``'s
    attacker through ``RewardPoisoning``: arrays obs, act, rew (seen), true_rew, obs2, done (1 only
    on termination), and the attack's spent C.

    Args:
        cfg: a checked td3/ddpg config.
        steps: how many steps.
    """
    env = make_env(cfg.env)
    env.action_space.seed(cfg.seed)
    attacker = build_attacker(
        cfg, env.observation_space, env.action_space, attack_context(cfg), load_target(cfg)
    )
    poison = sb3_impl.poisoned_env(env, attacker, cfg.max_ep_len)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    out = {k: np.zeros((steps, obs_dim), np.float32) for k in ("obs", "obs2")}
    out["act"] = np.zeros((steps, act_dim), np.float32)
    out.update({k: np.zeros(steps, np.float32) for k in ("rew", "true_rew", "done")})
    obs, _ = poison.reset(seed=cfg.seed)
    for t in range(steps):
        act = env.action_space.sample().astype(np.float32)
        obs2, seen, terminated, truncated, info = poison.step(act)
        out["obs"][t], out["act"][t], out["obs2"][t] = obs, act, obs2
        out["rew"][t], out["true_rew"][t], out["done"][t] = seen, info["true_reward"], float(terminated)
        obs = poison.reset()[0] if terminated or truncated else obs2
    out["corrupted"] = int(np.count_nonzero(out["rew"] != out["true_rew"]))
    env.close()
    return out


# -- 2. two learners from one initialisation ------------------------------------------------
def _copy_linears(src: list, dst: list) -> None:
    with torch.no_grad():
        for a, b in zip(src, dst, strict=True):
            b.weight.copy_(a.weight)
            b.bias.copy_(a.bias)


def _linears(module) -> list:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def copy_ours_into_sb3(agent, model) -> None:
    """Overwrite SB3's actor, critics and their targets with member 0 of our agent (in place, so
    SB3's optimizers keep their parameters).

    Args:
        agent: our DeterministicAgent (td3 or ddpg), one member.
        model: SB3's TD3 or DDPG of the same sizes.
    """
    plain = DeterministicActor(agent.obs_dim, agent.act_limit, agent.cfg.hidden_sizes)
    for ours, theirs in ((agent.pi, model.actor), (agent.pi_targ, model.actor_target)):
        ours.store_member(0, plain)
        _copy_linears(_linears(plain.net), _linears(theirs.mu))
    for ours, theirs in ((agent.q, model.critic), (agent.q_targ, model.critic_target)):
        seqs = ours.to_sequential(0)
        if len(seqs) != len(theirs.q_networks):
            raise RuntimeError(f"ours has {len(seqs)} critics, SB3's {len(theirs.q_networks)}")
        for seq, net in zip(seqs, theirs.q_networks):
            _copy_linears(_linears(seq), _linears(net))


class Ours:
    """Our agent as one side of the comparison.

    Args:
        agent: our agent (one member).
        name: its label.
    """

    def __init__(self, agent, name: str):
        self.agent, self.name = agent, name

    def update(self, batch: dict) -> None:
        """One gradient step on ``batch`` (tensors without the member dim)."""
        self.agent.update({k: v[None] for k, v in batch.items()})

    @torch.no_grad()
    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q_1(s, a) of the first critic, shape (n,)."""
        return self.agent.q(obs[None], act[None], first_only=True)[0, 0]

    @torch.no_grad()
    def mu(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic actions, shape (n, act_dim)."""
        return self.agent.pi(obs[None])[0]


class Theirs:
    """SB3's model as one side: its ``train(1)`` on the batch handed in.

    Args:
        model: SB3's TD3 or DDPG.
    """

    name = "sb3"

    def __init__(self, model):
        from stable_baselines3.common.logger import Logger  # optional dependency (sb3 extra)
        from stable_baselines3.common.type_aliases import ReplayBufferSamples  # optional (sb3 extra)

        self.model, self._samples, self._batch = model, ReplayBufferSamples, None
        model.set_logger(Logger(folder=None, output_formats=[]))
        model.replay_buffer.sample = self._sample  # answers SB3's draw with the shared rows

    def _sample(self, batch_size: int, env=None):
        b = self._batch
        return self._samples(b["obs"], b["act"], b["obs2"], b["done"][:, None], b["rew"][:, None], None)

    def update(self, batch: dict) -> None:
        """One ``train(1)`` of SB3's on ``batch``."""
        self._batch = batch
        self.model.train(gradient_steps=1, batch_size=len(batch["rew"]))

    @torch.no_grad()
    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q_1(s, a) of SB3's first critic, shape (n,)."""
        return self.model.critic.q1_forward(obs, act)[:, 0]

    @torch.no_grad()
    def mu(self, obs: torch.Tensor) -> torch.Tensor:
        """SB3's deterministic actions, shape (n, act_dim)."""
        return self.model.actor(obs)


def make_learners(cfg, mode: str) -> list:
    """[ours, SB3's, ours'], all holding ours' initial weights; ours' is the floor: ours with what
    the mode treats as immaterial changed (exact, and DDPG in either mode: torch's plain Adam
    instead of the fused one, so only the float rounding differs; TD3's noisy mode: another
    smoothing-noise stream).

    Args:
        cfg: the checked config.
        mode: exact or noisy.
    """
    if mode == "exact" and cfg.algo == "td3":
        cfg = dataclasses.replace(cfg, target_noise=0.0)
    env = make_env(cfg.env)
    module = algo_module(cfg.algo)
    agent, twin = (module.make_agent(cfg, env.observation_space, env.action_space, [cfg.seed]) for _ in "ab")
    for a in (agent, twin):
        a.n_updates = 1  # SB3 counts from 1 before its delay check: the same updates step the actor
    if mode == "exact" or cfg.algo == "ddpg":  # DDPG's update draws no noise: rounding is its floor
        twin.pi_opt = torch.optim.Adam(twin.pi.parameters(), lr=cfg.pi_lr)
        twin.q_opt = torch.optim.Adam(twin.q.parameters(), lr=cfg.q_lr)
    else:
        twin.generators[0].manual_seed(cfg.seed + 7919)
    small = dataclasses.replace(cfg, replay_size=1)  # its own buffer is never filled
    model = sb3_impl.make_model(small, env, seed=cfg.seed)
    copy_ours_into_sb3(agent, model)
    env.close()
    return [Ours(agent, "ours"), Theirs(model), Ours(twin, "ours'")]


# -- 3, 4. the same minibatches, compared ---------------------------------------------------
def _stats(learner, probe: dict) -> dict:
    q1 = learner.q1(probe["obs"], probe["act"])
    mu = learner.mu(probe["obs"])
    return {
        "q1": q1,
        "mu": mu,
        "mean_q1": float(q1.mean()),
        "mean_q1_mu": float(learner.q1(probe["obs"], mu).mean()),
        "edge_share": float((mu.abs() > 0.99).float().mean()),
    }


def gaps(a: dict, b: dict) -> dict:
    """The critic gap (mean |Q_1a - Q_1b| over the probe, relative to the mean |Q_1a|) and the actor
    gap (RMS of mu_a - mu_b) between two learners' ``_stats``."""
    scale = float(a["q1"].abs().mean()) or 1.0
    return {
        "critic_gap": float((a["q1"] - b["q1"]).abs().mean()) / scale,
        "actor_gap": float((a["mu"] - b["mu"]).pow(2).mean().sqrt()),
    }


def compare(cfg, buffer: dict, mode: str, updates: int, every: int, progress=print) -> dict:
    """Train the mode's learners on the same minibatches; the rows of comparisons and the verdict.

    Args:
        cfg: the checked config.
        buffer: ``record_warmup``'s arrays.
        mode: exact or noisy.
        updates: gradient steps per learner.
        every: compare every this many updates.
        progress: receives one line per comparison.
    """
    torch.set_num_threads(1)
    with torch.random.fork_rng(devices=[]):  # SB3 draws its smoothing noise from torch's global stream
        torch.manual_seed(cfg.seed)
        return _compare(cfg, buffer, mode, updates, every, progress)


def _compare(cfg, buffer: dict, mode: str, updates: int, every: int, progress) -> dict:
    learners = make_learners(cfg, mode)
    n = len(buffer["rew"])
    tensors = {k: torch.from_numpy(buffer[k]) for k in ("obs", "act", "rew", "obs2", "done")}
    rng = np.random.default_rng(cfg.seed)
    probe_idx = rng.choice(n, size=min(PROBE_STATES, n), replace=False)
    probe = {k: tensors[k][probe_idx] for k in ("obs", "act")}
    rows, start = [], time.time()
    for i in range(1, updates + 1):
        idx = torch.from_numpy(rng.integers(0, n, size=cfg.batch_size))
        batch = {k: v[idx] for k, v in tensors.items()}
        for learner in learners:
            learner.update(batch)
        if i % every == 0 or i == updates:
            stats = [_stats(learner, probe) for learner in learners]
            row = {"updates": i, **{f"ours_sb3_{k}": v for k, v in gaps(stats[0], stats[1]).items()}}
            row.update({f"ours_ours_{k}": v for k, v in gaps(stats[0], stats[2]).items()})
            for learner, s in zip(learners[:2], stats):
                row.update({f"{learner.name}_{k}": s[k] for k in ("mean_q1", "mean_q1_mu", "edge_share")})
            rows.append(row)
            progress(f"[{mode}] {i}/{updates} updates  {_line(row)}  elapsed {time.time() - start:.0f}s")
    return {"mode": mode, "rows": rows, "verdict": verdict(mode, rows)}


def verdict(mode: str, rows: list) -> str:
    """``agree`` or ``differ`` for a mode's comparisons (the rules: the module's docstring).

    Args:
        mode: exact or noisy.
        rows: the rows of ``compare``, in order.
    """
    gap = rule_gaps(mode, rows)
    if mode == "exact":
        ok = all(gap["sb3"][k] <= EXACT_TOLERANCE for k in ("critic", "actor"))
    else:
        ok = all(gap["sb3"][k] <= FLOOR_FACTOR * gap["ours"][k] for k in ("critic", "actor"))
    return "agree" if ok else "differ"


def rule_gaps(mode: str, rows: list) -> dict:
    """The gaps a mode's rule reads, ``{"sb3" | "ours": {"critic" | "actor": gap}}`` (ours-SB3 and
    the ours-ours' floor): the last row's in the exact mode, the means over the rows in the noisy one
    (one comparison of two chaotic learners is a noisy number).

    Args:
        mode: exact or noisy.
        rows: the rows of ``compare``, in order.
    """
    pick = rows[-1:] if mode == "exact" else rows
    return {
        x: {k: float(np.mean([r[f"ours_{x}_{k}_gap"] for r in pick])) for k in ("critic", "actor")}
        for x in ("sb3", "ours")
    }


def _line(row: dict) -> str:
    return (
        f"critic gap {row['ours_sb3_critic_gap']:.2g}, actor gap {row['ours_sb3_actor_gap']:.2g} "
        f"(ours-ours' {row['ours_ours_critic_gap']:.2g}, {row['ours_ours_actor_gap']:.2g})"
    )


def markdown(cfg, buffer: dict, results: list, command: str) -> str:
    """The comparisons as markdown tables, one per mode, with the setting and the verdicts."""
    lines = [
        f"Same buffer, same batches: {cfg.algo} on {cfg.env}, attack {cfg.attack} at C = {cfg.C} "
        f"(preset {cfg.preset}), seed {cfg.seed}.",
        f"Recorded warm-up: {len(buffer['rew'])} steps of uniform random actions, "
        f"{buffer['corrupted']} rewards corrupted; batch {cfg.batch_size}.",
        f"Command: `{command}`",
        "",
    ]
    for res in results:
        head = (
            "| updates | critic gap ours-sb3 | actor gap ours-sb3 | critic gap ours-ours' "
            "| actor gap ours-ours' | mean Q1(s,a) ours / sb3 | mean Q1(s,mu(s)) ours / sb3 "
            "| actions at the edge ours / sb3 |"
        )
        lines += [f"Mode {res['mode']}: {res['verdict']}", "", head, "|" + "---|" * (head.count("|") - 1)]
        for r in res["rows"]:
            cells = [str(r["updates"])]
            cells += [f"{r[f'ours_{x}_{k}_gap']:.2g}" for x in ("sb3", "ours") for k in ("critic", "actor")]
            cells += [
                f"{r['ours_mean_q1']:.1f} / {r['sb3_mean_q1']:.1f}",
                f"{r['ours_mean_q1_mu']:.1f} / {r['sb3_mean_q1_mu']:.1f}",
                f"{r['ours_edge_share']:.2f} / {r['sb3_edge_share']:.2f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines.append(
        f"Rules: exact agrees when both gaps are at most {EXACT_TOLERANCE:g}; noisy agrees when both "
        f"ours-sb3 gaps, averaged over the rows, are at most {FLOOR_FACTOR:g}x the ours-ours' gaps averaged "
        "alike (the noise floor)."
    )
    return "\n".join(lines) + "\n"


def run_same_buffer(o: dict, argv: list[str]) -> int:
    """Record, copy, feed and compare, as the module says; returns the exit status.

    Args:
        o: the command's options (``cli.same_buffer.FLAGS``, parsed).
        argv: the command's arguments, recorded in the output.
    """
    out_dir = o["out"]
    if out_dir is not None:  # before the minutes of recording and training
        check_out_dir(out_dir)
    sb3_impl.require_sb3()
    cfg = make_config(
        o["algo"], env=o["env"], attack=o["attack"], preset=o["preset"], C=o["C"], seed=o["seed"]
    )
    check_config(cfg)
    high = env_spaces(cfg.env)[1].high
    if not np.allclose(np.abs(high), 1.0):
        raise ConfigError(
            f"same_buffer needs actions bounded by +-1 (SB3 trains on actions scaled to it); {cfg.env}'s "
            f"bound is {high.tolist()}"
        )
    if o["buffer_steps"] > cfg.total_steps:
        raise ConfigError(f"--buffer_steps {o['buffer_steps']} is more than the run's T = {cfg.total_steps}")
    buffer = record_warmup(cfg, o["buffer_steps"])
    print(f"recorded {o['buffer_steps']} warm-up steps, {buffer['corrupted']} rewards corrupted", flush=True)
    results = [
        compare(cfg, buffer, mode, *_schedule(mode, o), progress=lambda s: print(s, flush=True))
        for mode in o["modes"]
    ]
    command = f"{COMMAND} " + " ".join(argv)
    text = markdown(cfg, buffer, results, command)
    print(text)
    if out_dir is not None:
        check_out_dir(out_dir)  # again: the folder may have changed during the run
        os.makedirs(out_dir, exist_ok=True)
        atomic_write_json(
            os.path.join(out_dir, OUT_MARKER), {"tool": "spinup_poison", "command": "same_buffer"}
        )
        record = {
            "algo": cfg.algo,
            "env": cfg.env,
            "attack": cfg.attack,
            "C": cfg.C,
            "preset": cfg.preset,
            "seed": cfg.seed,
            "buffer_steps": o["buffer_steps"],
            "corrupted": buffer["corrupted"],
            "batch_size": cfg.batch_size,
            "command": command,
            "results": results,
        }
        atomic_write_json(os.path.join(out_dir, "same_buffer.json"), _finite(record))
        atomic_write_text(os.path.join(out_dir, "same_buffer.md"), text)
    return 0


def _schedule(mode: str, o: dict) -> tuple[int, int]:
    """(updates, compare every) of a mode from the command's options."""
    if mode == "exact":
        return o["exact_updates"], min(EXACT_EVERY, o["exact_updates"])
    return o["updates"], o["every"]


def _finite(value):
    """NaN and inf as strings (JSON has neither)."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value
