"""The package's shape, checked on its source with ``ast``.

- Short functions: none longer than `MAX_FUNCTION_LINES` lines (from the ``def`` line to the
  last line, docstring included). Classes and modules may be long when they read top to bottom
  in sections: what is checked is who owns the state, not how big a room is.
- Backend dispatch lives in ``ivy_async/_backends/``: nowhere else compares a string with
  ``"asyncio"`` or ``"trio"`` (``==``, ``!=``, ``is``, ``in`` a literal tuple, list or set that
  holds one, or a ``case "trio":``).
- Private state is written by the module that declares it: a module writes ``x._name`` (by
  ``=``, ``+=``, an annotated assignment or ``setattr(x, "_name", ...)``), with ``x`` not
  ``self``/``cls``, only when a class of that module declares ``_name`` (assigns it on ``self``
  or ``cls``, lists it in ``__slots__``, or assigns it in its body).

Each check has an allow-list of the offenders known today (file and name), to be shrunk as
the code is mended, never grown. An entry that no longer offends fails the check too, with a
message saying to delete it, so the list cannot keep a stale excuse.
"""

from __future__ import annotations

import ast
import functools
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

import ivy_async

PACKAGE = Path(ivy_async.__file__).parent
MAX_FUNCTION_LINES = 80
BACKENDS = "_kernel/_backends/"
BACKEND_NAMES = frozenset({"asyncio", "trio"})

Key = tuple[str, str]
"""An allow-list entry: a file relative to ``ivy_async/`` and a name (see each check)."""


# -- the allow-lists: today's known offenders, each a current violation ---------------------------

# (file, qualified name of the function).
LONG_DEFINITIONS: frozenset[Key] = frozenset()  # every function is within bounds

# (file, qualified name of the function or class holding the comparison, or "<module>").
BACKEND_COMPARISONS: frozenset[Key] = frozenset()  # every backend test is in _backends/

# (file, private attribute written from outside its class). The run record's fields are
# written by the scheduler, the driver and the parking lot while the run record gets methods
# of its own; the others are flags of the scheduler set by the code that runs user code.
PRIVATE_WRITES: frozenset[Key] = frozenset(
    {
        # asyncio's own future protocol
        ("_kernel/_backends/asyncio.py", "_asyncio_future_blocking"),
    }
)


# -- the checks ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Violation:
    """One place that breaks a rule: ``key`` is what an allow-list entry for it would be."""

    path: str
    line: int
    name: str
    message: str

    @property
    def key(self) -> Key:
        return (self.path, self.name)

    def __str__(self) -> str:
        return f"ivy_async/{self.path}:{self.line}: {self.message}"


@functools.cache
def _scopes(tree: ast.Module) -> tuple[tuple[ast.AST, str], ...]:
    """Every node with the qualified name of the function or class it is in (``"<module>"``),
    walked once per module."""
    found: list[tuple[ast.AST, str]] = []
    stack: list[tuple[ast.AST, str]] = [(tree, "<module>")]
    defs = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
    while stack:
        node, scope = stack.pop()
        for child in ast.iter_child_nodes(node):
            found.append((child, scope))
            if isinstance(child, defs):
                stack.append(
                    (child, child.name if scope == "<module>" else f"{scope}.{child.name}")
                )
            else:
                stack.append((child, scope))
    return tuple(found)


def long_definitions(path: str, tree: ast.Module) -> list[Violation]:
    """Functions over `MAX_FUNCTION_LINES` lines."""
    found = []
    limit = MAX_FUNCTION_LINES
    for node, scope in _scopes(tree):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        lines = (node.end_lineno or node.lineno) - node.lineno + 1
        if lines > limit:
            name = node.name if scope == "<module>" else f"{scope}.{node.name}"
            found.append(
                Violation(
                    path,
                    node.lineno,
                    name,
                    f"function {name} is {lines} lines long (at most {limit}): split it into "
                    "smaller pieces, each with one job",
                )
            )
    return found


