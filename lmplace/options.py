"""Declared plugin options: name, type, default and help, and their validation.

Every registered factory declares the keyword options it takes (docs/design.md, section 5), as
llm's ``Options`` models and tox's typed ``add_config`` do. The declaration is either given at
registration (a list of :class:`Option`) or read from a signature (:func:`options_from`):
annotations give the types, defaults the defaults, and the numpydoc ``Parameters`` section the
help. :meth:`OptionSet.check` then refuses, before any work starts, what the factory would only
refuse later (a ``TypeError`` in a worker): an unknown key (one line naming the key, the plugin,
a "did you mean" and the known keys) or a value of the wrong type (one line naming the key and
the expected type).
"""

from __future__ import annotations

import collections.abc as cabc
import difflib
import importlib
import inspect
import numbers
import os
import re
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from lmplace.errors import InputError

__all__ = ["REQUIRED", "Option", "OptionError", "OptionSet", "describe_type", "options_from",
           "value_matches"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of an option without a default (the caller must give it).
REQUIRED: Any = _Required()


class OptionError(InputError):
    """An option a plugin does not take, or a value of the wrong type."""


@dataclass(frozen=True)
class Option:
    """One keyword option of a plugin factory.

    Parameters
    ----------
    name : str
        The keyword, e.g. ``"fov_deg"``.
    type : type or typing annotation, optional
        ``float``, ``int``, ``bool``, ``str``, ``float | None``, ``tuple[float, ...]``,
        ``Literal["a", "b"]``, a class... ``Any`` (the default) accepts every value.
    default : object, optional
        :data:`REQUIRED` when the caller must give it.
    help : str, optional
        One line for ``lmplace plugins --options`` and docs.
    """

    name: str
    type: Any = Any
    default: Any = REQUIRED
    help: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def matches(self, value: Any) -> bool:
        """Whether ``value`` has this option's type."""
        return value_matches(value, self.type)


@dataclass(frozen=True)
class OptionSet:
    """The options of one plugin; ``open`` when its factory also takes undeclared keywords
    (``**options`` that :func:`options_from` could not follow), so unknown keys pass."""

    options: tuple[Option, ...] = ()
    open: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.options)

    def __iter__(self):
        return iter(self.options)

    def __len__(self) -> int:
        return len(self.options)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def get(self, name: str) -> Option | None:
        for o in self.options:
            if o.name == name:
                return o
        return None

    def without(self, *names: str) -> OptionSet:
        """The same declaration minus ``names`` (options a wrapper sets itself)."""
        return OptionSet(tuple(o for o in self.options if o.name not in names), self.open)

    def check(self, values: Mapping[str, Any], *, owner: str, source=None, prefix: str = "",
              labels: Mapping[str, str] | None = None) -> dict[str, Any]:
        """Validate ``values`` against the declaration; returns them as a dict.

        Parameters
        ----------
        values : mapping
            Keyword options as the factory would receive them.
        owner : str
            The plugin for messages, e.g. ``"sensor 'likelihood-field'"``.
        source : str or path, optional
            The file the options come from (the error's ``source``).
        prefix : str, optional
            Dotted table name put before the key in the error's ``field`` (``"sensor."``).
        labels : mapping, optional
            How the user spelt each key (``{"tau": "--tau"}`` in the CLI); the message names
            the label instead of the key.

        Raises
        ------
        OptionError
            On the first unknown key or wrong type, in one line.
        """
        if not isinstance(values, Mapping):
            raise OptionError(f"expected a table of options for {owner}, got {values!r}",
                              source=source, field=prefix.rstrip(".") or None)
        labels = labels or {}
        for key, value in values.items():
            shown = labels.get(key, f"{prefix}{key}")
            option = self.get(key)
            if option is None:
                if self.open:
                    continue
                raise OptionError(f"{owner} takes no option {labels.get(key, key)!r}"
                                  f"{_suggestion(key, self.names, labels)}",
                                  source=source, field=shown)
            if not option.matches(value):
                raise OptionError(f"expected {describe_type(option.type)} (option "
                                  f"{option.name!r} of {owner}), got {_short(value)}",
                                  source=source, field=shown)
        return dict(values)


def _suggestion(key: str, names: Iterable[str], labels: Mapping[str, str]) -> str:
    names = list(names)
    shown = [labels.get(n, n) for n in names]
    close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
    hint = f"; did you mean {labels.get(close[0], close[0])!r}?" if close else ""
    known = ", ".join(shown) if shown else "none"
    return f"{hint} (known: {known})" if hint else f" (known: {known})"


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# -- types ------------------------------------------------------------------------------------
def _is_none_type(tp: Any) -> bool:
    return tp is None or tp is type(None)


