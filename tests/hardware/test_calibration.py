import json

import pytest

from palpate.explore.errors import ConfigurationError
from palpate.explore.rig import SensorFootprint
from palpate.hardware.calibration import (
    default_calibration_path,
    load_calibration,
    parse_calibration,
    with_footprint,
)

DEFAULT = default_calibration_path().read_text()


def _error(text: str) -> ConfigurationError:
    with pytest.raises(ConfigurationError) as error:
        parse_calibration(text, "rig.toml")
    return error.value


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


def test_default_calibration_loads_and_describes_itself():
    c = load_calibration(default_calibration_path())
    assert c.press.press_z_mm == pytest.approx(0.7)
    assert c.workspace.width == 300.0 and c.workspace.height == pytest.approx(90.4)
    assert c.camera.exposure is None and c.camera.output_px == 640
    assert c.depth.model is None and c.depth.replay_dir is None
    assert len(c.sha256) == 64 and c.source.endswith("default.toml")
    json.dumps(c.describe())


def test_unknown_key_names_file_line_and_key():
    text = DEFAULT.replace("dwell_s = 0.3", "dwell_s = 0.3\ndwel_s = 0.2")
    error = _error(text)
    assert (error.path, error.line, error.key) == (
        "rig.toml",
        _line_of(text, "dwel_s ="),
        "press.dwel_s",
    )
    assert "unknown key" in str(error) and str(error).startswith(f"rig.toml:{error.line}:1:")


def test_unknown_and_missing_tables():
    error = _error(DEFAULT.replace("[timeouts]", "[timeout]"))
    assert error.key == "timeout" and "unknown table" in str(error)
    text = DEFAULT[: DEFAULT.index("[timeouts]")]
    assert "missing table [timeouts]" in str(_error(text))


@pytest.mark.parametrize(
    ("old", "new", "key", "message"),
    [
        ("press_depth_mm = 12.0", "press_depth_mm = -1", "press.press_depth_mm", "positive"),
        ('fourcc = "MJPG"', "fourcc = 4", "camera.fourcc", "four ASCII"),
        ('exposure = "auto"', 'exposure = "bright"', "camera.exposure", "'auto'"),
        ("axis_signs = [1, 1, 1]", "axis_signs = [1, 0, 1]", "machine.axis_signs", "1 or -1"),
        ("x_mm = [0.0, 300.0]", "x_mm = [300.0, 0.0]", "workspace.x_mm", "high > low"),
        ("output_px = 640", "output_px = 640.5", "camera.output_px", "integer"),
        (
            "mask_radius_fraction = 0.97",
            "mask_radius_fraction = 1.5",
            "camera.mask_radius_fraction",
            "(0, 1]",
        ),
        ("command_s = 5.0", "command_s = true", "timeouts.command_s", "number"),
        # Finite, but infinite once in mm/min: had been "travel_feed_mm_min must be positive".
        ("travel_mm_s = 40.0", "travel_mm_s = 1e308", "feeds.travel_mm_s", "at most 1000 mm/s"),
        (
            "origin_mm = [-350.0, -200.0, -75.0]",
            "origin_mm = [1, 2]",
            "machine.origin_mm",
            "3 numbers",
        ),
    ],
)
def test_bad_values_name_their_key_and_line(old, new, key, message):
    text = DEFAULT.replace(old, new)
    error = _error(text)
    assert error.key == key and message in str(error)
    assert error.line == _line_of(text, new)


def test_missing_key():
    error = _error(DEFAULT.replace("retract_mm_s = 8.0", ""))
    assert error.key == "feeds.retract_mm_s" and "missing key" in str(error)


def test_cross_checks():
    deep = _error(DEFAULT.replace("press_depth_mm = 12.0", "press_depth_mm = 12.5"))
    assert deep.key == "press.press_depth_mm" and "below the envelope floor" in str(deep)
    low = _error(DEFAULT.replace("safe_z_mm = 25.0", "safe_z_mm = 10.0"))
    assert low.key == "press.safe_z_mm"
    wide = _error(DEFAULT.replace("x_mm = [0.0, 300.0]", "x_mm = [0.0, 310.0]"))
    assert wide.key == "workspace.x_mm" and "inside the envelope" in str(wide)


