"""The results on disk: the one layer that reads params files and writes the workflows' values.

A build folder holds ``controller.json`` beside the node cache ``nodes/<key>/``, plus
``trajectories.json``, ``metrics.json`` and the training curves (``reward.csv``,
``lyapunov.csv``) for ``dvc plots``. ``controller.json`` holds kind, bound, obstacles, the region in use, every node (id, key, center,
equilibrium, ball radius, sublevel radius and level, trusted radius, order of addition, parent
for trees), the graph's edges, goals, and the rejected candidates. Loading it with the node
folders gives back the same :class:`~lyapgraph.planner.ControllerGraph`.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .audit import AuditResult
from .execute import Trajectory
from .params import NodeParams, Obstacle, Params, ParamsError, SystemParams, load_params
from .planner import ControllerGraph
from .store import StoreError, read_json, write_json, write_text
from .synth import load_node
from .workflows import Build, QueryResult, reward_matrix

FORMAT = 1


def read_params(path: str | Path) -> Params:
    """Parse and validate a params file (the only place YAML is read)."""
    import yaml
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ParamsError(f"{p}: params file not found") from None
    except OSError as err:
        raise ParamsError(f"{p}: cannot read ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ParamsError(f"{p}: not valid YAML ({str(err).splitlines()[0]})") from None
    try:
        return load_params(data)
    except ParamsError as err:
        raise ParamsError(f"{p}: {err}") from None


def controller_dict(graph: ControllerGraph) -> dict[str, Any]:
    radii = graph.radii
    return {
        "format": FORMAT, "kind": graph.kind, "bound": graph.bound, "region": graph.region,
        "obstacles": [{"center": list(o.center), "radius": o.radius, "clearance": o.clearance}
                      for o in graph.obstacles],
        "nodes": [{"id": i, "key": graph.keys[i], "order": i, "center": n.center,
                   "equilibrium": n.equilibrium, "radius": n.radius,
                   "sublevel_radius": n.sublevel_radius, "level": n.level,
                   "trusted_radius": radii[i], "parent": graph.parents[i]}
                  for i, n in enumerate(graph.nodes)],
        "edges": [list(e) for e in graph.edges()],
        "goals": [{"goal": list(g), "node": i} for g, i in graph.goals.items()],
        "rejected": graph.rejected, "info": graph.info,
    }


def save_controller(graph: ControllerGraph, folder: Path) -> None:
    write_json(Path(folder) / "controller.json", controller_dict(graph))


def load_controller(folder: Path, sys: SystemParams, cfg: NodeParams) -> ControllerGraph:
    """Load ``folder/controller.json`` and its nodes; StoreError names what is wrong."""
    folder = Path(folder)
    path = folder / "controller.json"
    d = read_json(path)
    try:
        if d.get("format") != FORMAT:
            raise StoreError(f"{path}: format {d.get('format')!r}, expected {FORMAT}")
        if d["kind"] not in ("tree", "graph") or d["region"] not in ("ball", "sublevel"):
            raise StoreError(f"{path}: bad kind or region")
        nodes, keys, parents = [], [], []
        for i, nd in enumerate(d["nodes"]):
            if nd["id"] != i:
                raise StoreError(f"{path}: node ids must be 0..n-1 in order")
            nodes.append(load_node(folder / "nodes" / nd["key"], sys, cfg))
            keys.append(str(nd["key"]))
            parents.append(None if nd["parent"] is None else int(nd["parent"]))
        obstacles = tuple(Obstacle((float(o["center"][0]), float(o["center"][1])),
                                   float(o["radius"]), float(o["clearance"]))
                          for o in d["obstacles"])
        goals = {(float(g["goal"][0]), float(g["goal"][1])): int(g["node"]) for g in d["goals"]}
        for p in parents + list(goals.values()):
            if p is not None and not 0 <= p < len(nodes):
                raise StoreError(f"{path}: a parent or goal names node {p}, which is not there")
        return ControllerGraph(d["kind"], float(d["bound"]), obstacles, d["region"], nodes,
                               parents, goals, list(d["rejected"]), keys, dict(d["info"]))
    except StoreError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise StoreError(f"{path}: malformed ({type(err).__name__}: {err})") from None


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
    return Trajectory(np.asarray(d["t"]), np.asarray(d["x"]).reshape(-1, 2),
                      np.asarray(d["u"]).reshape(-1, 2), np.asarray(d["active"], dtype=int),
                      tuple(d["path"]), bool(d["reached"]), bool(d["collided"]),
                      float(d["goal_error"]))


def query_from_dict(d: dict[str, Any]) -> QueryResult:
    return QueryResult(tuple(d["start"]), tuple(d["goal"]), trajectory_from_dict(d),
                       float(d.get("plan_seconds", 0.0)), float(d.get("simulate_seconds", 0.0)),
                       d.get("error"))


def curves_csv(graph: ControllerGraph) -> tuple[str, str]:
    """reward.csv and lyapunov.csv texts: mean/min/max across nodes, for `dvc plots`."""
    grid, R = reward_matrix(graph.nodes)
    L = np.array([n.lyapunov_loss for n in graph.nodes])
    reward = ["timesteps,reward_mean,reward_min,reward_max"] + [
        f"{t:.0f},{np.nanmean(c):.6g},{np.nanmin(c):.6g},{np.nanmax(c):.6g}"
        for t, c in zip(grid, R.T)]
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


def load_build(folder: Path, p: Params) -> Build:
    """Everything a build stage wrote, back as the :class:`~lyapgraph.workflows.Build`."""
    folder = Path(folder)
    graph = load_controller(folder, p.system, p.node)
    runs = [query_from_dict(r) for r in read_json(folder / "trajectories.json")]
    return Build(str(graph.info.get("scenario", folder.name)), graph, runs,
                 read_json(folder / "metrics.json"))


def save_audit(result: AuditResult, path: Path) -> None:
    write_json(Path(path), asdict(result))
