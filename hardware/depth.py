"""The depth-model hook: any callable (frame, reference frame) -> depth image in mm.

A model is named ``module:function`` in the calibration file (the learned DenseTact model is
one); `ReplayDepthModel` replays recorded depth images instead.
"""

from __future__ import annotations

import importlib
import re
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError, DataError, RigError
from palpate.hardware.interrupts import wait_event

__all__ = [
    "DEFAULT_TIMEOUT_S",
    "DepthModel",
    "DepthModelTimeout",
    "ReplayDepthModel",
    "compute_depth",
    "describe_model",
    "load_depth_model",
]

DepthModel = Callable[[np.ndarray, np.ndarray], np.ndarray]
DEFAULT_TIMEOUT_S = 10.0  # a learned model on a CPU takes well under a second per frame


def load_depth_model(spec: str) -> DepthModel:
    """Import ``module:function`` (the function may be a dotted attribute path).

    Raises:
        ConfigurationError: When the module or attribute does not exist or is not callable.
    """
    match = re.fullmatch(r"([\w.]+):([\w.]+)", spec)
    if match is None:
        raise ConfigurationError(
            f"depth model must be 'module:function', got {spec!r}", key="depth.model"
        )
    module_name, attribute = match.groups()
    try:
        target: Any = importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigurationError(
            f"cannot import depth model module {module_name!r}: {error}", key="depth.model"
        ) from None
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ConfigurationError(
                f"{module_name} has no attribute {attribute!r}", key="depth.model"
            )
        target = getattr(target, part)
    if not callable(target):
        raise ConfigurationError(f"depth model {spec!r} is not callable", key="depth.model")
    return target


class ReplayDepthModel:
    """Recorded depth images in mm, returned in file order, one per press.

    The directory holds ``reference.npy`` (the undeformed sensor) and one ``.npy`` per press
    (sorted by name). Asked for the depth of the reference frame itself, the model returns
    ``reference.npy``; otherwise the next recorded image.

    Args:
        directory: Where the recorded ``.npy`` depth images are.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise ConfigurationError(
                f"depth replay directory {self.directory} does not exist", key="depth.replay_dir"
            )
        self.reference_path = self.directory / "reference.npy"
        if not self.reference_path.is_file():
            raise ConfigurationError(
                f"{self.directory} has no reference.npy", key="depth.replay_dir"
            )
        self.files = sorted(p for p in self.directory.glob("*.npy") if p.name != "reference.npy")
        self._next = 0

    def seek(self, press: int) -> None:
        """Replay the recording of press ``press`` next (a resumed run's next press)."""
        if not 0 <= press <= len(self.files):
            raise RigError(f"{self.directory} has {len(self.files)} recorded presses, not {press}")
        self._next = press

    def __call__(self, frame: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Return the recorded depth for this press (or the reference depth)."""
        if frame is reference or (
            frame.shape == reference.shape and np.array_equal(frame, reference)
        ):
            return _load(self.reference_path)
        if self._next >= len(self.files):
            raise RigError(
                f"no more recorded depth images in {self.directory} ({len(self.files)} used)"
            )
        path = self.files[self._next]
        self._next += 1
        return _load(path)

    def __repr__(self) -> str:
        return f"ReplayDepthModel({str(self.directory)!r})"


class DepthModelTimeout(RigError):
    """The depth model did not return within its time limit."""


def compute_depth(
    model: DepthModel,
    frame: np.ndarray,
    reference: np.ndarray,
    shape: tuple[int, int],
    timeout_s: float = DEFAULT_TIMEOUT_S,
) -> np.ndarray:
    """Run the model (at most ``timeout_s``) and check its output: a finite ``shape`` image, mm.

    The model runs in a daemon thread, so a model that hangs (a stuck GPU, a network call)
    cannot hang the rig: after ``timeout_s`` the press fails with `DepthModelTimeout`. Python
    cannot stop the thread; it finishes (or not) on its own and its result is dropped.

    Raises:
        DepthModelTimeout: The model took longer than ``timeout_s``.
        DataError: When the model returns something else (naming the model).
    """
    name = describe_model(model)
    depth = np.asarray(_run_bounded(model, frame, reference, timeout_s, name))
    if depth.shape != shape:
        raise DataError(f"depth model {name} returned shape {depth.shape}, expected {shape}")
    if not np.issubdtype(depth.dtype, np.number) or np.issubdtype(depth.dtype, np.complexfloating):
        raise DataError(f"depth model {name} returned dtype {depth.dtype}, expected real mm")
    depth = depth.astype(np.float32)
    if not np.all(np.isfinite(depth)):
        raise DataError(
            f"depth model {name} returned {np.count_nonzero(~np.isfinite(depth))} non-finite pixels"
        )
    return depth


def _run_bounded(
    model: DepthModel, frame: np.ndarray, reference: np.ndarray, timeout_s: float, name: str
) -> Any:
    outcome: list[Any] = []
    finished = threading.Event()

    def run() -> None:
        try:
            outcome.append((True, model(frame, reference)))
        except BaseException as error:  # handed to the caller's thread, raised there
            outcome.append((False, error))
        finally:
            finished.set()

    threading.Thread(target=run, name="depth-model", daemon=True).start()
    if not wait_event(finished, timeout_s):
        raise DepthModelTimeout(
            f"depth model {name} took longer than its {timeout_s:g} s limit "
            "([depth] timeout_s in the calibration file)"
        )
    ok, value = outcome[0]
    if not ok:
        raise value
    return value


def describe_model(model: DepthModel) -> str:
    """``module:qualname`` of a function, or the repr of another callable."""
    module = getattr(model, "__module__", None)
    qualname = getattr(model, "__qualname__", None)
    if module and qualname and "<" not in qualname:
        return f"{module}:{qualname}"
    return repr(model)


def _load(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise DataError(f"{path}: not a readable .npy depth image: {error}") from None
