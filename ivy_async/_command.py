"""The immutable command description, ``@command``, the Ivy-style builder and the class API.

A [`Command`][ivy_async.Command] describes *what* to do; a [`Run`][ivy_async.Run] is one execution
of it. A command holds no per-run state: each run gets a fresh `Activation` (a fresh coroutine, a
fresh step program, or, for the class API, a shallow copy of the command object), so the same
command can be scheduled, composed twice and run again without one run leaking into another.

A command executes in one of two ways:

- a **body**: ``async def body(ctx)``, driven as a task by `ivy_async._driver`;
- a **step program** ([`StepProgram`][ivy_async.StepProgram]): plain functions called inside the
  tick with no task of their own. Built commands (``start/execute/done``) and the synchronous
  utilities use it; it is the fast path, and it has every guarantee a body has.
"""

from __future__ import annotations

import copy
import functools
import inspect
import linecache
import re
from collections.abc import Awaitable, Callable, Coroutine, Hashable, Iterable
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, overload

from ._current import current_target
from ._enums import BlockedBehavior, ConflictBehavior, EndCondition, InterruptedBehavior
from ._errors import CommandTypeError, IvyTypeError
from ._requirements import Requirements
from ._validate import (
    callable_name,
    check_async_body,
    check_callable,
    check_enum,
    check_optional_hook,
    check_priority,
    check_requirements,
    check_sync_callable,
    user_location,
)

if TYPE_CHECKING:
    from ._context import Context
    from ._run import Run

__all__ = ["Activation", "Body", "Command", "PlainProgram", "Step", "StepProgram", "command"]

Body = Callable[["Context"], Coroutine[Any, Any, None]]
EndHook = Callable[[EndCondition], Awaitable[None] | None]
ResumeHook = Callable[[], Awaitable[None] | None]
C = TypeVar("C", bound="Command")

_NO_REQUIREMENTS = Requirements()

Step = bool | float
"""What a step program says after each step: ``True`` finished, ``False`` step again at the next
tick, a ``float`` step again at the first tick at which the scheduler time reaches that deadline
(so a waiting program costs nothing per tick)."""


class StepProgram(Protocol):
    """A per-run state machine run inside the tick, with no task of its own.

    The scheduler calls `start` in the start segment, then `step` at each tick the
    program asked for, until one of them returns ``True``. The command's own ``on_end`` and
    ``on_resume`` are called by the scheduler; `suspend`, `resume` and `stop`
    are for programs that run children of their own (compositions) and must pass the news on.
    `stop` may return an awaitable (a child's async end hook), which the scheduler awaits
    before the handover, as it does an async ``on_end``.
    """

    def start(self) -> Step: ...

    def step(self) -> Step: ...

    def suspend(self) -> None: ...

    def resume(self) -> None: ...

    def stop(self, condition: EndCondition) -> Awaitable[None] | None: ...


class Activation:
    """What one run of a command executes: a body or a step program, plus its hooks."""

    __slots__ = ("body", "command", "on_end", "on_resume", "parent", "program")

    def __init__(
        self,
        *,
        body: Body | None = None,
        program: StepProgram | None = None,
        on_end: EndHook | None = None,
        on_resume: ResumeHook | None = None,
    ) -> None:
        self.body = body
        self.program = program
        self.on_end = on_end
        self.on_resume = on_resume
        self.command: Command | None = None
        """The command this is an activation of (set by ``_activate``; names frames)."""
        self.parent: Activation | None = None
        """For a frame: the frame it runs inside, or None at the top of its run (snapshots and
        traces nest children by it)."""


class PlainProgram:
    """The part of a step program that has nothing to do when suspended, resumed or stopped."""

    __slots__ = ()

    def suspend(self) -> None:
        pass

    def resume(self) -> None:
        pass

    def stop(self, condition: EndCondition) -> None:
        pass


class _BuiltProgram(PlainProgram):
    """Ivy's lifecycle: ``start()`` first, then ``execute()`` and ``done()`` at each tick."""

    __slots__ = ("_done", "_execute", "_start")

    def __init__(
        self,
        start: Callable[[], object] | None,
        execute: Callable[[], object] | None,
        done: Callable[[], bool] | None,
    ) -> None:
        self._start = start
        self._execute = execute
        self._done = done

    def start(self) -> Step:
        if self._start is not None:
            self._start()
        return False

    def step(self) -> Step:
        if self._execute is not None:
            self._execute()
        return self._done is not None and bool(self._done())


