"""The learners: their configs, the two interaction loops, saving and loading policies.

``train(name, **options)`` (one run) and ``train_pack(cfgs)`` (several runs in lockstep, a "seed
pack") are the entry points the CLI, the grid and users share. Each learner module (dqn, ddpg,
td3, sac, ppo) provides a config dataclass, ``check_config(cfg, observation_space, action_space)``,
``check_pack(cfgs)``, ``make_agent(cfg, observation_space, action_space, seeds)`` and
``train(cfgs, attackers=None, callbacks=None)``, which runs the loop of its family
(``offpolicy.train_offpolicy`` for packs, ``onpolicy.train_onpolicy`` for one run).
"""

from spinup_poison.algos.common import Callbacks, LoopView
from spinup_poison.algos.config import RunConfig, pack_key
from spinup_poison.algos.names import ALGOS, algo_module, available_algos, config_class, fixed_options
from spinup_poison.algos.policies import LoadedPolicy, checkpoint_path, load_policy, load_target
from spinup_poison.algos.registry import (
    RunSpec,
    check_config,
    make_config,
    plan_run,
    train,
    train_config,
    train_pack,
)

__all__ = [
    "ALGOS",
    "Callbacks",
    "LoadedPolicy",
    "LoopView",
    "RunConfig",
    "algo_module",
    "available_algos",
    "check_config",
    "checkpoint_path",
    "config_class",
    "fixed_options",
    "load_policy",
    "load_target",
    "make_config",
    "pack_key",
    "plan_run",
    "RunSpec",
    "train",
    "train_config",
    "train_pack",
]
