"""ivy_async.gamepad: state, predicates for bind, the XboxController and pygame adapters."""

from __future__ import annotations

import math

import pytest

from ivy_async import Scheduler
from ivy_async.gamepad import AXES, BUTTONS, Gamepad, PygameLayout

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


# -- state and predicates -------------------------------------------------------------------------


def test_a_new_gamepad_is_at_rest() -> None:
    pad = Gamepad()
    assert not any(pad.pressed(name) for name in BUTTONS)
    assert all(pad.value(name) == 0.0 for name in AXES)


def test_button_predicates_read_the_current_state() -> None:
    pad = Gamepad()
    a = pad.a
    assert a() is False
    pad.update(a=True)
    assert a() is True
    assert pad.a is pad.button("a")  # one predicate per button


def test_update_keeps_what_it_is_not_given_and_accepts_a_mapping() -> None:
    pad = Gamepad()
    pad.update(a=True, left_y=0.5)
    pad.update({"b": True})
    assert (pad.pressed("a"), pad.pressed("b"), pad.value("left_y")) == (True, True, 0.5)


def test_axis_comparisons_are_predicates() -> None:
    pad = Gamepad()
    forward, back = pad.axis("left_y") < -0.5, pad.axis("left_y") >= 0.5
    pad.update(left_y=-0.7)
    assert (forward(), back()) == (True, False)
    pad.update(left_y=0.5)
    assert (forward(), back()) == (False, True)
    assert (pad.axis("left_y") > 0.4)()
    assert (pad.axis("left_y") <= 0.5)()


def test_an_axis_is_callable_and_can_be_negated_or_made_absolute() -> None:
    pad = Gamepad()
    pad.update(right_x=-0.6)
    assert pad.axis("right_x")() == -0.6
    assert (-pad.axis("right_x"))() == 0.6
    assert (abs(pad.axis("right_x")) > 0.5)()


def test_predicates_combine_with_and_or_xor_not() -> None:
    pad = Gamepad()
    shift_a = pad.left_bumper & pad.a
    either = pad.a | pad.b
    one = pad.a ^ pad.b
    not_a = ~pad.a
    pad.update(a=True)
    assert (shift_a(), either(), one(), not_a()) == (False, True, True, False)
    pad.update(left_bumper=True, b=True)
    assert (shift_a(), either(), one(), not_a()) == (True, True, False, False)
    assert shift_a.name == "(gamepad.left_bumper & gamepad.a)"


def test_the_deadband_zeroes_small_axis_values() -> None:
    pad = Gamepad(deadband=0.1)
    pad.update(left_x=0.08, left_y=-0.1, right_x=0.2)
    assert (pad.value("left_x"), pad.value("left_y"), pad.value("right_x")) == (0.0, 0.0, 0.2)


def test_a_nan_axis_reads_as_rest() -> None:
    pad = Gamepad()
    pad.update(left_x=math.nan)
    assert pad.value("left_x") == 0.0


def test_release_all_puts_everything_at_rest() -> None:
    pad = Gamepad()
    a = pad.a
    pad.update(a=True, right_trigger=1.0)
    pad.release_all()
    assert a() is False
    assert pad.value("right_trigger") == 0.0


def test_custom_names() -> None:
    pad = Gamepad(buttons=("trigger", "thumb"), axes=("twist",))
    pad.update(trigger=True, twist=0.3)
    assert pad.button("trigger")()
    assert pad.value("twist") == 0.3


def test_unknown_names_and_bad_values_fail_clearly() -> None:
    pad = Gamepad()
    with pytest.raises(ValueError, match=r"no button or axis named 'z'"):
        pad.update(z=True)
    with pytest.raises(ValueError, match=r"^Gamepad: no button named 'left_y'"):
        pad.button("left_y")
    with pytest.raises(ValueError, match=r"^Gamepad: no axis named 'a'"):
        pad.axis("a")
    with pytest.raises(TypeError, match=r"axis 'left_y' must be a number, got 'up'"):
        pad.update(left_y="up")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"expected a number"):
        _ = pad.axis("left_y") > "half"  # type: ignore[operator]
    with pytest.raises(ValueError, match=r"deadband must be in \[0, 1\)"):
        Gamepad(deadband=1.5)
    with pytest.raises(ValueError, match=r"named both a button and an axis"):
        Gamepad(buttons=("x",), axes=("x",))


