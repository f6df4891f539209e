"""The package's shape, checked on its source with ``ast``.

- Short functions: none longer than `MAX_FUNCTION_LINES` lines (from the ``def`` line to the
  last line, docstring included). Classes and modules may be long when they read top to bottom
  in sections: what is checked is who owns the state, not how big a room is.
- Backend dispatch lives in ``ivy_async/_kernel/_backends/``: nowhere else compares a string
  with ``"asyncio"`` or ``"trio"`` (``==``, ``!=``, ``is``, ``in`` a literal tuple, list or set
  that holds one, or a ``case "trio":``).
- Ownership. Each piece of state has one owner: a module, or a subpackage (every module under
  ``ivy_async/_kernel/`` is one owner, as trio's ``_core`` is, and so is ``replay/``). Two
  checks:

  - *Private hops*: a module reads or writes ``x._name`` (at any depth of an attribute chain:
    ``run._rec.paused = True``, ``sched._core.f.append(...)``, ``rec = run._rec``; or through
    ``getattr``/``setattr`` with a literal name), with ``x`` not ``self``/``cls``, only when a
    class of its owner declares ``_name`` (assigns it on ``self`` or ``cls``, lists it in
    ``__slots__``, assigns it in its body, or defines it as a method). A standard module's
    privates (``sys._getframe``) are not hops.
  - *Foreign writes*: outside the kernel, nothing changes a field the kernel's classes declare
    (the run record's, a strand's, the kernel's own: ``closing``, ``step_active``...), by
    assignment, augmented assignment, ``del``, an item's assignment or a mutating call
    (``append``, ``clear``...), on the field or on a local alias of it (``live = kernel.live;
    live.clear()``), unless the module's own classes declare that name or the object is held
    privately by ``self`` (``self._log.events``). Reads go through the kernel's door freely.

Each check has an allow-list of the offenders known today (file and name), to be shrunk as
the code is mended, never grown (`AT_MOST` caps each). An entry that no longer offends fails
the check too, with a message saying to delete it, so the list cannot keep a stale excuse.
Each check also proves it can fail: the self-tests at the end feed it the offending code.
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

import ivy_async

PACKAGE = Path(ivy_async.__file__).parent
MAX_FUNCTION_LINES = 80
KERNEL = "_kernel/"
BACKENDS = "_kernel/_backends/"
BACKEND_NAMES = frozenset({"asyncio", "trio"})

Key = tuple[str, str]
"""An allow-list entry: a file relative to ``ivy_async/`` and a name (see each check)."""


# -- the allow-lists: today's known offenders, each a current violation ---------------------------

# (file, qualified name of the function).
LONG_DEFINITIONS: frozenset[Key] = frozenset()  # every function is within bounds

# (file, qualified name of the function or class holding the comparison, or "<module>").
BACKEND_COMPARISONS: frozenset[Key] = frozenset()  # every backend test is in _backends/

# (file, private attribute reached from outside its owner). Each is a private hop that remains,
# named in docs/design.md (none is a run record's, ``_rec``: those go through the kernel's door).
PRIVATE_HOPS: frozenset[Key] = frozenset(
    {
        # the run handle's fields, read by the arbiter (its decision table) and the snapshot
        ("_arbiter.py", "_priority"),
        ("_arbiter.py", "_requires"),
        ("_snapshot.py", "_priority"),
        ("_snapshot.py", "_requires"),
        ("_snapshot.py", "_scheduled_at"),
        # the facade's own state, read by what plugs into it
        ("_bindings.py", "_open"),
        ("_bindings.py", "_used"),
        ("_mirror.py", "_accepting"),
        ("_mirror.py", "_run"),
        ("_mirror.py", "_used"),
        ("_subsystem.py", "_check_usable"),
        ("sync.py", "_abort"),
        # the command's protocol with what runs and composes it
        ("_compose.py", "_from_body"),
        ("_compose.py", "_from_program"),
        ("_concurrent.py", "_activate"),
        ("_context.py", "_activate"),
        ("_kernel/_lifecycle.py", "_activate"),
        ("_steps.py", "_activate"),
        ("_steps.py", "_body"),
        ("_steps.py", "_finally"),
        ("_steps.py", "_program_factory"),
        ("_utilities.py", "_from_body"),
        ("_utilities.py", "_from_program"),
    }
)

# (file, private attribute of another library's object: asyncio's, commands2's). Not a question
# of who owns ivy_async's state, but each is a bet on that library's internals across its
# releases, so each is listed here (and in docs/design.md) with its reason and fallback.
FOREIGN_PRIVATES: frozenset[Key] = frozenset(
    {
        # asyncio's own future protocol: how a plain future tells a task that it waits on it
        ("_kernel/_backends/asyncio.py", "_asyncio_future_blocking"),
        # the sync bridge turns its loop until the call is done (no extra stop turn per call);
        # where these are missing it falls back to run_until_complete
        ("sync.py", "_asyncgen_finalizer_hook"),
        ("sync.py", "_asyncgen_firstiter_hook"),
        ("sync.py", "_ready"),
        ("sync.py", "_run_once"),
        ("sync.py", "_set_running_loop"),
        # commands2's registered subsystems, for the claims shared with IvyRobot's scheduler;
        # without it the claims fall back to the subsystems its commands require
        ("robotpy.py", "_subsystems"),
        # WPILib's IterativeRobotBase: a replayed IvyRobot runs the robot's loop function itself,
        # as fast as the log allows (AdvantageKit's LoggedRobot does the same in Java)
        ("replay/_robot.py", "_loopFunc"),
        ("replay/_robot.py", "_simulationInit"),
    }
)

# (file, kernel field changed from outside the kernel).
FOREIGN_WRITES: frozenset[Key] = frozenset()  # none: the kernel's fields are the kernel's

# The allow-lists only shrink: an entry that no longer offends fails its check, and these are
# the most each may hold (lower them as entries go; never raise them).
AT_MOST = {"PRIVATE_HOPS": 23, "FOREIGN_PRIVATES": 9, "FOREIGN_WRITES": 0}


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


SUBPACKAGES = (KERNEL, "replay/")
"""Subpackages whose modules are one owner (the kernel, replay): inside one, private access is
its own business, as in trio's ``_core``."""


