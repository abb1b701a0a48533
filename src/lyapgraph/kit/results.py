"""The results on disk: the one layer that reads params files and writes the workflows' values.

A build folder holds ``controller.json`` beside the node cache ``nodes/<key>/``, plus
``trajectories.json``, ``metrics.json`` and the training curves (``reward.csv``,
``lyapunov.csv``) for ``dvc plots``. ``controller.json`` holds kind, bound, obstacles, the
region in use, every node (id, key, center, equilibrium, ball radius, sublevel radius and
level, trusted radius, order of addition, parent for trees), the graph's edges, goals, and the
rejected candidates. Loading it with the node
folders gives back the same :class:`~lyapgraph.planning.planner.ControllerGraph`.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from ..checks.audit import AuditResult
from ..checks.reports import (AuditNode, AuditReport, AuditSummary, NeuralCertificate, NodeProof,
                              QuadraticCertificate, QueryProof, VerifyReport, VerifySummary)
from ..core.params import Obstacle, Params, ParamsError, load_params, region_of, show
from ..core.store import (LOCK, MAX_DIGITS, StoreError, carries_marker, check_output, check_plain,
                          folder_of_kind, is_leftover, json_of_kind, marked, read_bounded,
                          read_json, read_json_object, write_bytes, write_json, write_text)
from ..node.cache import KEY, load_node, node_key
from ..node.synthesis import Node, node_seed
from ..planning.execute import Trajectory
from ..planning.planner import ControllerGraph, Ellipsoid, Trusted
from .workflows import SPREAD_KEYS, Build, QueryResult, VerifyResult, metrics_of, reward_matrix

FORMAT = 1


def _yaml_loader() -> Any:
    """yaml's SafeLoader, refusing a key given twice in one mapping (yaml keeps the last)."""
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if isinstance(key, (str, int, float, bool)) and key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {show(key)} given twice (line "
                        f"{key_node.start_mark.line + 1})", key_node.start_mark)
                seen.add(key) if isinstance(key, (str, int, float, bool)) else None
            return super().construct_mapping(node, deep)
    return Loader


PARAMS_BYTES = 2 ** 20   # a params file is a few kB


def read_params(path: str | Path) -> Params:
    """Parse and validate a params file (the only place YAML is read)."""
    import yaml
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise ParamsError(f"{p}: params file not found")
    try:
        text = read_bounded(p, PARAMS_BYTES).decode("utf-8")
    except StoreError as err:
        raise ParamsError(str(err)) from None
    except UnicodeDecodeError:
        raise ParamsError(f"{p}: not a UTF-8 text file") from None
    wide = re.search(r"(?<![\w.])[-+]?\d{%d,}(?![\w.])" % (MAX_DIGITS + 1), text)
    if wide:
        line = text.count("\n", 0, wide.start()) + 1
        raise ParamsError(f"{p}: line {line}: an integer of {len(wide.group().lstrip('+-'))} "
                          f"digits (at most {MAX_DIGITS})")
    try:
        data = check_plain(yaml.load(text, Loader=_yaml_loader()), str(p), 16)
    except StoreError as err:
        raise ParamsError(str(err)) from None
    except yaml.YAMLError as err:
        first = (str(err).splitlines() or ["?"])[0]
        raise ParamsError(f"{p}: not valid YAML ({first[:120]})") from None
    except RecursionError:
        raise ParamsError(f"{p}: nested too deeply to be a params file") from None
    except ValueError as err:         # an integer too wide for Python to convert, ...
        raise ParamsError(f"{p}: {err}") from None     # the CLI prints it on one line
    try:
        return load_params(data)
    except ParamsError as err:
        raise ParamsError(f"{p}: {err}") from None


def _ellipsoid_dict(e: Ellipsoid | None) -> dict[str, Any] | None:
    return None if e is None else {"center": e.center.tolist(), "P": e.P.tolist(),
                                   "level": e.level}


def controller_dict(graph: ControllerGraph) -> dict[str, Any]:
    radii = graph.radii
    ells = list(graph.ellipsoids) + [None] * (len(graph.nodes) - len(graph.ellipsoids))
    cells = list(graph.cells) + [None] * (len(graph.nodes) - len(graph.cells))
    return {
        "format": FORMAT, "kind": graph.kind, "bound": graph.system.scale, "region": graph.region,
        "handover": graph.handover,
        "obstacles": [{"center": list(o.center), "radius": o.radius, "clearance": o.clearance}
                      for o in graph.obstacles],
        "nodes": [{"id": i, "key": graph.keys[i], "order": i, "center": n.center,
                   "equilibrium": n.equilibrium, "radius": n.radius,
                   "sublevel_radius": n.sublevel_radius, "level": n.level,
                   "trusted_radius": radii[i], "parent": graph.parents[i],
                   **({"trusted_ellipsoid": _ellipsoid_dict(ells[i])}
                      if graph.region == "verified" else {}),
                   **({"trusted_cells": None if cells[i] is None else cells[i].row()}
                      if graph.region == "verified" and graph.cells else {})}
                  for i, n in enumerate(graph.nodes)],
        "edges": [list(e) for e in graph.edges()],
        **({"hops": [[j, i, ok] for (j, i), ok in sorted(graph.hops.items())]}
           if graph.hops is not None else {}),
        "goals": [{"goal": list(g), "node": i} for g, i in graph.goals.items()],
        "rejected": graph.rejected, "info": graph.info,
    }


