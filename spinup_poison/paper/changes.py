"""The report's last section: the verdicts that moved since an earlier report committed to git.

``paper report --changes_since REF`` reads the report committed at REF (``baseline_report``),
reads the claim rows of both reports (``read_claims``) and appends what changed between them
(``changes_lines``): the counts per verdict then and now, the claims whose verdict moved, and the
claims new in this report or gone since. The baseline is pinned by its full sha, written into the
report as ``<!-- changes_since: SHA REF -->`` right before the section (``MARK``), and read back
from the earlier report when no REF is given (``report_baseline``), so that a plain ``paper
report`` on the same results writes the same file byte for byte, even after the branch REF named
has moved on.
"""

from __future__ import annotations

import os
import re
import subprocess
from typing import Optional

from spinup_poison.paper.rules import CAVEAT, VERDICT_NAMES
from spinup_poison.utils.config import ConfigError

REPORT = "docs/REPRODUCTION.md"  # where the report is committed, as from the repository's top
MARK = "<!-- changes_since: {sha} {ref} -->"  # the recorded baseline, the line before the section
# The ref as asked may hold blanks (``main@{2 days ago}``): all up to the comment's end is its name.
_MARK = re.compile(r"^<!-- changes_since: ([0-9a-f]{40}|[0-9a-f]{64})(?: (.+?))? -->$")
# Sections that repeat rows of the items' sections (a summary, this section, the older hand-kept
# record of changed verdicts): their rows would count a claim twice, or a claim of another report.
SKIPPED = ("## Summary", "## Changes since", "## Verdicts changed")
RULES = "## The rules"  # the section stating the rules: two reports with the same one judged alike
_SCALE = re.compile(r"^###\s+(\S+)\s+scale\b")
_PIPE = re.compile(r"(?<!\\)\|")  # a cell's separator; an escaped \| stays inside its cell
_RULE_CELL = re.compile(r"^:?-+:?$")  # a separator row's cell: ---, :---, ---:, :---:
_SHARED = re.compile(r" \(same evidence as [^)]*\)$")  # the report's mark on a row another item counts
GIT_TIMEOUT = 60  # seconds: a local read of one file; longer means something is wrong with git


def _cells(line: str) -> list[str]:
    """The stripped cells of a markdown table row.

    Args:
        line: the row, such as ``| a | b |`` (the outer pipes may be missing, cells may be padded).
    """
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip() for c in _PIPE.split(body)]


def read_claims(text: str) -> dict:
    """The claim rows of a report's markdown: (item, scale, claim) -> (verdict, ours).

    A claim table is a markdown table whose header's first cell is ``claim`` and last cell is
    ``verdict`` (either case; padded cells and separator rows such as ``|---|`` or ``|:--|--:|``, as
    the ``tabulate`` library's "github" format writes them, are read alike). The item is the text
    before the colon of the nearest ``## <item>: ...`` heading above the row, the scale the first
    word of the nearest ``### <scale> scale...`` heading below that (``-`` if none). Sections headed
    ``## Summary``, ``## Changes since`` or ``## Verdicts changed`` repeat rows and are skipped, and
    so are rows whose verdict is ``caveat`` (no claims) and anything inside a fenced code block. A
    key seen twice keeps its first row.

    Args:
        text: the report's markdown.
    """
    claims: dict = {}
    item, scale, skip, fenced = "", "-", False, False
    header: Optional[list[str]] = None  # the current claim table's header; None outside one
    for line in text.splitlines():
        if line.lstrip().startswith("```"):  # an embedded listing: its lines are no headings or rows
            fenced, header = not fenced, None
            continue
        if fenced:
            continue
        if line.startswith("## "):
            item, scale, header = line[3:].split(":", 1)[0].strip(), "-", None
            skip = line.startswith(SKIPPED)
            continue
        found = _SCALE.match(line)
        if found:
            scale, header = found.group(1), None
            continue
        if not line.lstrip().startswith("|"):  # a table ends at its first line that is no row
            header = None
            continue
        cells = _cells(line)
        if header is None:  # a table's first row is its header
            low = [c.lower() for c in cells]
            header = low if low[0] == "claim" and low[-1] == "verdict" and len(low) > 1 else []
            continue
        if skip or not header or all(_RULE_CELL.match(c) for c in cells):
            continue
        claim, verdict = cells[0], _SHARED.sub("", cells[-1])  # a repeated row's verdict is its own
        # The "ours" column by its name; a row of another width is read as far as it is sure.
        ours = cells[header.index("ours")] if "ours" in header and len(cells) == len(header) else ""
        if verdict.lower() == CAVEAT or not claim:
            continue
        claims.setdefault((item, scale, claim), (verdict, ours))
    return claims


