"""``python -m spinup_poison.run plot DIR [DIR ...] [--value AverageTestEpRet] [--smooth 1] [--out FILE.png]``

Learning curves from progress.txt files: every run directory found under the given directories is
grouped by variant (its name without the ``_s<seed>`` suffix). ``BAND`` below says what each
variant's line and band are, as ``--help`` and the figure's legend do. ``--smooth k`` averages each
curve over a trailing window of k epochs. ``--xaxis`` picks the x column (TotalEnvInteracts or
Epoch). ``--out`` must end in .png, .pdf or .svg, in a directory that can be written; a damaged
progress.txt (a row whose fields do not match its header) is named with its line. Either is one
``error:`` line, before anything is drawn.
"""

from __future__ import annotations

from typing import Optional

from spinup_poison.utils.flags import Flag, HelpRequested, parse_command
from spinup_poison.utils.plotting import plot_curves

COMMAND = "python -m spinup_poison.run plot"
BAND = (
    "Each variant is one line, the mean over its seeds, with a band of mean ± 1 sample standard\n"
    "deviation (ddof=1) over those seeds, at each epoch all of them reached (of the smoothed curves\n"
    "with --smooth; no band for a variant of one seed). --per_seed true draws each seed's curve\n"
    "instead of the band. Each legend entry names its variant's seed count."
)
FLAGS = {
    "value": Flag(str, "AverageTestEpRet", "the progress.txt column to plot"),
    "xaxis": Flag(str, "TotalEnvInteracts", "the x column (TotalEnvInteracts or Epoch)"),
    "smooth": Flag(
        int,
        1,
        "average each curve over a trailing window of this many epochs (before mean and band)",
        at_least=1,
    ),
    "out": Flag(Optional[str], None, "the figure to write: .png, .pdf or .svg (default DIR/<value>.png)"),
    "title": Flag(str, "", "the figure's title", many=True),
    "per_seed": Flag(
        bool,
        False,
        "draw each seed's curve beside its variant's mean instead of the ± 1 sample std band",
    ),
}


def main(argv: list[str]) -> int:
    """The ``plot`` command; returns the exit status.

    Args:
        argv: the arguments after ``plot``: directories, then the flags in ``FLAGS``.
    """
    try:
        dirs, f = parse_command(argv, FLAGS, COMMAND, "DIR [DIR ...]", min_positional=1)
    except HelpRequested as h:
        raise HelpRequested(f"{h}\n\n{BAND}") from None
    title = " ".join(f["title"]) if isinstance(f["title"], list) else (f["title"] or None)
    out = plot_curves(
        dirs,
        value=f["value"],
        xaxis=f["xaxis"],
        smooth_k=f["smooth"],
        out=f["out"],
        title=title,
        per_seed=f["per_seed"],
    )
    print(f"saved {out}")
    return 0
