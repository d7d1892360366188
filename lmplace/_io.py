"""Bounded, checked reading and atomic writing of files (docs/reliability.md).

Reading
    :func:`check_input_file` refuses, in one :class:`~lmplace.errors.InputError` line naming the
    file, a missing path, a folder, a device or pipe (``/dev/zero``) and a file larger than the
    reader's bound, *before* anything is read. :func:`read_bytes` / :func:`read_text` read such
    a file. :func:`load_yaml` is the one YAML parser of the package: PyYAML's safe loader (no
    tags) that also refuses duplicate keys (PyYAML silently keeps the last one) and more than
    :data:`MAX_YAML_ALIASES` aliases (a "billion laughs" document expands exponentially with
    them; map, mask and layout files need none).

Writing
    :func:`atomic_write` writes to a temporary name beside the target and renames it over the
    target only when the write finished, so an interrupt, a kill or a full disk never leaves a
    half-written file under the real name. :func:`output_folder` / :func:`output_file` check an
    output path first (an existing file where a folder belongs, a folder where a file belongs).

Hashing
    :func:`file_digest` is the SHA-256 of a file's content (input files of a study).
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from os import PathLike
from pathlib import Path
from typing import IO, Any

import yaml

from lmplace.errors import InputError
from lmplace.resources import format_bytes

__all__ = ["LOCK_NAME", "MAX_YAML_ALIASES", "MAX_YAML_BYTES", "FolderLock", "atomic_write",
           "check_input_file", "current_umask", "file_digest", "load_yaml", "output_file",
           "output_folder", "read_bytes", "read_text", "read_yaml", "safe_file_name",
           "save_figure", "unique_file_names", "write_bytes_atomic", "write_text_atomic"]

#: Aliases (``*name``) a YAML document may use.
MAX_YAML_ALIASES = 32
#: Size bound of a map / mask YAML (a few hundred bytes in practice).
MAX_YAML_BYTES = 1_000_000


def check_input_file(path: str | PathLike, *, what: str = "file", field: str | None = None,
                     max_bytes: int | None = None) -> int:
    """Check that ``path`` is a readable regular file of at most ``max_bytes``; its size.

    Raises
    ------
    InputError
        Missing, a folder, not a regular file, unreadable, or too large.
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise InputError(f"{what} not found", source=path, field=field) from None
    except NotADirectoryError:
        raise InputError(f"{what} not found (a parent is not a folder)", source=path,
                         field=field) from None
    except OSError as exc:
        raise InputError(f"cannot read {what}: {exc.strerror or exc}", source=path,
                         field=field) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"expected a {what}, got a folder", source=path, field=field)
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"expected a {what}, got a device, pipe or socket (not a regular "
                         "file)", source=path, field=field)
    if not os.access(path, os.R_OK):
        raise InputError(f"cannot read {what}: permission denied", source=path, field=field)
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputError(f"the {what} is {format_bytes(st.st_size)}, more than the "
                         f"{format_bytes(max_bytes)} a {what} may have", source=path,
                         field=field)
    return st.st_size


def read_bytes(path: str | PathLike, *, max_bytes: int, what: str = "file",
               field: str | None = None) -> bytes:
    """The content of a checked regular file (:func:`check_input_file`), at most
    ``max_bytes`` (a file that grows while read is refused too)."""
    size = check_input_file(path, what=what, field=field, max_bytes=max_bytes)
    try:
        with open(path, "rb") as fh:
            data = fh.read(size + 1)  # read(n) allocates n bytes up front: n from stat
    except OSError as exc:
        raise InputError(f"cannot read {what}: {exc.strerror or exc}", source=path,
                         field=field) from None
    if len(data) > size:
        raise InputError(f"the {what} grew while it was read (still being written?)",
                         source=path, field=field)
    return data


def read_text(path: str | PathLike, *, max_bytes: int, what: str = "file",
              field: str | None = None) -> str:
    """:func:`read_bytes` decoded as UTF-8 (InputError if it is not text)."""
    data = read_bytes(path, max_bytes=max_bytes, what=what, field=field)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not a UTF-8 text file (byte {exc.start})", source=path,
                         field=field or "document") from None


