"""A command's requirements: a frozenset that walks its members in the order they were declared.

Why an ordered set
------------------
Requirements are compared and tested as a set (``arm in cmd.requires``, ``a.requires &
b.requires``), but the scheduler also *walks* them: to find the holders of a newcomer's
requirements, to pick the one it is "queued behind", to interrupt holders one by one. A plain
``frozenset`` walks in hash order: for strings that changes with ``PYTHONHASHSEED`` and for
subsystem objects with their memory addresses, so the same program made different decisions in
different processes. `Requirements` is a ``frozenset`` (so every set operation, comparison and
``isinstance`` check holds), whose iteration follows the declaration, duplicates dropped; the set
operations that make a new set of requirements (``|``, ``&``, ``-`` and their method forms) keep
that order too: the left operand's members first, then the new ones of the right operand (an
intersection with a plain set follows the requirements' order, whichever side they are on).

Invariant: ``tuple(reqs) == reqs.declared`` and ``frozenset(reqs.declared) == reqs``.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Iterator
from collections.abc import Set as AbstractSet
from typing import Any

__all__ = ["Requirements", "union_of"]


class Requirements(frozenset[Hashable]):
    """The requirements of a command, iterated in the order they were declared.

    >>> reqs = Requirements(["drivetrain", "arm", "drivetrain"])
    >>> list(reqs)
    ['drivetrain', 'arm']
    >>> reqs == frozenset({"arm", "drivetrain"})
    True
    """

    __slots__ = ("declared",)

    declared: tuple[Hashable, ...]
    """The members in declaration order, each once."""

    def __new__(cls, members: Iterable[Hashable] = ()) -> Requirements:
        declared = tuple(dict.fromkeys(members))
        self = super().__new__(cls, declared)
        self.declared = declared
        return self

    def __iter__(self) -> Iterator[Hashable]:
        return iter(self.declared)

    def __reversed__(self) -> Iterator[Hashable]:
        return reversed(self.declared)

    def __reduce__(self) -> tuple[Any, ...]:
        return (Requirements, (self.declared,))

    def __repr__(self) -> str:
        return f"Requirements({list(self.declared)!r})"

    # The set operations that build requirements keep the declaration order. The reflected ones
    # are what Python calls for ``frozenset() & reqs``: a subclass's reflected method goes first.

    def __or__(self, other: AbstractSet[Any]) -> Requirements:
        if not isinstance(other, (set, frozenset)):
            return NotImplemented
        return Requirements((*self.declared, *_walk(other)))

    def __ror__(self, other: AbstractSet[Any]) -> Requirements:  # type: ignore[override]
        if not isinstance(other, (set, frozenset)):
            return NotImplemented
        return Requirements((*_walk(other), *self.declared))

    def __and__(self, other: AbstractSet[Any]) -> Requirements:
        if not isinstance(other, (set, frozenset)):
            return NotImplemented
        return Requirements(r for r in self.declared if r in other)

    def __rand__(self, other: AbstractSet[Any]) -> Requirements:  # type: ignore[override]
        if not isinstance(other, (set, frozenset)):
            return NotImplemented
        # ``other`` may be a plain set (hash order): the common members, in this one's order.
        return Requirements(r for r in self.declared if r in other)

    def __sub__(self, other: AbstractSet[Any]) -> Requirements:
        if not isinstance(other, (set, frozenset)):
            return NotImplemented
        return Requirements(r for r in self.declared if r not in other)

    def union(self, *others: Iterable[Any]) -> Requirements:
        """The members of this and of ``others``, in that order."""
        return Requirements((*self.declared, *(r for other in others for r in _walk(other))))

    def intersection(self, *others: Iterable[Any]) -> Requirements:
        """The members that every one of ``others`` has too, in this one's order."""
        sets = [o if isinstance(o, (set, frozenset)) else frozenset(o) for o in others]
        return Requirements(r for r in self.declared if all(r in s for s in sets))

    def difference(self, *others: Iterable[Any]) -> Requirements:
        """The members that none of ``others`` has, in this one's order."""
        sets = [o if isinstance(o, (set, frozenset)) else frozenset(o) for o in others]
        return Requirements(r for r in self.declared if not any(r in s for s in sets))


def _walk(members: Iterable[Any]) -> Iterable[Any]:
    """``members`` in a deterministic order: declared for requirements, as given otherwise."""
    return members.declared if isinstance(members, Requirements) else members


def union_of(sets: Iterable[Iterable[Hashable]]) -> Requirements:
    """Every member of ``sets``, in order of first appearance (a composition's requirements)."""
    return Requirements(r for members in sets for r in _walk(members))
