"""Import Open3D once, turning a failed import into one clear :class:`LmplaceError` line."""

from __future__ import annotations

from types import ModuleType

from lmplace.errors import LmplaceError

_MODULE: ModuleType | None = None


def explain_import_error(exc: BaseException) -> LmplaceError:
    """The error to raise when ``import open3d`` failed with ``exc``."""
    text = str(exc)
    if "libusb" in text:
        return LmplaceError(
            f"open3d cannot load the system library libusb-1.0 ({text}); install it with "
            "'sudo apt-get install libusb-1.0-0' (Debian/Ubuntu) or your system's libusb package")
    if isinstance(exc, ModuleNotFoundError) and (exc.name or "").split(".")[0] == "open3d":
        return LmplaceError(
            "the Python package open3d is not installed; install the CPU wheel with "
            "'pip install open3d-cpu' (or 'pip install lmplace-open3d')")
    return LmplaceError(f"open3d failed to import: {type(exc).__name__}: {text}")


def open3d() -> ModuleType:
    """The ``open3d`` module (imported on first use, with quiet logging).

    Raises
    ------
    LmplaceError
        Saying exactly what is missing (the open3d wheel or the libusb-1.0 system library).
    """
    global _MODULE
    if _MODULE is None:
        try:
            import open3d as o3d
        except (ImportError, OSError) as exc:
            raise explain_import_error(exc) from None
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        _MODULE = o3d
    return _MODULE