def save_controller(graph: ControllerGraph, folder: Path) -> None:
    write_json(Path(folder) / "controller.json", controller_dict(graph))


MAX_NODES = 100_000                # far above any build's (tens); refuses a runaway file


def _fail(path: Path, what: str) -> StoreError:
    return StoreError(f"{path}: {what}")


def _points(path: Path, field: str, v: Any, bound: float, dim: int = 2
            ) -> tuple[float, ...]:
    """A point of ``dim`` coordinates, each within ``bound`` of 0 (the box's half-width)."""
    try:
        x = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        x = np.zeros(0)
    if x.shape != (dim,) or not np.all(np.abs(x) <= bound):
        raise _fail(path, f"{field} must be a point within {bound:g} of the origin, got "
                          f"{show(v)}")
    return tuple(float(c) for c in x)


def load_controller(folder: Path, p: Params, scenario: str | None = None) -> ControllerGraph:
    """Load ``folder/controller.json`` and its nodes, checking that the file is well formed
    (ids, parents acyclic, goals and edges on existing nodes, keys that are plain hashes) and
    that it was built from ``p``: the box, the region, every node's cache key, and the
    scenario it records (or ``scenario``: its kind and obstacles). StoreError names the file
    and field."""
    folder = Path(folder)
    path = folder / "controller.json"
    if folder.exists() and not folder.is_dir():
        raise _fail(folder, "not a controller folder (a file)")
    d = read_json_object(path)
    kind, region, handover, sc = _controller_header(path, d, p, scenario)
    obstacles = _controller_obstacles(path, d)
    if sc is not None and (sc.kind != kind or tuple(sc.obstacles) != tuple(obstacles)):
        raise _fail(path, f"a {kind} with {len(obstacles)} obstacle(s), but scenario "
                          f"{sc.name} is a {sc.kind} with {len(sc.obstacles)}")
    rows = d.get("nodes")
    if not isinstance(rows, list) or not rows:
        raise _fail(path, "nodes must be a non-empty list")
    if len(rows) > MAX_NODES:
        raise _fail(path, f"{len(rows)} nodes, more than the {MAX_NODES} a controller holds")
    nodes, keys, parents, proved, ells, cells = [], [], [], [], [], []
    seen: dict[str, int] = {}
    for i, nd in enumerate(rows):
        node, key, parent, r = _controller_node(path, folder, i, nd, kind, region, p, seen)
        nodes.append(node)
        keys.append(key)
        parents.append(parent)
        if r is not None:
            proved.append(r.radius)
            ells.append(r.ellipsoid)
            cells.append(r.cells)
    goals = _controller_goals(path, d, len(nodes), p)
    if kind == "tree" and list(goals.values()) != [0]:
        raise _fail(path, "a tree has exactly one goal, at its root")
    rejected = d.get("rejected")
    if not isinstance(rejected, list) or not all(isinstance(r, dict) for r in rejected):
        raise _fail(path, "rejected must be a list of objects")
    graph = ControllerGraph(kind=kind, system=p.system, obstacles=tuple(obstacles),
                            region=region, nodes=nodes, parents=parents, goals=goals,
                            rejected=list(rejected), keys=keys, info=dict(d["info"]),
                            proved=proved, ellipsoids=ells, handover=handover,
                            cells=cells if any(c is not None for c in cells) else [],
                            hops=_controller_hops(path, d, len(nodes), region, p))
    if d.get("edges") != [list(e) for e in graph.edges()]:
        raise _fail(path, "edges do not match the nodes' regions")
    return graph


def _controller_hops(path: Path, d: dict[str, Any], n: int, region: str, p: Params
                     ) -> dict[tuple[int, int], bool] | None:
    """A verified graph's hops under trust 'reach' (each pair its balls admit, proved or
    not: [j, i, proved] rows on existing nodes); None for every other controller, which
    must hold none."""
    rows = d.get("hops")
    want = region == "verified" and p.verify.trust == "reach"
    if not want:
        if rows is not None:
            raise _fail(path, "hops are kept only by a verified controller under verify.trust "
                              "'reach' (built with other params?)")
        return None
    if not isinstance(rows, list):
        raise _fail(path, "hops must be a list of [from, to, proved] (a verified controller "
                          "under verify.trust 'reach')")
    hops: dict[tuple[int, int], bool] = {}
    for k, r in enumerate(rows):
        if not (isinstance(r, list) and len(r) == 3 and all(type(v) is int for v in r[:2])
                and isinstance(r[2], bool) and 0 <= r[0] < n and 0 <= r[1] < n
                and r[0] != r[1]):
            raise _fail(path, f"hops[{k}] must be [from, to, proved] on two nodes of the "
                              f"controller")
        hops[(r[0], r[1])] = r[2]
    return hops


