"""A built controller on disk: ``controller.json`` beside ``nodes/<key>/`` folders.

``controller.json`` holds kind, bound, obstacles, the region in use, every node (id, key, center,
equilibrium, ball radius, sublevel radius and level, trusted radius, order of addition, parent
for trees), the graph's edges, goals, and the rejected candidates. Loading it with the node
folders gives back the same :class:`~lyapgraph.planner.ControllerGraph`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .execute import Trajectory
from .node import load_node
from .params import NodeParams, Obstacle, SystemParams
from .planner import ControllerGraph
from .store import StoreError, read_json, write_json

FORMAT = 1


def controller_dict(ctrl: ControllerGraph) -> dict[str, Any]:
    radii = ctrl.radii
    return {
        "format": FORMAT, "kind": ctrl.kind, "bound": ctrl.bound, "region": ctrl.region,
        "obstacles": [{"center": list(o.center), "radius": o.radius, "clearance": o.clearance}
                      for o in ctrl.obstacles],
        "nodes": [{"id": i, "key": ctrl.keys[i], "order": i, "center": n.center,
                   "equilibrium": n.equilibrium, "radius": n.radius,
                   "sublevel_radius": n.sublevel_radius, "level": n.level,
                   "trusted_radius": radii[i], "parent": ctrl.parents[i]}
                  for i, n in enumerate(ctrl.nodes)],
        "edges": [list(e) for e in ctrl.edges()],
        "goals": [{"goal": list(g), "node": i} for g, i in ctrl.goals.items()],
        "rejected": ctrl.rejected, "info": ctrl.info,
    }


def save_controller(ctrl: ControllerGraph, folder: Path) -> None:
    write_json(Path(folder) / "controller.json", controller_dict(ctrl))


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


def trajectory_from_dict(d: dict[str, Any]) -> Trajectory:
    return Trajectory(np.asarray(d["t"]), np.asarray(d["x"]).reshape(-1, 2),
                      np.asarray(d["u"]).reshape(-1, 2), np.asarray(d["active"], dtype=int),
                      tuple(d["path"]), bool(d["reached"]), bool(d["collided"]),
                      float(d["goal_error"]))


def load_build(folder: Path, sys: SystemParams, cfg: NodeParams
               ) -> tuple[ControllerGraph, list[Trajectory], list[dict[str, Any]], dict[str, Any]]:
    """Everything a build stage wrote: controller, trajectories, their raw dicts, metrics."""
    folder = Path(folder)
    ctrl = load_controller(folder, sys, cfg)
    runs = read_json(folder / "trajectories.json")
    trajs = [trajectory_from_dict(r) for r in runs]
    return ctrl, trajs, runs, read_json(folder / "metrics.json")
