"""The worked examples of docs/plugins.md run as written: each is registered at runtime and
passes the contract check of its kind, and the CLI uses it as the page says."""

from __future__ import annotations

import re
import types
from pathlib import Path

import numpy as np
import pytest

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map
from lmplace.testing import PluginCheck, make_tiny_grid

DOC = Path(__file__).resolve().parents[1] / "docs" / "plugins.md"


def example(name: str) -> types.ModuleType:
    """The ``# example: <name>`` code block of docs/plugins.md, executed as a module."""
    blocks = re.findall(r"```python\n(# example: (\w+)\n.*?)```", DOC.read_text(), re.S)
    (code,) = [c for c, n in blocks if n == name]
    module = types.ModuleType(f"plugins_doc_{name}")
    exec(compile(code, f"{DOC}:{name}", "exec"), module.__dict__)  # noqa: S102 - our own docs
    return module


def test_the_objective_example_meets_its_contract(lmplace_registry):
    lmplace_registry.add_plugin(example("objective"), name="doc-objective")
    PluginCheck("objective", "quantile")()
    assert lmplace_registry.options("objective", "quantile").names == ("q",)


def test_the_objective_example_places_from_the_cli(lmplace_registry, tmp_path, capsys):
    lmplace_registry.add_plugin(example("objective"), name="doc-objective")
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    assert main(["place", str(grid), "--objective", "quantile", "--count", "2", "--beams", "9",
                 "--resolution", "1.0", "-o", str(tmp_path / "out"), "-q"]) == 0
    assert (tmp_path / "out" / "landmarks.yaml").is_file()


def test_the_executor_example_meets_its_contract(lmplace_registry):
    lmplace_registry.add_plugin(example("executor"), name="doc-executor")
    PluginCheck("executor", "threads")()
    ex = example("executor").ThreadExecutor(3)
    with ex:
        got = dict(ex.map_unordered(lambda v: v * v, range(5)))
    assert got == {i: i * i for i in range(5)}


def test_the_executor_example_refuses_what_the_page_says(lmplace_registry, tmp_path, capsys):
    lmplace_registry.add_plugin(example("executor"), name="doc-executor")
    spec = tmp_path / "s.toml"
    spec.write_text('[[environments]]\nsynthetic = "symmetric"\n')
    assert main(["study", "run", str(spec), "-o", str(tmp_path / "o"), "--executor", "threads",
                 "--address", "tcp://x:1"]) == 2
    assert "executor 'threads' takes no option '--address'" in capsys.readouterr().err
    spec.write_text('[[environments]]\nsynthetic = "symmetric"\n[executor]\nplugin = "threads"\n'
                    "worker = 4\n")
    assert main(["study", "run", str(spec), "-o", str(tmp_path / "o")]) == 2
    assert "did you mean 'workers'?" in capsys.readouterr().err


@pytest.mark.parametrize("q, expected", [(0.0, 0.1), (1.0, 0.9)])
def test_the_quantile_is_a_quantile(q, expected):
    objective = example("objective").LowerQuantile(q)
    assert objective(np.linspace(0.1, 0.9, 9)) == pytest.approx(expected)
