"""A Dask preload whose setup never ends (tests/test_sweep_workers.py): a worker that hangs
at its start, as a forked worker would on a lock its parent's other thread held."""

from __future__ import annotations

import asyncio
from typing import Any


async def dask_setup(worker: Any) -> None:
    await asyncio.sleep(3600)  # on the worker's event loop, which stays free to close it
