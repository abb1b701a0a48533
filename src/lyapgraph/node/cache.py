"""Running node syntheses: a content-addressed node cache and pluggable executors.

A node folder is named by :func:`node_key` (center, system, node params, seed), so a finished
node is never computed twice: a rerun, a resumed build or another scenario with the same node
simply loads it. The folder holds ``policy.zip`` (SB3, ``PPO.load``-able; a pickle-bearing
format, so :func:`load_node` does not read it), ``actor.pt`` and ``lyapunov.pt`` (plain state
dicts, read with ``weights_only=True``), and ``node.json`` (every number and curve).
Syntheses of one round run serially, in a local process pool, or on Ray (a local instance or
a cluster joined by address); the results do not depend on which, nor on the number of
workers, because every node's seed is fixed by its center, the rounds are fixed by the
planner, not by the workers, and a batched node does not depend on the others trained with
it. A job synthesizes a *pack* of nodes (several with ``ppo.update: batched``, one otherwise)
and returns each node folder's files as bytes; the driver writes the cache, so workers need
no shared file system.
"""

from __future__ import annotations

import dataclasses
import io
import math
import re
import zipfile
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from ..core.params import MAX_SEED, REFIT_KEYS, ExecutorParams, NodeParams, digest, show
from ..core.store import (MARKER, StoreError, atomic_dir, clean_stale, marker_kind, read_bounded,
                          read_json_object, write_json, write_marker)
from ..systems import System
from .batchppo import BATCHED_REVISION
from .lyapunov import LyapunovNet, lyapunov_weights
from .nets import make_actor
from .ppo import FUSED_REVISION, PolicyController, Start, TrainingCurve
from .synthesis import REVISION, Node, Warm, node_seed, pack_size, synthesize_nodes

FORMAT = 1     # the folder's layout (node.json's fields)
KEY = re.compile(r"[0-9a-f]{16}")   # a node cache key (core.fields.digest: 16 hex digits)


def node_key(center: Sequence[float], system: System, cfg: NodeParams, seed: int,
             start: str | None = None) -> str:
    """The cache key: everything that decides the node.

    ``ppo.update: sb3`` leaves the update out of the key (SB3's own update is the reference
    the key always meant); 'fused' and 'batched' round and draw differently and key their own
    nodes, with their revisions (``ppo.FUSED_REVISION``, ``batchppo.BATCHED_REVISION``). The
    stack size is not in the key: a batched node does not depend on its stack. ``start``: the
    key of the node a warm node starts from; then the warm params are in the key too (less
    a Lyapunov start 'scratch' and restarts equal to ``lyapunov.restarts``, which every warm
    node had before those were choices). A node
    trained from scratch has the same key whatever ``init`` says (it is the same node), and
    ``equilibrium.aim: shift`` (the re-aim every node had before there was a choice) is left
    out of the key as well."""
    ppo = {k: v for k, v in dataclasses.asdict(cfg.ppo).items()
           if (k != "update" or v != "sb3") and k != "stack"}
    if cfg.ppo.update == "fused":
        ppo["update"] = f"fused/{FUSED_REVISION}"
    elif cfg.ppo.update == "batched":
        ppo["update"] = f"batched/{BATCHED_REVISION}"
    node = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("init", "warm")}
    if cfg.equilibrium.aim == "shift":      # the re-aim every stored node was made with
        del node["equilibrium"]["aim"]
    if cfg.lyapunov.refit == "fresh":       # the restarts every stored node was made with
        for k in REFIT_KEYS:
            del node["lyapunov"][k]
    parts: list[Any] = [[float(c) for c in center], system, {**node, "ppo": ppo}, seed, FORMAT,
                        REVISION]
    if start is not None:
        warm = dataclasses.asdict(cfg.warm)
        if warm["lyapunov"] == "scratch":   # the fit every warm node had before the choice
            del warm["lyapunov"]
        if warm["restarts"] == cfg.lyapunov.restarts:   # as every warm node before the key
            del warm["restarts"]
        parts += [{"start": start, "warm": warm}]
    return digest(*parts)


