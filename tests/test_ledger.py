"""The ledger of owed work (``ivy_async._kernel._ledger``): the one count ``settle()`` and the
tick wait for, and the only code that changes it.

These tests drive a `Ledger` on its own (no scheduler): owing and paying, the pairings that keep
the count balanced whatever raises, the per-strand debts that are paid once, and the waiters
woken when the count reaches zero. Every wait is bounded by ``anyio.fail_after``.
"""

from __future__ import annotations

from typing import Any, cast

import anyio
import pytest

from ivy_async._kernel import Ledger, Strand

pytestmark = pytest.mark.anyio

LIMIT = 5.0


def _strand() -> Strand:
    return Strand(cast(Any, None))  # the ledger reads only the strand's debt flags


def test_owe_and_pay_count_units_and_reaching_zero_tells_on_quiet() -> None:
    ledger = Ledger()
    told: list[int] = []
    ledger.on_quiet = lambda: told.append(ledger.owed)
    ledger.owe(2)
    ledger.pay()
    assert (ledger.owed, told) == (1, [])
    ledger.pay()
    assert (ledger.owed, told) == (0, [0])


def test_owing_pays_however_the_block_ends() -> None:
    ledger = Ledger()
    with pytest.raises(KeyboardInterrupt), ledger.owing():
        assert ledger.owed == 1
        raise KeyboardInterrupt
    assert ledger.owed == 0


def test_a_strand_owes_at_most_one_slice_and_one_hook_and_pays_each_once() -> None:
    ledger = Ledger()
    strand = _strand()
    ledger.owe_slice(strand)
    ledger.owe_slice(strand)
    ledger.owe_hook(strand)
    ledger.owe_hook(strand)
    assert ledger.owed == 2
    assert strand.counted
    assert strand.hook_counted
    ledger.pay_slice(strand)
    ledger.pay_slice(strand)
    ledger.pay_hook(strand)
    ledger.pay_hook(strand)
    assert ledger.owed == 0
    assert not strand.counted
    assert not strand.hook_counted


async def test_quiet_returns_at_once_when_nothing_is_owed() -> None:
    ledger = Ledger()
    with anyio.fail_after(LIMIT):
        assert await ledger.quiet() is False


async def test_quiet_runs_the_jobs_first_and_waits_for_the_rest() -> None:
    ledger = Ledger()
    ran: list[str] = []
    ledger.owe(2)

    def jobs() -> None:
        ran.append("jobs")
        ledger.pay()  # one job, done

    async def finish() -> None:
        await anyio.sleep(0)
        ran.append("the rest")
        ledger.pay()

    with anyio.fail_after(LIMIT):
        async with anyio.create_task_group() as tg:
            tg.start_soon(finish)
            assert await ledger.quiet(jobs) is True
    assert ran == ["jobs", "the rest"]
    assert ledger.statistics() == (0, 0, 0)


async def test_start_owed_owes_a_task_until_it_returns_or_raises() -> None:
    ledger = Ledger()

    async def fails() -> None:
        await anyio.sleep(0)
        raise ValueError("in the task")

    async def returns() -> None:
        await anyio.sleep(0)

    with anyio.fail_after(LIMIT):
        async with anyio.create_task_group() as tg:
            ledger.start_owed(tg, returns)
            assert ledger.owed == 1
        assert ledger.owed == 0
        with pytest.raises(Exception, match="(?i)errors|exceptions") as caught:  # a group of them
            async with anyio.create_task_group() as tg:
                ledger.start_owed(tg, fails)
                assert ledger.owed == 1
    assert "in the task" in repr(caught.value)
    assert ledger.owed == 0


async def test_nudge_wakes_every_quiet_waiter_though_work_is_owed() -> None:
    ledger = Ledger()
    ledger.owe()
    woke: list[int] = []

    async def waiter() -> None:
        await ledger.next_quiet()
        woke.append(ledger.owed)

    with anyio.fail_after(LIMIT):
        async with anyio.create_task_group() as tg:
            tg.start_soon(waiter)
            tg.start_soon(waiter)
            await anyio.wait_all_tasks_blocked()
            assert ledger.statistics().waiters == 2
            ledger.nudge()
    assert woke == [1, 1]


async def test_a_settling_body_sets_its_slice_aside_and_owes_it_again_when_it_wakes() -> None:
    ledger = Ledger()
    strand = _strand()
    ledger.owe_slice(strand)  # the body's own slice, running now
    ledger.owe()  # other work
    order: list[str] = []

    async def body() -> None:
        assert await ledger.settle_inside(strand, lambda: order.append("before"))
        order.append(f"woke owing {ledger.owed}")

    with anyio.fail_after(LIMIT):
        async with anyio.create_task_group() as tg:
            tg.start_soon(body)
            await anyio.wait_all_tasks_blocked()
            assert (ledger.owed, strand.counted) == (1, False)  # set aside, not paid
            ledger.pay()  # the other work is done: the body goes on, its slice owed again
    assert order == ["before", "woke owing 1"]
    assert strand.counted
    ledger.pay_slice(strand)
    assert ledger.owed == 0


async def test_settle_inside_does_not_wait_when_nothing_else_is_owed() -> None:
    ledger = Ledger()
    strand = _strand()
    ledger.owe_slice(strand)
    with anyio.fail_after(LIMIT):
        assert await ledger.settle_inside(strand, lambda: None) is False
    assert (ledger.owed, strand.counted) == (1, True)
