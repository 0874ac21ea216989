"""Cross-validation folds on Dask workers (`h4 crossvalidate --workers N`).

Each fold is `calib.fit.crossvalidation.run_fold` on its own rows: independent of the others, so
a LocalCluster of N worker processes (one thread each, loopback only, as `h4 sweep`'s) runs
them side by side. The folds' inputs are sent whole (numpy arrays pickle exactly) and every fit
runs the same code with one BLAS thread, on the caller's evaluation path (compiled or numpy),
so the results are those of the serial run; they are
returned in fold order, and `progress` is called in fold order as each is ready.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from calib.errors import CalibError
from calib.robot import chain_batch

LOOPBACK = "127.0.0.1"
# How long a local cluster's workers may take to start: a spawned worker imports numpy and
# scipy (and a sweep's the testbed: 30 s at load 15); Dask alone would wait for ever for a
# worker that hangs at its start.
WORKER_START_TIMEOUT_S = 300.0


@contextlib.contextmanager
def started_cluster(
    n_workers: int, what: str, timeout: float | None = None, **kwargs: Any
) -> Iterator[Any]:
    """A distributed.LocalCluster(**kwargs) whose `n_workers` workers are running (their
    preloads done), closed on leaving; a CalibError in one line, naming `what` the workers
    are for, when they are not running within `timeout` seconds (None: WORKER_START_TIMEOUT_S;
    the cluster closed, its workers killed)."""
    from distributed import LocalCluster
    from distributed.worker_memory import parse_memory_limit

    # started empty and scaled, so that the wait for the workers is Dask's bounded one
    # (LocalCluster(n_workers=N) waits for them without a bound); each worker gets the
    # memory limit LocalCluster(n_workers=N) would give it
    timeout = WORKER_START_TIMEOUT_S if timeout is None else timeout
    memory = parse_memory_limit("auto", 1, n_workers, logger=logging.getLogger(__name__))
    before = _children()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "port 8787 is in use": the dashboard takes another
        cluster = LocalCluster(n_workers=0, memory_limit=memory, **kwargs)
    with cluster:
        cluster.scale(n_workers)
        try:
            cluster.wait_for_workers(n_workers, timeout)
        except TimeoutError as exc:
            running = getattr(exc, "available_workers", "some")
            _kill_hung_workers(cluster, before)
            raise CalibError(
                f"{what}: {running} of {n_workers} local Dask workers running after {timeout:g} s"
                " (a worker hangs at its start); nothing was run"
            ) from None
        yield cluster


def _on_the_path(compiled: bool, run: Callable[..., Any], *args: Any) -> Any:
    """run(*args) on the evaluations' path of the process that submitted it: the compiled
    kernels loaded in the worker too where they are in the caller (calib.robot.chain_batch),
    so that the folds' results are the serial run's to the bit."""
    if compiled:
        chain_batch.use_kernels()
    return run(*args)


def _children() -> set[int]:
    import psutil  # Dask's own dependency

    return {child.pid for child in psutil.Process().children()}


def _kill_hung_workers(cluster: Any, before: set[int]) -> None:
    """SIGKILL this process's children started with the cluster (`before`: the children
    before it) that are not running workers: Dask's close waits for a starting worker to be
    running before it stops it (distributed.nanny.WorkerProcess.kill), i.e. for ever for
    one that hangs, and the nanny of a worker that dies while it starts does not start
    another. multiprocessing's resource tracker (a spawned cluster's) is left alone."""
    import os
    import signal

    import psutil

    info = getattr(cluster, "scheduler_info", None) or {}
    running = {w.get("pid") for w in info.get("workers", {}).values()}
    for pid in _children() - before - running:
        with contextlib.suppress(psutil.Error, ProcessLookupError):
            if "resource_tracker" in " ".join(psutil.Process(pid).cmdline()):
                continue
            os.kill(pid, signal.SIGKILL)


def run_folds(
    run: Callable[..., Any],
    calls: Sequence[tuple[Any, ...]],
    workers: int,
    progress: Callable[[Any, int], None] | None = None,
) -> list[Any]:
    """[run(*args) for args in calls] on a LocalCluster of `workers` processes, in order;
    progress(result, len(calls)) after each, in order."""
    from distributed import Client

    cluster = started_cluster(
        min(workers, len(calls)) or 1,
        f"--workers {workers}",
        threads_per_worker=1,
        processes=True,
        host=LOOPBACK,
        dashboard_address=None,
        silence_logs=logging.ERROR,
        env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    )
    with cluster as local, Client(local) as client:
        path = chain_batch.compiled()
        futures = [client.submit(_on_the_path, path, run, *args, pure=False) for args in calls]
        results = []
        for f in futures:
            result = f.result()
            if progress is not None:
                progress(result, len(calls))
            results.append(result)
    return results
