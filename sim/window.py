"""A desktop window showing an environment's pictures (``render_mode="human"``), through pygame.

pygame is the optional extra ``human``: it is imported here only, when a window is asked for.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError

__all__ = ["INSTALL_HINT", "PictureWindow", "require_pygame"]

INSTALL_HINT = (
    "render_mode='human' needs pygame: pip install 'palpate[human]' (or pip install pygame), "
    "or use render_mode='rgb_array'"
)


def require_pygame() -> ModuleType:
    """Import pygame (without its banner on stdout) and return it.

    Raises:
        ConfigurationError: pygame is not installed; the message names the extra.
    """
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        raise ConfigurationError(INSTALL_HINT, key="render_mode") from None
    return pygame


class PictureWindow:
    """A window that shows RGB pictures at most ``fps`` times a second, opened at the first.

    It follows Gymnasium's human rendering: each `show` draws the picture, lets the window
    handle its events (so it stays responsive between steps) and waits out the frame time.

    Args:
        title: The window's caption.
        fps: Frames per second at most (the environment's ``metadata["render_fps"]``).

    Raises:
        ConfigurationError: pygame is not installed (the message names the extra).
    """

    def __init__(self, title: str, fps: float) -> None:
        self._pygame = require_pygame()
        self.title = title
        self.fps = fps
        self._screen: Any = None
        self._clock: Any = None

    @property
    def is_open(self) -> bool:
        """Whether the window is on the screen."""
        return self._screen is not None

    def show(self, picture: np.ndarray) -> None:
        """Draw ``picture`` ((H, W, 3) uint8 RGB), resizing the window to it.

        Raises:
            ConfigurationError: No display to open a window on (the message says what to use).
        """
        pygame = self._pygame
        height, width = picture.shape[:2]
        if self._screen is None or self._screen.get_size() != (width, height):
            try:
                pygame.display.init()
                self._screen = pygame.display.set_mode((width, height))
            except pygame.error as error:
                raise ConfigurationError(
                    f"render_mode='human' could not open a window ({error}); with no display, "
                    "use render_mode='rgb_array'",
                    key="render_mode",
                ) from None
            pygame.display.set_caption(self.title)
            self._clock = pygame.time.Clock()
        # pygame's surfaces are indexed [x, y]: the picture's rows are its y.
        frame = pygame.surfarray.make_surface(np.ascontiguousarray(picture.transpose(1, 0, 2)))
        self._screen.blit(frame, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def shown(self) -> np.ndarray:
        """What the window shows now, (H, W, 3) uint8 RGB (for checks; empty when closed)."""
        if self._screen is None:
            return np.zeros((0, 0, 3), np.uint8)
        return np.ascontiguousarray(self._pygame.surfarray.array3d(self._screen).transpose(1, 0, 2))

    def close(self) -> None:
        """Close the window (a later `show` opens a new one)."""
        if self._screen is not None:
            self._pygame.display.quit()
        self._screen, self._clock = None, None
