"""The live view: an episode streamed to a Rerun viewer (spawned or connected) or an .rrd file.

`Viewer` opens the sink named on the command line; `LiveView` is the episode observer that logs
each press (sensor, clusters, plate, maps, candidates, GP, metrics, topography, ground truth).
Rerun is imported only here, and only when a viewer is opened (the optional extra ``[viz]``).
"""

from __future__ import annotations

import logging
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from palpate.explore.errors import ConfigurationError, StorageError
from palpate.explore.method.gp import probit_average
from palpate.explore.method.policies import Phase, PlanningState

if TYPE_CHECKING:
    import rerun

    from palpate.explore.episode import Episode, Step

__all__ = ["INSTALL_HINT", "TIMELINE", "LiveView", "Viewer", "open_viewer"]

log = logging.getLogger(__name__)

INSTALL_HINT = "the live view needs Rerun: pip install 'palpate[viz]' (or pip install rerun-sdk)"
TIMELINE = "press"
SPAWN = "spawn"
# Depth images go to Rerun as 16-bit PNG in 0.01 mm: lossless for viewing and about 5x smaller
# than float32 (the run directory keeps the exact images).
_DEPTH_UNITS_PER_MM = 100.0
_DEPTH_UNITS_PER_M = 1000.0 * _DEPTH_UNITS_PER_MM
_MAP_LEVELS = 65535.0
# The figures' press colours (figure_maps.py) and colour maps (cividis p, viridis variance).
_PHASES = ("prior", "exploration", "mapping")
_PHASE_RGB = {"prior": (255, 255, 255), "exploration": (230, 159, 0), "mapping": (86, 180, 233)}
_CHOSEN_RGB = (213, 94, 0)
_PROBABILITY_MAP, _VARIANCE_MAP = cv2.COLORMAP_CIVIDIS, cv2.COLORMAP_VIRIDIS
_VARIANCE_DECADES_FLOOR = 1e-5  # the variance image spans prior variance x [1e-5, 1]
_LIFT_MM = 0.5  # presses drawn just above the truth mask, so it does not hide them


def _rerun() -> Any:
    try:
        import rerun
    except ImportError:
        raise ConfigurationError(INSTALL_HINT) from None
    return rerun


def _refuse_without_display() -> None:
    """On Linux a spawned viewer needs a display; without one it fails after the run started.

    Rerun's viewer then prints a winit error and the process keeps running, so refuse first.
    """
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise ConfigurationError(
            "no display to spawn a Rerun viewer on (neither DISPLAY nor WAYLAND_DISPLAY is set): "
            "write a recording instead (--view FILE.rrd; palpate view RUN --to FILE.rrd) or "
            "stream to a viewer elsewhere (rerun+http://HOST:9876/proxy)"
        )


class Viewer:
    """One Rerun recording: a spawned viewer, a viewer at a URL, or an .rrd file.

    Args:
        target: ``spawn`` (or empty), a ``rerun+http://...`` URL, or a path ending in ``.rrd``.
        name: The recording's application id, shown in the viewer.

    Raises:
        ConfigurationError: Rerun is not installed, or ``target`` is none of the above.
    """

    def __init__(self, target: str, name: str = "palpate") -> None:
        rr = _rerun()
        self.rr = rr
        self.target = target or SPAWN
        # Rerun takes an application id as an entry name: a "/" (a run directory's path) made
        # it warn and rename the id with a hash of its own.
        self.application_id = re.sub(r"[^\w .-]", "-", name)
        self.stream: rerun.RecordingStream = rr.RecordingStream(self.application_id)
        self.labels: list[str] = []
        if self.target == SPAWN:
            _refuse_without_display()
            self.stream.spawn()
        elif self.target.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            self.stream.connect_grpc(self.target)
        elif self.target.endswith(".rrd"):
            self._save(Path(self.target))
        else:
            raise ConfigurationError(
                f"--view takes nothing (spawn a viewer), a rerun+http://HOST:PORT/proxy URL or a "
                f"FILE.rrd, got {target!r}"
            )

    def _save(self, path: Path) -> None:
        """Record into ``path`` (an .rrd file), refusing in one line where it cannot be written."""
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.stream.save(str(path))
        except (OSError, RuntimeError) as error:  # Rerun's own "Failed to create file"
            raise StorageError(f"cannot write the recording {path}: {error}") from None

    def episode(
        self, label: str, metric_step_mm: float = 0.5, topography_every: int = 8
    ) -> LiveView:
        """An observer that logs one episode under the entity ``label`` (see `LiveView`).

        The viewer's layout is sent again with a tab for this episode beside the others.
        """
        view = LiveView(self, label, metric_step_mm, topography_every)
        if view.root not in self.labels:
            self.labels.append(view.root)
            self.stream.send_blueprint(blueprint(self.labels), make_active=True, make_default=True)
        return view

    def close(self) -> None:
        """Flush everything logged and close the sink (an .rrd file is complete after this)."""
        self.stream.flush()
        self.stream.disconnect()


