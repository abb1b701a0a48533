"""Independent tasks in order, serially or on a spawned local process pool, with progress."""

from __future__ import annotations

import atexit
from typing import Any, Callable, Iterable, Sequence

_POOLS: dict[int, Any] = {}
"""spawned pools without an initializer, by their number of workers: kept for the process's
later calls (a stage proves its nodes, then its hops; a share runs one pool per goal), since
spawning one costs seconds of imports in every worker"""


def _spawn(workers: int, initializer: Callable[..., None] | None = None,
           initargs: tuple = ()) -> Any:
    """A local pool of ``workers`` spawned processes, each set up by ``initializer``."""
    import concurrent.futures as cf
    import multiprocessing as mp
    return cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                  initializer=initializer, initargs=initargs)


def _shared_pool(workers: int) -> Any:
    pool = _POOLS.get(workers)
    if pool is None:
        if not _POOLS:
            atexit.register(_close_pools)
        pool = _POOLS[workers] = _spawn(workers)
    return pool


def _close_pools() -> None:
    """The kept pools shut down at exit, before the interpreter tears its modules down (a
    pool collected after that fails in its own weakref callback)."""
    while _POOLS:
        _POOLS.popitem()[1].shutdown(wait=True, cancel_futures=True)


def run_ordered(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int,
                progress: Callable[[int, int], None] | None = None,
                initializer: Callable[..., None] | None = None, initargs: tuple = (),
                each: Callable[[int, Any], None] | None = None) -> list[Any]:
    """``[fn(t) for t in tasks]``, on ``workers`` spawned processes when more than one (each
    set up by ``initializer(*initargs)``, which also runs here when serial); results in task
    order, whatever order they finish in. ``progress(done, total)`` follows; ``each(k, r)``
    receives every result as it comes (so a caller keeps what is finished if the run is
    interrupted). A pool without an initializer stays up for the next call with as many
    workers (:data:`_POOLS`); one whose run fails or is interrupted is shut down."""
    pool, shared = None, False
    if workers <= 1 or len(tasks) <= 1:
        if initializer is not None:
            initializer(*initargs)
        results: Iterable[Any] = map(fn, tasks)
    elif initializer is None:
        pool, shared = _shared_pool(workers), True
        results = pool.map(fn, tasks)
    else:
        pool = _spawn(workers, initializer, initargs)
        results = pool.map(fn, tasks)
    out = []
    done = False
    try:
        for k, r in enumerate(results):
            out.append(r)
            if each:
                each(k, r)
            if progress:
                progress(k + 1, len(tasks))
        done = True
    finally:
        if pool is not None and not (shared and done):
            pool.shutdown(cancel_futures=True)
            if shared:
                _POOLS.pop(workers, None)
    return out
