"""A user's modules that register attacks, defences or learners, loaded by every process that runs
the runs: ``--import MODULE`` (``imports=[...]`` in Python) and the ``spinup_poison.plugins``
entry points of installed distributions (docs/extending.md, "Plugins").

A registry is per process, so a name is known only where the module that registers it was
imported. ``load_plugins(imports)`` is that one step, taken by every process entry point: the
command line before it parses any option, the grid's worker processes and Ray tasks before they
train (their runs' configs carry ``imports``), MPI ranks before they rebuild their config, and
``make_config`` for the Python API. ``Origin`` records where each entry was registered, so the
parent can refuse, before anything is written, a name that a fresh process could not resolve.
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import os
import re
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Iterable, Iterator, Optional, Union

from spinup_poison.utils.config import ConfigError

ENTRY_POINT_GROUP = "spinup_poison.plugins"
MODULE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
FLAG = "--import"

_loaded_entry_points: set[str] = set()  # values (``module:attr``) loaded in this process
_entry_point_modules: set[str] = set()  # their modules: every process loads them itself
_entry_points_done = False
_loading: list[str] = []  # the plugin modules being loaded now, innermost last


def normalize_imports(imports: Union[str, Iterable[str], None]) -> tuple[str, ...]:
    """``imports`` as a tuple of module names, each once, in the order given; a ConfigError for a
    value that is no dotted module name.

    Args:
        imports: a module name, several, or None (none).
    """
    if imports is None:
        return ()
    if isinstance(imports, str):
        imports = [imports]
    out: list[str] = []
    for name in imports:
        if not isinstance(name, str) or not MODULE_NAME.fullmatch(name):
            raise ConfigError(f"{FLAG} {name!r}: not a module name (e.g. mypkg.attacks)")
        if name not in out:
            out.append(name)
    return tuple(out)


def split_imports(argv: list[str]) -> tuple[tuple[str, ...], list[str]]:
    """(the modules of every ``--import A B`` or ``--import=A`` in ``argv``, the other arguments).
    An ``--import`` takes the words up to the next ``--option``, so the modules are known, and
    imported, before any other option is parsed (their names and values may depend on them).

    Args:
        argv: a command's arguments.
    """
    modules: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok.startswith(FLAG + "="):
            modules.append(tok.split("=", 1)[1])
            i += 1
        elif tok == FLAG:
            j = i + 1
            while j < len(argv) and not argv[j].startswith("-"):
                j += 1
            if j == i + 1:
                raise ConfigError(f"{FLAG} takes one or more module names")
            modules += argv[i + 1 : j]
            i = j
        else:
            rest.append(tok)
            i += 1
    return normalize_imports(modules), rest


@contextlib.contextmanager
def _loading_plugin(module: str) -> Iterator[None]:
    """Entries registered meanwhile by code of no importable module (an entry point's function
    called from here) count as registered by ``module``."""
    _loading.append(module)
    try:
        yield
    finally:
        _loading.pop()


def _one_line(e: BaseException) -> str:
    text = (str(e).strip().splitlines() or [""])[0]
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def load_entry_points() -> None:
    """Load every entry point of the group ``spinup_poison.plugins`` once in this process. Its value
    names a module (``mypkg.attacks``), whose import registers its entries, or a function
    (``mypkg.attacks:register``), called once with no arguments. One that fails is a ConfigError
    naming it (and its distribution); the ones loaded before it stay loaded, the rest are tried
    again at the next call."""
    global _entry_points_done
    if _entry_points_done:
        return
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.value in _loaded_entry_points:  # a distribution found twice on sys.path
            continue
        dist = getattr(ep, "dist", None)
        where = f" of {dist.name} {dist.version}" if dist is not None else ""
        try:
            with _loading_plugin(ep.module):
                obj = ep.load()
                if ep.attr:
                    if not callable(obj):
                        raise TypeError(f"{ep.attr} is not a function")
                    obj()
        except Exception as e:  # any failure of a user's code: one line, no traceback
            raise ConfigError(
                f"plugin entry point {ep.name} = {ep.value} (group {ENTRY_POINT_GROUP}{where}) "
                f"cannot be loaded: {_one_line(e)}"
            ) from None
        _loaded_entry_points.add(ep.value)
        _entry_point_modules.add(ep.module)
    _entry_points_done = True


def load_plugins(imports: Union[str, Iterable[str], None] = ()) -> tuple[str, ...]:
    """Load the entry points (``load_entry_points``), then import each module of ``imports`` (once:
    one imported already is left as it is). Returns the modules, as ``normalize_imports`` gives
    them. A module that cannot be imported is a ConfigError naming it and the error.

    Args:
        imports: the modules to import (``--import``; ``imports=[...]``).
    """
    modules = normalize_imports(imports)
    load_entry_points()
    for name in modules:
        if name in sys.modules:
            continue
        try:
            with _loading_plugin(name):
                importlib.import_module(name)
        except ImportError as e:
            raise ConfigError(f"{FLAG} {name}: cannot import it: {_one_line(e)}") from None
        except Exception as e:  # its code failed (a name registered twice, a syntax error)
            raise ConfigError(f"{FLAG} {name}: importing it failed: {_one_line(e)}") from None
    return modules


def entry_point_module(name: str) -> bool:
    """Whether the module ``name`` was loaded as an entry point (every process loads those itself).

    Args:
        name: a module name.
    """
    return name in _entry_point_modules


@dataclass(frozen=True)
class Origin:
    """Where an entry was registered: the module whose import registered it (the innermost module
    being executed at the time) and, for ``__main__``, the line of its top-level code then running.

    Args:
        module: the module's name (``__main__`` for a script, ``python -c`` or a notebook).
        line: in ``__main__``, the line of its top-level statement that led to the registration.
    """

    module: str
    line: Optional[int] = None

    @property
    def is_main(self) -> bool:
        """Registered by the main program (``__main__``), not by a module importable by name."""
        return self.module in ("__main__", "__mp_main__")

    def importable(self) -> bool:
        """Whether a fresh interpreter can import the module by its name: it is imported here, from
        a file or package it was found by (not made up by ``exec`` or ``types.ModuleType``), and it
        is not the main program."""
        module = sys.modules.get(self.module)
        spec = getattr(module, "__spec__", None)
        return not self.is_main and spec is not None and spec.name == self.module

    def rerun_by_spawn(self) -> bool:
        """Whether a worker process started by multiprocessing's ``spawn`` registers the entry again:
        multiprocessing re-runs the main program there as ``__mp_main__`` (a script by its path, a
        ``python -m`` module by its name, except a package's ``__main__``; never ``python -c`` or
        an interactive session), and its top-level code outside ``if __name__ == "__main__":`` runs."""
        if not self.is_main or self.line is None:
            return False
        main = sys.modules.get("__main__")
        spec_name = getattr(getattr(main, "__spec__", None), "name", None)
        path = getattr(main, "__file__", None)
        if spec_name is not None and (spec_name == "__main__" or spec_name.endswith(".__main__")):
            return False
        if path is None or os.path.splitext(os.path.basename(path))[0] == "ipython":
            return False
        try:
            with open(path, encoding="utf-8") as f:
                tree = ast.parse(f.read())
        except (OSError, SyntaxError, ValueError):
            return False
        guards = [n for n in tree.body if isinstance(n, ast.If) and _tests_main(n.test)]
        return not any(n.lineno <= self.line <= n.end_lineno for n in guards)


def _tests_main(test: ast.expr) -> bool:
    """``__name__ == "__main__"`` (either way round)."""
    if not (isinstance(test, ast.Compare) and len(test.ops) == 1 and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = [test.left, test.comparators[0]]
    names = [s for s in sides if isinstance(s, ast.Name) and s.id == "__name__"]
    consts = [s for s in sides if isinstance(s, ast.Constant) and s.value == "__main__"]
    return len(names) == 1 and len(consts) == 1


def registering_origin() -> Origin:
    """The ``Origin`` of an entry being registered now (called by ``Registry.register``): the
    innermost module whose top-level code is running. Code of the main program registering while a
    plugin loads (an entry point's function) counts as that plugin's."""
    frame = sys._getframe(1)
    while frame is not None and frame.f_code.co_name != "<module>":
        frame = frame.f_back
    if frame is None:  # called from no module's code at all (an embedding's C code)
        return Origin(_loading[-1]) if _loading else Origin("__main__")
    name = frame.f_globals.get("__name__", "__main__")
    if name in ("__main__", "__mp_main__") and _loading:
        return Origin(_loading[-1])
    return Origin(name, frame.f_lineno if name in ("__main__", "__mp_main__") else None)