def open_viewer(target: str | None, name: str = "palpate") -> Viewer | None:
    """The viewer of a ``--view`` option: None when the option was not given."""
    return None if target is None else Viewer(target, name)


def blueprint(labels: Sequence[str]) -> Any:
    """The viewer's layout: per episode a tab with the sensor, the maps, the plate and curves."""
    rrb = _rerun().blueprint
    tabs = [_episode_layout(rrb, label) for label in labels]
    root = tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs)
    return rrb.Blueprint(root, collapse_panels=False)


def _episode_layout(rrb: Any, label: str) -> Any:
    """One episode: sensor and log | probability, variance | the plate in mm and the curves."""
    root = f"/{label}"
    curves = [
        rrb.TimeSeriesView(
            origin=f"{root}/metrics",
            contents=[f"{root}/metrics/{name}" for name in names],
            name=title,
        )
        for title, names in _CURVES
    ]
    curves.append(rrb.TimeSeriesView(origin=f"{root}/gp", name="GP theta"))
    return rrb.Horizontal(
        rrb.Vertical(
            rrb.Spatial2DView(origin=f"{root}/sensor", name=f"{label}: sensor"),
            rrb.TextLogView(origin=f"{root}/log", name="presses"),
            row_shares=[3, 1],
        ),
        rrb.Vertical(
            rrb.Spatial2DView(origin=f"{root}/maps/probability", name="probability p"),
            rrb.Spatial2DView(origin=f"{root}/maps/variance", name="latent variance (log)"),
        ),
        rrb.Vertical(
            rrb.Spatial3DView(origin=f"{root}/workspace", name="plate, mm (presses by phase)"),
            rrb.Tabs(*curves),
        ),
        column_shares=[1, 2, 2],
        name=label,
    )


# The curves, grouped by scale (one plot of AP beside mm^2 would flatten the AP to a line).
_CURVES = (
    ("finding the beads", ("ap_clusters", "iou_clusters", "recall_groups")),
    ("cross-entropy", ("ce_clusters", "ce_beads", "null_ce_clusters")),
    ("variance", ("var_max", "var_mean")),
    ("height MSE, mm^2", ("mse_height",)),
    ("false positives, mm^2", ("fp_area_mm2",)),
)


