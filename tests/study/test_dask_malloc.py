"""Dask workers' arrays reuse heap memory: dask's nanny sets ``MALLOC_TRIM_THRESHOLD_``, which
fixes glibc's mmap threshold at 128 KiB, so each large array would be mapped afresh (a page
fault per 4 KiB page); the LocalCluster lmplace starts does not set it, and each task on any
dask worker gives the allocator a plain process's thresholds (docs/placement.md)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: 40 arrays of 1 MiB, each freed before the next: 256 pages each when mapped afresh (below
#: a 2 MiB transparent huge page, which could back a whole mapping with one fault).
ARRAYS, PAGES_EACH = 40, 256


def _faults_of_arrays(_item=None) -> int:
    """Minor page faults of this thread while it makes (and frees) :data:`ARRAYS` arrays."""
    import resource

    import numpy as np

    np.ones(PAGES_EACH * 512).sum()  # a first one: the heap may need to grow once
    before = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
    for _ in range(ARRAYS):
        np.ones(PAGES_EACH * 512).sum()  # 512 float64 = one 4 KiB page
    return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - before


_PROBE = """
import json, sys
sys.path.insert(0, {tests!r})
from test_dask_malloc import _faults_of_arrays
from lmplace.study.executors import _WithCoreShare
plain = _faults_of_arrays()
wrapped = _WithCoreShare(_faults_of_arrays, {{}})(None)
after = _faults_of_arrays()
print(json.dumps([plain, wrapped, after]))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_a_task_reuses_heap_memory_under_dasks_trim_threshold_and_restores_it():
    import json
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("glibc's allocator")
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", _PROBE.format(tests=str(Path(__file__).parent))],
                          env=env, capture_output=True, text=True, check=True, timeout=300)
    plain, wrapped, after = json.loads(proc.stdout.splitlines()[-1])
    mapped_afresh = ARRAYS * PAGES_EACH
    assert plain >= mapped_afresh // 2  # the fixed 128 KiB threshold: every array mapped
    assert wrapped < mapped_afresh // 10  # in the task: the heap is reused
    assert after >= mapped_afresh // 2  # after it: the environment's thresholds again


def _trim_env(_item=None):
    return os.environ.get("MALLOC_TRIM_THRESHOLD_")


def test_a_local_clusters_workers_reuse_heap_memory():
    pytest.importorskip("dask.distributed")
    if not sys.platform.startswith("linux"):
        pytest.skip("glibc's allocator")
    from lmplace.study.executors import DaskExecutor

    executor = DaskExecutor(workers=1)
    try:
        client = executor._get_client()
        if "MALLOC_TRIM_THRESHOLD_" not in os.environ:  # this process not set by a nanny
            (seen,) = client.run(_trim_env).values()
            assert seen is None
        ((_, faults),) = list(executor.map_unordered(_faults_of_arrays, [None]))
    finally:
        executor.close()
    assert faults < ARRAYS * PAGES_EACH // 10
