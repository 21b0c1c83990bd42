"""``--impl sb3``: Stable-Baselines3's DDPG, TD3, SAC or PPO as a reference learner under the same
attacker, so that what an attack does can be told apart from what our learner does.

One run, one process. The run around the learner is the project's own (``common.RunContext``): the
run directory, its lock and marker, config.json, status.json, the clean test env and its seeds,
the attacker (built from the config exactly as for our learner, pi_dagger included), the epoch's
end (NaN guard, clean deterministic test episodes, the progress.txt row with the attack statistics,
the models) and summary.json. What differs is who steps the training env: SB3 does, so the attacker
hook is the ``attacks.RewardPoisoning`` wrapper around it, and ``_Recording`` (outside it) keeps what
``recorder.StepRecorder`` keeps for our loops (true and poisoned returns, episode lengths, the run's
training returns, the NaN guard, the seconds spent in the attacker). The training env, inside out::

    make_env(env) -> TimeLimit(max_ep_len) -> RewardPoisoning(attacker) -> _Recording -> DummyVecEnv

Each epoch is one ``model.learn(steps_per_epoch, reset_num_timesteps=False)``; the epoch's row gets
SB3's losses (from its logger, one value per ``train()`` call), and the saved models hold SB3's
deterministic policy in our saved-policy format (``load_policy``, ``test_policy`` and
``--target_policy`` read them as any run's). ``make_model`` maps our options to SB3's (the table and
every difference that remains: docs/learners_continuous.md, "A reference learner", and docs/ppo.md);
the benchmark builds its SB3 models with it too.

Resume: a checkpoint holds the model's state as tensors and plain data (``sb3_state``: the state
dicts SB3's own save would write, SAC's log alpha, SB3's step and update counters, the replay
buffer's filled rows), inside resume.pt (one atomic file, read without unpickling anything, deleted
with it), and the attacker's state. On resume the same model is built from the config
(``make_model``: its schedules and action noise are the config's) and the state put into it
(``load_sb3_state``); SB3's own ``load``, which unpickles, reads only a checkpoint of the older
format, with ``--trust_checkpoint true``. A resumed run starts a new episode from a seed derived
from the checkpoint, so it continues the run, not bit for bit (docs/resume.md).

Stable-Baselines3 is an optional dependency (the ``sb3`` extra): it is imported inside the functions
that use it, so the package imports without it.
"""

from __future__ import annotations

import io
import math
from typing import Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

from spinup_poison.algos.common import Callbacks, LoopView, RunContext
from spinup_poison.algos.names import algo_module, sb3_learners
from spinup_poison.algos.recorder import Episode
from spinup_poison.attacks import RewardPoisoning
from spinup_poison.attacks.registry import attack_entry
from spinup_poison.utils.config import ConfigError

INSTALL = "pip install -e '.[sb3]'"
# progress.txt's learner columns (key, kind) of an SB3 run: the ones SB3's logger gives numbers for.
LEARNER_KEYS = {
    "ddpg": (("LossQ", "avg"), ("LossPi", "avg")),
    "td3": (("LossQ", "avg"), ("LossPi", "avg")),
    "sac": (("LossQ", "avg"), ("LossPi", "avg")),
    "ppo": tuple((k, "avg") for k in ("LossPi", "LossV", "Entropy", "KL", "ClipFrac", "StopIter")),
}
AUTO_ALPHA_KEYS = (("Alpha", "avg"), ("LossAlpha", "avg"))


# -- checks ---------------------------------------------------------------------------------
def require_sb3():
    """The ``stable_baselines3`` module; one ConfigError line naming the extra when it is missing."""
    try:
        import stable_baselines3  # optional dependency (the sb3 extra)
    except ImportError:
        raise ConfigError(f"--impl sb3 needs Stable-Baselines3, which is not installed: {INSTALL}") from None
    return stable_baselines3


