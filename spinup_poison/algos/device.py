"""Where a run's networks and replay sampling live (``--device cpu|cuda|cuda:N``).

The CPU path is the reference: on ``cpu`` nothing moves, so every number is today's. On an
accelerator the learner's networks, optimizer states and sampled minibatches live there, while the
environments, the attacker (and its target policy pi_dagger) and every random stream stay on the
host: each member's noise is drawn from its own CPU generator and then moved, so a member draws the
same numbers on any device, and pi_dagger, evaluated on one state per environment step, is a numpy
MLP (no device round trip per step). Model files and checkpoints are always written with host
tensors' values readable on a machine without the device.
"""

from __future__ import annotations

import re

import torch

from spinup_poison.attacks.registry import attack_entry
from spinup_poison.utils.config import ConfigError

DEVICE_FORMS = "cpu, cuda or cuda:N"


def check_device(cfg) -> None:
    """One ConfigError line unless ``cfg.device`` names a device this machine has and the run can
    use there.

    Args:
        cfg: a run's config (its ``device``, ``impl`` and ``attack``).
    """
    name = cfg.device
    if not re.fullmatch(r"cpu|cuda(:\d+)?", str(name)):
        raise ConfigError(f"--device {name}: unknown device; allowed: {DEVICE_FORMS}")
    if name == "cpu":
        return
    if not torch.cuda.is_available():
        raise ConfigError(
            f"--device {name}: torch sees no CUDA device on this machine "
            f"(torch.cuda.is_available() is False); allowed here: cpu"
        )
    index = int(name.split(":")[1]) if ":" in name else 0
    if index >= torch.cuda.device_count():
        raise ConfigError(
            f"--device {name}: this machine has {torch.cuda.device_count()} CUDA device(s); "
            f"allowed: cuda:0 to cuda:{torch.cuda.device_count() - 1}"
        )
    entry = attack_entry(cfg.attack)
    if entry is not None and entry.batch_seam:  # VA2C-P: it simulates the learner's update
        raise ConfigError(
            f"--device {name} with --attack {cfg.attack}: a batch attack simulates the learner's "
            f"update on the host; use --device cpu"
        )


def run_device(cfg) -> torch.device:
    """The ``torch.device`` of a checked config (``check_device``).

    Args:
        cfg: a run's config.
    """
    return torch.device(getattr(cfg, "device", "cpu"))


def host_numpy(t: torch.Tensor):
    """A tensor's values as a numpy array (no copy for a CPU tensor).

    Args:
        t: any tensor.
    """
    return t.cpu().numpy()
