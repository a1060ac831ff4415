"""The paper's figures (views.figures): each one written, in the format asked.

Also tests `explore.views.figure_maps`, `explore.views.plotting` (no test file of their own).
"""

import builtins
import dataclasses

import numpy as np
import pytest

from palpate.explore import ConfigurationError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.runs.results import load_result
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.explore.views.figure_maps import draw_maps, draw_topography
from palpate.explore.views.figures import (
    draw_cross_entropy,
    draw_uncertainty,
    figure_cross_entropy,
    write_figures,
)
from tests.explore.analytic_rig import disc_rig_factory

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    plan = SweepPlan(
        {"a": "0"},
        [PolicySpec("proposed"), PolicySpec("random")],
        (0, 1),
        Budget(8, 8, 16),
        EpisodeSettings(metric_step_mm=1.0, save_images=False),
    )
    return run_sweep(plan, tmp_path_factory.mktemp("sweep"), disc_rig_factory, engine="inline")


@pytest.mark.slow
def test_every_figure_is_written_as_a_png(sweep, tmp_path):
    examples = {
        p: load_result(sweep.directory / "episodes" / "a" / p / "s0")
        for p in ("proposed", "random")
    }
    paths = write_figures(sweep, examples, tmp_path)
    names = sorted(p.name for p in paths)
    assert names == sorted(
        [
            "fig5a_cross_entropy.png",
            "fig5b_uncertainty.png",
            "fig7_mse.png",
            "fig6_maps_proposed_a_s0.png",
            "fig6_maps_random_a_s0.png",
            "fig8_topography_proposed_a_s0.png",
            "fig8_topography_random_a_s0.png",
        ]
    )
    for path in paths:
        data = path.read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000


def test_maps_figure_has_one_row_per_snapshot_and_the_truth(sweep, tmp_path):
    from PIL import Image

    example = load_result(sweep.directory / "episodes" / "a" / "proposed" / "s0")
    assert sorted(example.snapshots) == [8, 16, 24, 32]
    from palpate.explore.views.figures import figure_maps

    short = Image.open(figure_maps(example, tmp_path / "maps.png"))
    example.snapshots.pop(24)
    shorter = Image.open(figure_maps(example, tmp_path / "maps2.png"))
    assert short.height > shorter.height


