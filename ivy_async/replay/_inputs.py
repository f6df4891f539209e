"""Inputs classes: the values a robot reads from its hardware, as dataclasses the log can carry.

An inputs class is a dataclass whose fields are bool, int, float, str, a list or tuple of one
of those, or another inputs class (nested). `schema_of` turns it into a flat list of leaves
(``pose/x``, ``pose/y``...), each with its WPILOG type, once per class; the log writes and reads
the leaves, and records the schema so that a replay can tell when the class changed.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import types
import typing
from dataclasses import dataclass
from typing import Any, TypeVar, Union

from ivy_async._errors import IvyTypeError

if sys.version_info >= (3, 11):
    from typing import dataclass_transform
else:  # pragma: no cover - Python 3.10 (anyio depends on typing_extensions there)
    from typing_extensions import dataclass_transform

__all__ = ["Leaf", "Schema", "inputs", "is_inputs", "schema_of"]

T = TypeVar("T")

_MARK = "__ivy_inputs__"

# The WPILOG type of each scalar, and of a sequence of it.
_SCALARS: dict[type, str] = {bool: "boolean", int: "int64", float: "double", str: "string"}


@dataclass(frozen=True, slots=True)
class Leaf:
    """One logged field of an inputs class: its path from the object, and its WPILOG type."""

    path: tuple[str, ...]
    """Attribute names from the object down to the field (one, unless nested)."""
    type: str
    """The WPILOG type: ``boolean``, ``int64``, ``double``, ``string``, or those with ``[]``."""
    sequence: Any
    """``list`` or ``tuple`` for an array field (the type replay gives back), else None."""

    @property
    def name(self) -> str:
        """The field's name under the key (``pose/x`` for a nested field)."""
        return "/".join(self.path)


@dataclass(frozen=True, slots=True)
class Schema:
    """The leaves of one inputs class, in declaration order."""

    cls: type
    leaves: tuple[Leaf, ...]
    flat: bool = False
    """Every leaf a top-level attribute that is not a list, in an object with a ``__dict__``:
    a replay sets them all with one ``__dict__.update``."""

    @property
    def fields(self) -> dict[str, str]:
        """Field name -> WPILOG type, as recorded in a log."""
        return {leaf.name: leaf.type for leaf in self.leaves}

    def to_json(self) -> str:
        return json.dumps({"class": self.cls.__name__, "fields": self.fields})


@dataclass_transform()
def inputs(cls: type[T]) -> type[T]:
    """Make ``cls`` an inputs class: a dataclass whose fields the log records each cycle.

    The fields may be bool, int, float, str, lists or tuples of one of those, or another inputs
    class. An existing dataclass is accepted as it is; a plain class becomes a dataclass. Every
    field needs a default, so the hardware layer can fill a fresh object:

        @replay.inputs
        class ArmInputs:
            angle: float = 0.0            # degrees
            velocity: float = 0.0         # degrees per second
            at_limit: bool = False

        arm_io.update(arm_inputs)           # the hardware (or the simulator) fills it
        log.inputs("Arm", arm_inputs)       # logged when recording, overwritten when replaying
    """
    if not isinstance(cls, type):
        raise IvyTypeError(f"replay.inputs: expected a class, got {cls!r}")
    if not dataclasses.is_dataclass(cls):
        cls = dataclass(cls)
    schema = _build(cls, ())
    flat = "__slots__" not in cls.__dict__ and all(
        len(leaf.path) == 1 and leaf.sequence is not list for leaf in schema.leaves
    )
    schema = Schema(cls, schema.leaves, flat)
    setattr(cls, _MARK, schema)
    return cls


def is_inputs(cls: object) -> bool:
    """True for a class made by [`inputs`][ivy_async.replay.inputs]."""
    return isinstance(cls, type) and isinstance(cls.__dict__.get(_MARK), Schema)


def schema_of(obj: object, where: str) -> Schema:
    """The schema of ``obj``'s class (an inputs class), or a clear error naming ``where``."""
    found = type(obj).__dict__.get(_MARK)
    if not isinstance(found, Schema):
        raise IvyTypeError(
            f"{where}: {obj!r} ({type(obj).__name__}) is not an inputs object; decorate its "
            "class with @replay.inputs"
        )
    return found


def _build(cls: type, prefix: tuple[str, ...]) -> Schema:
    try:
        hints = typing.get_type_hints(cls)
    except Exception as exc:
        raise IvyTypeError(
            f"replay.inputs({cls.__name__}): cannot resolve its field types: {exc}"
        ) from exc
    leaves: list[Leaf] = []
    for f in dataclasses.fields(cls):
        hint = hints.get(f.name, f.type)
        path = (*prefix, f.name)
        where = f"replay.inputs({cls.__name__}): field {f.name!r}"
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise IvyTypeError(f"{where} needs a default value (the hardware layer fills it)")
        if isinstance(hint, type) and is_inputs(hint):
            leaves.extend(_build(hint, path).leaves)
            continue
        leaves.append(_leaf(hint, path, where))
    return Schema(cls, tuple(leaves))


def _leaf(hint: Any, path: tuple[str, ...], where: str) -> Leaf:
    if hint in _SCALARS:
        return Leaf(path, _SCALARS[hint], None)
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (list, tuple):
        item = args[0] if args else None
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            item = None  # a fixed-shape tuple: say how to spell it below
        if item in _SCALARS:
            return Leaf(path, _SCALARS[item] + "[]", origin)
    if origin in (Union, types.UnionType):
        raise IvyTypeError(f"{where}: {hint!r} is optional; inputs fields always have a value")
    raise IvyTypeError(
        f"{where} has type {hint!r}; inputs fields are bool, int, float, str, list[T] or "
        "tuple[T, ...] of those, or another @replay.inputs class"
    )
