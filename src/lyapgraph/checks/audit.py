"""Soundness audit: every claim of a built controller checked by closed-loop simulation.

Zero Lyapunov risk on samples is evidence, not proof, so each claim is tested on the true
system:

* per node and region (the paper's ball, the sublevel set {V < c}, the proved ellipse a
  verified graph trusts under ``verify.trust: ellipsoid``, and the proved cells it trusts
  under ``cells``, whose runs must reach the switching ball inside the box): rollouts of the node's own policy
  from states uniform in the region; a rollout passes if it ends within ``tol`` of the node's
  equilibrium *and never leaves the region* (invariance, which a ball does not promise);
* per graph edge j -> i: controller i switched on near x_eq,j (anywhere the switch rule allows)
  must bring the state to x_eq,i;
* per query and for random starts in the covered region: the switching execution reaches the
  goal, and never touches an obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch

from ..core.params import AuditParams, ExecutionParams, Scenario
from ..core.pool import run_ordered
from ..node.synthesis import Node
from ..planning.execute import simulate
from ..planning.planner import ControllerGraph, Ellipsoid, PlanError, plan
from ..systems import System, obstacle_distance, sample_shell


@dataclass(frozen=True)
class AuditResult:
    """What the audit found: a summary of shares and counts, and one row per node, edge and
    execution (JSON-ready dicts, in that order)."""

    summary: dict[str, Any]
    nodes: list[dict[str, Any]]
    edges: list[dict[str, Any]]
    runs: list[dict[str, Any]]


def _V(node: Node, x: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return node.lyapunov(torch.as_tensor(x, dtype=torch.float32)).numpy()


def rollout_region(node: Node, starts: np.ndarray, system: System, steps: int, tol: float,
                   inside: Any) -> tuple[np.ndarray, np.ndarray]:
    """From each start, the node's closed loop: bool (batch,) whether it stays ``inside`` and
    converges, and (batch,) the step it first came within ``tol`` of the equilibrium (-1:
    never)."""
    x = starts.copy()
    stayed = np.ones(len(x), dtype=bool)
    entered = np.where(np.linalg.norm(x - node.equilibrium, axis=1) < tol, 0, -1)
    for k in range(steps):
        x = system.step(x, node.controller(x))
        stayed &= inside(x)
        entered[(entered < 0) & (np.linalg.norm(x - node.equilibrium, axis=1) < tol)] = k + 1
    return stayed & (np.linalg.norm(x - node.equilibrium, axis=1) < tol), entered


def lower_bound(passed: int, n: int, confidence: float = 0.95) -> float:
    """The one-sided Clopper-Pearson lower confidence bound of a pass share: the smallest p
    with P(Binomial(n, p) >= passed) >= 1 - confidence (0 when nothing passed). For all of n
    passing it is (1 - confidence)^(1/n): 200 of 200 shows >= 98.5% at 95%."""
    if n <= 0 or passed <= 0:
        return 0.0
    if passed >= n:
        return float((1 - confidence) ** (1 / n))

    def tail(p: float) -> float:      # P(X >= passed), increasing in p
        if p <= 0.0:
            return 0.0
        if p >= 1.0:
            return 1.0
        lp, lq, ln = math.log(p), math.log1p(-p), math.lgamma(n + 1)
        # in logs: the binomial coefficients of a pooled audit (thousands of rollouts)
        # overflow a float
        return float(sum(math.exp(ln - math.lgamma(k + 1) - math.lgamma(n - k + 1)
                                  + k * lp + (n - k) * lq) for k in range(passed, n + 1)))
    lo, hi = 0.0, passed / n
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if tail(mid) >= 1 - confidence else (mid, hi)
    return hi


def sample_ellipsoid(rng: np.random.Generator, e: Ellipsoid, n: int) -> np.ndarray:
    """n states uniform in the ellipsoid's volume: the unit ball's mapped by
    x = center + sqrt(level) L'^-1 u, where P = L L'."""
    u = sample_shell(rng, np.zeros(len(e.center)), 0.0, 1.0, n, "area", len(e.center))
    L = np.linalg.cholesky(e.P)
    return e.center + math.sqrt(e.level) * np.linalg.solve(L.T, u.T).T


def sample_cells(rng: np.random.Generator, cells: Any, n: int) -> np.ndarray:
    """n states uniform over a cell set's cells (all cells have one volume: a cell drawn
    uniformly, then a point uniform in it)."""
    idx = np.flatnonzero(cells.mask)
    lo, hi = cells.boxes(rng.choice(idx, n))
    return lo + rng.random(lo.shape) * (hi - lo)


def audit_node(node: Node, radius: float, system: System, cfg: AuditParams,
               rng: np.random.Generator, ellipsoid: Ellipsoid | None = None,
               hop_steps: int = 0, cells: Any = None) -> dict[str, Any]:
    """Pass shares for the trusted ball of ``radius``, for the sublevel set and, where
    given, for the trusted ``ellipsoid`` and the trusted ``cells`` (a proved cell set: its
    runs must reach the switching ball within max(cfg.steps, ``hop_steps``) without
    leaving the box; drawn last, so the other draws do not depend on it).

    The sets of starts are drawn first (ball, sublevel candidates, then the ellipsoid's, so
    the first two do not depend on the third); the ball's and the sublevel set's are
    simulated as one batch for ``cfg.steps``, each checked against its own region, the
    ellipsoid's for max(cfg.steps, ``hop_steps``): what is trusted of a proved ellipse is
    that its runs end in the switching ball within the executor's budget a hop
    (``execution.max_steps_per_node``), which the proof's step bound fits, and from its rim
    that takes longer than from the ball's."""
    eq = node.equilibrium
    out: dict[str, Any] = {"radius": radius, "sublevel_radius": node.sublevel_radius}
    ball = system.sample_ball(rng, eq, 0.0, radius, cfg.rollouts) if radius > 0 \
        else np.zeros((0, system.state_dim))
    sub = np.zeros((0, system.state_dim))
    # The sublevel set {V < c} within the certified ball, sampled by rejection from the ball.
    if node.radius > 0 and np.isfinite(node.level):
        cand = system.sample_ball(rng, eq, 0.0, node.radius, 8 * cfg.rollouts)
        sub = cand[_V(node, cand) < node.level][:cfg.rollouts]
    ell = sample_ellipsoid(rng, ellipsoid, cfg.rollouts) if ellipsoid is not None \
        else np.zeros((0, system.state_dim))
    nb, ns = len(ball), len(sub)

    def inside(x: np.ndarray) -> np.ndarray:
        in_ball = np.linalg.norm(x[:nb] - eq, axis=1) <= radius + 1e-9
        in_sub = (_V(node, x[nb:]) < node.level + 1e-6) | (
            np.linalg.norm(x[nb:] - eq, axis=1) < cfg.tol)
        return np.concatenate([in_ball, in_sub])

    def in_ellipsoid(x: np.ndarray) -> np.ndarray:
        d = x - ellipsoid.center
        return np.einsum("mi,ij,mj->m", d, ellipsoid.P, d) <= ellipsoid.level * (1 + 1e-9)

    if len(ell):
        ok_e, _ = rollout_region(node, ell, system, max(cfg.steps, hop_steps), cfg.tol,
                                 in_ellipsoid)
        out["ellipsoid_pass"] = float(ok_e.mean())
        out["ellipsoid_passed"], out["ellipsoid_samples"] = int(ok_e.sum()), int(len(ell))
    if cells is not None and cells.mask.any():
        xc = sample_cells(rng, cells, cfg.rollouts)
        in_box = lambda x: np.all((x >= system.lo - 1e-9) & (x <= system.hi + 1e-9), axis=1)
        ok_c, _ = rollout_region(node, xc, system, max(cfg.steps, hop_steps), cfg.tol, in_box)
        out["cells_pass"] = float(ok_c.mean())
        out["cells_passed"], out["cells_samples"] = int(ok_c.sum()), int(len(xc))
    if nb + ns:
        ok, entered = rollout_region(node, np.vstack([ball, sub]), system, cfg.steps,
                                     cfg.tol, inside)
        if nb:
            out["ball_pass"] = float(ok[:nb].mean())
            out["ball_passed"], out["ball_samples"] = int(ok[:nb].sum()), int(nb)
            # seconds to come within tol of the equilibrium, for the audit figure (-1: never)
            out["ball_seconds"] = [round(float(k) * system.dt, 4) if k >= 0 else -1.0
                                   for k in entered[:nb]]
        if ns:
            out["sublevel_pass"] = float(ok[nb:].mean())
            out["sublevel_passed"] = int(ok[nb:].sum())
            out["sublevel_samples"] = int(ns)
    return out


