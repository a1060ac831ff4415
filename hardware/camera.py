"""Frame sources for the sensor camera: an OpenCV camera, recorded frames, a ROS topic.

Each returns the cropped, masked sensor image stamped with when it was read, never a stale one.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from palpate.explore.errors import ConfigurationError, DataError, RigError
from palpate.hardware.calibration import CameraSettings
from palpate.hardware.interrupts import sliced

__all__ = [
    "CameraError",
    "CropSpec",
    "DirectoryFrameSource",
    "Frame",
    "FrameSource",
    "LatestFrame",
    "OpenCVCamera",
    "RosTopicSource",
    "image_from_ros",
]

log = logging.getLogger(__name__)

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".npy")
_MAX_READ_FAILURES = 50
_CLOSE_WAIT_S = 2.0


class CameraError(RigError):
    """The camera could not be opened or gave no fresh frame in time."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One sensor image.

    Attributes:
        image: The cropped, resized and masked image, ``(N, N)`` or ``(N, N, C)``.
        timestamp_s: When it was read (``time.monotonic``), s.
        index: Its number in the source's sequence (0 = first frame read).
        source: Where it came from (device, file name, topic).
    """

    image: np.ndarray
    timestamp_s: float
    index: int
    source: str


@runtime_checkable
class FrameSource(Protocol):
    """Where sensor images come from.

    Every source returns the sensor's square image (cropped around the gel's circle, resized,
    masked outside it) stamped with the monotonic time it was read, and waits for a frame read
    after a given time, so frames buffered before the machine reached depth are never used.
    """

    @property
    def mask(self) -> np.ndarray:
        """``(N, N)`` bool: the pixels that see the gel."""
        ...

    def capture(self, *, after_s: float, timeout_s: float) -> Frame:
        """Return a frame read after ``after_s`` (monotonic s), waiting up to ``timeout_s``."""
        ...

    def close(self) -> None:
        """Release the camera."""
        ...

    def describe(self) -> dict[str, Any]:
        """A JSON-able description for ``run.json``."""
        ...


@dataclass(frozen=True)
class CropSpec:
    """The sensor's circle in raw frames and the square image it becomes.

    Attributes:
        center_px: Circle centre (column, row) in the raw frame.
        radius_px: Circle radius in the raw frame.
        output_px: Side of the output image.
        mask_radius_fraction: Output pixels within this fraction of the radius see the gel.
    """

    center_px: tuple[float, float]
    radius_px: float
    output_px: int = 640
    mask_radius_fraction: float = 1.0

    @classmethod
    def from_settings(cls, settings: CameraSettings) -> CropSpec:
        """The crop a calibration file describes."""
        return cls(
            settings.crop_center_px,
            settings.crop_radius_px,
            settings.output_px,
            settings.mask_radius_fraction,
        )

    def mask(self) -> np.ndarray:
        """``(N, N)`` bool circle of the pixels that see the gel."""
        n = self.output_px
        centre = (n - 1) / 2.0
        v, u = np.mgrid[0:n, 0:n]
        radius = self.mask_radius_fraction * n / 2.0
        return (u - centre) ** 2 + (v - centre) ** 2 <= radius**2

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Crop the circle's bounding square (zero-padded past the frame), resize, mask."""
        cx, cy = self.center_px
        r = self.radius_px
        x0, y0 = math.floor(cx - r), math.floor(cy - r)
        side = math.ceil(2 * r)
        pad = max(0, -x0, -y0, x0 + side - raw.shape[1], y0 + side - raw.shape[0])
        if pad:
            widths = ((pad, pad), (pad, pad)) + ((0, 0),) * (raw.ndim - 2)
            raw = np.pad(raw, widths)
        square = raw[y0 + pad : y0 + pad + side, x0 + pad : x0 + pad + side]
        n = self.output_px
        out = cv2.resize(square, (n, n), interpolation=cv2.INTER_AREA)
        out[~self.mask()] = 0
        return out


