"""lmplace: place indistinguishable artificial landmarks so that laser Monte Carlo localization
stops confusing look-alike places (Meyer-Delius et al., ICRA 2011), and measure the gain.

The public surface is re-exported here; implementations live in small private modules.
"""

from __future__ import annotations

__version__ = "0.1.0"

from lmplace.errors import InputError, LmplaceError, UnknownPluginError  # noqa: E402
from lmplace.hookspecs import hookimpl  # noqa: E402
from lmplace.options import Option  # noqa: E402
from lmplace.registry import get_registry, reset_registry  # noqa: E402
from lmplace.types import (  # noqa: E402
    DistanceGrid,
    FreeSpace,
    Placement,
    Raster,
    Scan,
    ScanBatch,
    Sites,
    StateSpace,
)

__all__ = [
    "DistanceGrid",
    "FreeSpace",
    "InputError",
    "LmplaceError",
    "Option",
    "Placement",
    "Raster",
    "Scan",
    "ScanBatch",
    "Sites",
    "StateSpace",
    "UnknownPluginError",
    "__version__",
    "get_registry",
    "hookimpl",
    "reset_registry",
]
