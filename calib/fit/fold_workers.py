"""Cross-validation folds on Dask workers (`h4 crossvalidate --workers N`).

Each fold is `calib.fit.crossvalidation.run_fold` on its own rows: independent of the others, so
a LocalCluster of N worker processes (one thread each, loopback only, as `h4 sweep`'s) runs
them side by side. The folds' inputs are sent whole (numpy arrays pickle exactly) and every fit
runs the same code with one BLAS thread, so the results are those of the serial run; they are
returned in fold order, and `progress` is called in fold order as each is ready.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Sequence
from typing import Any

LOOPBACK = "127.0.0.1"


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
        futures = [client.submit(run, *args, pure=False) for args in calls]
        results = []
        for f in futures:
            result = f.result()
            if progress is not None:
                progress(result, len(calls))
            results.append(result)
    return results