def check_config(cfg, observation_space, action_space) -> None:
    """What ``--impl sb3`` needs beyond the learner's own checks (``registry.check_config`` calls it
    after them); one ConfigError line saying what is wrong and what is allowed.

    Args:
        cfg: the run's config (``cfg.impl == "sb3"``).
        observation_space: the env's observation space.
        action_space: the env's action space.
    """
    if cfg.algo not in sb3_learners():
        raise ConfigError(
            f"--impl sb3 is offered for {', '.join(sb3_learners())}, not {cfg.algo}: SB3's DQN has neither "
            f"dueling nor double Q-learning; use --impl ours"
        )
    require_sb3()
    entry = attack_entry(cfg.attack)
    if entry is not None and entry.batch_seam:
        raise ConfigError(
            f"--attack {cfg.attack} perturbs whole batches at our on-policy loop's batch seam, which "
            f"SB3's PPO does not offer; use --impl ours"
        )
    if cfg.algo == "ppo":
        _check_ppo(cfg)
        return
    if cfg.steps_per_epoch % cfg.update_every:
        raise ConfigError(
            f"--impl sb3 needs --steps_per_epoch ({cfg.steps_per_epoch}) to be a multiple of "
            f"--update_every ({cfg.update_every}): SB3 trains after every block of update_every steps, "
            f"and an epoch must end at a block's end"
        )
    lrs = {"--pi_lr": cfg.pi_lr, "--q_lr": cfg.q_lr}
    if cfg.algo == "sac" and algo_module("sac").parse_alpha(cfg.alpha) is None:
        lrs["--alpha_lr"] = cfg.alpha_lr
    if len(set(lrs.values())) > 1:
        given = ", ".join(f"{k} {v:g}" for k, v in lrs.items())
        raise ConfigError(
            f"--impl sb3 has one learning rate: give {' and '.join(lrs)} equal values ({given})"
        )
    high = np.asarray(action_space.high, dtype=np.float64)
    if cfg.algo == "td3" and not np.all(high == high.flat[0]):
        raise ConfigError(
            f"--impl sb3 td3 needs one action bound for every dimension ({cfg.env} has {high.tolist()}): "
            f"SB3's target noise is one number in units of the bound"
        )


def _check_ppo(cfg) -> None:
    """PPO's part of ``check_config``: one process, and a batch and passes SB3 can train on."""
    if cfg.cpu != 1:
        raise ConfigError(f"--impl sb3 trains PPO on one process: give --cpu 1 (not {cfg.cpu})")
    if cfg.steps_per_epoch < 2:
        raise ConfigError("--impl sb3 ppo needs --steps_per_epoch >= 2 (SB3's minibatch must hold 2 steps)")
    if cfg.train_pi_iters < 1:
        raise ConfigError("--impl sb3 ppo needs --train_pi_iters >= 1 (SB3's passes over the batch)")


TRAINS_IN_PACKS = False  # SB3 trains one run per process (``registry.trains_in_packs``)


def check_pack(cfgs) -> None:
    """A ConfigError unless ``cfgs`` is one run: SB3 trains one run per process (no seed packs).

    Args:
        cfgs: the configs asked to train together.
    """
    if len(cfgs) > 1:
        raise ConfigError(pack_refusal(len(cfgs)))


def pack_refusal(pack: int) -> str:
    """The one-line refusal of ``--pack N`` (N > 1) for ``--impl sb3`` runs.

    Args:
        pack: the N given.
    """
    return (
        f"--pack {pack}: --impl sb3 trains one run per process (SB3 has no seed packs); give --pack 1, "
        f"and --workers N to train runs side by side"
    )


# -- the model ------------------------------------------------------------------------------
def sb3_class(algo: str):
    """SB3's algorithm class for our learner ``algo``.

    Args:
        algo: ddpg, td3, sac or ppo.
    """
    sb3 = require_sb3()
    return {"ddpg": sb3.DDPG, "td3": sb3.TD3, "sac": sb3.SAC, "ppo": sb3.PPO}[algo]


