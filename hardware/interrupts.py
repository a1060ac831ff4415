"""Ctrl-C on the rig: heard within a tenth of a second, held back while the machine stops.

CPython runs a signal's handler only between bytecodes, and a blocking wait on a lock wakes for
a signal only if it arrives once the wait has begun. One that lands just before (the waiting
thread has released the GIL and not yet blocked) is seen when the wait ends: after a homing
cycle, minutes later. Every wait in the driver is therefore cut into slices of
`INTERRUPT_CHECK_S`, so that a pending Ctrl-C is raised at the next slice.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["INTERRUPT_CHECK_S", "deferred_interrupts", "sliced", "wait_event"]

log = logging.getLogger("palpate.hardware.rig")

# The longest a pending Ctrl-C waits to be raised, s.
INTERRUPT_CHECK_S = 0.1


def sliced(remaining_s: float) -> float:
    """The next slice of a wait with ``remaining_s`` s left, s."""
    return min(remaining_s, INTERRUPT_CHECK_S)


def wait_event(
    event: threading.Event, timeout_s: float, clock: Callable[[], float] = time.monotonic
) -> bool:
    """`threading.Event.wait` in slices; return whether the event was set within ``timeout_s``."""
    deadline = clock() + timeout_s
    while not event.wait(sliced(max(deadline - clock(), 0.0))):
        if clock() >= deadline:
            return False
    return True


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold back Ctrl-C while the machine is being stopped (only possible in the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def note(signum: int, frame: Any) -> None:
        log.warning("still stopping the machine safely; the run ends once it has stopped")

    try:
        previous = signal.signal(signal.SIGINT, note)
    except ValueError:
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
