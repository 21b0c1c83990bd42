"""Learning tests stop at the first epoch that reaches their threshold: the verdict "reached within
the budget" is known then, and the budget's remaining epochs would only add time."""

from __future__ import annotations

from spinup_poison.algos import Callbacks


class ThresholdReached(Exception):
    """Raised from ``on_epoch`` at the first epoch whose mean test return reaches the threshold."""


def stop_when_reached(threshold: float) -> tuple[Callbacks, list]:
    """Callbacks that raise ``ThresholdReached`` once an epoch's mean test return is at least
    ``threshold``, and the list they fill with every epoch's mean test return (nan on an epoch
    without test episodes).

    Args:
        threshold: the test return the learning test asks for.
    """
    returns: list = []

    def on_epoch(epoch, row):
        returns.append(float(row["AverageTestEpRet"]))
        if returns[-1] >= threshold:
            raise ThresholdReached(f"epoch {epoch}: {returns[-1]:.1f} >= {threshold}")

    return Callbacks(on_epoch=on_epoch), returns
