"""``palpate configs generate | show | tags | from-photo``: bead configurations as plate files.

Generating and reading plate files loads no MuJoCo (`palpate.sim.plate`, `palpate.sim.photo`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from palpate.cli.options import configuration_path, writable_directory
from palpate.explore.errors import ConfigurationError

__all__ = ["add_configs"]


def add_configs(sub: argparse._SubParsersAction) -> None:
    """Add ``configs generate``, ``show``, ``tags`` and ``from-photo``."""
    configs = sub.add_parser("configs", help="generate or show bead configurations (plate files)")
    actions = configs.add_subparsers(dest="configs_command", metavar="ACTION", required=True)
    gen = actions.add_parser(
        "generate",
        help="write N random configurations: the paper's clusters, or another shape family",
    )
    gen.add_argument("--count", type=int, required=True, metavar="N", help="files to write")
    gen.add_argument(
        "--family",
        default="clusters",
        choices=["clusters", "rings", "lines", "letters", "single", "sparse", "dense", "empty"],
        help="shape family (default clusters, the paper's; the others are held-out shapes)",
    )
    gen.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    gen.add_argument("--out", required=True, metavar="DIR", help="folder for the files")
    gen.add_argument("--clusters", type=int, default=3, help="clusters per plate (default 3)")
    gen.add_argument("--beads", type=float, default=34.0, help="mean beads per cluster (34)")
    gen.add_argument("--spread", type=float, default=4.0, help="std of beads per cluster (4)")
    gen.add_argument(
        "--separation", type=int, default=2, help="empty holes kept between clusters (2)"
    )
    gen.add_argument("--force", action="store_true", help="overwrite existing files")
    gen.set_defaults(handler=_generate)
    show = actions.add_parser("show", help="print a plate file with rulers; --png draws it")
    show.add_argument(
        "file", metavar="NAME|FILE", help="a bundled configuration (c01..c10) or a plate file"
    )
    show.add_argument("--png", metavar="OUT.png", help="also draw the plate into this PNG")
    show.set_defaults(handler=_show)
    tags = actions.add_parser(
        "tags",
        help="write the print sheet of the two AprilTags that locate the plate in a photo",
        description="Write an A4 sheet (PDF at true size, or PNG at 10 px/mm) with AprilTag "
        "36h11 tags 0 and 1 on cards that butt against the plate's short ends.",
    )
    tags.add_argument("--out", required=True, metavar="FILE", help="tags.pdf or tags.png")
    tags.add_argument("--size", type=float, default=30.0, metavar="MM", help="tag side (30 mm)")
    tags.set_defaults(handler=_tags)
    photo = actions.add_parser(
        "from-photo",
        help="read which holes hold a bead from a photo of the plate; write the plate file",
        description="Find the plate in PHOTO (by its AprilTags, else by its grid of holes), "
        "read each hole (the beads are dyed red), write the plate file and an overlay PNG to "
        "check the reading against the photo.",
    )
    photo.add_argument("photo", metavar="PHOTO", help="a photo of the plate, beads in place")
    photo.add_argument("--out", required=True, metavar="FILE", help="the plate file to write")
    photo.add_argument(
        "--overlay", metavar="FILE.png", help="the overlay to write (default: beside --out)"
    )
    photo.add_argument("--size", type=float, default=30.0, metavar="MM", help="tag side (30 mm)")
    photo.add_argument("--force", action="store_true", help="overwrite the plate file")
    photo.set_defaults(handler=_from_photo)


def _generate(args: argparse.Namespace) -> int:
    from palpate.explore.seeding import check_seed

    if args.count < 1:
        raise ConfigurationError(f"--count must be at least 1, got {args.count}")
    check_seed(args.seed, "--seed")
    _check_cluster_options(args)
    out = Path(args.out)
    writable_directory(out)
    stem = "config" if args.family == "clusters" else args.family
    paths = [out / f"{stem}_s{args.seed}_{index:03d}.txt" for index in range(args.count)]
    existing = [str(path) for path in paths if path.exists()]
    if existing and not args.force:
        raise ConfigurationError(f"{existing[0]} exists (use --force to overwrite)")
    for index, path in enumerate(paths):
        # Each file has its own stream, so file i is the same whatever --count is.
        configuration, what = _draw(args, np.random.default_rng([args.seed, index]))
        configuration.write(
            path,
            comments=[
                f"palpate configs generate --family {args.family} --seed {args.seed}, file "
                f"{index}: {what}, {configuration.count} beads in all",
                "'o' bead, '.' empty; first line row 9 (far), last line row 0 (near); "
                "column 0 on the left",
            ],
        )
        print(path)
    return 0


def _check_cluster_options(args: argparse.Namespace) -> None:
    """Refuse a cluster option under its own name (the generator's names are its arguments')."""
    import math

    if args.clusters < 1:
        raise ConfigurationError(f"--clusters must be at least 1, got {args.clusters}")
    if not (math.isfinite(args.beads) and args.beads >= 1):
        raise ConfigurationError(f"--beads must be a number of at least 1, got {args.beads:g}")
    if not (math.isfinite(args.spread) and args.spread >= 0):
        raise ConfigurationError(f"--spread must be a finite number >= 0, got {args.spread:g}")
    if args.separation < 0:
        raise ConfigurationError(f"--separation must be 0 or more, got {args.separation}")


def _draw(args: argparse.Namespace, rng: np.random.Generator) -> tuple[Any, str]:
    """One configuration of the requested family, and what it is in words."""
    from palpate.sim.families import generate_family
    from palpate.sim.plate import generate

    if args.family != "clusters":
        return generate_family(args.family, rng), f"the {args.family} family"
    configuration = generate(
        rng,
        clusters=args.clusters,
        beads_mean=args.beads,
        beads_spread=args.spread,
        min_separation=args.separation,
    )
    return configuration, f"{args.clusters} clusters of about {args.beads:g} beads"


def _show(args: argparse.Namespace) -> int:
    from palpate.sim.plate import BeadConfiguration

    if args.png and Path(args.png).suffix.lower() != ".png":
        raise ConfigurationError(f"--png wants a .png file name, got {args.png!r}")
    path = configuration_path(args.file)  # a bundled name works as in palpate run
    configuration = BeadConfiguration.read(path)
    print(path.name)
    print(configuration.with_rulers())
    groups = configuration.groups()
    print(
        f"beads: {configuration.count} in {groups} group{'' if groups == 1 else 's'} "
        "(row/column touching)"
    )
    if args.png:
        import cv2

        from palpate.sim.drawing import draw_configuration

        image = draw_configuration(configuration, title=path.name)
        if not cv2.imwrite(args.png, image):
            raise OSError(f"could not write {args.png} (is it a writable .png path?)")
        print(f"wrote {args.png}")
    return 0


def _tags(args: argparse.Namespace) -> int:
    from palpate.sim.tags import FAMILY, TagLayout, write_tag_sheet

    layout = TagLayout(size_mm=args.size)
    path = write_tag_sheet(args.out, layout)
    print(
        f"wrote {path}: AprilTag {FAMILY} tags {layout.ids[0]} and {layout.ids[1]}, "
        f"{layout.size_mm:g} mm; print at 100 %, cut the cards out and butt them against the "
        "plate's left and right ends, flush with its near edge"
    )
    return 0


def _from_photo(args: argparse.Namespace) -> int:
    import time

    import cv2

    from palpate.sim.photo import PlateNotFound, read_photo, write_overlay
    from palpate.sim.tags import TagLayout

    out = Path(args.out)
    if out.exists() and not args.force:
        raise ConfigurationError(f"{out} exists (use --force to overwrite)")
    overlay_path = Path(args.overlay) if args.overlay else out.with_name(out.stem + "-overlay.png")
    if overlay_path.suffix.lower() != ".png":
        raise ConfigurationError(f"--overlay wants a .png file name, got {str(overlay_path)!r}")
    photo = Path(args.photo)
    if not photo.is_file():
        what = "a directory, not a photo" if photo.is_dir() else "no such file"
        raise ConfigurationError(f"{args.photo}: {what}")
    image = cv2.imread(args.photo, cv2.IMREAD_COLOR)
    if image is None:
        raise ConfigurationError(f"{args.photo}: not an image (PNG, JPEG, ...) that can be read")
    started = time.perf_counter()
    try:
        reading = read_photo(image, TagLayout(size_mm=args.size))
    except PlateNotFound as error:
        raise PlateNotFound(f"{args.photo}: {error}") from None
    elapsed = time.perf_counter() - started
    configuration = reading.configuration
    configuration.write(
        out,
        comments=[
            f"read from the photo {Path(args.photo).name} by palpate configs from-photo: "
            f"{configuration.count} beads",
            "'o' bead, '.' empty; first line row 9 (far), last line row 0 (near); "
            "column 0 on the left",
        ],
    )
    write_overlay(overlay_path, image, reading)
    print(
        f"plate located by {reading.located_by}: {reading.holes_found} holes fit to "
        f"{reading.fit_rms_mm:.2f} mm RMS ({elapsed:.2f} s)"
    )
    print(configuration.with_rulers())
    print(f"beads: {configuration.count} in {configuration.groups()} groups -> {out}")
    print(f"overlay to check against the photo: {overlay_path}")
    if reading.margin < 0.03:
        print("warning: some hole's colour is close to the bead/empty threshold; check the overlay")
    return 0