def test_repr_shows_what_is_pressed_and_moved() -> None:
    pad = Gamepad()
    pad.update(a=True, left_y=0.5)
    assert repr(pad) == "<Gamepad down=['a'] axes={'left_y': 0.5}>"


# -- with a scheduler -----------------------------------------------------------------------------


async def test_gamepad_predicates_drive_bindings(sched: Scheduler) -> None:
    log, pad = Log(), Gamepad()
    intake = ticking(log, "intake")
    sched.bind(pad.a).rise(ticking(log, "shoot", ticks=0))
    sched.bind(pad.axis("right_trigger") > 0.5).rise_to_fall(intake)
    pad.update(a=True, right_trigger=0.8)
    await sched.tick()
    assert log.of("shoot") == ["start", "end NATURALLY"]
    assert sched.is_scheduled(intake)
    pad.update(right_trigger=0.2)
    await sched.tick()
    assert not sched.is_scheduled(intake)


# -- adapters, with fakes -------------------------------------------------------------------------


class FakeXboxController:
    """What wpilib.XboxController offers (2025+ names), with settable values."""

    def __init__(self) -> None:
        self.buttons: dict[str, bool] = {}
        self.axes: dict[str, float] = {}
        self.pov = -1

    def _b(self, name: str) -> bool:
        return self.buttons.get(name, False)

    def _a(self, name: str) -> float:
        return self.axes.get(name, 0.0)

    def getAButton(self) -> bool:
        return self._b("a")

    def getBButton(self) -> bool:
        return self._b("b")

    def getXButton(self) -> bool:
        return self._b("x")

    def getYButton(self) -> bool:
        return self._b("y")

    def getLeftBumperButton(self) -> bool:
        return self._b("left_bumper")

    def getRightBumperButton(self) -> bool:
        return self._b("right_bumper")

    def getBackButton(self) -> bool:
        return self._b("back")

    def getStartButton(self) -> bool:
        return self._b("start")

    def getLeftStickButton(self) -> bool:
        return self._b("left_stick")

    def getRightStickButton(self) -> bool:
        return self._b("right_stick")

    def getLeftX(self) -> float:
        return self._a("left_x")

    def getLeftY(self) -> float:
        return self._a("left_y")

    def getRightX(self) -> float:
        return self._a("right_x")

    def getRightY(self) -> float:
        return self._a("right_y")

    def getLeftTriggerAxis(self) -> float:
        return self._a("left_trigger")

    def getRightTriggerAxis(self) -> float:
        return self._a("right_trigger")

    def getPOV(self) -> int:
        return self.pov


class OldXboxController(FakeXboxController):
    """Before 2025 the bumpers were getLeftBumper/getRightBumper."""

    getLeftBumperButton = None  # type: ignore[assignment]
    getRightBumperButton = None  # type: ignore[assignment]

    def getLeftBumper(self) -> bool:
        return self._b("left_bumper")

    def getRightBumper(self) -> bool:
        return self._b("right_bumper")


def test_the_xbox_adapter_reads_every_button_and_axis_on_poll() -> None:
    xbox = FakeXboxController()
    pad = Gamepad.from_xbox_controller(xbox)
    names = [n for n in BUTTONS if not n.startswith("dpad") and n != "guide"]
    xbox.buttons = dict.fromkeys(names, True)
    xbox.axes = {name: 0.25 * (i + 1) / 2 for i, name in enumerate(AXES)}
    assert not pad.pressed("a")  # nothing is read before poll()
    pad.poll()
    assert all(pad.pressed(n) for n in names)
    assert [pad.value(n) for n in AXES] == [0.125, 0.25, 0.375, 0.5, 0.625, 0.75]


@pytest.mark.parametrize(
    ("pov", "down"),
    [
        (-1, set()),
        (0, {"dpad_up"}),
        (45, {"dpad_up", "dpad_right"}),
        (90, {"dpad_right"}),
        (180, {"dpad_down"}),
        (225, {"dpad_down", "dpad_left"}),
        (270, {"dpad_left"}),
        (315, {"dpad_left", "dpad_up"}),
    ],
)
def test_the_xbox_adapter_turns_the_pov_angle_into_dpad_buttons(pov: int, down: set[str]) -> None:
    xbox = FakeXboxController()
    pad = Gamepad.from_xbox_controller(xbox)
    xbox.pov = pov
    pad.poll()
    assert {n for n in BUTTONS if n.startswith("dpad") and pad.pressed(n)} == down


