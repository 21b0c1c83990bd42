"""Starting the members of a pack (both loops): one ``RunContext`` per member, the loop over those
that could start, and what each member's outcome is when the pack as a whole fails or stops."""

from __future__ import annotations

import os
from typing import Callable, Optional, Sequence

from spinup_poison.algos.common import Callbacks, RunContext
from spinup_poison.algos.run_files import default_output_dir
from spinup_poison.utils.config import ConfigError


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
    except Exception as e:
        for ctx in ctxs:
            if ctx.failed is None:
                ctx.fail(e)
        raise
    except BaseException:
        for ctx in ctxs:
            ctx.close()
        raise
