"""Regenerate the sample data palpate ships (``assets/samples/``, copied out by `palpate sample`).

A small recorded run and a plate photo, made by palpate itself; rerun it when the run format
changes (``python benchmarks/samples.py``), then check ``tests/cli/test_sample.py`` still passes.

The run is the testbed's episode on the bundled plate c01 with the paper's method, seed 0, with
every depth image kept, made as small as it can be while ``report``, ``export``, ``view`` and
``rig --replay`` all have something to show:

- a budget of 4 + 4 + 4 presses: a prior, an exploration and a mapping phase, each with a map
  snapshot and a fig8 topography after the mapping presses;
- the sensor's depth quantized to 0.01 mm (`SensorParams.quantization_mm`), as a real sensor's
  output is: its images encode exactly at a third of the size of the unquantized testbed's;
- the maps, metrics and topography on a 1 mm grid (`EpisodeSettings.metric_step_mm`; the paper's
  0.5 mm stores four times as much), and no ``watch/`` pictures (the API run draws none).

The photo is a synthetic phone photo of c01 with both tag cards (`palpate.sim.photo_render`),
written only if `palpate configs from-photo` reads every hole of it right.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import cv2

from palpate.assets import asset_path
from palpate.cli.options import EpisodeRequest
from palpate.explore.episode import run_episode
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.runs.journal import RunDirectory
from palpate.sim import BeadConfiguration, SimRig
from palpate.sim.params import SensorParams
from palpate.sim.photo import read_photo
from palpate.sim.photo_render import PhotoConditions, render_photo

CONFIGURATION = "c01"
SEED = 0
BUDGET = Budget(4, 4, 4)
SENSOR = SensorParams(quantization_mm=0.01)
SETTINGS = EpisodeSettings(metric_step_mm=1.0)
PHOTO = PhotoConditions(size_px=(1200, 900), jpeg_quality=0)  # the file is the one JPEG pass
PHOTO_SEED = 3
JPEG_QUALITY = 85


def make_run(run_dir: Path, configuration: BeadConfiguration) -> int:
    """Record the sample episode in ``run_dir`` (replaced); return its presses."""
    if run_dir.exists():
        shutil.rmtree(run_dir)
    spec = PolicySpec("proposed")
    settings = spec.settings(SETTINGS)
    # What `palpate run` notes before it starts: the plate's name goes into tables and figures.
    request = EpisodeRequest(SEED, BUDGET, settings, spec)
    origin = {"configuration": CONFIGURATION, "plate": configuration.to_text(), "order": 0}
    RunDirectory(run_dir).write_origin(origin | {"request": request.to_json()})
    with SimRig(configuration, seed=SEED, sensor=SENSOR) as rig:
        result = run_episode(
            rig,
            spec.build(),
            seed=SEED,
            budget=BUDGET,
            settings=settings,
            run_dir=run_dir,
        )
    return len(result.steps)


def make_photo(path: Path, configuration: BeadConfiguration) -> None:
    """Write the sample photo to ``path``, refusing one that the from-photo reading gets wrong."""
    image = render_photo(configuration, PHOTO_SEED, PHOTO).image
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("OpenCV could not encode the sample photo as JPEG")
    decoded = cv2.imdecode(encoded, cv2.IMREAD_COLOR)  # what from-photo will read
    reading = read_photo(decoded)
    if reading.configuration.to_text() != configuration.to_text():
        raise RuntimeError("the sample photo does not read back as its plate; change PHOTO_SEED")
    path.write_bytes(encoded.tobytes())


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(str(asset_path("samples"))))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    configuration = BeadConfiguration.read(asset_path("configurations", f"{CONFIGURATION}.txt"))
    presses = make_run(args.out / "run", configuration)
    make_photo(args.out / "plate.jpg", configuration)
    print(f"run: {presses} presses, {_size(args.out / 'run') / 1e3:.0f} kB -> {args.out / 'run'}")
    print(f"photo: {(args.out / 'plate.jpg').stat().st_size / 1e3:.0f} kB -> {args.out}/plate.jpg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
