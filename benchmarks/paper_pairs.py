"""Two runs of benchmarks/paper.py's comparison side by side: checkpoint means and paired tests.

Each episode (configuration, policy, seed) of one sweep is paired with the same episode of the
other; per metric and checkpoint the table gives both means over the episodes, the largest change
of an episode, and the Wilcoxon signed-rank p-value of the pairs (n/a when every pair is equal).

    python benchmarks/paper_pairs.py OLD_SWEEP NEW_SWEEP [--json benchmarks/results/x.json]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from palpate.explore.method.settings import EXPLORATION_MARKS, MAPPING_MARKS
from palpate.explore.sweeps.reading import load_sweep
from palpate.explore.sweeps.summaries import EpisodeSummary
from palpate.explore.views.report import mark_index

METRICS = (
    ("ap_clusters", "prior", EXPLORATION_MARKS),
    ("recall_groups", "prior", EXPLORATION_MARKS),
    ("iou_clusters", "prior", EXPLORATION_MARKS),
    ("fp_area_mm2", "prior", EXPLORATION_MARKS),
    ("ce_clusters", "prior", EXPLORATION_MARKS),
    ("ce_beads", "prior", EXPLORATION_MARKS),
    ("var_max", "prior", EXPLORATION_MARKS),
    ("var_mean", "prior", EXPLORATION_MARKS),
    ("mse_height", "exploration", MAPPING_MARKS),
)


def value(summary: EpisodeSummary, metric: str, after: str, k: int) -> float:
    index = mark_index(summary, after, k)
    series = summary.series.get(metric)
    if index is None or series is None:
        return math.nan
    return float(series[index])


def pairs(old: Path, new: Path) -> list[dict[str, object]]:
    before = {s.key: s for s in load_sweep(old).summaries}
    after = {s.key: s for s in load_sweep(new).summaries}
    keys = sorted(before.keys() & after.keys())
    rows = []
    for metric, phase, marks in METRICS:
        for policy in ("proposed", "random"):
            chosen = [k for k in keys if before[k].policy == policy]
            for k in marks:
                a = np.array([value(before[key], metric, phase, k) for key in chosen])
                b = np.array([value(after[key], metric, phase, k) for key in chosen])
                kept = ~(np.isnan(a) | np.isnan(b))
                a, b = a[kept], b[kept]
                if a.size == 0:
                    continue
                differ = int(np.sum(a != b))
                p = float(stats.wilcoxon(a, b).pvalue) if differ else math.nan
                rows.append(
                    {
                        "metric": metric,
                        "policy": policy,
                        "mark": f"+{k}",
                        "episodes": int(a.size),
                        "old_mean": float(a.mean()),
                        "new_mean": float(b.mean()),
                        "largest_change": float(np.max(np.abs(b - a))),
                        "episodes_changed": differ,
                        "wilcoxon_p": p,
                    }
                )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows = pairs(args.old, args.new)
    print("| metric | policy | mark | old mean | new mean | largest change | changed | p |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        p = "n/a" if math.isnan(float(r["wilcoxon_p"])) else f"{r['wilcoxon_p']:.2f}"  # type: ignore[arg-type]
        print(
            f"| {r['metric']} | {r['policy']} | {r['mark']} | {r['old_mean']:.4f} | "
            f"{r['new_mean']:.4f} | {r['largest_change']:.2g} | {r['episodes_changed']}/"
            f"{r['episodes']} | {p} |"
        )
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
