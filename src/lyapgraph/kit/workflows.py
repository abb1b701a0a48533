"""The kit's workflows as functions returning values: build a scenario, run a query, audit.

Each takes validated :class:`~lyapgraph.core.params.Params` and returns a value (:class:`Build`,
:class:`QueryResult`, :class:`~lyapgraph.checks.audit.AuditResult`); nothing here writes a file except
the node cache the synthesizer keeps. :mod:`lyapgraph.kit.results` writes and reads the results;
the CLI and the notebooks call the same functions.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import networkx as nx
import numpy as np

from ..checks.audit import AuditResult, audit
from ..core.params import (ExecutionParams, NodeParams, Params, check_point_free, digest,
                           region_of, show)
from ..core.pool import run_ordered
from ..node.cache import Synthesizer
from ..node.synthesis import Node, node_seed
from ..planning.execute import Trajectory, simulate
from ..planning.planner import (ControllerGraph, Ellipsoid, HopProver, PlanError, Trusted,
                                add_goal, grow, plan, trusted_radius)
from ..systems import System, grid


class WorkflowError(ValueError):
    """A request the workflow cannot serve (unknown scenario, a tree asked for another goal)."""


@dataclass(frozen=True)
class QueryResult:
    """One planned and simulated query. ``error`` says why it could not be planned; then the
    trajectory is the start alone and ``path`` is empty."""

    start: tuple[float, float]
    goal: tuple[float, float]
    trajectory: Trajectory
    plan_seconds: float
    simulate_seconds: float
    error: str | None = None

    @property
    def path(self) -> tuple[int, ...]:
        return self.trajectory.path

    @property
    def reached(self) -> bool:
        return self.trajectory.reached


@dataclass(frozen=True)
class Build:
    """A built scenario: the controller, its queries run, and the metrics of both."""

    scenario: str
    graph: ControllerGraph
    runs: list[QueryResult]
    metrics: dict[str, Any]


def _unplanned(start: Sequence[float], system: System) -> Trajectory:
    """The run of a query that could not be planned: it stays at its start."""
    return Trajectory(t=np.zeros(1),
                      x=np.asarray([start], dtype=np.float64).reshape(1, system.state_dim),
                      u=np.zeros((1, system.control_dim)), active=np.array([-1]), path=(),
                      reached=False, collided=False, goal_error=float("nan"))


def run_queries(graph: ControllerGraph, system: System, ex: ExecutionParams, weight: str,
                queries: Sequence[tuple[Sequence[float], Sequence[float]]]
                ) -> list[QueryResult]:
    """Plan and simulate (start, goal) pairs on a built controller, one result per query.

    A query that cannot be planned is recorded with its error, not raised: a build reports
    every query of its scenario."""
    out = []
    for start, goal in queries:
        s, g = tuple(float(v) for v in start), tuple(float(v) for v in goal)
        t0 = time.perf_counter()
        try:
            path = plan(graph, start, goal, weight)
        except PlanError as err:
            out.append(QueryResult(s, g, _unplanned(start, system), time.perf_counter() - t0,
                                   0.0, str(err)))
            continue
        t_plan = time.perf_counter() - t0
        t0 = time.perf_counter()
        tr = simulate(path, graph.nodes, start, goal, system, ex, graph.obstacles)
        out.append(QueryResult(s, g, tr, t_plan, time.perf_counter() - t0))
    return out


def metrics_of(graph: ControllerGraph, runs: Sequence[QueryResult]) -> dict[str, Any]:
    """The metrics of a build: sizes, coverage, costs, connectivity, per-query results."""
    dg = graph.digraph()
    node_seconds = [n.synthesis_seconds for n in graph.nodes]
    base = [i for i in range(len(graph.nodes)) if i not in graph.goals.values()] \
        if graph.kind == "graph" else list(range(len(graph.nodes)))
    warm = [n for n in graph.nodes if n.warm_started]
    cold = [n for n in graph.nodes if not n.warm_started]
    return {
        "kind": graph.kind, "nodes": len(graph.nodes),
        "nodes_before_goals": len(base), "rejected": len(graph.rejected),
        "synthesized": graph.info.get("synthesized"), "draws": graph.info.get("draws"),
        "coverage": graph.info.get("coverage"), "stopped_by": graph.info.get("stopped_by"),
        "build_seconds": graph.info.get("build_seconds"),
        "edges": len(graph.edges()),
        "strongly_connected": bool(nx.is_strongly_connected(dg)) if len(dg) else False,
        "queries": [{"start": list(r.start), "goal": list(r.goal), "path_nodes": len(r.path),
                     "reached": r.reached, "collided": r.trajectory.collided,
                     "goal_error": r.trajectory.goal_error,
                     # where the goal node's closed loop rests, from the requested goal
                     "goal_rest_error": _rest_error(graph, r.goal),
                     "plan_ms": 1e3 * r.plan_seconds,
                     "simulate_ms": 1e3 * r.simulate_seconds,
                     **({"error": r.error} if r.error is not None else {})} for r in runs],
        # compute cost of the controller, whether or not its nodes came from the cache:
        "synthesis_seconds": float(sum(node_seconds)
                                   + sum(r.get("seconds", 0.0) for r in graph.rejected)),
        "node_seconds_mean": float(np.mean(node_seconds)),
        "new_goal_seconds": (float(np.mean([node_seconds[i] for i in graph.goals.values()]))
                             if graph.kind == "graph" else None),
        "all_reached": all(r.reached for r in runs),
        "any_collided": any(r.trajectory.collided for r in runs),
        "goal_error_max": max((r.trajectory.goal_error for r in runs), default=None),
        # the training curves' ends (the paper's -15 -> -5), mean over the nodes trained from
        # scratch (a warm node's curve starts where its neighbour's ended)
        "reward_start": _curve_end(cold, 0), "reward_end": _curve_end(cold, -1),
        "reward_end_warm": _curve_end(warm, -1),
        "ppo_timesteps_mean": float(np.mean([n.ppo_timesteps for n in graph.nodes])),
        "ppo_timesteps_total": int(sum(n.ppo_timesteps for n in graph.nodes)),
        "cold_nodes": len(cold), "warm_nodes": len(warm),
        "warm_fallbacks": sum(n.fell_back for n in graph.nodes),
        # warm nodes of a verified build whose proof failed, replaced by their cold twins
        "proof_fallbacks": graph.info.get("proof_fallbacks", 0),
        "ppo_timesteps_mean_cold": _mean_steps(cold), "ppo_timesteps_mean_warm": _mean_steps(warm),
    }


def _mean_steps(nodes: Sequence[Node]) -> float | None:
    return float(np.mean([n.ppo_timesteps for n in nodes])) if nodes else None


def _rest_error(graph: ControllerGraph, goal: Sequence[float]) -> float | None:
    """|x_eq - goal| of the goal's node (None: the goal has no node)."""
    i = graph.goals.get(tuple(float(v) for v in goal))
    return None if i is None else float(np.linalg.norm(graph.nodes[i].equilibrium
                                                       - np.asarray(goal, dtype=float)))


