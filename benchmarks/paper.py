"""Reproduce the paper's comparison: proposed policy against random over the ten configurations.

Runs the sweep (10 configurations x 2 policies x SEEDS seeds, budget 8 + 16 + 128, metrics at
the checkpoints on the 0.5 mm grid, between them on the candidates) and the exploration-only
sweep of the paper's Fig. 5 (8 + 64, every press's metrics on the 0.5 mm grid, as the paper's
curves are), checks the paper's claims, times a worker-scaling subset, and writes BENCHMARKS.md
with the tables, the figures, the machine and the wall times.

    python benchmarks/paper.py [--seeds 3] [--workers 2] [--out runs/paper]
"""

from __future__ import annotations

import argparse
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from common import ROOT, commit, machine, write_generated

from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.gp import GPParams
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.runs.results import EpisodeResult, load_result
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.explore.views.figures import (
    figure_cross_entropy,
    figure_maps,
    figure_mse,
    figure_topography,
    figure_uncertainty,
)
from palpate.explore.views.report import checkpoint_table, summary_table, time_table
from palpate.sim import sim_rig
from palpate.sim.plate import bundled_configurations

FIGURES = ROOT / "benchmarks" / "figures"


POLICIES = ("proposed", "random")
MAPPING = Budget()  # the paper's 8 + 16 + 128
EXPLORATION = Budget(8, 64, 0)  # the paper's Fig. 5: exploration up to +64 samples


def plan(
    seeds: int,
    budget: Budget,
    configurations: int = 10,
    curves: str = "candidates",
    gp: GPParams | None = None,
) -> SweepPlan:
    """The sweep; ``curves="metric"`` computes every press's metrics on the 0.5 mm grid.

    ``gp`` replaces the paper's classifier settings (a staged refit, for `speed_paper.py`).
    """
    plates = {p.stem: p.read_text() for p in bundled_configurations()[:configurations]}
    settings = EpisodeSettings(save_images=False, curves=curves)
    return SweepPlan(
        plates,
        [PolicySpec("proposed"), PolicySpec("random")],
        range(seeds),
        budget,
        settings if gp is None else replace(settings, gp=gp),
    )


def knee(curve: np.ndarray) -> int:
    """Kneedle: the sample farthest below the chord of the normalized decreasing curve."""
    k = np.arange(curve.size, dtype=float)
    span = curve.max() - curve.min()
    y = (curve - curve.min()) / (span if span > 0 else 1.0)
    x = k / k[-1]
    chord = y[0] + (y[-1] - y[0]) * x
    return int(np.argmax(chord - y))


def claims(exploration: SweepResult, mapping: SweepResult) -> list[str]:
    """Check the paper's claims: CE and knee on exploration runs, MSE on mapping runs."""
    prior = exploration.summaries[0].phases.count("prior")
    explored = prior + mapping.summaries[0].phases.count("exploration")
    ce = exploration.curves("ce_clusters")
    mse = mapping.curves("mse_height")
    window = slice(prior, prior + 16)  # samples +1 .. +16 after the prior
    mean_p, mean_r = (np.nanmean(ce[p][:, window], axis=0) for p in ("proposed", "random"))
    std_p, std_r = (np.nanstd(ce[p][:, window], axis=0, ddof=1) for p in ("proposed", "random"))
    lower = int(np.sum(mean_p < mean_r))
    tighter = int(np.sum(std_p < std_r))
    curve = np.nanmean(ce["proposed"][:, prior - 1 : prior + 64], axis=0)
    knee_at = knee(curve)
    m_p = np.nanmean(mse["proposed"][:, explored:], axis=0)
    m_r = np.nanmean(mse["random"][:, explored:], axis=0)
    mapping_lower = int(np.sum(m_p < m_r))
    not_lower = np.flatnonzero(m_p >= m_r)
    from_on = int(not_lower[-1]) + 2 if not_lower.size else 1
    uncertainty = {
        name: [np.nanmean(exploration.curves(name)[p][:, prior:], axis=0) for p in POLICIES]
        for name in ("var_max", "var_mean")
    }
    lower_var = {name: int(np.sum(a < b)) for name, (a, b) in uncertainty.items()}
    samples = uncertainty["var_mean"][0].size

    def verdict(ok: bool) -> str:
        return "holds" if ok else "does not hold"

    return [
        f"- Lower CE than random in the first 16 samples after the prior: "
        f"{verdict(lower >= 14)} (lower mean at {lower} of 16 samples; at +16 "
        f"{mean_p[-1]:.3f} against {mean_r[-1]:.3f}).",
        f"- With a smaller std: {verdict(tighter >= 12)} (smaller at {tighter} of 16 samples; "
        f"at +16 {std_p[-1]:.3f} against {std_r[-1]:.3f}).",
        f"- A knee near 14-16 samples: {verdict(10 <= knee_at <= 20)} (knee of the proposed "
        f"policy's mean CE over +0..+64 at +{knee_at}, by the Kneedle rule).",
        f"- Lower MSE throughout mapping: {verdict(mapping_lower == m_p.size)} (lower mean at "
        f"{mapping_lower} of {m_p.size} mapping samples, every one from +{from_on} on; at the "
        f"end {m_p[-1]:.3f} against {m_r[-1]:.3f} mm^2).",
        f"- Lower maximum and mean uncertainty during exploration (Fig. 5b): "
        f"{verdict(min(lower_var.values()) == samples)} (max lower at {lower_var['var_max']} "
        f"and mean at {lower_var['var_mean']} of {samples} samples).",
    ]