def value_matches(value: Any, tp: Any) -> bool:
    """Whether ``value`` conforms to the annotation ``tp`` (what TOML and the CLI can give).

    Integers are numbers (``1`` is a valid ``float``), booleans are not; lists and tuples are
    both sequences; unresolved string annotations accept everything.
    """
    if tp is Any or tp is inspect.Parameter.empty or isinstance(tp, str | typing.TypeVar):
        return True
    if _is_none_type(tp):
        return value is None
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or isinstance(tp, types.UnionType):
        return any(value_matches(value, a) for a in args)
    if origin is typing.Literal:
        return any(value == a and type(value) is type(a) for a in args)
    if origin is typing.Annotated:
        return value_matches(value, args[0])
    if tp is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if tp is bool:
        return isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if tp in (os.PathLike, cabc.Callable) or origin is cabc.Callable:
        return isinstance(value, str | os.PathLike) if tp is os.PathLike else callable(value)
    seq = origin if origin is not None else tp
    if seq in (tuple, list, cabc.Sequence, cabc.Iterable, cabc.Collection):
        if not isinstance(value, list | tuple):
            return False
        if not args:
            return True
        if seq is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return len(value) == len(args) and all(value_matches(v, a)
                                                    for v, a in zip(value, args, strict=True))
        return all(value_matches(v, args[0]) for v in value)
    if seq in (dict, cabc.Mapping):
        return isinstance(value, Mapping)
    if isinstance(seq, type):
        if issubclass(seq, os.PathLike):  # pathlib.Path: a spec or the CLI gives a string
            return isinstance(value, str | os.PathLike)
        if getattr(seq, "__module__", "") == "numpy" and seq.__name__ == "ndarray":
            return isinstance(value, list | tuple) or isinstance(value, seq)
        return isinstance(value, seq)
    return True


def describe_type(tp: Any) -> str:
    """Words for an annotation: ``float | None`` -> ``"a number or none"``."""
    if tp is Any or tp is inspect.Parameter.empty or isinstance(tp, str):
        return "any value"
    if _is_none_type(tp):
        return "none"
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or isinstance(tp, types.UnionType):
        return " or ".join(dict.fromkeys(describe_type(a) for a in args))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin is typing.Annotated:
        return describe_type(args[0])
    words = {float: "a number", int: "a whole number", bool: "true or false", str: "a string",
             os.PathLike: "a path"}
    if tp in words:
        return words[tp]
    seq = origin if origin is not None else tp
    if seq in (tuple, list, cabc.Sequence, cabc.Iterable, cabc.Collection):
        if args and seq is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return f"a list of {len(args)} values ({', '.join(describe_type(a) for a in args)})"
        return f"a list of {_plural(describe_type(args[0]))}" if args else "a list"
    if seq in (dict, cabc.Mapping):
        return "a table"
    if isinstance(seq, type):
        return f"a {seq.__name__}"
    return str(tp)


def _plural(words: str) -> str:
    for single, many in (("a number", "numbers"), ("a whole number", "whole numbers"),
                         ("a string", "strings"), ("any value", "values")):
        words = words.replace(single, many)
    return words


# -- declarations from signatures -------------------------------------------------------------
def _resolve(target: Any) -> Any:
    """``"package.module:attribute"`` -> the attribute (imported on first use)."""
    if isinstance(target, str):
        module, _, attr = target.partition(":")
        obj = importlib.import_module(module)
        for part in attr.split(".") if attr else ():
            obj = getattr(obj, part)
        return obj
    return target


def _hints(fn: Callable[..., Any]) -> dict[str, Any]:
    """Resolved annotations of ``fn`` (a class: its ``__init__``); one that cannot be resolved
    (a name imported only for type checking) is left out, not the others."""
    target = fn.__init__ if isinstance(fn, type) else fn
    try:
        return typing.get_type_hints(target)
    except Exception:  # noqa: BLE001 - resolve one by one below
        pass
    out = {}
    namespace = getattr(inspect.unwrap(target), "__globals__", {})
    for name, annotation in getattr(target, "__annotations__", {}).items():
        if not isinstance(annotation, str):
            out[name] = annotation
            continue
        try:
            out[name] = eval(annotation, namespace)  # noqa: S307 - an annotation of the plugin
        except Exception:  # noqa: BLE001 - falls back to the default's type
            continue
    return out


_PARAM_LINE = re.compile(r"^(\*{0,2}\w+(?:\s*,\s*\w+)*)\s*:\s*(.*)$")


