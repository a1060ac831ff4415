"""Recording an episode in its run directory as it happens, and picking a recorded one up again.

`RunRecorder` writes each touch before the classifier sees it and each step once it is measured;
on resume it replays the recorded presses into the episode instead of pressing them again.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.method.observations import Observations
from palpate.explore.method.perception import Perception
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.rig import GroundTruth, Resumption, Rig, Touch
from palpate.explore.runs.journal import ASKED_KEY, RunDirectory, check_compatible
from palpate.explore.runs.results import StepRecord

__all__ = ["CHECKED_KEYS", "ResumeGap", "RunRecorder"]

log = logging.getLogger(__name__)

# What a resumed run must share with the recorded one (besides the rig's identity).
CHECKED_KEYS = ("seed", "policy", "budget", "settings", "workspace")
_SAME_POINT_MM = 1e-6


class ResumeGap(DataError):
    """A press in the middle of a recorded run is missing or damaged, and presses follow it.

    The presses after it cannot be replayed without it (the episode's choices depend on every
    press before), so resuming would press them again; the run is only resumed when asked to.

    Attributes:
        run_dir: The run directory.
        missing: Index of the press missing or damaged.
        after: Indices of the presses recorded after it.
    """

    def __init__(self, run_dir: Path, missing: int, after: list[int]) -> None:
        self.run_dir, self.missing, self.after = run_dir, missing, after
        super().__init__(
            f"{run_dir}: press {missing} ({run_dir / 'touches' / f'{missing:05d}.npz'}) is "
            f"missing or damaged, and {len(after)} recorded presses follow it "
            f"({after[0]}-{after[-1]}); they cannot be replayed without it and would be pressed "
            "again, minutes on a live rig; nothing was changed (resume with repress=True to "
            "press them again; their files are then kept aside)"
        )


class RunRecorder:
    """An episode's run directory: records each press and step, replays them on resume.

    Args:
        run: The run directory.
        stored: Valid step records already in ``steps.jsonl`` (resume), in press order.
        replay: Presses recorded in ``touches/`` that the episode replays before pressing.
        save_images: Store each press's depth image.
    """

    def __init__(
        self,
        run: RunDirectory,
        stored: list[StepRecord],
        replay: int,
        save_images: bool,
    ) -> None:
        self.run, self.stored, self.replay, self.save_images = run, stored, replay, save_images

    @classmethod
    def open(
        cls,
        run: RunDirectory,
        config: Mapping[str, Any],
        resume: bool,
        save_images: bool,
        repress: bool = False,
    ) -> RunRecorder:
        """Create the run directory, or reopen it to resume (checking it belongs to ``config``).

        Args:
            run: The run directory (opened by the caller, shared with the episode's observers).
            config: What the episode runs with (``run.json``).
            resume: Reopen the run recorded there.
            save_images: Store each press's depth image.
            repress: When a press in the middle is missing or damaged, set the presses after
                it aside (kept in ``touches/``) and press them again.

        Raises:
            ResumeGap: A press in the middle is missing or damaged and ``repress`` is not set.
        """
        if not resume:
            return cls(run.start(config), [], 0, save_images)
        run.load()
        check_compatible(_comparable(run.config), _comparable(config), "run")
        run.remove_temporaries()
        stored_identity = run.config.get("rig", {}).get("identity")
        if stored_identity is not None:
            check_compatible(stored_identity, config["rig"].get("identity", {}), "rig.identity")
        steps = run.read_steps()
        if steps.damaged_line is not None:
            log.warning(
                "%s:%d: %s; keeping the %d records before it",
                run.steps_path,
                steps.damaged_line,
                steps.reason,
                len(steps.records),
            )
        replay = run.readable_touches(images=bool(run.stores_images()))
        if after := run.touches_after(replay):
            if not repress:
                raise ResumeGap(run.path, replay, after)
            run.set_aside_touches(after)
        stored = steps.records[:replay]
        kept, why = run.consistent_steps(stored)
        if kept < len(stored):
            # A record of another run or press (a copied steps.jsonl): its metrics would be
            # taken as this run's. The presses are replayed and these records measured anew.
            log.warning("%s; keeping the %d records before it", why, kept)
            stored = stored[:kept]
        run.rewrite_steps(stored)
        log.info("resuming %s: replaying %d recorded presses", run.path, replay)
        return cls(run, [StepRecord.from_json(r) for r in stored], replay, save_images)

    def begin(self, rig: Rig, truth: GroundTruth | None, resume: bool) -> None:
        """Store the ground truth and the rig's artifacts; on resume, hand the rig its place."""
        if truth is not None:
            self.run.write_truth(truth)
        if resume and self.run.has_artifacts():
            rig.resume(Resumption(self.replay, self.run.read_artifacts()))
            return
        if resume:
            rig.resume(Resumption(self.replay))
        artifacts = rig.artifacts()
        if artifacts:
            self.run.write_artifacts(dict(artifacts))

    def touch(self, index: int, touch: Touch, perception: Perception) -> None:
        """Record press ``index`` (synced to disk before the classifier sees it)."""
        self.run.write_touch(index, touch, perception, self.save_images)

    def step(self, record: StepRecord) -> None:
        """Append a measured step to ``steps.jsonl``."""
        self.run.append_step(record.to_json())

    def replays(self, index: int) -> bool:
        """Whether press ``index`` is replayed from the run directory."""
        return index < self.replay

    def recorded(
        self, index: int, x: float, y: float
    ) -> tuple[Observations, np.ndarray, StepRecord | None]:
        """Recorded press ``index``: its observations, point cloud and step record (if stored).

        Raises:
            DataError: The press was recorded elsewhere than (x, y), where the episode chose it.
        """
        recorded = self.run.read_touch(index, images=False)
        # A rig that answers near the point asked (a replay rig) notes where it was asked.
        asked_x, asked_y = recorded.meta.get(ASKED_KEY, (recorded.x, recorded.y))
        if math.hypot(asked_x - x, asked_y - y) > _SAME_POINT_MM:
            raise DataError(
                f"{self.run.touch_path(index)}: recorded press at ({asked_x:.3f}, "
                f"{asked_y:.3f}) mm, but this episode chooses ({x:.3f}, {y:.3f}); the run "
                "directory does not belong to this configuration"
            )
        record = self.stored[index] if index < len(self.stored) else None
        return recorded.observations, recorded.cloud, record


def _comparable(config: Mapping[str, Any]) -> dict[str, Any]:
    """The checked part of a run's configuration, with the fields added since it was recorded.

    A run recorded before a setting existed ran with that setting's default, and a policy
    recorded before methods were named is the paper's method or baseline.
    """
    out: dict[str, Any] = {k: config.get(k) for k in CHECKED_KEYS}
    try:
        out["budget"] = Budget.from_json(out["budget"]).to_json()
        out["settings"] = EpisodeSettings.from_json(out["settings"]).to_json()
    except (ConfigurationError, TypeError) as error:
        raise DataError(f"unreadable budget or settings in run.json ({error})") from None
    policy = dict(out["policy"] or {})
    if "method" not in policy and policy.get("class") in _LEGACY_METHODS:
        policy["method"] = _LEGACY_METHODS[policy["class"]]
    out["policy"] = policy
    return out


_LEGACY_METHODS = {"ProposedPolicy": "proposed", "RandomPolicy": "random"}


def require_run_dir(run_dir: str | os.PathLike[str] | RunDirectory | None, resume: bool) -> None:
    """Refuse ``resume`` without a run directory."""
    if resume and run_dir is None:
        raise ConfigurationError("resume needs the run directory to resume")
