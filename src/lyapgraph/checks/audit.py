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
    never). One node and one region, step by step: the plain form of what
    :func:`rollout_nodes` does for many nodes and regions at once (the tests' reference)."""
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


NODES_PER_TASK = 8
"""Nodes audited together in one task: their rollouts step in lockstep, their nets as one
stack (a fixed number, so a result does not depend on the number of workers)."""

_SUB, _BALL, _ELL, _CELLS, _EDGE, _PAD = range(6)


@dataclass
class NodeStarts:
    """One node's share of the audit: its start sets drawn (the sublevel set's, the ball's,
    the trusted ellipsoid's, the trusted cells', the edges' into it, each possibly empty),
    how many steps each runs, and the regions its checks read."""

    node: Node
    radius: float
    ellipsoid: Ellipsoid | None
    sub: np.ndarray
    ball: np.ndarray
    ell: np.ndarray
    cells: np.ndarray
    edges: list[np.ndarray]
    steps: int
    long_steps: int

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(states, kind of each, steps of each), the sublevel set's first."""
        parts = [(self.sub, _SUB, self.steps), (self.ball, _BALL, self.steps),
                 (self.ell, _ELL, self.long_steps), (self.cells, _CELLS, self.long_steps)] + [
            (e, _EDGE, self.steps) for e in self.edges]
        x = np.vstack([p for p, _, _ in parts])
        kind = np.concatenate([np.full(len(p), k) for p, k, _ in parts])
        steps = np.concatenate([np.full(len(p), n) for p, _, n in parts])
        return x, kind, steps


def draw_starts(node: Node, radius: float, system: System, cfg: AuditParams,
                rng: np.random.Generator, ellipsoid: Ellipsoid | None = None,
                hop_steps: int = 0, cells: Any = None,
                edges: Sequence[np.ndarray] = ()) -> NodeStarts:
    """A node's start sets, drawn in a fixed order (the ball's, the sublevel set's
    candidates, the ellipsoid's, then the cells', so each draw does not depend on the ones
    after it): ``cfg.rollouts`` states uniform in the trusted ball of ``radius``, in the
    sublevel set {V < c} within the certified ball (by rejection from that ball), in the
    trusted ``ellipsoid`` and in the proved ``cells`` where given. The ball's, the sublevel
    set's and the ``edges``' start sets run ``cfg.steps``; the ellipsoid's and the cells' run
    max(cfg.steps, ``hop_steps``): what is trusted of a proved set is that its runs end in
    the switching ball within the executor's budget a hop (``execution.max_steps_per_node``),
    and from its rim that takes longer than from the ball's."""
    n = system.state_dim
    none = np.zeros((0, n))
    eq = node.equilibrium
    ball = system.sample_ball(rng, eq, 0.0, radius, cfg.rollouts) if radius > 0 else none
    sub = none
    if node.radius > 0 and np.isfinite(node.level):
        cand = system.sample_ball(rng, eq, 0.0, node.radius, 8 * cfg.rollouts)
        sub = cand[_V(node, cand) < node.level][:cfg.rollouts]
    ell = sample_ellipsoid(rng, ellipsoid, cfg.rollouts) if ellipsoid is not None else none
    xc = sample_cells(rng, cells, cfg.rollouts) if cells is not None and cells.mask.any() \
        else none
    return NodeStarts(node, radius, ellipsoid, sub, ball, ell, xc,
                      [np.asarray(e, dtype=np.float64) for e in edges], cfg.steps,
                      max(cfg.steps, hop_steps))


class NodeStack:
    """Several nodes' controllers and Lyapunov nets evaluated at once on (C, R, n) states,
    member c by node c: one batched matmul a layer where the nodes' nets share a shape
    (every node of a build), else node by node."""

    def __init__(self, nodes: Sequence[Node], system: System) -> None:
        from ..node.lyapunov import LyapunovNet
        from ..node.nets import linear_layers, stack_layers
        from ..node.ppo import PolicyController
        self.nodes, self.system = list(nodes), system
        self.pi = stack_layers([linear_layers(n.controller.actor) for n in nodes]) \
            if all(isinstance(n.controller, PolicyController) for n in nodes) else None
        self.v = None
        if all(isinstance(n.lyapunov, LyapunovNet) for n in nodes):
            self.v = stack_layers([linear_layers(n.lyapunov.net) for n in nodes])
            self.v_eq = torch.stack([n.lyapunov.equilibrium for n in nodes])[:, None, :]

    def control(self, x: np.ndarray) -> np.ndarray:
        """(C, R, n) states -> (C, R, m) controls, each node's controller on its rows."""
        from ..node.nets import stacked_forward
        if self.pi is None:
            return np.stack([n.controller(x[c]) for c, n in enumerate(self.nodes)])
        C, R, n = x.shape
        obs = torch.as_tensor(self.system.normalize(x.reshape(C * R, n)),
                              dtype=torch.float32).reshape(C, R, n)
        with torch.no_grad():
            a = stacked_forward(obs, self.pi).numpy()
        return self.system.control(a.reshape(C * R, -1)).reshape(C, R, -1)

    def V(self, x: np.ndarray) -> np.ndarray:
        """(C, S, n) states -> (C, S) values, each node's V on its rows."""
        from ..node.nets import stacked_forward
        if self.v is None:
            return np.stack([_V(n, x[c]) for c, n in enumerate(self.nodes)])
        with torch.no_grad():
            e = torch.as_tensor(x, dtype=torch.float32) - self.v_eq
            return stacked_forward(e, self.v)[..., 0].numpy()


def rollout_nodes(starts: Sequence[NodeStarts], system: System, tol: float
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every start set of several nodes run in lockstep, each state under its own node's
    controller for its own number of steps, as :func:`rollout_region` runs one node's: per
    node, bool (rows,) whether each run stayed in its region and ended within ``tol`` of the
    node's equilibrium, and (rows,) the step it first came within ``tol`` (-1: never), rows
    in :meth:`NodeStarts.rows` order. A run's region: the sublevel set {V < c} (or the
    ``tol`` ball), the trusted ball, the trusted ellipsoid, the box (the cells' runs); an
    edge's runs need only converge. The states are held as (nodes, rows, n), each node's
    rows padded to the longest; runs that have taken their steps leave it (the longer runs
    go on alone)."""
    parts = [s.rows() for s in starts]
    C, n = len(starts), system.state_dim
    sizes = [len(k) for _, k, _ in parts]
    ok_out = [np.zeros(m, dtype=bool) for m in sizes]
    entered_out = [np.full(m, -1) for m in sizes]
    eq = np.stack([s.node.equilibrium for s in starts])[:, None, :]
    level = np.array([s.node.level for s in starts])[:, None]
    radius = np.array([s.radius for s in starts])[:, None]
    P = np.zeros((C, n, n))
    center = np.zeros((C, 1, n))
    ell_level = np.zeros((C, 1))
    for c, s in enumerate(starts):
        if s.ellipsoid is not None:
            P[c], center[c, 0], ell_level[c, 0] = s.ellipsoid.P, s.ellipsoid.center, \
                s.ellipsoid.level
    stack = NodeStack([s.node for s in starts], system)

    # the rows still running: per node, their indices into its parts (in order, the
    # sublevel set's first), and their states, kinds, steps, stays and first arrivals
    rows = [np.arange(m) for m in sizes]
    x = kind = steps = stayed = entered = dist = np.zeros(0)

    def pack(keep: list[np.ndarray], x_now: list[np.ndarray], st_now: list[np.ndarray],
             en_now: list[np.ndarray]) -> None:
        nonlocal x, kind, steps, stayed, entered, dist, rows
        R = max(1, max(len(r) for r in keep))
        x = np.repeat(eq, R, axis=1)             # padding rows rest at the equilibrium
        kind = np.full((C, R), _PAD)
        steps = np.zeros((C, R), dtype=int)
        stayed = np.ones((C, R), dtype=bool)
        entered = np.full((C, R), -1)
        for c, r in enumerate(keep):
            m = len(r)
            x[c, :m], kind[c, :m], steps[c, :m] = x_now[c], parts[c][1][r], parts[c][2][r]
            stayed[c, :m], entered[c, :m] = st_now[c], en_now[c]
        rows = keep
        dist = np.linalg.norm(x - eq, axis=-1)

    def inside() -> np.ndarray:
        ok = np.ones(kind.shape, dtype=bool)
        S = int((kind == _SUB).sum(axis=1).max())
        if S:
            ok[:, :S] = np.where(kind[:, :S] == _SUB,
                                 (stack.V(x[:, :S]) < level + 1e-6) | (dist[:, :S] < tol), True)
        ok &= np.where(kind == _BALL, dist <= radius + 1e-9, True)
        if (kind == _ELL).any():
            d = x - center
            q = np.einsum("cri,cij,crj->cr", d, P, d)
            ok &= np.where(kind == _ELL, q <= ell_level * (1 + 1e-9), True)
        if (kind == _CELLS).any():
            in_box = np.all((x >= system.lo - 1e-9) & (x <= system.hi + 1e-9), axis=-1)
            ok &= np.where(kind == _CELLS, in_box, True)
        return ok

    pack(rows, [xs for xs, _, _ in parts], [np.ones(m, dtype=bool) for m in sizes],
         [np.full(m, -1) for m in sizes])
    entered[dist < tol] = 0
    k = 0
    for limit in [0] + sorted({int(v) for _, _, st in parts for v in st if v > 0}):
        while k < limit:                         # every row in the pack runs to the limit
            R = x.shape[1]
            x = system.step(x.reshape(C * R, n), stack.control(x).reshape(C * R, -1)
                            ).reshape(C, R, n)
            dist = np.linalg.norm(x - eq, axis=-1)
            stayed &= inside()
            entered[(entered < 0) & (dist < tol)] = k + 1
            k += 1
        done = (steps == limit) & (kind != _PAD)
        for c in range(C):
            m = len(rows[c])
            d = done[c, :m]
            ok_out[c][rows[c][d]] = stayed[c, :m][d] & (dist[c, :m][d] < tol)
            entered_out[c][rows[c][d]] = entered[c, :m][d]
        left = [~done[c, :len(rows[c])] for c in range(C)]
        if not any(l.any() for l in left):
            break
        if any(not l.all() for l in left):
            pack([rows[c][left[c]] for c in range(C)],
                 [x[c, :len(rows[c])][left[c]] for c in range(C)],
                 [stayed[c, :len(rows[c])][left[c]] for c in range(C)],
                 [entered[c, :len(rows[c])][left[c]] for c in range(C)])
    return list(zip(ok_out, entered_out))


def node_row(s: NodeStarts, ok: np.ndarray, entered: np.ndarray, dt: float
             ) -> tuple[dict[str, Any], list[float]]:
    """A node's audit row (pass shares of its ball, sublevel set and, where trusted, its
    ellipsoid and cells) and the pass share of each edge into it, from its runs."""
    out: dict[str, Any] = {"radius": s.radius, "sublevel_radius": s.node.sublevel_radius}
    cuts = np.cumsum([len(s.sub), len(s.ball), len(s.ell), len(s.cells)]
                     + [len(e) for e in s.edges])
    sub, ball, ell, cells, *edges = np.split(ok, cuts)[:4 + len(s.edges)]
    ball_entered = entered[cuts[0]:cuts[1]]
    if len(ell):
        out["ellipsoid_pass"] = float(ell.mean())
        out["ellipsoid_passed"], out["ellipsoid_samples"] = int(ell.sum()), int(len(ell))
    if len(cells):
        out["cells_pass"] = float(cells.mean())
        out["cells_passed"], out["cells_samples"] = int(cells.sum()), int(len(cells))
    if len(ball):
        out["ball_pass"] = float(ball.mean())
        out["ball_passed"], out["ball_samples"] = int(ball.sum()), int(len(ball))
        # seconds to come within tol of the equilibrium, for the audit figure (-1: never)
        out["ball_seconds"] = [round(float(k) * dt, 4) if k >= 0 else -1.0
                               for k in ball_entered]
    if len(sub):
        out["sublevel_pass"] = float(sub.mean())
        out["sublevel_passed"] = int(sub.sum())
        out["sublevel_samples"] = int(len(sub))
    return out, [float(e.mean()) for e in edges]


def audit_node(node: Node, radius: float, system: System, cfg: AuditParams,
               rng: np.random.Generator, ellipsoid: Ellipsoid | None = None,
               hop_steps: int = 0, cells: Any = None) -> dict[str, Any]:
    """Pass shares for the trusted ball of ``radius``, for the sublevel set and, where
    given, for the trusted ``ellipsoid`` and the trusted ``cells`` (a proved cell set: its
    runs must reach the switching ball within max(cfg.steps, ``hop_steps``) without
    leaving the box): one node's :func:`draw_starts`, run by :func:`rollout_nodes`."""
    s = draw_starts(node, radius, system, cfg, rng, ellipsoid, hop_steps, cells)
    ((ok, entered),) = rollout_nodes([s], system, cfg.tol)
    return node_row(s, ok, entered, system.dt)[0]


def edge_starts(graph: ControllerGraph, switch_tol: float, rng: np.random.Generator
                ) -> list[tuple[int, int, np.ndarray]]:
    """Every edge j -> i with 16 states within switch_tol of x_eq,j, where i takes over."""
    eq = graph.equilibria
    return [(j, i, graph.system.sample_ball(rng, eq[j], 0.0, switch_tol, 16))
            for j, i in graph.edges()]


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
    if kind == "nodes":
        # each node has its own stream: the result does not depend on the number of workers
        draws = [draw_starts(st["nodes"][i], radius, st["system"], st["cfg"],
                             np.random.default_rng([st["cfg"].seed, 0, i]), ellipsoid,
                             st["ex"].max_steps_per_node, cells, edges)
                 for i, radius, ellipsoid, cells, edges in args[0]]
        runs = rollout_nodes(draws, st["system"], st["cfg"].tol)
        return [node_row(s, ok, entered, st["system"].dt) for s, (ok, entered) in
                zip(draws, runs)]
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

    Its parts (the nodes, :data:`NODES_PER_TASK` at a time with the edges into them, run in
    lockstep by :func:`rollout_nodes`; each execution) are independent tasks run on
    ``workers`` local processes of ``audit.torch_threads`` torch threads each; all random
    draws are made per node or up front, so the result does not depend on ``workers``.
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
    per_node = [(i, float(r), e, c, [edges[k][2] for k in into.get(i, [])])
                for i, (r, e, c) in enumerate(zip(graph.radii, ells, cells))]
    tasks = [("nodes", per_node[lo:lo + NODES_PER_TASK])
             for lo in range(0, len(per_node), NODES_PER_TASK)] + run_tasks
    results = iter(_run_tasks(tasks, (graph.nodes, system, ex, cfg, graph.obstacles,
                                       cfg.torch_threads),
                              workers, progress))
    nodes: list[dict[str, Any]] = []
    passed: dict[int, float] = {}
    for _ in range(0, len(per_node), NODES_PER_TASK):
        for row, shares in next(results):
            passed.update(zip(into.get(len(nodes), []), shares))
            nodes.append({"id": len(nodes), **row})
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
