"""A minimal lmplace plugin: the ``farthest-point`` placer and the ``ray-beam`` sensor."""

__all__ = ["BeamModelSensor", "FarthestPointPlacer"]
__version__ = "0.1.0"

#: Imported on first access (PEP 562): lmplace loads the plugin module at start-up, and that
#: must not import the implementations (numpy) before they are used.
_EXPORTS = {"BeamModelSensor": "lmplace_example.beam_sensor",
            "FarthestPointPlacer": "lmplace_example.placer"}


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'lmplace_example' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(_EXPORTS[name]), name)


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