def save_node(node: Node, model: Any, folder: Path) -> None:
    """Write the node folder atomically (it appears complete or not at all)."""
    with atomic_dir(Path(folder)) as tmp:
        if model is not None:
            model.save(tmp / "policy.zip")
        torch.save(node.controller.actor.state_dict(), tmp / "actor.pt")
        torch.save(node.lyapunov.state_dict(), tmp / "lyapunov.pt")
        write_marker(tmp, "node")
        write_json(tmp / "node.json", {
            "format": FORMAT, "revision": REVISION, "center": node.center,
            "equilibrium": node.equilibrium,
            "radius": node.radius, "level": node.level, "sublevel_radius": node.sublevel_radius,
            "accepted": node.accepted, "seed": node.seed, "rest_speed": node.rest_speed,
            "seconds": node.seconds, "lyapunov_fits": node.lyapunov_fits,
            "lyapunov_loss": node.lyapunov_loss, "aim_shift": node.aim_shift,
            **({} if node.warm is None else {"warm": dataclasses.asdict(node.warm)}),
            "curve": {"timesteps": node.curve.timesteps,
                      "episode_reward": node.curve.episode_reward,
                      "eval_timesteps": node.curve.eval_timesteps,
                      "eval_reward": node.curve.eval_reward,
                      "stopped_early": node.curve.stopped_early}})


def is_node_folder(folder: Path) -> bool:
    """Whether ``folder`` carries the marker :func:`save_node` writes (never guessed from
    its files)."""
    return marker_kind(Path(folder)) == "node"


def _state_dict(path: Path) -> dict[str, torch.Tensor]:
    """A plain tensor state dict, finite, from a regular file of at most MAX_BYTES; refuses
    anything that needs unpickling."""
    return _tensors(read_bounded(path), path)


def _tensors(data: bytes, path: Path) -> dict[str, torch.Tensor]:
    """:func:`_state_dict` of bytes read from ``path`` (named in the errors)."""
    try:
        sd = torch.load(io.BytesIO(data), weights_only=True)
    except FileNotFoundError:
        raise StoreError(f"{path}: missing") from None
    except Exception as err:   # torch's unpickler raises its own types on foreign content
        first = (str(err).splitlines() or [type(err).__name__])[0]
        if "weights_only" in str(err) or "Unsupported" in str(err):
            first = "holds objects other than tensors; refused (it would run code to load)"
        raise StoreError(f"{path}: not a tensor state dict ({first[:100]})") from None
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise StoreError(f"{path}: not a tensor state dict")
    for k, v in sd.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise StoreError(f"{path}: {k} holds NaN or infinite weights")
    return sd


def _number(meta: dict, key: str, where: str, lo: float = -math.inf, hi: float = math.inf
            ) -> float:
    v = meta.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
        raise StoreError(f"{where}: {key} must be a number in [{lo:g}, {hi:g}], got {show(v)}")
    return float(v)


def _vector(meta: dict, key: str, where: str, bound: float, dim: int) -> np.ndarray:
    v = meta.get(key)
    try:
        x = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        x = np.zeros(0)
    if x.shape != (dim,) or not np.all(np.abs(x) <= bound):
        names = ", ".join(f"x{i + 1}" for i in range(dim))
        raise StoreError(f"{where}: {key} must be a point [{names}] within {bound:g} of the "
                         f"origin, got {show(v)}")
    return x


def _series(cv: dict, key: str, where: str, finite: bool) -> np.ndarray:
    try:
        x = np.asarray(cv[key], dtype=np.float64).reshape(-1)
    except (KeyError, TypeError, ValueError):
        raise StoreError(f"{where}: {key} must be a list of numbers") from None
    if finite and not np.all(np.isfinite(x)):
        raise StoreError(f"{where}: {key} holds NaN or infinite values")
    return x