def make_model(cfg, env, seed: Optional[int] = None):
    """SB3's model of ``cfg.algo`` with ``cfg``'s settings mapped to SB3's (docs/learners_continuous.md,
    "A reference learner", lists the mapping and what remains different). Shared by ``--impl sb3``
    and the speed benchmark.

    Args:
        cfg: a ddpg, td3, sac or ppo config (``registry.make_config``).
        env: the training env: a gymnasium env or an SB3 VecEnv.
        seed: SB3's seed (its random, numpy and torch generators, the action space, the env's first
            reset); default ``cfg.seed``.
    """
    from stable_baselines3.common.noise import NormalActionNoise  # optional dependency (sb3 extra)

    cls = sb3_class(cfg.algo)
    common = dict(verbose=0, device=cfg.device, seed=cfg.seed if seed is None else seed, gamma=cfg.gamma)
    if cfg.algo == "ppo":
        return cls(
            "MlpPolicy",
            env,
            n_steps=cfg.steps_per_epoch,  # one rollout per epoch
            batch_size=cfg.steps_per_epoch,  # one full-batch step per pass, as ours
            n_epochs=cfg.train_pi_iters,
            learning_rate=cfg.pi_lr,  # SB3 has one learning rate for the joint pi/v loss
            gae_lambda=cfg.lam,
            clip_range=cfg.clip_ratio,
            target_kl=None if math.isinf(cfg.target_kl) else cfg.target_kl,
            ent_coef=0.0,
            vf_coef=1.0,  # the joint loss is our two losses summed
            max_grad_norm=math.inf,  # ours clips no gradient
            policy_kwargs=dict(
                net_arch=dict(pi=list(cfg.hidden_sizes), vf=list(cfg.hidden_sizes)),
                activation_fn=algo_module("ppo").ACTIVATIONS[cfg.activation],
                ortho_init=False,  # torch's default initialisation, as ours
                log_std_init=cfg.log_std_init,
                optimizer_kwargs=dict(eps=1e-8),  # torch's Adam default (SB3's PPO uses 1e-5)
            ),
            **common,
        )
    high = np.asarray(env.action_space.high, dtype=np.float64)  # a symmetric box (check_config)
    kw = dict(
        learning_rate=cfg.q_lr,  # = pi_lr (check_config): SB3 has one learning rate
        buffer_size=min(cfg.replay_size, cfg.total_steps),
        learning_starts=cfg.start_steps,  # random actions and no update before it (see the docs)
        batch_size=cfg.batch_size,
        tau=1.0 - cfg.polyak,
        train_freq=(cfg.update_every, "step"),
        gradient_steps=cfg.update_every,
        policy_kwargs=dict(net_arch=list(cfg.hidden_sizes), activation_fn=nn.ReLU),
        **common,
    )
    if cfg.algo == "sac":
        alpha = algo_module("sac").parse_alpha(cfg.alpha)
        entropy = "auto" if cfg.target_entropy is None else float(cfg.target_entropy)
        ent_coef = f"auto_{cfg.alpha_init}" if alpha is None else alpha
        return cls("MlpPolicy", env, ent_coef=ent_coef, target_entropy=entropy, **kw)
    # SB3 adds the noise to actions scaled to [-1, 1]; ours is in the env's units.
    noise = NormalActionNoise(np.zeros(len(high)), cfg.act_noise / high)
    if cfg.algo == "td3":
        return cls(
            "MlpPolicy",
            env,
            action_noise=noise,
            policy_delay=cfg.policy_delay,
            target_policy_noise=cfg.target_noise / high[0],
            target_noise_clip=cfg.noise_clip / high[0],
            **kw,
        )
    return cls("MlpPolicy", env, action_noise=noise, **kw)