def _controller_header(path: Path, d: dict[str, Any], p: Params, scenario: str | None
                       ) -> tuple[str, str, float, Any]:
    """controller.json's format, kind, region, handover and box against the params ->
    (kind, region, handover, the scenario it names or None)."""
    if d.get("format") != FORMAT:
        raise _fail(path, f"format {show(d.get('format'))}, expected {FORMAT}")
    kind, region, bound = d.get("kind"), d.get("region"), d.get("bound")
    if kind not in ("tree", "graph"):
        raise _fail(path, f"kind must be 'tree' or 'graph', got {show(kind)}")
    info = d.get("info")
    if not isinstance(info, dict):
        raise _fail(path, "info must be an object")
    name = scenario or info.get("scenario")
    sc = p.scenarios.get(name) if isinstance(name, str) else None
    if name is not None and sc is None:
        raise _fail(path, f"scenario {show(name)} is not in the params (use --scenario)")
    want = region_of(p, sc) if sc is not None else p.planner.region
    if region != want:
        raise _fail(path, f"region {show(region)}, but the params' region for it is "
                          f"{show(want)} (built with other params?)")
    handover = p.execution.switch_tol if region == "verified" else 0.0
    if d.get("handover", 0.0) != handover:
        raise _fail(path, f"handover {show(d.get('handover'))}, but the params give "
                          f"{show(handover)} (built with another execution.switch_tol?)")
    if bound != p.system.scale:
        raise _fail(path, f"bound {show(bound)}, but the params' system box has half-width "
                          f"{show(p.system.scale)} (built with other params?)")
    return kind, region, handover, sc


def _controller_obstacles(path: Path, d: dict[str, Any]) -> list[Obstacle]:
    """controller.json's obstacles, each a disc {center, radius, clearance}."""
    obstacles = []
    for i, o in enumerate(d.get("obstacles") if isinstance(d.get("obstacles"), list) else [0]):
        if not isinstance(o, dict) or set(o) != {"center", "radius", "clearance"}:
            raise _fail(path, f"obstacles[{i}] must hold center, radius, clearance")
        r, c = o["radius"], o["clearance"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                   and 0 < v < 1e3 for v in (r, c)):
            raise _fail(path, f"obstacles[{i}]: radius and clearance must be in (0, 1e3)")
        obstacles.append(Obstacle(_points(path, f"obstacles[{i}].center", o["center"], 1e3),
                                  float(r), float(c)))
    return obstacles


def _controller_node(path: Path, folder: Path, i: int, nd: Any, kind: str, region: str,
                     p: Params, seen: dict[str, int]) -> tuple[Node, str, int | None,
                                                               Trusted | None]:
    """Row ``i`` of controller.json's nodes and its node folder, checked against the params
    and the rows before it (``seen``: key -> row) -> (node, key, parent, what a verified
    region trusts of it, or None)."""
    if not isinstance(nd, dict) or nd.get("id") != i:
        raise _fail(path, f"nodes[{i}]: ids must be 0..n-1 in order")
    key, center = nd.get("key"), _points(path, f"nodes[{i}].center", nd.get("center"),
                                         p.system.scale, p.system.state_dim)
    if not isinstance(key, str) or not KEY.fullmatch(key):
        raise _fail(path, f"nodes[{i}].key must be a node cache key (16 hex digits), got "
                          f"{show(key)}")
    if key in seen:
        raise _fail(path, f"nodes[{i}] repeats nodes[{seen[key]}] (key {key}); a "
                          f"controller holds each node once")
    seen[key] = i
    parent = nd.get("parent")
    if kind == "graph" and parent is not None:
        raise _fail(path, f"nodes[{i}].parent: a graph's nodes have no parent")
    if kind == "tree" and (parent is None) != (i == 0):
        raise _fail(path, f"nodes[{i}].parent: a tree has one root, node 0")
    # a parent comes before its child (trees grow that way), so parents are acyclic
    if parent is not None and (isinstance(parent, bool) or not isinstance(parent, int)
                               or not 0 <= parent < i):
        raise _fail(path, f"nodes[{i}].parent must be an earlier node's id, got "
                          f"{show(parent)}")
    node = load_node(folder / "nodes" / key, p.system, p.node)
    if tuple(node.center) != center:
        raise _fail(path, f"nodes[{i}].center differs from its node folder's")
    if key != node_key(center, p.system, p.node, node_seed(center, p.seed),
                       node.warm.start if node.warm else None):
        raise _fail(path, f"nodes[{i}].key does not match the params: this controller "
                          f"was built with other node parameters or seed")
    if region != "verified":
        return node, key, parent, None
    r = nd.get("trusted_radius")
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0 < r < 1e3:
        raise _fail(path, f"nodes[{i}].trusted_radius: a verified node's proved "
                          f"radius must be in (0, 1e3), got {show(r)}")
    return node, key, parent, Trusted(float(r), _controller_ellipsoid(
        path, f"nodes[{i}].trusted_ellipsoid", nd.get("trusted_ellipsoid"), p),
        _controller_cells(path, f"nodes[{i}].trusted_cells", nd.get("trusted_cells"), p))


