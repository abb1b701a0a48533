"""Running node syntheses: a content-addressed node cache and pluggable executors.

A node folder is named by :func:`lyapgraph.node.node_key` (center, system, node params, seed),
so a finished node is never computed twice: a rerun, a resumed build or another scenario with
the same node simply loads it. Syntheses of one batch run serially, in a local process pool, or
on Ray; the results do not depend on which, nor on the number of workers, because every node's
seed is fixed by its center and the batches are fixed by the planner, not by the workers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .node import Node, load_node, node_key, node_seed, save_node, synthesize_node
from .params import ExecutorParams, NodeParams, SystemParams
from .store import clean_stale


def _job(center: tuple[float, float], sys: SystemParams, cfg: NodeParams, seed: int,
         folder: str) -> str:
    """Synthesize one node into ``folder`` (runs in a worker)."""
    import torch
    torch.set_num_threads(cfg.ppo.torch_threads)
    node, model = synthesize_node(center, sys, cfg, seed)
    save_node(node, model, Path(folder))
    return folder


class Synthesizer:
    """Callable: centers -> Nodes, using the cache in ``cache_dir`` and the chosen executor."""

    def __init__(self, sys: SystemParams, cfg: NodeParams, base_seed: int, cache_dir: Path,
                 executor: ExecutorParams,
                 on_done: Callable[[Node], None] | None = None) -> None:
        self.sys, self.cfg, self.base_seed = sys, cfg, base_seed
        self.cache_dir = Path(cache_dir)
        self.executor = executor
        self.on_done = on_done
        self._pool = None
        self.computed = 0   # nodes synthesized by this instance (not loaded from cache)
        clean_stale(self.cache_dir)

    def key(self, center: Sequence[float]) -> str:
        return node_key(center, self.sys, self.cfg, node_seed(center, self.base_seed))

    def folder(self, center: Sequence[float]) -> Path:
        return self.cache_dir / self.key(center)

    def __call__(self, centers: Sequence[Sequence[float]]) -> list[Node]:
        todo = [(float(c[0]), float(c[1])) for c in centers
                if not (self.folder(c) / "node.json").exists()]
        if todo:
            self._run(todo)
            self.computed += len(todo)
        nodes = [load_node(self.folder(c), self.sys, self.cfg) for c in centers]
        if self.on_done:
            for n in nodes:
                self.on_done(n)
        return nodes

    def _run(self, todo: list[tuple[float, float]]) -> None:
        args = [(c, self.sys, self.cfg, node_seed(c, self.base_seed), str(self.folder(c)))
                for c in todo]
        kind, workers = self.executor.kind, self.executor.workers
        if kind == "serial" or (kind == "process" and (workers == 1 or len(todo) == 1)):
            for a in args:
                _job(*a)
        elif kind == "process":
            import concurrent.futures as cf
            import multiprocessing as mp
            if self._pool is None:
                self._pool = cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
            for f in [self._pool.submit(_job, *a) for a in args]:
                f.result()
        else:
            import ray
            if not ray.is_initialized():
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                         runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(
                             [str(Path(__file__).resolve().parents[1])])}})
            remote = ray.remote(num_cpus=1)(_job)
            ray.get([remote.remote(*a) for a in args])

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


def synthesize_many(centers: Sequence[Sequence[float]], sys: SystemParams, cfg: NodeParams,
                    base_seed: int, cache_dir: Path, executor: ExecutorParams) -> list[Node]:
    """One-shot helper: synthesize (or load) every center."""
    s = Synthesizer(sys, cfg, base_seed, cache_dir, executor)
    try:
        return s(np.asarray(centers, dtype=np.float64).reshape(-1, 2).tolist())
    finally:
        s.close()