def _unit(path: str) -> str:
    """The owner a module belongs to: a subpackage's modules are one owner (`SUBPACKAGES`),
    every other module its own."""
    return next((package for package in SUBPACKAGES if path.startswith(package)), path)


def _members(tree: ast.Module) -> set[str]:
    """What the module's classes declare (`_declared`) and the methods they define."""
    names = _declared(tree)
    for cls, _ in _scopes(tree):
        if isinstance(cls, ast.ClassDef):
            names.update(
                f.name for f in cls.body if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
            )
    return names


@dataclass(frozen=True)
class Owners:
    """Who declares what: each owner's names (`_unit`), and the kernel's public fields (the
    state only the kernel may change)."""

    declared: Mapping[str, frozenset[str]]
    kernel_fields: frozenset[str]

    @classmethod
    def of(cls, sources: Iterable[tuple[str, ast.Module]]) -> Owners:
        declared: dict[str, set[str]] = {}
        fields: set[str] = set()
        for path, tree in sources:
            declared.setdefault(_unit(path), set()).update(_members(tree))
            if path.startswith(KERNEL):
                fields.update(name for name in _declared(tree) if not _private(name))
        return cls({k: frozenset(v) for k, v in declared.items()}, frozenset(fields))


def _private_hops(node: ast.AST) -> Iterator[tuple[ast.AST, str]]:
    """``(object, attribute)`` for each private attribute ``node`` reads or writes: ``x._a``
    anywhere in a chain, ``getattr``/``setattr``/``object.__setattr__`` with a literal name."""
    if isinstance(node, ast.Attribute):
        if _private(node.attr):
            yield node.value, node.attr
    elif isinstance(node, ast.Call) and len(node.args) >= 2:
        func = node.func
        by_name = isinstance(func, ast.Name) and func.id in ("setattr", "getattr", "delattr")
        is_setattr = by_name or (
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


def _modules(tree: ast.Module) -> set[str]:
    """Names the module binds to imported modules (``import sys``): their privates are the
    standard library's business (``sys._getframe``)."""
    return {
        (alias.asname or alias.name).split(".")[0]
        for node in tree.body
        if isinstance(node, ast.Import)
        for alias in node.names
    }


def private_hops(path: str, tree: ast.Module, owners: Owners | None = None) -> list[Violation]:
    """Reads and writes of ``x._name`` (``x`` not ``self``/``cls``, at any depth of a chain)
    that no class of the module's owner declares. The kernel's modules are one owner: inside
    ``_kernel/``, what any of them declares is the kernel's own."""
    owners = owners or _owners()
    declared = owners.declared.get(_unit(path), frozenset())
    modules = _modules(tree)
    found = []
    for node, scope in _scopes(tree):
        for owner, attr in _private_hops(node):
            if _is_self(owner) or attr in declared:
                continue
            if isinstance(owner, ast.Name) and owner.id in modules:
                continue
            target = f"{ast.unparse(owner)}.{attr}"
            found.append(
                Violation(
                    path,
                    getattr(node, "lineno", 0),
                    attr,
                    f"{scope} reaches {target}, which its owner keeps private: ask the owner's "
                    "door (for the kernel, ivy_async._kernel) instead",
                )
            )
    return found


MUTATORS = frozenset(
    {"append", "extend", "insert", "remove", "pop", "clear", "update", "add", "discard"}
    | {"setdefault", "popitem", "sort", "reverse", "appendleft", "popleft", "extendleft"}
)
"""Methods that change the container they are called on."""


def _field(node: ast.AST, fields: frozenset[str], mine: frozenset[str]) -> str | None:
    """The kernel field ``node`` is (``x.f``), if it is one: not the module's own (``self.f``,
    ``self._own.f``, or a name its classes declare)."""
    if not (isinstance(node, ast.Attribute) and node.attr in fields and node.attr not in mine):
        return None
    owner = node.value
    if _is_self(owner):
        return None
    if isinstance(owner, ast.Attribute) and _is_self(owner.value) and _private(owner.attr):
        return None  # held privately by this very object: the module's own business
    return node.attr


def _changed(node: ast.AST) -> Iterator[tuple[ast.AST, str]]:
    """``(container or attribute, how)`` for what ``node`` changes: an assignment's targets
    (and their subscripts), ``del``, and a mutating method's object."""
    targets: list[ast.expr] = []
    if isinstance(node, ast.Assign):
        targets = list(node.targets)
    elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
        targets = [node.target]
    elif isinstance(node, ast.Delete):
        targets = list(node.targets)
    elif (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr in MUTATORS
    ):
        yield node.func.value, f"calls {node.func.attr}() on"
    for target in targets:
        for part in ast.walk(target):
            if isinstance(part, (ast.Attribute, ast.Name)) and isinstance(
                part.ctx, (ast.Store, ast.Del)
            ):
                yield part, "writes"
            elif isinstance(part, ast.Subscript):
                yield part.value, "writes an item of"


def foreign_writes(path: str, tree: ast.Module, owners: Owners | None = None) -> list[Violation]:
    """Outside the kernel: changes to the kernel's fields (assignment, augmented assignment,
    ``del``, an item's assignment, a mutating call), directly or through a local alias
    (``live = kernel.live; live.clear()``). Only the kernel's methods change its state."""
    if path.startswith(KERNEL):
        return []
    owners = owners or _owners()
    fields = owners.kernel_fields
    mine = owners.declared.get(_unit(path), frozenset())
    found = []
    for func, scope in [(tree, "<module>"), *_functions(tree)]:
        aliases: dict[str, str] = {}
        for node in _own_nodes(func):
            if isinstance(node, ast.Assign) and len(node.targets) == 1:
                (target,) = node.targets
                name = _field(node.value, fields, mine)
                if isinstance(target, ast.Name) and name is not None:
                    aliases[target.id] = name
            for changed, how in _changed(node):
                name = _field(changed, fields, mine)
                if name is None and isinstance(changed, ast.Name) and how != "writes":
                    name = aliases.get(changed.id)
                if name is None:
                    continue
                found.append(
                    Violation(
                        path,
                        getattr(node, "lineno", 0),
                        name,
                        f"{scope} {how} {ast.unparse(changed)}, the kernel's {name!r}: only the "
                        "kernel's methods change its state (add one to its door)",
                    )
                )
    return found


def _functions(tree: ast.Module) -> list[tuple[ast.AST, str]]:
    return [
        (node, scope)
        for node, scope in _scopes(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
    ]


def _own_nodes(scope: ast.AST) -> Iterator[ast.AST]:
    """The nodes of a function (or module) body, not those of the functions inside it, in the
    order of the source (an alias is bound before it is used)."""
    found: list[ast.AST] = []
    stack = list(ast.iter_child_nodes(scope))
    while stack:
        node = stack.pop()
        found.append(node)
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            stack.extend(ast.iter_child_nodes(node))
    found.sort(key=lambda n: (getattr(n, "lineno", 0), getattr(n, "col_offset", 0)))
    yield from found


Check = Callable[[str, ast.Module], list[Violation]]


@functools.cache
def _package() -> tuple[tuple[str, ast.Module], ...]:
    return tuple(
        (path.relative_to(PACKAGE).as_posix(), ast.parse(path.read_text(encoding="utf-8")))
        for path in sorted(PACKAGE.rglob("*.py"))
    )


@functools.cache
def _owners() -> Owners:
    return Owners.of(_package())


def own_private_hops(path: str, tree: ast.Module) -> list[Violation]:
    """The private hops into ivy_async's own state (another library's are `foreign_privates`)."""
    return [v for v in private_hops(path, tree) if v.key not in FOREIGN_PRIVATES]


def foreign_privates(path: str, tree: ast.Module) -> list[Violation]:
    """The listed reaches into another library's privates that the code still makes (a new one
    is a private hop until it is listed, with its reason, in FOREIGN_PRIVATES)."""
    return [v for v in private_hops(path, tree) if v.key in FOREIGN_PRIVATES]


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
    "PRIVATE_HOPS": (own_private_hops, PRIVATE_HOPS),
    "FOREIGN_PRIVATES": (foreign_privates, FOREIGN_PRIVATES),
    "FOREIGN_WRITES": (foreign_writes, FOREIGN_WRITES),
}


@pytest.mark.parametrize("listed", list(CHECKS))
def test_the_package_keeps_its_shape(listed: str) -> None:
    check, allowed = CHECKS[listed]
    found = problems(check, _package(), allowed, listed)
    assert not found, "\n".join(found)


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


def _hops(code: str, path: str = "m.py", *others: tuple[str, str]) -> list[Violation]:
    sources = [(path, _source(code)), *((p, _source(c)) for p, c in others)]
    return private_hops(path, sources[0][1], Owners.of(sources))


# What the kernel's own modules declare, for the self-tests of the ownership checks.
_KERNEL_SOURCE = (
    "_kernel/_core.py",
    "class Kernel:\n    __slots__ = ('closing', 'step_active', 'live', 'ledger')\n"
    "class RunRecord:\n    paused: bool = False\n    epoch: int = 0\n"
    "class Run:\n    __slots__ = ('_rec', '_kernel', 'state')\n"
    "class Lifecycle:\n    def __init__(self):\n        self._failures = []\n"
    "class Ticker:\n    def __init__(self):\n        self._pre_tick = []\n"
    "class Ledger:\n    def __init__(self):\n        self.owed = 0\n",
)


# The foreign writes that passed the old check (it read the last attribute's name only), as
# they were found in the bindings, and their present-day spellings.
ISSUE_WRITES = [
    "def f(run):\n    run._rec.paused = True",
    "def f(sched):\n    sched._core.closing = True",
    "def f(sched, exc):\n    sched._failures.append(exc)",
    "def f(run):\n    run._rec.strands.clear()",
    "def f(sched, found):\n    sched._pre_tick.append(found.pre_tick)",
]


@pytest.mark.parametrize("code", ISSUE_WRITES)
def test_the_foreign_writes_that_passed_the_old_guard_fail_it_now(code: str) -> None:
    found = _hops(code, "_bindings.py", _KERNEL_SOURCE)
    assert found, code
    assert all("which its owner keeps private" in v.message for v in found)
    assert {v.name for v in found} <= {"_rec", "_core", "_failures", "_pre_tick"}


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
        "def f(run):\n    return run._state",  # a read
        "def f(run):\n    return getattr(run, '_state')",
        "def f(run):\n    rec = run._state\n    rec.paused = True",  # a local alias
        "def f(run):\n    return run.a._state.b",  # deep in a chain
        "def f(run):\n    run._state.items.append(1)",  # a mutating call through it
    ],
)
def test_a_private_hop_outside_its_owner_is_found(code: str) -> None:
    (found,) = _hops(code)
    assert found.name in ("_state", "_count")
    assert "which its owner keeps private" in found.message
    assert found.key == ("m.py", found.name)