def _rules(text: str) -> str:
    """The section stating the rules of a report (``RULES``, up to the next ``##`` heading); "" if none.

    Args:
        text: the report's markdown.
    """
    lines, inside = [], False
    for line in text.splitlines():
        if line.startswith("## "):
            inside = line.strip() == RULES
        elif inside:
            lines.append(line)
    return "\n".join(lines).strip()


def _where(key: tuple) -> str:
    """A claim's item and scale as the section's first column shows them: ``whole (paper)``.

    Args:
        key: (item, scale, claim).
    """
    item, scale, _ = key
    return item if scale == "-" else f"{item} ({scale})"


def changes_lines(old_text: str, new_text: str, ref: str, sha: str) -> list[str]:
    """The section that compares this report's verdicts with those of an earlier report.

    Its heading names the earlier report's commit; then what it compares, the claims counted per
    verdict then and now, a table of the claims whose verdict changed, and the claims new in this
    report and those gone since. Claims are keyed by (item, scale, claim text) (``read_claims``); a
    claim whose text changed counts as one gone and one new. Rows are sorted by the items' order in
    this report (then in the earlier one, for items it no longer has), then scale, then claim, so
    the same inputs give the same lines.

    Args:
        old_text: the earlier report's markdown (``baseline_report``).
        new_text: this report's markdown (without this section; one there would be skipped).
        ref: the git ref the earlier report was asked by (a branch, tag or sha), for the heading.
        sha: the commit it resolved to (full sha).
    """
    old, new = read_claims(old_text), read_claims(new_text)
    order: dict = {}  # (item, scale) -> its rank: this report's order, then the earlier's
    for item, scale, _ in [*new, *old]:
        order.setdefault((item, scale), len(order))
    key = lambda k: (order[k[:2]], k[2])
    changed = sorted((k for k in new if k in old and old[k][0] != new[k][0]), key=key)
    added = sorted((k for k in new if k not in old), key=key)
    gone = sorted((k for k in old if k not in new), key=key)
    same_rules = _rules(old_text) == _rules(new_text)
    rules = (
        "both state the same rules, so a verdict that moved was moved by the results"
        if same_rules
        else "the rules changed since that commit (the two reports' sections on the rules differ), so "
        "a verdict may have moved by the rules as well as by the results"
    )
    lines = [
        f"## Changes since {ref} ({sha[:12]})",
        "",
        f"The verdicts of this report against those of the report committed at {sha[:12]}, claim by "
        f"claim (a claim is its item, scale and text; caveats are no claims): {rules}.",
        "",
        "| verdict | then | now |",
        "|---|---|---|",
    ]
    then = [v for v, _ in old.values()]
    now = [v for v, _ in new.values()]
    seen = set(then) | set(now)
    # The rules' verdicts in their order, then any other (an older report's) alphabetically.
    for v in [*(v for v in VERDICT_NAMES if v in seen), *sorted(seen - set(VERDICT_NAMES))]:
        lines.append(f"| {v} | {then.count(v)} | {now.count(v)} |")
    lines += [f"| all claims | {len(then)} | {len(now)} |", ""]
    both = sum(1 for k in new if k in old)
    lines += [
        f"Of the {both} claims in both reports, {len(changed)} changed verdict; new in this report: "
        f"{len(added)}, gone since: {len(gone)}.",
        "",
    ]
    if changed:
        lines += [
            "Verdicts changed:",
            "",
            "| item (scale) | claim | then | now | ours now |",
            "|---|---|---|---|---|",
            *(f"| {_where(k)} | {k[2]} | {old[k][0]} | {new[k][0]} | {new[k][1]} |" for k in changed),
            "",
        ]
    if added:
        lines += ["New in this report:", "", "| item (scale) | claim | now |", "|---|---|---|"]
        lines += [f"| {_where(k)} | {k[2]} | {new[k][0]} |" for k in added] + [""]
    if gone:
        lines += ["Gone since:", "", "| item (scale) | claim | then |", "|---|---|---|"]
        lines += [f"| {_where(k)} | {k[2]} | {old[k][0]} |" for k in gone] + [""]
    return lines[:-1]  # the caller separates sections


def _shown(ref: str) -> str:
    """``ref`` as an error line may show it: as given, or quoted when it holds blanks or control
    characters (a message stays one line).

    Args:
        ref: the ref as given.
    """
    return ref if ref.isprintable() and not any(c.isspace() for c in ref) else repr(ref)


def _git(repo_root: str, *args: str) -> subprocess.CompletedProcess:
    """``git -C repo_root ARGS``, its output as bytes; raises OSError when git cannot be run, and
    subprocess.TimeoutExpired when it hangs.

    Args:
        repo_root: the repository's folder.
        args: git's arguments.
    """
    return subprocess.run(["git", "-C", repo_root, *args], capture_output=True, timeout=GIT_TIMEOUT)