def _curve_end(nodes: Sequence[Node], k: int) -> float | None:
    """Mean over nodes of the first (k = 0) or last (k = -1) finite episode reward."""
    ends = [r[np.isfinite(r)][k] for r in (n.curve.episode_reward for n in nodes)
            if np.isfinite(r).any()]
    return float(np.mean(ends)) if ends else None


REPLICATE_DRAW_STEP = 1000
"""Replicate k of a scenario draws its candidates with seed ``seed + 1000 k``."""


def replicate(p: Params, scenario: str, k: int) -> Params:
    """The params of replicate k of a scenario, another draw of the same method: the
    planner's draw seed moved by ``REPLICATE_DRAW_STEP * k`` and the nodes' base seed by k
    (so every node trains from other seeds); replicate 0 is ``p`` itself."""
    if k == 0:
        return p
    sc = scenario_of(p, scenario)
    scenarios = {**p.scenarios, scenario: dataclasses.replace(
        sc, seed=sc.seed + REPLICATE_DRAW_STEP * k)}
    return dataclasses.replace(p, seed=p.seed + k, scenarios=scenarios)


SPREAD_KEYS = ("nodes", "path_nodes", "edges", "coverage", "rejected", "reward_start",
               "reward_end", "goal_error_max", "synthesis_seconds")
"""The metrics a seed spread summarizes (path_nodes: the mean over a build's queries). A
build's wall seconds are not among them: a build rerun from its node cache spends seconds
loading what it once trained, while each node keeps its synthesis seconds."""


def spread(metrics: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean, min and max over the replicates' metrics of each of :data:`SPREAD_KEYS`, and
    the count of replicates."""
    out: dict[str, Any] = {"replicates": len(metrics)}
    for k in SPREAD_KEYS:
        if k == "path_nodes":
            vals = [float(np.mean([q["path_nodes"] for q in m["queries"]])) for m in metrics
                    if m.get("queries")]
        else:
            vals = [float(m[k]) for m in metrics if m.get(k) is not None]
        out[k] = ({"mean": float(np.mean(vals)), "min": float(np.min(vals)),
                   "max": float(np.max(vals)), "values": vals} if vals else None)
    return out


def scenario_of(p: Params, name: str | None) -> Any:
    if name not in p.scenarios:
        raise WorkflowError(f"unknown scenario {name!r} (params has: {', '.join(p.scenarios)})")
    return p.scenarios[name]


def build(p: Params, scenario: str, cache_dir: Path,
          on_node: Callable[[Node], None] | None = None,
          on_round: Callable[[ControllerGraph], None] | None = None,
          proof_dir: Path | None = None,
          on_proof: Callable[[str, int, int], None] | None = None) -> Build:
    """Grow a scenario's tree or graph (nodes from the cache in ``cache_dir`` where they are
    there, synthesized into it where not), then run the scenario's queries on it. A
    scenario whose region is 'verified' proves every node as it comes (proofs kept in
    ``proof_dir``, as :func:`verify_build` keeps them) and trusts the proved balls.

    ``on_node`` is called for every node a round needs, ``on_round`` after every round,
    ``on_proof(what, done, total)`` as a verified build's proofs go ('nodes': the round's node
    proofs, 'hops': its hop proofs under trust 'reach')."""
    sc = scenario_of(p, scenario)
    region = region_of(p, sc)
    prove = hops = None
    if region == "verified":
        if proof_dir is None:
            raise WorkflowError(f"scenario {sc.name}: a verified region needs a proof folder")
        prove = node_prover(p, sc.obstacles, Path(proof_dir), on_proof)
        if p.verify.trust == "reach":
            hops = hop_prover(p, Path(proof_dir), on_proof)
    synth = Synthesizer(p.system, p.node, p.seed, cache_dir, p.executor, on_done=on_node,
                        bar=None if hops is not None else proof_bar(prove))
    t0 = time.perf_counter()
    try:
        graph = grow(sc, p.system, region, p.planner, synth,
                     np.random.default_rng(sc.seed), synth.key, on_round, prove,
                     p.execution.switch_tol, hops)
    finally:
        synth.close()
    graph.info.update(build_seconds=time.perf_counter() - t0, computed_nodes=synth.computed,
                      scenario=sc.name, proof_fallbacks=synth.proof_fallbacks)
    runs = run_queries(graph, p.system, p.execution, p.planner.edge_weight,
                       [(s, q.goal) for q in sc.queries for s in q.starts])
    return Build(sc.name, graph, runs, metrics_of(graph, runs))


def check_query(graph: ControllerGraph, p: Params, start: Sequence[float],
                goal: Sequence[float]) -> bool:
    """What can be checked of a query before any work: both points in the box and outside the
    obstacles; a tree asked only for its own goal; a start the graph covers, or one a new
    goal's node (radius at most eta_ub) could hold. -> whether the goal needs a new node."""
    check_point_free(start, graph.system, graph.obstacles, "start")
    check_point_free(goal, graph.system, graph.obstacles, "goal")
    g = tuple(float(v) for v in goal)
    added = g not in graph.goals
    if added and graph.kind == "tree":
        raise WorkflowError(f"a tree serves only its goal {show(list(next(iter(graph.goals))))}"
                            f"; build a new tree for {show(list(g))}")
    if added and len(graph.containing(start)) == 0 and math.dist(start, g) >= p.node.roa.eta_ub:
        raise PlanError(f"start {show(list(start))} is outside the covered region R_k and at "
                        f"least eta_ub = {p.node.roa.eta_ub:g} from the new goal")
    return added