class LatestFrame:
    """The newest frame a reader thread has read, and a way to wait for a fresher one."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._cond = threading.Condition()
        self._clock = clock
        self._image: np.ndarray | None = None
        self._stamp = -math.inf
        self._count = 0
        self._error: BaseException | None = None

    def put(self, image: np.ndarray, timestamp_s: float) -> None:
        """Store a frame read at ``timestamp_s``."""
        with self._cond:
            self._image, self._stamp = image, timestamp_s
            self._count += 1
            self._cond.notify_all()

    def fail(self, error: BaseException) -> None:
        """Record that the reader stopped; waiters get ``error``."""
        with self._cond:
            self._error = error
            self._cond.notify_all()

    def wait(self, *, after_s: float, skip: int, timeout_s: float) -> tuple[np.ndarray, float, int]:
        """Return (image, timestamp, index) of the frame read after ``after_s`` and ``skip`` more.

        Raises:
            CameraError: No such frame within ``timeout_s`` or the reader failed.
        """
        deadline = self._clock() + timeout_s
        with self._cond:
            seen = 0
            last = self._count
            while True:
                if self._error is not None:
                    raise CameraError(f"the camera stopped: {self._error}")
                if self._count != last:
                    last = self._count
                    if self._stamp >= after_s:
                        seen += 1
                        if seen > skip:
                            assert self._image is not None
                            return self._image, self._stamp, self._count - 1
                remaining = deadline - self._clock()
                if remaining <= 0:
                    raise CameraError(f"no fresh camera frame within {timeout_s:g} s")
                self._cond.wait(sliced(remaining))


def _open_capture(device: int | str) -> cv2.VideoCapture:
    """OpenCV's capture of a device index or path (its stubs overload the two separately)."""
    return cv2.VideoCapture(device)


class OpenCVCamera:
    """A camera through OpenCV's ``VideoCapture``, read continuously by a daemon thread.

    The thread keeps only the newest frame and its timestamp; `capture` waits for a frame read
    after the given time and drops ``flush_frames`` more, so nothing buffered by the driver
    before the machine reached depth is used.

    Args:
        device: Camera index or device path (e.g. ``0`` or ``"/dev/video2"``).
        settings: Size, format, exposure, crop and flush settings.
        capture_factory: Opens the device (``cv2.VideoCapture`` or a test double).
        clock: Monotonic clock, s.
    """

    def __init__(
        self,
        device: int | str,
        settings: CameraSettings,
        *,
        capture_factory: Callable[[int | str], Any] = _open_capture,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.device = device
        self.settings = settings
        self.crop = CropSpec.from_settings(settings)
        self._mask = self.crop.mask()
        self._clock = clock
        self._latest = LatestFrame(clock)
        self._stop = threading.Event()
        self._capture = capture_factory(device)
        if not self._capture.isOpened():
            raise CameraError(f"cannot open camera {device!r}")
        self._configure()
        self._thread = threading.Thread(target=self._read_loop, name="camera", daemon=True)
        self._thread.start()

    def _configure(self) -> None:
        s, cap = self.settings, self._capture
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*s.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, s.width_px)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, s.height_px)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        if s.exposure is None:
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 3)  # V4L2 "aperture priority" = automatic
        else:
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2 "manual"
            cap.set(cv2.CAP_PROP_EXPOSURE, s.exposure)

    @property
    def mask(self) -> np.ndarray:
        """``(N, N)`` bool: the pixels that see the gel."""
        return self._mask

    def _read_loop(self) -> None:
        try:
            self._read_frames()
        finally:
            # Only this thread touches the device: releasing it from another while a read()
            # is under way is undefined in OpenCV's backends (and crashes some).
            self._capture.release()

    def _read_frames(self) -> None:
        failures = 0
        while not self._stop.is_set():
            ok, raw = self._capture.read()
            stamp = self._clock()
            if not ok or raw is None:
                failures += 1
                if failures >= _MAX_READ_FAILURES:
                    self._latest.fail(CameraError(f"camera {self.device!r} stopped giving frames"))
                    return
                time.sleep(0.01)
                continue
            failures = 0
            self._latest.put(raw, stamp)

    def capture(self, *, after_s: float, timeout_s: float) -> Frame:
        """Return the cropped frame read after ``after_s`` (plus ``flush_frames`` dropped)."""
        raw, stamp, index = self._latest.wait(
            after_s=after_s, skip=self.settings.flush_frames, timeout_s=timeout_s
        )
        return Frame(self.crop.apply(raw), stamp, index, f"camera:{self.device}")

    def close(self) -> None:
        """Stop the reader thread, which releases the device; never waits more than 2 s.

        A ``read()`` that hangs (an unplugged USB camera) keeps the thread; the device is then
        released by it when the read returns, never under it from here.
        """
        self._stop.set()
        self._thread.join(timeout=_CLOSE_WAIT_S)
        if self._thread.is_alive():
            log.warning(
                "camera %r: a read() hangs; the device is released when it returns", self.device
            )

    def describe(self) -> dict[str, Any]:
        """A JSON-able description for ``run.json``."""
        return {"kind": "opencv", "device": self.device, "crop": _crop_dict(self.crop)}


