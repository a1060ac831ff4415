"""The leaderboard on the bundled plates under each foam calibration (issue 20, item 4).

The same sweep (the ten bundled plates, the same seeds, budget 8 + 16 + 48) once per calibration
(`palpate.sim.calibration`), each in its own resumable sweep directory; the tables are those of
benchmarks/policies.py (AP and bead groups found at +8 .. +64, paired wins against random).
Writes benchmarks/results/foam_leaderboard.json and its section of BENCHMARKS.md.

    nice -n 10 .venv/bin/python benchmarks/foam_leaderboard.py [--seeds 3] [--workers 2]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from common import ROOT, commit, machine, publish
from policies import BASELINE, BUDGET, MARKS, leaderboard, paired_markdown

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import EpisodeSettings
from palpate.explore.sweeps.compare import at_mark, compare
from palpate.explore.sweeps.experiment import SweepPlan, SweepResult, run_sweep
from palpate.sim.calibration import CALIBRATIONS
from palpate.sim.params import measured_footprint
from palpate.sim.plate import bundled_configurations
from palpate.sim.rig import calibrated_rig

POLICIES = ("proposed", "random", "raster", "proposed-lse", "search-map")
RESULTS = ROOT / "benchmarks" / "results" / "foam_leaderboard.json"


def plan(seeds: int, policies: tuple[str, ...] = POLICIES) -> SweepPlan:
    """The bundled plates, the policies, seeds 0..seeds-1, the leaderboard's budget."""
    plates = {p.stem: p.read_text() for p in bundled_configurations()}
    settings = EpisodeSettings(save_images=False)
    return SweepPlan(plates, [PolicySpec(m) for m in policies], range(seeds), BUDGET, settings)


def table(rows: list[dict[str, object]]) -> list[str]:
    """AP and bead groups found at the marks, one row per policy."""
    head = ["policy"] + [f"AP +{k}" for k in MARKS] + [f"groups +{k}" for k in MARKS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [str(row["policy"])]
        cells += [f"{row[f'ap_clusters@{k}']:.3f}" for k in MARKS]
        cells += [f"{row[f'recall_groups@{k}']:.2f}" for k in MARKS]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def ranking(rows: list[dict[str, object]], metric: str) -> list[str]:
    """The policies by ``metric`` (e.g. ``ap_clusters@16``), best first."""
    return [str(r["policy"]) for r in sorted(rows, key=lambda r: -float(r[metric]))]  # type: ignore[arg-type]


def paired(result: SweepResult, names: list[str], policy: str, against: str) -> dict[str, str]:
    """``policy`` against ``against`` on AP at each mark: won/pairs and the Wilcoxon p."""
    out = {}
    for k in MARKS:
        c = compare(result, policy, against, "ap_clusters", k, configurations=names)
        out[f"+{k}"] = f"{c.won}/{c.pairs}, p={c.p_value:.2g}"
    return out


def raster_groups(result: SweepResult) -> dict[str, float]:
    """The raster's mean share of bead groups found at each mark."""
    rows = [s for s in result.summaries if s.policy == "raster" and s.groups]
    return {
        f"+{k}": sum(at_mark(s, "recall_groups", k) for s in rows) / max(len(rows), 1)
        for k in MARKS
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "foam")
    parser.add_argument("--calibrations", default=",".join(CALIBRATIONS))
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()
    names = [n for n in args.calibrations.split(",") if n]
    sweep = plan(args.seeds)
    configurations = list(sweep.configurations)
    report: dict = {"commit": commit(), "policies": list(POLICIES), "calibrations": {}}
    lines = [
        f"Written by `benchmarks/foam_leaderboard.py` at commit `{commit()}` on "
        f"{time.strftime('%Y-%m-%d')}; machine: {machine()}.",
        "",
        f"{len(configurations)} bundled plates x {len(POLICIES)} policies x {args.seeds} seeds "
        f"per calibration, budget {BUDGET.prior} + {BUDGET.exploration} + {BUDGET.mapping}; the "
        "same seeds, so the same noise draws wherever two calibrations press the same point.",
    ]
    for name in names:
        started = time.perf_counter()
        result = run_sweep(sweep, args.out / name, calibrated_rig(name), workers=args.workers)
        rows = leaderboard(result, configurations)
        try:
            clear = measured_footprint(12.0, name).clear_radius_mm(0.05)
        except ConfigurationError:  # not measured yet (benchmarks/footprint.py --foam NAME)
            clear = math.nan
        entry = {
            "rows": rows,
            "ranking_ap16": ranking(rows, "ap_clusters@16"),
            "ranking_ap64": ranking(rows, "ap_clusters@64"),
            "search_map_vs_random": paired(result, configurations, "search-map", BASELINE),
            "raster_groups": raster_groups(result),
            "clear_radius_95_mm": clear,
            "worker_min": sum(s.wall_s for s in result.summaries) / 60,
            "wall_s": time.perf_counter() - started,
        }
        report["calibrations"][name] = entry
        lines += [
            "",
            f"#### Calibration `{name}` (95 %-clear radius {entry['clear_radius_95_mm']:.1f} mm; "
            f"{len(result.summaries)} episodes, {entry['worker_min']:.0f} min of worker time)",
            "",
            *table(rows),
            "",
            f"Paired against `{BASELINE}` (pairs: plate x seed):",
            "",
            *paired_markdown(result, configurations, BASELINE),
            "",
            "Ranking by AP at +16: "
            + ", ".join(f"`{p}`" for p in entry["ranking_ap16"])
            + "; at +64: "
            + ", ".join(f"`{p}`" for p in entry["ranking_ap64"])
            + ".",
        ]
    publish(RESULTS, report, args.markdown, lines, "benchmarks/foam_leaderboard.py")


if __name__ == "__main__":
    main()