class _TooManyAliases(yaml.YAMLError):
    def __init__(self, mark):
        super().__init__()
        self.problem_mark = mark


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key, mark):
        super().__init__()
        self.key = key
        self.problem_mark = mark


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader with an alias budget and duplicate-key detection."""

    def __init__(self, stream):
        super().__init__(stream)
        self.n_aliases = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self.n_aliases += 1
            if self.n_aliases > MAX_YAML_ALIASES:
                raise _TooManyAliases(self.peek_event().start_mark)
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    new = key not in seen
                except TypeError:  # unhashable: the base class reports it
                    continue
                if not new:
                    raise _DuplicateKey(key, key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_yaml(text: str | bytes, *, source: str | PathLike | None = None) -> Any:
    """Parse one YAML document safely (no tags, no duplicate keys, bounded aliases).

    Raises
    ------
    InputError
        Naming ``source`` and the line of the problem; never quoting more than a short excerpt.
    """
    try:
        return yaml.load(text, Loader=_BoundedLoader)  # noqa: S506 - a SafeLoader subclass
    except _TooManyAliases as exc:
        raise InputError(f"more than {MAX_YAML_ALIASES} YAML aliases (*name) at line "
                         f"{exc.problem_mark.line + 1}: refused (an alias bomb expands "
                         "exponentially)", source=source, field="document") from None
    except _DuplicateKey as exc:
        key = str(exc.key)[:60]
        raise InputError(f"duplicate key at line {exc.problem_mark.line + 1} (each key may "
                         "appear once)", source=source, field=key) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None)
        why = f" ({str(problem)[:80]})" if problem else ""
        raise InputError(f"not valid YAML{where}{why}", source=source,
                         field="document") from None
    except RecursionError:
        raise InputError("YAML nested too deeply", source=source, field="document") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(f"bad value in the YAML ({str(exc)[:80]})", source=source,
                         field="document") from None


def read_yaml(path: str | PathLike, *, max_bytes: int = MAX_YAML_BYTES,
              what: str = "YAML file") -> Any:
    """:func:`read_text` + :func:`load_yaml`."""
    return load_yaml(read_text(path, max_bytes=max_bytes, what=what), source=path)


# -- writing ---------------------------------------------------------------------------------

_UNSAFE_CHARS = re.compile(r"[^A-Za-z0-9_.-]+")
#: Longest output name derived from an input (file systems allow 255 bytes).
MAX_NAME_CHARS = 100


def safe_file_name(name: str, *, fallback: str = "map") -> str:
    """The one rule for an output name derived from an input (a map's stem, an environment's
    default name): letters, digits, ``_``, ``.`` and ``-`` only (every other run of
    characters becomes ``_``), each leading dot or dash also ``_`` (so never ``.``, ``..``,
    a hidden file or an option: ``..`` gives ``__``), at most :data:`MAX_NAME_CHARS`
    characters; ``fallback`` when nothing is left.

    The result is a single path component: joined to an output folder it stays inside it.
    """
    reduced = _UNSAFE_CHARS.sub("_", str(name))[:MAX_NAME_CHARS]
    lead = len(reduced) - len(reduced.lstrip(".-"))
    return "_" * lead + reduced[lead:] if reduced else fallback


def unique_file_names(names: list[str], sources: list[str], *, field: str,
                      reserved: tuple[str, ...] = ()) -> None:
    """Refuse, in one line, two derived output names that are equal (``a b.yaml`` and
    ``a_b.yaml`` both give ``a_b``) or one that is a ``reserved`` name of the output folder."""
    seen: dict[str, str] = {}
    for name, source in zip(names, sources, strict=True):
        if name.lower() in (r.lower() for r in reserved):
            raise InputError(f"the output name {name!r} derived from it is reserved for "
                             f"another output ({', '.join(reserved)}); rename the file",
                             source=source[:200], field=field)
        if name in seen:
            raise InputError(f"it and {seen[name][:120]} give the same output name {name!r} "
                             "(rename one)", source=source[:200], field=field)
        seen[name] = source


def output_folder(path: str | PathLike, *, field: str = "--out") -> Path:
    """Create the output folder ``path`` (and its parents); refuse a path that is a file."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError("exists and is not a folder (give a folder for the outputs)",
                         source=path, field=field)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise InputError("cannot create the output folder: a parent is a file", source=path,
                         field=field) from None
    except OSError as exc:
        raise InputError(f"cannot create the output folder: {exc.strerror or exc}",
                         source=path, field=field) from None
    return path


def output_file(path: str | PathLike, *, field: str = "--out") -> Path:
    """Check an output file's path (not a folder; parents created)."""
    path = Path(path)
    if path.is_dir():
        raise InputError("is a folder (give a file name)", source=path, field=field)
    output_folder(path.parent if str(path.parent) else Path("."), field=field)
    return path


