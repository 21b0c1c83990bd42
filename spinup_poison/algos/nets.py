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


def flushing_denormals() -> bool:
    """Whether this process flushes denormal floats to zero (torch has no getter: a denormal
    product tells)."""
    return float(torch.tensor([1e-39]) * torch.tensor([1.0])) == 0.0


def scalar_state_device(opt: torch.optim.Optimizer, p: torch.Tensor) -> torch.device:
    """Where ``opt`` keeps a scalar state (Adam's step) of parameter ``p``: beside it for a fused or
    capturable optimizer, on the host otherwise (torch's own placement; checkpoints load on the host).

    Args:
        opt: the optimizer.
        p: one of its parameters.
    """
    on_device = opt.defaults.get("fused") or opt.defaults.get("capturable")
    return p.device if on_device else torch.device("cpu")


class PackState:
    """Member k's slice of a pack agent's training state, for full checkpoints (a mixin).

    A pack agent lists its stacked tensors (``pack_tensors``: each has a leading dimension that is
    a multiple of the pack's size M, member k owning the k-th block of rows) and its optimizers
    (``pack_optimizers``); it keeps one numpy generator per member in ``rngs`` and, where it samples
    with torch, one torch generator per member in ``generators``. ``member_state(k)`` then holds
    everything of member k that decides the rest of its run, and ``load_member_state`` restores it
    into any slot of a pack of any size with the same shapes.
    """

    n_members: int
    rngs: list

    def pack_tensors(self) -> dict:
        """Name -> every stacked tensor (parameters, targets, learned coefficients)."""
        raise NotImplementedError

    def pack_optimizers(self) -> dict:
        """Name -> every optimizer over stacked parameters."""
        raise NotImplementedError

    def member_rows(self, t: torch.Tensor, k: int) -> torch.Tensor:
        """Member k's block of rows of a stacked tensor (a view)."""
        r = t.shape[0] // self.n_members
        return t[k * r : (k + 1) * r]

    def member_state(self, k: int) -> dict:
        """Member k's networks, optimizer moments, random generators and counters.

        Args:
            k: the member.
        """
        optim = {}
        for name, opt in self.pack_optimizers().items():
            per_param = []
            for p in opt.param_groups[0]["params"]:
                st = opt.state.get(p, {})
                per_param.append(
                    {
                        key: (self.member_rows(v, k).clone() if v.shape == p.shape else v.clone())
                        for key, v in st.items()
                    }
                )
            optim[name] = per_param
        gens = getattr(self, "generators", None)
        return {
            "tensors": {
                name: self.member_rows(t, k).detach().clone() for name, t in self.pack_tensors().items()
            },
            "optim": optim,
            "rng": self.rngs[k].bit_generator.state,
            "generator": None if gens is None else gens[k].get_state(),
            "n_updates": getattr(self, "n_updates", 0),
        }

    def load_member_state(self, k: int, state: dict) -> None:
        """Restore what ``member_state`` returned into member k's slot.

        Args:
            k: the member.
            state: a ``member_state`` of an agent with the same shapes.
        """
        with torch.no_grad():
            for name, t in self.pack_tensors().items():
                self.member_rows(t, k).copy_(state["tensors"][name])
        for name, opt in self.pack_optimizers().items():
            for p, saved in zip(opt.param_groups[0]["params"], state["optim"][name]):
                st = opt.state[p]
                for key, v in saved.items():
                    if (
                        v.dim() > 0
                        and v.shape[1:] == p.shape[1:]
                        and v.shape[0] * self.n_members == p.shape[0]
                    ):
                        st.setdefault(key, torch.zeros_like(p))
                        self.member_rows(st[key], k).copy_(v)
                    else:  # shared by the members (Adam's step count: the pack updates in lockstep)
                        st[key] = v.to(scalar_state_device(opt, p), copy=True)
        self.rngs[k].bit_generator.state = state["rng"]
        if state["generator"] is not None:
            self.generators[k].set_state(state["generator"])
        if hasattr(self, "n_updates"):
            self.n_updates = state["n_updates"]
