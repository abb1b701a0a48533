"""Running a built controller's experiments: queries, metrics, curves (no files, no YAML)."""

from __future__ import annotations

import time
from typing import Any, Sequence

import networkx as nx
import numpy as np

from .artifacts import trajectory_dict
from .execute import simulate
from .params import ExecutionParams, SystemParams
from .planner import ControllerGraph, PlanError, plan, synthesis_seconds
from .node import Node


def reward_matrix(nodes: Sequence[Node], n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Episode-reward curves of all nodes on one timestep grid, (n,) and (nodes, n).

    A node whose training stopped early (saturation) holds its last value: its policy is final.
    """
    t_max = max(float(nd.curve.timesteps[-1]) for nd in nodes)
    grid = np.linspace(0.0, t_max, n)
    rows = []
    for nd in nodes:
        t, r = nd.curve.timesteps.astype(float), nd.curve.episode_reward
        ok = np.isfinite(r)
        rows.append(np.interp(grid, t[ok], r[ok]) if ok.any() else np.full(n, np.nan))
    return grid, np.array(rows)


def run_queries(ctrl: ControllerGraph, sys: SystemParams, ex: ExecutionParams, weight: str,
                queries: Sequence[tuple[Sequence[float], Sequence[float]]]
                ) -> list[dict[str, Any]]:
    """Plan and simulate (start, goal) pairs on a built controller; one dict per query.

    A query that cannot be planned is recorded with its error, not raised: a build reports
    every query of its scenario."""
    out = []
    for start, goal in queries:
        t0 = time.perf_counter()
        try:
            path = plan(ctrl, start, goal, weight)
        except PlanError as err:
            out.append({"start": list(start), "goal": list(goal), "path": [], "reached": False,
                        "collided": False, "goal_error": float("nan"), "error": str(err),
                        "t": [0.0], "x": [list(start)], "u": [[0.0, 0.0]], "active": [-1],
                        "plan_seconds": time.perf_counter() - t0, "simulate_seconds": 0.0})
            continue
        t_plan = time.perf_counter() - t0
        t0 = time.perf_counter()
        tr = simulate(path, ctrl.nodes, start, goal, sys, ex, ctrl.obstacles)
        d = trajectory_dict(tr, start, goal)
        d.update(plan_seconds=t_plan, simulate_seconds=time.perf_counter() - t0)
        out.append(d)
    return out


def metrics_of(ctrl: ControllerGraph, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The metrics.json of a build: sizes, coverage, costs, connectivity, per-query results."""
    dg = ctrl.digraph()
    node_seconds = [synthesis_seconds(n) for n in ctrl.nodes]
    base = [i for i in range(len(ctrl.nodes)) if i not in ctrl.goals.values()] \
        if ctrl.kind == "graph" else list(range(len(ctrl.nodes)))
    return {
        "kind": ctrl.kind, "nodes": len(ctrl.nodes),
        "nodes_before_goals": len(base), "rejected": len(ctrl.rejected),
        "synthesized": ctrl.info.get("synthesized"), "draws": ctrl.info.get("draws"),
        "coverage": ctrl.info.get("coverage"), "stopped_by": ctrl.info.get("stopped_by"),
        "build_seconds": ctrl.info.get("build_seconds"),
        "edges": len(ctrl.edges()),
        "strongly_connected": bool(nx.is_strongly_connected(dg)) if len(dg) else False,
        "queries": [{"start": r["start"], "goal": r["goal"], "path_nodes": len(r["path"]),
                     "reached": r["reached"], "collided": r["collided"],
                     "goal_error": r["goal_error"], "plan_ms": 1e3 * r["plan_seconds"],
                     "simulate_ms": 1e3 * r["simulate_seconds"],
                     **({"error": r["error"]} if "error" in r else {})} for r in runs],
        # compute cost of the controller, whether or not its nodes came from the cache:
        "synthesis_seconds": float(sum(node_seconds)
                                   + sum(r.get("seconds", 0.0) for r in ctrl.rejected)),
        "node_seconds_mean": float(np.mean(node_seconds)),
        "new_goal_seconds": (float(np.mean([node_seconds[i] for i in ctrl.goals.values()]))
                             if ctrl.kind == "graph" else None),
        "all_reached": all(r["reached"] for r in runs),
        "any_collided": any(r["collided"] for r in runs),
    }


def curves_csv(ctrl: ControllerGraph) -> tuple[str, str]:
    """reward.csv and lyapunov.csv texts: mean/min/max across nodes, for `dvc plots`."""
    grid, R = reward_matrix(ctrl.nodes)
    L = np.array([n.lyapunov_loss for n in ctrl.nodes])
    reward = ["timesteps,reward_mean,reward_min,reward_max"] + [
        f"{t:.0f},{np.nanmean(c):.6g},{np.nanmin(c):.6g},{np.nanmax(c):.6g}"
        for t, c in zip(grid, R.T)]
    risk = ["epoch,risk_mean,risk_min,risk_max"] + [
        f"{e + 1},{c.mean():.6g},{c.min():.6g},{c.max():.6g}" for e, c in enumerate(L.T)]
    return "\n".join(reward) + "\n", "\n".join(risk) + "\n"
