"""Executors give the same results for the same seeds."""

from __future__ import annotations

import pytest

from lmplace.registry import get_registry
from lmplace.testing import check_executor


@pytest.mark.parametrize("name, options", [
    ("serial", {}),
    ("process", {"workers": 2}),
    ("dask", {"workers": 2}),
])
def test_executor_contract(name, options):
    with get_registry().create("executor", name, **options) as executor:
        check_executor(executor)


def test_process_executor_rejects_zero_workers():
    with pytest.raises(ValueError, match="workers"):
        get_registry().create("executor", "process", workers=0)