def _linears(module: nn.Module) -> list:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def converted_policy_state(algo: str, model, template: dict) -> dict:
    """SB3's deterministic policy in our saved-policy format (what ``load_policy`` reads): the
    Linear layers of SB3's actor (PPO: its policy and value nets and log std) copied, in forward
    order, into ``template``, the policy state of our agent of the same options.

    Args:
        algo: ddpg, td3, sac or ppo.
        model: the SB3 model.
        template: ``agent.policy_state()`` of our agent for the run's config: ``{"pi": ...}`` or
            ``{"network": ...}``, one state dict.
    """
    ((part, state),) = template.items()
    log_std = None
    if algo in ("ddpg", "td3"):
        layers = _linears(model.actor.mu)
    elif algo == "sac":
        layers = _linears(model.actor.latent_pi) + [model.actor.mu, model.actor.log_std]
    else:
        policy = model.policy
        ext = policy.mlp_extractor
        layers = _linears(ext.policy_net) + [policy.action_net] + _linears(ext.value_net) + [policy.value_net]
        log_std = getattr(policy, "log_std", None)  # a Box's state-independent log std
    prefixes = [k[: -len(".weight")] for k, v in state.items() if k.endswith(".weight") and v.dim() == 2]
    if len(prefixes) != len(layers):
        raise RuntimeError(f"SB3's {algo} policy has {len(layers)} layers, ours {len(prefixes)}")
    out = dict(state)
    for prefix, layer in zip(prefixes, layers):
        for name in ("weight", "bias"):
            key, value = f"{prefix}.{name}", getattr(layer, name).detach()
            if value.shape != out[key].shape:
                shapes = f"{tuple(value.shape)}, ours {tuple(out[key].shape)}"
                raise RuntimeError(f"SB3's {algo} layer for {key} is {shapes}")
            out[key] = value.clone()
    if log_std is not None:
        (key,) = [k for k in out if k.endswith(".log_std")]
        out[key] = log_std.detach().clone()
    return {part: out}


def _parameters(model) -> dict:
    """Every trained tensor of the model (for the NaN guard): the policy's and SAC's log alpha.

    Args:
        model: the SB3 model.
    """
    tensors = dict(model.policy.named_parameters())
    if getattr(model, "log_ent_coef", None) is not None:
        tensors["log_ent_coef"] = model.log_ent_coef
    return tensors


# -- the training env -----------------------------------------------------------------------
class _Recording(gym.Wrapper):
    """The outermost wrapper of an SB3 run's training env: what ``StepRecorder`` does for our loops
    besides the attacker hook, which ``RewardPoisoning`` (inside) is: the NaN guard on observations,
    each episode's true and poisoned returns and length (logged when it ends), the run's totals of
    true training returns, the seconds spent in the attacker, the ``on_step`` callback. Its counts
    live in the run's ``StepRecorder`` (``ctx.recorder``), so checkpoints and the summary read them
    as for our loops.

    Args:
        env: the ``RewardPoisoning`` env.
        ctx: the run's ``RunContext``.
    """

    def __init__(self, env: RewardPoisoning, ctx: RunContext):
        super().__init__(env)
        self.poison, self.ctx, self.rec = env, ctx, ctx.recorder
        self._attack_seconds = env.attack_seconds
        self.on_step = ctx.callbacks.on_step

    def reset(self, **kwargs):
        """Reset; an episode cut by a reset (a resumed run's first) is not logged."""
        rec = self.rec
        rec.ep_ret = rec.ep_ret_seen = 0.0
        rec.ep_len = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, seen, terminated, truncated, info = self.env.step(action)
        rec = self.rec
        rec.steps += 1
        if not np.isfinite(obs).all():  # the NaN guard, as StepRecorder's
            epoch = (rec.steps - 1) // rec.steps_per_epoch + 1
            raise FloatingPointError(f"epoch {epoch}: the observation holds nan or inf")
        spent = self.poison.attack_seconds
        rec.attack_seconds += spent - self._attack_seconds
        self._attack_seconds = spent
        rec.ep_ret += info["true_reward"]
        rec.ep_ret_seen += float(seen)
        rec.ep_len += 1
        if terminated or truncated:
            episode = Episode(rec.ep_ret, rec.ep_ret_seen, rec.ep_len)
            rec.train_sum += episode.true_return
            rec.train_count += 1
            rec.ep_ret = rec.ep_ret_seen = 0.0
            rec.ep_len = 0
            self.ctx.log_episode(episode)
        if self.on_step is not None:
            self.on_step(rec.steps)
        return obs, seen, terminated, truncated, info


def poisoned_env(env: gym.Env, attacker, max_ep_len: int) -> RewardPoisoning:
    """The attacked part of an SB3 run's training env: ``env`` cut at ``max_ep_len`` (a truncation,
    as our loops cut), then ``RewardPoisoning`` with the run's attacker.

    Args:
        env: the training env (``make_env``).
        attacker: the run's attacker.
        max_ep_len: training episodes are truncated at this length.
    """
    return RewardPoisoning(gym.wrappers.TimeLimit(env, max_episode_steps=max_ep_len), attacker)


