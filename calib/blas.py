"""One BLAS thread for small-matrix work.

The matrices of calibration (P ~ 40 parameters, a few thousand rows) are far too small for a
multi-threaded BLAS to pay: on a 2-core machine two OpenBLAS threads made the pose-selection
experiment about 3x slower in wall time (and `design_bound` 5-30x) than one, with identical
results. `one_blas_thread` limits the BLAS libraries numpy and scipy loaded to one thread for
the duration of a block (the fit, compensation, selection, the environment);
`single_blas_thread` is the same as a decorator. Nesting is free (an inner block finds one
thread already and does nothing).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any, ParamSpec, TypeVar

import threadpoolctl

_P = ParamSpec("_P")
_R = TypeVar("_R")


@functools.cache
def _blas_libraries() -> tuple[Any, ...]:
    """threadpoolctl's controllers of the BLAS libraries loaded (numpy's and scipy's)."""
    ctl = threadpoolctl.ThreadpoolController()
    return tuple(lib for lib in ctl.lib_controllers if lib.user_api == "blas")


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS limited to one thread inside the block (threadpoolctl's limit, without its
    per-call introspection of the loaded libraries); the previous counts afterwards."""
    libs = _blas_libraries()
    before = [lib.get_num_threads() for lib in libs]
    for lib, k in zip(libs, before):
        if k != 1:
            lib.set_num_threads(1)
    try:
        yield
    finally:
        for lib, k in zip(libs, before):
            if k != 1:
                lib.set_num_threads(k)


def single_blas_thread(func: Callable[_P, _R]) -> Callable[_P, _R]:
    """`func` run inside `one_blas_thread`."""

    @functools.wraps(func)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with one_blas_thread():
            return func(*args, **kwargs)

    return wrapper