class DirectoryFrameSource:
    """Recorded frames replayed in order: ``reference.*`` first if present, then sorted files.

    Frames that already have the output size are taken as cropped; anything else goes through
    the calibrated crop. Images are read with OpenCV (unchanged depth) or NumPy
    (``.npy``, never pickles).

    Args:
        directory: Where the frames are.
        crop: The calibrated crop (and output size and mask).
        clock: Monotonic clock, s.
    """

    def __init__(
        self,
        directory: str | Path,
        crop: CropSpec,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise ConfigurationError(f"frame directory {self.directory} does not exist")
        files = sorted(p for p in self.directory.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
        references = [p for p in files if p.stem == "reference"]
        self.files = references[:1] + [p for p in files if p.stem != "reference"]
        if not self.files:
            raise ConfigurationError(
                f"no frames ({', '.join(_IMAGE_SUFFIXES)}) in {self.directory}"
            )
        self.crop = crop
        self._mask = crop.mask()
        self._clock = clock
        self._next = 0

    @property
    def mask(self) -> np.ndarray:
        """``(N, N)`` bool: the pixels that see the gel."""
        return self._mask

    def seek(self, index: int) -> None:
        """Serve recorded frame ``index`` next (0 is the first: the reference, when present).

        A resumed run continues at frame ``presses_done + 1``, where the interrupted run stopped.
        """
        if not 0 <= index <= len(self.files):
            raise CameraError(f"{self.directory} has {len(self.files)} frames, not {index}")
        self._next = index

    def capture(self, *, after_s: float, timeout_s: float) -> Frame:
        """Return the next recorded frame (recorded frames are always "fresh")."""
        if self._next >= len(self.files):
            raise CameraError(
                f"no more recorded frames in {self.directory} ({len(self.files)} used)"
            )
        path = self.files[self._next]
        image = _read_image(path)
        n = self.crop.output_px
        if image.shape[:2] != (n, n):
            image = self.crop.apply(image)
        self._next += 1
        return Frame(image, max(self._clock(), after_s), self._next - 1, path.name)

    def close(self) -> None:
        """Nothing to release."""

    def describe(self) -> dict[str, Any]:
        """A JSON-able description for ``run.json``."""
        return {"kind": "directory", "directory": str(self.directory), "frames": len(self.files)}


class RosTopicSource:
    """Frames from a ROS 2 ``sensor_msgs/msg/Image`` topic (ROS is imported only here).

    Args:
        topic: The image topic.
        crop: The calibrated crop.
        flush_frames: Frames to drop after the machine reports it is at depth.
        clock: Monotonic clock, s.
    """

    def __init__(
        self,
        topic: str,
        crop: CropSpec,
        *,
        flush_frames: int = 1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        try:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
            from sensor_msgs.msg import Image
        except ImportError as error:
            raise CameraError(
                f"the ROS topic source needs ROS 2 (rclpy, sensor_msgs): {error}; "
                "source your ROS 2 setup before running palpate"
            ) from None
        self.topic, self.crop, self.flush_frames = topic, crop, flush_frames
        self._mask = crop.mask()
        self._clock = clock
        self._latest = LatestFrame(clock)
        if not rclpy.ok():
            rclpy.init()
        self._node = rclpy.create_node("palpate_camera")
        self._node.create_subscription(Image, topic, self._on_image, 2)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._executor.spin, name="ros-camera", daemon=True)
        self._thread.start()

    def _on_image(self, message: Any) -> None:
        try:
            self._latest.put(image_from_ros(message), self._clock())
        except DataError as error:
            self._latest.fail(error)

    @property
    def mask(self) -> np.ndarray:
        """``(N, N)`` bool: the pixels that see the gel."""
        return self._mask

    def capture(self, *, after_s: float, timeout_s: float) -> Frame:
        """Return the cropped frame received after ``after_s`` (plus ``flush_frames`` dropped)."""
        raw, stamp, index = self._latest.wait(
            after_s=after_s, skip=self.flush_frames, timeout_s=timeout_s
        )
        image = raw if raw.shape[:2] == (self.crop.output_px,) * 2 else self.crop.apply(raw)
        return Frame(image, stamp, index, f"ros:{self.topic}")

    def close(self) -> None:
        """Stop spinning and destroy the node."""
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        self._thread.join(timeout=2.0)

    def describe(self) -> dict[str, Any]:
        """A JSON-able description for ``run.json``."""
        return {"kind": "ros", "topic": self.topic, "crop": _crop_dict(self.crop)}


_ROS_ENCODINGS = {
    "mono8": (np.uint8, 1),
    "mono16": (np.uint16, 1),
    "bgr8": (np.uint8, 3),
    "rgb8": (np.uint8, 3),
    "bgra8": (np.uint8, 4),
    "rgba8": (np.uint8, 4),
    "32FC1": (np.float32, 1),
}


def image_from_ros(message: Any) -> np.ndarray:
    """Convert a ``sensor_msgs/Image`` to an array (BGR channel order for colour images).

    Raises:
        DataError: For an unsupported encoding or a message whose size does not add up.
    """
    encoding = message.encoding
    if encoding not in _ROS_ENCODINGS:
        raise DataError(f"unsupported ROS image encoding {encoding!r}")
    dtype, channels = _ROS_ENCODINGS[encoding]
    itemsize = np.dtype(dtype).itemsize
    row = message.width * channels * itemsize
    data = np.frombuffer(bytes(message.data), dtype=np.uint8)
    if message.step < row or data.size < message.step * message.height:
        raise DataError(
            f"ROS image of {data.size} bytes does not hold {message.height} rows of {row}"
        )
    rows = data[: message.step * message.height].reshape(message.height, message.step)[:, :row]
    image = rows.copy().view(dtype)
    if getattr(message, "is_bigendian", 0) and itemsize > 1:
        image = image.byteswap()
    image = image.reshape(message.height, message.width, channels)
    if encoding.startswith("rgb"):
        image = image[..., [2, 1, 0] + ([3] if channels == 4 else [])]
    return image[..., 0] if channels == 1 else image


def _read_image(path: Path) -> np.ndarray:
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise DataError(f"{path}: not a readable .npy image: {error}") from None
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataError(f"{path}: not a readable image")
    return image


def _crop_dict(crop: CropSpec) -> dict[str, Any]:
    return {
        "center_px": list(crop.center_px),
        "radius_px": crop.radius_px,
        "output_px": crop.output_px,
        "mask_radius_fraction": crop.mask_radius_fraction,
    }