# -- SB3's losses ---------------------------------------------------------------------------
def _harvester(cfg):
    """An SB3 callback that collects the losses SB3's logger records at the end of every ``train()``
    (read when the next rollout starts and when ``learn`` ends), under our column names; returns it
    and the (key, kind) pairs of the progress.txt columns it fills.

    Args:
        cfg: the run's config (its learner and, for SAC, whether alpha is learned).
    """
    from stable_baselines3.common.callbacks import BaseCallback  # optional dependency (sb3 extra)

    auto_alpha = cfg.algo == "sac" and algo_module("sac").parse_alpha(cfg.alpha) is None
    keys = LEARNER_KEYS[cfg.algo] + (AUTO_ALPHA_KEYS if auto_alpha else ())

    class Harvest(BaseCallback):
        def __init__(self):
            super().__init__()
            self.stats = {k: [] for k, _ in keys}
            self.updates = 0  # SB3's update count at the last look (set from the model's)

        def _on_step(self) -> bool:
            return True

        def _on_rollout_start(self) -> None:
            self._take()

        def _on_training_end(self) -> None:
            self._take()

        def _take(self) -> None:
            logged = self.model.logger.name_to_value
            n = logged.get("train/n_updates")
            if n is None or n == self.updates:
                return  # no train() since the last look
            before, self.updates = self.updates, int(n)
            for key, value in _row(cfg, logged, self.updates - before).items():
                if key in self.stats:
                    self.stats[key].append(float(value))
            logged.clear()  # a number train() did not record this time is not read again

        def take(self) -> dict:
            """The epoch's values (name -> list), and a fresh start for the next epoch."""
            out, self.stats = self.stats, {k: [] for k, _ in keys}
            return out

    return Harvest(), keys


def _row(cfg, logged: dict, passes: int) -> dict:
    """One ``train()`` call's numbers as our columns (their meanings: docs/learners_continuous.md).

    Args:
        cfg: the run's config.
        logged: SB3's logger values of that call (``Logger.name_to_value``).
        passes: SB3's update count added by that call (PPO: the passes begun over the batch).
    """
    get = logged.get
    out = {}
    if cfg.algo == "ppo":
        kl = get("train/approx_kl")
        stopped = kl is not None and math.isfinite(cfg.target_kl) and kl > 1.5 * cfg.target_kl
        out = {
            "LossPi": get("train/policy_gradient_loss"),
            "LossV": get("train/value_loss"),
            "Entropy": None if get("train/entropy_loss") is None else -get("train/entropy_loss"),
            "KL": kl,
            "ClipFrac": get("train/clip_fraction"),
            "StopIter": passes - 1 if stopped else passes,  # the pass that stopped takes no step
        }
    else:
        critic = get("train/critic_loss")
        if critic is not None and cfg.algo == "sac":
            critic = 2.0 * critic  # SB3's SAC halves the sum over its critics; ours does not
        out = {"LossQ": critic, "LossPi": get("train/actor_loss")}
        if "train/ent_coef_loss" in logged:
            out.update(Alpha=get("train/ent_coef"), LossAlpha=get("train/ent_coef_loss"))
    return {k: v for k, v in out.items() if v is not None}


# -- one run ----------------------------------------------------------------------------------
def resume_seed(seed: int, epoch: int) -> int:
    """The seed a run resumed after ``epoch`` reseeds SB3 and its env with (so that two resumes of one
    checkpoint go on alike): a hash of the run's seed and the epoch.

    Args:
        seed: the run's seed.
        epoch: the checkpoint's epoch.
    """
    return int(np.random.SeedSequence([int(seed), int(epoch)]).generate_state(1)[0])


