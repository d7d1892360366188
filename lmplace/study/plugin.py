"""Built-in plugin: the serial, process and dask executors."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl
from lmplace.study.executors import DaskExecutor, ProcessExecutor, SerialExecutor


@hookimpl
def lmplace_register_executors(register):
    register("serial", SerialExecutor, summary="one trial after another, in this process")
    register("process", ProcessExecutor, summary="a local process pool on all cores")
    register("dask", DaskExecutor,
             summary="dask.distributed: a scheduler at --address, or a LocalCluster")
