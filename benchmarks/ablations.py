"""Why the exploration claims hold or not: the first 24 presses under variants of the method.

Each variant runs both policies over the ten configurations and SEEDS seeds with budget 8 + 16
and reports the cross-entropy after +8 and +16 samples and in how many of the 16 samples the
proposed policy beats random (benchmarks/results/ablations.md). ``--fixes`` measures the fixes
of the paper's failure modes one at a time, on the bundled and the held-out plates, by what the
maps find (benchmarks/results/fixes.md).

    python benchmarks/ablations.py [--seeds 3] [--workers 2] [--only "NAME;NAME"] [--fixes]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from palpate.explore.method.catalog import FIXES, PolicySpec
from palpate.explore.method.gp import GPParams
from palpate.explore.method.perception import PerceptionParams
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.compare import at_mark
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.sim import sim_rig
from palpate.sim.families import HELDOUT_SEED, family_set
from palpate.sim.plate import bundled_configurations

ROOT = Path(__file__).resolve().parents[1]
BASE = EpisodeSettings(save_images=False)
VARIANTS: dict[str, tuple[EpisodeSettings, PolicySpec]] = {
    "default": (BASE, PolicySpec("proposed")),
    "amplitude<=5": (replace(BASE, gp=GPParams(bounds=((5.0, 100.0), (0.5, 5.0)))), PolicySpec()),
    "amplitude<=2": (replace(BASE, gp=GPParams(bounds=((5.0, 100.0), (0.5, 2.0)))), PolicySpec()),
    "theta=(30,15) fixed": (replace(BASE, gp=GPParams(optimize=False)), PolicySpec()),
    "theta=(30,3) fixed": (replace(BASE, gp=GPParams((30.0, 3.0), optimize=False)), PolicySpec()),
    "length>=15": (replace(BASE, gp=GPParams(bounds=((15.0, 100.0), (0.5, 20.0)))), PolicySpec()),
    "eps=1.0": (replace(BASE, perception=PerceptionParams(1.0, 4.0)), PolicySpec()),
    "eps=2.0": (replace(BASE, perception=PerceptionParams(2.0, 4.0)), PolicySpec()),
    "variance only": (BASE, PolicySpec(rule="objective")),
    "discrepancy only": (BASE, PolicySpec(rule="discrepancy")),
    "halton prior": (BASE, PolicySpec(prior="halton")),
    "edge margin 7 mm": (replace(BASE, candidate_margin_mm=7.0), PolicySpec()),
    "edge margin 7 mm + theta=(30,15) fixed": (
        replace(BASE, candidate_margin_mm=7.0, gp=GPParams(optimize=False)),
        PolicySpec(),
    ),
}


def run_variant(name: str, seeds: int, workers: int, out: Path) -> SweepResult:
    settings, proposed = VARIANTS[name]
    # The table counts the samples where one curve is below the other: the paper's 0.5 mm grid.
    settings = replace(settings, curves="metric")
    plates = {p.stem: p.read_text() for p in bundled_configurations()}
    plan = SweepPlan(
        plates,
        [replace(proposed, label="proposed"), PolicySpec("random")],
        range(seeds),
        Budget(8, 16, 0),
        settings,
    )
    directory = out / name.replace("<=", "le").replace(">=", "ge").replace(" ", "_")
    return run_sweep(plan, directory, sim_rig, workers=workers)


def row(name: str, result: SweepResult) -> str:
    ce = result.curves("ce_clusters")
    prior = result.summaries[0].phases.count("prior")
    window = slice(prior, prior + 16)
    mean_p, mean_r = (np.nanmean(ce[p][:, window], axis=0) for p in ("proposed", "random"))
    std_p, std_r = (np.nanstd(ce[p][:, window], axis=0, ddof=1) for p in ("proposed", "random"))
    base = np.mean([s.baseline_ce["clusters"] for s in result.summaries])
    return (
        f"| {name} | {mean_p[7]:.3f} / {mean_r[7]:.3f} | {mean_p[15]:.3f} ± {std_p[15]:.3f} "
        f"/ {mean_r[15]:.3f} ± {std_r[15]:.3f} | {int(np.sum(mean_p < mean_r))} "
        f"| {int(np.sum(std_p < std_r))} | {base:.3f} |"
    )


def _fix_variants() -> dict[str, EpisodeSettings]:
    """The paper's settings with each fix alone, and all of them (`catalog.FIXES`)."""
    fixes = FIXES
    paper = BASE.gp
    return {
        "the paper's": BASE,
        "prior mean (q = 0.2)": replace(
            BASE, gp=replace(paper, prior_probability=fixes.prior_probability)
        ),
        "hyperpriors": replace(
            BASE,
            gp=replace(
                paper, length_prior=fixes.length_prior, amplitude_prior=fixes.amplitude_prior
            ),
        ),
        "object region": replace(BASE, candidates_in_region=True),
        "all three (the fixed methods)": FIXES.apply(BASE),
    }


