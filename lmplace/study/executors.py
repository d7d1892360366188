"""Executors: run independent trials serially, on a local process pool, or on Dask.

Each trial carries its own seed (derived from the study seed and the trial's key), so results
do not depend on the executor, the number of workers or the completion order.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from lmplace.errors import InputError
from lmplace.interfaces import Executor


def _limit_threads(n_threads: int) -> None:
    """Worker initializer: one process per core, so compiled kernels use ``n_threads`` each."""
    os.environ.setdefault("OMP_NUM_THREADS", str(n_threads))
    try:
        import numba

        numba.set_num_threads(min(n_threads, numba.config.NUMBA_NUM_THREADS))
    except Exception:  # noqa: BLE001 - numba missing or its threading layer unavailable
        pass


class SerialExecutor(Executor):
    """Runs trials one after another in this process."""

    def __init__(self, **_options):
        pass

    def map_unordered(self, fn: Callable[[Any], Any],
                      items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        for index, item in enumerate(items):
            yield index, fn(item)


class ProcessExecutor(Executor):
    """A local process pool (``spawn`` start method: safe with compiled threaded kernels).

    Parameters
    ----------
    workers : int, optional
        Processes; default all cores.
    threads_per_worker : int
        Threads each worker's compiled kernels may use (default 1).
    """

    def __init__(self, workers: int | None = None, threads_per_worker: int = 1, **_options):
        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if workers < 1:
            raise InputError(f"expected workers >= 1, got {workers}", field="workers")
        self.workers = workers
        self.threads_per_worker = int(threads_per_worker)
        self._pool: cf.ProcessPoolExecutor | None = None

    def _get_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_limit_threads, initargs=(self.threads_per_worker,))
        return self._pool

    def map_unordered(self, fn, items):
        pool = self._get_pool()
        futures = {pool.submit(fn, item): index for index, item in enumerate(items)}
        try:
            for future in cf.as_completed(futures):
                yield futures[future], future.result()
        finally:
            for future in futures:
                future.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """dask.distributed: a running scheduler at ``address``, or a LocalCluster.

    Parameters
    ----------
    address : str, optional
        Scheduler address (``tcp://host:8786``); default: start a LocalCluster of ``workers``
        processes with one thread each.
    workers : int, optional
        LocalCluster size; default all cores.
    """

    def __init__(self, address: str | None = None, workers: int | None = None, **_options):
        self.address = address
        self.workers = workers
        self._client = None
        self._cluster = None

    def _get_client(self):
        if self._client is None:
            try:
                from dask.distributed import Client, LocalCluster
            except ImportError:
                raise InputError("the dask executor needs the optional package "
                                 "dask.distributed: pip install 'lmplace[dask]'",
                                 field="executor") from None

            if self.address:
                self._client = Client(self.address)
            else:
                self._cluster = LocalCluster(n_workers=self.workers or os.cpu_count() or 1,
                                             threads_per_worker=1, processes=True,
                                             dashboard_address=None)
                self._client = Client(self._cluster)
        return self._client

    def map_unordered(self, fn, items):
        from dask.distributed import as_completed

        client = self._get_client()
        items = list(items)
        futures = client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield index[future.key], future.result()
        finally:
            client.cancel(futures)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
