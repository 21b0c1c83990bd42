"""Network building blocks every learner shares."""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn


def mlp(sizes: Sequence[int], activation=nn.ReLU, output_activation=nn.Identity) -> nn.Sequential:
    """Linear layers with ``activation`` between them and ``output_activation`` after the last.

    Args:
        sizes: layer widths, input first, output last.
        activation: module class between layers (ReLU for Q-learning and actor-critics, tanh for PPO).
        output_activation: module class applied to the output.
    """
    layers = []
    for j in range(len(sizes) - 1):
        act = activation if j < len(sizes) - 2 else output_activation
        layers += [nn.Linear(sizes[j], sizes[j + 1]), act()]
    return nn.Sequential(*layers)


def make_adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel (about 2x faster than foreach on CPU here), foreach where unavailable.

    Args:
        params: the parameters to optimise.
        lr: learning rate.
    """
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr, foreach=True)
