"""Running node syntheses: a content-addressed node cache and pluggable executors.

A node folder is named by :func:`node_key` (center, system, node params, seed), so a finished
node is never computed twice: a rerun, a resumed build or another scenario with the same node
simply loads it. The folder holds ``policy.zip`` (SB3, ``PPO.load``-able; a pickle-bearing
format, so :func:`load_node` does not read it), ``actor.pt`` and ``lyapunov.pt`` (plain state
dicts, read with ``weights_only=True``), and ``node.json`` (every number and curve). Syntheses of one batch run serially, in a local process pool, or
on Ray; the results do not depend on which, nor on the number of workers, because every node's
seed is fixed by its center and the batches are fixed by the planner, not by the workers.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from .lyapunov import LyapunovNet
from .nets import make_actor
from .node import REVISION, Node, node_seed, synthesize_node
from .params import ExecutorParams, NodeParams, SystemParams, digest
from .ppo import FUSED_REVISION, PolicyController, TrainingCurve
from .store import StoreError, atomic_dir, clean_stale, read_json, write_json

FORMAT = 1     # the folder's layout (node.json's fields)


def node_key(center: Sequence[float], sys: SystemParams, cfg: NodeParams, seed: int) -> str:
    """The cache key: everything that decides the node.

    ``ppo.update: sb3`` leaves the update out of the key (SB3's own update is the reference
    the key always meant); 'fused' rounds differently and keys its own nodes, with its
    revision (``ppo.FUSED_REVISION``)."""
    ppo = {k: v for k, v in dataclasses.asdict(cfg.ppo).items()
           if k != "update" or v != "sb3"}
    if cfg.ppo.update == "fused":
        ppo["update"] = f"fused/{FUSED_REVISION}"
    return digest([float(center[0]), float(center[1])], sys,
                  {**dataclasses.asdict(cfg), "ppo": ppo}, seed, FORMAT, REVISION)


def save_node(node: Node, model: Any, folder: Path) -> None:
    """Write the node folder atomically (it appears complete or not at all)."""
    with atomic_dir(Path(folder)) as tmp:
        if model is not None:
            model.save(tmp / "policy.zip")
        torch.save(node.controller.actor.state_dict(), tmp / "actor.pt")
        torch.save(node.lyapunov.state_dict(), tmp / "lyapunov.pt")
        write_json(tmp / "node.json", {
            "format": FORMAT, "revision": REVISION, "center": node.center,
            "equilibrium": node.equilibrium,
            "radius": node.radius, "level": node.level, "sublevel_radius": node.sublevel_radius,
            "accepted": node.accepted, "seed": node.seed, "rest_speed": node.rest_speed,
            "seconds": node.seconds, "lyapunov_fits": node.lyapunov_fits,
            "lyapunov_loss": node.lyapunov_loss,
            "curve": {"timesteps": node.curve.timesteps,
                      "episode_reward": node.curve.episode_reward,
                      "eval_timesteps": node.curve.eval_timesteps,
                      "eval_reward": node.curve.eval_reward,
                      "stopped_early": node.curve.stopped_early}})


def load_node(folder: Path, sys: SystemParams, cfg: NodeParams) -> Node:
    """Load a node folder written by :func:`save_node`; StoreError if it is malformed."""
    folder = Path(folder)
    meta = read_json(folder / "node.json")
    try:
        if meta.get("format") != FORMAT:
            raise StoreError(f"{folder}/node.json: format {meta.get('format')!r}, "
                             f"expected {FORMAT}")
        actor = make_actor(cfg.ppo.pi_arch, cfg.ppo.activation)
        actor.load_state_dict(torch.load(folder / "actor.pt", weights_only=True))
        eq = np.asarray(meta["equilibrium"], dtype=np.float64)
        V = LyapunovNet(cfg.lyapunov.hidden, eq)
        V.load_state_dict(torch.load(folder / "lyapunov.pt", weights_only=True))
        seconds = {k: float(v) for k, v in meta["seconds"].items()}
        # folders written before lyapunov_fits had its own field kept it among the seconds
        fits = int(meta.get("lyapunov_fits", seconds.pop("lyapunov_fits", 1)))
        cv = meta["curve"]
        curve = TrainingCurve(*(np.asarray(cv[k], dtype=np.float64) for k in
                                ("timesteps", "episode_reward", "eval_timesteps",
                                 "eval_reward")), bool(cv["stopped_early"]))
        return Node(np.asarray(meta["center"], dtype=np.float64), eq, float(meta["radius"]),
                    float(meta["level"]), float(meta["sublevel_radius"]),
                    bool(meta["accepted"]), int(meta["seed"]), float(meta["rest_speed"]),
                    curve, np.asarray(meta["lyapunov_loss"], dtype=np.float64),
                    seconds, PolicyController(actor.eval(), sys), V.eval(), fits)
    except StoreError:
        raise
    except Exception as err:  # missing keys, wrong types, torch's unpickler on foreign content
        raise StoreError(f"{folder}: malformed node folder ({type(err).__name__}: {err})"
                         ) from None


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
