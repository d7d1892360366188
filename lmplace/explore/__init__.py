"""A live placement explorer in the browser (``lmplace explore``; docs/explorer.md)."""

from lmplace.explore.server import ExplorerServer, make_server
from lmplace.explore.state import BusyError, ExplorerState, build_explorer

__all__ = ["BusyError", "ExplorerServer", "ExplorerState", "build_explorer", "make_server"]
