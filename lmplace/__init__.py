"""lmplace: place indistinguishable artificial landmarks so that laser Monte Carlo localization
stops confusing look-alike places (Meyer-Delius et al., ICRA 2011), and measure the gain.

The public surface is re-exported here; implementations live in small private modules.
"""

from __future__ import annotations

__version__ = "0.1.0"

from typing import TYPE_CHECKING  # noqa: E402

from lmplace._lazy import lazy_exports  # noqa: E402
from lmplace.errors import InputError, LmplaceError, UnknownPluginError  # noqa: E402

if TYPE_CHECKING:
    from lmplace.hookspecs import hookimpl
    from lmplace.options import Option
    from lmplace.registry import get_registry, reset_registry
    from lmplace.types import (
        DistanceGrid,
        FreeSpace,
        Placement,
        Raster,
        Scan,
        ScanBatch,
        Sites,
        StateSpace,
    )

# Imported on first access, so that `import lmplace` (and `lmplace --version`) does not pay
# for numpy and pluggy.
__getattr__, __dir__ = lazy_exports(__name__, {
    "lmplace.hookspecs": ["hookimpl"],
    "lmplace.options": ["Option"],
    "lmplace.registry": ["get_registry", "reset_registry"],
    "lmplace.types": ["DistanceGrid", "FreeSpace", "Placement", "Raster", "Scan", "ScanBatch",
                      "Sites", "StateSpace"],
}, globals())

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
