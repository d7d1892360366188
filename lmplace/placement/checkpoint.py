"""Checkpoints of a placement run: the picks so far, so ``lmplace place --resume`` continues.

A checkpoint is one JSON file, ``checkpoint.json`` in the output folder::

    {"format": "lmplace-place-checkpoint", "version": 1,
     "inputs": {"map": {"file": "floor1.yaml", "sha256": "..."},
                "mask_forbidden": null, "mask_mountable": null, "existing": null,
                "options": {"placer": "greedy", "epsilon": 1.0, ...}},
     "picks": [[site_id, objective_after_the_pick], ...],
     "done": false,
     "summary": null}

It is rewritten whole, atomically (a temporary file in the same folder, flushed to disk, then
renamed over the old one), so a kill at any moment leaves either the previous checkpoint or the
new one, never a torn file. ``done`` becomes true (with the run's ``summary``) only after every
output file is written: it is the done mark of the folder.

Resuming replays the picks through the greedy placer's stopping rule
(:meth:`lmplace.placement.greedy.GreedyPlacer.place` with ``initial_picks=``) instead of searching
them again; Algorithm 1 is deterministic (ties go to the lowest site id, see
``docs/uniqueness.md``), so the continued run ends with the layout and trace of an
uninterrupted one. A checkpoint is used
only for the same inputs: the content hash of the map file (and of the image a ROS map YAML
names), of the masks and of the existing-landmark file, and every option that changes the
result.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lmplace.errors import InputError

#: Size bound of a checkpoint (a pick is some 30 bytes).
MAX_CHECKPOINT_BYTES = 64_000_000
#: File name of the checkpoint inside an output folder.
CHECKPOINT = "checkpoint.json"
FORMAT = "lmplace-place-checkpoint"
VERSION = 1


def file_sha256(path: Path | str, what: str = "input file") -> str:
    """SHA-256 of a file's bytes (hex), after the reader's checks: a missing path, a folder, a
    device or a pipe is refused in one line before it is opened (hashing ``/dev/zero`` or a
    FIFO would never end)."""
    from lmplace._io import check_input_file

    check_input_file(path, what=what)
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def map_sha256(path: Path | str, what: str = "map") -> str:
    """Content hash of a map, mask or traffic raster: the file, plus the image a ROS YAML
    names (``image:``).

    Editing either the YAML (resolution, origin, thresholds) or the image changes the hash.
    """
    path = Path(path)
    digest = hashlib.sha256(file_sha256(path, what).encode())
    if path.suffix.lower() in (".yaml", ".yml"):
        image = _ros_image(path)
        if image is not None:
            digest.update(file_sha256(image, f"image of {path.name}").encode())
    return digest.hexdigest()


def _ros_image(yaml_path: Path) -> Path | None:
    from lmplace._io import read_yaml

    try:
        doc = read_yaml(yaml_path)
    except InputError:
        return None  # loading the map reports what is wrong with it
    image = doc.get("image") if isinstance(doc, dict) else None
    if not isinstance(image, str):
        return None
    image = Path(image)
    return image if image.is_absolute() else yaml_path.parent / image


def optional_sha256(path: Path | str | None, what: str = "input file") -> str | None:
    """:func:`file_sha256`, or None without a file."""
    return None if path is None else file_sha256(path, what)


def optional_raster_sha256(path: Path | str | None, what: str) -> str | None:
    """:func:`map_sha256` of a mask or traffic raster (YAML and its image), or None."""
    return None if path is None else map_sha256(path, what)


#: Largest site id a checkpoint may name (ids index int32 arrays).
MAX_SITE_ID = 2**31 - 1


def check_picks(picks, candidate_ids, source: Path | str | None) -> None:
    """Refuse, in one line, checkpointed picks that are not distinct candidates of this
    placement problem (an edited or foreign checkpoint would give a wrong layout)."""
    allowed = {int(i) for i in candidate_ids}
    seen: set[int] = set()
    for k, (site, _value) in enumerate(picks):
        if site not in allowed:
            raise InputError(f"pick {k + 1} names site {site}, which is not a candidate of "
                             "this map and options (run without --resume to start over)",
                             source=source, field="picks")
        if site in seen:
            raise InputError(f"pick {k + 1} repeats site {site} (run without --resume to "
                             "start over)", source=source, field="picks")
        seen.add(site)


@dataclass
class Checkpoint:
    """What a placement run has done so far.

    Attributes
    ----------
    inputs : dict
        Hashes of the input files and the options (JSON values); a resume must match them.
    picks : list of (int, float)
        Site id and objective value after each greedy pick, in pick order.
    done : bool
        Every output file of the run is written.
    summary : dict, optional
        The finished run's summary (:class:`lmplace.placement.place.PlaceSummary` fields).
    """

    inputs: dict[str, Any]
    picks: list[tuple[int, float]] = field(default_factory=list)
    done: bool = False
    summary: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION, "inputs": self.inputs,
                "picks": [[int(s), float(v)] for s, v in self.picks], "done": self.done,
                "summary": self.summary}


def write_checkpoint(path: Path | str, checkpoint: Checkpoint) -> None:
    """Write ``checkpoint`` to ``path`` atomically (temporary file, fsync, rename)."""
    from lmplace._io import write_text_atomic

    text = json.dumps(checkpoint.to_dict(), separators=(",", ":"), allow_nan=True)
    write_text_atomic(path, text)


def read_checkpoint(path: Path | str) -> Checkpoint | None:
    """The checkpoint at ``path``, or None if there is none.

    Raises
    ------
    InputError
        The file is not a checkpoint of this format.
    """
    from lmplace._io import read_text

    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return None
    try:
        doc = json.loads(read_text(path, max_bytes=MAX_CHECKPOINT_BYTES,
                                   what="placement checkpoint"))
    except (ValueError, RecursionError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"not a placement checkpoint ({str(exc)[:80]})", source=path) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"not a placement checkpoint (expected format {FORMAT!r})",
                         source=path, field="format")
    if doc.get("version") != VERSION:
        raise InputError(f"expected checkpoint version {VERSION}, got {doc.get('version')!r}",
                         source=path, field="version")
    try:
        raw = doc["picks"]
        inputs = dict(doc["inputs"])
        if not isinstance(raw, list):
            raise TypeError
        picks = []
        for s, v in raw:
            if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_SITE_ID \
                    or isinstance(v, bool) or not isinstance(v, (int, float)) \
                    or math.isnan(v):
                raise ValueError
            picks.append((int(s), float(v)))
    except (KeyError, TypeError, ValueError):
        raise InputError("expected a list of [site_id, objective] pairs (whole site ids in "
                         f"0..{MAX_SITE_ID}, objectives not NaN) and the inputs", source=path,
                         field="picks") from None
    summary = doc.get("summary")
    done = doc.get("done") is True
    if done and not isinstance(summary, dict):
        raise InputError("a finished checkpoint needs its summary", source=path,
                         field="summary")
    return Checkpoint(inputs, picks, done, summary)


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(_flatten(item, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): value}


def changed_inputs(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What differs between two ``inputs`` records, one phrase per difference."""
    # JSON round trip: tuples become lists, as in the stored record
    a, b = _flatten(json.loads(json.dumps(old))), _flatten(json.loads(json.dumps(new)))
    phrases = []
    for key in sorted(set(a) | set(b), key=lambda k: (not k.startswith("map"), k)):
        if a.get(key) == b.get(key):
            continue
        name = key.removeprefix("options.")
        if key.endswith("sha256"):
            what = key.removesuffix(".sha256").replace("_", " ")
            phrases.append(f"{what} file content changed")
        elif key == "map.file":
            phrases.append(f"map file {a.get(key)} -> {b.get(key)}")
        else:
            phrases.append(f"{name} {_shown(a.get(key))} -> {_shown(b.get(key))}")
    return phrases


