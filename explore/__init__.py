"""palpate's method: find hard objects hidden in soft material by touch, and map their shape.

The contract (`Touch`, `Rig`, `Workspace`) lives in `explore.rig`; everything else builds on it.
"""

from palpate import __version__
from palpate.explore.errors import (
    ConfigurationError,
    DataError,
    PalpateError,
    RigError,
    TruncatedRecordError,
    WorkspaceError,
)
from palpate.explore.rig import (
    Grid,
    GroundTruth,
    GroundTruthSource,
    ObjectRegion,
    Resumption,
    Rig,
    RigBase,
    SensorFootprint,
    Touch,
    Workspace,
)

__all__ = [
    "ConfigurationError",
    "DataError",
    "Grid",
    "GroundTruth",
    "GroundTruthSource",
    "ObjectRegion",
    "PalpateError",
    "Resumption",
    "Rig",
    "RigBase",
    "RigError",
    "SensorFootprint",
    "Touch",
    "TruncatedRecordError",
    "Workspace",
    "WorkspaceError",
    "__version__",
]
