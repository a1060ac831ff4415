"""Coverage search on the tuning plates: the new policies against the raster and random.

Runs (or resumes) a sweep over the tuning plates only (the ten bundled configurations and the
development set `family_set(1, 2)`; never the held-out set) and the empty plate over many seeds,
then prints AP and bead groups found at +8 .. +64 with the pairs won against the raster and
random, the presses until every group is felt, and the empty plate's false-group rate.

    python benchmarks/search.py [--seeds 2] [--empty-seeds 33] [--workers 1] [--out DIR]

A mechanism in isolation: ``--families dense,clusters --family-seed 7`` runs only those families'
plates drawn from a tuning seed (never `NEW_HELDOUT_SEED` or a later held-out seed) with the long
held-out budget, and prints the presses until every group is found at IoU >= 0.5 against the
raster's and the lone beads against the coverage bound (heldout.py's tables). ``--variant
LABEL=METHOD:attr=value,...`` adds a setting of a method under a label for this run only (inline).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from common import ROOT, commit

from palpate.explore.method.catalog import METHODS, Method, PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.compare import at_mark, compare
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.views.tables import markdown_lines, text_table
from palpate.sim import sim_rig
from palpate.sim.families import HELDOUT_SEED, NEW_HELDOUT_SEED, THIRD_HELDOUT_SEED, family_set
from palpate.sim.plate import bundled_configurations

BUDGET = Budget(8, 16, 48)
MARKS = (8, 16, 32, 64)
POLICIES = ("raster", "random", "proposed-lse", "cover", "search-map")
AGAINST = ("raster", "random")
RESULTS = ROOT / "benchmarks" / "results" / "search.json"


def tuning_plates() -> dict[str, str]:
    """The tuning plates: the bundled ten and the development set (family_set(1, 2))."""
    texts = {p.stem: p.read_text() for p in bundled_configurations()}
    return texts | {name: c.to_text() for name, c in family_set(1, 2).items()}


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return float(np.mean(finite)) if finite else math.nan


def all_felt(summary: EpisodeSummary) -> int | None:
    """Presses until every bead group was felt (None: not within the budget, or no group)."""
    felt = summary.first_felt
    if not summary.groups or len(felt) < summary.groups or any(i is None for i in felt):
        return None
    return max(i for i in felt if i is not None) + 1


def leaderboard(result: SweepResult) -> list[str]:
    """AP and groups found at the marks, presses until every group is felt, rig time."""
    head = [f"AP +{k}" for k in MARKS] + [f"groups +{k}" for k in MARKS]
    head += ["IoU +64", "every group felt (median presses)", "rig min"]
    lines = []
    for policy in result.policies():
        rows = [s for s in result.summaries if s.policy == policy]
        cells = [policy]
        cells += [f"{_mean([at_mark(s, 'ap_clusters', k) for s in rows]):.3f}" for k in MARKS]
        grouped = [s for s in rows if s.groups]
        cells += [f"{_mean([at_mark(s, 'recall_groups', k) for s in grouped]):.2f}" for k in MARKS]
        cells.append(f"{_mean([at_mark(s, 'iou_clusters', 64) for s in rows]):.3f}")
        reached = [r for r in map(all_felt, grouped) if r is not None]
        median = f"{np.median(reached):.0f}" if reached else "-"
        cells.append(f"{len(reached)}/{len(grouped)} ({median})")
        cells.append(f"{_mean([at_mark(s, 'rig_time_s', None) / 60 for s in rows]):.1f}")
        lines.append(cells)
    return markdown_lines(text_table("leaderboard", ["policy", *head], lines))


def paired(result: SweepResult, against: str) -> list[str]:
    """Pairs won (plate x seed) and the Wilcoxon p against ``against``, AP and groups found."""
    head = [f"AP +{k}" for k in MARKS] + [f"groups +{k}" for k in MARKS]
    lines = []
    for policy in result.policies():
        if policy == against:
            continue
        cells = [policy]
        for metric in ("ap_clusters", "recall_groups"):
            for k in MARKS:
                c = compare(result, policy, against, metric, k)
                cells.append(f"{c.won}/{c.pairs}, p={c.p_value:.2g}")
        lines.append(cells)
    return markdown_lines(text_table(f"paired/{against}", [f"vs {against}", *head], lines))


def false_groups(result: SweepResult) -> list[str]:
    """Per policy: empty-plate episodes whose final map claims any area (p > 0.5)."""
    lines = []
    for policy in result.policies():
        rows = [s for s in result.summaries if s.policy == policy]
        false = sum(at_mark(s, "fp_area_mm2", None) > 0 for s in rows)
        lines.append([policy, f"{false}/{len(rows)}"])
    head = ["policy", "empty plate: episodes with a false region at the end"]
    return markdown_lines(text_table("false_groups", head, lines))


def add_variant(text: str) -> str:
    """Register ``LABEL=METHOD:attr=value,...`` as a method of this process; return the label."""
    label, _, rest = text.partition("=")
    base, _, assignments = rest.partition(":")
    method = METHODS[base]
    values: dict[str, float | bool] = {}
    for item in filter(None, assignments.split(",")):
        key, _, value = item.partition("=")
        values[key] = value == "true" if value in ("true", "false") else float(value)

    def make(spec: PolicySpec, _method: Method = method, _values: dict = values):
        policy = _method.make(spec)
        for key, value in _values.items():
            setattr(policy, key, value)
        return policy

    METHODS[label] = Method(f"{base} with {assignments}", make, method.fixed, method.uses_rule)
    return label


def families_run(args: argparse.Namespace, specs: list[PolicySpec]) -> None:
    """The chosen families of a tuning seed, long budget: heldout.py's per-family tables."""
    from heldout import large_objects, lone_beads  # the held-out benchmark's own tables

    if args.family_seed in (NEW_HELDOUT_SEED, THIRD_HELDOUT_SEED):
        raise SystemExit(f"seed {args.family_seed} is a held-out set's: not for tuning")
    families = tuple(args.families.split(","))
    drawn = family_set(args.family_seed, args.per_family, families)
    texts = {n: c.to_text() for n, c in drawn.items()}
    budget = Budget(*(int(v) for v in args.budget.split(",")))
    settings = EpisodeSettings(save_images=False)
    plan = SweepPlan(texts, specs, range(args.seeds), budget, settings)
    out = args.out / f"families-{args.family_seed}"
    result = run_sweep(plan, out, sim_rig, engine="inline")
    lines = [f"commit `{commit()}`, {', '.join(drawn)} (seed {args.family_seed}) x {args.seeds}"]
    for best in [s.key for s in specs if s.key != "raster"]:
        large, _ = large_objects(result, best)
        lone, _ = lone_beads(result, best)
        lines += ["", f"best = {best}", *large, "", *lone]
    lines += ["", *leaderboard(result)]
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--families", default="", help="only these families (a tuning seed's)")
    parser.add_argument("--family-seed", type=int, default=HELDOUT_SEED)
    parser.add_argument("--per-family", type=int, default=2)
    parser.add_argument("--budget", default="8,16,112", help="P,E,M of a --families run")
    parser.add_argument("--variant", action="append", default=[], help="LABEL=METHOD:a=v,...")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--empty-seeds", type=int, default=33)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "search")
    parser.add_argument("--policies", default=",".join(POLICIES))
    args = parser.parse_args()
    labels = [add_variant(v) for v in args.variant]
    specs = [PolicySpec(p) for p in [*args.policies.split(","), *labels] if p]
    if args.families:
        families_run(args, specs)
        return
    settings = EpisodeSettings(save_images=False)
    tuning = SweepPlan(tuning_plates(), specs, range(args.seeds), BUDGET, settings)
    empty = {"empty": family_set(1, 1, ("empty",))["empty-0"].to_text()}
    blank = SweepPlan(empty, specs, range(args.empty_seeds), BUDGET, settings)
    engine = "inline" if args.workers == 1 else "process"
    dev = run_sweep(tuning, args.out / "tuning", sim_rig, engine=engine, workers=args.workers)
    bare = run_sweep(blank, args.out / "empty", sim_rig, engine=engine, workers=args.workers)
    lines = [f"commit `{commit()}`, tuning plates x {args.seeds} seeds, budget 8 + 16 + 48", ""]
    lines += [*leaderboard(dev), ""]
    for against in AGAINST:
        lines += [*paired(dev, against), ""]
    lines += false_groups(bare)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"commit": commit(), "markdown": lines}, indent=2) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
