"""Bundled data: bead configurations, rig defaults and the samples (`palpate sample`).

Installed as the package ``palpate.assets`` so that a wheel carries the same files a checkout has.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def asset_path(*parts: str) -> Path:
    """Return the path of a bundled asset, e.g. ``asset_path("configurations", "c01.txt")``."""
    return Path(str(resources.files(__name__).joinpath(*parts)))