def _names_a_backend(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and node.value in BACKEND_NAMES


def _holds_a_backend(node: ast.AST) -> bool:
    return isinstance(node, (ast.Tuple, ast.List, ast.Set)) and any(
        _names_a_backend(e) for e in node.elts
    )


def backend_comparisons(path: str, tree: ast.Module) -> list[Violation]:
    """String comparisons with ``"asyncio"``/``"trio"`` outside ``_backends/``."""
    if path.startswith(BACKENDS):
        return []
    found = []
    for node, scope in _scopes(tree):
        hit = False
        if isinstance(node, ast.Compare):
            lefts = [node.left, *node.comparators[:-1]]
            for left, op, right in zip(lefts, node.ops, node.comparators, strict=True):
                if isinstance(op, (ast.Eq, ast.NotEq, ast.Is, ast.IsNot)):
                    hit = hit or _names_a_backend(left) or _names_a_backend(right)
                elif isinstance(op, (ast.In, ast.NotIn)):
                    hit = hit or _holds_a_backend(right)
        elif isinstance(node, ast.MatchValue):
            hit = _names_a_backend(node.value)
        if hit:
            found.append(
                Violation(
                    path,
                    getattr(node, "lineno", 0),
                    scope,
                    f"{scope} compares a string with 'asyncio'/'trio': ask a backend in "
                    f"ivy_async/{BACKENDS} for what differs instead of dispatching on its name",
                )
            )
    return found


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_self(node: ast.AST) -> bool:
    return isinstance(node, ast.Name) and node.id in ("self", "cls")


def _declared(tree: ast.Module) -> set[str]:
    """The attributes the module's classes declare: on ``self``/``cls``, in ``__slots__``, or
    assigned in a class body."""
    names: set[str] = set()
    for node, scope in _scopes(tree):
        if scope == "<module>" or not isinstance(node, ast.Attribute):
            continue
        if isinstance(node.ctx, ast.Store) and _is_self(node.value):
            names.add(node.attr)
    for cls, _ in _scopes(tree):
        if not isinstance(cls, ast.ClassDef):
            continue
        for statement in cls.body:
            value: ast.expr | None
            if isinstance(statement, ast.Assign):
                targets, value = statement.targets, statement.value
            elif isinstance(statement, ast.AnnAssign):
                targets, value = [statement.target], statement.value
            else:
                continue
            named = [t.id for t in targets if isinstance(t, ast.Name)]
            names.update(named)
            if "__slots__" in named and value is not None:
                names.update(
                    e.value
                    for e in ast.walk(value)
                    if isinstance(e, ast.Constant) and isinstance(e.value, str)
                )
    return names


def _private_targets(node: ast.AST) -> Iterator[tuple[ast.AST, str]]:
    """``(object, attribute)`` for each private attribute ``node`` writes."""
    if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
        if _private(node.attr):
            yield node.value, node.attr
    elif isinstance(node, ast.Call) and len(node.args) >= 2:
        func = node.func
        is_setattr = (isinstance(func, ast.Name) and func.id == "setattr") or (
            isinstance(func, ast.Attribute)
            and func.attr == "__setattr__"
            and isinstance(func.value, ast.Name)
            and func.value.id == "object"
        )
        name = node.args[1]
        if (
            is_setattr
            and isinstance(name, ast.Constant)
            and isinstance(name.value, str)
            and _private(name.value)
        ):
            yield node.args[0], name.value


def private_writes(path: str, tree: ast.Module) -> list[Violation]:
    """Writes of ``x._name`` (``x`` not ``self``/``cls``) that no class of the module declares."""
    declared = _declared(tree)
    found = []
    for node, scope in _scopes(tree):
        for owner, attr in _private_targets(node):
            if _is_self(owner) or attr in declared:
                continue
            target = f"{ast.unparse(owner)}.{attr}"
            found.append(
                Violation(
                    path,
                    getattr(node, "lineno", 0),
                    attr,
                    f"{scope} writes {target}, which no class of this module declares: give "
                    "the class that owns it a method (or a documented attribute) that does it",
                )
            )
    return found


Check = Callable[[str, ast.Module], list[Violation]]


@functools.cache
def _package() -> tuple[tuple[str, ast.Module], ...]:
    return tuple(
        (path.relative_to(PACKAGE).as_posix(), ast.parse(path.read_text(encoding="utf-8")))
        for path in sorted(PACKAGE.rglob("*.py"))
    )


def problems(
    check: Check, sources: Iterable[tuple[str, ast.Module]], allowed: frozenset[Key], listed: str
) -> list[str]:
    """What ``check`` finds in ``sources`` that ``allowed`` does not excuse, and the entries of
    ``allowed`` (the list named ``listed``) that excuse nothing any more."""
    violations = sorted(
        (v for path, tree in sources for v in check(path, tree)), key=lambda v: (v.path, v.line)
    )
    found = {v.key for v in violations}
    report = [str(v) for v in violations if v.key not in allowed]
    report += [
        f"ivy_async/{path}: {name!r} no longer breaks this rule: delete the entry "
        f"({path!r}, {name!r}) from {listed} in tests/test_architecture.py"
        for path, name in sorted(allowed - found)
    ]
    return report


CHECKS: Mapping[str, tuple[Check, frozenset[Key]]] = {
    "LONG_DEFINITIONS": (long_definitions, LONG_DEFINITIONS),
    "BACKEND_COMPARISONS": (backend_comparisons, BACKEND_COMPARISONS),
    "PRIVATE_WRITES": (private_writes, PRIVATE_WRITES),
}


@pytest.mark.parametrize("listed", list(CHECKS))
def test_the_package_keeps_its_shape(listed: str) -> None:
    check, allowed = CHECKS[listed]
    found = problems(check, _package(), allowed, listed)
    assert not found, "\n".join(found)


def test_the_checks_are_fast() -> None:
    started = time.process_time()  # this process only: the machine may be busy
    _package.cache_clear()
    _scopes.cache_clear()
    for check, allowed in CHECKS.values():
        problems(check, _package(), allowed, "")
    assert time.process_time() - started < 1.0


# -- each check can fail --------------------------------------------------------------------------


def _source(text: str) -> ast.Module:
    return ast.parse(text)


def _long(kind: str, lines: int) -> str:
    body = "\n".join(f"    x{i} = {i}" for i in range(lines - 1))
    return f"{kind} big{'()' if kind == 'def' else ''}:\n{body}\n"


def test_a_long_function_is_found_and_a_long_class_is_not() -> None:
    tree = _source(_long("def", 81) + _long("class", 900) + _long("def", 80).replace("big", "ok"))
    found = long_definitions("m.py", tree)
    assert [(v.name, v.line) for v in found] == [("big", 1)]
    assert "function big is 81 lines long (at most 80)" in found[0].message
    method = _source(
        "class C:\n" + "\n".join("    " + line for line in _long("def", 90).split("\n"))
    )
    assert [v.name for v in long_definitions("m.py", method)] == ["C.big"]


@pytest.mark.parametrize(
    "code",
    [
        "def f(kind):\n    return kind == 'trio'",
        "def f(kind):\n    return 'asyncio' != kind",
        "def f(kind):\n    return kind in ('asyncio', 'trio')",
        "def f(kind):\n    return kind not in ['trio']",
        "def f(kind):\n    return 0 < kind == 'asyncio'",
        "def f(kind):\n    match kind:\n        case 'trio':\n            pass",
    ],
)
def test_a_backend_comparison_is_found(code: str) -> None:
    (found,) = backend_comparisons("m.py", _source(code))
    assert found.key == ("m.py", "f")
    assert str(found).startswith("ivy_async/m.py:")
    assert backend_comparisons(f"{BACKENDS}m.py", _source(code)) == []


def test_other_strings_and_names_are_not_backend_comparisons() -> None:
    code = "NAMES = ('asyncio', 'trio')\ndef f(kind):\n    return kind == 'x' or kind in NAMES"
    assert backend_comparisons("m.py", _source(code)) == []


@pytest.mark.parametrize(
    "code",
    [
        "def f(run):\n    run._state = 1",
        "def f(run):\n    run._count += 1",
        "def f(run):\n    run._state: int = 1",
        "def f(run):\n    run._state, x = 1, 2",
        "def f(run):\n    setattr(run, '_state', 1)",
        "def f(run):\n    object.__setattr__(run, '_state', 1)",
        "class C:\n    def f(self):\n        self.other._state = 1",
    ],
)
def test_an_undeclared_private_write_is_found(code: str) -> None:
    (found,) = private_writes("m.py", _source(code))
    assert found.name in ("_state", "_count")
    assert "which no class of this module declares" in found.message


@pytest.mark.parametrize(
    "declaration",
    [
        "    def __init__(self):\n        self._state = 0",
        "    __slots__ = ('_state',)",
        "    _state: int = 0",
    ],
)
def test_a_private_write_declared_by_a_class_of_the_module_passes(declaration: str) -> None:
    code = f"class Run:\n{declaration}\n\ndef f(run):\n    run._state = 1\n    run.__doc__ = ''"
    assert private_writes("m.py", _source(code)) == []


def test_an_allow_list_entry_that_no_longer_offends_fails() -> None:
    sources = [("m.py", _source("def f(kind):\n    return kind == 'x'"))]
    allowed = frozenset({("m.py", "f")})
    (message,) = problems(backend_comparisons, sources, allowed, "BACKEND_COMPARISONS")
    assert "delete the entry ('m.py', 'f') from BACKEND_COMPARISONS" in message
    offending = [("m.py", _source("def f(kind):\n    return kind == 'trio'"))]
    assert problems(backend_comparisons, offending, allowed, "BACKEND_COMPARISONS") == []