class LiveView:
    """Logs an episode press by press under one entity (an episode observer).

    Entities under ``LABEL/`` on the ``press`` timeline (presses done):

    - ``sensor/depth``, ``sensor/deformation``: the depth image and its thresholded deformation
      (mm, as 16-bit PNG in 0.01 mm), ``sensor/deformation/clusters`` and ``.../hulls``: the
      detected clusters' centroids and convex hulls (pixels);
    - ``maps/probability``, ``maps/variance``: the maps as images (+y up) in the figures'
      colour maps (cividis over [0, 1]; viridis over five decades of the prior variance);
    - ``workspace/...`` in mm in the plate's frame (origin at the plate's corner, z up):
      ``outline`` (the workspace), ``truth`` (the clusters mask, when known), ``presses`` (all
      so far, coloured and labelled by phase), ``chosen`` (this press), ``candidates`` (those
      left for the next press, coloured by its objective), ``proposal`` (the top candidates
      shown to an operator), ``topography/fused`` (the fused height map, every
      ``topography_every`` presses and at the last) and ``topography/truth``;
    - ``gp/theta_length_mm``, ``gp/theta_amplitude``, ``metrics/NAME``: curves over the presses;
      ``log``: one line per press.

    The `Viewer` sends the layout (`blueprint`) that arranges these.

    Args:
        viewer: The recording.
        label: The episode's entity (a policy name, ``rig``, a sweep key).
        metric_step_mm: The episode's metric grid step (``EpisodeSettings.metric_step_mm``), mm.
        topography_every: Presses between point clouds of the fused topography.
    """

    def __init__(
        self,
        viewer: Viewer,
        label: str,
        metric_step_mm: float = 0.5,
        topography_every: int = 8,
    ) -> None:
        self.rr, self.stream = viewer.rr, viewer.stream
        self.root = label.strip("/")
        self.metric_step_mm = float(metric_step_mm)
        self.topography_every = max(1, int(topography_every))
        self._static_done = False

    def path(self, *parts: str) -> str:
        """The entity path of ``parts`` under this episode."""
        return "/".join([self.root, *parts])

    def observe(self, episode: Episode, step: Step) -> None:
        """Log the press ``step`` and the state ``episode`` holds after it."""
        if not self._static_done:
            self._log_static(episode)
        count = len(episode.presses)
        self.stream.set_time(TIMELINE, sequence=count)
        record = step.record
        if step.touch is not None and step.perception is not None:
            self._log_sensor(step)
        self._log_plate(episode, (record.x, record.y))
        self._log_maps(episode)
        rr = self.rr
        self.stream.log(self.path("gp", "theta_length_mm"), rr.Scalars(record.theta[0]))
        self.stream.log(self.path("gp", "theta_amplitude"), rr.Scalars(record.theta[1]))
        for name, value in (record.metrics or {}).items():
            self.stream.log(self.path("metrics", name), rr.Scalars(float(value)))
        if count % self.topography_every == 0 or episode.state is None:
            self._log_topography(episode)
        clusters = record.observations.felt
        self.stream.log(
            self.path("log"),
            rr.TextLog(
                f"press {record.index}: {record.phase} at ({record.x:.2f}, {record.y:.2f}) mm, "
                f"{clusters} cluster(s), theta ({record.theta[0]:.1f} mm, {record.theta[1]:.2f})"
            ),
        )

    def proposal(self, state: PlanningState, points: Sequence[tuple[float, float]]) -> None:
        """Show the candidates offered to an operator before press ``state.step``, numbered."""
        self.stream.set_time(TIMELINE, sequence=state.step)
        mm = _on_plate(np.array(points).reshape(-1, 2), _LIFT_MM)
        self.stream.log(
            self.path("workspace", "proposal"),
            self.rr.Points3D(
                mm,
                radii=2.0,
                colors=[_CHOSEN_RGB] * len(mm),
                labels=[str(i + 1) for i in range(len(mm))],
                show_labels=True,
            ),
        )

    # ------------------------------------------------------------------ parts

    def _log_static(self, episode: Episode) -> None:
        rr, workspace = self.rr, episode.workspace
        frame = self.path("workspace")
        self.stream.log(frame, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.stream.log(frame, _phase_classes(rr), static=True)
        x0, x1, y0, y1 = workspace.x_min, workspace.x_max, workspace.y_min, workspace.y_max
        outline = [[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]]
        self.stream.log(
            self.path("workspace", "outline"),
            rr.LineStrips3D([outline], colors=[(200, 200, 200)], labels=["workspace, mm"]),
            static=True,
        )
        truth = episode.truth
        if truth is not None:
            grid = episode.grid
            iy, ix = np.nonzero(truth.clusters)
            cells = np.column_stack([grid.xs[ix], grid.ys[iy]])
            self.stream.log(
                self.path("workspace", "truth"),
                rr.Points3D(_on_plate(cells), radii=0.25, colors=[(90, 90, 90)]),
                static=True,
            )
            iy, ix = np.nonzero(truth.height)
            heights = truth.height[iy, ix]
            points = np.column_stack([grid.xs[ix], grid.ys[iy], heights]).astype(np.float32)
            self.stream.log(
                self.path("workspace", "topography", "truth"),
                rr.Points3D(points, radii=0.2, colors=[(120, 120, 120)]),
                static=True,
            )
        self._static_done = True

    def _log_sensor(self, step: Step) -> None:
        assert step.touch is not None and step.perception is not None
        rr, touch, perception = self.rr, step.touch, step.perception
        for name, image in (("depth", touch.depth), ("deformation", perception.deformation)):
            self.stream.log(
                self.path("sensor", name),
                rr.EncodedDepthImage(
                    _png16(image * _DEPTH_UNITS_PER_MM),
                    media_type="image/png",
                    meter=_DEPTH_UNITS_PER_M,
                ),
            )
        centres = [(c.u, c.v) for c in perception.clusters]
        hulls = [np.vstack([c.hull, c.hull[:1]]) for c in perception.clusters]
        self.stream.log(
            self.path("sensor", "deformation", "clusters"),
            rr.Points2D(np.array(centres).reshape(-1, 2), radii=6.0, colors=[_CHOSEN_RGB]),
        )
        self.stream.log(self.path("sensor", "deformation", "hulls"), rr.LineStrips2D(hulls))

    def _log_plate(self, episode: Episode, chosen: tuple[float, float]) -> None:
        rr = self.rr
        phases = [record.phase for record in episode.records]
        self.stream.log(
            self.path("workspace", "presses"),
            rr.Points3D(
                _on_plate(np.array(episode.presses).reshape(-1, 2), _LIFT_MM),
                radii=1.5,
                class_ids=[_PHASES.index(p) if p in _PHASES else len(_PHASES) for p in phases],
            ),
        )
        self.stream.log(
            self.path("workspace", "chosen"),
            rr.Points3D(
                _on_plate(np.array([chosen]), 2 * _LIFT_MM),
                radii=3.0,
                colors=[_CHOSEN_RGB],
                labels=[phases[-1]],
                show_labels=True,
            ),
        )
        state = episode.state
        if state is None:
            self.stream.log(self.path("workspace", "candidates"), rr.Clear(recursive=False))
            return
        available = state.candidates.available
        mean, var = state.latent_on_candidates()
        objective = var / max(float(var.max()), 1e-12)
        if state.phase is Phase.MAPPING:
            objective = probit_average(mean, var)
        iy, ix = np.nonzero(available)
        cgrid = state.candidates.grid
        points = np.column_stack([cgrid.xs[ix], cgrid.ys[iy]])
        colours = _colours(np.clip(objective[iy, ix], 0, 1), cv2.COLORMAP_VIRIDIS)
        self.stream.log(
            self.path("workspace", "candidates"),
            rr.Points3D(_on_plate(points), radii=0.6, colors=colours),
        )

    def _log_maps(self, episode: Episode) -> None:
        probability, variance = episode.maps()
        prior_variance = max(episode.gp.theta[1] ** 2, 1e-12)
        self.stream.log(
            self.path("maps", "probability"),
            self.rr.Image(_coloured(np.flipud(probability), _PROBABILITY_MAP)),
        )
        # The figures' log scale: the variance falls by orders of magnitude as presses come.
        floor = prior_variance * _VARIANCE_DECADES_FLOOR
        scaled = np.log(np.clip(variance, floor, prior_variance) / floor) / np.log(
            1 / _VARIANCE_DECADES_FLOOR
        )
        self.stream.log(
            self.path("maps", "variance"),
            self.rr.Image(_coloured(np.flipud(scaled), _VARIANCE_MAP)),
        )

    def _log_topography(self, episode: Episode) -> None:
        points = episode.height.points().astype(np.float32)
        heights = points[:, 2] if len(points) else np.zeros(0, np.float32)
        top = max(float(heights.max()) if heights.size else 0.0, 1e-6)
        colours = _colours(np.clip(heights / top, 0, 1), cv2.COLORMAP_VIRIDIS)
        self.stream.log(
            self.path("workspace", "topography", "fused"),
            self.rr.Points3D(points, radii=0.25, colors=colours.reshape(-1, 3)),
        )


def _phase_classes(rr: Any) -> Any:
    """The presses' classes: one per phase, in the figures' colours and names."""
    infos = [
        rr.AnnotationInfo(id=i, label=f"{phase} press", color=_PHASE_RGB[phase])
        for i, phase in enumerate(_PHASES)
    ]
    infos.append(rr.AnnotationInfo(id=len(_PHASES), label="press", color=(255, 255, 255)))
    return rr.AnnotationContext(infos)


def _on_plate(points_mm: np.ndarray, z_mm: float = 0.0) -> np.ndarray:
    """``(k, 2)`` workspace points (mm) as ``(k, 3)`` points at height ``z_mm`` over the plate."""
    points = np.asarray(points_mm, dtype=np.float32).reshape(-1, 2)
    return np.column_stack([points, np.full(len(points), z_mm, np.float32)])


def _colours(values: np.ndarray, colormap: int) -> np.ndarray:
    """``(k, 3)`` RGB of values in [0, 1] under an OpenCV colour map."""
    levels = np.rint(255 * np.asarray(values, dtype=float)).astype(np.uint8).reshape(-1, 1)
    coloured = np.asarray(cv2.applyColorMap(levels, colormap), dtype=np.uint8)
    return coloured[:, 0, ::-1].reshape(-1, 3)


def _coloured(values: np.ndarray, colormap: int) -> np.ndarray:
    """An RGB image of a map with values in [0, 1] under an OpenCV colour map."""
    levels = np.rint(255 * np.clip(np.nan_to_num(values), 0, 1)).astype(np.uint8)
    return np.ascontiguousarray(cv2.applyColorMap(levels, colormap)[:, :, ::-1])


def _png16(units: np.ndarray) -> bytes:
    """An image of non-negative values as a 16-bit PNG, rounded and clipped to 16 bits."""
    levels = np.clip(np.rint(units), 0, _MAP_LEVELS).astype(np.uint16)
    ok, encoded = cv2.imencode(".png", levels)
    if not ok:  # OpenCV reports failure by a flag, not an exception
        raise ValueError(f"OpenCV could not encode a {units.shape} image as PNG")
    return encoded.tobytes()
