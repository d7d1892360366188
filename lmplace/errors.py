"""Exceptions that reach the user as one clear line.

The CLI prints ``str(error)`` of any :class:`LmplaceError` and exits with status 2; library callers
can catch them as :class:`ValueError`.
"""

from __future__ import annotations

from os import PathLike


class LmplaceError(ValueError):
    """Base class of every error lmplace raises on purpose."""


class InputError(LmplaceError):
    """Bad user input: names the file (if any), the field and what was expected.

    Parameters
    ----------
    message : str
        What was expected and what was found, e.g. ``"expected a number > 0, got -1"``.
    source : str or path, optional
        The file the value came from.
    field : str, optional
        The key, option or parameter name.
    """

    def __init__(self, message: str, *, source: str | PathLike | None = None,
                 field: str | None = None):
        self.source = None if source is None else str(source)
        self.field = field
        self.detail = message
        parts = [p for p in (self.source, self.field) if p]
        super().__init__(": ".join([*parts, message]))


class UnknownPluginError(LmplaceError):
    """A plugin name that no installed plugin registered."""


class DuplicatePluginError(LmplaceError):
    """Two plugins registered the same name for one kind."""


class ResourceError(LmplaceError):
    """A request that would exceed memory or another limit; says how to shrink it."""
