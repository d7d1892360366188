"""A live placement explorer in the browser (``lmplace explore``; docs/explorer.md)."""

from typing import TYPE_CHECKING

from lmplace._lazy import lazy_exports

if TYPE_CHECKING:
    from lmplace.explore.server import ExplorerServer, make_server
    from lmplace.explore.state import BusyError, ExplorerState, build_explorer

# Imported on first access: `lmplace explore -h` must not start the engine's imports.
__getattr__, __dir__ = lazy_exports(__name__, {
    "lmplace.explore.server": ["ExplorerServer", "make_server"],
    "lmplace.explore.state": ["BusyError", "ExplorerState", "build_explorer"]}, globals())

__all__ = ["BusyError", "ExplorerServer", "ExplorerState", "build_explorer", "make_server"]