def scaling(out: Path, configurations: int) -> list[tuple[int, float]]:
    """Wall time of the same small sweep with 1 and 2 worker processes."""
    rows = []
    for workers in (1, 2):
        directory = out / f"scaling-{workers}"
        shutil.rmtree(directory, ignore_errors=True)
        started = time.perf_counter()
        run_sweep(plan(1, MAPPING, configurations), directory, sim_rig, workers=workers)
        rows.append((workers, time.perf_counter() - started))
    return rows


def _examples(result: SweepResult) -> dict[str, EpisodeResult]:
    first = result.summaries[0]
    return {
        s.policy: load_result(result.directory / "episodes" / s.key)
        for s in result.summaries
        if s.configuration == first.configuration and s.seed == first.seed
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "paper")
    parser.add_argument("--scaling-configs", type=int, default=4)
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()

    started = time.perf_counter()
    run_sweep(plan(1, MAPPING), args.out / "mapping", sim_rig, workers=args.workers)
    wall_one = time.perf_counter() - started
    result = run_sweep(
        plan(args.seeds, MAPPING), args.out / "mapping", sim_rig, workers=args.workers
    )
    wall = time.perf_counter() - started
    started = time.perf_counter()
    explored = run_sweep(
        plan(args.seeds, EXPLORATION, curves="metric"),
        args.out / "exploration",
        sim_rig,
        workers=args.workers,
    )
    wall_explore = time.perf_counter() - started
    table = f"{summary_table(result)}\n\n{checkpoint_table(result)}"
    times = time_table(result)
    explore_table = f"{summary_table(explored)}\n\n{checkpoint_table(explored)}"
    print(table, times, explore_table, sep="\n\n")
    figures = [
        figure_cross_entropy(explored, FIGURES / "fig5a_cross_entropy.png"),
        figure_uncertainty(explored, FIGURES / "fig5b_uncertainty.png"),
        figure_mse(result, FIGURES / "fig7_mse.png"),
    ]
    for policy, example in _examples(explored).items():
        figures.append(figure_maps(example, FIGURES / f"fig6_maps_{policy}.png"))
    for policy, example in _examples(result).items():
        figures.append(figure_topography(example, FIGURES / f"fig8_topography_{policy}.png"))
    evidence = claims(explored, result)
    print("\n".join(evidence))
    rows = scaling(args.out, args.scaling_configs)
    per_episode = np.mean([s.wall_s for s in result.summaries])
    lines = [
        f"Written by `benchmarks/paper.py` at commit `{commit()}` on {time.strftime('%Y-%m-%d')}.",
        "",
        f"Machine: {machine()}.",
        "",
        f"### The comparison ({len(result.summaries)} episodes)",
        "",
        f"{len(result.summaries)} episodes: 10 bundled configurations x 2 policies x "
        f"{args.seeds} seeds, budget 8 + 16 + 128, metrics at the checkpoints on the 0.5 mm "
        f"grid and between them on the candidate grid. The comparison with one seed "
        f"(20 episodes) took {wall_one:.0f} s of wall time "
        f"with {args.workers} worker processes, all {len(result.summaries)} took {wall:.0f} s "
        f"({per_episode:.1f} s per episode on one core). After +16 samples the presses are "
        "mapping presses, so CE at +32 and +64 measures the map the mapping phase leaves.",
        "",
        "```",
        table,
        "```",
        "",
        f"The paper's Fig. 5 explores for 64 samples after the prior: the same sweep with budget "
        f"8 + 64 + 0 and every press's metrics on the 0.5 mm grid, as the paper's curves are "
        f"({len(explored.summaries)} episodes, {wall_explore:.0f} s). The claims and Fig. 5 "
        "below are read from these curves:",
        "",
        "```",
        explore_table,
        "```",
        "",
        "Time by stage, summed over the episodes:",
        "",
        "```",
        times,
        "```",
        "",
        "Scaling: the same sweep of "
        f"{args.scaling_configs} configurations x 2 policies x 1 seed (152 presses each):",
        "",
        "| workers | wall s | speed-up |",
        "|---|---|---|",
        *(f"| {w} | {s:.1f} | {rows[0][1] / s:.2f} |" for w, s in rows),
        "",
        "### The paper's claims here",
        "",
        *evidence,
        "",
        "### Figures",
        "",
        *(f"![{p.stem}](benchmarks/figures/{p.name})" for p in figures),
        "",
    ]
    write_generated(args.markdown, "\n".join(lines), "benchmarks/paper.py")
    print(f"wrote {args.markdown}")


if __name__ == "__main__":
    main()
