"""False groups on the empty plate over rig seeds no run has used: a fresh sample, with its bound.

The held-out sets' empty plate is the same plate every round and a press's noise comes from (rig
seed, plate, x, y), so its seeds 0-29 replay the same episodes each time (and were the tuning
runs' too). This runs the empty plate over ``--seeds FIRST-LAST`` (default 1000-1029: every other
run's rig seeds start at 0, the most any used is 33) and reports, per policy, the episodes whose
final map claims a group (p > 0.5), the largest false area, and the exact (Clopper-Pearson) 95 %
upper bound on the rate of false groups that the count allows.

    python benchmarks/empty_plate.py [--seeds 1000-1029] [--policies P,Q] [--foam reference]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from common import ROOT, commit, machine, publish
from heldout import empty_plan
from scipy import stats

from palpate.explore.method.settings import Budget
from palpate.explore.sweeps.compare import at_mark
from palpate.explore.sweeps.experiment import run_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.sim.calibration import CALIBRATIONS, DEFAULT_CALIBRATION
from palpate.sim.rig import calibrated_rig

BUDGET = Budget(8, 16, 80)  # the third and fourth held-out sets'
POLICIES = ("search-footprint-paced", "raster", "random", "proposed", "search-footprint")
SCRIPT = "benchmarks/empty_plate.py"


def seed_range(text: str) -> range:
    """``FIRST-LAST`` (both included) as a range of rig seeds.

    Raises:
        SystemExit: Not two whole numbers with FIRST <= LAST.
    """
    first, _, last = text.partition("-")
    try:
        seeds = range(int(first), int(last) + 1)
    except ValueError:
        raise SystemExit(f"--seeds {text!r}: expected FIRST-LAST, e.g. 1000-1029") from None
    if not seeds:
        raise SystemExit(f"--seeds {text!r}: FIRST is after LAST")
    return seeds


def upper_bound(false: int, episodes: int, confidence: float = 0.95) -> float:
    """The exact one-sided upper confidence bound on the false-group rate (Clopper-Pearson)."""
    if false >= episodes:
        return 1.0
    return float(stats.beta.ppf(confidence, false + 1, episodes - false))


def table(result: SweepResult) -> tuple[list[str], dict[str, dict[str, object]]]:
    """Per policy: false groups at the end, their seeds, the largest area, the rate's bound."""
    lines = [
        "| policy | episodes with a false group at the end | their seeds | largest false area, "
        "mm^2 | 95 % upper bound on the rate |",
        "|---|---|---|---|---|",
    ]
    rows: dict[str, dict[str, object]] = {}
    for policy in result.policies():
        mine = [s for s in result.summaries if s.policy == policy]
        areas = {s.seed: at_mark(s, "fp_area_mm2", None) for s in mine}
        false = sorted(seed for seed, area in areas.items() if area > 0)
        bound = upper_bound(len(false), len(mine))
        rows[policy] = {
            "episodes": len(mine),
            "false": len(false),
            "seeds": false,
            "largest_mm2": max(areas.values(), default=0.0),
            "upper_bound_95": bound,
        }
        seeds = ", ".join(map(str, false)) or "-"
        lines.append(
            f"| {policy} | {len(false)}/{len(mine)} | {seeds} | "
            f"{max(areas.values(), default=0.0):.0f} | {100 * bound:.1f} % |"
        )
    return lines, rows


def main() -> None:
    """Run the sweep (a rerun reads its finished episodes back) and publish the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1000-1029", help="rig seeds FIRST-LAST")
    parser.add_argument("--policies", default=",".join(POLICIES))
    parser.add_argument("--foam", choices=sorted(CALIBRATIONS), default=DEFAULT_CALIBRATION)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, help="default: runs/empty-plate[-FOAM]")
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()
    seeds = seed_range(args.seeds)
    suffix = "" if args.foam == DEFAULT_CALIBRATION else f"-{args.foam}"
    out = args.out or ROOT / "runs" / f"empty-plate{suffix}"
    plan = empty_plan(args.policies.split(","), len(seeds), BUDGET, first=seeds.start)
    result = run_sweep(plan, out, calibrated_rig(args.foam), workers=args.workers)
    lines, rows = table(result)
    worker_min = sum(s.wall_s for s in result.summaries) / 60
    head = (
        f"Written by `{SCRIPT}` at commit `{commit()}` on {time.strftime('%Y-%m-%d')}; machine: "
        f"{machine()}. The empty plate under the `{args.foam}` calibration over rig seeds "
        f"{seeds.start}-{seeds.stop - 1} ({len(seeds)} episodes a policy, budget {BUDGET.prior} + "
        f"{BUDGET.exploration} + {BUDGET.mapping}); {worker_min:.1f} min of worker time "
        f"({args.workers} workers)."
    )
    report = {"commit": commit(), "foam": args.foam, "seeds": [seeds.start, seeds.stop - 1]}
    results = ROOT / "benchmarks" / "results" / f"empty-plate{suffix}.json"
    script = SCRIPT if not suffix else f"{SCRIPT} --foam {args.foam}"
    publish(results, {**report, "policies": rows}, args.markdown, [head, "", *lines], script)


if __name__ == "__main__":
    main()
