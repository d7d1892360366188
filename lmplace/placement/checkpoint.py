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
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lmplace.errors import InputError

#: File name of the checkpoint inside an output folder.
CHECKPOINT = "checkpoint.json"
FORMAT = "lmplace-place-checkpoint"
VERSION = 1


def file_sha256(path: Path | str) -> str:
    """SHA-256 of a file's bytes (hex)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def map_sha256(path: Path | str) -> str:
    """Content hash of a map: the file, plus the image a ROS map YAML names (``image:``).

    Editing either the YAML (resolution, origin, thresholds) or the image changes the hash.
    """
    path = Path(path)
    digest = hashlib.sha256(file_sha256(path).encode())
    if path.suffix.lower() in (".yaml", ".yml"):
        image = _ros_image(path)
        if image is not None and image.is_file():
            digest.update(file_sha256(image).encode())
    return digest.hexdigest()


def _ros_image(yaml_path: Path) -> Path | None:
    import yaml

    try:
        doc = yaml.safe_load(yaml_path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None  # loading the map reports what is wrong with it
    image = doc.get("image") if isinstance(doc, dict) else None
    if not isinstance(image, str):
        return None
    image = Path(image)
    return image if image.is_absolute() else yaml_path.parent / image


def optional_sha256(path: Path | str | None) -> str | None:
    """:func:`file_sha256`, or None without a file."""
    return None if path is None else file_sha256(path)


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
    path = Path(path)
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"not a placement checkpoint ({exc})", source=path) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"not a placement checkpoint (expected format {FORMAT!r})",
                         source=path, field="format")
    if doc.get("version") != VERSION:
        raise InputError(f"expected checkpoint version {VERSION}, got {doc.get('version')!r}",
                         source=path, field="version")
    try:
        picks = [(int(s), float(v)) for s, v in doc["picks"]]
        inputs = dict(doc["inputs"])
    except (KeyError, TypeError, ValueError):
        raise InputError("expected a list of [site_id, objective] pairs and the inputs",
                         source=path, field="picks") from None
    return Checkpoint(inputs, picks, bool(doc.get("done")), doc.get("summary"))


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


def check_resumable(checkpoint: Checkpoint, inputs: dict[str, Any], source: Path | str) -> None:
    """Raise unless ``checkpoint`` was made from ``inputs``.

    Raises
    ------
    InputError
        One line naming every input that changed.
    """
    changes = changed_inputs(checkpoint.inputs, inputs)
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
