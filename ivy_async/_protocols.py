"""Protocols shared across floors: what one part of the package may ask of another's objects.

A protocol here names an optional capability that several classes have, so the code that uses
it states what it expects instead of probing with ``getattr``; `ClosedOnExit` is the one
``with`` block that the recorders, the publishers and the sync scheduler share. It imports
nothing of the package at run time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from types import TracebackType
from typing import TYPE_CHECKING, Protocol, TypeVar, runtime_checkable

if TYPE_CHECKING:
    from ._command import Activation

__all__ = ["ClosedOnExit", "HasChildren", "Named", "listen"]

_C = TypeVar("_C", bound="ClosedOnExit")


@runtime_checkable
class HasChildren(Protocol):
    """A step program that runs children of its own and can list the active ones.

    Optional on a [`StepProgram`][ivy_async.StepProgram]: the sequence and group programs have
    it, and a user's program may too. Snapshots show the children it returns nested under its
    frame.
    """

    def children(self) -> Iterable[Activation]:
        """The activations of the children running now (outermost first)."""
        ...


@runtime_checkable
class Named(Protocol):
    """Something with a readable ``name`` (a gamepad predicate, an axis, a binding)."""

    name: str


class ClosedOnExit:
    """A base for objects that can be a ``with`` block: leaving it calls ``close()``.

    A subclass that treats an exception leaving the block apart overrides ``_close_on_exit``.
    """

    __slots__ = ()

    def close(self) -> None:
        """Stop (each subclass says what that means)."""
        raise NotImplementedError

    def __enter__(self: _C) -> _C:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._close_on_exit(exc)

    def _close_on_exit(self, exc: BaseException | None) -> None:
        """Leaving the ``with`` block (``exc``: the exception leaving it, if any): ``close()``."""
        self.close()


def listen(listeners: list[Callable[[], None]], fn: Callable[[], None]) -> Callable[[], None]:
    """Add ``fn`` to ``listeners``; return what takes it off again (idempotent)."""
    listeners.append(fn)

    def remove() -> None:
        if fn in listeners:
            listeners.remove(fn)

    return remove
