"""Soundness audit: every claim of a built controller checked by closed-loop simulation.

Zero Lyapunov risk on samples is evidence, not proof (DESIGN.md, "Known pitfalls"), so each
claim is tested on the true system:

* per node and region (the paper's ball, the sublevel set {V < c}): rollouts of the node's own
  policy from states uniform in the region; a rollout passes if it ends within ``tol`` of the
  node's equilibrium *and never leaves the region* (invariance, which a ball does not promise);
* per graph edge j -> i: controller i switched on near x_eq,j (anywhere the switch rule allows)
  must bring the state to x_eq,i;
* per query and for random starts in the covered region: the switching execution reaches the
  goal, and never touches an obstacle.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch

from . import system
from .execute import simulate
from .node import Node
from .params import AuditParams, ExecutionParams, Scenario, SystemParams
from .planner import ControllerGraph, PlanError, plan


def _V(node: Node, x: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return node.lyapunov(torch.as_tensor(x, dtype=torch.float32)).numpy()


def rollout_region(node: Node, starts: np.ndarray, sys: SystemParams, steps: int, tol: float,
                   inside: Any) -> np.ndarray:
    """Bool (batch,): from each start, the node's closed loop stays ``inside`` and converges."""
    x = starts.copy()
    stayed = np.ones(len(x), dtype=bool)
    for _ in range(steps):
        x = system.step(x, node.controller(x), sys)
        stayed &= inside(x)
    return stayed & (np.linalg.norm(x - node.equilibrium, axis=1) < tol)


def audit_node(node: Node, radius: float, sys: SystemParams, cfg: AuditParams,
               rng: np.random.Generator) -> dict[str, Any]:
    """Pass shares for the trusted ball of ``radius`` and for the sublevel set."""
    eq = node.equilibrium
    out: dict[str, Any] = {"radius": radius, "sublevel_radius": node.sublevel_radius}
    if radius > 0:
        pts = system.sample_disc(rng, eq, 0.0, radius, cfg.rollouts)
        ok = rollout_region(node, pts, sys, cfg.steps, cfg.tol,
                            lambda x: np.linalg.norm(x - eq, axis=1) <= radius + 1e-9)
        out["ball_pass"] = float(ok.mean())
    # The sublevel set {V < c} within the certified ball, sampled by rejection from the ball.
    if node.radius > 0 and np.isfinite(node.level):
        cand = system.sample_disc(rng, eq, 0.0, node.radius, 8 * cfg.rollouts)
        cand = cand[_V(node, cand) < node.level][:cfg.rollouts]
        if len(cand):
            ok = rollout_region(node, cand, sys, cfg.steps, cfg.tol,
                                lambda x: (_V(node, x) < node.level + 1e-6)
                                | (np.linalg.norm(x - eq, axis=1) < cfg.tol))
            out["sublevel_pass"] = float(ok.mean())
            out["sublevel_samples"] = int(len(cand))
    return out


def audit_edges(ctrl: ControllerGraph, sys: SystemParams, cfg: AuditParams, switch_tol: float,
                rng: np.random.Generator) -> list[dict[str, Any]]:
    """Every edge j -> i: controller i from 16 states within switch_tol of x_eq,j."""
    out = []
    eq = ctrl.equilibria
    for j, i in ctrl.edges():
        pts = system.sample_disc(rng, eq[j], 0.0, switch_tol, 16)
        node = ctrl.nodes[i]
        ok = rollout_region(node, pts, sys, cfg.steps, cfg.tol, lambda x: np.ones(len(x), bool))
        out.append({"from": j, "to": i, "pass": float(ok.mean())})
    return out


def audit_executions(ctrl: ControllerGraph, scenario: Scenario, sys: SystemParams,
                     ex: ExecutionParams, cfg: AuditParams, weight: str,
                     rng: np.random.Generator) -> dict[str, Any]:
    """The scenario's queries plus random starts in the covered region (random known goal)."""
    goals = [q.goal for q in scenario.queries]
    pairs: list[tuple[Sequence[float], Sequence[float], str]] = [
        (s, q.goal, "query") for q in scenario.queries for s in q.starts]
    tries = 0
    n_random = 0
    while n_random < cfg.random_starts and tries < 100 * cfg.random_starts:
        tries += 1
        s = rng.uniform(-ctrl.bound, ctrl.bound, 2)
        if len(ctrl.containing(s)) == 0 or system.obstacle_distance(s[None],
                                                                    ctrl.obstacles)[0] <= 0:
            continue
        pairs.append((s.tolist(), goals[int(rng.integers(len(goals)))], "random"))
        n_random += 1
    rows = []
    for s, g, kind in pairs:
        try:
            path = plan(ctrl, s, g, weight)
        except PlanError as err:
            rows.append({"kind": kind, "start": list(s), "goal": list(g), "reached": False,
                         "collided": False, "error": str(err)})
            continue
        tr = simulate(path, ctrl.nodes, s, g, sys, ex, ctrl.obstacles)
        clearance = float(system.obstacle_distance(tr.x, ctrl.obstacles).min()) \
            if ctrl.obstacles else None
        rows.append({"kind": kind, "start": list(s), "goal": list(g), "path": list(path),
                     "reached": tr.reached, "collided": tr.collided, "clearance": clearance})
    return {"runs": rows}


def audit(ctrl: ControllerGraph, scenario: Scenario, sys: SystemParams, ex: ExecutionParams,
          cfg: AuditParams, weight: str, progress: Any = None) -> dict[str, Any]:
    """The whole audit of one built controller; a JSON-ready dict."""
    rng = np.random.default_rng(cfg.seed)
    nodes = []
    for i, (node, r) in enumerate(zip(ctrl.nodes, ctrl.radii)):
        nodes.append({"id": i, **audit_node(node, float(r), sys, cfg, rng)})
        if progress:
            progress(i)
    edges = audit_edges(ctrl, sys, cfg, ex.switch_tol, rng) if ctrl.kind == "graph" else []
    runs = audit_executions(ctrl, scenario, sys, ex, cfg, weight, rng)["runs"]

    def share(rows: list[dict[str, Any]], key: str) -> float | None:
        vals = [r[key] for r in rows if key in r]
        return float(np.mean(vals)) if vals else None

    q = [r for r in runs if r["kind"] == "query"]
    rnd = [r for r in runs if r["kind"] == "random"]
    summary = {
        "nodes": len(nodes),
        "ball_pass": share(nodes, "ball_pass"),
        "ball_nodes_all_pass": int(sum(r.get("ball_pass", 0) == 1.0 for r in nodes)),
        "sublevel_pass": share(nodes, "sublevel_pass"),
        "sublevel_nodes_all_pass": int(sum(r.get("sublevel_pass", 0) == 1.0 for r in nodes)),
        "edges": len(edges), "edges_verified": int(sum(e["pass"] == 1.0 for e in edges)),
        "queries": len(q), "queries_reached": int(sum(r["reached"] for r in q)),
        "random_starts": len(rnd), "random_reached": int(sum(r["reached"] for r in rnd)),
        "collisions": int(sum(r["collided"] for r in runs)),
        "min_clearance": (min(r["clearance"] for r in runs if r.get("clearance") is not None)
                          if ctrl.obstacles and any(r.get("clearance") is not None
                                                    for r in runs) else None),
    }
    return {"summary": summary, "nodes": nodes, "edges": edges, "runs": runs}
