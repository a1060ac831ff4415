import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from palpate.explore import Workspace
from palpate.sim.contact import ContactModel
from palpate.sim.depth import RangefinderDepth, ReliefCache, open_depth_pass
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration
from palpate.sim.scene import load_scene, park_position

PLATE = PlateGeometry()
CONFIG = BeadConfiguration.from_holes([(4, 10), (4, 11), (6, 20)])
BEAD_X, BEAD_Y = CONFIG.centres_mm(PLATE)[0]


def _pass(config=CONFIG, params=None):
    params = params or SensorParams()
    model = load_scene(config, PLATE, params)
    return RangefinderDepth(model, park_position(PLATE), PLATE.tip_z_mm)


@pytest.fixture(scope="module")
def direct():
    return _pass()


def _centre(image):
    n = image.shape[0]
    return image[n // 2 - 1 : n // 2 + 1, n // 2 - 1 : n // 2 + 1]


def test_relief_sees_bead_tops_plate_and_empty_holes(direct):
    assert _centre(direct.relief(BEAD_X, BEAD_Y)).max() == pytest.approx(4.2, abs=0.02)
    empty_x, empty_y = PLATE.hole_x_mm(3), PLATE.hole_y_mm(1)
    np.testing.assert_allclose(_centre(direct.relief(empty_x, empty_y)), -3.0, atol=1e-6)
    # Between holes the plate's top surface: neither the dome (0.7 mm) nor the foam (12.7 mm).
    between = direct.relief(empty_x + 4.25, empty_y + 4.25)
    np.testing.assert_allclose(_centre(between), 0.0, atol=1e-6)


def test_foam_and_dome_are_invisible_to_the_depth_pass(direct):
    for x, y in [(BEAD_X, BEAD_Y), (150.0, 45.0), (0.0, 0.0), (300.0, 90.4)]:
        relief = direct.relief(x, y)
        assert relief.max() <= PLATE.bead_top_z_mm + 1e-6
        assert relief.min() >= -PLATE.thickness_mm - 1e-6


def test_relief_follows_the_touch_pixel_convention(direct):
    # Press 5 mm left of and 3 mm below a lone bead: it appears right of and above the centre.
    lone_x, lone_y = CONFIG.centres_mm(PLATE)[2]
    relief = direct.relief(lone_x - 5.0, lone_y - 3.0)
    v, u = np.unravel_index(np.argmax(relief), relief.shape)
    n, pitch = direct.size_px, direct.mm_per_px
    assert u == pytest.approx((n - 1) / 2 + 5.0 / pitch, abs=1.0)
    assert v == pytest.approx((n - 1) / 2 - 3.0 / pitch, abs=1.0)


def test_cache_on_its_lattice_equals_the_direct_pass(direct):
    cache = ReliefCache(_pass(), Workspace())
    n, pitch = cache.size_px, cache.mm_per_px
    x = cache._x0 + (3 * n + (n - 1) / 2) * pitch
    y = cache._y0 - (2 * n + (n - 1) / 2) * pitch
    np.testing.assert_array_equal(cache.relief(x, y), direct.relief(x, y))
    assert 0 < cache.tiles_built < cache.tile_count


def test_cache_off_lattice_gives_the_same_deformation(direct):
    cache = ReliefCache(_pass(), Workspace())
    contact = ContactModel(SensorParams(), PLATE)
    for x, y in [(BEAD_X + 1.234, BEAD_Y - 0.77), (BEAD_X + 6.1, BEAD_Y + 2.3), (7.5, 80.0)]:
        a = contact.deformation(direct.relief(x, y))
        b = contact.deformation(cache.relief(x, y))
        assert np.abs(a - b).max() < 0.05


def test_cache_does_not_depend_on_press_order():
    lazy, eager = ReliefCache(_pass(), Workspace()), ReliefCache(_pass(), Workspace())
    eager.build_all()
    lazy.relief(290.0, 5.0)
    assert eager.tiles_built == eager.tile_count
    for x, y in [(BEAD_X + 0.3, BEAD_Y), (12.3, 45.6)]:
        np.testing.assert_array_equal(lazy.relief(x, y), eager.relief(x, y))


def test_auto_renderer_without_opengl_is_the_rangefinder(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    params = SensorParams(contact_px=32)
    model = load_scene(CONFIG, PLATE, params)
    chosen = open_depth_pass("auto", model, park_position(PLATE), PLATE.tip_z_mm)
    assert isinstance(chosen, RangefinderDepth)


_GL_SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    from palpate.sim.contact import ContactModel
    from palpate.sim.depth import OpenGLDepth, RangefinderDepth, open_depth_pass
    from palpate.sim.geometry import PlateGeometry
    from palpate.sim.params import SensorParams
    from palpate.sim.plate import BeadConfiguration
    from palpate.sim.scene import load_scene, park_position

    plate, params = PlateGeometry(), SensorParams()
    config = BeadConfiguration.from_holes([(4, 10), (4, 11), (6, 20)])
    args = (park_position(plate), plate.tip_z_mm)
    try:
        gl = open_depth_pass("opengl", load_scene(config, plate, params), *args)
    except Exception as error:
        print(error)
        sys.exit(3)
    assert isinstance(gl, OpenGLDepth)
    rays = RangefinderDepth(load_scene(config, plate, params), *args)
    contact = ContactModel(params, plate)
    for x, y in [(94.75, 40.95), (180.0, 58.0), (20.0, 10.0)]:
        diff = np.abs(gl.relief(x, y) - rays.relief(x, y))
        # Rasterized rims of beads and holes land a pixel apart; everything else agrees, and the
        # gel's deformation, which is what the sensor reports, agrees everywhere.
        assert np.mean(diff < 0.01) > 0.93, np.mean(diff < 0.01)
        assert np.median(diff) < 1e-3
        gel = contact.deformation(gl.relief(x, y)) - contact.deformation(rays.relief(x, y))
        assert np.abs(gel).max() < 0.05
    gl.close()
    print("ok")
    """
)


def test_opengl_depth_agrees_with_the_rangefinder():
    env = dict(os.environ, MUJOCO_GL="egl")
    done = subprocess.run(
        [sys.executable, "-c", _GL_SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    if done.returncode == 3:
        pytest.skip(f"no EGL OpenGL on this machine: {done.stdout.strip()}")
    assert done.returncode == 0, done.stderr
    assert "ok" in done.stdout


def test_blank_tiles_are_copied_and_the_others_rendered():
    blank = ReliefCache(_pass(BeadConfiguration.empty()), Workspace())
    free = np.zeros(blank.tiles, dtype=bool)
    free[0, :] = True  # no bead of CONFIG reaches the top row of tiles (row 0 is at +y)
    cache = ReliefCache(_pass(), Workspace(), blank=blank, free=free)
    cache.build_all()
    assert blank.tiles_built == blank.tiles[1]  # the blank rendered just the copied tiles
    for col in range(blank.tiles[1]):
        assert np.shares_memory(blank.tile(0, col), blank._image)
        np.testing.assert_array_equal(cache.tile(0, col), blank.tile(0, col))
    # The beads' tile is this scene's own render, not the blank's.
    side = cache.size_px * cache.mm_per_px
    row, col = int((cache._y0 - BEAD_Y) / side), int((BEAD_X - cache._x0) / side)
    assert row > 0
    own = ReliefCache(_pass(), Workspace())
    np.testing.assert_array_equal(cache.tile(row, col), own.tile(row, col))
    assert cache.tile(row, col).max() > blank.tile(row, col).max() + 4.0


def test_a_blank_on_another_lattice_is_refused():
    blank = ReliefCache(_pass(BeadConfiguration.empty()), Workspace(0.0, 200.0, 0.0, 90.4))
    with pytest.raises(ValueError, match="another lattice"):
        ReliefCache(_pass(), Workspace(), blank=blank)


def test_tile_extent_holds_the_centres_of_the_tiles_pixels():
    cache = ReliefCache(_pass(), Workspace())
    n, pitch = cache.size_px, cache.mm_per_px
    extent = cache.tile_extent(1, 2)
    # The tile's pass is centred on its extent; its first and last pixels sit on the edges.
    x = cache._x0 + (2 * n + (n - 1) / 2) * pitch
    y = cache._y0 - (1 * n + (n - 1) / 2) * pitch
    assert (extent.x_min + extent.x_max) / 2 == pytest.approx(x)
    assert (extent.y_min + extent.y_max) / 2 == pytest.approx(y)
    assert extent.width == pytest.approx((n - 1) * pitch)
    assert cache.tile_extent(1, 3).x_min == pytest.approx(extent.x_max + pitch)
