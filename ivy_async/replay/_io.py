"""The inputs of a log: how an inputs key is written (recording) and given back (replaying).

Recording, each key's fields are read in one call and only those that changed since the key was
last logged are appended. Replaying, the recorded value of every field is carried forward from
the cycle that last wrote it, and the whole object is overwritten from those values; the first
time a key meets a class, the class is checked against the logged schema and entry types.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ivy_async._datalog import record_size
from ivy_async._errors import IvyTypeError

from ._format import SCHEMA, Cycle, LogData, ReplayError, Writer, entry_metadata
from ._inputs import Leaf, Schema

__all__ = ["InputsReader", "InputsWriter", "same"]

_NUMBER = record_size(0.0)
"""What a number's or a boolean's record counts towards the next flush."""


class _Field:
    """How one leaf of an inputs key is written: its entry, its appender, its last value."""

    __slots__ = ("append", "entry", "leaf", "normalize")

    def __init__(self, leaf: Leaf, entry: int, append: Callable[[int, Any, int], None]) -> None:
        self.leaf = leaf
        self.entry = entry
        self.append = append
        self.normalize = _NORMALIZE[leaf.type]


class _KeyWriter:
    """How one inputs key is written: its fields, read all at once, and their last values."""

    __slots__ = ("fields", "last", "read", "schema")

    def __init__(self, schema: Schema, fields: list[_Field]) -> None:
        self.schema = schema
        self.fields = fields
        # One C call reads every field (nested ones by dotted path), as a tuple.
        names = [".".join(f.leaf.path) for f in fields]
        getter = operator.attrgetter(*names)
        self.read: Callable[[object], tuple[Any, ...]] = (
            getter if len(names) > 1 else (lambda obj: (getter(obj),))
        )
        self.last: tuple[Any, ...] | None = None


def _scalar(kind: type, name: str) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        if type(value) is kind:
            return value
        raise TypeError(name)

    return check


def _double(value: Any) -> Any:
    kind = type(value)
    if kind is float:
        return value
    if kind is int:
        return float(value)
    raise TypeError("float")


def _array(item: Callable[[Any], Any], name: str) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        if not isinstance(value, (list, tuple)):
            raise TypeError(name)
        return tuple([item(v) for v in value])

    return check


_NORMALIZE: dict[str, Callable[[Any], Any]] = {
    "boolean": _scalar(bool, "bool"),
    "int64": _scalar(int, "int"),
    "double": _double,
    "string": _scalar(str, "str"),
}
_NORMALIZE.update({f"{t}[]": _array(fn, f"a list of {t}") for t, fn in list(_NORMALIZE.items())})


def same(a: Any, b: Any) -> bool:
    """Equal, counting NaN equal to NaN (a NaN sensor is not a change every cycle)."""
    if a == b:
        return True
    return isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)


class InputsWriter:
    """Writes inputs keys to one log file (see the module docstring)."""

    __slots__ = ("_fields", "_writer")

    def __init__(self, writer: Writer) -> None:
        self._writer = writer
        self._fields: dict[str, _KeyWriter] = {}

    def write(self, key: str, obj: object, schema: Schema) -> None:
        """Append the fields of ``obj`` that changed since ``key`` was last logged."""
        found = self._fields.get(key)
        if found is None:
            found = self._fields[key] = _KeyWriter(schema, self._start(key, schema))
        elif found.schema is not schema:
            raise IvyTypeError(
                f"Log.inputs({key!r}): logged as {found.schema.cls.__name__} before, now "
                f"{schema.cls.__name__}; one key, one inputs class"
            )
        values = found.read(obj)
        last = found.last
        if values == last:
            return  # nothing changed (the common case for many keys)
        writer = self._writer
        ts = writer.ts
        size = 0
        kept = list(values)
        fields = found.fields
        for i, value in enumerate(values):
            if last is not None:
                was = last[i]
                if value is was or value == was:
                    kept[i] = was
                    continue
            f = fields[i]
            try:
                value = f.normalize(value)
            except TypeError as exc:
                raise IvyTypeError(
                    f"Log.inputs({key!r}): field {f.leaf.name!r} of {schema.cls.__name__} "
                    f"must be {exc}, got {value!r} ({type(value).__name__})"
                ) from None
            kept[i] = value
            if last is not None and same(value, last[i]):
                continue  # a list equal to the tuple kept, or NaN again
            if type(value) is tuple:
                f.append(f.entry, list(value), ts)
                size += record_size(value)
            else:
                f.append(f.entry, value, ts)
                size += _NUMBER if type(value) is not str else record_size(value)
        found.last = tuple(kept)
        if size:
            writer.count(size)

    def _start(self, key: str, schema: Schema) -> list[_Field]:
        writer = self._writer
        writer.append(writer.entry(SCHEMA + key, "string"), "string", schema.to_json())
        fields = []
        for leaf in schema.leaves:
            meta = entry_metadata(ivy="input", key=key, field=leaf.name)
            entry = writer.entry(f"/{key}/{leaf.name}", leaf.type, meta)
            fields.append(_Field(leaf, entry, writer.appender(leaf.type)))
        return fields


class InputsReader:
    """Gives back the recorded inputs of a log, cycle by cycle (see the module docstring)."""

    __slots__ = ("_checked", "_data", "_path", "_values", "logged_keys")

    def __init__(self, data: LogData, path: Path) -> None:
        self._data = data
        self._path = path
        self._values: dict[str, dict[str, Any]] = {}
        self._checked: dict[str, type] = {}
        self.logged_keys: tuple[str, ...] = ()
        """The keys the recording logged in the current cycle."""

    def load(self, cycle: Cycle) -> None:
        """Carry every field's value forward to ``cycle``, and its keys."""
        values = self._values
        for key, name, value in cycle.inputs:
            found = values.get(key)
            if found is None:
                found = values[key] = {}
            found[name] = value
        if cycle.input_keys is not None:
            self.logged_keys = cycle.input_keys

    def apply(self, key: str, obj: object, schema: Schema, cycle: int, time: float) -> None:
        """Overwrite ``obj``'s fields with the values recorded for ``key`` (cycle ``cycle``)."""
        if key not in self.logged_keys:
            have = ", ".join(repr(k) for k in self.logged_keys) or "none"
            raise ReplayError(
                f"{self._path}: the code asks for inputs {key!r} in cycle {cycle} "
                f"(t = {time:.6f} s), which the log lacks there; the keys logged in that "
                f"cycle: {have}"
            )
        if self._checked.get(key) is not schema.cls:
            self._check_schema(key, schema, cycle)
            self._checked[key] = schema.cls
        values = self._values[key]
        if schema.flat:
            obj.__dict__.update(values)  # every field a plain attribute: one call
            return
        for leaf in schema.leaves:
            value = values[leaf.name]
            _set_leaf(obj, leaf, list(value) if leaf.sequence is list else value)

    def _check_schema(self, key: str, schema: Schema, cycle: int) -> None:
        data = self._data
        logged = data.schemas.get(key)
        name = schema.cls.__name__
        if logged is None:
            raise ReplayError(f"{self._path}: the log holds no schema for inputs {key!r}")
        recorded: dict[str, str] = logged.get("fields", {})
        mine = schema.fields
        if recorded != mine:
            missing = [f for f in recorded if f not in mine]
            extra = [f for f in mine if f not in recorded]
            changed = [
                f"{f} ({recorded[f]} in the log, {mine[f]} in {name})"
                for f in mine
                if f in recorded and recorded[f] != mine[f]
            ]
            parts = []
            if missing:
                parts.append("logged but not in the class: " + ", ".join(missing))
            if extra:
                parts.append("in the class but not logged: " + ", ".join(extra))
            if changed:
                parts.append("of another type: " + ", ".join(changed))
            raise ReplayError(
                f"{self._path}: inputs {key!r} were logged as {logged.get('class', '?')} with "
                f"other fields than {name} has now: {'; '.join(parts)}"
            )
        values = self._values.get(key, {})
        for leaf in schema.leaves:
            logged_type = data.input_types.get((key, leaf.name))
            if logged_type is not None and logged_type != leaf.type:
                raise ReplayError(
                    f"{self._path}: field {key}/{leaf.name} is {logged_type} in the log, but "
                    f"{leaf.type} in {name}"
                )
            if leaf.name not in values:
                raise ReplayError(
                    f"{self._path}: field {key}/{leaf.name} has no value in the log up to cycle "
                    f"{cycle}"
                )


def _set_leaf(obj: object, leaf: Leaf, value: Any) -> None:
    *parents, last = leaf.path
    for name in parents:
        obj = getattr(obj, name)
    setattr(obj, last, value)
