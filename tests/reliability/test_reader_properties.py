"""Property tests of every reader (docs/reliability.md): random and mutated inputs give a
result or an InputError / ResourceError, never another exception, within a time bound.

Readers: map YAML (:func:`read_ros_map`), PGM / PNG images (:func:`read_image`), masks
(:func:`read_mask`), landmark files (:func:`read_landmarks`, YAML and CSV), CARMEN logs
(:func:`read_carmen_log`), study specs (:func:`load_spec`), AMCL parameter files
(:func:`read_amcl_params`) and placement checkpoints (:func:`read_checkpoint`). Bags:
``test_bag_files.py``.
"""

from __future__ import annotations

import io
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_helpers import box_grid

from lmplace.errors import InputError, ResourceError
from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.ros import read_image, read_ros_map, write_ros_map

#: Every example must finish within this (ms); a hang or a blow-up fails the property.
DEADLINE_MS = 5000
PROPERTY = settings(max_examples=60, deadline=DEADLINE_MS, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])

#: Tokens that break parsers in interesting ways (anchors, aliases, tags, huge numbers, NULs).
TOKENS = [b"&a ", b"*a", b"!!python/object:os.system ", b"1e400", b"-1", b"0", b"9" * 500,
          b"\x00", b"\xff\xfe", b"[", b"]", b"{", b"}", b":", b"- ", b"\n", b"\t", b"#",
          b"nan", b"inf", b'"', b"'", b",", b"=", b"[[", b"]]", b"P5", b"P2", b"\r\n",
          b"image: ", b"resolution: ", b"origin: [0, 0, 0]\n", b"FLASER 3 ", b"ODOM "]

mutation = st.tuples(st.floats(0, 1), st.sampled_from(["insert", "delete", "replace"]),
                     st.one_of(st.sampled_from(TOKENS), st.binary(min_size=1, max_size=8)))


def mutate(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for where, op, token in edits:
        i = int(where * len(out))
        if op == "insert":
            out[i:i] = token
        elif op == "delete":
            del out[i:i + len(token)]
        else:
            out[i:i + len(token)] = token
    return bytes(out)


inputs = st.one_of(st.lists(mutation, min_size=0, max_size=6).map(lambda e: ("mutate", e)),
                   st.binary(max_size=400).map(lambda b: ("random", b)))


def _content(base: bytes, choice) -> bytes:
    kind, value = choice
    return mutate(base, value) if kind == "mutate" else value


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory() as name:
        path = Path(name)
        write_ros_map(box_grid(12, 0.1), path / "map.yaml")
        yield path


@pytest.fixture(autouse=True)
def small_budget(monkeypatch):
    # A mutated header may claim a huge image: the budget refuses it instead of allocating.
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "200")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # threshold and negative-range warnings are expected
        yield


def _result_or_refusal(fn, *args):
    """Call a reader; anything but a result or a one-line refusal fails the property."""
    try:
        return fn(*args)
    except (InputError, ResourceError) as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 1000
        return exc


def saw_both_outcomes(prop, seen: set[str]) -> None:
    """Run the property ``prop`` (its examples add ``"read"`` or ``"refused"`` to ``seen``)
    and check that its own examples saw both: mutations mild enough that some inputs still
    read and some are refused. Each property checks its own coverage, so the check holds
    whichever tests an xdist worker runs."""
    prop()
    assert seen == {"read", "refused"}, f"the examples were all {seen or 'skipped'}"


def _outcome(result) -> str:
    return "refused" if isinstance(result, InputError | ResourceError) else "read"


def fuzz_reader(path: Path, base: bytes, read, check=None) -> None:
    """The property of a reader of one file: ``base`` mutated and written to ``path`` is read
    or refused in one line by ``read(path)`` (and ``check`` holds for what is read), and the
    examples saw both outcomes."""
    seen: set[str] = set()

    @PROPERTY
    @given(choice=inputs)
    def prop(choice):
        path.write_bytes(_content(base, choice))
        back = _result_or_refusal(read, path)
        seen.add(_outcome(back))
        if check is not None and not isinstance(back, Exception):
            check(back)

    saw_both_outcomes(prop, seen)


def test_map_yaml(folder):
    fuzz_reader(folder / "fuzz.yaml", (folder / "map.yaml").read_bytes(), read_ros_map)


def _png_bytes() -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray((np.arange(64, dtype=np.uint8) * 4).reshape(8, 8)).save(buf, "PNG")
    return buf.getvalue()


def test_pgm_and_png_images(folder):
    seen: set[str] = set()

    @PROPERTY
    @given(choice=inputs, png=st.booleans())
    def prop(choice, png):
        base = _png_bytes() if png else (folder / "map.pgm").read_bytes()
        path = folder / ("fuzz.png" if png else "fuzz.pgm")
        path.write_bytes(_content(base, choice))
        back = _result_or_refusal(read_image, path)
        seen.add(_outcome(back))

    saw_both_outcomes(prop, seen)