def query(graph: ControllerGraph, p: Params, start: Sequence[float], goal: Sequence[float],
          cache_dir: Path, on_new_goal: Callable[[tuple[float, float]], None] | None = None
          ) -> tuple[QueryResult, bool]:
    """Plan and simulate one query (checked first by :func:`check_query`); on a graph, a goal
    without a node first gets one (synthesized into, or loaded from, ``cache_dir``).
    -> (result, whether a goal node was added to ``graph``). Raises PlanError when the query
    cannot be planned; the caller keeps ``graph`` only when it can."""
    added = check_query(graph, p, start, goal)
    g = tuple(float(v) for v in goal)
    if graph.hops is not None and graph.hop_prover is None:
        # a loaded graph of proved hops proves the pairs a new goal's node brings; the view
        # shares the caller's lists and hops, so what it adds is the caller's
        graph = dataclasses.replace(graph, hop_prover=hop_prover(
            p, Path(cache_dir).parent / BUILD_PROOFS))
    if added:
        if on_new_goal:
            on_new_goal(g)
        prove = node_prover(p, graph.obstacles, Path(cache_dir).parent / BUILD_PROOFS) \
            if graph.region == "verified" else None
        synth = Synthesizer(p.system, p.node, p.seed, cache_dir, p.executor,
                            known=list(zip(graph.keys, graph.nodes)), bar=proof_bar(prove))
        try:
            add_goal(graph, g, synth, synth.key, prove, p.planner,
                     np.random.default_rng(node_seed(g, p.seed)))
        finally:
            synth.close()
    (r,) = run_queries(graph, p.system, p.execution, p.planner.edge_weight, [(start, g)])
    if r.error is not None:
        raise PlanError(r.error)
    return r, added


def audit_build(graph: ControllerGraph, p: Params, scenario: str | None,
                progress: Callable[[int, int], None] | None = None) -> AuditResult:
    """The soundness audit of a built controller against its scenario (default: the one it
    was built for), on the executor's workers; the summary records seconds and workers."""
    name = scenario or graph.info.get("scenario")
    sc = scenario_of(p, name)
    workers = 1 if p.executor.kind == "serial" else p.executor.workers
    t0 = time.perf_counter()
    result = audit(graph, sc, p.system, p.execution, p.audit, p.planner.edge_weight,
                   progress=progress, workers=workers)
    result.summary.update(seconds=time.perf_counter() - t0, workers=workers)
    return result


@dataclass(frozen=True)
class VerifyResult:
    """What the verifier proved of a build: a summary, one row per node, edge and query."""

    summary: dict[str, Any]
    nodes: list[dict[str, Any]]
    edges: list[dict[str, Any]]
    queries: list[dict[str, Any]]


def verify_build(graph: ControllerGraph, p: Params, scenario: str | None, proof_dir: Path,
                 progress: Callable[[int, int], None] | None = None,
                 reuse: Sequence[Path] = ()) -> VerifyResult:
    """Prove every node's funnel (:func:`lyapgraph.checks.verify.prove_node`) for the paper's
    switching rule, then the edges and the scenario's queries. A node counts as proved for
    the run when its certificate is proved and its proved step bound (from anywhere in its
    proved set into its switching ball) is below ``execution.max_steps_per_node``, the
    executor's budget per hop. An edge j -> i is proved when both nodes are and node j's
    switching ball lies in what ``verify.trust`` trusts of node i's proved set (the ball
    of r_in_i: |x_j - x_i| + switch_tol < r_in_i; or its proved ellipsoid; :func:`edge_rows`);
    a query when its start lies in the first node's trusted set (:func:`trusted_of`), every
    hop is a proved edge, and its last hop is proved into the ball the executor
    ends in (the goal's own, :func:`lyapgraph.checks.verify.prove_goal_hop`, when the goal
    node rests within switch_tol of the goal; :func:`query_rows`, :class:`LastHops`). With
    ``verify.reach_boxes`` > 0, the edges and first hops containment leaves are tried by
    reach proofs (:func:`reach_edges`, :class:`FirstHops`). Each
    node's proof is kept in ``proof_dir`` under a key of everything it depends on
    (:func:`proof_keys`), so a rerun proves only what changed; ``reuse``: further folders of
    such proofs, read only."""
    sc = scenario_of(p, scenario or graph.info.get("scenario"))
    budget = p.execution.max_steps_per_node
    rows, fresh = prove_rows(graph.nodes, graph.keys, graph.obstacles, p, Path(proof_dir),
                             progress, reuse)
    nodes = [{"id": i, "eta": n.radius, "sublevel_radius": n.sublevel_radius, **r,
              "certified": r["proved"], "proved": hop_fits(r, budget)}
             for i, (n, r) in enumerate(zip(graph.nodes, rows))]
    edges = edge_rows(graph, nodes, p.execution.switch_tol, p.verify.trust)
    reach: dict[str, Any] = {}
    first_hop = None
    if p.verify.reach_boxes:
        reach = reach_edges(graph, rows, nodes, edges, p, progress)
        first_hop = FirstHops(graph, rows, nodes, p)
    last_hops = LastHops(graph, rows, nodes, p)
    queries = query_rows(graph, sc.queries, nodes, edges, last_hops, p.planner.edge_weight,
                         p.verify.trust, first_hop)
    goal_hops = last_hops.goal_hops
    summary = {**verify_summary(nodes, edges, queries), "proved_now": fresh,
               "max_steps_per_node": budget, "goal_hops": len(goal_hops),
               "goal_hops_proved": sum(bool(h["proved"]) for h in goal_hops.values()),
               **reach}
    return VerifyResult(summary, nodes, edges, queries)


