"""The remaining-time estimate leaves out the first units (they include compiling kernels)."""

from __future__ import annotations

import io

import pytest

import lmplace.cli._common as common
from lmplace.cli._common import ProgressReporter, set_quiet


def test_the_first_slow_unit_does_not_set_the_estimate(monkeypatch):
    set_quiet(root=False, command=False)
    clock = [0.0]
    monkeypatch.setattr(common.time, "monotonic", lambda: clock[0])
    p = ProgressReporter("trials", 101, interval_s=0.0, stream=io.StringIO(), terminal=False)
    with p:
        clock[0] = 87.0  # the first trial compiles the kernels
        p.advance(1)
        assert p.seconds_left() is None  # nothing to go by yet
        for k in range(2, 12):
            clock[0] += 1.0  # then one second a trial
            p.advance(k)
        assert p.seconds_left() == pytest.approx(90.0)  # 90 trials left at 1 s, not ~870 s
        assert "~90 s left" in p.text()