@pytest.mark.parametrize(
    "declaration",
    [
        "    def __init__(self):\n        self._state = 0",
        "    __slots__ = ('_state',)",
        "    _state: int = 0",
        "    def _state(self):\n        pass",
    ],
)
def test_a_private_hop_declared_by_a_class_of_the_module_passes(declaration: str) -> None:
    code = f"class Run:\n{declaration}\n\ndef f(run):\n    run._state = 1\n    run.__doc__ = ''"
    assert _hops(code) == []


def test_inside_the_kernel_what_any_of_its_modules_declares_is_its_own() -> None:
    code = "def f(run):\n    run._rec.paused = True\n    return run._kernel"
    assert _hops(code, "_kernel/_lifecycle.py", _KERNEL_SOURCE) == []
    assert {v.name for v in _hops(code, "_context.py", _KERNEL_SOURCE)} == {"_rec", "_kernel"}


def test_a_standard_module_s_privates_are_not_hops() -> None:
    assert _hops("import sys\ndef f():\n    return sys._getframe(1)") == []


def _writes(code: str, path: str = "_bindings.py") -> list[Violation]:
    sources = [(path, _source(code)), (_KERNEL_SOURCE[0], _source(_KERNEL_SOURCE[1]))]
    return foreign_writes(path, sources[0][1], Owners.of(sources))


