"""The paper's comparison under two versions of the code: checkpoint means side by side, paired.

Reads two sweeps that `paper.py` wrote (its ``--out``, run at two commits) and, per policy,
metric and checkpoint, gives both means and the Wilcoxon signed-rank test between the versions
over the same (configuration, seed) pairs: the guard a change to the classifier's numerics
reports (issue 24: no claim may change direction).

    python benchmarks/paper_versions.py OLD_DIR NEW_DIR [--sweep mapping] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from palpate.explore.sweeps.compare import at_mark
from palpate.explore.sweeps.reading import load_sweep
from palpate.explore.sweeps.summaries import SweepResult

MARKS: tuple[int | None, ...] = (0, 8, 16, 32, 64, None)  # None: the last press
# The metrics of paper.py's checkpoint tables, with the direction that is better.
METRICS = {
    "ap_clusters": True,
    "recall_groups": True,
    "iou_clusters": True,
    "fp_area_mm2": False,
    "ce_clusters": False,
    "ce_beads": False,
    "var_max": False,
    "var_mean": False,
    "mse_height": False,
}


@dataclass(frozen=True)
class VersionRow:
    """One policy's metric at one checkpoint under both versions.

    Attributes:
        policy: Policy key.
        metric: Series name.
        mark: Samples past the prior (None: the last press).
        old_mean: Mean over the pairs, old version.
        new_mean: Mean over the pairs, new version.
        pairs: Pairs measured under both.
        differing: Pairs whose values differ at all.
        max_abs_difference: Largest |new - old| over the pairs.
        new_won: Pairs where the new version is better.
        p_value: Wilcoxon p between the versions (NaN when every pair ties).
    """

    policy: str
    metric: str
    mark: int | None
    old_mean: float
    new_mean: float
    pairs: int
    differing: int
    max_abs_difference: float
    new_won: int
    p_value: float


def values(
    result: SweepResult, policy: str, metric: str, mark: int | None
) -> dict[tuple[str, int], float]:
    """(configuration, seed) -> the metric at ``mark`` for ``policy``, where measured."""
    out: dict[tuple[str, int], float] = {}
    for s in result.summaries:
        value = at_mark(s, metric, mark) if s.policy == policy else math.nan
        if not math.isnan(value):
            out[(s.configuration, s.seed)] = value
    return out


def row(
    old: SweepResult, new: SweepResult, policy: str, metric: str, mark: int | None
) -> VersionRow | None:
    """One policy's metric at ``mark`` under both versions (None without a common pair)."""
    a, b = values(old, policy, metric, mark), values(new, policy, metric, mark)
    common = sorted(set(a) & set(b))
    if not common:
        return None
    before = np.array([a[key] for key in common])
    after = np.array([b[key] for key in common])
    difference = after - before
    better = difference if METRICS[metric] else -difference
    tied = np.all(difference == 0)
    return VersionRow(
        policy,
        metric,
        mark,
        float(before.mean()),
        float(after.mean()),
        len(common),
        int(np.count_nonzero(difference)),
        float(np.abs(difference).max()),
        int(np.sum(better > 0)),
        math.nan if tied else float(stats.wilcoxon(after, before).pvalue),
    )


def rows(old: SweepResult, new: SweepResult) -> list[VersionRow]:
    """Every policy x metric x checkpoint the two sweeps both measured."""
    found = (
        row(old, new, policy, metric, mark)
        for policy in new.policies()
        for metric in METRICS
        for mark in MARKS
    )
    return [r for r in found if r is not None]


def markdown(table: list[VersionRow]) -> str:
    """The rows as a Markdown table."""
    lines = [
        "| policy | metric | mark | old mean | new mean | pairs differing | max abs diff | p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        p = "-" if math.isnan(r.p_value) else f"{r.p_value:.2g}"
        mark = "end" if r.mark is None else f"+{r.mark}"
        lines.append(
            f"| {r.policy} | {r.metric} | {mark} | {r.old_mean:.6g} | {r.new_mean:.6g} | "
            f"{r.differing}/{r.pairs} | {r.max_abs_difference:.2g} | {p} |"
        )
    return "\n".join(lines)


def main() -> None:
    """Compare the two sweeps and print the table (and write JSON with ``--out``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path, help="paper.py --out of the old version")
    parser.add_argument("new", type=Path, help="paper.py --out of the new version")
    parser.add_argument("--sweep", default="mapping", help="mapping or exploration")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    table = rows(load_sweep(args.old / args.sweep), load_sweep(args.new / args.sweep))
    print(markdown(table))
    changed = [r for r in table if r.differing]
    print(
        f"\n{len(changed)} of {len(table)} rows differ in any pair; "
        f"largest difference {max((r.max_abs_difference for r in table), default=0.0):.2g}"
    )
    if args.out is not None:
        args.out.write_text(json.dumps([asdict(r) for r in table], indent=1) + "\n")


if __name__ == "__main__":
    main()
