"""Synthetic photos of the plate with its beads (and the tag cards): the test bed of `sim.photo`.

A top view drawn in the plate's frame, seen through a random camera (perspective), then blurred,
lit unevenly and made noisy, as a phone photo of the rig would be; reproducible from a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from palpate.sim.plate import BeadConfiguration
from palpate.sim.tags import TagLayout, draw_card

__all__ = ["PhotoConditions", "RenderedPhoto", "render_photo", "scene_view"]

_PX_PER_MM = 6.0
_SCENE_MM = (-90.0, 390.0, -45.0, 135.0)  # x0, x1, y0, y1: the bed around plate and cards
_BED = (70, 78, 82)
_PLATE = (214, 218, 222)
_HOLE = (38, 40, 44)
_BEAD = (36, 34, 190)  # quartz dyed red, BGR


@dataclass(frozen=True)
class PhotoConditions:
    """How a synthetic photo is taken.

    Attributes:
        size_px: (width, height) of the photo.
        tags: Which tags' cards lie beside the plate (indices into the layout: 0, 1).
        tilt: Perspective strength: corners of the view move by up to this fraction.
        turn_deg: Largest turn of the camera about its axis, degrees.
        blur_px: Gaussian blur, px (sigma).
        light: Range of the uneven light's factor, (darkest, brightest).
        noise: Standard deviation of the sensor noise, grey levels.
        jpeg_quality: JPEG quality the photo goes through (0: none).
    """

    size_px: tuple[int, int] = (1600, 1200)
    tags: tuple[int, ...] = (0, 1)
    tilt: float = 0.08
    turn_deg: float = 8.0
    blur_px: float = 1.0
    light: tuple[float, float] = (0.55, 1.15)
    noise: float = 4.0
    jpeg_quality: int = 90


@dataclass(frozen=True, eq=False)
class RenderedPhoto:
    """A synthetic photo and what it shows.

    Attributes:
        image: BGR uint8 photo.
        configuration: The beads on the plate.
        plate_to_photo: 3 x 3 homography from workspace mm to photo pixels.
    """

    image: np.ndarray
    configuration: BeadConfiguration
    plate_to_photo: np.ndarray


def scene_view(
    configuration: BeadConfiguration | None,
    layout: TagLayout,
    tags: tuple[int, ...],
    rng: np.random.Generator,
) -> np.ndarray:
    """The bed, the plate, its holes and beads, and the tag cards, from straight above (BGR).

    ``configuration=None`` draws the bed and the cards without the plate. The drawing spans
    ``_SCENE_MM`` at 6 px/mm, row 0 at the largest y.
    """
    x0, x1, y0, y1 = _SCENE_MM
    k = _PX_PER_MM
    width, height = round((x1 - x0) * k), round((y1 - y0) * k)
    texture = cv2.GaussianBlur(rng.normal(0, 12, (height, width)).astype(np.float32), (0, 0), 3)
    scene = np.clip(np.array(_BED, np.float32) + texture[..., None], 0, 255).astype(np.uint8)
    u0, v0 = -x0 * k, y1 * k
    plate = layout.plate

    def px(x: float, y: float) -> tuple[int, int]:
        return round((u0 + x * k) * 16), round((v0 - y * k) * 16)

    if configuration is not None:
        cv2.rectangle(
            scene, px(0, plate.height_mm), px(plate.width_mm, 0), _PLATE, -1, cv2.LINE_AA, 4
        )
        rows, cols = np.meshgrid(np.arange(plate.rows), np.arange(plate.cols), indexing="ij")
        for x, y in plate.hole_centres_mm(rows.ravel(), cols.ravel()):
            cv2.circle(
                scene, px(x, y), round(plate.hole_radius_mm * k * 16), _HOLE, -1, cv2.LINE_AA, 4
            )
        for x, y in configuration.centres_mm(plate):
            _bead(scene, px(x, y), plate.bead_radius_mm * k)
    for index in tags:
        draw_card(scene, layout, index, (u0, v0, k), labels=False)
    return scene


def _bead(scene: np.ndarray, centre: tuple[int, int], radius_px: float) -> None:
    """A red sphere from above: darker at its rim, a highlight up and left."""
    cv2.circle(scene, centre, round(radius_px * 16), (24, 22, 120), -1, cv2.LINE_AA, 4)
    cv2.circle(scene, centre, round(radius_px * 0.8 * 16), _BEAD, -1, cv2.LINE_AA, 4)
    highlight = (centre[0] - round(radius_px * 0.3 * 16), centre[1] - round(radius_px * 0.3 * 16))
    cv2.circle(scene, highlight, round(radius_px * 0.22 * 16), (150, 150, 235), -1, cv2.LINE_AA, 4)


def render_photo(
    configuration: BeadConfiguration | None,
    rng: np.random.Generator | int,
    conditions: PhotoConditions | None = None,
    layout: TagLayout | None = None,
) -> RenderedPhoto:
    """A photo of ``configuration`` (``None``: the bed and cards, no plate) under ``conditions``.

    The camera looks down at the plate and its cards from a random pose: they fill most of the
    frame, turned by up to ``turn_deg`` and in perspective by up to ``tilt``.
    """
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    conditions = conditions or PhotoConditions()
    layout = layout or TagLayout()
    scene = scene_view(configuration, layout, conditions.tags, rng)
    to_photo = _camera(layout, conditions, rng)
    x0, _, _, y1 = _SCENE_MM
    k = _PX_PER_MM
    scene_to_plate = np.array([[1 / k, 0, x0], [0, -1 / k, y1], [0, 0, 1]])
    width, height = conditions.size_px
    photo = cv2.warpPerspective(
        scene, to_photo @ scene_to_plate, (width, height), flags=cv2.INTER_AREA, borderValue=_BED
    )
    photo = _expose(photo, conditions, rng)
    shown = configuration if configuration is not None else BeadConfiguration.empty(layout.plate)
    return RenderedPhoto(photo, shown, to_photo)


def _camera(layout: TagLayout, c: PhotoConditions, rng: np.random.Generator) -> np.ndarray:
    """Workspace mm -> photo px: the plate and cards fitted into the frame, turned, tilted."""
    plate = layout.plate
    x0, x1 = -layout.card_mm, plate.width_mm + layout.card_mm
    y0, y1 = 0.0, plate.height_mm
    corners = np.array([(x0, y1), (x1, y1), (x1, y0), (x0, y0)], np.float32)
    width, height = c.size_px
    margin = 0.08
    span = np.array([width, height]) * (1 - 2 * margin)
    scale = min(span[0] / (x1 - x0), span[1] / (y1 - y0)) * rng.uniform(0.8, 1.0)
    centre = np.array([width, height]) / 2 + rng.uniform(-0.03, 0.03, 2) * [width, height]
    angle = np.radians(rng.uniform(-c.turn_deg, c.turn_deg))
    rotation = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    mid = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    flat = (corners - mid) * [scale, -scale]  # image rows grow towards -y
    target = flat @ rotation.T + centre
    target += rng.uniform(-c.tilt, c.tilt, (4, 2)) * (x1 - x0) * scale * 0.5 * np.array([1, 0.6])
    return cv2.getPerspectiveTransform(corners, target.astype(np.float32)).astype(float)


def _expose(photo: np.ndarray, c: PhotoConditions, rng: np.random.Generator) -> np.ndarray:
    """Blur, uneven light, noise and JPEG, in that order (lens, scene, sensor, file)."""
    image: np.ndarray = photo.astype(np.float32)
    if c.blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), c.blur_px)
    height, width = image.shape[:2]
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    direction = rng.uniform(-1, 1, 2)
    ramp = (u / width - 0.5) * direction[0] + (v / height - 0.5) * direction[1]
    spot = np.exp(
        -(((u - rng.uniform(0, width)) / width) ** 2 + ((v - rng.uniform(0, height)) / height) ** 2)
        * 4
    )
    field = ramp + 0.6 * spot
    field = (field - field.min()) / max(float(np.ptp(field)), 1e-6)
    low, high = c.light
    image *= (low + (high - low) * field)[..., None]
    image += rng.normal(0, c.noise, image.shape).astype(np.float32)
    photo = np.clip(image, 0, 255).astype(np.uint8)
    if c.jpeg_quality:
        _, data = cv2.imencode(".jpg", photo, [cv2.IMWRITE_JPEG_QUALITY, c.jpeg_quality])
        decoded = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if decoded is None:  # OpenCV's own JPEG, decoded at once: only a broken OpenCV fails
            raise RuntimeError("OpenCV could not decode the JPEG it had just encoded")
        photo = np.asarray(decoded)
    return photo
