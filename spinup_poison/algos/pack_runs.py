"""Starting the members of a pack (both loops): one ``RunContext`` per member, the loop over those
that could start, and what each member's outcome is when the pack as a whole fails or stops."""

from __future__ import annotations

import os
from typing import Callable, Optional, Sequence

from spinup_poison.algos.common import Callbacks, RunContext
from spinup_poison.algos.run_files import default_output_dir
from spinup_poison.utils.config import ConfigError


class UnevenCheckpoints(ConfigError):
    """The members of a pack hold checkpoints of different epochs: the pack was stopped between two
    members' checkpoints of one epoch (a killed worker, a lost Ray node whose task is retried). They
    cannot step in lockstep, but none failed: each stays resumable, and the next command packs them
    by their checkpoints' epochs (``experiments.grid.make_packs``)."""


def check_even_start(epochs: set) -> None:
    """An ``UnevenCheckpoints`` unless every member starts from the same epoch (0: afresh).

    Args:
        epochs: the epochs (or steps) the members would continue from.
    """
    if len(epochs) > 1:
        shown = ", ".join(map(str, sorted(epochs)))
        raise UnevenCheckpoints(
            f"the runs of this pack hold checkpoints of different epochs ({shown}), so they cannot "
            "resume together; run the same command again: it packs runs by their checkpoints' epochs"
        )


def train_members(
    cfgs: Sequence,
    loop: Callable[[list], list],
    attackers: Optional[Sequence] = None,
    callbacks: Optional[Callbacks] = None,
    restart: bool = False,
) -> list:
    """Run ``loop`` over the contexts of the members that can start; returns per member its summary,
    or its exception when it failed or could not start (its pack-mates go on).

    A failure of the pack as a whole (set-up, an update) fails every member still running; an
    interruption leaves every member unfinished and resumable.

    Args:
        cfgs: the members' configs.
        loop: ``loop(contexts) -> outcomes``, one per context.
        attackers: per member, an attacker object to use instead of the configured one (or None).
        callbacks: optional observers of the loop (``Callbacks``).
        restart: start every member afresh whatever its directory holds (``--restart``).
    """
    names = [os.path.basename(default_output_dir(c).rstrip("/")) for c in cfgs]
    results: list = [None] * len(cfgs)
    ctxs, members = [], []
    try:
        for k, cfg in enumerate(cfgs):
            pack = None if len(cfgs) == 1 else {"size": len(cfgs), "member": k, "members": names}
            attacker = attackers[k] if attackers is not None else None
            try:
                ctx = RunContext(cfg, callbacks=callbacks, pack=pack, restart=restart, attacker=attacker)
            except ConfigError as e:  # this member cannot start (held by another process, ...)
                results[k] = e
                continue
            ctxs.append(ctx)
            members.append(k)
        if ctxs:
            for k, outcome in zip(members, loop(ctxs)):
                results[k] = outcome
        return results
    except UnevenCheckpoints as e:  # not a failure: every member keeps its checkpoint, resumable
        for ctx in ctxs:
            ctx.close(envs=True)
        return [e if r is None else r for r in results]
    except Exception as e:
        for ctx in ctxs:
            if ctx.failed is None:
                ctx.fail(e)
        raise
    except BaseException:
        for ctx in ctxs:
            ctx.close()
        raise
