"""Shared fixtures of the hardware tests: the thread check, a calibration, an emulator link.

The helpers test modules import (`connect`, `board`, `Beads`) live in tests/hardware/helpers.py.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator

import pytest

import palpate.hardware  # noqa: F401 - registers fake://
from palpate.hardware.calibration import Calibration, default_calibration_path, load_calibration
from palpate.hardware.grbl.controller import GrblController
from tests.hardware.helpers import connect

# tqdm keeps one monitor thread for the whole process once a progress bar has existed.
_PROCESS_WIDE_THREADS = frozenset({"tqdm_monitor"})
# The touch codec keeps one pool of (at most four) threads a process once a depth image of run
# format 3 was packed or unpacked with more than one CPU free (`touchcodec._pool`).
_PROCESS_WIDE_PREFIXES = ("touchcodec_",)


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    """Every thread a test starts must be gone (or going) when it ends."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 3.0
    while True:
        alive = [
            t
            for t in threading.enumerate()
            if t not in before
            and t.is_alive()
            and t.name not in _PROCESS_WIDE_THREADS
            and not t.name.startswith(_PROCESS_WIDE_PREFIXES)
        ]
        if not alive or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert not alive, f"threads left running: {[t.name for t in alive]}"


@pytest.fixture
def calibration() -> Calibration:
    """The bundled calibration with no dwell (tests do not need the foam to settle)."""
    c = load_calibration(default_calibration_path())
    return dataclasses.replace(c, press=dataclasses.replace(c.press, dwell_s=0.0))


@pytest.fixture
def grbl() -> Iterator[GrblController]:
    """A controller on a homed, instantaneous emulator."""
    controller = connect()
    yield controller
    controller.close()
