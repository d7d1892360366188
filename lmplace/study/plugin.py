"""Built-in plugin: the serial, process and dask executors."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_executors(register):
    # imported here, not at module level: loading the plugin must stay cheap (`lmplace -h`)
    from lmplace.study.executors import DaskExecutor, ProcessExecutor, SerialExecutor

    register("serial", SerialExecutor, summary="one trial after another, in this process")
    register("process", ProcessExecutor, summary="a local process pool on all cores")
    register("dask", DaskExecutor,
             summary="dask.distributed: a scheduler at --address, or a LocalCluster")
