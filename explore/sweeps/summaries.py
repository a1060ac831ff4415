"""What a sweep keeps of each episode: its spec, its summary, and the summaries of a sweep.

A spec carries a digest of what its result depends on (its plate included), checked on reruns.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from palpate.explore.errors import DataError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.rig import Rig
from palpate.explore.runs.journal import to_json
from palpate.explore.runs.results import EpisodeResult

__all__ = [
    "SERIES",
    "STAGES",
    "EpisodeSpec",
    "EpisodeSummary",
    "RigFactory",
    "SweepResult",
]

# The no-information references (``null_...``) are measured at the checkpoints only.
_REFERENCED = ("ce_clusters", "iou_clusters", "ap_clusters", "brier_clusters", "fp_area_mm2")
SERIES = (
    "ce_clusters",
    "ce_beads",
    "iou_clusters",
    "iou_beads",
    "var_max",
    "var_mean",
    "mse_height",
    "travel_mm",
    "rig_time_s",
    "ap_clusters",
    "ap_beads",
    "brier_clusters",
    "ece_clusters",
    "fp_area_mm2",
    "recall_groups",
    "felt_groups",
    *(f"null_{name}" for name in (*_REFERENCED, "recall_groups")),
)
STAGES = ("press_s", "perceive_s", "fit_s", "plan_s", "metrics_s")
# Names of an episode's identity parts, as a user would call them in a message.
IDENTITY_NAMES = {
    "plate": "plate",
    "policy": "policy options",
    "seed": "seed",
    "budget": "budget",
    "settings": "settings",
}


def _digest(value: Any) -> str:
    return hashlib.sha256(to_json(value).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a sweep, self-contained so that any worker can run it.

    Attributes:
        configuration: The configuration's name.
        plate: The configuration as plate-file text (so workers need no files).
        policy: The policy.
        seed: Seeds the episode and the rig.
        budget: Presses per phase.
        settings: Episode settings.
    """

    configuration: str
    plate: str
    policy: PolicySpec
    seed: int
    budget: Budget
    settings: EpisodeSettings

    @property
    def key(self) -> str:
        """``configuration/policy/sSEED``, also the episode's path inside the sweep."""
        return f"{self.configuration}/{self.policy.key}/s{self.seed}"

    def to_json(self) -> dict[str, Any]:
        """A JSON form: a run directory's ``origin.json`` keeps one (`run` and `rig` both)."""
        return {
            "configuration": self.configuration,
            "plate": self.plate,
            "policy": asdict(self.policy),
            "seed": self.seed,
            "budget": self.budget.to_json(),
            "settings": self.settings.to_json(),
        }

    @classmethod
    def from_json(
        cls, value: Mapping[str, Any], save_images: bool = True, where: str = "an episode spec"
    ) -> EpisodeSpec:
        """Read a spec written by `to_json` (``save_images`` is not part of it).

        Raises:
            DataError: A part is missing or unreadable (``where`` names the record).
        """
        try:
            return cls(
                str(value["configuration"]),
                str(value["plate"]),
                PolicySpec(**value["policy"]),
                int(value["seed"]),
                Budget.from_json(value["budget"]),
                EpisodeSettings.from_json(value["settings"], save_images),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise DataError(f"{where}: unreadable episode ({error!r})") from None

    def identity(self) -> dict[str, str]:
        """A digest of each part the episode's result depends on (checked when a sweep reruns).

        The plate's text is part of it: a plate file edited between two runs of a sweep gives
        its episodes another identity.
        """
        parts = {
            "plate": self.plate,
            "policy": asdict(self.policy),
            "seed": self.seed,
            "budget": self.budget.to_json(),
            "settings": self.settings.to_json(),
        }
        return {name: _digest(value) for name, value in parts.items()}


RigFactory = Callable[[EpisodeSpec], Rig]


@dataclass(frozen=True)
class EpisodeSummary:
    """What a sweep keeps of one finished episode.

    Attributes:
        key: The episode's key.
        configuration: Configuration name.
        policy: Policy key.
        seed: Seed.
        phases: Phase of every press.
        series: Metric name -> value after every press (NaN where not measured).
        baseline_ce: Cross-entropy of the base-rate map per mask.
        timing: Total seconds per stage (press, perceive, fit, plan, metrics).
        wall_s: Wall time of the episode, s.
        groups: Bead groups on the plate.
        first_felt: Index of the press that first felt each group, in the order of the groups'
            numbers (None where none did).
        identity: `EpisodeSpec.identity` of the episode that ran (empty outside sweeps and in
            sweeps recorded before it was kept).
    """

    key: str
    configuration: str
    policy: str
    seed: int
    phases: list[str]
    series: dict[str, list[float]]
    baseline_ce: dict[str, float] | None
    timing: dict[str, float]
    wall_s: float
    groups: int = 0
    first_felt: list[int | None] = field(default_factory=list)
    identity: dict[str, str] = field(default_factory=dict)

    @classmethod
    def of(cls, spec: EpisodeSpec, result: EpisodeResult, wall_s: float) -> EpisodeSummary:
        """Summarize ``result``, the episode of ``spec``."""
        summary = cls.from_result(result, spec.key, spec.configuration, spec.policy.key, wall_s)
        return cls(**{**summary.__dict__, "identity": spec.identity()})

    @classmethod
    def from_result(
        cls, result: EpisodeResult, key: str, configuration: str, policy: str, wall_s: float
    ) -> EpisodeSummary:
        """Summarize any episode result."""
        series = {name: [float(v) for v in result.series(name)] for name in SERIES}
        series["n_train"] = [float(s.n_train) for s in result.steps]
        timing = {k: float(sum(s.timing.get(k, 0.0) for s in result.steps)) for k in STAGES}
        phases = [s.phase for s in result.steps]
        groups = _group_count(result)
        felt = [result.first_felt.get(g) for g in range(1, groups + 1)]
        return cls(
            key,
            configuration,
            policy,
            result.seed,
            phases,
            series,
            result.baseline_ce,
            timing,
            wall_s,
            groups,
            felt,
        )

    def to_json(self) -> dict[str, Any]:
        """JSON form, with NaN written as null."""
        out = asdict(self)
        out["series"] = {
            k: [None if np.isnan(v) else v for v in vs] for k, vs in self.series.items()
        }
        return out

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> EpisodeSummary:
        """Read a summary written by `to_json`."""
        try:
            series = {
                k: [np.nan if v is None else float(v) for v in vs]
                for k, vs in record["series"].items()
            }
            return cls(
                str(record["key"]),
                str(record["configuration"]),
                str(record["policy"]),
                int(record["seed"]),
                list(record["phases"]),
                series,
                record["baseline_ce"],
                dict(record["timing"]),
                float(record["wall_s"]),
                int(record.get("groups", 0)),
                [None if v is None else int(v) for v in record.get("first_felt", [])],
                {str(k): str(v) for k, v in dict(record.get("identity", {})).items()},
            )
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise DataError(f"malformed episode summary ({error!r})") from None

    def differences(self, spec: EpisodeSpec) -> list[str]:
        """The parts of ``spec`` this episode ran with otherwise (names; none if unknown)."""
        now = spec.identity()
        return [IDENTITY_NAMES[k] for k in now if k in self.identity and self.identity[k] != now[k]]


def _group_count(result: EpisodeResult) -> int:
    """Bead groups on the episode's plate (0 without ground truth)."""
    for step in result.steps:
        if step.metrics and "groups" in step.metrics:
            return int(step.metrics["groups"])
    return 0


@dataclass
class SweepResult:
    """The summaries of a sweep's finished episodes.

    Attributes:
        directory: The sweep directory.
        summaries: One per finished episode, in plan order.
        wall_s: Wall time of this invocation, s.
    """

    directory: Path
    summaries: list[EpisodeSummary]
    wall_s: float = 0.0

    def policies(self) -> list[str]:
        """Policy keys in first-seen order."""
        return list(dict.fromkeys(s.policy for s in self.summaries))

    def curves(self, metric: str) -> dict[str, np.ndarray]:
        """Policy -> ``(episodes, presses)`` array of a metric, NaN-padded to equal length."""
        out = {}
        for policy in self.policies():
            rows = [s.series[metric] for s in self.summaries if s.policy == policy]
            width = max(len(r) for r in rows)
            out[policy] = np.array([r + [np.nan] * (width - len(r)) for r in rows])
        return out

    def timing(self) -> dict[str, float]:
        """Total seconds per stage over all episodes."""
        return {k: sum(s.timing.get(k, 0.0) for s in self.summaries) for k in STAGES}
