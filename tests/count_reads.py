"""Counts, across processes, every read of a run directory's state (``store.RunState.read``), every
attacker built (``attacks.build``) and every saved target policy loaded (``policies.load_policy``):
each appends a line (pid, what, detail) to the file that ``COUNTS_ENV`` names. A test installs it in
its own process (``install(monkeypatch.setattr)``); a grid's spawned workers install it at start,
through the ``sitecustomize.py`` that ``counting_children`` writes."""

import os

COUNTS_ENV = "SPINUP_POISON_TEST_COUNTS"
TESTS = os.path.dirname(os.path.abspath(__file__))


def install(patch=setattr) -> None:
    """Wrap the three functions so each call is noted in the counts file.

    Args:
        patch: how to replace an attribute (``setattr``, or a test's ``monkeypatch.setattr``).
    """
    from spinup_poison.algos import policies
    from spinup_poison.attacks import build
    from spinup_poison.utils import store

    def note(what: str, detail: str = "") -> None:
        with open(os.environ[COUNTS_ENV], "a") as f:
            f.write(f"{os.getpid()} {what} {detail}\n")

    read, attacker, load = store.RunState.read.__func__, build._attacker, policies.load_policy

    def counted_read(cls, run_dir, busy=True):
        note("read", f"{'parent' if busy else 'worker'} {os.path.basename(run_dir)}")  # busy: no lock held
        return read(cls, run_dir, busy)

    def counted_attacker(*args, **kwargs):
        note("attacker")
        return attacker(*args, **kwargs)

    def counted_load(*args, **kwargs):
        note("target")
        return load(*args, **kwargs)

    patch(store.RunState, "read", classmethod(counted_read))
    patch(build, "_attacker", counted_attacker)
    patch(policies, "load_policy", counted_load)


def counting_children(monkeypatch, where) -> None:
    """Make every Python process started from here on (a grid's spawned workers) count too: a
    ``sitecustomize.py`` in ``where``, first on their PYTHONPATH, installs the counters.

    Args:
        monkeypatch: the test's monkeypatch (the environment comes back after the test).
        where: a folder of the test's own.
    """
    (where / "sitecustomize.py").write_text(
        "import os\nif os.environ.get(%r):\n    import count_reads\n\n    count_reads.install()\n"
        % COUNTS_ENV
    )
    paths = [str(where), TESTS, os.environ.get("PYTHONPATH", "")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))


def read_counts(path) -> list[tuple[int, str, str]]:
    """The counts file's lines as (pid, what, detail)."""
    if not os.path.exists(path):
        return []
    lines = [line.rstrip("\n").split(" ", 2) for line in open(path)]
    return [(int(pid), what, detail) for pid, what, detail in lines]
