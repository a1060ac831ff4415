"""`palpate configs`: the bundled plates, showing, generating and reading a photo.

Also tests `sim.drawing` (no test file of its own).
"""

import cv2
import numpy as np
import pytest

from palpate.cli import main
from palpate.sim.plate import BeadConfiguration, bundled_configurations


def test_generate_writes_reproducible_files_and_prints_their_paths(tmp_path, capsys):
    assert main(["configs", "generate", "--count", "3", "--seed", "5", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    paths = sorted(tmp_path.glob("*.txt"))
    assert printed == [str(p) for p in paths] and len(paths) == 3
    configs = [BeadConfiguration.read(p) for p in paths]
    assert all(c.groups() == 3 for c in configs)
    assert len(set(configs)) == 3
    # File i is the same whatever --count is.
    again = tmp_path / "again"
    assert main(["configs", "generate", "--count", "1", "--seed", "5", "--out", str(again)]) == 0
    assert BeadConfiguration.read(next(again.glob("*.txt"))) == configs[0]


def test_generate_options_and_refusals(tmp_path, capsys):
    args = ["configs", "generate", "--count", "1", "--out", str(tmp_path)]
    assert main([*args, "--clusters", "2", "--beads", "10", "--spread", "0"]) == 0
    assert BeadConfiguration.read(next(tmp_path.glob("*.txt"))).count == 20
    assert main(args) == 2
    assert "exists" in capsys.readouterr().err
    assert main([*args, "--force"]) == 0
    assert main([*args, "--force", "--clusters", "12"]) == 2
    assert main(["configs", "generate", "--count", "0", "--out", str(tmp_path)]) == 2


def test_show_prints_rulers_and_count_and_draws_a_png(tmp_path, capsys):
    plate_file = bundled_configurations()[2]
    png = tmp_path / "plate.png"
    assert main(["configs", "show", str(plate_file), "--png", str(png)]) == 0
    out = capsys.readouterr().out
    config = BeadConfiguration.read(plate_file)
    assert config.with_rulers() in out
    assert f"beads: {config.count} in 3 groups" in out
    image = cv2.imread(str(png))
    assert image is not None and image.shape[1] > image.shape[0] > 300


@pytest.mark.parametrize(
    ("text", "where"), [("..o\n", ":1:4: "), ("." * 34 + "\n" + "x" * 34 + "\n", ":2:1: ")]
)
def test_show_reports_a_malformed_file_in_one_line(tmp_path, capsys, text, where):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    assert main(["configs", "show", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}{where}" in err


def test_show_wants_a_png_name(tmp_path, capsys):
    plate_file = bundled_configurations()[0]
    assert main(["configs", "show", str(plate_file), "--png", str(tmp_path / "x.jpg")]) == 2
    assert ".png" in capsys.readouterr().err


def test_configs_tags_and_from_photo(tmp_path, capsys):
    import cv2
    import numpy as np

    from palpate.sim.photo_render import render_photo
    from palpate.sim.plate import BeadConfiguration, generate

    assert main(["configs", "tags", "--out", str(tmp_path / "tags.png")]) == 0
    assert "AprilTag 36h11 tags 0 and 1, 30 mm" in capsys.readouterr().out
    truth = generate(np.random.default_rng(11))
    photo = tmp_path / "plate.jpg"
    cv2.imwrite(str(photo), render_photo(truth, 11).image)
    plate = tmp_path / "plate.txt"
    assert main(["configs", "from-photo", str(photo), "--out", str(plate)]) == 0
    out = capsys.readouterr().out
    assert "plate located by tags 0 and 1: 340 holes fit to" in out
    assert f"beads: {truth.count} in" in out
    assert BeadConfiguration.read(plate) == truth
    assert cv2.imread(str(tmp_path / "plate-overlay.png")).shape == (1200, 1600, 3)
    assert main(["configs", "from-photo", str(photo), "--out", str(plate)]) == 2
    assert "exists" in capsys.readouterr().err

    empty = tmp_path / "bed.png"
    cv2.imwrite(str(empty), np.full((600, 800, 3), 80, np.uint8))
    assert main(["configs", "from-photo", str(empty), "--out", str(tmp_path / "x.txt")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith(f"palpate: error: {empty}: no plate")


def test_show_takes_a_bundled_name_and_draws_a_legend_and_rulers(tmp_path, capsys):
    png = tmp_path / "c01.png"
    assert main(["configs", "show", "c01", "--png", str(png)]) == 0
    assert "beads: 103 in 3 groups" in capsys.readouterr().out
    image = cv2.imread(str(png))
    plate_top = 64  # the drawing's top margin holds the title and the legend
    bead = np.all(image[:plate_top] == (40, 30, 200), axis=-1)
    assert bead.sum() > 50  # the legend's bead
    assert image.shape[0] > 90.4 * 4 + 120  # room for the hole numbers and the mm ruler


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--beads", "0"], "--beads must be a number of at least 1, got 0"),
        (["--spread", "nan"], "--spread must be a finite number >= 0, got nan"),
        (["--separation", "-1"], "--separation must be 0 or more, got -1"),
        (["--clusters", "0"], "--clusters must be at least 1, got 0"),
        (["--separation", "100"], "could not fit 3 clusters"),  # had been a numpy traceback
    ],
)
def test_generate_names_its_own_options(tmp_path, capsys, extra, says):
    args = ["configs", "generate", "--count", "1", "--out", str(tmp_path / "out"), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"palpate: error: {says}") and err.count("\n") == 1, err
    assert "beads_mean" not in err and "min_separation" not in err


def test_generate_into_a_file_says_so(tmp_path, capsys):
    (tmp_path / "FILE").write_text("")
    assert main(["configs", "generate", "--count", "1", "--out", str(tmp_path / "FILE")]) == 2
    assert (
        capsys.readouterr().err
        == f"palpate: error: --out {tmp_path / 'FILE'} is a file, not a directory\n"
    )


def test_a_missing_photo_and_a_directory_as_a_plate_are_named_as_such(tmp_path, capsys):
    out = str(tmp_path / "plate.txt")
    assert main(["configs", "from-photo", str(tmp_path / "none.jpg"), "--out", out]) == 2
    assert capsys.readouterr().err.endswith("none.jpg: no such file\n")
    assert main(["configs", "from-photo", str(tmp_path), "--out", out]) == 2
    assert capsys.readouterr().err.endswith(": a directory, not a photo\n")
    assert main(["configs", "show", str(tmp_path)]) == 2
    assert (
        capsys.readouterr().err == f"palpate: error: {tmp_path} is a directory, not a plate file\n"
    )