def test_missing_matplotlib_is_a_clear_error(sweep, tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name.startswith("matplotlib"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    with pytest.raises(ConfigurationError, match=r"pip install 'palpate\[plot\]'"):
        figure_cross_entropy(sweep, tmp_path / "x.png")


def _example(sweep, policy="proposed"):
    return load_result(sweep.directory / "episodes" / "a" / policy / "s0")


@pytest.mark.slow
@pytest.mark.parametrize("fmt, magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_figures_are_written_in_the_format_asked(sweep, tmp_path, fmt, magic):
    paths = write_figures(sweep, {"proposed": _example(sweep)}, tmp_path, fmt)
    assert len(paths) == 5 and all(p.suffix == f".{fmt}" for p in paths)
    assert all(p.read_bytes().startswith(magic) for p in paths)


def test_curves_name_what_they_average_and_mark_where_mapping_starts(sweep):
    figure = draw_cross_entropy(sweep)
    title = figure.get_suptitle()
    assert "configuration a, seeds 0, 1; 2 episodes per policy; budget 8+8+16" in title
    axes = figure.axes[0]
    assert any(list(line.get_xdata()) == [8, 8] for line in axes.lines)  # +8: mapping starts
    colours = {line.get_label(): line.get_color() for line in axes.lines}
    assert colours["proposed"] == "#D55E00" and colours["random"] == "#0072B2"
    styles = {line.get_label(): line.get_linestyle() for line in axes.lines}
    assert styles["proposed"] != styles["random"]


def test_bands_on_the_log_axis_stay_positive(sweep):
    axes = draw_uncertainty(sweep).axes[0]
    assert axes.get_yscale() == "log"
    for band in axes.collections:
        y = np.concatenate([path.vertices[:, 1] for path in band.get_paths()])
        assert np.isfinite(y).all() and (y > 0).all()


def test_maps_are_in_mm_with_the_presses_explained_and_the_variance_on_a_log_scale(sweep):
    from matplotlib.colors import LogNorm

    figure = draw_maps(_example(sweep), "proposed on a, seed 0")
    assert "proposed on a, seed 0 (budget 8+8+16)" in figure.get_suptitle()
    axes = figure.axes
    assert axes[0].get_ylabel() == "y (mm)" and any(a.get_xlabel() == "x (mm)" for a in axes)
    assert axes[0].images[0].get_extent()[1] == pytest.approx(300.0, abs=1.0)
    titles = [a.get_title(loc="left") for a in axes]
    assert any("(exploration)" in t for t in titles) and any("(mapping)" in t for t in titles)
    legend = [t.get_text() for legend in figure.legends for t in legend.get_texts()]
    assert legend == ["prior press", "exploration press", "mapping press"]
    assert isinstance(axes[1].images[0].norm, LogNorm)
    topography = draw_topography(_example(sweep), "proposed on a, seed 0")
    assert topography.axes[0].get_ylabel() == "y (mm)"


def test_topography_marks_the_presses_and_gives_each_maps_mse_as_the_paper_does(sweep):
    example = _example(sweep)  # budget 8+8+16: after exploration (16 presses), +16 (32)
    figure = draw_topography(example, "proposed on a, seed 0")
    maps = [a for a in figure.axes if a.images and a.get_title(loc="left").startswith("height")]
    titles = [a.get_title(loc="left") for a in maps]
    mse = {n: example.steps[n - 1].metrics["mse_height"] for n in (16, 32)}
    assert titles == [
        f"height, after exploration (16 presses); MSE {mse[16]:.3f} mm$^2$",
        f"height, +16 mapping samples (32 presses); MSE {mse[32]:.3f} mm$^2$",
    ]
    for axes, presses in zip(maps, (16, 32), strict=True):
        marked = np.concatenate([line.get_xydata() for line in axes.lines])
        pressed = np.array([[s.x, s.y] for s in example.steps[:presses]])
        assert sorted(map(tuple, marked)) == sorted(map(tuple, pressed))  # every press so far
        mapping = [line for line in axes.lines if line.get_marker() == "s"]
        assert len(mapping) == (presses > 16)  # mapping presses only once mapping started
    legend = [t.get_text() for legend in figure.legends for t in legend.get_texts()]
    assert legend == ["prior press", "exploration press", "mapping press"]
    truth = [a for a in figure.axes if a.get_title(loc="left") == "truth: bead height"]
    assert len(truth) == 1 and not truth[0].lines  # the truth has no presses on it


def test_topography_ends_at_the_last_press_between_marks(sweep):
    example = _example(sweep)
    short = dataclasses.replace(example, steps=example.steps[:28])
    end = dataclasses.replace(example.snapshots[32], presses=28)
    short.snapshots[28] = end  # as an 8+8+12 episode keeps its last press's maps
    titles = [a.get_title(loc="left") for a in draw_topography(short, "x").axes]
    assert any(t.startswith("height, +12 mapping samples (28 presses)") for t in titles)


def test_map_figures_are_named_by_policy_configuration_and_seed(sweep, tmp_path):
    from palpate.explore.views.figures import _file_part

    examples = {"proposed": _example(sweep)}
    names = {p.name for p in write_figures(sweep, examples, tmp_path)}
    assert {"fig6_maps_proposed_a_s0.png", "fig8_topography_proposed_a_s0.png"} <= names
    assert _file_part("proposed_the plate of x/y") == "proposed_the-plate-of-x-y"


def _shifted(result, by):
    """The sweep with every cross-entropy moved by ``by`` nats."""
    summaries = []
    for summary in result.summaries:
        series = dict(summary.series)
        for mask in ("clusters", "beads"):
            series[f"ce_{mask}"] = [v + by for v in series[f"ce_{mask}"]]
        summaries.append(dataclasses.replace(summary, series=series))
    return SweepResult(result.directory, summaries)


def test_a_policy_no_better_than_no_information_is_flagged_in_the_figures(sweep):
    better = _shifted(sweep, -10.0)
    assert draw_cross_entropy(better).get_supxlabel() == ""
    worse = " ".join(draw_cross_entropy(_shifted(sweep, 10.0)).get_supxlabel().split())
    assert worse.startswith("! no better than the base-rate map or its presses' map")
    assert "clusters mask: proposed at +0, +8" in worse
    example = _example(sweep)
    step = example.steps[7]
    step.metrics["ap_clusters"], step.metrics["null_ap_clusters"] = 0.1, 0.4
    figure = draw_maps(example, "proposed")
    assert "! no better than the map of the same presses" in figure.get_suptitle()
    assert "AP 0.10 (felt nothing 0.40) !" in figure.axes[0].get_title(loc="left")


def test_fig5b_tells_the_policies_apart_without_colour(sweep):
    from palpate.explore.sweeps.summaries import SweepResult

    axes = draw_uncertainty(sweep).axes[0]
    markers = {line.get_label().split()[0]: line.get_marker() for line in axes.get_lines()}
    markers = {k: v for k, v in markers.items() if k in ("proposed", "random")}
    assert len(set(markers.values())) == 2 and "None" not in markers.values()
    assert "band" in axes.get_ylabel()
    one = SweepResult(sweep.directory, [s for s in sweep.summaries if s.seed == 0])
    assert "band" not in draw_uncertainty(one).axes[0].get_ylabel()  # one episode: no band
