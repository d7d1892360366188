"""Sensor models. The per-beam term of the likelihood field (:func:`beam_term`, Thrun table 6.3)
is public for sensor plugins that reuse it (docs/plugins.md, "Sensors")."""

from lmplace.sensing._kernels import COMBINATIONS, beam_term, beam_value

__all__ = ["COMBINATIONS", "beam_term", "beam_value"]