def _controller_cells(path: Path, field: str, v: Any, p: Params) -> Any:
    """A verified node's trusted cells (None: none): a cell set over the system's box, only
    under ``verify.trust`` 'cells'."""
    if v is None:
        return None
    if p.verify.trust != "cells":
        raise _fail(path, f"{field}: the params' verify.trust is {p.verify.trust!r}, so a "
                          f"node trusts no cells (built with verify.trust: cells?)")
    from ..checks.verify.cells import CellSet
    try:
        cs = CellSet.from_row(v) if isinstance(v, dict) else None
    except (KeyError, TypeError, ValueError) as err:
        raise _fail(path, f"{field}: not a cell set ({err})") from None
    if cs is None or len(cs.shape) != p.system.state_dim or not (
            np.all(cs.lo >= p.system.lo - 1e-9) and np.all(cs.hi <= p.system.hi + 1e-9)):
        raise _fail(path, f"{field} must be a cell set over the system's box")
    return cs


def _controller_ellipsoid(path: Path, field: str, v: Any, p: Params) -> Ellipsoid | None:
    """A verified node's trusted ellipsoid (None: its ball only): its centre in the box, P a
    symmetric positive definite n x n matrix, a positive level; only under ``verify.trust``
    'ellipsoid' or 'cells'."""
    if v is None:
        return None
    if p.verify.trust not in ("ellipsoid", "cells"):
        raise _fail(path, f"{field}: the params' verify.trust is {p.verify.trust!r}, so a "
                          f"node trusts no ellipsoid (built with verify.trust: ellipsoid?)")
    n = p.system.state_dim
    if not isinstance(v, dict) or set(v) != {"center", "P", "level"}:
        raise _fail(path, f"{field} must be an object of center, P and level")
    center = np.asarray(_points(path, f"{field}.center", v["center"], p.system.scale, n))
    try:
        P = np.asarray(v["P"], dtype=np.float64)
    except (TypeError, ValueError):
        P = np.zeros(0)
    if P.shape != (n, n) or not np.isfinite(P).all() or not np.array_equal(P, P.T) \
            or not np.all(np.linalg.eigvalsh(P) > 0):
        raise _fail(path, f"{field}.P must be a symmetric positive definite {n} x {n} matrix")
    level = v["level"]
    if isinstance(level, bool) or not isinstance(level, (int, float)) \
            or not 0 < level < 1e300:
        raise _fail(path, f"{field}.level must be a positive number, got {show(level)}")
    return Ellipsoid(center, P, float(level))


def _controller_goals(path: Path, d: dict[str, Any], n_nodes: int, p: Params
                      ) -> dict[tuple[float, ...], int]:
    """controller.json's goals: each a state of the box and an existing node, once."""
    goals = {}
    for j, g in enumerate(d.get("goals") if isinstance(d.get("goals"), list) else [0]):
        ok = isinstance(g, dict) and isinstance(g.get("node"), int) and not isinstance(
            g.get("node"), bool) and 0 <= g["node"] < n_nodes
        if not ok:
            raise _fail(path, f"goals[{j}] must name an existing node")
        pt = _points(path, f"goals[{j}].goal", g.get("goal"), p.system.scale,
                     p.system.state_dim)
        if pt in goals:
            raise _fail(path, f"goals[{j}] repeats the goal {show(list(pt))}")
        goals[pt] = g["node"]
    return goals


def trajectory_dict(tr: Trajectory, start: Any, goal: Any) -> dict[str, Any]:
    return {"start": list(start), "goal": list(goal), "path": list(tr.path),
            "reached": tr.reached, "collided": tr.collided, "goal_error": tr.goal_error,
            "t": tr.t, "x": tr.x, "u": tr.u, "active": tr.active}


def query_dict(r: QueryResult) -> dict[str, Any]:
    """A query as trajectories.json and ``query --json`` hold it (the error, if any, after
    the goal error; the timings last)."""
    d = trajectory_dict(r.trajectory, r.start, r.goal)
    if r.error is not None:
        d = {**{k: d[k] for k in ("start", "goal", "path", "reached", "collided",
                                 "goal_error")}, "error": r.error,
             **{k: d[k] for k in ("t", "x", "u", "active")}}
    d.update(plan_seconds=r.plan_seconds, simulate_seconds=r.simulate_seconds)
    return d


def trajectory_from_dict(d: dict[str, Any]) -> Trajectory:
    n, m = len(d["start"]), np.asarray(d["u"]).shape[-1]
    return Trajectory(t=np.asarray(d["t"]), x=np.asarray(d["x"]).reshape(-1, n),
                      u=np.asarray(d["u"]).reshape(-1, m),
                      active=np.asarray(d["active"], dtype=int), path=tuple(d["path"]),
                      reached=bool(d["reached"]), collided=bool(d["collided"]),
                      goal_error=float(d["goal_error"]))