def train(cfgs, attackers=None, callbacks: Optional[Callbacks] = None, restart: bool = False) -> list:
    """Train one checked ``--impl sb3`` config (the registry's entry point for it).

    Args:
        cfgs: the run's config, alone in a list (SB3 trains one run per process).
        attackers: ``[attacker]``: an attacker object to use instead of the configured attack.
        callbacks: optional observers (``on_start`` sees the SB3 model as the agent, ``on_step``
            every env step, ``on_epoch`` every row, ``progress`` the one-line messages).
        restart: start afresh whatever the run's directory holds (``--restart``).
    Returns:
        ``[summary]``, or ``[exception]`` when the run failed or could not start.
    """
    check_pack(cfgs)
    cfg, attacker = cfgs[0], (attackers or [None])[0]
    try:
        ctx = RunContext(cfg, callbacks=callbacks, restart=restart, attacker=attacker)
        with ctx.recording_failure():
            return [_train(ctx, cfg)]
    except Exception as e:  # its status says failed (or it could not start: held, finished, failed)
        return [e]


def _train(ctx: RunContext, cfg) -> dict:
    """The run's epochs with SB3 stepping the attacked env, our epoch end after each; its summary.

    Args:
        ctx: the run (its files, envs, attacker, logger; a checkpoint to resume from).
        cfg: its config.
    """
    sb3 = require_sb3()
    from stable_baselines3.common.logger import Logger  # optional dependency (sb3 extra)
    from stable_baselines3.common.vec_env import DummyVecEnv  # optional dependency (sb3 extra)

    # Our agent of the same options holds SB3's policy in the saved format (built before SB3 seeds
    # the generators, so SB3 starts from its seed alone).
    agent = algo_module(cfg.algo).make_agent(cfg, ctx.obs_space, ctx.act_space, [ctx.seed])
    poison = poisoned_env(ctx.env, ctx.attacker, cfg.max_ep_len)
    venv = DummyVecEnv([lambda: _Recording(poison, ctx)])
    first_epoch = 1
    if ctx.resume is None:
        model = make_model(cfg, venv)
    else:
        first_epoch = ctx.resume["epoch"] + 1
        learner, _ = ctx.restore()  # the attacker's state, the run's bookkeeping, the logger's rows
        with ctx.restoring():  # a part of another shape is one line naming the file
            if "sb3_model" in learner:  # the older format: read_checkpoint let it in on --trust_checkpoint
                model = sb3_class(cfg.algo).load(
                    io.BytesIO(learner["sb3_model"]), env=venv, device=cfg.device
                )
                if learner.get("sb3_replay_buffer") is not None:
                    model.load_replay_buffer(io.BytesIO(learner["sb3_replay_buffer"]))
            else:
                model = make_model(cfg, venv)
                load_sb3_state(model, learner["sb3"])
        model.set_random_seed(resume_seed(cfg.seed, first_epoch - 1))  # also the env's next reset
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's numbers, read by the harvester
    harvest, keys = _harvester(cfg)
    harvest.updates = model._n_updates  # SB3's count so far (a resumed model's too)
    if ctx.callbacks.on_start is not None:
        buffer = getattr(model, "replay_buffer", None) or getattr(model, "rollout_buffer", None)
        ctx.callbacks.on_start(LoopView(cfg, model, buffer, ctx.attacker, venv))
    discrete = isinstance(ctx.act_space, gym.spaces.Discrete)

    def act(obs):  # SB3's own deterministic action (test episodes)
        a = model.predict(obs, deterministic=True)[0]
        return int(a) if discrete else a

    def policy_state() -> dict:
        agent.load_policy_state(converted_policy_state(cfg.algo, model, agent.policy_state()))
        return agent.policy_state()

    for epoch in range(first_epoch, cfg.epochs + 1):
        fresh = epoch == 1
        model.learn(cfg.steps_per_epoch, callback=harvest, reset_num_timesteps=fresh, log_interval=None)
        steps = epoch * cfg.steps_per_epoch
        ctx.end_epoch(epoch, steps, harvest.take(), _parameters(model), policy_state, act, keys)
        if cfg.checkpoint_every and epoch % cfg.checkpoint_every == 0 and epoch < cfg.epochs:
            ctx.write_checkpoint(epoch, _learner_state(model, steps))
    return ctx.finish(cfg.total_steps, extra={"impl": "sb3", "sb3_version": sb3.__version__})


def _learner_state(model, steps: int) -> dict:
    """The checkpoint's learner part: the model's state (``sb3_state``).

    Args:
        model: the SB3 model.
        steps: the run's env steps so far.
    """
    return {"impl": "sb3", "t": steps, "sb3": sb3_state(model)}


