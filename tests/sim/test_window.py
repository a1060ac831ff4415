"""The human render mode: a pygame window (SDL's dummy video driver here), and its missing extra."""

import importlib.util
import sys

import gymnasium
import numpy as np
import pytest

from palpate.explore import ConfigurationError
from palpate.explore.views.watch import maps_picture
from palpate.sim.env import ENV_ID, EmbeddedBeadsEnv
from palpate.sim.window import PictureWindow
from tests.sim.test_env import FAST, SENSOR, SMALL

needs_pygame = pytest.mark.skipif(
    importlib.util.find_spec("pygame") is None, reason="needs the [human] extra (pygame)"
)


@pytest.fixture
def headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # a window with no screen


def test_without_pygame_the_constructor_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame fails
    with pytest.raises(ConfigurationError, match=r"pip install 'palpate\[human\]'") as error:
        EmbeddedBeadsEnv(render_mode="human")
    assert error.value.key == "render_mode"
    EmbeddedBeadsEnv(render_mode="rgb_array").close()  # the other modes need nothing


@needs_pygame
def test_human_mode_shows_the_maps_picture_at_every_reset_and_step(headless):
    env = gymnasium.make(
        ENV_ID, budget=SMALL, sensor=SENSOR, settings=FAST, deformation_px=32, render_mode="human"
    )
    assert env.metadata["render_fps"] > 0 and "human" in env.metadata["render_modes"]
    base = env.unwrapped
    window = base._window
    assert isinstance(window, PictureWindow) and not window.is_open
    env.reset(seed=0)
    assert window.is_open
    np.testing.assert_array_equal(window.shown(), maps_picture(base.episode, base.mask))
    at_reset = window.shown()
    env.step(np.array([0.1, -0.2]))
    shown = window.shown()
    np.testing.assert_array_equal(shown, maps_picture(base.episode, base.mask))
    assert not np.array_equal(shown, at_reset)  # the press count and the maps moved on
    assert env.render() is None  # human rendering returns nothing
    env.close()
    assert not window.is_open and window.shown().size == 0


@needs_pygame
def test_the_window_follows_the_picture_size_and_reopens_after_close(headless):
    window = PictureWindow("test", fps=1000)
    rng = np.random.default_rng(0)
    for shape in ((40, 60, 3), (30, 20, 3)):
        picture = rng.integers(0, 256, shape, dtype=np.uint8)
        window.show(picture)
        np.testing.assert_array_equal(window.shown(), picture)  # rows are y, not x
    window.close()
    window.show(picture)
    assert window.is_open
    window.close()
