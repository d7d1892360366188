"""Executors: run independent trials serially, on a local process pool, or on Dask.

Each trial carries its own seed (derived from the study seed and the trial's key), so results
do not depend on the executor, the number of workers or the completion order.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import multiprocessing
import os
import re
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from lmplace.errors import InputError, LmplaceError
from lmplace.interfaces import Executor

#: Seconds a Dask scheduler address may take to answer before it is reported unreachable.
DASK_CONNECT_TIMEOUT_S = 4.0
#: How often a pool worker checks that its parent process is still alive.
WATCHDOG_PERIOD_S = 0.5
#: dask config a LocalCluster of :class:`DaskExecutor` is started with (its workers inherit
#: it): no statistical profiler (a stack sample every 10 ms, for a dashboard such a cluster
#: does not serve), the event loop's health tick every 1 s instead of 20 ms, the system
#: monitor (dashboard metrics) every 5 s instead of 0.5 s, and each worker's memory check
#: every 1 s instead of 0.1 s. An idle 2-worker cluster then costs ~2 % of a core instead of
#: ~13 % (each worker 0.5 % instead of 3.8 %, the scheduler's process 1.1 % instead of 5 %;
#: docs/placement.md, the campus benchmark): time-proportional CPU that a loaded machine,
#: where a task's wall is many times its CPU, multiplies. And the workers do not get dask's
#: ``MALLOC_TRIM_THRESHOLD_=65536`` (the nanny's pre-spawn environment): setting it turns off
#: glibc's sliding mmap threshold, so every array over 128 KiB is mapped and unmapped afresh,
#: each page faulted in and zeroed again (a corridor floor: 250,000 minor faults instead of
#: 13,000, +1.0-1.4 CPU-s of 7-8; :func:`_roomy_malloc` does the same on a cluster lmplace did
#: not start). Results do not depend on it.
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,  # None: not set
}


def _watch_parent(parent_pid: int, period_s: float = WATCHDOG_PERIOD_S) -> None:
    """Exit this worker as soon as ``parent_pid`` is no longer its parent (the main process
    died, even by SIGKILL, and the worker was re-parented): no orphaned workers."""
    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="lmplace-parent-watchdog", daemon=True).start()


def check_workers(workers, field: str = "workers") -> int | None:
    """``None`` or a whole number of workers in 1..4096 (InputError otherwise)."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int):
        try:
            as_float = float(workers)
        except (TypeError, ValueError, OverflowError):
            as_float = float("nan")
        if not as_float.is_integer():
            raise InputError(f"expected a whole number >= 1, got {str(workers)[:40]!r}",
                             field=field)
        workers = int(as_float)
    if not 1 <= workers <= 4096:
        raise InputError(f"expected a whole number in 1..4096, got {str(workers)[:40]}",
                         field=field)
    return workers