def _shown(value: Any) -> str:
    return "unset" if value is None else repr(value)


#: The group of ``inputs`` holding options that shape the written files but not the picks
#: (mount sizes, tolerances, the figure's cell value): a finished folder with other values is
#: redone from its picks, not refused.
OUTPUT_OPTIONS = "outputs"


def _without_outputs(inputs: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in inputs.items() if k != OUTPUT_OPTIONS}


def changed_outputs(checkpoint: Checkpoint, inputs: dict[str, Any]) -> list[str]:
    """The output options that differ from the checkpoint's (one phrase each)."""
    return changed_inputs({OUTPUT_OPTIONS: checkpoint.inputs.get(OUTPUT_OPTIONS)},
                          {OUTPUT_OPTIONS: inputs.get(OUTPUT_OPTIONS)})


def check_resumable(checkpoint: Checkpoint, inputs: dict[str, Any], source: Path | str) -> None:
    """Raise unless ``checkpoint`` was made from ``inputs``.

    Raises
    ------
    InputError
        One line naming every input that changed.
    """
    changes = changed_inputs(_without_outputs(checkpoint.inputs), _without_outputs(inputs))
    if changes:
        raise InputError(f"cannot resume, the inputs differ from the checkpoint's: "
                         f"{'; '.join(changes)} (run without --resume to start over)",
                         source=source)


class CheckpointWriter:
    """A greedy ``on_pick`` callback that checkpoints the picks.

    Parameters
    ----------
    path : path
        The checkpoint file.
    checkpoint : Checkpoint
        Written with each new pick appended.
    every_s : float
        Rewrite at most this often (0: after every pick); :meth:`flush` writes the rest.
    """

    def __init__(self, path: Path | str, checkpoint: Checkpoint, every_s: float = 1.0):
        if not every_s >= 0:
            raise InputError(f"expected a number of seconds >= 0, got {every_s}",
                             field="checkpoint_every_s")
        self.path = Path(path)
        self.checkpoint = checkpoint
        self.every_s = float(every_s)
        self._written = len(checkpoint.picks)
        self._last = time.monotonic()

    def __call__(self, pick_index: int, site_id: int, objective_value: float, *_rest) -> None:
        picks = self.checkpoint.picks
        if pick_index <= len(picks):  # a replayed pick of a resumed run
            return
        picks.append((int(site_id), float(objective_value)))
        if time.monotonic() - self._last >= self.every_s:
            self.flush()

    def flush(self) -> None:
        """Write the checkpoint if it has picks not yet on disk."""
        if len(self.checkpoint.picks) != self._written or not self.path.exists():
            write_checkpoint(self.path, self.checkpoint)
            self._written = len(self.checkpoint.picks)
        self._last = time.monotonic()
