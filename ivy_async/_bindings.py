"""Bindings and default commands: steps 1 and 2 of every tick.

What it is for
--------------
A *binding* turns a condition the robot can read (a button, a sensor threshold, a game state)
into commands: ``sched.bind(gamepad.a).rise(intake)``. A *default command* keeps a subsystem
busy when nothing else wants it: ``sched.set_default(drivetrain, drive_with_sticks)``.

Prior art and the choices made
------------------------------
Ivy (Java) keeps one static list of bindings and polls each one's supplier every loop, firing
actions it stores in hash sets (so two commands on one edge fire in no particular order).
commands2 builds a new event-loop callback per ``onTrue``. Here each scheduler has one
`Wiring` with an ordered list of bindings; every action a binding has is one entry in
one ordered list, so several commands on one edge are scheduled in the order they were bound.

Invariants (true between any two lines of user code)
----------------------------------------------------
- A binding's predicate is called at most once per tick, whoever asks for its value (its own
  poll, or a combination or a debounce built on it): the value is cached per poll round, so a
  combination always sees the same value its parts acted on.
- ``previous`` is the value of the last poll (False before the first), so a predicate already
  true at the first poll is a rising edge.
- A predicate that raises reads as False for that poll; the failure is logged once per streak
  of consecutive failures, and the loop carries on.
- Actions only call ``schedule``/``cancel``, which decide synchronously and never run user
  code: polling cannot recurse into another poll.
- A binding made in a command body (``ctx.bind``) acts only while its run is RUNNING; it is
  dropped at the first poll after the run ended.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Hashable
from typing import TYPE_CHECKING, Literal

from ._command import check_command
from ._enums import Edge, RunState
from ._errors import IvyError, IvyTypeError, IvyValueError, RequirementError
from ._kernel import kernel_of, scheduler_of
from ._protocols import Named
from ._validate import (
    callable_name,
    check_callable,
    check_seconds,
    on_behalf_of,
    user_location,
)

if TYPE_CHECKING:
    from ._command import Command
    from ._run import Run
    from ._scheduler import Scheduler
    from ._subsystem import Subsystem

__all__ = ["Binding", "Wiring", "wiring"]

logger = logging.getLogger("ivy_async")

# Scheduler times are sums of float periods (0.1 + 0.02 + ...); a debounce of 0.1 s must not miss
# the tick at which 0.1 s have passed because the sum came out 1e-17 short.
_TIME_EPSILON = 1e-9


class _Action:
    __slots__ = ("command", "kind", "run")

    def __init__(self, kind: Edge, command: Command) -> None:
        self.kind = kind
        self.command = command
        self.run: Run | None = None  # the run a while-held action started and may cancel


class Binding:
    """A condition polled at the start of every tick, and what to do on its edges.

    Made by [`Scheduler.bind`][ivy_async.Scheduler.bind] (or
    [`Context.bind`][ivy_async.Context.bind] for one that lives as long as a command). Every action
    method returns the binding, so they chain:

        sched.bind(gamepad.a).rise(raise_arm).fall(lower_arm)
        sched.bind(gamepad.right_bumper).rise_to_fall(intake)      # intake while held
        (sched.bind(gamepad.left_bumper) & sched.bind(gamepad.b)).rise(climb)
        sched.bind(lambda: arm.current > 40).debounce(0.25).rise(stop_arm)

    A binding is also a predicate: ``binding()`` is its value at the last poll.
    """

    __slots__ = (
        "_actions",
        "_bound_at",
        "_failing",
        "_name",
        "_owners",
        "_previous",
        "_removed",
        "_round",
        "_value",
        "_wiring",
    )

    def __init__(self, wiring: Wiring, name: str, owners: tuple[Run, ...]) -> None:
        self._wiring = wiring
        self._name = name
        self._owners = owners
        self._actions: list[_Action] = []
        self._previous = False
        self._value = False
        self._round = -1
        self._removed = False
        self._failing = False
        self._bound_at = user_location()

    # -- the condition ---------------------------------------------------------------------------

    def _compute(self) -> bool:  # pragma: no cover - every concrete binding overrides it
        raise NotImplementedError

    def _current(self) -> bool:
        """This round's value, computed at most once per round."""
        wiring = self._wiring
        if self._round != wiring._round:
            self._round = wiring._round
            self._value = self._compute()
        return self._value

    def __call__(self) -> bool:
        """The value at the last poll (False before the first)."""
        return self._value

    @property
    def value(self) -> bool:
        """The value at the last poll (False before the first)."""
        return self._value

    @property
    def name(self) -> str:
        """A readable name: the predicate's, or the combination (``"(a & b)"``)."""
        return self._name

    @property
    def removed(self) -> bool:
        """True once [`remove`][ivy_async.Binding.remove] was called (or its command's run ended,
        for ``ctx.bind``)."""
        return self._removed

    def __repr__(self) -> str:
        actions = ", ".join(f"{a.kind.value}({a.command.name})" for a in self._actions)
        state = " removed" if self._removed else ""
        return f"<Binding {self._name!r}{state} [{actions}]>"

    # -- actions ---------------------------------------------------------------------------------

    def _add(self, kind: Edge, cmd: Command) -> Binding:
        method = kind.value
        check_command(cmd, f"Binding.{method}")
        if self._removed:
            raise IvyError(f"Binding.{method}({cmd.name!r}): binding {self._name!r} was removed")
        self._actions.append(_Action(kind, cmd))
        return self

    def rise(self, cmd: Command) -> Binding:
        """Schedule ``cmd`` when the condition becomes true."""
        return self._add(Edge.RISE, cmd)

    def fall(self, cmd: Command) -> Binding:
        """Schedule ``cmd`` when the condition becomes false."""
        return self._add(Edge.FALL, cmd)

    def rise_to_fall(self, cmd: Command) -> Binding:
        """Run ``cmd`` while the condition is true: schedule on rise, cancel that run on fall."""
        return self._add(Edge.RISE_TO_FALL, cmd)

    def fall_to_rise(self, cmd: Command) -> Binding:
        """Run ``cmd`` while the condition is false: schedule on fall, cancel that run on rise."""
        return self._add(Edge.FALL_TO_RISE, cmd)

    def toggle_rise(self, cmd: Command) -> Binding:
        """On each rise: cancel ``cmd`` if it is scheduled, else schedule it."""
        return self._add(Edge.TOGGLE_RISE, cmd)

    def toggle_fall(self, cmd: Command) -> Binding:
        """On each fall: cancel ``cmd`` if it is scheduled, else schedule it."""
        return self._add(Edge.TOGGLE_FALL, cmd)

    def remove(self) -> None:
        """Stop polling and acting. Idempotent.

        The runs this binding's while-held actions (``rise_to_fall``, ``fall_to_rise``) started
        and that are still live are cancelled: nothing can end them any more. Runs started by
        ``rise``, ``fall`` and the toggles are left alone. A combination or debounce built on
        this binding keeps reading its condition.
        """
        if self._removed:
            return
        self._removed = True
        self._wiring._drop(self)
        actions, self._actions = self._actions, []
        sched = self._wiring._sched
        for action in actions:
            run = action.run
            action.run = None
            if run is not None and run.state.live and sched._open:
                sched.cancel(run)

    # -- combinators -----------------------------------------------------------------------------

    def _operand(self, other: object, op: str) -> Binding:
        if isinstance(other, Binding):
            if other._wiring is not self._wiring:
                raise IvyValueError(
                    f"Binding {op}: {self._name!r} and {other._name!r} belong to different "
                    "schedulers"
                )
            return other
        if callable(other):
            # Read through the combination only: it needs no slot in the poll list.
            return _Source(self._wiring, other, ())
        raise IvyTypeError(
            f"Binding {op}: expected a Binding or a predicate (a function returning bool), "
            f"got {other!r} ({type(other).__name__})"
        )

    def __and__(self, other: Binding | Callable[[], object]) -> Binding:
        """True while both are true."""
        right = self._operand(other, "&")
        return self._wiring._make(_Combined(self._wiring, "&", self, right))

    def __or__(self, other: Binding | Callable[[], object]) -> Binding:
        """True while either is true."""
        right = self._operand(other, "|")
        return self._wiring._make(_Combined(self._wiring, "|", self, right))

    def __xor__(self, other: Binding | Callable[[], object]) -> Binding:
        """True while exactly one is true."""
        right = self._operand(other, "^")
        return self._wiring._make(_Combined(self._wiring, "^", self, right))

    __rand__ = __and__
    __ror__ = __or__
    __rxor__ = __xor__

    def __invert__(self) -> Binding:
        """True while this is false (its first poll while false is a rising edge)."""
        return self._wiring._make(_Not(self._wiring, self))

    def debounce(
        self, seconds: float, *, edge: Literal["both", "rise", "fall"] = "both"
    ) -> Binding:
        """A binding that follows this one once it has held a new value for ``seconds``.

        Scheduler time, polled at ticks: the change is seen at the first tick at which it has
        lasted ``seconds``. ``edge="rise"`` debounces only the change to true (a release is seen
        at once, like WPILib's default); ``edge="fall"`` only the change to false.
        """
        delay = check_seconds(seconds, f"Binding.debounce on {self._name!r}")
        if edge not in ("both", "rise", "fall"):
            raise IvyValueError(
                f"Binding.debounce on {self._name!r}: edge must be 'both', 'rise' or 'fall', "
                f"got {edge!r}"
            )
        return self._wiring._make(_Debounced(self._wiring, self, delay, edge))

    # -- polling ---------------------------------------------------------------------------------

    def _poll(self) -> None:
        for owner in self._owners:
            if owner.state is not RunState.RUNNING:
                if not owner.state.live:
                    self.remove()
                return  # suspended: its command executes nothing, so neither do its bindings
        value = self._current()
        previous = self._previous
        self._previous = value
        if value is previous or not self._actions:
            return
        sched = self._wiring._sched
        # What the actions schedule was scheduled "at" the line that made this binding (when no
        # user code is on the stack, as in a sync bridge's or a robot loop's tick).
        outer = on_behalf_of(self._bound_at)
        try:
            self._act(sched, value)
        finally:
            on_behalf_of(outer)

    def _act(self, sched: Scheduler, value: bool) -> None:
        for action in list(self._actions):
            kind = action.kind
            if value:  # rising edge
                if kind is Edge.RISE:
                    sched.schedule(action.command)
                elif kind is Edge.RISE_TO_FALL:
                    action.run = _live_or_none(sched.schedule(action.command))
                elif kind is Edge.FALL_TO_RISE:
                    _cancel_started(sched, action)
                elif kind is Edge.TOGGLE_RISE:
                    _toggle(sched, action.command)
            elif kind is Edge.FALL:
                sched.schedule(action.command)
            elif kind is Edge.FALL_TO_RISE:
                action.run = _live_or_none(sched.schedule(action.command))
            elif kind is Edge.RISE_TO_FALL:
                _cancel_started(sched, action)
            elif kind is Edge.TOGGLE_FALL:
                _toggle(sched, action.command)
            if self._removed:  # an action's side effect removed us (a hook, a subscriber)
                return