def current_umask() -> int:
    """The process's umask, read without changing it (``/proc/self/status`` on Linux; else
    set and restored at once)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


@contextmanager
def atomic_write(path: str | PathLike, mode: str = "w", **open_args) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success flush, fsync and rename it to
    ``path``; on any exception (including an interrupt) remove it and leave ``path`` as it
    was. The file gets the mode a plain ``open`` would give (``0666`` less the umask: 0644
    under umask 022), not ``mkstemp``'s private 0600, so a map_server running as another
    user can read a map or mask."""
    path = Path(path)
    if "b" not in mode:
        open_args.setdefault("encoding", "utf-8")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
    except BaseException:
        os.close(fd)
        os.unlink(tmp)
        raise
    try:
        with os.fdopen(fd, mode, **open_args) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_text_atomic(path: str | PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    with atomic_write(path, "w", newline="") as fh:
        fh.write(text)
    return Path(path)


def write_bytes_atomic(path: str | PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_write`)."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def save_figure(fig, path: str | PathLike, **savefig_args) -> Path:
    """Save a Matplotlib figure atomically; returns the file written (``.png`` appended when
    ``path`` has no suffix, as Matplotlib does)."""
    path = Path(path)
    if not path.suffix:
        path = path.with_name(path.name + ".png")
    output_file(path)
    fmt = path.suffix[1:].lower()
    supported = fig.canvas.get_supported_filetypes()
    if fmt not in supported:
        raise InputError(f"unknown figure format .{fmt} (expected one of "
                         f"{', '.join('.' + k for k in sorted(supported))})", source=path,
                         field="--out")
    with atomic_write(path, "wb") as fh:
        if savefig_args.get("bbox_inches") == "tight" and fmt == "png" and \
                _one_pass_tight(fig, savefig_args):
            with _layout_engine_off(fig):
                fig.savefig(fh, format=fmt, **savefig_args)
        else:
            fig.savefig(fh, format=fmt, **savefig_args)
    return path


def _one_pass_tight(fig, savefig_args: dict) -> bool:
    """Replace ``bbox_inches="tight"`` in ``savefig_args`` by the box it stands for, found
    without drawing: ``False`` (nothing changed) unless ``fig`` has a constrained layout.

    ``savefig(bbox_inches="tight")`` of a figure with a layout engine draws the figure twice:
    once with drawing turned off, to lay it out and measure it (a draw resamples each image
    and lays out each text), then for the file. The layout and the box need no drawing: run
    the layout engine at the saving dpi, take the figure's tight box with a renderer (text
    extents), and pass that box; with the engine then off, ``savefig`` draws once, the same
    pixels (tests/uniqueness/test_figure_save.py; docs/uniqueness.md, "Figures").
    """
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    engine = fig.get_layout_engine()
    if not isinstance(engine, ConstrainedLayoutEngine):
        return False
    dpi = savefig_args.get("dpi")
    if dpi is not None and dpi != "figure":
        fig.set_dpi(dpi)
    renderer = fig.canvas.get_renderer()
    engine.execute(fig)
    pad = savefig_args.get("pad_inches")
    if pad in (None, "layout"):
        import matplotlib

        pad = matplotlib.rcParams["savefig.pad_inches"]
    box = fig.get_tightbbox(renderer, bbox_extra_artists=savefig_args.get(
        "bbox_extra_artists"))
    savefig_args["bbox_inches"] = box.padded(pad)
    savefig_args.pop("pad_inches", None)
    return True


@contextmanager
def _layout_engine_off(fig):
    # no engine at all (``None``; ``"none"`` is a placeholder engine, which savefig would
    # still lay out and draw for)
    engine = fig.get_layout_engine()
    fig.set_layout_engine(None)
    try:
        yield
    finally:
        fig.set_layout_engine(engine)


#: File name of a folder's lock (:class:`FolderLock`).
LOCK_NAME = ".lock"


class FolderLock:
    """Exclusive lock of an output folder: ``DIR/.lock`` held with ``flock`` by one process
    (study folders, ``place`` folders; docs/reliability.md).

    The kernel releases the lock when its holder dies (even by SIGKILL), so a lock file left
    by a dead process is simply taken over; the file records the holder's pid and host for the
    message a second process gets.

    Raises
    ------
    StudyLockedError
        From :meth:`acquire` when another live process holds the folder.
    """

    def __init__(self, folder: str | PathLike, *, kind: str, command: str):
        self.path = Path(folder) / LOCK_NAME
        self.kind, self.command = kind, command
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        import fcntl
        import socket

        from lmplace.errors import StudyLockedError

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 200).decode("utf-8", "replace").split()
            os.close(fd)
            who = f"pid {holder[0]}" if holder else "another process"
            if len(holder) > 1 and holder[1] != socket.gethostname():
                who += f" on {holder[1]}"
            raise StudyLockedError(
                f"{self.path.parent}: the {self.kind} folder is in use by {who} (another "
                f"`{self.command}`); wait for it to finish or stop it, then run again") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            try:
                os.ftruncate(self._fd, 0)
            finally:
                os.close(self._fd)  # closing drops the flock
                self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def file_digest(path: str | PathLike) -> str:
    """``sha256:<hex>`` of a file's content."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()