def load_node(folder: Path, system: System, cfg: NodeParams) -> Node:
    """Load a node folder written by :func:`save_node`, checking every stored value (types,
    ranges, finiteness, weights); StoreError names the file and field."""
    folder = Path(folder)
    where = f"{folder}/node.json"
    meta = read_json_object(folder / "node.json")
    if meta.get("format") != FORMAT:
        raise StoreError(f"{where}: format {show(meta.get('format'))}, expected {FORMAT}")
    n = system.state_dim
    box = system.scale + cfg.roa.eta_ub          # an equilibrium may rest just past the box
    center = _vector(meta, "center", where, system.scale, n)
    eq = _vector(meta, "equilibrium", where, box, n)
    radius = _number(meta, "radius", where, 0.0, cfg.roa.eta_ub)
    sublevel = _number(meta, "sublevel_radius", where, 0.0, radius)
    level = _number(meta, "level", where)
    seed = int(_number(meta, "seed", where, 0, MAX_SEED))
    speed = _number(meta, "rest_speed", where, 0.0)
    if not isinstance(meta.get("accepted"), bool) or meta["accepted"] != (
            radius > cfg.roa.eta_lb):
        raise StoreError(f"{where}: accepted must say whether radius > eta_lb "
                         f"({cfg.roa.eta_lb:g})")
    secs = meta.get("seconds")
    if not isinstance(secs, dict):
        raise StoreError(f"{where}: seconds must be an object")
    # folders written before lyapunov_fits had its own field kept it among the seconds
    secs = dict(secs)
    fits = secs.pop("lyapunov_fits", meta.get("lyapunov_fits", 1))
    seconds = {str(k): _number(secs, k, where, 0.0) for k in secs}
    # a kept warm node fitted as a warm attempt does (node.warm.restarts), any other as a
    # cold node (a fallback is its cold twin)
    w = meta.get("warm")
    kept_warm = isinstance(w, dict) and w.get("fallback") is False
    most = 1 + (cfg.warm.restarts if kept_warm else cfg.lyapunov.restarts)
    if isinstance(fits, bool) or not isinstance(fits, (int, float)) or not 1 <= fits <= most:
        raise StoreError(f"{where}: lyapunov_fits must be 1 to {most}")
    cv = meta.get("curve")
    if not isinstance(cv, dict) or not isinstance(cv.get("stopped_early"), bool):
        raise StoreError(f"{where}: curve must hold the training curves and stopped_early")
    curve = TrainingCurve(timesteps=_series(cv, "timesteps", where, True),
                          # NaN: no episode ended in that rollout
                          episode_reward=_series(cv, "episode_reward", where, False),
                          eval_timesteps=_series(cv, "eval_timesteps", where, True),
                          eval_reward=_series(cv, "eval_reward", where, True),
                          stopped_early=cv["stopped_early"])
    loss = _series(meta, "lyapunov_loss", where, True)
    # the re-aim's shift stays within the box's width (a larger one aims at nothing the box
    # holds); folders from before the re-aim hold none
    shift = (_vector(meta, "aim_shift", where, max(cfg.roa.eta_ub, 2 * system.scale), n)
             if "aim_shift" in meta else np.zeros(n))
    warm = _warm(meta, where) if "warm" in meta else None    # a cold node holds none
    actor = make_actor(n, cfg.ppo.pi_arch, cfg.ppo.activation, system.control_dim)
    V = LyapunovNet(cfg.lyapunov.hidden, eq)
    for net, name in ((actor, "actor.pt"), (V, "lyapunov.pt")):
        try:
            net.load_state_dict(_state_dict(folder / name))
        except RuntimeError as err:      # shapes or names of another architecture
            raise StoreError(f"{folder / name}: does not fit the params' network "
                             f"({str(err).splitlines()[0][:100]})") from None
    return Node(center=center, equilibrium=eq, radius=radius, level=level,
                sublevel_radius=sublevel, accepted=bool(meta["accepted"]), seed=seed,
                rest_speed=speed, curve=curve, lyapunov_loss=loss, seconds=seconds,
                controller=PolicyController(actor.eval(), system), lyapunov=V.eval(),
                lyapunov_fits=int(fits), aim_shift=shift, warm=warm)