def _limit_threads(n_threads: int, parent_pid: int | None = None) -> None:
    """Worker initializer: one process per core, so compiled kernels use ``n_threads`` each;
    the worker exits when its parent dies (:func:`_watch_parent`)."""
    if parent_pid is not None:
        _watch_parent(parent_pid)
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
        workers = check_workers(workers)
        self.workers = (os.cpu_count() or 1) if workers is None else workers
        self.threads_per_worker = int(threads_per_worker)
        self._pool: cf.ProcessPoolExecutor | None = None

    def _get_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_limit_threads, initargs=(self.threads_per_worker, os.getpid()))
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

    def terminate(self) -> None:
        """Stop the workers now, dropping running trials (after an interrupt)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            try:
                process.terminate()
            except (OSError, AttributeError):
                pass
        pool.shutdown(wait=True, cancel_futures=True)


_ADDRESS = re.compile(r"^(?:(tcp|tls|inproc|ucx|ws|wss)://)?"
                      r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::(\d{1,5}))?$")


def check_address(address: str) -> str:
    """A Dask scheduler address ``[tcp://]host[:port]`` (InputError otherwise)."""
    text = str(address).strip()
    match = _ADDRESS.match(text)
    port = match.group(3) if match else None
    if not match or (port is not None and not 0 < int(port) < 65536):
        raise InputError(f"expected a scheduler address like tcp://host:8786, got "
                         f"{text[:60]!r}", field="address")
    return text if match.group(1) else f"tcp://{text}"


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
        self.address = None if address is None else check_address(address)
        self.workers = check_workers(workers)
        self._client = None
        self._cluster = None
        if self.address:
            self._get_client()  # a scheduler that does not answer is reported before any work

    def _get_client(self):
        if self._client is None:
            try:
                from dask.distributed import Client, LocalCluster
            except ImportError:
                raise InputError("the dask executor needs the optional package "
                                 "dask.distributed: pip install 'lmplace[dask]'",
                                 field="executor") from None

            # after the import (distributed sets its loggers' levels when imported): dask's
            # log lines (a lost scheduler logs dozens of ERROR and traceback lines) never
            # precede lmplace's one-line messages; -q silences CRITICAL ones too
            import logging

            set_dask_log_level(max(logging.CRITICAL, logging.getLogger("lmplace").level))
            if self.address:
                self._client = _connect(Client, self.address)
            else:
                import dask

                n_workers = self.workers or os.cpu_count() or 1
                # dask's periodic work (profiler, ticks, monitors) at a pace for batch
                # tasks; the spawned workers inherit this config (LOCAL_CLUSTER_CONFIG)
                with dask.config.set(LOCAL_CLUSTER_CONFIG):
                    self._cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                                 processes=True, dashboard_address=None)
                self._client = Client(self._cluster)
                self._client.wait_for_workers(n_workers)
        return self._client

    def _host_threads(self) -> dict[str, int]:
        """Task threads of the cluster's workers per host (scheduler_info), so that each task
        gives its numba kernels that host's cores divided among them."""
        hosts: dict[str, int] = {}
        for worker in self._get_client().scheduler_info(n_workers=-1)["workers"].values():
            host = str(worker.get("host", ""))
            hosts[host] = hosts.get(host, 0) + int(worker.get("nthreads", 1))
        return hosts

    def map_unordered(self, fn, items):
        from dask.distributed import as_completed

        client = self._get_client()
        items = list(items)
        futures = client.map(_WithCoreShare(fn, self._host_threads()), items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            completed = iter(as_completed(futures))
            while True:
                try:
                    future = next(completed)
                except StopIteration:
                    break
                except Exception as exc:  # the connection itself broke
                    raise self._lost(exc) from None
                try:
                    result = future.result()
                except Exception as exc:
                    if getattr(future, "status", None) == "error":
                        raise  # the trial's own error (bad input): as on other executors
                    raise self._lost(exc) from None
                yield index[future.key], result
        finally:
            with _quiet_dask():
                try:
                    client.cancel(futures)
                except Exception:  # noqa: S110 - the scheduler is gone; nothing to cancel
                    pass

    def _lost(self, exc: BaseException) -> LmplaceError:
        """One line for a scheduler (or every worker) lost mid-run: finished trials are in
        the journal, so the same command resumes."""
        where = f"at {self.address}" if self.address else "of the local cluster"
        why = " ".join(str(exc).split())[:100] or type(exc).__name__
        self.close()
        return LmplaceError(f"the Dask scheduler {where} was lost ({type(exc).__name__}: "
                            f"{why}); finished trials are kept, run the same command again "
                            "to resume")

    def terminate(self) -> None:
        """Cancel what is running (after an interrupt); :meth:`close` then stops the rest."""
        self.close()

    def close(self) -> None:
        with _quiet_dask():  # dask logs WARNINGs while it shuts down mid-task
            if self._client is not None:
                try:
                    self._client.close(timeout=DASK_CONNECT_TIMEOUT_S)
                except Exception:  # noqa: S110 - a lost scheduler: the client is gone anyway
                    pass
                self._client = None
            if self._cluster is not None:
                try:
                    self._cluster.close(timeout=DASK_CONNECT_TIMEOUT_S)
                except Exception:  # noqa: S110
                    pass
                self._cluster = None


class _WithCoreShare:
    """``fn`` run on a dask worker with numba's threads limited to the worker host's cores
    divided by the task threads of all workers on that host (at least 1): a LocalCluster of one
    process per core otherwise starts a full set of numba threads in every process, and the
    parallel kernels of the processes then oversubscribe the cores (as the process executor's
    ``_limit_threads``). Results do not depend on the thread count (docs/reliability.md)."""

    def __init__(self, fn: Callable[[Any], Any], host_threads: dict[str, int]):
        self.fn = fn
        self.host_threads = host_threads

    def __call__(self, item):
        try:
            from dask.distributed import get_worker

            host = get_worker().address.rpartition(":")[0].partition("://")[2]
        except Exception:  # noqa: BLE001 - not on a worker (a test calling it directly)
            host = ""
        n = max(1, (os.cpu_count() or 1) // max(1, self.host_threads.get(host, 1)))
        try:
            import numba

            numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
        except Exception:  # noqa: BLE001, S110 - numba missing or its threading layer unavailable
            pass
        with _roomy_malloc():
            return self.fn(item)


#: glibc's ``mallopt`` parameters (malloc.h) and the values a plain process reaches with its
#: sliding mmap threshold: blocks up to 32 MiB from the heap, 64 MiB kept free at its top.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_ROOMY_MMAP_THRESHOLD, _ROOMY_TRIM_THRESHOLD = 32 << 20, 64 << 20
#: glibc's fixed mmap threshold once any threshold is set by the environment.
_GLIBC_MMAP_THRESHOLD = 128 << 10
_roomy_lock = threading.Lock()
_roomy_tasks = 0


class _roomy_malloc:  # noqa: N801 - used as a context manager, reads like contextlib's
    """While lmplace tasks run on a dask worker whose environment fixes glibc's trim threshold
    (``MALLOC_TRIM_THRESHOLD_``: the nanny's default pre-spawn environment), give the
    allocator the thresholds a plain process slides to, so the tasks' arrays reuse heap
    memory instead of a fresh mmap (a page fault and a zeroed page per 4 KiB) each time; the
    environment's thresholds are restored, and free memory returned, when the last such task
    of the process ends. Nothing is done elsewhere (no such variable, not glibc)."""

    def __enter__(self):
        global _roomy_tasks
        self._libc = _glibc() if "MALLOC_TRIM_THRESHOLD_" in os.environ else None
        if self._libc is not None:
            with _roomy_lock:
                _roomy_tasks += 1
                if _roomy_tasks == 1:
                    self._libc.mallopt(_M_MMAP_THRESHOLD, _ROOMY_MMAP_THRESHOLD)
                    self._libc.mallopt(_M_TRIM_THRESHOLD, _ROOMY_TRIM_THRESHOLD)
        return self

    def __exit__(self, *exc):
        global _roomy_tasks
        if self._libc is None:
            return
        with _roomy_lock:
            _roomy_tasks -= 1
            if _roomy_tasks == 0:
                self._libc.mallopt(_M_TRIM_THRESHOLD, _env_bytes("MALLOC_TRIM_THRESHOLD_",
                                                                 _ROOMY_TRIM_THRESHOLD))
                self._libc.mallopt(_M_MMAP_THRESHOLD, _env_bytes("MALLOC_MMAP_THRESHOLD_",
                                                                 _GLIBC_MMAP_THRESHOLD))
                self._libc.malloc_trim(0)


def _env_bytes(name: str, default: int) -> int:
    try:
        return int(os.environ.get(name, default))
    except ValueError:
        return default


@functools.lru_cache(maxsize=1)
def _glibc():
    """glibc's C library (ctypes) when this process runs on it, else None."""
    import ctypes
    import platform

    if platform.libc_ver()[0] != "glibc":
        return None
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
        libc.malloc_trim.argtypes = (ctypes.c_size_t,)
        return libc
    except (OSError, AttributeError):
        return None


#: Loggers of dask and distributed (docs/reliability.md: only CRITICAL lines are shown, so
#: they never precede lmplace's own one-line message; ``-q`` silences those too).
DASK_LOGGERS = ("distributed", "dask")


def set_dask_log_level(level: int) -> None:
    """Level of dask's own loggers, children included (CRITICAL; above it under ``-q``)."""
    import logging

    # distributed's config gives child loggers (distributed.client, ...) their own levels
    names = [n for n in list(logging.root.manager.loggerDict)
             if n.split(".")[0] in DASK_LOGGERS]
    for name in {*DASK_LOGGERS, *names}:
        logging.getLogger(name).setLevel(level)


class _quiet_dask:  # noqa: N801 - used as a context manager, reads like contextlib's
    """Silence dask's loggers while it tears down (restoring their levels after)."""

    def __enter__(self):
        import logging

        self._levels = {n: logging.getLogger(n).level
                        for n in [*DASK_LOGGERS, *list(logging.root.manager.loggerDict)]
                        if n.split(".")[0] in DASK_LOGGERS}
        set_dask_log_level(logging.CRITICAL + 1)
        return self

    def __exit__(self, *exc):
        import logging

        for name, level in self._levels.items():
            logging.getLogger(name).setLevel(level)


def _connect(client_class, address: str):
    """A Client of the scheduler at ``address``, or one InputError line within
    :data:`DASK_CONNECT_TIMEOUT_S` seconds."""
    try:
        return client_class(address, timeout=DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        why = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise InputError(f"no Dask scheduler answers at {address} within "
                         f"{DASK_CONNECT_TIMEOUT_S:g} s ({why}); start one with "
                         "`dask scheduler` or check the address", field="address") from None