def _docstring_help(fn: Callable[..., Any]) -> dict[str, str]:
    """First description line of each entry of the numpydoc ``Parameters`` sections.

    A class's base classes are read too (a subclass often documents inherited parameters as a
    group pointing at its base); an entry that documents one parameter alone wins over a
    grouped one, and the most derived class over its bases.
    """
    docs = [inspect.getdoc(fn) or ""]
    if isinstance(fn, type):
        docs = []
        for cls in fn.__mro__[:-1]:
            docs += [cls.__doc__ or "", cls.__dict__.get("__init__", object).__doc__ or ""]
        docs = [inspect.cleandoc(d) for d in docs]
    best: dict[str, tuple[int, str]] = {}
    for doc in docs:
        for name, (group, text) in _parameter_entries(doc).items():
            if name not in best or group < best[name][0]:
                best[name] = (group, text)
    return {name: _first_sentence(text) for name, (_, text) in best.items()}


def _parameter_entries(doc: str) -> dict[str, tuple[int, str]]:
    """``name -> (names in its entry, description)`` of one docstring's Parameters section."""
    out: dict[str, tuple[int, str]] = {}
    lines = doc.splitlines()
    in_params = False
    current: list[str] | None = None
    for i, line in enumerate(lines):
        if line.strip() == "Parameters" and i + 1 < len(lines) and \
                set(lines[i + 1].strip()) == {"-"}:
            in_params = True
            continue
        if not in_params:
            continue
        if i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"} and line.strip():
            in_params = False  # the next section starts
            continue
        m = _PARAM_LINE.match(line)
        names = [n.strip() for n in line.split(":")[0].split(",")]
        if m and not line.startswith(" "):
            current = names
            for name in names:
                out.setdefault(name, (len(names), ""))
        elif current and line.strip():
            for name in current:
                group, text = out[name]
                out[name] = (group, f"{text} {line.strip()}".strip())
        elif not line.strip():
            current = None
    return out


def _first_sentence(text: str, limit: int = 160) -> str:
    end = text.find(". ")
    text = text if end < 0 else text[: end + 1]
    return text if len(text) <= limit else text[: limit - 3] + "..."


def options_from(fn: Any, *, skip: int = 0, exclude: Iterable[str] = ()) -> OptionSet:
    """The keyword options of a callable or class, from its signature.

    Parameters
    ----------
    fn : callable, class or str
        A factory, a class (its ``__init__``), or ``"module:attribute"`` naming one.
    skip : int, optional
        Leading positional parameters the host passes itself (a map's ``path``, a localizer's
        ``map, sensor, landmark_ids``, an engine's ``problem``); they are not options.
    exclude : iterable of str, optional
        More parameter names that are not options.

    Returns
    -------
    OptionSet
        ``open`` when the callable takes ``**kwargs`` (not ``**_ignored``: see the code).
    """
    fn = _resolve(fn)
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return OptionSet((), open=True)
    hints = _hints(fn)
    helps = _docstring_help(fn)
    exclude = set(exclude)
    options = []
    is_open = False
    positional = 0
    for p in sig.parameters.values():
        if p.kind is p.VAR_KEYWORD:
            # ``**_ignored`` (a leading underscore) absorbs what a host passes every plugin of
            # the kind; it does not make the plugin take unknown options
            is_open = is_open or not p.name.startswith("_")
            continue
        if p.kind is p.VAR_POSITIONAL:
            continue
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and positional < skip:
            positional += 1
            continue
        if p.kind is p.POSITIONAL_ONLY or p.name in exclude:
            continue
        default = REQUIRED if p.default is p.empty else p.default
        tp = hints.get(p.name, p.annotation)
        if tp is p.empty or isinstance(tp, str):
            tp = Any if default is REQUIRED or default is None else type(default)
            if tp is int:
                tp = float  # an unannotated ``n=1`` takes any number
        options.append(Option(p.name, tp, default, helps.get(p.name, "")))
    return OptionSet(tuple(options), is_open)


def declare(options: Any, factory: Callable[..., Any], *, skip: int = 0) -> OptionSet:
    """An :class:`OptionSet` from what ``register(..., options=...)`` was given.

    ``None``: the factory's signature; a class, callable or ``"module:attribute"``: that
    signature (a wrapper factory points at the class it forwards to); an :class:`OptionSet`;
    or a sequence of :class:`Option` / ``(name, type, default, help)`` tuples.
    """
    if options is None:
        return options_from(factory, skip=skip)
    if isinstance(options, OptionSet):
        return options
    if isinstance(options, str) or callable(options):
        return options_from(options, skip=skip)
    declared = []
    for o in options:
        if isinstance(o, Option):
            declared.append(o)
        elif isinstance(o, tuple | list) and 1 <= len(o) <= 4 and isinstance(o[0], str):
            declared.append(Option(*o))
        else:
            raise TypeError(f"an option must be an Option or (name, type, default, help), "
                            f"got {o!r}")
    names = [o.name for o in declared]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise TypeError(f"options declared twice: {twice}")
    return OptionSet(tuple(declared))