def _warm(meta: dict, where: str) -> Warm:
    w = meta["warm"]
    if not isinstance(w, dict) or set(w) != {"start", "timesteps", "fallback"}:
        raise StoreError(f"{where}: warm must hold start, timesteps and fallback")
    if not isinstance(w["start"], str) or not KEY.fullmatch(w["start"]):
        raise StoreError(f"{where}: warm.start must be a node cache key (16 hex digits), got "
                         f"{show(w['start'])}")
    if not isinstance(w["fallback"], bool):
        raise StoreError(f"{where}: warm.fallback must be true or false")
    return Warm(w["start"], int(_number(w, "timesteps", f"{where}: warm", 0, 10**12)),
                w["fallback"])


def read_start(folder: Path, node: Node, lyapunov: bool = False) -> Start:
    """The warm start a node folder offers: its SB3 policy's weights, read from
    ``policy.zip``'s ``policy.pth`` as a plain tensor state dict (the archive's pickled
    ``data`` entry is never read), and with ``lyapunov`` its Lyapunov net's weights (the
    loaded node's)."""
    folder = Path(folder)
    try:
        with zipfile.ZipFile(io.BytesIO(read_bounded(folder / "policy.zip"))) as z:
            data = z.read("policy.pth")
    except (zipfile.BadZipFile, KeyError):
        raise StoreError(f"{folder / 'policy.zip'}: not an SB3 model archive with "
                         f"policy.pth") from None
    return Start(folder.name, np.asarray(node.equilibrium, dtype=np.float64),
                 _tensors(data, folder / "policy.zip"),
                 lyapunov_weights(node.lyapunov) if lyapunov else None)


Files = dict[str, bytes]
"""a node folder's files by name"""


def _pack_job(centers: list[tuple[float, ...]], system: System, cfg: NodeParams,
              seeds: list[int], starts: list[Start | None]) -> list[Files]:
    """Synthesize a pack of nodes (runs in a worker) -> each node folder's files."""
    import tempfile
    torch.set_num_threads(cfg.ppo.torch_threads)
    out = []
    with tempfile.TemporaryDirectory(prefix="lyapgraph-pack-") as tmp:
        for k, (node, model) in enumerate(synthesize_nodes(centers, system, cfg, seeds,
                                                           starts=starts)):
            folder = Path(tmp) / str(k)
            save_node(node, model, folder)
            out.append({f.name: f.read_bytes() for f in sorted(folder.iterdir())
                        if f.name != MARKER})     # the receiver marks its own copy
    return out


def write_files(files: Files, folder: Path) -> None:
    """Write a node folder received from a worker, atomically."""
    with atomic_dir(Path(folder)) as tmp:
        for name, data in files.items():
            if Path(name).name != name or name.startswith("."):
                raise StoreError(f"{folder}: a worker sent the file name {name!r}")
            (tmp / name).write_bytes(data)
        write_marker(tmp, "node")


