"""The Freiburg 079 tracking specs (examples/freiburg-tracking-*.toml) are paper-real's
experiment with the odometry correction on and off, and nothing else (docs/results.md
compares them run by run)."""

from __future__ import annotations

import tomllib
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _read(name: str) -> dict:
    return tomllib.loads((EXAMPLES / name).read_text())


def test_sign_and_shipped_specs_differ_only_in_the_correction():
    sign, shipped = _read("freiburg-tracking-sign.toml"), _read("freiburg-tracking-shipped.toml")
    assert sign["environments"][0]["odometry_sign_from_truth"] is True
    assert shipped["environments"][0]["odometry_sign_from_truth"] is False
    for spec in (sign, shipped):
        spec.pop("name")
        spec["environments"][0].pop("odometry_sign_from_truth")
    # one environment each, so both are environment 0: the same seeds run by run
    assert len(sign["environments"]) == 1
    assert sign == shipped


def test_the_tracking_specs_copy_paper_reals_freiburg_environment():
    real, sign = _read("paper-real.toml"), _read("freiburg-tracking-sign.toml")
    freiburg = next(e for e in real["environments"] if e["name"] == "freiburg-079")
    env = dict(sign["environments"][0])
    assert env.pop("modes") == ["tracking"] and env.pop("odometry_sign_from_truth") is True
    # paper-real's global-localization keys (parts, simulated scans) do not apply to tracking
    assert {k: v for k, v in freiburg.items() if k not in ("modes", "parts", "simulate")} == env
    assert env["tracking_runs"] >= 20
    for table in ("sensor", "uniqueness", "executor"):
        assert sign[table] == real[table], table
    placement = dict(sign["placement"])
    assert sorted(placement.pop("placers")) == sorted(real["placement"]["placers"])
    assert placement == {k: v for k, v in real["placement"].items() if k != "placers"}
    assert sign["seed"] == real["seed"]
