"""What a worker of `h4 sweep`'s local cluster is before its first task (a Dask preload).

The local cluster's workers are forked from the sweep's own process once it has imported
the experiment's module (testbed.sweep.connect): a forked worker starts with numpy, scipy,
MuJoCo and the testbed already imported, where a spawned one (Dask's default) would import
them again, each worker on its own (about 1.5 s quiet, 10 s on a busy machine). Where fork
is not the platform's way (macOS, Windows) the workers are spawned and this preload imports
the experiment's module at their start, before the first task.

A forked worker also inherits its parent's BLAS thread pools (as many threads as cores,
where Dask gives a spawned worker one through OPENBLAS_NUM_THREADS and the like); two such
workers on two cores would oversubscribe them, so `dask_setup` limits them to one thread.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
from typing import Any

START_METHOD_ENV = "H4_SWEEP_START_METHOD"  # fork or spawn; unset: fork where it is the norm
START_METHODS = ("fork", "spawn")


def start_method() -> str:
    """How the local cluster starts its workers: `fork` on Linux, `spawn` elsewhere (fork is
    unsafe on macOS and absent on Windows); H4_SWEEP_START_METHOD=spawn (or fork) chooses."""
    chosen = os.environ.get(START_METHOD_ENV, "").strip()
    if not chosen:
        return "fork" if sys.platform.startswith("linux") else "spawn"
    if chosen not in START_METHODS:
        from calib.errors import CalibError

        raise CalibError(f"{START_METHOD_ENV}={chosen!r}: expected fork or spawn")
    return chosen


READY: dict[str, Any] = {}  # set in the worker by dask_setup: when, the BLAS threads' limit


def dask_setup(worker: Any) -> None:
    """Run by Dask in each worker process before it takes tasks (the `preload` of the
    local cluster, after the experiment's module, which a forked worker has already)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)  # kept: the limit holds until restored
    quiet_on_interrupt()
    READY.update(pid=os.getpid(), at=time.time())


QUIET_LOGGERS = ("distributed", "tornado", "asyncio")


def silence_dask_loggers() -> None:
    """Nothing more from this process's Dask, tornado and asyncio loggers."""
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def quiet_on_interrupt() -> None:
    """On a Ctrl-C, silence this process's Dask loggers, then do what SIGINT did before.

    A terminal's Ctrl-C reaches the whole process group, the workers too. The sweep closes
    the scheduler while a worker still runs, and the worker's next heartbeat logs "Failed to
    communicate with scheduler" with a traceback (seen under load, issue 24 #12), where the
    user should read the sweep's own lines and "h4: interrupted" alone. The sweep's process
    silences its own loggers (testbed.sweep._quiet_shutdown); a worker's are its own."""
    try:
        before = signal.getsignal(signal.SIGINT)
    except ValueError:  # not the main thread: nothing to chain to
        return

    def on_interrupt(signum: int, frame: Any) -> None:
        silence_dask_loggers()
        if callable(before):
            before(signum, frame)
        elif before == signal.SIG_DFL:
            raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGINT, on_interrupt)
    except ValueError:  # not the main thread
        pass
