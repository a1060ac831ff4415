"""Map snapshots for headless watching: a PNG of the maps in the run directory every N presses.

`MapSnapshots` is an episode observer; ``watch/latest.png`` is replaced atomically, so an image
viewer pointed at it follows the run, and ``watch/maps_NNNNN.png`` keeps each snapshot.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from palpate.explore.errors import ConfigurationError
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.views.pictures import map_panels, png_bytes

if TYPE_CHECKING:
    from palpate.explore.episode import Episode, Step

__all__ = ["MapSnapshots", "maps_picture"]

log = logging.getLogger(__name__)


def maps_picture(episode: Episode, mask: str = "clusters") -> np.ndarray:
    """The episode's current maps as probability | variance | truth panels, RGB uint8, +y up.

    Titled with the press count and phase, a colour bar under each map. Variance is shown
    relative to the current fit's prior variance (amplitude squared), the largest it can be, so
    that 1 means nothing is known there.

    Args:
        episode: The episode.
        mask: The ground truth's mask in the truth panel (``clusters`` or ``beads``).
    """
    probability, variance = episode.maps()
    prior_variance = episode.gp.theta[1] ** 2
    truth = None if episode.truth is None else episode.truth.mask(mask)
    phases = [record.phase for record in episode.records]
    presses = np.array(episode.presses).reshape(-1, 2)
    title = f"press {len(phases)} of {episode.budget.total}" + (f", {phases[-1]}" if phases else "")
    return map_panels(
        probability, variance / prior_variance, truth, episode.grid, presses, phases, title
    )


class MapSnapshots:
    """Writes the maps as PNG into the run directory every ``every`` presses and at the last.

    Args:
        run: The run directory (its ``run.json`` need not exist yet), the one the episode
            records in.
        every: Presses between snapshots (at least 1).

    Raises:
        ConfigurationError: ``every`` is below 1.
    """

    def __init__(self, run: RunDirectory, every: int) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ConfigurationError(f"map snapshots need every >= 1 presses, got {every!r}")
        self.run = run
        self.every = every
        self.written = 0

    def observe(self, episode: Episode, step: Step) -> None:
        """Write a snapshot when this press is due (every ``every``-th, and the last)."""
        count = len(episode.presses)
        if count % self.every and episode.state is not None:
            return
        self.run.write_picture(f"maps_{count:05d}", png_bytes(maps_picture(episode)))
        self.written += 1
        log.debug("map snapshot after %d presses in %s", count, self.run.path)
