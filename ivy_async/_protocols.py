"""Protocols shared across floors: what one part of the package may ask of another's objects.

A protocol here names an optional capability that several classes have, so the code that uses
it states what it expects instead of probing with ``getattr``. Only names and annotations live
here; it imports nothing above the lowest floor at run time.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    from ._command import Activation

__all__ = ["HasChildren"]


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