def packs(todo: Sequence, workers: int, stack: int) -> list[list]:
    """Split a round's syntheses into jobs: at least one per worker while there are enough,
    none larger than ``stack``, sizes as equal as they can be, in order."""
    n = max(min(workers, len(todo)), math.ceil(len(todo) / stack)) if todo else 0
    bounds = np.linspace(0, len(todo), n + 1).round().astype(int)
    return [list(todo[a:b]) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


class Synthesizer:
    """Callable: centers -> Nodes, using the cache in ``cache_dir`` and the chosen executor.

    With ``node.init: nearest`` a center starts from the nearest accepted node among those
    earlier calls returned (and ``known``, a built graph's nodes with their keys), within
    ``node.warm.max_distance``, ties to the earlier; the centers of one call (a planner's
    round) all choose from the nodes before it, so the choice depends on the rounds, never on
    timing or the executor. The start's key is part of the node's key (:func:`node_key`).

    ``bar(nodes, keys) -> passed``: a further bar a warm node must pass (a verified build's:
    its proof); a warm node that fails it is replaced by the node trained from scratch at its
    center (counted in :attr:`proof_fallbacks`), as one the certificate rejects is."""

    def __init__(self, system: System, cfg: NodeParams, base_seed: int, cache_dir: Path,
                 executor: ExecutorParams,
                 on_done: Callable[[Node], None] | None = None,
                 known: Sequence[tuple[str, Node]] = (),
                 bar: Callable[[Sequence[Node], Sequence[str]], Sequence[bool]] | None = None
                 ) -> None:
        self.system, self.cfg, self.base_seed = system, cfg, base_seed
        self.cache_dir = Path(cache_dir)
        self.executor = executor
        self.on_done = on_done
        self._pool = None
        self.computed = 0   # nodes synthesized by this instance (not loaded from cache)
        self._keys: dict[tuple[float, ...], str] = {}
        self.bar = bar
        self.proof_fallbacks = 0   # warm nodes replaced by cold ones for failing ``bar``
        self._starts: list[tuple[str, Node]] = []     # accepted nodes a later round may start from
        self._start_keys: set[str] = set()
        for key, node in known:
            self._offer(key, node)
        clean_stale(self.cache_dir)
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        if marker_kind(self.cache_dir) is None:
            write_marker(self.cache_dir, "node cache")   # travels with the cache (dvc pull)

    def key(self, center: Sequence[float]) -> str:
        """The key of the node this instance gave for ``center`` (before it gave one: the key
        a node from scratch has)."""
        c = tuple(float(v) for v in center)
        return self._keys.get(c) or node_key(c, self.system, self.cfg,
                                              node_seed(c, self.base_seed))

    def folder(self, center: Sequence[float]) -> Path:
        return self.cache_dir / self.key(center)

    def start_of(self, center: Sequence[float]) -> tuple[str, Node] | None:
        """The node a new node at ``center`` starts from: None for ``init: scratch``, or
        when no accepted node is within ``warm.max_distance``."""
        if self.cfg.init == "scratch" or not self._starts:
            return None
        d = [float(np.linalg.norm(np.asarray(n.center) - np.asarray(center)))
             for _, n in self._starts]
        k = int(np.argmin(d))       # the first of equals
        return self._starts[k] if d[k] <= self.cfg.warm.max_distance else None

    def _offer(self, key: str, node: Node) -> None:
        if node.accepted and key not in self._start_keys:
            self._starts.append((key, node))
            self._start_keys.add(key)

    def __call__(self, centers: Sequence[Sequence[float]]) -> list[Node]:
        cs = [tuple(float(v) for v in c) for c in centers]
        starts = {}
        for c in cs:
            if c not in self._keys:
                start = self.start_of(c)
                starts[c] = start
                self._keys[c] = node_key(c, self.system, self.cfg,
                                         node_seed(c, self.base_seed),
                                         None if start is None else start[0])
        todo = list(dict.fromkeys(c for c in cs if not (self.folder(c) / "node.json").exists()))
        if todo:
            read: dict[str, Start] = {}       # a start several centers share is read once
            for c in todo:
                if starts.get(c) is not None and starts[c][0] not in read:
                    read[starts[c][0]] = read_start(self.cache_dir / starts[c][0], starts[c][1],
                                                    self.cfg.warm.lyapunov == "nearest")
            self._run(todo, [None if starts.get(c) is None else read[starts[c][0]]
                             for c in todo])
            self.computed += len(todo)
        nodes = [load_node(self.folder(c), self.system, self.cfg) for c in cs]
        if self.bar is not None:
            nodes = self._bar(cs, nodes)
        for c, n in zip(cs, nodes):
            self._offer(self._keys[c], n)
        if self.on_done:
            for n in nodes:
                self.on_done(n)
        return nodes

    def _bar(self, cs: list[tuple[float, ...]], nodes: list[Node]) -> list[Node]:
        """The warm nodes that fail ``bar`` replaced by the cold nodes at their centers
        (synthesized, or loaded from the cache), their keys with them."""
        warm = [i for i, n in enumerate(nodes)
                if n.warm_started and n.accepted]
        if not warm:
            return nodes
        assert self.bar is not None
        passed = self.bar([nodes[i] for i in warm], [self._keys[cs[i]] for i in warm])
        redo = [i for i, ok in zip(warm, passed) if not ok]
        for i in redo:
            c = cs[i]
            self._keys[c] = node_key(c, self.system, self.cfg, node_seed(c, self.base_seed))
        todo = list(dict.fromkeys(cs[i] for i in redo
                                  if not (self.folder(cs[i]) / "node.json").exists()))
        if todo:
            self._run(todo, [None] * len(todo))
            self.computed += len(todo)
        self.proof_fallbacks += len(redo)
        out = list(nodes)
        for i in redo:
            out[i] = load_node(self.folder(cs[i]), self.system, self.cfg)
        return out

    def _run(self, todo: list[tuple[float, ...]], starts: list[Start | None]) -> None:
        kind, workers = self.executor.kind, self.executor.workers
        start_of = dict(zip(todo, starts))
        jobs = [(p, self.system, self.cfg, [node_seed(c, self.base_seed) for c in p],
                 [start_of[c] for c in p])
                for p in packs(todo, 1 if kind == "serial" else workers, pack_size(self.cfg.ppo))]

        def store(pack: list, results: list[Files]) -> None:
            if len(results) != len(pack):
                raise StoreError(f"a worker returned {len(results)} node folders for a pack "
                                 f"of {len(pack)}")
            for c, files in zip(pack, results):
                write_files(files, self.folder(c))

        if kind == "serial" or (kind == "process" and len(jobs) == 1):
            for job in jobs:
                store(job[0], _pack_job(*job))
            return
        # Every pack is kept as soon as it is done; a failed pack does not discard the others
        # (they finish and are stored), and the first failure is raised once all are in.
        failure: BaseException | None = None
        if kind == "process":
            import concurrent.futures as cf
            import multiprocessing as mp
            from concurrent.futures.process import BrokenProcessPool
            if self._pool is None:
                self._pool = cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
            futures = {self._pool.submit(_pack_job, *job): job[0] for job in jobs}
            for f in cf.as_completed(futures):
                try:
                    store(futures[f], f.result())
                except BaseException as err:            # noqa: BLE001 (re-raised below)
                    failure = failure or err
            if isinstance(failure, BrokenProcessPool):   # a dead worker: a fresh pool next
                self.close()
        else:
            ray = ray_session(self.executor)
            remote = ray.remote(num_cpus=self.cfg.ppo.torch_threads,
                                max_retries=self.executor.retries)(_pack_job)
            refs = {remote.remote(*job): job[0] for job in jobs}
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                try:
                    store(refs[done[0]], ray.get(done[0]))
                except Exception as err:                # noqa: BLE001 (re-raised below)
                    failure = failure or err
        if failure is not None:
            raise failure

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


def ray_session(executor: ExecutorParams):
    """The ray module, connected: to the cluster at ``executor.address`` ('auto', an address
    host:port or ray://host:port), or to a private local instance of ``workers`` CPUs when it
    is empty (a session already open is used as it is). The driver's own ``lyapgraph``
    package travels to the workers with the job (Ray's ``py_modules``), so every worker runs
    the driver's code, whatever its machine has installed; the machines need the same
    dependencies (``make setup``), not the same files."""
    import ray
    if not ray.is_initialized():
        env = {"py_modules": [str(Path(__file__).resolve().parents[1])]}   # lyapgraph/
        if executor.address:
            ray.init(address=executor.address, runtime_env=env, log_to_driver=False)
        else:
            ray.init(num_cpus=executor.workers, include_dashboard=False, log_to_driver=False,
                     runtime_env=env)
    return ray


def synthesize_many(centers: Sequence[Sequence[float]], system: System, cfg: NodeParams,
                    base_seed: int, cache_dir: Path, executor: ExecutorParams) -> list[Node]:
    """One-shot helper: synthesize (or load) every center."""
    s = Synthesizer(system, cfg, base_seed, cache_dir, executor)
    try:
        return s(np.asarray(centers, dtype=np.float64).reshape(-1, system.state_dim).tolist())
    finally:
        s.close()
