"""Dask tasks give their numba kernels the host's cores divided among the host's task threads
(a LocalCluster of one process per core must not start a full set of threads in each)."""

from __future__ import annotations

import os

import numba
import pytest

from lmplace.study.executors import _WithCoreShare


def _threads(_item):
    return numba.get_num_threads()


@pytest.mark.parametrize("host_threads", [1, 2, 64])
def test_a_task_limits_numbas_threads_to_its_share_of_the_cores(host_threads):
    before = numba.get_num_threads()
    try:
        got = _WithCoreShare(_threads, {"": host_threads})(None)  # not on a worker: host ""
    finally:
        numba.set_num_threads(before)
    want = max(1, (os.cpu_count() or 1) // host_threads)
    assert got == min(want, numba.config.NUMBA_NUM_THREADS)


def test_the_wrapper_returns_the_functions_result():
    assert _WithCoreShare(lambda x: x * 2, {})(21) == 42


def _config(keys):
    import dask

    return {key: dask.config.get(key) for key in keys}


def test_a_local_cluster_starts_its_workers_at_a_batch_pace():
    """No statistical profiler, slower ticks and monitors in the workers (and the scheduler's
    process) of the LocalCluster the dask executor starts; this process's config unchanged."""
    pytest.importorskip("dask.distributed")
    from lmplace.study.executors import LOCAL_CLUSTER_CONFIG, DaskExecutor

    before = _config(LOCAL_CLUSTER_CONFIG)
    assert before["distributed.worker.profile.enabled"] is True  # dask's default
    executor = DaskExecutor(workers=1)
    try:
        client = executor._get_client()
        (seen,) = client.run(_config, list(LOCAL_CLUSTER_CONFIG)).values()
        assert seen == LOCAL_CLUSTER_CONFIG
        assert dict(executor.map_unordered(lambda x: x + 1, [1, 2])) == {0: 2, 1: 3}
    finally:
        executor.close()
    assert _config(LOCAL_CLUSTER_CONFIG) == before