def test_the_xbox_adapter_falls_back_to_the_old_bumper_names() -> None:
    xbox = OldXboxController()
    pad = Gamepad.from_xbox_controller(xbox, deadband=0.05)
    xbox.buttons = {"left_bumper": True}
    xbox.axes = {"left_x": 0.01}
    pad.poll()
    assert pad.pressed("left_bumper")
    assert pad.value("left_x") == 0.0


def test_the_xbox_adapter_refuses_something_that_is_not_a_controller() -> None:
    with pytest.raises(TypeError, match="has none of getLeftBumperButton, getLeftBumper"):
        Gamepad.from_xbox_controller(object())


class FakeJoystick:
    """What pygame.joystick.Joystick offers."""

    def __init__(self, buttons: int = 11, axes: int = 6, hats: int = 1) -> None:
        self.button_values = [False] * buttons
        self.axis_values = [0.0] * axes
        if axes > 2:
            self.axis_values[2] = -1.0  # pygame triggers rest at -1
        if axes > 5:
            self.axis_values[5] = -1.0
        self.hat_values = [(0, 0)] * hats

    def get_numbuttons(self) -> int:
        return len(self.button_values)

    def get_button(self, i: int) -> bool:
        return self.button_values[i]

    def get_numaxes(self) -> int:
        return len(self.axis_values)

    def get_axis(self, i: int) -> float:
        return self.axis_values[i]

    def get_numhats(self) -> int:
        return len(self.hat_values)

    def get_hat(self, i: int) -> tuple[int, int]:
        return self.hat_values[i]


def test_the_pygame_adapter_maps_the_default_xbox_layout() -> None:
    stick = FakeJoystick()
    pad = Gamepad.from_pygame_joystick(stick)
    pad.poll()
    assert pad.value("left_trigger") == 0.0  # rescaled from -1
    stick.button_values[0] = True  # A
    stick.button_values[5] = True  # right bumper
    stick.axis_values[1] = -0.5  # left y
    stick.axis_values[5] = 1.0  # right trigger fully pulled
    stick.hat_values[0] = (1, 1)
    pad.poll()
    assert pad.pressed("a")
    assert pad.pressed("right_bumper")
    assert pad.value("left_y") == -0.5
    assert pad.value("right_trigger") == 1.0
    assert (pad.pressed("dpad_up"), pad.pressed("dpad_right"), pad.pressed("dpad_down")) == (
        True,
        True,
        False,
    )


def test_the_pygame_adapter_takes_a_layout_and_tolerates_a_smaller_joystick() -> None:
    stick = FakeJoystick(buttons=2, axes=2, hats=0)
    layout = PygameLayout(buttons={"a": 1, "b": 7}, axes={"left_x": 0, "right_trigger": 4})
    pad = Gamepad.from_pygame_joystick(stick, layout=layout)
    stick.button_values[1] = True
    stick.axis_values[0] = 0.3
    pad.poll()
    assert pad.pressed("a")
    assert not pad.pressed("b")  # index 7 does not exist on this joystick
    assert pad.value("left_x") == 0.3
    assert pad.value("right_trigger") == 0.0


def test_poll_without_a_source_changes_nothing() -> None:
    pad = Gamepad()
    pad.update(a=True)
    pad.poll()
    assert pad.pressed("a")


def test_a_gamepad_read_but_never_fed_warns_once(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    from ivy_async.gamepad import _UNFED_READS

    pad = Gamepad(source=lambda pad: None)
    a = pad.a
    with caplog.at_level(logging.WARNING, logger="ivy_async"):
        for _ in range(3 * _UNFED_READS):
            a()
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 1
    assert "never fed" in warnings[0]
    assert "call pad.poll() once per loop" in warnings[0]


def test_a_gamepad_that_is_fed_never_warns(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    from ivy_async.gamepad import _UNFED_READS

    polled = Gamepad(source=lambda pad: pad.update(a=True))
    updated = Gamepad()
    with caplog.at_level(logging.WARNING, logger="ivy_async"):
        polled.poll()
        updated.update(left_y=0.5)
        for _ in range(2 * _UNFED_READS):
            polled.a()
            updated.axis("left_y")()
    assert caplog.records == []
    assert polled.a()