def baseline_report(
    ref: str, repo_root: str, path: str = REPORT, *, label: Optional[str] = None
) -> tuple[str, str]:
    """(full sha, text) of the report committed at ``ref`` in the repository at ``repo_root``.

    ``ref`` is resolved by ``git rev-parse --verify REF^{commit}`` and the report read by ``git show
    SHA:PATH``. Any failure (git missing, not a repository, an unknown ref, no report at that
    commit, a report that is not UTF-8) is a ConfigError of one line saying what is wrong and what
    is allowed.

    Args:
        ref: a git ref of an earlier report: a branch, tag or (abbreviated) sha.
        repo_root: the project's checkout (a git repository or worktree).
        path: the report's path in the repository, from its top.
        label: how the error line names what was asked (default ``--changes_since REF``).
    """
    label = label or f"--changes_since {_shown(ref)}"
    advice = "give --changes_since a git ref (branch, tag or sha) of an earlier report"
    if not ref or ref.startswith("-") or not ref.isprintable():  # git would read it as an option
        raise ConfigError(f"{label}: not a git ref; {advice}")
    try:
        found = _git(repo_root, "rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}")
        if found.returncode != 0:
            inside = _git(repo_root, "rev-parse", "--git-dir")  # which of the two is wrong
            if inside.returncode != 0:
                why = (inside.stderr.decode(errors="replace").strip().splitlines() or ["not a repository"])[0]
                raise ConfigError(
                    f"{label}: {repo_root} is not a git repository ({why}); the earlier report is read from "
                    "the history of the project's git checkout: run from one"
                )
            raise ConfigError(f"{label}: not a commit of the repository at {repo_root}; {advice}")
        sha = found.stdout.decode().strip()
        shown = _git(repo_root, "show", f"{sha}:{path}")
    except OSError as e:
        raise ConfigError(
            f"{label}: git cannot be run ({e.strerror or e}); the earlier report is read from the "
            "repository's history with git: install it, or leave --changes_since out"
        ) from None
    except subprocess.TimeoutExpired:
        raise ConfigError(f"{label}: git did not answer in {GIT_TIMEOUT} s; {advice}") from None
    if shown.returncode != 0:
        raise ConfigError(f"{label}: commit {sha[:12]} has no {path}; {advice}")
    try:
        return sha, shown.stdout.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{label}: {path} at commit {sha[:12]} is not UTF-8 text; {advice}") from None


def recorded_baseline(text: str) -> Optional[tuple[str, str]]:
    """(sha, ref) of the baseline a report records (its ``MARK`` line); None if it records none.

    Args:
        text: the report's markdown.
    """
    for line in text.splitlines():
        found = _MARK.match(line)
        if found:
            return found.group(1), found.group(2) or found.group(1)[:12]
    return None


def report_baseline(
    changes_since: Optional[str], report_path: str, repo_root: Optional[str]
) -> Optional[tuple[str, str, str]]:
    """(ref, sha, text) of the earlier report this one is compared with, or None when there is none.

    The baseline is ``changes_since`` when given, else the one the earlier report at
    ``report_path`` records (so that the same results give the same file again). Errors (no
    repository, a bad ref) are ConfigErrors of one line (``baseline_report``).

    Args:
        changes_since: ``--changes_since``: a git ref of an earlier report, or None.
        report_path: the report to be written (an earlier report there may record a baseline).
        repo_root: the project's checkout (``report.project_root``), or None for an installed copy.
    """
    if changes_since is None:
        try:
            with open(report_path, encoding="utf-8") as f:
                recorded = recorded_baseline(f.read())
        except (OSError, UnicodeDecodeError):  # no earlier report (or not one): no baseline
            recorded = None
        if recorded is None:
            return None
        # The recorded sha, not the ref's name: a branch moves, and the file must come out the same.
        (asked, ref), label = recorded, f"--report {report_path}'s recorded baseline {recorded[0]}"
    else:
        asked = ref = changes_since
        label = f"--changes_since {_shown(ref)}"
    if repo_root is None:
        pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        raise ConfigError(
            f"{label}: the package at {pkg} is not in a project checkout, so there is no git history to "
            "read an earlier report from; run from a git checkout of the project"
            + (", or leave --changes_since out" if changes_since else ", or give a new --report")
        )
    sha, text = baseline_report(asked, repo_root, label=label)
    return ref, sha, text


def changes_section(ref: str, sha: str, old_text: str, new_text: str) -> list[str]:
    """The recorded baseline (``MARK``) and the section (``changes_lines``), to end the report.

    Args:
        ref, sha: the baseline as asked (a ref's name, for the heading) and resolved (full sha).
        old_text: the earlier report's markdown.
        new_text: this report's markdown so far.
    """
    return [MARK.format(sha=sha, ref=ref), *changes_lines(old_text, new_text, ref, sha)]
