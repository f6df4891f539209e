"""A gamepad's state as predicates for bindings: ``sched.bind(gamepad.a).rise(intake)``.

>>> from ivy_async.gamepad import Gamepad
>>> pad = Gamepad()
>>> pad.update(a=True, left_y=-0.8)        # your own read, once per loop, before the tick
>>> pad.a(), (pad.axis("left_y") < -0.5)()
(True, True)

A [`Gamepad`][ivy_async.gamepad.Gamepad] holds the last values the team fed it; it reads no hardware
itself. Its buttons (``pad.a``, ``pad.button("a")``) and axis comparisons
(``pad.axis("left_y") > 0.5``) are [`Predicate`][ivy_async.gamepad.Predicate] objects: plain
zero-argument callables that read the *current* state when called, so they can be handed to
``sched.bind`` once at start-up, combined with ``&``, ``|``, ``^`` and ``~``, and used in
``ctx.wait_until``.

Feeding it: call [`Gamepad.update`][ivy_async.gamepad.Gamepad.update] with the values you read, or
give it a *source* (a function that fills it in) and call
[`Gamepad.poll`][ivy_async.gamepad.Gamepad.poll] once per loop. Under
[`IvyRobot`][ivy_async.robotpy.IvyRobot], a gamepad with a source that is made while the robot is
being built or run (in ``__init__`` or ``robotInit``) is polled for you at the start of every
loop. A gamepad that is read again and again but never fed (no ``poll()``, no ``update()``) logs
one warning: its buttons would never be pressed. Two adapters are included, neither
of which imports anything:
[`Gamepad.from_xbox_controller`][ivy_async.gamepad.Gamepad.from_xbox_controller] for RobotPy's
``wpilib.XboxController`` and
[`Gamepad.from_pygame_joystick`][ivy_async.gamepad.Gamepad.from_pygame_joystick] for a ``pygame``
joystick.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ._errors import IvyTypeError, IvyValueError

__all__ = ("AXES", "BUTTONS", "Axis", "Gamepad", "Predicate", "PygameLayout")

logger = logging.getLogger("ivy_async")

# Reads of a gamepad never fed before it warns: two seconds of one binding at 50 Hz.
_UNFED_READS = 100

# Who polls a gamepad with a source made now: the robot being built or run (set by
# ivy_async.robotpy.IvyRobot, holding the robot weakly); None elsewhere.
_poller: Callable[[Gamepad], None] | None = None

BUTTONS: tuple[str, ...] = (
    "a",
    "b",
    "x",
    "y",
    "left_bumper",
    "right_bumper",
    "back",
    "start",
    "guide",
    "left_stick",
    "right_stick",
    "dpad_up",
    "dpad_down",
    "dpad_left",
    "dpad_right",
)
"""The button names of an Xbox-style gamepad (the default layout)."""

AXES: tuple[str, ...] = (
    "left_x",
    "left_y",
    "right_x",
    "right_y",
    "left_trigger",
    "right_trigger",
)
"""The axis names of an Xbox-style gamepad: sticks in -1..1, triggers in 0..1."""


class Predicate:
    """A named zero-argument function returning bool, combinable with ``& | ^ ~``."""

    __slots__ = ("_fn", "name")

    def __init__(self, fn: Callable[[], bool], name: str) -> None:
        self._fn = fn
        self.name = name

    def __call__(self) -> bool:
        return self._fn()

    def __and__(self, other: Callable[[], object]) -> Predicate:
        first, second = self._fn, _predicate(other, "&")
        return Predicate(lambda: first() and bool(second()), f"({self.name} & {_name(other)})")

    def __or__(self, other: Callable[[], object]) -> Predicate:
        first, second = self._fn, _predicate(other, "|")
        return Predicate(lambda: first() or bool(second()), f"({self.name} | {_name(other)})")

    def __xor__(self, other: Callable[[], object]) -> Predicate:
        first, second = self._fn, _predicate(other, "^")
        return Predicate(lambda: first() is not bool(second()), f"({self.name} ^ {_name(other)})")

    def __invert__(self) -> Predicate:
        fn = self._fn
        return Predicate(lambda: not fn(), f"~{self.name}")

    def __repr__(self) -> str:
        return f"<Predicate {self.name}>"


def _predicate(other: object, op: str) -> Callable[[], object]:
    if not callable(other):
        raise IvyTypeError(f"Predicate {op}: expected a predicate, got {other!r}")
    return other


def _name(fn: object) -> str:
    return str(getattr(fn, "name", None) or getattr(fn, "__name__", None) or fn)


class Axis:
    """One axis: call it for its value; compare it to get a
    [`Predicate`][ivy_async.gamepad.Predicate].

    >>> pad = Gamepad()
    >>> raised = pad.axis("right_trigger") > 0.5
    >>> pad.update(right_trigger=0.7); raised()
    True
    """

    __slots__ = ("_read", "name")

    def __init__(self, read: Callable[[], float], name: str) -> None:
        self._read = read
        self.name = name

    def __call__(self) -> float:
        return self._read()

    def _compare(self, op: str, threshold: float) -> Predicate:
        if isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
            raise IvyTypeError(f"axis {self.name!r} {op} {threshold!r}: expected a number")
        read, t = self._read, float(threshold)
        tests: dict[str, Callable[[], bool]] = {
            ">": lambda: read() > t,
            ">=": lambda: read() >= t,
            "<": lambda: read() < t,
            "<=": lambda: read() <= t,
        }
        return Predicate(tests[op], f"{self.name} {op} {t:g}")

    def __gt__(self, threshold: float) -> Predicate:
        return self._compare(">", threshold)

    def __ge__(self, threshold: float) -> Predicate:
        return self._compare(">=", threshold)

    def __lt__(self, threshold: float) -> Predicate:
        return self._compare("<", threshold)

    def __le__(self, threshold: float) -> Predicate:
        return self._compare("<=", threshold)

    def __abs__(self) -> Axis:
        read = self._read
        return Axis(lambda: abs(read()), f"|{self.name}|")

    def __neg__(self) -> Axis:
        read = self._read
        return Axis(lambda: -read(), f"-{self.name}")

    def __repr__(self) -> str:
        return f"<Axis {self.name}={self._read():g}>"


def poll_new_gamepads_with(poller: Callable[[Gamepad], None] | None) -> None:
    """Hand every gamepad with a source made from now on to ``poller`` (None: to nobody), which
    polls it once per loop. ``IvyRobot`` sets it while it is built and runs."""
    global _poller
    _poller = poller


class Gamepad:
    """The last state the team fed in: buttons (bool) and axes (float).

    ``deadband``: axis values with a magnitude at or below it read as 0.0 (sticks rarely rest
    at exactly zero). ``source``: a function ``source(gamepad)`` that reads the hardware and
    calls [`update`][ivy_async.gamepad.Gamepad.update]; [`poll`][ivy_async.gamepad.Gamepad.poll]
    calls it. Other button and axis names can be given.
    """

    def __init__(
        self,
        *,
        source: Callable[[Gamepad], None] | None = None,
        deadband: float = 0.0,
        buttons: Iterable[str] = BUTTONS,
        axes: Iterable[str] = AXES,
    ) -> None:
        if isinstance(deadband, bool) or not isinstance(deadband, (int, float)):
            raise IvyTypeError(f"Gamepad: deadband must be a number, got {deadband!r}")
        if not 0.0 <= deadband < 1.0:
            raise IvyValueError(f"Gamepad: deadband must be in [0, 1), got {deadband!r}")
        if source is not None and not callable(source):
            raise IvyTypeError(f"Gamepad: source must be callable, got {source!r}")
        self._source = source
        self._deadband = float(deadband)
        self._buttons: dict[str, bool] = dict.fromkeys(buttons, False)
        self._axes: dict[str, float] = dict.fromkeys(axes, 0.0)
        overlap = self._buttons.keys() & self._axes.keys()
        if overlap:
            raise IvyValueError(f"Gamepad: {sorted(overlap)} named both a button and an axis")
        self._button_predicates: dict[str, Predicate] = {}
        self._axis_objects: dict[str, Axis] = {}
        self._unfed_reads = 0  # reads before the first poll()/update(); -1 once fed or warned
        if source is not None and _poller is not None:
            _poller(self)

    # -- feeding ---------------------------------------------------------------------------------

    def update(
        self, values: Mapping[str, bool | float] | None = None, /, **named: bool | float
    ) -> None:
        """Set any buttons and axes by name: ``pad.update(a=True, left_y=-0.4)``.

        A mapping works too (``pad.update({"a": True})``). Names not given keep their value;
        an unknown name is a ``ValueError``.
        """
        self._unfed_reads = -1
        merged: dict[str, bool | float] = dict(values) if values else {}
        merged.update(named)
        for name, value in merged.items():
            if name in self._buttons:
                self._buttons[name] = bool(value)
            elif name in self._axes:
                self._axes[name] = self._shape(name, value)
            else:
                raise IvyValueError(
                    f"Gamepad.update: no button or axis named {name!r}; buttons are "
                    f"{', '.join(self._buttons)}; axes are {', '.join(self._axes)}"
                )

    def _shape(self, name: str, value: object) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise IvyTypeError(f"Gamepad.update: axis {name!r} must be a number, got {value!r}")
        number = float(value)
        if math.isnan(number):
            return 0.0
        return 0.0 if abs(number) <= self._deadband else number

    def release_all(self) -> None:
        """Every button up, every axis at rest (say, when the driver station disconnects)."""
        self._unfed_reads = -1
        self._buttons = dict.fromkeys(self._buttons, False)
        self._axes = dict.fromkeys(self._axes, 0.0)

    def poll(self) -> None:
        """Read the hardware through the source given at construction (if any).

        Under [`IvyRobot`][ivy_async.robotpy.IvyRobot] a gamepad made in the robot is polled
        for you, at the start of every loop.
        """
        self._unfed_reads = -1
        if self._source is not None:
            self._source(self)

    def _read_unfed(self) -> None:
        """A read before the gamepad was ever fed: after many, say so once."""
        self._unfed_reads += 1
        if self._unfed_reads < _UNFED_READS:
            return
        self._unfed_reads = -1
        how = "pad.poll()" if self._source is not None else "pad.update(...) with what you read"
        logger.warning(
            "%r was read %d times but never fed, so no button of it is ever pressed: call %s "
            "once per loop, before the tick (under IvyRobot, a gamepad with a source made in "
            "__init__ or robotInit is polled for you)",
            self,
            _UNFED_READS,
            how,
        )

    def _button_value(self, name: str) -> bool:
        if self._unfed_reads >= 0:
            self._read_unfed()
        return self._buttons[name]

    def _axis_value(self, name: str) -> float:
        if self._unfed_reads >= 0:
            self._read_unfed()
        return self._axes[name]

    # -- reading ---------------------------------------------------------------------------------

    def pressed(self, name: str) -> bool:
        """Whether button ``name`` is down now."""
        try:
            return self._buttons[name]
        except KeyError:
            raise self._unknown("button", name) from None

    def value(self, name: str) -> float:
        """The current value of axis ``name``."""
        try:
            return self._axes[name]
        except KeyError:
            raise self._unknown("axis", name) from None

    def button(self, name: str) -> Predicate:
        """A predicate true while button ``name`` is down."""
        found = self._button_predicates.get(name)
        if found is None:
            if name not in self._buttons:
                raise self._unknown("button", name)
            found = self._button_predicates[name] = Predicate(
                lambda: self._button_value(name), f"gamepad.{name}"
            )
        return found

    def axis(self, name: str) -> Axis:
        """Axis ``name``: ``pad.axis("left_y")()`` is its value, ``pad.axis("left_y") > 0.5`` a
        predicate."""
        found = self._axis_objects.get(name)
        if found is None:
            if name not in self._axes:
                raise self._unknown("axis", name)
            found = self._axis_objects[name] = Axis(lambda: self._axis_value(name), name)
        return found

    def _unknown(self, kind: str, name: str) -> IvyValueError:
        known = self._buttons if kind == "button" else self._axes
        return IvyValueError(f"Gamepad: no {kind} named {name!r}; known: {', '.join(known)}")

    # The usual buttons as attributes: ``sched.bind(pad.a)``.
    a = property(lambda self: self.button("a"), doc="Predicate: A is down.")
    b = property(lambda self: self.button("b"), doc="Predicate: B is down.")
    x = property(lambda self: self.button("x"), doc="Predicate: X is down.")
    y = property(lambda self: self.button("y"), doc="Predicate: Y is down.")
    left_bumper = property(lambda self: self.button("left_bumper"), doc="Predicate: LB is down.")
    right_bumper = property(lambda self: self.button("right_bumper"), doc="Predicate: RB down.")
    back = property(lambda self: self.button("back"), doc="Predicate: Back is down.")
    start = property(lambda self: self.button("start"), doc="Predicate: Start is down.")
    dpad_up = property(lambda self: self.button("dpad_up"), doc="Predicate: d-pad up.")
    dpad_down = property(lambda self: self.button("dpad_down"), doc="Predicate: d-pad down.")
    dpad_left = property(lambda self: self.button("dpad_left"), doc="Predicate: d-pad left.")
    dpad_right = property(lambda self: self.button("dpad_right"), doc="Predicate: d-pad right.")

    def __repr__(self) -> str:
        down = [name for name, on in self._buttons.items() if on]
        moved = {name: v for name, v in self._axes.items() if v}
        return f"<Gamepad down={down} axes={moved}>"

    # -- adapters --------------------------------------------------------------------------------

    @classmethod
    def from_xbox_controller(cls, controller: Any, *, deadband: float = 0.0) -> Gamepad:
        """A gamepad fed from RobotPy's ``wpilib.XboxController`` by
        [`poll`][ivy_async.gamepad.Gamepad.poll].

        Values are WPILib's own (sticks -1..1 with +y *down*, triggers 0..1); the d-pad comes
        from ``getPOV()`` (diagonals press both neighbours).
        """
        left_bumper = _first_method(controller, "getLeftBumperButton", "getLeftBumper")
        right_bumper = _first_method(controller, "getRightBumperButton", "getRightBumper")

        def read(pad: Gamepad) -> None:
            pov = controller.getPOV()
            pad.update(
                a=controller.getAButton(),
                b=controller.getBButton(),
                x=controller.getXButton(),
                y=controller.getYButton(),
                left_bumper=left_bumper(),
                right_bumper=right_bumper(),
                back=controller.getBackButton(),
                start=controller.getStartButton(),
                left_stick=controller.getLeftStickButton(),
                right_stick=controller.getRightStickButton(),
                left_x=controller.getLeftX(),
                left_y=controller.getLeftY(),
                right_x=controller.getRightX(),
                right_y=controller.getRightY(),
                left_trigger=controller.getLeftTriggerAxis(),
                right_trigger=controller.getRightTriggerAxis(),
                **_dpad_from_pov(pov),
            )

        return cls(source=read, deadband=deadband)

    @classmethod
    def from_pygame_joystick(
        cls, joystick: Any, *, layout: PygameLayout | None = None, deadband: float = 0.0
    ) -> Gamepad:
        """A gamepad fed from a ``pygame.joystick.Joystick`` by
        [`poll`][ivy_async.gamepad.Gamepad.poll].

        Call ``pygame.event.pump()`` (or handle events) once per loop before ``poll()``, as
        pygame requires. ``layout`` maps names to the joystick's button/axis indices; the
        default is an Xbox controller under SDL2. Triggers are rescaled from -1..1 to 0..1.
        """
        chosen = layout if layout is not None else PygameLayout()

        def read(pad: Gamepad) -> None:
            values: dict[str, bool | float] = {}
            button_count = joystick.get_numbuttons()
            for name, index in chosen.buttons.items():
                values[name] = index < button_count and bool(joystick.get_button(index))
            axis_count = joystick.get_numaxes()
            for name, index in chosen.axes.items():
                raw = float(joystick.get_axis(index)) if index < axis_count else 0.0
                if name in chosen.trigger_axes:
                    raw = (raw + 1.0) / 2.0 if index < axis_count else 0.0
                values[name] = raw
            if chosen.hat is not None and chosen.hat < joystick.get_numhats():
                hat_x, hat_y = joystick.get_hat(chosen.hat)
                values.update(
                    dpad_left=hat_x < 0,
                    dpad_right=hat_x > 0,
                    dpad_up=hat_y > 0,
                    dpad_down=hat_y < 0,
                )
            pad.update(values)

        return cls(source=read, deadband=deadband)


@dataclass(frozen=True)
class PygameLayout:
    """Which pygame button and axis index is which (default: Xbox controller, SDL2)."""

    buttons: Mapping[str, int] = field(
        default_factory=lambda: {
            "a": 0, "b": 1, "x": 2, "y": 3, "left_bumper": 4, "right_bumper": 5,
            "back": 6, "start": 7, "guide": 8, "left_stick": 9, "right_stick": 10,
        }
    )  # fmt: skip
    axes: Mapping[str, int] = field(
        default_factory=lambda: {
            "left_x": 0, "left_y": 1, "left_trigger": 2, "right_x": 3, "right_y": 4,
            "right_trigger": 5,
        }
    )  # fmt: skip
    trigger_axes: frozenset[str] = frozenset({"left_trigger", "right_trigger"})
    """Axes that rest at -1 in pygame and are rescaled to 0..1."""
    hat: int | None = 0
    """The hat that is the d-pad, or None."""


def _first_method(obj: Any, *names: str) -> Callable[[], Any]:
    for name in names:
        method = getattr(obj, name, None)
        if callable(method):
            return method  # type: ignore[no-any-return]
    raise IvyTypeError(f"Gamepad adapter: {obj!r} has none of {', '.join(names)}")


def _dpad_from_pov(pov: int) -> dict[str, bool]:
    """WPILib's POV angle (0 = up, clockwise, -1 = released) as four d-pad buttons."""
    if pov < 0:
        return {"dpad_up": False, "dpad_right": False, "dpad_down": False, "dpad_left": False}
    angle = pov % 360
    return {
        "dpad_up": angle in (315, 0, 45),
        "dpad_right": angle in (45, 90, 135),
        "dpad_down": angle in (135, 180, 225),
        "dpad_left": angle in (225, 270, 315),
    }