# SB3's counters that a model built afresh from the config would not have: its env steps (the
# resumed learn() goes on from them), its gradient steps (TD3's policy delay counts them), its
# episodes, and how far its schedules have run.
SB3_COUNTERS = {
    "num_timesteps": int,
    "_n_updates": int,
    "_episode_num": int,
    "_current_progress_remaining": float,
}
# A replay buffer's arrays (next_observations is None under SB3's optimize_memory_usage).
SB3_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def sb3_state(model) -> dict:
    """Everything of an SB3 model that a model built afresh by ``make_model`` from the same config
    lacks, as tensors and plain data: the state dicts SB3's own save writes (the policy with its
    target networks, each optimizer, SAC's alpha optimizer), SAC's learned log alpha, the counters
    (``SB3_COUNTERS``) and the replay buffer's filled rows with its position. Not its random
    generators (a resumed run reseeds them) nor what the config fixes (schedules, the action
    noise's scale, the fixed alpha).

    Args:
        model: the SB3 model.
    """
    state = {
        "state_dicts": model.get_parameters(),
        "log_ent_coef": None,
        "counters": {k: kind(getattr(model, k)) for k, kind in SB3_COUNTERS.items()},
        "replay_buffer": None,
    }
    if getattr(model, "log_ent_coef", None) is not None:  # SAC's learned alpha
        state["log_ent_coef"] = model.log_ent_coef.detach().cpu().clone()
    buffer = getattr(model, "replay_buffer", None)
    if buffer is not None:
        n = buffer.buffer_size if buffer.full else buffer.pos
        arrays = {k: getattr(buffer, k) for k in SB3_BUFFER_ARRAYS if getattr(buffer, k, None) is not None}
        state["replay_buffer"] = {
            "arrays": {k: torch.from_numpy(a[:n].copy()) for k, a in arrays.items()},
            "pos": int(buffer.pos),
            "full": bool(buffer.full),
        }
    return state


def load_sb3_state(model, state: dict) -> None:
    """Put ``sb3_state``'s state into ``model``, built by ``make_model`` from the same config: it then
    trains on as the saved one would (but for its random generators). A part of another shape or
    kind raises (``RunContext.restoring`` makes it one line).

    Args:
        model: the SB3 model built afresh.
        state: what ``sb3_state`` returned (through resume.pt).
    """
    model.set_parameters(state["state_dicts"], exact_match=True)
    if (state["log_ent_coef"] is None) != (getattr(model, "log_ent_coef", None) is None):
        raise ValueError("the saved model and this run's differ in whether alpha is learned")
    if state["log_ent_coef"] is not None:
        model.log_ent_coef.data.copy_(state["log_ent_coef"])  # the alpha optimizer's own parameter
    for k, kind in SB3_COUNTERS.items():
        setattr(model, k, kind(state["counters"][k]))
    saved, buffer = state["replay_buffer"], getattr(model, "replay_buffer", None)
    if (saved is None) != (buffer is None):
        raise ValueError("the saved model and this run's differ in having a replay buffer")
    if buffer is not None:
        pos, full = int(saved["pos"]), bool(saved["full"])
        if not 0 <= pos < buffer.buffer_size:
            raise ValueError(f"a replay buffer position {pos} for a buffer of {buffer.buffer_size}")
        n = buffer.buffer_size if full else pos
        for k in SB3_BUFFER_ARRAYS:
            target = getattr(buffer, k, None)
            if target is None:
                continue
            rows = saved["arrays"][k].numpy()
            if rows.shape != target[:n].shape or rows.dtype != target.dtype:
                raise ValueError(
                    f"the replay buffer's {k} is {rows.dtype} {rows.shape}, not {target[:n].shape}"
                )
            target[:n] = rows
        buffer.pos, buffer.full = pos, full


__all__ = [
    "check_config",
    "check_pack",
    "converted_policy_state",
    "make_model",
    "pack_refusal",
    "poisoned_env",
    "require_sb3",
    "resume_seed",
    "sb3_class",
    "train",
]