def _live_or_none(run: Run) -> Run | None:
    return run if run.state.live else None


def _cancel_started(sched: Scheduler, action: _Action) -> None:
    run, action.run = action.run, None
    if run is not None and run.state.live:
        sched.cancel(run)


def _toggle(sched: Scheduler, cmd: Command) -> None:
    if sched.is_scheduled(cmd):
        sched.cancel(cmd)
    else:
        sched.schedule(cmd)


class _Source(Binding):
    __slots__ = ("_pred",)

    def __init__(self, wiring: Wiring, pred: Callable[[], object], owners: tuple[Run, ...]) -> None:
        name = (
            callable_name(pred, "") or (pred.name if isinstance(pred, Named) else "") or "predicate"
        )
        super().__init__(wiring, str(name), owners)
        self._pred = pred

    def _compute(self) -> bool:
        try:
            value = bool(self._pred())
        except BaseException as exc:
            if not isinstance(exc, Exception):
                self._wiring._stop(exc)  # Ctrl+C in a predicate stops the program
                return False
            if not self._failing:
                self._failing = True
                self._wiring._report(self._name, self._bound_at, exc)
            return False
        if self._failing:
            self._failing = False
            logger.info("binding %r (bound at %s) reads again", self._name, self._bound_at)
        return value


class _Combined(Binding):
    __slots__ = ("_left", "_op", "_right")

    def __init__(self, wiring: Wiring, op: str, left: Binding, right: Binding) -> None:
        owners = left._owners + tuple(o for o in right._owners if o not in left._owners)
        super().__init__(wiring, f"({left._name} {op} {right._name})", owners)
        self._op = op
        self._left = left
        self._right = right

    def _compute(self) -> bool:
        left = self._left._current()
        right = self._right._current()
        if self._op == "&":
            return left and right
        if self._op == "|":
            return left or right
        return left is not right


