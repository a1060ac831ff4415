"""A recorded episode scored again with the site map: the classifier after each press, on the sites.

`site_series` refits nothing: the classifier is rebuilt at the theta each step recorded, from the
recorded observations, and `SiteMap` draws it against the run's own ground truth.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection
from pathlib import Path

from palpate.explore.episode import object_region
from palpate.explore.errors import DataError
from palpate.explore.method.metrics import (
    BeadGroups,
    average_precision,
    false_positive_area_mm2,
    iou,
)
from palpate.explore.method.observations import Observations
from palpate.explore.method.settings import EpisodeSettings
from palpate.explore.method.site_map import SiteMap
from palpate.explore.rig import Grid, ObjectRegion
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.results import StepRecord

__all__ = ["SITE_METRICS", "site_series"]

# The metrics `site_series` gives, named as the classifier map's are in an episode's series.
SITE_METRICS = ("iou_clusters", "recall_groups", "fp_area_mm2", "ap_clusters")


def site_series(run_dir: str | Path, full_at: Collection[int] = ()) -> dict[str, list[float]]:
    """The site map's metrics after every recorded press of a run (`SITE_METRICS`).

    Args:
        run_dir: A run directory with its ground truth and object region (a sweep's episode).
        full_at: Press counts at which AP is computed too (a sort of the map: NaN elsewhere);
            the last press always.

    Returns:
        Metric name -> value after press 1, 2, ..., like `EpisodeSummary.series`.

    Raises:
        DataError: The run has no ground truth or object region, or its records are malformed.
    """
    run = RunDirectory.open(run_dir)
    truth = run.read_truth()
    region = object_region(run.config.get("object_region"))
    if truth is None or region is None:
        raise DataError(f"{run.path}: a site map needs the run's ground truth and object region")
    settings = EpisodeSettings.from_json(run.config["settings"], save_images=False)
    records = [StepRecord.from_json(r) for r in run.read_steps().records]
    drawer = _site_map(region, truth.grid)
    groups = BeadGroups.of(truth)
    seen: list[Observations] = []
    series: dict[str, list[float]] = {name: [] for name in SITE_METRICS}
    for count, record in enumerate(records, start=1):
        seen.append(record.observations)
        points = Observations.concat(seen)
        params = dataclasses.replace(settings.gp, theta=record.theta, optimize=False)
        gp = params.build().fit(points.xy, points.labels)
        drawn = drawer.of(gp)
        series["iou_clusters"].append(iou(drawn, truth.clusters))
        series["recall_groups"].append(groups.recall(drawn))
        series["fp_area_mm2"].append(false_positive_area_mm2(drawn, truth.clusters, truth.grid))
        full = count in full_at or count == len(records)
        ap = average_precision(drawn, truth.clusters) if full else math.nan
        series["ap_clusters"].append(ap)
    return series


def _site_map(region: ObjectRegion, grid: Grid) -> SiteMap:
    """The `SiteMap` of a region and grid, built once for the episodes of a plate geometry."""
    key = (region.sites.tobytes(), region.radius_mm, grid.xs.tobytes(), grid.ys.tobytes())
    if key not in _SITE_MAPS:
        if len(_SITE_MAPS) >= 4:  # a sweep has one geometry; never let the memo grow
            _SITE_MAPS.clear()
        _SITE_MAPS[key] = SiteMap(region, grid)
    return _SITE_MAPS[key]


_SITE_MAPS: dict[tuple[bytes, float, bytes, bytes], SiteMap] = {}