def edge_starts(graph: ControllerGraph, switch_tol: float, rng: np.random.Generator
                ) -> list[tuple[int, int, np.ndarray]]:
    """Every edge j -> i with 16 states within switch_tol of x_eq,j, where i takes over."""
    eq = graph.equilibria
    return [(j, i, graph.system.sample_ball(rng, eq[j], 0.0, switch_tol, 16))
            for j, i in graph.edges()]


def audit_edges_into(node: Node, starts: Sequence[np.ndarray], system: System,
                     cfg: AuditParams) -> list[float]:
    """Pass share of each start set under ``node``'s controller (one batch for all of them)."""
    ok, _ = rollout_region(node, np.vstack(starts), system, cfg.steps, cfg.tol,
                           lambda x: np.ones(len(x), bool))
    return [float(part.mean()) for part in np.split(ok, len(starts))]


def execution_pairs(graph: ControllerGraph, scenario: Scenario, cfg: AuditParams,
                    rng: np.random.Generator) -> list[tuple[list[float], list[float], str]]:
    """The scenario's queries plus random starts in the covered region (random known goal)."""
    goals = [list(q.goal) for q in scenario.queries]
    pairs = [(list(s), list(q.goal), "query") for q in scenario.queries for s in q.starts]
    tries = n_random = 0
    while n_random < cfg.random_starts and tries < 100 * cfg.random_starts:
        tries += 1
        s = graph.system.sample_state(rng)
        if len(graph.containing(s)) == 0 or obstacle_distance(
                graph.system.project(s[None]), graph.obstacles)[0] <= 0:
            continue
        pairs.append((s.tolist(), goals[int(rng.integers(len(goals)))], "random"))
        n_random += 1
    return pairs