class _Not(Binding):
    __slots__ = ("_inner",)

    def __init__(self, wiring: Wiring, inner: Binding) -> None:
        super().__init__(wiring, f"~{inner._name}", inner._owners)
        self._inner = inner

    def _compute(self) -> bool:
        return not self._inner._current()


class _Scoped(Binding):
    """An existing binding's condition, acting for (and as long as) one run."""

    __slots__ = ("_inner",)

    def __init__(self, wiring: Wiring, inner: Binding, owner: Run) -> None:
        super().__init__(wiring, inner._name, (*inner._owners, owner))
        self._inner = inner

    def _compute(self) -> bool:
        return self._inner._current()


class _Debounced(Binding):
    __slots__ = ("_changed_at", "_delay", "_edge", "_inner", "_output")

    def __init__(self, wiring: Wiring, inner: Binding, delay: float, edge: str) -> None:
        super().__init__(wiring, f"{inner._name}.debounce({delay:g})", inner._owners)
        self._inner = inner
        self._delay = delay
        self._edge = edge
        self._output = False
        self._changed_at: float | None = None

    def _compute(self) -> bool:
        raw = self._inner._current()
        if raw is self._output:
            self._changed_at = None
            return raw
        edge = self._edge
        if edge != "both" and (edge == "rise") is not raw:
            self._output = raw  # this direction is not debounced
            self._changed_at = None
            return raw
        now = self._wiring._sched.time
        if self._changed_at is None:
            self._changed_at = now
        if now - self._changed_at + _TIME_EPSILON >= self._delay:
            self._output = raw
            self._changed_at = None
        return self._output