def fixes_table(seeds: int, workers: int, out: Path) -> str:
    """AP, IoU, bead groups found and false-positive area at +16 under each fix, both sets."""
    sets = {
        "bundled": {p.stem: p.read_text() for p in bundled_configurations()},
        "held-out": {n: c.to_text() for n, c in family_set(HELDOUT_SEED, 2).items()},
    }
    head = "| fix | set | policy | AP +16 | IoU +16 | groups found +16 | FP mm2 +16 |"
    lines = [head, "|---|---|---|---|---|---|---|"]
    for number, (name, settings) in enumerate(_fix_variants().items()):
        for label, plates in sets.items():
            plan = SweepPlan(
                plates,
                [PolicySpec("proposed"), PolicySpec("random")],
                range(seeds),
                Budget(8, 16, 0),
                settings,
            )
            result = run_sweep(plan, out / f"fix-{number}-{label}", sim_rig, workers=workers)
            for policy in ("proposed", "random"):
                rows = [s for s in result.summaries if s.policy == policy]
                cells = [
                    _mean_at(rows, metric, digits)
                    for metric, digits in (
                        ("ap_clusters", 3),
                        ("iou_clusters", 3),
                        ("recall_groups", 2),
                        ("fp_area_mm2", 0),
                    )
                ]
                lines.append(f"| {name} | {label} | {policy} | " + " | ".join(cells) + " |")
            print(*lines[-2:], sep="\n", flush=True)
    return "\n".join(lines)


def _mean_at(rows: list, metric: str, digits: int) -> str:
    values = [at_mark(s, metric, 16) for s in rows]
    finite = [v for v in values if not np.isnan(v)]
    return f"{np.mean(finite):.{digits}f}" if finite else "n/a"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", help="variant names separated by semicolons")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "ablations")
    parser.add_argument("--fixes", action="store_true", help="the fixes' table instead")
    args = parser.parse_args()
    if args.fixes:
        table = fixes_table(args.seeds, args.workers, args.out)
        path = ROOT / "benchmarks" / "results" / "fixes.md"
        path.write_text(
            f"The fixes one at a time: 8 + 16 presses, {args.seeds} seeds, means over "
            "episodes; written by benchmarks/ablations.py --fixes\n\n" + table + "\n"
        )
        print(f"wrote {path}")
        return
    names = args.only.split(";") if args.only else list(VARIANTS)
    lines = [
        "| variant | CE +8 proposed / random | CE +16 proposed / random | proposed lower "
        "(of 16) | smaller std (of 16) | base-rate CE |",
        "|---|---|---|---|---|---|",
    ]
    for name in names:
        started = time.perf_counter()
        lines.append(row(name, run_variant(name, args.seeds, args.workers, args.out)))
        print(lines[-1], f"({time.perf_counter() - started:.0f} s)", flush=True)
    path = ROOT / "benchmarks" / "results" / "ablations.md"
    rows = _merge(path, lines[2:])
    path.write_text(
        f"Cross-entropy (clusters mask), 10 configurations x {args.seeds} seeds, budget 8 + 16; "
        "written by benchmarks/ablations.py\n\n" + "\n".join(lines[:2] + rows) + "\n"
    )
    print(f"wrote {path}")


def _merge(path: Path, new_rows: list[str]) -> list[str]:
    """The table's rows: those already in ``path``, updated by ``new_rows``, in VARIANTS order."""

    def name(row: str) -> str:
        return row.split("|")[1].strip()

    old = [r for r in path.read_text().splitlines() if r.startswith("| ")] if path.is_file() else []
    by_name = {name(r): r for r in old[1:]}  # old[0] is the header
    by_name.update({name(r): r for r in new_rows})
    return [by_name[n] for n in VARIANTS if n in by_name]


if __name__ == "__main__":
    main()