@pytest.mark.parametrize(
    ("code", "name"),
    [
        ("def f(kernel):\n    kernel.closing = True", "closing"),
        ("def f(kernel):\n    kernel.ledger.owed += 1", "owed"),
        ("def f(kernel, run):\n    kernel.step_active[run] = None", "step_active"),
        ("def f(kernel, run):\n    del kernel.step_active[run]", "step_active"),
        ("def f(kernel):\n    kernel.live.clear()", "live"),
        ("def f(kernel):\n    live = kernel.live\n    live.clear()", "live"),
        ("def f(kernel, run):\n    steps = kernel.step_active\n    steps[run] = 1", "step_active"),
        ("def f(x):\n    x.record.epoch += 1", "epoch"),
    ],
)
def test_a_change_to_the_kernel_s_state_from_outside_is_found(code: str, name: str) -> None:
    (found,) = _writes(code)
    assert found.name == name
    assert "only the kernel's methods change its state" in found.message


@pytest.mark.parametrize(
    "code",
    [
        "def f(kernel):\n    return kernel.live.get(1)",  # a read
        "def f(kernel):\n    live = kernel.live\n    return len(live)",
        "class C:\n    def __init__(self):\n        self.closing = False",  # its own field
        "class C:\n    def f(self):\n        self._log.live.append(1)",  # its own object's
    ],
)
def test_reads_and_a_module_s_own_fields_are_not_foreign_writes(code: str) -> None:
    assert _writes(code) == []
    assert _writes("def f(kernel):\n    kernel.closing = True", "_kernel/_fatal.py") == []


def test_the_allow_lists_only_shrink() -> None:
    for listed, ceiling in AT_MOST.items():
        assert len(CHECKS[listed][1]) <= ceiling, f"{listed} grew past {ceiling}: mend the code"


def test_an_allow_list_entry_that_no_longer_offends_fails() -> None:
    sources = [("m.py", _source("def f(kind):\n    return kind == 'x'"))]
    allowed = frozenset({("m.py", "f")})
    (message,) = problems(backend_comparisons, sources, allowed, "BACKEND_COMPARISONS")
    assert "delete the entry ('m.py', 'f') from BACKEND_COMPARISONS" in message
    offending = [("m.py", _source("def f(kind):\n    return kind == 'trio'"))]
    assert problems(backend_comparisons, offending, allowed, "BACKEND_COMPARISONS") == []