def query_from_dict(d: dict[str, Any]) -> QueryResult:
    return QueryResult(tuple(d["start"]), tuple(d["goal"]), trajectory_from_dict(d),
                       float(d.get("plan_seconds", 0.0)), float(d.get("simulate_seconds", 0.0)),
                       d.get("error"))


def curves_csv(graph: ControllerGraph) -> tuple[str, str]:
    """reward.csv and lyapunov.csv texts: mean/min/max across nodes, for `dvc plots`."""
    grid, R = reward_matrix(graph.nodes)
    L = np.array([n.lyapunov_loss for n in graph.nodes])
    reward = ["timesteps,reward_mean,reward_min,reward_max,nodes_training"] + [
        f"{t:.0f},{np.nanmean(c):.6g},{np.nanmin(c):.6g},{np.nanmax(c):.6g},"
        f"{int(np.isfinite(c).sum())}"
        for t, c in zip(grid, R.T) if np.isfinite(c).any()]   # the nodes still training
    risk = ["epoch,risk_mean,risk_min,risk_max"] + [
        f"{e + 1},{c.mean():.6g},{c.min():.6g},{c.max():.6g}" for e, c in enumerate(L.T)]
    return "\n".join(reward) + "\n", "\n".join(risk) + "\n"


def save_build(b: Build, folder: Path) -> None:
    """Write a build's files into ``folder`` (each atomically; metrics last)."""
    folder = Path(folder)
    save_controller(b.graph, folder)
    write_json(folder / "trajectories.json", [query_dict(r) for r in b.runs])
    reward_csv, risk_csv = curves_csv(b.graph)
    write_text(folder / "reward.csv", reward_csv)
    write_text(folder / "lyapunov.csv", risk_csv)
    write_json(folder / "metrics.json", b.metrics)


def load_runs(folder: Path) -> list[QueryResult]:
    """The query runs a build stored in ``folder/trajectories.json``."""
    path = Path(folder) / "trajectories.json"
    rows = read_json(path)
    if not isinstance(rows, list):
        raise StoreError(f"{path}: expected a list of query runs")
    try:
        return [query_from_dict(r) for r in rows]
    except (KeyError, TypeError, ValueError) as err:
        raise StoreError(f"{path}: malformed query run ({type(err).__name__}: "
                         f"{str(err)[:80]})") from None


def load_build_metrics(path: Path) -> dict[str, Any]:
    """A build's metrics.json, checked for what the spread reads: numbers (or null) where
    numbers go, and queries with their path lengths."""
    m = read_json_object(path)
    for k in SPREAD_KEYS:
        v = m.get(k)
        if k == "path_nodes":
            qs = m.get("queries", [])
            if not isinstance(qs, list) or not all(
                    isinstance(q, dict) and isinstance(q.get("path_nodes"), (int, float))
                    and not isinstance(q.get("path_nodes"), bool) for q in qs):
                raise StoreError(f"{path}: queries must be a list of objects with path_nodes")
        elif v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                or not math.isfinite(v)):
            raise StoreError(f"{path}: {k} must be a number, got {show(v)}")
    return m


def load_build(folder: Path, p: Params) -> Build:
    """Everything a build stage wrote, back as the :class:`~lyapgraph.kit.workflows.Build`."""
    folder = Path(folder)
    graph = load_controller(folder, p)
    return Build(str(graph.info.get("scenario", folder.name)), graph, load_runs(folder),
                 read_json_object(folder / "metrics.json"))


def save_audit(result: AuditResult, path: Path) -> None:
    write_json(Path(path), marked(asdict(result), "audit"))


def save_verify(result: VerifyResult, path: Path) -> None:
    write_json(Path(path), marked(asdict(result), "verify"))


def check_share_file(path: Path) -> None:
    check_output(path, "box shares", False, json_of_kind("share"))


def save_shares(rows: Mapping[str, Any], path: Path) -> None:
    write_json(Path(path), marked(dict(rows), "share"))


# ------------------------------------------------------------ audit and verify, typed

def _num(where: str, d: Mapping[str, Any], key: str, kind: type = float, optional: bool = False,
         default: Any = None, finite: bool = True) -> Any:
    """``d[key]`` as a number of ``kind`` (an int for int; finite unless ``finite`` is
    False); None where ``optional`` and null; ``default`` where absent and a default is
    given. StoreError names the field."""
    if key not in d and default is not None:
        return default
    v = d.get(key)
    if v is None and optional:
        return None
    ok = (not isinstance(v, bool) and (isinstance(v, int) if kind is int else
                                       isinstance(v, (int, float)) and (math.isfinite(v) or not finite)))
    if not ok:
        raise StoreError(f"{where}.{key}: expected {'an integer' if kind is int else 'a number'}"
                         f"{' or null' if optional else ''}, got {show(v)}")
    return kind(v)


def _flag(where: str, d: Mapping[str, Any], key: str) -> bool:
    v = d.get(key)
    if not isinstance(v, bool):
        raise StoreError(f"{where}.{key}: expected true or false, got {show(v)}")
    return v