def test_masks(folder):
    seen: set[str] = set()

    @PROPERTY
    @given(yaml_choice=inputs, image_choice=inputs)
    def prop(yaml_choice, image_choice):
        from lmplace.placement.masks import read_mask

        map_ = OccupancyGridMap(read_ros_map(folder / "map.yaml"), 0.2)
        (folder / "mask.pgm").write_bytes(_content((folder / "map.pgm").read_bytes(), image_choice))
        text = (folder / "map.yaml").read_bytes().replace(b"map.pgm", b"mask.pgm")
        (folder / "mask.yaml").write_bytes(_content(text, yaml_choice))
        back = _result_or_refusal(read_mask, folder / "mask.yaml", map_)
        seen.add(_outcome(back))

    saw_both_outcomes(prop, seen)


LAYOUT_YAML = b"""# layout
frame: map
landmarks:
- {id: 3, x: 0.1, y: 0.1, order: 1, gain: 0.5}
- {id: 7, x: 1.1, y: 0.1, order: 2, gain: null}
"""
LAYOUT_CSV = b"id,x,y,order,gain\n3,0.100000,0.100000,1,0.5\n7,1.100000,0.100000,2,\n"


def test_landmark_files(folder):
    seen: set[str] = set()

    @PROPERTY
    @given(choice=inputs, as_csv=st.booleans())
    def prop(choice, as_csv):
        from lmplace.placement.landmarks import read_landmarks

        map_ = OccupancyGridMap(read_ros_map(folder / "map.yaml"), 0.2)
        path = folder / ("fuzz.csv" if as_csv else "fuzz-landmarks.yaml")
        path.write_bytes(_content(LAYOUT_CSV if as_csv else LAYOUT_YAML, choice))
        back = _result_or_refusal(read_landmarks, path, map_)
        seen.add(_outcome(back))

    saw_both_outcomes(prop, seen)


CARMEN = b"""# CARMEN log
PARAM robot_width 0.5
ODOM 0.0 0.0 0.0 0 0 0 1.0 host 1.0
FLASER 4 1.0 2.0 3.0 4.0 0.0 0.0 0.0 0.0 0.0 0.0 1.1 host 1.1
ODOM 0.1 0.0 0.0 0 0 0 1.2 host 1.2
FLASER 4 1.1 2.1 3.1 81.9 0.1 0.0 0.1 0.1 0.0 0.1 1.3 host 1.3
"""


def test_carmen_logs(folder):
    seen: set[str] = set()

    @PROPERTY
    @given(choice=inputs, skip=st.booleans(), gz=st.booleans())
    def prop(choice, skip, gz):
        import gzip

        from lmplace.maps.carmen import read_carmen_log

        data = _content(CARMEN, choice)
        path = folder / ("fuzz.log.gz" if gz else "fuzz.log")
        path.write_bytes(gzip.compress(data) if gz else data)
        back = _result_or_refusal(lambda: read_carmen_log(path, skip_malformed=skip))
        seen.add(_outcome(back))

    saw_both_outcomes(prop, seen)


SPEC = b"""name = "fuzz"
seed = 1

[[environments]]
synthetic = "symmetric"
name = "sym"

[sensor]
n_beams = 21

[placement]
placers = ["none", "greedy"]
counts = [2]

[localization]
particles = 100
trajectories = 2
steps = 3
report_steps = [2, 3]

[executor]
plugin = "serial"
"""


def test_study_specs(folder):
    from lmplace.study.spec import load_spec

    fuzz_reader(folder / "fuzz.toml", SPEC, load_spec)


AMCL = (Path(__file__).resolve().parents[2] / "examples" / "nav2_params.yaml").read_bytes()


def test_amcl_parameter_files(folder):
    from lmplace.localization.amcl import read_amcl_params

    fuzz_reader(folder / "fuzz-amcl.yaml", AMCL, read_amcl_params)


CHECKPOINT = (b'{"format":"lmplace-place-checkpoint","version":1,"inputs":{"map":{"file":'
              b'"m.yaml","sha256":"ab"},"options":{"placer":"greedy","epsilon":1.0}},'
              b'"picks":[[3,0.25],[7,0.5]],"done":false,"summary":null}')


def test_placement_checkpoints(folder):
    from lmplace.placement.checkpoint import read_checkpoint

    def usable(back):  # what is read is usable: ids and objectives checked
        assert all(isinstance(s, int) and s >= 0 and v == v for s, v in back.picks)

    fuzz_reader(folder / "checkpoint.json", CHECKPOINT, read_checkpoint, usable)


def test_the_unmutated_inputs_are_read(folder):
    """The bases of the mutations are valid, so the properties exercise the readers."""
    from lmplace.study.spec import load_spec

    assert read_ros_map(folder / "map.yaml").shape == (12, 12)
    (folder / "base.toml").write_bytes(SPEC)
    assert load_spec(folder / "base.toml").name == "fuzz"


def test_a_property_whose_examples_saw_one_outcome_fails():
    seen: set[str] = set()

    @PROPERTY
    @given(choice=inputs)
    def prop(choice):
        seen.add("refused")

    with pytest.raises(AssertionError, match="all"):
        saw_both_outcomes(prop, seen)