def audit_run(nodes: Sequence[Node], path: Sequence[int], start: Sequence[float],
              goal: Sequence[float], system: System, ex: ExecutionParams,
              obstacles: Sequence[Any]) -> dict[str, Any]:
    """Drive the system along ``path`` from ``start``: reached, collided, clearance."""
    tr = simulate(path, nodes, start, goal, system, ex, obstacles)
    clearance = float(obstacle_distance(system.project(tr.x), obstacles).min()) \
        if obstacles else None
    return {"path": list(path), "reached": tr.reached, "collided": tr.collided,
            "clearance": clearance}


# --------------------------------------------------------------- tasks, serial or in a pool
_STATE: dict[str, Any] = {}


def _init(nodes: Sequence[Node], system: System, ex: ExecutionParams, cfg: AuditParams,
          obstacles: Sequence[Any], threads: int) -> None:
    torch.set_num_threads(threads)
    _STATE.update(nodes=nodes, system=system, ex=ex, cfg=cfg, obstacles=obstacles)


def _task(task: tuple) -> Any:
    kind, *args = task
    st = _STATE
    if kind == "node":
        i, radius, ellipsoid, cells = args
        # each node has its own stream: the result does not depend on the number of workers
        rng = np.random.default_rng([st["cfg"].seed, 0, i])
        return audit_node(st["nodes"][i], radius, st["system"], st["cfg"], rng, ellipsoid,
                          st["ex"].max_steps_per_node, cells)
    if kind == "edges":
        i, starts = args
        return audit_edges_into(st["nodes"][i], starts, st["system"], st["cfg"])
    path, start, goal = args
    return audit_run(st["nodes"], path, start, goal, st["system"], st["ex"], st["obstacles"])


def _run_tasks(tasks: list[tuple], init: tuple, workers: int,
               progress: Callable[[int, int], None] | None) -> list[Any]:
    """Results of ``tasks`` in order, serially (workers 1) or on a spawned process pool."""
    return run_ordered(_task, tasks, workers, progress, _init, init)