def _obj(where: str, v: Any) -> Mapping[str, Any]:
    if not isinstance(v, dict):
        raise StoreError(f"{where}: expected an object, got {show(v)}")
    return v


def _rows(where: str, d: Mapping[str, Any], key: str) -> list[Mapping[str, Any]]:
    v = d.get(key)
    if not isinstance(v, list):
        raise StoreError(f"{where}.{key}: expected a list, got {show(v)}")
    return [_obj(f"{where}.{key}[{i}]", r) for i, r in enumerate(v)]


def _floats(where: str, v: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    try:
        x = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise StoreError(f"{where}: expected numbers, got {show(v)}") from None
    if (shape is not None and x.shape != shape) or x.ndim > 2 or not np.all(np.isfinite(x)):
        raise StoreError(f"{where}: expected finite numbers of shape {shape}, got {show(v)}")
    return x


AUDIT_COUNTS = ("nodes", "ball_nodes_all_pass", "sublevel_nodes_all_pass", "edges",
                "edges_verified", "queries", "queries_reached", "random_starts",
                "random_reached", "collisions")


def audit_report(data: Mapping[str, Any], where: str = "audit") -> AuditReport:
    """The typed audit of audit.json's object ``data`` (as :func:`save_audit` writes it)."""
    sm = _obj(f"{where}.summary", data.get("summary"))
    w = f"{where}.summary"
    counts = {k: _num(w, sm, k, int) for k in AUDIT_COUNTS}
    pooled: dict[str, Any] = {}
    for region in ("ball", "sublevel", "ellipsoid"):     # no ellipsoid: none trusted
        pooled[f"{region}_pass"] = _num(w, sm, f"{region}_pass", optional=True)
        # audits from before the pooled counts: none pooled
        pooled[f"{region}_rollouts"] = _num(w, sm, f"{region}_rollouts", int, default=0)
        pooled[f"{region}_passed"] = _num(w, sm, f"{region}_passed", int, default=0)
        pooled[f"{region}_pass_lower95"] = _num(w, sm, f"{region}_pass_lower95", optional=True)
    counts["ellipsoid_nodes_all_pass"] = _num(w, sm, "ellipsoid_nodes_all_pass", int, default=0)
    summary = AuditSummary(**counts, **pooled, stored=MappingProxyType(dict(sm)))
    nodes = []
    for i, r in enumerate(_rows(where, data, "nodes")):
        secs = _floats(f"{where}.nodes[{i}].ball_seconds", r.get("ball_seconds", []))
        if secs.ndim != 1:
            raise StoreError(f"{where}.nodes[{i}].ball_seconds: expected a list of seconds")
        nodes.append(AuditNode(_num(f"{where}.nodes[{i}]", r, "id", int),
                               tuple(float(t) for t in secs)))
    return AuditReport(summary, tuple(nodes))


def verify_report(data: Mapping[str, Any], where: str = "verify") -> VerifyReport:
    """The typed verification of verify.json's object ``data`` (as :func:`save_verify` writes
    it, or a :class:`~lyapgraph.kit.workflows.VerifyResult` as a dict)."""
    sm = _obj(f"{where}.summary", data.get("summary"))
    w = f"{where}.summary"
    ints = ("nodes", "nodes_proved", "nodes_neural_proved", "nodes_linked", "edges",
            "edges_proved", "queries", "queries_proved", "claims_proved", "claims_refuted",
            "claims_undecided")
    floats = ("r_in_median", "r_in_neural_median", "eta_median", "delta_proved_median",
              "node_seconds_median", "node_seconds_max")
    later = ("steps_max", "nodes_certified", "goal_hops", "goal_hops_proved")  # newer files
    summary = VerifySummary(**{k: _num(w, sm, k, int) for k in ints},
                            **{k: _num(w, sm, k) for k in floats},
                            **{k: _num(w, sm, k, int, optional=True) for k in later},
                            stored=MappingProxyType(dict(sm)))
    nodes = []
    for i, r in enumerate(_rows(where, data, "nodes")):
        wi = f"{where}.nodes[{i}]"
        if r.get("id") != i:
            raise StoreError(f"{wi}.id: the rows must be nodes 0..n-1 in order")
        ne, qu = _obj(f"{wi}.neural", r.get("neural")), _obj(f"{wi}.quadratic",
                                                             r.get("quadratic"))
        q_proved = _flag(f"{wi}.quadratic", qu, "proved")
        center = P = None
        if qu.get("center") is not None or q_proved:
            c = _floats(f"{wi}.quadratic.center", qu.get("center"))
            P_ = _floats(f"{wi}.quadratic.P", qu.get("P"), (len(c), len(c)) if c.ndim == 1
                         else None)
            center, P = tuple(float(v) for v in c), tuple(tuple(float(v) for v in row)
                                                           for row in P_)
        cells = None
        if r.get("cells") is not None:
            from ..checks.verify.cells import CellSet
            try:
                cells = CellSet.from_row(_obj(f"{wi}.cells", r["cells"]))
            except (KeyError, TypeError, ValueError) as err:
                raise StoreError(f"{wi}.cells: not a cell set ({err})") from None
        nodes.append(NodeProof(
            i, _num(wi, r, "eta"), _num(wi, r, "r_in"), _flag(wi, r, "proved"),
            NeuralCertificate(_flag(f"{wi}.neural", ne, "proved"), _num(f"{wi}.neural", ne, "c", finite=False),
                              _num(f"{wi}.neural", ne, "r_in")),
            QuadraticCertificate(q_proved, _num(f"{wi}.quadratic", qu, "g", finite=False),
                                 center, P), cells))
    queries = []
    for k, q in enumerate(_rows(where, data, "queries")):
        wk = f"{where}.queries[{k}]"
        path = q.get("path")
        if not isinstance(path, list) or not all(
                isinstance(j, int) and not isinstance(j, bool) and 0 <= j < len(nodes)
                for j in path):
            raise StoreError(f"{wk}.path: expected a list of node ids, got {show(path)}")
        queries.append(QueryProof(tuple(float(v) for v in _floats(f"{wk}.start", q.get("start"))),
                                  tuple(float(v) for v in _floats(f"{wk}.goal", q.get("goal"))),
                                  tuple(path), _flag(wk, q, "proved")))
    return VerifyReport(summary, tuple(nodes), tuple(queries))


def load_audit(path: Path) -> AuditReport:
    """An audit.json (``lyapgraph audit``), validated, as the typed :class:`AuditReport`."""
    path = Path(path)
    return audit_report(read_json_object(path), str(path))


def load_verify(path: Path) -> VerifyReport:
    """A verify.json (``lyapgraph verify``), validated, as the typed :class:`VerifyReport`."""
    path = Path(path)
    return verify_report(read_json_object(path), str(path))


def load_baseline_metrics(path: Path) -> dict[str, Any] | None:
    """The single-policy baseline's metrics.json (``lyapgraph baseline``), or None where the
    checkout holds none (it is a study's output)."""
    path = Path(path)
    if not path.is_file():
        return None
    m = read_json_object(path)
    for k in ("goal", "timesteps", "eta", "certified_share", "converged_share",
              "synthesis_seconds", "queries"):
        if k not in m:
            raise StoreError(f"{path}: a baseline's metrics hold {k}")
    return m


def load_share(path: Path) -> dict[str, Any]:
    """A share.json (``lyapgraph share``): the scenario and, per goal, the proved, simulated
    and covered shares, each with its samples, hits and bounds, checked."""
    path = Path(path)
    d = read_json_object(path)
    goals = d.get("goals")
    if not isinstance(goals, list) or not goals:
        raise StoreError(f"{path}: a share file holds a list of goals")
    for i, g in enumerate(goals):
        w = f"{path}: goals[{i}]"
        if not isinstance(g, dict) or not isinstance(g.get("goal"), list):
            raise StoreError(f"{w}: expected an object with its goal")
        for k in ("proved", "simulated", "covered"):
            r = _obj(f"{w}.{k}", g.get(k))
            for f in ("share", "lower", "upper"):
                v = _num(f"{w}.{k}", r, f)
                if not 0.0 <= v <= 1.0:
                    raise StoreError(f"{w}.{k}.{f}: a share lies in [0, 1], got {show(v)}")
            _num(f"{w}.{k}", r, "samples", int)
            _num(f"{w}.{k}", r, "hits", int)
    return d


def load_anchors(path: Path, system: str) -> dict[str, Any]:
    """The published single certificates of ``system`` in an anchors file
    (``systems/anchors.yaml``): its source and rows of torque limit, proved and simulated
    share, checked."""
    import yaml
    path = Path(path)
    try:
        data = yaml.load(path.read_text(), Loader=_yaml_loader())
    except (OSError, yaml.YAMLError) as err:
        first = (str(err).splitlines() or ["?"])[0]
        raise StoreError(f"{path}: cannot read the anchors ({first[:200]})") from None
    entry = data.get(system) if isinstance(data, dict) else None
    if not isinstance(entry, dict) or not isinstance(entry.get("rows"), list):
        raise StoreError(f"{path}: {system}: expected a source and rows")
    for i, r in enumerate(entry["rows"]):
        w = f"{path}: {system}.rows[{i}]"
        if not isinstance(r, dict):
            raise StoreError(f"{w}: expected u_max, proved and simulated")
        for k in ("proved", "simulated"):
            if not 0.0 <= _num(w, r, k) <= 1.0:
                raise StoreError(f"{w}.{k}: a share lies in [0, 1]")
        _num(w, r, "u_max")
    return entry


def load_spread(path: Path) -> dict[str, Any] | None:
    """The seed spread's summary.json (``lyapgraph spread``), or None where there is none."""
    path = Path(path)
    if not path.is_file():
        return None
    s = read_json_object(path)
    if not isinstance(s.get("scenarios"), dict) or _num(str(path), s, "replicates", int) < 0:
        raise StoreError(f"{path}: a spread holds replicates and scenarios")
    return s


def load_sweep(path: Path) -> dict[str, Any]:
    """The density sweep's density.json (``lyapgraph sweep``): its summary rows and its
    settings ranked by their fit to the paper's counts."""
    path = Path(path)
    if not path.is_file():
        raise StoreError(f"{path}: no density sweep: run `dvc repro studies/dvc.yaml:sweep` "
                         "(or `make studies`)")
    d = read_json_object(path)
    for k in ("summary", "paper_fit"):
        _rows(str(path), d, k)
    return d


def load_results(path: Path) -> dict[str, Any]:
    """A results snapshot (docs/results.json, :func:`save_results`): per scenario its build's
    counts, its audit's and its proof's summaries, checked where the figures read them."""
    path = Path(path)
    d = read_json_object(path)
    scenarios = _obj(f"{path}: scenarios", d.get("scenarios"))
    for name, sc in scenarios.items():
        w = f"{path}: scenarios.{name}"
        _num(f"{w}.build", _obj(f"{w}.build", _obj(w, sc).get("build")), "nodes", int)
    return d


def load_scaling(path: Path) -> dict[str, Any]:
    """The verifier's scaling study (benchmarks/scaling.py): the controlled octaves (dimension,
    bound, boxes), the fitted growth per bound and the pipelines' node rows, checked."""
    path = Path(path)
    d = read_json_object(path)
    for i, r in enumerate(_rows(str(path), d, "controlled")):
        w = f"{path}: controlled[{i}]"
        _num(w, r, "dim", int)
        _num(w, r, "boxes", int)
        if r.get("bound") not in ("interval", "second-order"):
            raise StoreError(f"{w}.bound: 'interval' or 'second-order', got {show(r.get('bound'))}")
    fit = _obj(f"{path}: fit", d.get("fit"))
    for b in ("interval", "second-order"):
        for k in ("per_dimension", "at_2"):
            _num(f"{path}: fit.{b}", _obj(f"{path}: fit.{b}", fit.get(b)), k)
    for i, r in enumerate(_rows(str(path), d, "nodes")):
        w = f"{path}: nodes[{i}]"
        for k, kind in (("dim", int), ("nodes", int), ("nodes_proved", int)):
            _num(w, r, k, kind)
        for k in ("boxes_median", "seconds_median", "radius_share_median"):
            _num(w, r, k)
    return d


def save_results(results: Mapping[str, Any], path: Path) -> None:
    """The results snapshot (``tables.results_snapshot``) as results.json: indented by one,
    a newline at the end (the file ``make gallery`` commits as docs/results.json)."""
    import json
    write_text(Path(path), json.dumps(results, indent=1) + "\n")


def save_leaves(leaves: dict[str, np.ndarray], path: Path) -> None:
    """One node's proof boxes (:func:`lyapgraph.kit.workflows.proof_leaves`), atomically."""
    import io
    buf = io.BytesIO()
    np.savez_compressed(buf, lyapgraph=np.array("verify"), **leaves)
    write_bytes(Path(path), buf.getvalue())


def load_leaves(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(Path(path)) as z:
            return {k: z[k] for k in z.files if k != "lyapgraph"}
    except FileNotFoundError:
        raise StoreError(f"{path}: missing (run lyapgraph verify)") from None
    except (OSError, ValueError) as err:
        raise StoreError(f"{path}: not a proof-boxes file ({err})") from None


# ------------------------------------------------------------ which outputs are lyapgraph's

def check_build_folder(folder: Path) -> None:
    """A build may write ``folder``: absent, empty, a build folder lyapgraph marked, or one
    every entry of which carries lyapgraph's marker. The last is what `dvc pull` brings to
    a fresh clone: the outputs DVC tracks (the node cache and the proofs, each marked, the
    verification's boxes) without the folder's own marker, which no stage declares."""
    def ours(p: Path) -> bool:
        if folder_of_kind("build")(p):
            return True
        entries = [e for e in p.iterdir() if e.name != LOCK and not is_leftover(e.name)]
        return bool(entries) and all(carries_marker(e) for e in entries)
    check_output(folder, "build folder", True, ours)


def check_query_file(path: Path) -> None:
    check_output(path, "query result", False, json_of_kind("query"))


def check_audit_file(path: Path) -> None:
    check_output(path, "audit result", False, json_of_kind("audit"))


def check_verify_file(path: Path) -> None:
    check_output(path, "verification result", False, json_of_kind("verify"))


def check_leaves_file(path: Path) -> None:
    """verify's side file of one node's proof boxes: absent or one it marked."""
    def ours(p: Path) -> bool:
        try:
            with np.load(p) as z:
                return "lyapgraph" in z.files and str(z["lyapgraph"]) == "verify"
        except (OSError, ValueError, KeyError):
            return False
    check_output(path, "proof boxes", False, ours)


def save_query_metrics(graph: ControllerGraph, folder: Path) -> None:
    """After a query added a goal node: the controller and its metrics, with the build's
    stored query runs (the controller first, so metrics never describe an unsaved one)."""
    folder = Path(folder)
    runs = load_runs(folder) if (folder / "trajectories.json").exists() else []
    save_controller(graph, folder)
    write_json(folder / "metrics.json", metrics_of(graph, runs))
