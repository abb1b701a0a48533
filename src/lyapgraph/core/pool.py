"""Independent tasks in order, serially or on a spawned local process pool, with progress."""

from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence


def run_ordered(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int,
                progress: Callable[[int, int], None] | None = None,
                initializer: Callable[..., None] | None = None, initargs: tuple = (),
                each: Callable[[int, Any], None] | None = None) -> list[Any]:
    """``[fn(t) for t in tasks]``, on ``workers`` spawned processes when more than one (each
    set up by ``initializer(*initargs)``, which also runs here when serial); results in task
    order, whatever order they finish in. ``progress(done, total)`` follows; ``each(k, r)``
    receives every result as it comes (so a caller keeps what is finished if the run is
    interrupted)."""
    pool = None
    if workers <= 1 or len(tasks) <= 1:
        if initializer is not None:
            initializer(*initargs)
        results: Iterable[Any] = map(fn, tasks)
    else:
        import concurrent.futures as cf
        import multiprocessing as mp
        pool = cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                      initializer=initializer, initargs=initargs)
        results = pool.map(fn, tasks)
    out = []
    try:
        for k, r in enumerate(results):
            out.append(r)
            if each:
                each(k, r)
            if progress:
                progress(k + 1, len(tasks))
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return out
