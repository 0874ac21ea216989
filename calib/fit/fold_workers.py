"""Cross-validation folds on Dask workers (`h4 crossvalidate --workers N`).

Each fold is `calib.fit.crossvalidation.run_fold` on its own rows: independent of the others, so
a LocalCluster of N worker processes (one thread each, loopback only, as `h4 sweep`'s) runs
them side by side. The folds' inputs are sent whole (numpy arrays pickle exactly) and every fit
runs the same code with one BLAS thread, on the caller's evaluation path (compiled or numpy),
so the results are those of the serial run; they are
returned in fold order, and `progress` is called in fold order as each is ready.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from calib.robot import chain_batch

LOOPBACK = "127.0.0.1"


def _on_the_path(compiled: bool, run: Callable[..., Any], *args: Any) -> Any:
    """run(*args) on the evaluations' path of the process that submitted it: the compiled
    kernels loaded in the worker too where they are in the caller (calib.robot.chain_batch),
    so that the folds' results are the serial run's to the bit."""
    if compiled:
        chain_batch.use_kernels()
    return run(*args)


def run_folds(
    run: Callable[..., Any],
    calls: Sequence[tuple[Any, ...]],
    workers: int,
    progress: Callable[[Any, int], None] | None = None,
) -> list[Any]:
    """[run(*args) for args in calls] on a LocalCluster of `workers` processes, in order;
    progress(result, len(calls)) after each, in order."""
    from distributed import Client, LocalCluster

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "port 8787 is in use": the dashboard takes another
        cluster = LocalCluster(
            n_workers=min(workers, len(calls)) or 1,
            threads_per_worker=1,
            processes=True,
            host=LOOPBACK,
            dashboard_address=None,
            silence_logs=logging.ERROR,
            env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
        )
    with cluster, Client(cluster) as client:
        path = chain_batch.compiled()
        futures = [client.submit(_on_the_path, path, run, *args, pure=False) for args in calls]
        results = []
        for f in futures:
            result = f.result()
            if progress is not None:
                progress(result, len(calls))
            results.append(result)
    return results