class Command:
    """An immutable description of something the robot does.

    ``body`` is ``async def body(ctx: Context) -> None``; it runs until it returns, awaiting
    ``ctx.tick()``, ``ctx.sleep()`` or ``ctx.wait_until()`` between slices of work:

        async def raise_arm(ctx: Context) -> None:
            arm.power = 1.0
            await ctx.wait_until(lambda: arm.height > 0.8)

        raise_it = Command(raise_arm, requires=(arm,), priority=1,
                           on_end=lambda condition: arm.stop())

    Every ``set_*``/``requiring``/``named`` method returns a **new** command. Subclass it for the
    class API: define ``start/execute/done`` (and optionally ``end(condition)``/``resume()``), or
    ``async def run(self, ctx)``; each run works on its own shallow copy of the object.
    """

    _body: Body | None
    _finally: tuple[tuple[Callable[..., Any], bool], ...]
    _lifecycle: tuple[Any, Any, Any] | None
    _program_factory: Callable[[Run], StepProgram] | None

    def __init__(
        self,
        body: Body | None = None,
        *,
        name: str | None = None,
        requires: Iterable[Hashable] | Hashable = (),
        priority: int = 0,
        interrupted: InterruptedBehavior = InterruptedBehavior.END,
        blocked: BlockedBehavior = BlockedBehavior.CANCEL,
        conflict: ConflictBehavior = ConflictBehavior.OVERRIDE,
        on_end: EndHook | None = None,
        on_resume: ResumeHook | None = None,
    ) -> None:
        # A lambda body names no command: "Command()", not "Command(Command)".
        own = "" if type(self) is Command else type(self).__name__
        where = f"Command({name or callable_name(body, own)})"
        self._lifecycle = None
        self._program_factory = None
        self._body = None
        self._finally = ()
        kind = _class_api_kind(type(self))
        if body is not None:
            if kind is not None:
                raise IvyTypeError(
                    f"{where}: a Command subclass defines its own {kind}; "
                    "do not pass a body as well"
                )
            self._body = check_async_body(body, where)
        elif kind is None:
            raise IvyTypeError(
                f"{where}: a Command needs a body (async def body(ctx)); for the Ivy-style "
                "builder use Command.build(), for the class API subclass Command"
            )
        default_name = type(self).__name__ if kind is not None else callable_name(body, "command")
        self._name = _check_name(name, where) if name is not None else default_name
        self._requires = check_requirements(requires, where)
        self._priority = check_priority(priority, where)
        self._interrupted = check_enum(interrupted, InterruptedBehavior, where, "interrupted")
        self._blocked = check_enum(blocked, BlockedBehavior, where, "blocked")
        self._conflict = check_enum(conflict, ConflictBehavior, where, "conflict")
        self._on_end = check_optional_hook(on_end, where, "on_end")
        self._on_resume = check_optional_hook(on_resume, where, "on_resume")
        self._origin = user_location()

    # -- constructors --------------------------------------------------------------------------

    @classmethod
    def build(cls) -> Command:
        """An empty Ivy-style built command: no requirements, priority 0, never done until set.

        >>> spin = (Command.build().named("spin intake")
        ...         .set_start(lambda: print("intake on"))
        ...         .set_done(lambda: True)
        ...         .requiring("intake"))
        """
        cmd = _new(cls)
        cmd._name = "built"
        cmd._lifecycle = (None, None, None)
        cmd._program_factory = _built_factory(None, None, None)
        return cmd

    @classmethod
    def _from_program(
        cls,
        factory: Callable[[Run], StepProgram],
        *,
        name: str,
        requires: Requirements = _NO_REQUIREMENTS,
        priority: int = 0,
    ) -> Command:
        """Internal constructor for utilities and compositions that run as step programs."""
        return _internal(cls, name, requires, priority, program_factory=factory)

    @classmethod
    def _from_body(
        cls,
        body: Body,
        *,
        name: str,
        requires: Requirements = _NO_REQUIREMENTS,
        priority: int = 0,
    ) -> Command:
        """Internal constructor for compositions that run as a coroutine body."""
        return _internal(cls, name, requires, priority, body=body)

    # -- the description ------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """A readable name for logs and traces (automatic unless set with
        [`named`][ivy_async.Command.named])."""
        return self._name

    @property
    def requires(self) -> frozenset[Hashable]:
        """The requirements (subsystems) this command drives: a frozenset that iterates in the
        order they were declared (duplicates dropped), so that every decision walks them in an
        order that does not change from one process to the next."""
        return self._requires

    @property
    def priority(self) -> int:
        """The arbitration priority; higher wins."""
        return self._priority

    @property
    def interrupted(self) -> InterruptedBehavior:
        """What this command does when a higher-priority command takes its requirements."""
        return self._interrupted

    @property
    def blocked(self) -> BlockedBehavior:
        """What this command does when a higher-priority command holds its requirements."""
        return self._blocked

    @property
    def conflict(self) -> ConflictBehavior:
        """What this command does when an equal-priority command holds its requirements."""
        return self._conflict

    @property
    def on_end(self) -> EndHook | None:
        """The end hook (``set_end``), called with the [`EndCondition`][ivy_async.EndCondition]."""
        return self._on_end

    @property
    def on_resume(self) -> ResumeHook | None:
        """The resume hook (``set_resume``)."""
        return self._on_resume

    @property
    def origin(self) -> str:
        """``file:line`` where this command was created (named in error reports)."""
        return self._origin

    def __repr__(self) -> str:
        return f"<Command {self._name!r} priority={self._priority}>"

    # -- decorators: compositions with this command ---------------------------------------------

    def then(self, *commands: Command) -> Command:
        """``sequential(self, *commands)``: this, then each of ``commands`` in turn."""
        from ._compose import sequential

        return sequential(self, *commands)

    def along_with(self, *commands: Command) -> Command:
        """``parallel(self, *commands)``: this and ``commands`` at once, until all have finished."""
        from ._compose import parallel

        return parallel(self, *commands)

    def race_with(self, *commands: Command) -> Command:
        """``race(self, *commands)``: this and ``commands`` at once, until the first finishes."""
        from ._compose import race

        return race(self, *commands)

    def until(self, pred: Callable[[], object]) -> Command:
        """``race(self, wait_until(pred))``: end this (INTERRUPTED) once ``pred()`` is true."""
        from ._utilities import until

        return until(self, pred)

    def unless(self, pred: Callable[[], object]) -> Command:
        """``conditional(pred, NOOP, self)``: skip this if ``pred()`` is true when it starts."""
        from ._utilities import unless

        return unless(self, pred)

    def with_timeout(self, seconds: float) -> Command:
        """``race(self, wait(seconds))``: end this (INTERRUPTED) after ``seconds``."""
        from ._utilities import with_timeout

        return with_timeout(self, seconds)

    def proxy(self) -> Command:
        """A command with no requirements that schedules this one and waits for it to end."""
        from ._utilities import proxy

        return proxy(self)

    # -- builder: each returns a new command ----------------------------------------------------

    def _derive(self: C, **fields: object) -> C:
        new = copy.copy(self)
        for key, value in fields.items():
            setattr(new, key, value)
        new._origin = user_location()
        return new

    def _built(self, method: str) -> tuple[Any, Any, Any]:
        if self._lifecycle is None:
            raise IvyTypeError(
                f"{method} applies to built commands (Command.build()) only; "
                f"{self._name!r} is not one"
            )
        return self._lifecycle

    def _with_lifecycle(self, start: Any, execute: Any, done: Any) -> Command:
        name = self._name
        if name == "built":
            name = next(
                (callable_name(f, "") for f in (execute, start, done) if callable_name(f, "")),
                "built",
            )
        return self._derive(
            _lifecycle=(start, execute, done),
            _program_factory=_built_factory(start, execute, done),
            _name=name,
        )

    def set_start(self, fn: Callable[[], object]) -> Command:
        """Call ``fn()`` in the start segment (built commands only)."""
        _, execute, done = self._built("set_start")
        return self._with_lifecycle(check_sync_callable(fn, self._name, "start"), execute, done)

    def set_execute(self, fn: Callable[[], object]) -> Command:
        """Call ``fn()`` at every tick after the start (built commands only)."""
        start, _, done = self._built("set_execute")
        return self._with_lifecycle(start, check_sync_callable(fn, self._name, "execute"), done)

    def set_done(self, pred: Callable[[], bool]) -> Command:
        """Finish when ``pred()`` is true, checked after each ``execute`` (built commands only)."""
        start, execute, _ = self._built("set_done")
        return self._with_lifecycle(start, execute, check_sync_callable(pred, self._name, "done"))

    def set_end(self, fn: EndHook) -> Command:
        """Call ``fn(condition)`` whenever the command ends or is suspended.

        This **replaces** the command's own end hook (the one given as ``on_end=``, or set
        before): a command has one. To add clean-up without losing the hook it already has (a
        log line beside the motor stop), use ``finally_do`` or ``handle_interrupt``,
        which stack, and which ``set_end`` leaves in place.
        """
        return self._derive(_on_end=check_optional_hook(fn, self._name, "end"))

    def finally_do(self, fn: Callable[[EndCondition], Awaitable[None] | None]) -> Command:
        """Also call ``fn(condition)`` after the command's own end hook, on every terminal end.

        ``condition`` is NATURALLY, INTERRUPTED or ERROR; a suspension is not an end, so ``fn``
        is not called then. Each call adds a hook (they run in the order added, after the own end
        hook, even if an earlier one raised); ``fn`` may be async. commands2's ``finallyDo``.

        >>> score = (raise_arm.finally_do(lambda condition: arm.stop())
        ...          .finally_do(lambda condition: log.info("arm ended %s", condition.name)))
        """
        check_callable(fn, self._name, "finally_do")
        return self._derive(_finally=(*self._finally, (fn, False)))

    def handle_interrupt(self, fn: Callable[[], Awaitable[None] | None]) -> Command:
        """Also call ``fn()`` after the command's own end hook when a run ends INTERRUPTED.

        Not on a natural end, an error or a suspension. Stacks with other ``handle_interrupt``
        and ``finally_do`` hooks, in the order added; ``fn`` may be async. commands2's
        ``handleInterrupt``.

        >>> intake_until_piece = spin_intake.handle_interrupt(intake.retract)
        """
        check_callable(fn, self._name, "handle_interrupt")
        return self._derive(_finally=(*self._finally, (fn, True)))

    def set_resume(self, fn: ResumeHook) -> Command:
        """Call ``fn()`` when a suspended run resumes, before it continues."""
        return self._derive(_on_resume=check_optional_hook(fn, self._name, "resume"))

    def requiring(self, *requirements: Hashable) -> Command:
        """Add requirements (never removes the ones it already has)."""
        added = check_requirements(requirements, self._name)
        return self._derive(_requires=self._requires | added)

    def set_priority(self, priority: int) -> Command:
        """Set the arbitration priority (higher wins)."""
        return self._derive(_priority=check_priority(priority, self._name))

    def set_interrupted_behavior(self, behavior: InterruptedBehavior) -> Command:
        """END (default) or SUSPEND when a higher-priority command takes over."""
        return self._derive(
            _interrupted=check_enum(behavior, InterruptedBehavior, self._name, "interrupted")
        )

    def set_blocked_behavior(self, behavior: BlockedBehavior) -> Command:
        """CANCEL (default) or QUEUE when blocked by a higher-priority holder."""
        return self._derive(_blocked=check_enum(behavior, BlockedBehavior, self._name, "blocked"))

    def set_conflict_behavior(self, behavior: ConflictBehavior) -> Command:
        """CANCEL, QUEUE or OVERRIDE (default) against an equal-priority holder."""
        return self._derive(
            _conflict=check_enum(behavior, ConflictBehavior, self._name, "conflict")
        )

    def named(self, name: str) -> Command:
        """The same command under another name."""
        return self._derive(_name=_check_name(name, self._name))

    # -- Ivy-style shortcuts on the current scheduler --------------------------------------------

    def schedule(self) -> Run:
        """``sched.schedule(self)`` on the current scheduler (Ivy's ``command.schedule()``).

        The current scheduler is the one whose ``async with`` block (or command body) this code
        runs in, else the open [`ivy_async.sync.SyncScheduler`][ivy_async.sync.SyncScheduler] of
        this thread; without one, [`SchedulerNotRunningError`][ivy_async.SchedulerNotRunningError].
        """
        return current_target("schedule").schedule(self)

    def cancel(self) -> None:
        """``sched.cancel(self)`` on the current scheduler (see
        [`schedule`][ivy_async.Command.schedule])."""
        current_target("cancel").cancel(self)

    def is_scheduled(self) -> bool:
        """``sched.is_scheduled(self)`` on the current scheduler (see
        [`schedule`][ivy_async.Command.schedule])."""
        return current_target("is_scheduled").is_scheduled(self)

    # -- per run ---------------------------------------------------------------------------------

    def _activate(self, run: Run) -> Activation:
        """Fresh per-run state: the only place a run's executable parts are made."""
        activation = _make_activation(self, run)
        activation.command = self
        if self._finally:
            activation.on_end = _then_finally(activation.on_end, self._finally)
        return activation


_DEFAULTS: dict[str, object] = {
    "_body": None,
    "_finally": (),
    "_lifecycle": None,
    "_program_factory": None,
    "_requires": _NO_REQUIREMENTS,
    "_priority": 0,
    "_interrupted": InterruptedBehavior.END,
    "_blocked": BlockedBehavior.CANCEL,
    "_conflict": ConflictBehavior.OVERRIDE,
    "_on_end": None,
    "_on_resume": None,
}


def _then_finally(
    own: EndHook | None, added: tuple[tuple[Callable[..., Any], bool], ...]
) -> EndHook:
    """One end hook: ``own``, then the ``finally_do``/``handle_interrupt`` hooks that apply.

    Every hook runs even if one before it raised (clean-up that stops a motor must not be
    skipped because a log line failed); the first error is raised once they all have. An async
    hook is awaited before the next starts, so the whole stays one hook of the run.
    """

    def on_end(condition: EndCondition) -> Awaitable[None] | None:
        calls: list[Callable[[], object]] = []
        if own is not None:
            calls.append(lambda: own(condition))
        if condition is not EndCondition.SUSPENDED:
            for fn, only_interrupted in added:
                if not only_interrupted:
                    calls.append(functools.partial(fn, condition))
                elif condition is EndCondition.INTERRUPTED:
                    calls.append(fn)
        return _call_in_turn(calls)

    return on_end


def _call_in_turn(
    calls: list[Callable[[], object]], error: BaseException | None = None
) -> Awaitable[None] | None:
    for i, call in enumerate(calls):
        try:
            result = call()
        except Exception as exc:
            error = error or exc
            continue
        if inspect.isawaitable(result):
            return _await_in_turn(result, calls[i + 1 :], error)
    if error is not None:
        raise error
    return None


async def _await_in_turn(
    first: Awaitable[object], rest: list[Callable[[], object]], error: BaseException | None
) -> None:
    try:
        await first
    except Exception as exc:
        error = error or exc
    for call in rest:
        try:
            result = call()
            if inspect.isawaitable(result):
                await result
        except Exception as exc:
            error = error or exc
    if error is not None:
        raise error


def _make_activation(cmd: Command, run: Run) -> Activation:
    """The activation of a run: of its body or program, or of a fresh copy of a class-API
    command (each run gets its own instance)."""
    cls = type(cmd)
    kind = _CLASS_API_CACHE.get(cls, _UNKNOWN)  # (no call per run once the class is known)
    if kind is _UNKNOWN:
        kind = _class_api_kind(cls)
    if kind is None:
        return Activation(
            body=cmd._body,
            program=cmd._program_factory(run) if cmd._program_factory else None,
            on_end=cmd._on_end,
            on_resume=cmd._on_resume,
        )
    instance = copy.copy(cmd)
    on_end = cmd._on_end if cmd._on_end is not None else _method(instance, cls, "end")
    on_resume = cmd._on_resume if cmd._on_resume is not None else _method(instance, cls, "resume")
    if kind == "run":
        return Activation(body=instance.run, on_end=on_end, on_resume=on_resume)  # type: ignore[attr-defined]
    program = _BuiltProgram(
        _method(instance, cls, "start"),
        _method(instance, cls, "execute"),
        _method(instance, cls, "done"),
    )
    return Activation(program=program, on_end=on_end, on_resume=on_resume)


def _internal(
    cls: type[Command],
    name: str,
    requires: Requirements,
    priority: int,
    *,
    body: Body | None = None,
    program_factory: Callable[[Run], StepProgram] | None = None,
) -> Command:
    """A command made by the package itself (a composition or utility), already checked."""
    cmd = _new(cls)
    cmd._name = name
    cmd._body = body
    cmd._program_factory = program_factory
    cmd._requires = requires
    cmd._priority = priority
    return cmd


def _new(cls: type[C]) -> C:
    cmd = object.__new__(cls)
    for key, value in _DEFAULTS.items():
        setattr(cmd, key, value)
    cmd._origin = user_location()
    return cmd


def _check_name(name: object, where: str) -> str:
    if not isinstance(name, str) or not name:
        raise IvyTypeError(f"{where}: name must be a non-empty str, got {name!r}")
    return name


def _built_factory(start: Any, execute: Any, done: Any) -> Callable[[Run], StepProgram]:
    def factory(run: Run) -> StepProgram:
        return _BuiltProgram(start, execute, done)

    return factory


_CLASS_API_CACHE: dict[type, str | None] = {}
_UNKNOWN: Any = object()  # (a class not looked at yet)


def _class_api_kind(cls: type) -> str | None:
    """``"run"``/``"lifecycle"`` for a class-API subclass of Command, else None."""
    try:
        return _CLASS_API_CACHE[cls]
    except KeyError:
        pass
    kind: str | None = None
    if cls is not Command:
        run = getattr(cls, "run", None)
        if run is not None:
            if not inspect.iscoroutinefunction(run):
                raise IvyTypeError(f"{cls.__name__}.run must be `async def run(self, ctx)`")
            kind = "run"
        elif any(callable(getattr(cls, m, None)) for m in ("start", "execute", "done")):
            for m in ("start", "execute", "done"):
                check_sync_callable_attr(cls, m)
            kind = "lifecycle"
    _CLASS_API_CACHE[cls] = kind
    return kind


def check_sync_callable_attr(cls: type, method: str) -> None:
    fn = getattr(cls, method, None)
    if fn is not None:
        check_sync_callable(fn, cls.__name__, method)


def _method(instance: object, cls: type, name: str) -> Any:
    return getattr(instance, name) if getattr(cls, name, None) is not None else None


@overload
def command(fn: Body, /) -> Command: ...


@overload
def command(
    fn: None = None,
    /,
    *,
    name: str | None = None,
    requires: Iterable[Hashable] | Hashable = (),
    priority: int = 0,
    interrupted: InterruptedBehavior = InterruptedBehavior.END,
    blocked: BlockedBehavior = BlockedBehavior.CANCEL,
    conflict: ConflictBehavior = ConflictBehavior.OVERRIDE,
    on_end: EndHook | None = None,
    on_resume: ResumeHook | None = None,
) -> Callable[[Body], Command]: ...


def command(
    fn: Body | None = None,
    /,
    *,
    name: str | None = None,
    requires: Iterable[Hashable] | Hashable = (),
    priority: int = 0,
    interrupted: InterruptedBehavior = InterruptedBehavior.END,
    blocked: BlockedBehavior = BlockedBehavior.CANCEL,
    conflict: ConflictBehavior = ConflictBehavior.OVERRIDE,
    on_end: EndHook | None = None,
    on_resume: ResumeHook | None = None,
) -> Any:
    """Turn ``async def f(ctx)`` into a [`Command`][ivy_async.Command], bare or with options.

    >>> @command(requires=("drivetrain",), priority=-1,
    ...          interrupted=InterruptedBehavior.SUSPEND)
    ... async def drive_with_joysticks(ctx):
    ...     while True:
    ...         await ctx.tick()
    """

    def wrap(body: Body) -> Command:
        return Command(
            body,
            name=name,
            requires=requires,
            priority=priority,
            interrupted=interrupted,
            blocked=blocked,
            conflict=conflict,
            on_end=on_end,
            on_resume=on_resume,
        )

    if fn is None:
        return wrap
    return wrap(fn)


def check_command(value: object, where: str) -> Any:
    """``value`` itself if it is a ``Command``, else a ``CommandTypeError`` naming it."""
    if not isinstance(value, Command):
        raise CommandTypeError(value, where, _call_hint(value))
    return value


def _call_hint(value: object) -> str:
    """``robot.arm_to()`` for ``robot.arm_to``, a plain callable (a factory of commands, or a
    Command subclass) given where its result was meant; "" for anything else.

    The expression is taken from the user's line when it is there (``robot.arm_to``), else from
    the callable's own name.
    """
    if isinstance(value, type):
        if not issubclass(value, Command):
            return ""
    elif not inspect.isroutine(value) or inspect.iscoroutinefunction(value):
        return ""
    name = getattr(value, "__name__", None)
    if not isinstance(name, str) or not name.isidentifier():
        return ""
    filename, _, lineno = user_location().rpartition(":")
    line = linecache.getline(filename, int(lineno)) if lineno.isdigit() else ""
    spelled = re.search(rf"((?:[A-Za-z_]\w*\s*\.\s*)*{re.escape(name)})\b(?!\s*\()", line)
    expression = re.sub(r"\s+", "", spelled.group(1)) if spelled else name
    return f"{expression}()"