class Wiring:
    """One scheduler's bindings (in registration order) and default commands.

    Its `pre_tick` is the scheduler's steps 1 and 2: poll every binding, then schedule
    the default of every requirement that nobody holds and no waiter wants.
    """

    __slots__ = (
        "_bindings",
        "_default_sites",
        "_defaults",
        "_round",
        "_sched",
        "after_defaults",
        "before_bindings",
        "defaults_paused",
        "subsystems",
    )

    def __init__(self, sched: Scheduler) -> None:
        self._sched = sched
        self._bindings: dict[Binding, None] = {}
        self._defaults: dict[Hashable, Command] = {}
        self._default_sites: dict[Hashable, str] = {}  # where each default was set
        self._round = 0
        # Extension points, in call order: subsystems' periodic() reads sensors before any binding
        # is polled; a disabled robot schedules no defaults (rather than ending one every tick);
        # its mode gate then sees what the bindings just scheduled.
        self.before_bindings: list[Callable[[], None]] = []
        self.defaults_paused: Callable[[], bool] = _never
        self.after_defaults: list[Callable[[], None]] = []
        # The ivy Subsystems registered with this scheduler, in order (None before the first).
        self.subsystems: list[Subsystem] | None = None

    # -- registration ----------------------------------------------------------------------------

    def _check_usable(self, what: str) -> None:
        sched = self._sched
        if sched._used and not sched._open:
            raise IvyError(f"Scheduler.{what}: the scheduler has stopped")

    def bind(self, pred: Callable[[], object], owner: Run | None = None) -> Binding:
        self._check_usable("bind")
        if isinstance(pred, Binding):
            if pred._wiring is not self:
                raise IvyValueError(
                    f"Scheduler.bind: binding {pred._name!r} belongs to another scheduler"
                )
            if owner is None:
                return pred
            return self._make(_Scoped(self, pred, owner))
        check_callable(pred, "Scheduler.bind", "pred")
        return self._make(_Source(self, pred, (owner,) if owner is not None else ()))

    def __len__(self) -> int:
        """The live bindings (``statistics().bindings``)."""
        return len(self._bindings)

    def _make(self, binding: Binding) -> Binding:
        self._bindings[binding] = None
        return binding

    def _drop(self, binding: Binding) -> None:
        self._bindings.pop(binding, None)

    @property
    def bindings(self) -> list[Binding]:
        """The bindings polled each tick, in registration order."""
        return list(self._bindings)

    def set_default(self, requirement: Hashable, cmd: Command | None) -> None:
        self._check_usable("set_default")
        try:
            hash(requirement)
        except TypeError:
            raise RequirementError(
                f"Scheduler.set_default: requirement {requirement!r} "
                f"({type(requirement).__name__}) is not hashable"
            ) from None
        if cmd is None:
            self._defaults.pop(requirement, None)
            self._default_sites.pop(requirement, None)
            return
        check_command(cmd, "Scheduler.set_default")
        if requirement not in cmd.requires:
            held = ", ".join(sorted(repr(r) for r in cmd.requires)) or "nothing"
            raise RequirementError(
                f"Scheduler.set_default({requirement!r}, {cmd.name!r}): {cmd.name!r} does not "
                f"require {requirement!r} (it requires {held}); add it with "
                f".requiring({requirement!r})"
            )
        self._defaults[requirement] = cmd
        self._default_sites[requirement] = user_location()

    # -- the tick, steps 1 and 2 -------------------------------------------------------------------

    def pre_tick(self) -> None:
        for hook in self.before_bindings:
            hook()
        if self._bindings:
            self._round += 1
            for binding in list(self._bindings):
                if not binding._removed:
                    binding._poll()
        if self._defaults and not self.defaults_paused():
            sched = self._sched
            arbiter = kernel_of(sched).arbiter
            owner = arbiter.owner
            for requirement, cmd in list(self._defaults.items()):
                if requirement not in owner and not arbiter.is_wanted(requirement):
                    outer = on_behalf_of(self._default_sites.get(requirement))
                    try:
                        sched.schedule(cmd)
                    finally:
                        on_behalf_of(outer)
        for hook in self.after_defaults:
            hook()

    def _stop(self, exc: BaseException) -> None:
        """A predicate raised ``exc`` (Ctrl+C, say): the scheduler stops the program."""
        kernel_of(self._sched).abort(exc)

    def _report(self, name: str, where: str, exc: BaseException) -> None:
        """The predicate of binding ``name`` (bound at ``where``) raised ``exc``: log it once."""
        logger.error(
            "binding %r (bound at %s) raised %s: %s; it reads as False until it stops raising",
            name,
            where,
            type(exc).__name__,
            exc,
            exc_info=exc,
        )
        kernel_of(self._sched).keep_failure(exc)


def _never() -> bool:
    return False


def wiring(sched: Scheduler) -> Wiring:
    """The scheduler's wiring, made (and plugged into its tick) on first use.

    It lives on the scheduler itself: a table keyed by the scheduler would be kept alive by its
    values (each wiring holds its scheduler), and with it every scheduler that ever had a binding.
    """
    found = sched._wiring
    if found is None:
        found = sched._wiring = Wiring(sched)
        kernel_of(sched).add_pre_tick(found.pre_tick)
    return found


def scoped_bind(run: Run, pred: Callable[[], object]) -> Binding:
    """A binding that lives as long as ``run`` (what ``ctx.bind`` makes)."""
    return wiring(scheduler_of(run)).bind(pred, owner=run)
