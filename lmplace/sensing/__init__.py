"""Sensor models. The per-beam term of the likelihood field (:func:`beam_term`, Thrun table 6.3)
is public for sensor plugins that reuse it (docs/plugins.md, "Sensors")."""

from typing import TYPE_CHECKING

from lmplace._lazy import lazy_exports

if TYPE_CHECKING:
    from lmplace.sensing._kernels import COMBINATIONS, beam_term, beam_value

# Imported on first access (the kernels import numba); the plugin loader imports this package
# at every start-up.
__getattr__, __dir__ = lazy_exports(__name__, {
    "lmplace.sensing._kernels": ["COMBINATIONS", "beam_term", "beam_value"]}, globals())

__all__ = ["COMBINATIONS", "beam_term", "beam_value"]
