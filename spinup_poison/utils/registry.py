"""One registry class for every kind of named entry the project is extended by: attacks
(``attacks.registry``), defences (``defences.registry``), learners (``algos.names``) and the
paper's items (``paper.plan``). A registry is per process (``utils.plugins`` loads a user's modules
in every process that runs the runs), records where each entry was registered and keeps its entries
in the order they were registered, built-in ones first; its messages name the kind and the
module-level functions that wrap it (``register_attack``, ``unregister_attack``, ...), so each kind
keeps its own words.
"""

from __future__ import annotations

import re
from typing import Callable, Generic, Iterator, Optional, TypeVar

from spinup_poison.utils.plugins import Origin, registering_origin

Entry = TypeVar("Entry")
NAME = re.compile(r"[A-Za-z0-9_]+")  # a command-line value and a part of run directory names


class Registry(Generic[Entry]):
    """Named entries of one kind.

    Args:
        kind: what an entry is, in messages ("attack", "defence", "learner", "paper item").
        entry_type: the class every entry must be (a ``TypeError`` names it otherwise).
        name_pattern: the names allowed (default: letters, digits and underscores), or None for
            any name.
        check: ``check(entry, registry) -> None``, the kind's own checks of a new entry (raises a
            ValueError); None for none.
        functions: the name the kind's register and unregister functions go by in messages (e.g.
            "attack" for ``register_attack``); default ``kind``.
    """

    def __init__(
        self,
        kind: str,
        entry_type: type,
        name_pattern: Optional[re.Pattern] = NAME,
        check: Optional[Callable[[Entry, Registry], None]] = None,
        functions: Optional[str] = None,
    ):
        self.kind = kind
        self.entry_type = entry_type
        self.name_pattern = name_pattern
        self._check = check
        self._functions = functions or kind
        self._entries: dict[str, Entry] = {}
        self._origins: dict[str, Origin] = {}

    def register(self, entry: Entry) -> Entry:
        """Add ``entry`` (its ``name`` must not be registered yet); returns it.

        Args:
            entry: an instance of ``entry_type`` with a ``name``.
        """
        if not isinstance(entry, self.entry_type):
            raise TypeError(
                f"register_{self._functions} takes a {self.entry_type.__name__}, got {type(entry).__name__}"
            )
        name = entry.name
        if self.name_pattern is not None and not (
            isinstance(name, str) and self.name_pattern.fullmatch(name)
        ):
            raise ValueError(f"{self.kind} name {name!r}: use letters, digits and underscores only")
        if name in self._entries:
            said = getattr(self._entries[name], "summary", "")
            raise ValueError(
                f"{self.kind} {name!r} is already registered{f' ({said})' if said else ''}; "
                f"pick another name, or unregister_{self._functions}({name!r}) first"
            )
        if self._check is not None:
            self._check(entry, self)
        self._entries[name] = entry
        # Where it was registered: the parent refuses a name its workers could not resolve.
        self._origins[name] = registering_origin()
        return entry

    def unregister(self, name: str) -> Entry:
        """Remove the entry ``name`` (tests, and replacing an entry); returns it.

        Args:
            name: a registered name.
        """
        if name not in self._entries:
            raise ValueError(
                f"{self.kind} {name!r} is not registered; registered: {', '.join(self._entries)}"
            )
        self._origins.pop(name, None)
        return self._entries.pop(name)

    def get(self, name: str) -> Optional[Entry]:
        """The entry ``name``, or None when none has that name.

        Args:
            name: the name asked for.
        """
        return self._entries.get(name)

    def origin(self, name: str) -> Optional[Origin]:
        """Where the entry ``name`` was registered (``plugins.Origin``), or None when none has that name.

        Args:
            name: the name asked for.
        """
        return self._origins.get(name)

    def names(self) -> tuple[str, ...]:
        """The registered names, in the order they were registered."""
        return tuple(self._entries)

    def entries(self) -> tuple[Entry, ...]:
        """The registered entries, in the order of ``names()``."""
        return tuple(self._entries.values())

    def describe(self) -> str:
        """One line per entry: its name and its ``summary``."""
        width = max((len(n) for n in self._entries), default=0)
        return "\n".join(f"{n:{width}s}  {getattr(e, 'summary', '')}" for n, e in self._entries.items())

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)