def _reach_hops(graph: ControllerGraph, rows: Any, hops: Sequence[tuple], p: Params,
                progress: Callable[[int, int], None] | None = None
                ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """:func:`lyapgraph.checks.verify.reach.prove_hops` on a graph's hops (i, lo, hi) with
    the params' settings: the target nodes' funnels, their rest points, the switching ball,
    the executor's budget, the obstacles, the verifier's width, boxes and workers; ``rows``:
    the target nodes' proof rows, indexed by node id."""
    from ..checks.verify import node_funnel
    from ..checks.verify.reach import prove_hops
    funnels = {int(i): node_funnel(graph.nodes[int(i)], p.system, p.verify.delta)
               for i, _, _ in hops}
    return prove_hops(funnels, rows, graph.equilibria, p.execution.switch_tol, hops,
                      p.execution.max_steps_per_node, graph.obstacles, p.verify.min_width,
                      p.verify.reach_boxes, p.verify.workers, progress)


def reach_edges(graph: ControllerGraph, rows: Sequence[dict[str, Any]],
                nodes: Sequence[dict[str, Any]], edges: list[dict[str, Any]], p: Params,
                progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The edges j -> i that containment leaves unproved, tried by reach
    (:func:`lyapgraph.checks.verify.reach.prove_hops`): node i's controller carries the box
    about node j's switching ball (|x - x_j| < switch_tol lies in [x_j +- switch_tol]) into
    its proved ellipsoid, or straight into its switching ball where its certificate is not
    proved, within the executor's budget (a hop that ends in node i's switching ball needs
    no proof of node j: the hop before it brought the state there). The rows get the
    proof's fields (``by: reach``, its step bound, what it proved into), in place;
    ``progress(done, total)`` follows the nodes proved into. -> the summary's reach counts:
    edges tried and proved by reach, the boxes run, the CPU seconds (one core's, summed
    over nodes) and the wall seconds."""
    tol = p.execution.switch_tol
    eq = graph.equilibria
    todo = [e for e in edges if not e["proved"]]
    hops = [(e["to"], eq[e["from"]] - tol, eq[e["from"]] + tol) for e in todo]
    t0 = time.perf_counter()
    found, spent = _reach_hops(graph, rows, hops, p, progress)
    for e, r in zip(todo, found):
        e.update(r)
    return {"edges_reach_tried": len(todo),
            "edges_reach_proved": sum(bool(r["proved"]) for r in found),
            "reach_boxes": sum(s["boxes"] for s in spent),
            "reach_seconds": sum(s["seconds"] for s in spent),
            "reach_wall_seconds": time.perf_counter() - t0}


class FirstHops:
    """The proof of a query's first hop where its start lies outside the first node's trusted
    set: node k's controller carries the start (a point: a validated run) into its proved
    ellipsoid, or its switching ball, within the executor's budget
    (:func:`lyapgraph.checks.verify.reach.prove_hops`), proved once per node and start."""

    def __init__(self, graph: ControllerGraph, rows: Sequence[dict[str, Any]],
                 nodes: Sequence[dict[str, Any]], p: Params) -> None:
        self.graph, self.rows, self.nodes, self.p = graph, rows, nodes, p
        self.hops: dict[tuple[int, tuple[float, ...]], dict[str, Any]] = {}

    def __call__(self, k: int, start: tuple[float, ...]) -> dict[str, Any]:
        if (k, start) not in self.hops:
            x = np.asarray(start, dtype=np.float64)
            (r,), _ = _reach_hops(self.graph, self.rows, [(k, x, x)], self.p)
            self.hops[(k, start)] = r
        return self.hops[(k, start)]


def trusted_of(row: dict[str, Any], trust: str) -> Trusted:
    """What a proof row (a verifier's node row) lends to a run: nothing unless proved; the
    ball of radius r_in about the node's rest point; with ``trust`` 'ellipsoid', also the
    quadratic certificate's proved ellipsoid {(x - center)' P (x - center) < g}, from which
    its proof brings every trajectory into the switching ball within the node's step bound;
    with ``trust`` 'cells', also those and the cells its basin proof proved, from each of
    which every trajectory reaches the switching ball within the same bound."""
    if not row.get("proved"):
        return Trusted(0.0)
    q = row.get("quadratic") or {}
    ell = None
    if trust in ("ellipsoid", "cells", "reach") and q.get("proved") and q.get("P") is not None:
        ell = Ellipsoid(np.asarray(q["center"], dtype=np.float64),
                        np.asarray(q["P"], dtype=np.float64), float(q["g"]))
    cells = None
    if trust == "cells" and row.get("cells") is not None:
        from ..checks.verify.cells import CellSet
        cells = CellSet.from_row(row["cells"])
    return Trusted(float(row["r_in"]), ell, cells)


def trusted_share(row: dict[str, Any], trust: str, eq: np.ndarray, pts: np.ndarray) -> float:
    """The share of ``pts`` (a grid or samples of the box) inside what ``trust`` trusts of a
    proof row (:func:`trusted_of`) about the rest point ``eq``: 0 when not proved."""
    t = trusted_of(row, trust)
    return float(np.mean(t.holds(eq, pts))) if row.get("proved") else 0.0


def edge_rows(graph: ControllerGraph, nodes: Sequence[dict[str, Any]], tol: float,
              trust: str = "ball") -> list[dict[str, Any]]:
    """One row per edge j -> i of the graph: proved when both nodes are (``nodes``: the
    verifier's node rows) and node j's switching ball, of radius ``tol`` around its rest
    point, lies in what is trusted of node i's proved set (:func:`trusted_of`: the ball of
    radius r_in_i, and with ``trust`` 'ellipsoid' the proved ellipsoid)."""
    eq = graph.equilibria
    sets = [trusted_of(r, trust) for r in nodes]

    def hop(j: int, i: int) -> bool:
        return bool(nodes[j]["proved"] and nodes[i]["proved"]
                    and sets[i].holds(eq[i], eq[j], tol)[0])

    return [{"from": j, "to": i, "proved": hop(j, i)} for j, i in graph.edges()]


class LastHops:
    """The proof of a query's last hop, into the ball the executor ends in: the node's own
    when the node's rest point is at least ``execution.switch_tol`` from the goal, else into
    the goal's ball (:func:`lyapgraph.checks.verify.prove_goal_hop`), proved once per node
    and goal and kept in :attr:`goal_hops`, keyed by (node, goal), in the order first asked."""

    def __init__(self, graph: ControllerGraph, rows: Sequence[dict[str, Any]],
                 nodes: Sequence[dict[str, Any]], p: Params) -> None:
        self.graph, self.rows, self.nodes, self.p = graph, rows, nodes, p
        self.eq = graph.equilibria
        self.goal_hops: dict[tuple[int, tuple[float, ...]], dict[str, Any]] = {}

    def __call__(self, k: int, goal: tuple[float, ...]) -> dict[str, Any]:
        from ..checks import verify
        p, tol = self.p, self.p.execution.switch_tol
        if np.linalg.norm(self.eq[k] - np.asarray(goal)) >= tol:
            # the hop before (an edge, or the first hop) ends in this node's switching ball:
            # by the node's proof, or, where reach proofs run, by the hop's own
            return {"proved": self.nodes[k]["proved"] or p.verify.reach_boxes > 0,
                    "steps": self.nodes[k]["steps"], "into": "node"}
        if (k, goal) not in self.goal_hops:
            node = self.graph.nodes[k]
            f = verify.node_funnel(node, p.system, p.verify.delta)
            r = verify.prove_goal_hop(f, self.rows[k], goal, tol, node.radius,
                                      self.graph.obstacles, p.verify, self.eq[k],
                                      p.execution.max_steps_per_node)
            fits = hop_fits(r, p.execution.max_steps_per_node)
            self.goal_hops[(k, goal)] = {**r, "proved": fits, "into": "goal"}
        return self.goal_hops[(k, goal)]


def query_rows(graph: ControllerGraph, queries: Sequence[Any], nodes: Sequence[dict[str, Any]],
               edges: Sequence[dict[str, Any]], last_hop: Callable[[int, tuple[float, ...]],
                                                                   dict[str, Any]],
               edge_weight: str, trust: str = "ball",
               first_hop: Callable[[int, tuple[float, ...]], dict[str, Any]] | None = None
               ) -> list[dict[str, Any]]:
    """One row per start of each of the scenario's ``queries``, in order: the planned path
    (``edge_weight``) and whether it is proved: its start lies in the first node's trusted
    set (:func:`trusted_of`) or ``first_hop`` (:class:`FirstHops`) proves that node brings
    it in, every hop is a proved edge and ``last_hop`` (:class:`LastHops`) proves the last;
    a start the planner finds no path from is unproved, with the planner's error."""
    proved_edges = {(e["from"], e["to"]) for e in edges if e["proved"]}
    eq = graph.equilibria
    rows = []
    for q in queries:
        for s in q.starts:
            try:
                path = plan(graph, s, q.goal, edge_weight)
            except PlanError as err:
                rows.append({"start": list(s), "goal": list(q.goal), "path": [],
                             "proved": False, "error": str(err)})
                continue
            end = last_hop(path[-1], tuple(map(float, q.goal)))
            hops = all((a, b) in proved_edges for a, b in zip(path, path[1:]))
            inside = path_proved(path[:1], s, nodes, eq, proved_edges, trust)
            first = {"proved": inside, "by": "set"} if inside or first_hop is None \
                else first_hop(path[0], tuple(map(float, s)))
            ok = bool(first["proved"]) and hops and bool(end["proved"])
            rows.append({"start": list(s), "goal": list(q.goal), "path": path, "proved": ok,
                         **({"first_hop": first} if first_hop else {}), "last_hop": end})
    return rows


def path_proved(path: Sequence[int], start: Sequence[float], nodes: Sequence[dict[str, Any]],
                equilibria: np.ndarray, proved_edges: set[tuple[int, int]],
                trust: str = "ball", trusted: Callable[[int], Any] | None = None) -> bool:
    """Whether a planned path is proved up to its last hop: its first node is proved with
    the start inside its trusted set (:func:`trusted_of`; ``trusted(i)``: node i's, where
    the caller keeps them), and every hop is a proved edge."""
    first = trusted_of(nodes[path[0]], trust) if trusted is None else trusted(path[0])
    return bool(first.holds(equilibria[path[0]], np.asarray(start, dtype=np.float64))[0]
                and all((a, b) in proved_edges for a, b in zip(path, path[1:])))


@dataclass(frozen=True)
class Share:
    """A share of the box estimated from ``samples`` uniform states, ``hits`` of them
    counted, with Hoeffding's two-sided bound at ``confidence``: the true share lies in
    [lower, upper] with at least that probability over the draw."""

    samples: int
    hits: int
    confidence: float

    @property
    def share(self) -> float:
        return self.hits / self.samples

    @property
    def half_width(self) -> float:
        return math.sqrt(math.log(2 / (1 - self.confidence)) / (2 * self.samples))

    @property
    def lower(self) -> float:
        return max(0.0, self.share - self.half_width)

    @property
    def upper(self) -> float:
        return min(1.0, self.share + self.half_width)

    def row(self) -> dict[str, Any]:
        return {"samples": self.samples, "hits": self.hits, "share": self.share,
                "lower": self.lower, "upper": self.upper, "confidence": self.confidence}


def box_shares(graph: ControllerGraph, verify: dict[str, Any], goal: Sequence[float],
               p: Params, proved_samples: int, simulated_samples: int, seed: int,
               confidence: float = 0.95,
               progress: Callable[[int, int], None] | None = None,
               first_hops: dict[tuple[int, bytes], bool] | None = None) -> dict[str, Any]:
    """The share of the box from which the graph brings the state to ``goal``:

    - proved: uniform states whose planned path (:func:`plan`) is proved as a query is
      (:func:`path_proved`, and the goal node's last hop as verify.json proved it for this
      goal), so the union of the proved sets (:func:`trusted_of`: the proved balls, and with
      ``verify.trust`` 'ellipsoid' the proved ellipsoids) from which a proved path leads to
      the goal;
    - simulated: uniform states from which the switching controller, run along its planned
      path, reaches the goal within the executor's budget, off the obstacles and inside the
      box (:func:`lyapgraph.planning.execute.reached_many`);
    - covered: uniform states inside some node's trusted set (the region R_k).

    ``verify``: verify.json's object for this build (its nodes, edges and queries rows).
    Each share comes with Hoeffding's bound at ``confidence`` (:class:`Share`);
    ``proved_not_reached`` counts the simulated states that are proved and yet not brought
    to the goal (a false proof; 0 whenever the proofs are sound).

    ``first_hops``: the first hops already proved or refused by run, (node, the state's
    bytes) -> proved, read and extended in place, so that the shares of several goals over
    the same samples run each state's first hop once (a hop's proof does not depend on the
    goal). The simulated runs are grouped by planned path, one task a path on the
    executor's workers (``audit.torch_threads`` threads each); the result does not depend on
    their number."""
    s = p.system
    g = tuple(float(v) for v in goal)
    ends = [q["last_hop"] for q in verify["queries"]
            if tuple(map(float, q["goal"])) == g and q.get("last_hop") is not None]
    end_proved = bool(ends) and all(bool(e["proved"]) for e in ends)
    nodes = verify["nodes"]
    proved_edges = {(e["from"], e["to"]) for e in verify["edges"] if e["proved"]}
    eq = graph.equilibria
    rng = np.random.default_rng(seed)
    xs = s.sample_state(rng, max(proved_samples, simulated_samples))
    paths: list[tuple[int, ...] | None] = []
    covered = 0                 # states in some trusted set, among the first proved_samples
    # the graph's digraph and each state's holders once, not at every plan
    dg = graph.digraph(p.planner.edge_weight) if graph.kind == "graph" else None
    for s0 in range(0, len(xs), 1000):
        H = graph.holds(xs[s0:s0 + 1000])
        for k, row in enumerate(H, start=s0):
            holders = np.flatnonzero(row)
            covered += len(holders) > 0 and k < proved_samples
            try:
                paths.append(tuple(plan(graph, xs[k], g, p.planner.edge_weight, dg, holders))
                             if len(holders) else None)
            except PlanError:
                paths.append(None)
        if progress is not None:
            progress(min(s0 + 1000, len(xs)), len(xs))
    trusted = functools.cache(lambda i: trusted_of(nodes[i], p.verify.trust))
    held = [end_proved and pt is not None
            and path_proved(pt, x, nodes, eq, proved_edges, p.verify.trust, trusted)
            for pt, x in zip(paths, xs)]
    by_run = 0
    if p.verify.reach_boxes:      # the rest of the proved paths: each state's own first hop
        by_run = _first_hops_by_run(graph, nodes, paths, xs[:proved_samples], held,
                                    proved_edges, end_proved, p,
                                    {} if first_hops is None else first_hops)
    proved = sum(held[:proved_samples])
    reached = np.zeros(simulated_samples, dtype=bool)
    groups: dict[tuple[int, ...], list[int]] = {}
    for k, pt in enumerate(paths[:simulated_samples]):
        if pt is not None:
            groups.setdefault(pt, []).append(k)
    workers = 1 if p.executor.kind == "serial" else p.executor.workers
    runs = run_ordered(_reached_task, [(pt, xs[idx]) for pt, idx in groups.items()], workers,
                       initializer=_reached_init,
                       initargs=(graph.nodes, g, s, p.execution, graph.obstacles,
                                 p.audit.torch_threads))
    for idx, ok in zip(groups.values(), runs):
        reached[idx] = ok
    # a proved state whose run fails would be a false proof: counted, never expected
    failed = int(sum(h and not r for h, r in zip(held[:simulated_samples], reached)))
    return {"goal": list(g), "seed": seed, "goal_hop_proved": end_proved,
            "proved_not_reached": failed, **({"proved_by_run": by_run}
                                             if p.verify.reach_boxes else {}),
            "proved": Share(proved_samples, int(proved), confidence).row(),
            "covered": Share(proved_samples, int(covered), confidence).row(),
            "simulated": Share(simulated_samples, int(reached.sum()), confidence).row()}


_REACHED: dict[str, Any] = {}


def _reached_init(nodes: Sequence[Node], goal: tuple[float, ...], system: System,
                  ex: ExecutionParams, obstacles: Sequence[Any], threads: int) -> None:
    import torch
    torch.set_num_threads(threads)
    _REACHED.update(nodes=nodes, goal=goal, system=system, ex=ex, obstacles=obstacles)


def _reached_task(task: tuple[tuple[int, ...], np.ndarray]) -> np.ndarray:
    """One planned path's simulated runs (:func:`reached_many`), in a worker."""
    from ..planning.execute import reached_many
    path, starts = task
    st = _REACHED
    return reached_many(path, st["nodes"], starts, st["goal"], st["system"], st["ex"],
                        st["obstacles"])


def _first_hops_by_run(graph: ControllerGraph, nodes: Sequence[dict[str, Any]],
                       paths: Sequence[tuple[int, ...] | None], xs: np.ndarray,
                       held: list[bool], proved_edges: set[tuple[int, int]],
                       end_proved: bool, p: Params,
                       known: dict[tuple[int, bytes], bool]) -> int:
    """The sampled states ``xs`` whose planned path is proved but for its first hop (the
    state lies outside the first node's trusted set): each state's own validated run under
    the first node's controller into its proved ellipsoid
    (:func:`lyapgraph.checks.verify.reach.prove_hops`, all states of a node in one task).
    Marks the proved ones in ``held``, in place; ``known``: (first node, the state's bytes)
    -> proved, of hops already run (read, and extended with this call's). -> how many."""
    if not end_proved:
        return 0
    todo = [k for k, pt in enumerate(paths[:len(xs)]) if pt is not None and not held[k]
            and all((a, b) in proved_edges for a, b in zip(pt, pt[1:]))]
    keys = {k: (int(paths[k][0]), xs[k].tobytes()) for k in todo}   # type: ignore[index]
    new = {keys[k]: xs[k] for k in todo if keys[k] not in known}
    if new:
        found, _ = _reach_hops(graph, nodes, [(i, x, x) for (i, _), x in new.items()], p)
        known.update(zip(new, (bool(r["proved"]) for r in found)))
    for k in todo:
        held[k] = known[keys[k]]
    return sum(held[k] for k in todo)


def hop_fits(row: dict[str, Any], budget: int) -> bool:
    """A proved hop whose step bound fits the executor's budget: the executor checks the
    switching rule before each of its ``budget`` steps, so a hop that needs at most
    ``budget - 1`` steps is always seen to arrive."""
    steps = row.get("steps")
    return bool(row.get("proved")) and steps is not None and steps < budget


BUILD_PROOFS = "build_proofs"   # where a verified build keeps its proofs, beside nodes/


def proof_keys(node_keys: Sequence[str], funnels: Sequence[Any], nodes: Sequence[Node],
               obstacles: Sequence, p: Params) -> list[str]:
    """Each node's proof key: its node key, a digest of the nets and node fields the proof
    reads (:func:`lyapgraph.checks.verify.funnel_digest`: both nets' weights, V's equilibrium, the
    radius and the switching centre), the system, the obstacles, the switching tolerance,
    the claim's inner radius, the verifier's settings and revision. A node folder whose
    files change gets a new key, so its stored proof is never reused."""
    from ..checks import verify
    # the cells' proof also reads the executor's budget (cells that need more are left out)
    from ..checks.verify import cells
    budget = (p.execution.max_steps_per_node, "cells", cells.REVISION) \
        if p.verify.trust == "cells" else ()
    return [digest(k, verify.funnel_digest(f, n.radius, n.equilibrium), p.system,
                   tuple(obstacles), p.execution.switch_tol, p.node.lyapunov.exclude_radius,
                   p.verify, verify.REVISION, *budget)
            for k, f, n in zip(node_keys, funnels, nodes)]


def proof_bar(prove: Callable[..., list[Trusted]] | None
              ) -> Callable[[Sequence[Node], Sequence[str]], list[bool]] | None:
    """A verified build's bar for warm nodes (:class:`lyapgraph.node.cache.Synthesizer`): the
    node is proved, with a step bound the executor's budget holds (None: no prover, no bar)."""
    if prove is None:
        return None
    return lambda nodes, keys: [t.radius > 0 for t in prove(nodes, keys)]


def node_prover(p: Params, obstacles: Sequence, proof_dir: Path,
                on_proof: Callable[[str, int, int], None] | None = None
                ) -> Callable[..., list[Trusted]]:
    """What a verified region trusts: nodes, keys -> what is proved of each node
    (:func:`trusted_of` under ``verify.trust``; nothing when not proved, or when its step
    bound does not fit the executor's budget), the proofs kept in ``proof_dir``. Under
    trust 'reach', each node's sampled ball (cut by the obstacles, as a 'ball' region
    trusts it): what of it is trusted is decided hop by hop (:func:`hop_prover`).
    ``on_proof('nodes', done, total)`` follows each call's proofs."""
    budget = p.execution.max_steps_per_node

    def prove(nodes: Sequence[Node], keys: Sequence[str]) -> list[Trusted]:
        if p.verify.trust == "reach":
            return [Trusted(trusted_radius(n, "ball", obstacles, p.system)) for n in nodes]
        rows, _ = prove_rows(nodes, keys, obstacles, p, proof_dir, _follow(on_proof, "nodes"))
        return [trusted_of({**r, "proved": hop_fits(r, budget)}, p.verify.trust) for r in rows]
    return prove


def _follow(on_proof: Callable[[str, int, int], None] | None, what: str
            ) -> Callable[[int, int], None] | None:
    """``progress(done, total)`` for ``on_proof(what, done, total)`` (None for None)."""
    return None if on_proof is None else lambda done, total: on_proof(what, done, total)


def hop_prover(p: Params, proof_dir: Path,
               on_proof: Callable[[str, int, int], None] | None = None) -> HopProver:
    """A verified region's hops under trust 'reach': graph, pairs (a node, an accepted node
    i) -> whether node i's controller carries the box about the node's switching ball into
    node i's switching ball within the executor's budget (into its proved ellipsoid, or
    straight into the ball where its certificate is not proved;
    :func:`lyapgraph.checks.verify.reach.prove_hops`), every pair of one call at once on
    ``verify.workers`` processes. The target nodes' proofs are kept in ``proof_dir`` (the
    verify stage reads them back). ``on_proof(what, done, total)`` follows each call's
    target proofs ('nodes') and hops ('hops')."""
    def prove(graph: ControllerGraph, pairs: Sequence[tuple[Any, int]]) -> list[bool]:
        if not pairs:
            return []
        targets = sorted({int(i) for _, i in pairs})
        rows, _ = prove_rows([graph.nodes[i] for i in targets],
                             [graph.keys[i] for i in targets], graph.obstacles, p, proof_dir,
                             _follow(on_proof, "nodes"))
        tol = p.execution.switch_tol
        hops = [(int(i), np.asarray(n.equilibrium) - tol, np.asarray(n.equilibrium) + tol)
                for n, i in pairs]
        found, _ = _reach_hops(graph, dict(zip(targets, rows)), hops, p,
                               _follow(on_proof, "hops"))
        return [bool(r["proved"]) for r in found]
    return prove


def prove_rows(nodes: Sequence[Node], node_keys: Sequence[str], obstacles: Sequence,
               p: Params, proof_dir: Path, progress: Callable[[int, int], None] | None = None,
               reuse: Sequence[Path] = ()) -> tuple[list[dict[str, Any]], int]:
    """Every node's proof row (:func:`lyapgraph.checks.verify.proof_row`, with its key): read from
    ``proof_dir`` or ``reuse`` where stored under the node's key and valid
    (:func:`lyapgraph.checks.verify.read_proof`), proved (and stored in ``proof_dir``) where not.
    -> the rows and how many were proved now."""
    from ..checks import verify
    from ..core.store import marker_kind, write_marker
    funnels = [verify.node_funnel(n, p.system, p.verify.delta) for n in nodes]
    keys = proof_keys(node_keys, funnels, nodes, obstacles, p)
    rows: list[dict[str, Any] | None] = [None] * len(nodes)
    for i, k in enumerate(keys):
        limit = p.verify.region_factor * nodes[i].radius
        for d in (Path(proof_dir), *map(Path, reuse)):
            rows[i] = verify.read_proof(d, k, limit)
            if rows[i] is not None:
                if d != Path(proof_dir):          # proof_dir holds every proof it used
                    verify.save_proof(Path(proof_dir), k, rows[i])
                break
    todo = [i for i, r in enumerate(rows) if r is None]

    def keep(j: int, r: dict[str, Any]) -> None:      # stored as it comes: a rerun resumes
        i = todo[j]
        rows[i] = {"key": keys[i], **r}
        verify.save_proof(Path(proof_dir), keys[i], rows[i])
        if marker_kind(Path(proof_dir)) is None:
            write_marker(Path(proof_dir), "proofs")

    verify.prove_nodes([funnels[i] for i in todo], [nodes[i].radius for i in todo],
                       [nodes[i].equilibrium for i in todo],
                       p.execution.switch_tol, obstacles, p.verify, progress,
                       p.node.lyapunov.exclude_radius, each=keep,
                       budget=p.execution.max_steps_per_node)
    if Path(proof_dir).is_dir() and marker_kind(Path(proof_dir)) is None:
        write_marker(Path(proof_dir), "proofs")          # travels with the proofs (dvc pull)
    return rows, len(todo)  # type: ignore[return-value]


def proof_leaves(graph: ControllerGraph, p: Params, i: int) -> dict[str, np.ndarray]:
    """The boxes of node i's two proofs (the neural band's and the quadratic's), for a
    figure: lo, hi (N, n) and the leaf kind (:data:`lyapgraph.checks.verify.OUT`, TERMINAL,
    DECREASE), keyed ``neural_*`` and ``quadratic_*`` (quadratic ones absent when it has
    no proof). One node's proofs take a second or two."""
    from ..checks import verify
    cfg, node = p.verify, graph.nodes[i]
    f = verify.node_funnel(node, p.system, cfg.delta)
    out: dict[str, np.ndarray] = {"node": np.array(i)}
    neural = verify.prove_neural(f, node.radius, graph.obstacles, cfg, keep_leaves=True,
                                 count_steps=False)
    if neural.leaves is not None:
        out.update(neural_lo=neural.leaves[0], neural_hi=neural.leaves[1],
                   neural_kind=neural.leaves[2])
    q = verify.quadratic_of(f, node.equilibrium)
    if q is not None:
        g0 = verify.quadratic_terminal(q, node.equilibrium, p.execution.switch_tol)
        if g0 > 0:
            pr = verify.prove_top(q, g0, cfg.region_factor * node.radius, graph.obstacles,
                                  cfg, keep_leaves=True, measure=False, count_steps=False)
            if pr.leaves is not None:
                out.update(quadratic_lo=pr.leaves[0], quadratic_hi=pr.leaves[1],
                           quadratic_kind=pr.leaves[2])
    return out


def verify_summary(nodes: Sequence[dict], edges: Sequence[dict], queries: Sequence[dict]
                   ) -> dict[str, Any]:
    """The counts and medians verify.json leads with."""
    secs = [r["seconds"] for r in nodes] or [0.0]
    ok = [r for r in nodes if r["proved"]]
    neural = [r for r in nodes if r["neural"]["proved"]]

    def med(xs: Sequence[float]) -> float:
        return float(np.median(xs)) if len(xs) else 0.0

    return {
        "nodes": len(nodes), "nodes_proved": len(ok),
        "nodes_certified": sum(bool(r.get("certified", r["proved"])) for r in nodes),
        "nodes_neural_proved": len(neural),
        "nodes_linked": sum(bool(r["linked"]) for r in nodes),
        "edges": len(edges), "edges_proved": sum(bool(e["proved"]) for e in edges),
        "queries": len(queries), "queries_proved": sum(bool(q["proved"]) for q in queries),
        "node_seconds_median": med(secs), "node_seconds_max": float(max(secs)),
        "boxes_median": med([r["boxes"] for r in nodes]),
        "r_in_median": med([r["r_in"] for r in ok]),
        "steps_max": max((int(r["steps"]) for r in ok), default=0),
        "r_in_neural_median": med([r["neural"]["r_in"] for r in neural]),
        "r_in_quadratic_median": med([r["quadratic"]["r_in"] for r in ok]),
        "eta_median": med([r["eta"] for r in nodes]),
        "area_ratio_median": med([r["quadratic"]["area"] / (np.pi * r["eta"] ** 2)
                                  for r in ok]),
        "claims_proved": sum((r.get("claim") or {}).get("status") == "proved" for r in nodes),
        "claims_refuted": sum((r.get("claim") or {}).get("status") == "refuted"
                              for r in nodes),
        "claims_undecided": sum((r.get("claim") or {}).get("status") == "undecided"
                                for r in nodes),
        "delta_proved_median": med([r["quadratic"]["delta_proved"] for r in ok
                                    if r["quadratic"].get("delta_proved") is not None]),
    }


def reward_matrix(nodes: Sequence[Node], n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Episode-reward curves of all nodes on one timestep grid, (n,) and (nodes, n).

    A curve is interpolated between its rollouts and NaN outside them: a node whose training
    stopped early (saturation) has no value past its last rollout, so a band over the nodes
    is a band over the nodes still training."""
    t_max = max(float(nd.curve.timesteps[-1]) for nd in nodes)
    grid = np.linspace(0.0, t_max, n)
    rows = []
    for nd in nodes:
        t, r = nd.curve.timesteps.astype(float), nd.curve.episode_reward
        ok = np.isfinite(r)
        rows.append(np.interp(grid, t[ok], r[ok], left=np.nan, right=np.nan) if ok.any()
                    else np.full(n, np.nan))
    return grid, np.array(rows)


# ------------------------------------------------------------------ the single-policy baseline

def baseline_node_params(p: Params, budget: int) -> NodeParams:
    """The node params of the single-policy baseline (``p.baseline``): the node's method with
    initial states over the whole box, episodes long enough to cross it, ``budget`` PPO steps
    and the radius search (and the Lyapunov samples) out to ``baseline.eta_ub``."""
    b = p.baseline
    if b is None:
        raise WorkflowError("params: no baseline section")
    n = p.node
    return dataclasses.replace(
        n, env=dataclasses.replace(n.env, init_radius=b.init_radius,
                                   episode_steps=b.episode_steps),
        ppo=dataclasses.replace(n.ppo, total_timesteps=int(budget), early_stop=b.early_stop),
        roa=dataclasses.replace(n.roa, eta_ub=b.eta_ub),
        lyapunov=dataclasses.replace(n.lyapunov, sample_radius=b.eta_ub + 0.2))


def baseline(p: Params, budget: int, cache_dir: Path, starts: Sequence[Sequence[float]],
             box_starts: int = 400, prove: bool = True) -> tuple[Node, dict[str, Any]]:
    """One PPO policy for ``p.baseline.goal``, trained over the whole box with ``budget``
    steps (a tree's), certified as every node is (the sampled ball, and the verifier's proof
    with ``prove``). -> the node and its metrics: the certified (and proved: what
    ``verify.trust`` trusts of the proof) share of the box,
    the share of ``box_starts`` uniform starts in the box its closed loop brings within
    switch_tol of the goal in ``baseline.max_steps`` steps, and each of ``starts`` run."""
    b = p.baseline
    assert b is not None
    cfg = baseline_node_params(p, budget)
    synth = Synthesizer(p.system, cfg, p.seed, cache_dir, p.executor)
    try:
        (node,) = synth([b.goal])
    finally:
        synth.close()
    ex = dataclasses.replace(p.execution, max_steps_per_node=b.max_steps)
    box = grid(p.system.lo, p.system.hi, p.planner.coverage_grid)

    def share(r: float) -> float:
        return float(np.mean(np.linalg.norm(box - node.equilibrium, axis=1) < r))

    rng = np.random.default_rng([p.audit.seed, 3])
    x = p.system.sample_state(rng, box_starts)
    goal = np.asarray(b.goal, dtype=np.float64)
    for _ in range(b.max_steps):
        x = p.system.step(x, node.controller(x))
    converged = np.linalg.norm(x - goal, axis=1) < p.execution.switch_tol
    runs = []
    for s in starts:
        tr = simulate([0], [node], s, b.goal, p.system, ex)
        runs.append({"start": list(map(float, s)), "reached": tr.reached,
                     "seconds": float(tr.t[-1]), "goal_error": tr.goal_error,
                     "inside_certificate": bool(np.linalg.norm(np.asarray(s)
                                                              - node.equilibrium)
                                                < node.radius)})
    metrics: dict[str, Any] = {
        "goal": list(b.goal), "budget": int(budget),
        "timesteps": int(node.curve.timesteps[-1]), "eta": node.radius,
        "sublevel_radius": node.sublevel_radius, "accepted": node.accepted,
        "offset": node.offset, "certified_share": share(node.radius),
        "sublevel_share": share(node.sublevel_radius),
        "converged_share": float(converged.mean()), "box_starts": box_starts,
        "synthesis_seconds": node.synthesis_seconds, "queries": runs,
        "reward_start": _curve_end([node], 0), "reward_end": _curve_end([node], -1)}
    if prove and node.radius > 0:
        from ..checks import verify
        t0 = time.process_time()
        # the node's funnel and step bound only: no claim, no disturbance bisection
        pr = verify.prove_node(verify.node_funnel(node, p.system, p.verify.delta), node.radius,
                               node.equilibrium, p.execution.switch_tol, (),
                               dataclasses.replace(p.verify, robustness_steps=0),
                               budget=p.execution.max_steps_per_node)
        row = verify.proof_row(pr, time.process_time() - t0)
        metrics.update(proved=row["proved"], r_in=row["r_in"],
                       proved_share=trusted_share(row, p.verify.trust, node.equilibrium, box),
                       trust=p.verify.trust, proof_seconds=row["seconds"])
    return node, metrics