def audit(graph: ControllerGraph, scenario: Scenario, system: System, ex: ExecutionParams,
          cfg: AuditParams, weight: str, progress: Callable[[int, int], None] | None = None,
          workers: int = 1) -> AuditResult:
    """The whole audit of one built controller.

    Its parts (each node, the edges into each node, each execution) are independent tasks run
    on ``workers`` local processes of ``audit.torch_threads`` torch threads each; all random
    draws are made per task or up front, so the result does not depend on ``workers``.
    ``progress(done, total)`` is called as each task finishes."""
    edges = edge_starts(graph, ex.switch_tol, np.random.default_rng([cfg.seed, 1])) \
        if graph.kind == "graph" else []
    into: dict[int, list[int]] = {}
    for k, (_, i, _) in enumerate(edges):
        into.setdefault(i, []).append(k)
    runs: list[dict[str, Any]] = []
    run_tasks = []
    for s, g, kind in execution_pairs(graph, scenario, cfg, np.random.default_rng([cfg.seed, 2])):
        row = {"kind": kind, "start": list(s), "goal": list(g)}
        try:
            run_tasks.append(("run", plan(graph, s, g, weight), s, g))
        except PlanError as err:
            row.update(reached=False, collided=False, error=str(err))
        runs.append(row)
    ells = list(graph.ellipsoids) + [None] * (len(graph.nodes) - len(graph.ellipsoids))
    cells = list(graph.cells) + [None] * (len(graph.nodes) - len(graph.cells))
    tasks = ([("node", i, float(r), e, c)
              for i, (r, e, c) in enumerate(zip(graph.radii, ells, cells))]
             + [("edges", i, [edges[k][2] for k in ks]) for i, ks in into.items()] + run_tasks)
    results = iter(_run_tasks(tasks, (graph.nodes, system, ex, cfg, graph.obstacles,
                                       cfg.torch_threads),
                              workers, progress))
    nodes = [{"id": i, **next(results)} for i in range(len(graph.nodes))]
    passed: dict[int, float] = {}
    for i, ks in into.items():
        passed.update(zip(ks, next(results)))
    edge_rows = [{"from": j, "to": i, "pass": passed[k]} for k, (j, i, _) in enumerate(edges)]
    for row in runs:
        if "error" not in row:
            row.update(next(results))
    return AuditResult(summarize(nodes, edge_rows, runs, bool(graph.obstacles)), nodes,
                       edge_rows, runs)


def summarize(nodes: list[dict[str, Any]], edge_rows: list[dict[str, Any]],
              runs: list[dict[str, Any]], obstacles: bool) -> dict[str, Any]:
    """audit.json's summary of the node, edge and execution rows."""
    def share(rows: list[dict[str, Any]], key: str) -> float | None:
        vals = [r[key] for r in rows if key in r]
        return float(np.mean(vals)) if vals else None

    def pooled(key: str) -> tuple[int, int]:
        return (int(sum(r.get(f"{key}_passed", 0) for r in nodes)),
                int(sum(r.get(f"{key}_samples", 0) for r in nodes)))

    (bp, bn), (sp, sn), (ep, en) = pooled("ball"), pooled("sublevel"), pooled("ellipsoid")
    cp, cn = pooled("cells")
    q = [r for r in runs if r["kind"] == "query"]
    rnd = [r for r in runs if r["kind"] == "random"]
    clearances = [r["clearance"] for r in runs if r.get("clearance") is not None]
    return {
        "nodes": len(nodes),
        "ball_pass": share(nodes, "ball_pass"),
        "ball_nodes_all_pass": int(sum(r.get("ball_pass", 0) == 1.0 for r in nodes)),
        "sublevel_pass": share(nodes, "sublevel_pass"),
        "sublevel_nodes_all_pass": int(sum(r.get("sublevel_pass", 0) == 1.0 for r in nodes)),
        # every rollout pooled, with its one-sided 95% lower bound (the rollouts are
        # independent draws, each node's from its own stream)
        "ball_rollouts": bn, "ball_passed": bp, "ball_pass_lower95": lower_bound(bp, bn),
        "sublevel_rollouts": sn, "sublevel_passed": sp,
        "sublevel_pass_lower95": lower_bound(sp, sn),
        "edges": len(edge_rows),
        "edges_verified": int(sum(e["pass"] == 1.0 for e in edge_rows)),
        "queries": len(q), "queries_reached": int(sum(r["reached"] for r in q)),
        "random_starts": len(rnd), "random_reached": int(sum(r["reached"] for r in rnd)),
        "collisions": int(sum(r["collided"] for r in runs)),
        "min_clearance": min(clearances) if obstacles and clearances else None,
        # the trusted ellipses' rollouts, where a verified graph trusts them
        **({"ellipsoid_pass": share(nodes, "ellipsoid_pass"),
            "ellipsoid_nodes_all_pass": int(sum(r.get("ellipsoid_pass", 0) == 1.0
                                                for r in nodes if "ellipsoid_pass" in r)),
            "ellipsoid_rollouts": en, "ellipsoid_passed": ep,
            "ellipsoid_pass_lower95": lower_bound(ep, en)} if en else {}),
        # the trusted cells' rollouts, where a verified graph trusts them
        **({"cells_pass": share(nodes, "cells_pass"), "cells_rollouts": cn, "cells_passed": cp,
            "cells_pass_lower95": lower_bound(cp, cn)} if cn else {}),
    }
