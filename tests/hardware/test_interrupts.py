"""Ctrl-C reaches the driver's waits within a slice, and is held back while the machine stops."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from palpate.hardware.interrupts import INTERRUPT_CHECK_S, deferred_interrupts, sliced, wait_event


class _Clock:
    """Time that moves only when a wait times out: the waits' arithmetic, without sleeping."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class _NeverSet(threading.Event):
    """An event nobody sets; each wait advances the fake clock by its timeout and records it."""

    def __init__(self, clock: _Clock) -> None:
        super().__init__()
        self.clock, self.waits = clock, []

    def wait(self, timeout: float | None = None) -> bool:
        assert timeout is not None
        self.waits.append(timeout)
        self.clock.now += timeout
        return False


def test_a_long_wait_is_cut_into_slices_no_longer_than_the_check():
    # A Ctrl-C that lands just before a lock wait blocks does not wake it (CPython runs the
    # handler between bytecodes); the slices bound how long it waits to be raised.
    clock = _Clock()
    event = _NeverSet(clock)
    assert wait_event(event, 1.05, clock) is False
    assert max(event.waits) == pytest.approx(INTERRUPT_CHECK_S)
    assert sum(event.waits) == pytest.approx(1.05)  # the whole timeout, and not more
    assert len(event.waits) == 11


def test_a_set_event_ends_the_wait_at_once():
    event = threading.Event()
    event.set()
    assert wait_event(event, 60.0) is True


def test_an_event_set_from_another_thread_ends_the_wait():
    event = threading.Event()
    timer = threading.Timer(0.05, event.set)
    timer.start()
    try:
        assert wait_event(event, 30.0) is True
    finally:
        timer.join()


def test_a_zero_timeout_looks_once():
    clock = _Clock()
    event = _NeverSet(clock)
    assert wait_event(event, 0.0, clock) is False
    assert event.waits == [0.0]


def test_slices_never_exceed_the_check_nor_the_time_left():
    assert sliced(120.0) == INTERRUPT_CHECK_S
    assert sliced(0.03) == 0.03


def test_ctrl_c_is_held_back_while_the_machine_is_being_stopped():
    before = signal.getsignal(signal.SIGINT)
    with deferred_interrupts():
        os.kill(os.getpid(), signal.SIGINT)  # noted in the log, not raised
    assert signal.getsignal(signal.SIGINT) is before


def test_holding_back_is_a_no_op_outside_the_main_thread():
    seen = []

    def run() -> None:
        with deferred_interrupts():
            seen.append(signal.getsignal(signal.SIGINT))

    before = signal.getsignal(signal.SIGINT)
    worker = threading.Thread(target=run)
    worker.start()
    worker.join()
    assert seen == [before]