def test_toml_syntax_errors_have_a_line():
    error = _error(DEFAULT.replace("safe_z_mm = 25.0", "safe_z_mm = = 25.0"))
    assert error.line == _line_of(DEFAULT, "safe_z_mm") and "not valid TOML" in str(error)


def test_depth_table(tmp_path):
    text = DEFAULT + '\n[depth]\nreplay_dir = "recorded"\n'
    path = tmp_path / "rig.toml"
    path.write_text(text)
    assert load_calibration(path).depth.replay_dir == (tmp_path / "recorded").resolve()
    both = text.replace('replay_dir = "recorded"', 'model = "a.b:c"\nreplay_dir = "recorded"')
    assert _error(both).key == "depth.replay_dir"
    assert _error(DEFAULT + '\n[depth]\nmodel = "no colon"\n').key == "depth.model"


def test_unreadable_file(tmp_path):
    with pytest.raises(ConfigurationError, match="cannot read"):
        load_calibration(tmp_path / "missing.toml")


def test_bytes_that_are_not_utf8_name_the_file_and_line(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_bytes(DEFAULT.encode() + b"\n# caf\xe9 latte\n")
    with pytest.raises(ConfigurationError) as error:
        load_calibration(path)
    assert error.value.line == DEFAULT.count("\n") + 2
    assert str(error.value).startswith(f"{path}:{error.value.line}: not a UTF-8 text file")


def test_a_nul_in_a_path_is_a_configuration_error():
    error = _error(DEFAULT + '\n[depth]\nreplay_dir = "rec\\u0000orded"\n')
    assert error.key == "depth.replay_dir" and "NUL" in str(error)


FOOTPRINT_TABLE = """
[footprint]
press_depth_mm = 12.0
offsets_mm = [0.0, 1.0, 2.0]
felt = [8, 7, 2]
presses = [8, 8, 8]
measured = "bench"
"""


def test_the_footprint_table_is_the_sensors_curve():
    assert parse_calibration(DEFAULT).footprint is None  # optional
    curve = parse_calibration(DEFAULT + FOOTPRINT_TABLE).footprint
    assert curve == SensorFootprint((0.0, 1.0, 2.0), (8, 7, 2), (8, 8, 8), 12.0, curve.source)
    assert curve.source == "rig calibrate (bench)"
    more = _error(DEFAULT + FOOTPRINT_TABLE.replace("felt = [8, 7, 2]", "felt = [9, 7, 2]"))
    assert more.key == "footprint" and "at most as many felt" in str(more)
    deep = _error(DEFAULT + FOOTPRINT_TABLE.replace("= 12.0", "= 11.0"))
    assert deep.key == "footprint.press_depth_mm" and "rig calibrate" in str(deep)
    empty = _error(DEFAULT + FOOTPRINT_TABLE.replace("[0.0, 1.0, 2.0]", "[]"))
    assert empty.key == "footprint.offsets_mm"


def test_with_footprint_appends_the_table_then_replaces_it():
    first = SensorFootprint((0.0, 1.0), (5, 1), (5, 5), 12.0)
    written = with_footprint(DEFAULT, first, 'day "1"', "rig.toml")
    assert written.startswith(DEFAULT.rstrip("\n"))  # the rest of the file as it was
    assert parse_calibration(written).footprint.felt == (5, 1)
    second = SensorFootprint((0.0, 1.0, 2.0), (5, 4, 0), (5, 5, 5), 12.0)
    again = with_footprint(written, second, "day 2", "rig.toml")
    assert again.count("\n[footprint]") == 1
    parsed = parse_calibration(again).footprint
    assert parsed.felt == (5, 4, 0) and parsed.source == "rig calibrate (day 2)"
    with pytest.raises(ConfigurationError, match="press_depth_mm"):
        with_footprint(DEFAULT, SensorFootprint((0.0,), (1,), (1,), 11.0), "x", "rig.toml")
