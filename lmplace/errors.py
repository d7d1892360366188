"""Exceptions that reach the user as one clear line.

The CLI prints ``str(error)`` of any :class:`LmplaceError` and exits with status 2; library callers
can catch them as :class:`ValueError`.
"""

from __future__ import annotations

from os import PathLike

#: Longest message an error or warning prints; longer ones (an expanded YAML value, a huge
#: literal) keep their start and end around a marker (docs/reliability.md).
MAX_MESSAGE_CHARS = 400


def shorten(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` on one line, at most ``limit`` characters (the middle elided)."""
    text = " ".join(str(text).splitlines())
    if len(text) <= limit:
        return text
    keep = max(limit - 40, 20)
    return f"{text[:keep * 3 // 4]} ...[{len(text) - keep:,} characters omitted]... " \
           f"{text[-(keep // 4):]}"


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
        super().__init__(shorten(": ".join([*parts, str(message)])))


class UnknownPluginError(LmplaceError):
    """A plugin name that no installed plugin registered."""


class DuplicatePluginError(LmplaceError):
    """Two plugins registered the same name for one kind."""


class ResourceError(LmplaceError):
    """A request that would exceed memory or another limit; says how to shrink it."""


class StudyLockedError(LmplaceError):
    """Another live process holds a study folder's lock."""


class Interrupted(Exception):  # noqa: N818 - reads as what happened, like KeyboardInterrupt
    """The user interrupted a run (Ctrl-C or SIGTERM); the CLI prints it and exits 130.

    Not a :class:`ValueError`: library callers that catch bad input must not swallow it.

    Parameters
    ----------
    message : str
        What was done and how to resume, e.g. ``"interrupted; 12 of 40 trials done"``.
    """


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is, or was raised because of, a KeyboardInterrupt: Ctrl-C that lands in
    a compiled callback (numba's unpickler) surfaces as a ``SystemError`` caused by it."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class LmplaceWarning(UserWarning):
    """A harmless but suspicious input (a mis-thresholded map, negative log ranges); the CLI
    prints it as one ``warning:`` line."""
