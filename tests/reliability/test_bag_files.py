"""ROS bags through the reading checks (docs/reliability.md, "Inputs" and "Memory").

Byte-flipped ``.db3``/``.mcap``/``.bag`` files, non-finite poses, a NaN ``angle_increment`` and
zero-length scans are one InputError line naming the bag; a bag whose scans would not fit the
memory budget is refused before its scans are read.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from bag_helpers import storage_file, write_bag
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lmplace.errors import InputError, ResourceError
from lmplace.maps.bags import read_bag_log

pytest.importorskip("rosbags")

STORAGES = ["sqlite3", "mcap", "ros1"]


def _bag_path(tmp_path, storage, name="b"):
    return tmp_path / (f"{name}.bag" if storage == "ros1" else name)


@pytest.mark.parametrize("storage", STORAGES)
def test_a_good_bag_reads(tmp_path, storage):
    bag = _bag_path(tmp_path, storage)
    write_bag(bag, storage=storage)
    log = read_bag_log(bag)
    assert log.ranges.shape == (6, 8) and np.isfinite(log.poses).all()


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("field, value, match", [
    ("pose", (math.nan, 0.0, 0.0), "/odom: message 3 has a non-finite pose"),
    ("pose", (0.0, math.inf, 0.0), "/odom: message 3 has a non-finite pose"),
    ("angle_increment", math.nan, "angle_increment is nan"),
    ("angle_min", -math.inf, "angle_min is -inf"),
    ("ranges", np.zeros(0, np.float32), "zero-length scan"),
])
def test_broken_fields_are_one_line_naming_the_bag(tmp_path, storage, field, value, match):
    bag = _bag_path(tmp_path, storage)
    if field == "pose":
        write_bag(bag, storage=storage, pose=lambda k: value if k == 2 else (0.1 * k, 0, 0))
    else:
        write_bag(bag, storage=storage, scan=lambda k: {field: value} if k == 2 else {})
    with pytest.raises(InputError, match=match) as info:
        read_bag_log(bag)
    assert str(bag) in str(info.value) and "\n" not in str(info.value)


def test_a_bag_over_the_memory_budget_is_refused_before_reading(tmp_path, monkeypatch):
    bag = tmp_path / "big"
    write_bag(bag, n_scans=40, n_beams=20000)
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "20")
    with pytest.raises(ResourceError, match=r"40 scans of 20,000 beams"):
        read_bag_log(bag)
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "200")
    assert read_bag_log(bag).ranges.shape == (40, 20000)


def test_a_fifo_in_a_bag_folder_is_refused(tmp_path):
    bag = tmp_path / "b"
    write_bag(bag)
    data = storage_file(bag)
    data.unlink()
    os.mkfifo(data)
    with pytest.raises(InputError, match="regular file"):
        read_bag_log(bag)


def _flip(path, positions, values):
    data = bytearray(path.read_bytes())
    for where, value in zip(positions, values, strict=True):
        i = int(where * (len(data) - 1))
        data[i] = value
    path.write_bytes(bytes(data))


OUTCOMES: dict[str, set[str]] = {}


@settings(max_examples=60, deadline=10000, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(storage=st.sampled_from(STORAGES),
       flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=40))
def test_byte_flipped_bags_read_or_are_refused_in_one_line(tmp_path_factory, storage, flips):
    """Fuzz property of the bag reader: flipped bytes give a log or one line, never another
    exception."""
    folder = tmp_path_factory.mktemp("flip")
    bag = _bag_path(folder, storage)
    write_bag(bag, storage=storage)
    _flip(storage_file(bag), *zip(*flips, strict=True))
    try:
        read_bag_log(bag)
        OUTCOMES.setdefault(storage, set()).add("read")
    except (InputError, ResourceError) as exc:
        assert "\n" not in str(exc) and len(str(exc)) <= 400
        OUTCOMES.setdefault(storage, set()).add("refused")


@pytest.mark.parametrize("storage", STORAGES)
def test_a_flipped_block_names_the_file(tmp_path, storage):
    bag = _bag_path(tmp_path, storage)
    write_bag(bag, storage=storage)
    f = storage_file(bag)
    data = bytearray(f.read_bytes())
    data[len(data) // 3: len(data) // 3 + 64] = b"\xff" * 64
    f.write_bytes(bytes(data))
    try:
        read_bag_log(bag)
    except InputError as exc:
        assert str(bag) in str(exc)


def test_the_fuzz_saw_refusals():
    if not OUTCOMES:
        pytest.skip("run with the property test above")
    assert any("refused" in seen for seen in OUTCOMES.values())
