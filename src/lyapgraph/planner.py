"""Trees and graphs of certified controllers: eq. pcond, Algorithm 2 (TPC), Algorithm 3 (GPC).

A :class:`ControllerGraph` is the value every build returns: the accepted nodes in order of
addition, each with the radius the planner trusts (the paper's ball or the sublevel ball, shrunk so
it never reaches into an obstacle), tree parents or graph edges, and the rejected candidates.

Reading of the paper (DESIGN.md): a candidate must be at least rho from *every* earlier center
and every rejected point, at least alpha from every obstacle center, and (for the tree always,
for the graph after its first node) inside R_k, the union of the accepted regions. Containment is
tested at a node's closed-loop equilibrium, the point its controller actually hands over from.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import networkx as nx
import numpy as np

from .node import Node
from .params import Obstacle, PlannerParams, Scenario

Synth = Callable[[Sequence[Sequence[float]]], list[Node]]


class PlanError(ValueError):
    """A query cannot be planned (start not covered, goal unknown, no path)."""


@dataclass(frozen=True, eq=False)
class ControllerGraph:
    """A built TPC or GPC. Node i is ``nodes[i]`` (order of addition); radii[i] is trusted."""

    kind: str                                  # 'tree' or 'graph'
    bound: float
    obstacles: tuple[Obstacle, ...]
    region: str                                # 'ball' or 'sublevel'
    nodes: list[Node]
    parents: list[int | None]                  # tree: parent id; graph: all None
    goals: dict[tuple[float, float], int]      # goal point -> node id
    rejected: list[dict]                       # {'center', 'radius', 'reason'}
    keys: list[str] = field(default_factory=list)   # node folder names, parallel to nodes
    info: dict = field(default_factory=dict)   # draws, coverage, build seconds

    @property
    def centers(self) -> np.ndarray:
        return np.array([n.center for n in self.nodes]).reshape(-1, 2)

    @property
    def equilibria(self) -> np.ndarray:
        return np.array([n.equilibrium for n in self.nodes]).reshape(-1, 2)

    @property
    def radii(self) -> np.ndarray:
        return np.array([trusted_radius(n, self.region, self.obstacles) for n in self.nodes])

    def containing(self, x: Sequence[float]) -> np.ndarray:
        """Ids of the nodes whose trusted ball holds x."""
        if not self.nodes:
            return np.zeros(0, dtype=int)
        d = np.linalg.norm(self.equilibria - np.asarray(x), axis=1)
        return np.flatnonzero(d < self.radii)

    def edges(self) -> list[tuple[int, int]]:
        """Directed edges j -> i: node j's equilibrium lies in node i's ball (Algorithm 3)."""
        if self.kind == "tree":
            return [(i, p) for i, p in enumerate(self.parents) if p is not None]
        eq, r = self.equilibria, self.radii
        d = np.linalg.norm(eq[:, None] - eq[None], axis=-1)
        return [(j, i) for j in range(len(eq)) for i in range(len(eq))
                if i != j and d[j, i] < r[i]]

    def digraph(self, weight: str = "distance") -> nx.DiGraph:
        g = nx.DiGraph()
        g.add_nodes_from(range(len(self.nodes)))
        eq = self.equilibria
        for j, i in self.edges():
            g.add_edge(j, i, weight=float(np.linalg.norm(eq[j] - eq[i]))
                       if weight == "distance" else 1.0)
        return g


def synthesis_seconds(node: Node) -> float:
    """Wall seconds the node's synthesis took when it was computed (kept in node.json)."""
    return float(sum(v for k, v in node.seconds.items() if k != "lyapunov_fits"))


def trusted_radius(node: Node, region: str, obstacles: Sequence[Obstacle]) -> float:
    """The region radius, shrunk so the ball never reaches into an obstacle."""
    r = node.region_radius(region)
    for ob in obstacles:
        r = min(r, float(np.linalg.norm(node.equilibrium - np.asarray(ob.center))) - ob.radius)
    return max(r, 0.0)


def candidate_ok(x: np.ndarray, centers: np.ndarray, blocked: np.ndarray, rho: float,
                 bound: float, obstacles: Sequence[Obstacle]) -> bool:
    """eq. pcond without the R_k term: in the box, >= rho from every center and every rejected
    point, >= alpha (the obstacle's clearance) from every obstacle center."""
    if np.any(np.abs(x) > bound):
        return False
    for pts in (centers, blocked):
        if len(pts) and np.min(np.linalg.norm(pts - x, axis=1)) < rho:
            return False
    return all(math.dist(x, ob.center) >= ob.clearance for ob in obstacles)


def coverage(ctrl: ControllerGraph, n: int) -> float:
    """Share of an n x n grid over the box, outside obstacles, inside some trusted ball."""
    g = np.linspace(-ctrl.bound, ctrl.bound, n)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    for ob in ctrl.obstacles:
        pts = pts[np.linalg.norm(pts - np.asarray(ob.center), axis=1) > ob.radius]
    if not ctrl.nodes:
        return 0.0
    d = np.linalg.norm(pts[:, None] - ctrl.equilibria[None], axis=-1)
    return float(np.mean(np.any(d < ctrl.radii[None], axis=1)))


def grow(scenario: Scenario, bound: float, region: str, planner: PlannerParams, synth: Synth,
         rng: np.random.Generator, key_of: Callable[[Sequence[float]], str] = lambda c: "",
         on_round: Callable[[ControllerGraph], None] | None = None) -> ControllerGraph:
    """Algorithm 2 (scenario.kind 'tree') or 3 ('graph'), with synthesis in batches.

    Each round draws up to ``planner.batch`` valid candidates (mutually >= rho apart), synthesizes
    them together, then accepts them in draw order; the outcome depends on the seed and the batch
    size only. A tree stops as soon as its start is covered (later nodes of that round are
    dropped, though cached); a graph stops at full grid coverage or after ``stall_samples``
    draws in a row found no valid candidate, then adds one node per query goal.
    """
    t0 = time.perf_counter()
    tree = scenario.kind == "tree"
    ctrl = ControllerGraph(scenario.kind, bound, scenario.obstacles, region, [], [], {}, [])
    start = np.asarray(scenario.queries[0].starts[0]) if tree else None

    def accept(node: Node, parent: int | None) -> None:
        ctrl.nodes.append(node)
        ctrl.parents.append(parent)
        ctrl.keys.append(key_of(node.center))

    if tree:
        goal = scenario.queries[0].goal
        (root,) = synth([goal])
        if not root.accepted:
            raise PlanError(f"the goal node at {list(goal)} was rejected (eta {root.radius})")
        accept(root, None)
        ctrl.goals[tuple(goal)] = 0
    draws = stall = synthesized = 0
    done = tree and len(ctrl.containing(start)) > 0
    while not done and draws < planner.max_samples and synthesized < planner.max_nodes:
        batch: list[np.ndarray] = []
        blocked = np.array([r["center"] for r in ctrl.rejected]).reshape(-1, 2)
        limit = min(planner.batch, planner.max_nodes - synthesized)
        while len(batch) < limit and draws < planner.max_samples:
            x = rng.uniform(-bound, bound, size=2)
            draws += 1
            need_rk = tree or len(ctrl.nodes) > 0
            ok = candidate_ok(x, np.vstack([ctrl.centers] + batch) if batch else ctrl.centers,
                              blocked, planner.rho, bound, scenario.obstacles)
            if ok and (not need_rk or len(ctrl.containing(x)) > 0):
                batch.append(x[None])
                stall = 0
            else:
                stall += 1
            if not need_rk and batch:
                break   # the graph's first node: nothing to hand over to yet
            if not tree and stall >= planner.stall_samples:
                break
        if not batch:
            break
        nodes = synth([b[0] for b in batch])
        synthesized += len(nodes)
        for x, node in zip(batch, nodes):
            if not node.accepted:
                ctrl.rejected.append({"center": node.center, "radius": node.radius,
                                      "reason": "eta <= eta_lb",
                                      "seconds": synthesis_seconds(node)})
                continue
            holders = ctrl.containing(node.equilibrium)
            if ctrl.nodes and len(holders) == 0:
                ctrl.rejected.append({"center": node.center, "radius": node.radius,
                                      "reason": "equilibrium outside R_k",
                                      "seconds": synthesis_seconds(node)})
                continue
            parent = None
            if tree:   # the closest node whose ball holds the new node (Algorithm 2)
                d = np.linalg.norm(ctrl.equilibria[holders] - node.equilibrium, axis=1)
                parent = int(holders[np.argmin(d)])
            accept(node, parent)
            if tree and len(ctrl.containing(start)) > 0:
                done = True
                break
        if on_round:
            on_round(ctrl)
        if not tree and coverage(ctrl, planner.coverage_grid) >= 1.0:
            done = True
        if not tree and stall >= planner.stall_samples:
            break
    if tree and not done:
        raise PlanError(f"the tree did not reach the start {list(start)} within "
                        f"{planner.max_samples} draws / {planner.max_nodes} nodes")
    covered = coverage(ctrl, planner.coverage_grid)
    ctrl.info.update(draws=draws, synthesized=synthesized + (1 if tree else 0),
                     coverage=covered,
                     stopped_by=("start covered" if tree else
                                 "full coverage" if covered >= 1
                                 else "stall" if stall >= planner.stall_samples else "budget"))
    if not tree:
        for q in scenario.queries:
            add_goal(ctrl, q.goal, synth, key_of)
    ctrl.info["build_seconds"] = time.perf_counter() - t0
    return ctrl


def add_goal(ctrl: ControllerGraph, goal: Sequence[float], synth: Synth,
             key_of: Callable[[Sequence[float]], str] = lambda c: "") -> int:
    """Graph: one new node at ``goal`` (Algorithm 3, last steps); returns its id."""
    g = (float(goal[0]), float(goal[1]))
    if g in ctrl.goals:
        return ctrl.goals[g]
    (node,) = synth([g])
    if not node.accepted:
        raise PlanError(f"the goal node at {list(g)} was rejected (eta {node.radius})")
    ctrl.nodes.append(node)
    ctrl.parents.append(None)
    ctrl.keys.append(key_of(node.center))
    ctrl.goals[g] = len(ctrl.nodes) - 1
    return ctrl.goals[g]


def plan(ctrl: ControllerGraph, start: Sequence[float], goal: Sequence[float],
         weight: str = "distance") -> list[int]:
    """Node ids from the start's node to the goal's node.

    Tree: the closest node whose ball holds the start, then parents to the root. Graph: Dijkstra
    (networkx) from a virtual source joined to every node whose ball holds the start.
    """
    s = np.asarray(start, dtype=np.float64)
    holders = ctrl.containing(s)
    if len(holders) == 0:
        raise PlanError(f"start {list(s)} is outside the covered region R_k")
    g = (float(goal[0]), float(goal[1]))
    if g not in ctrl.goals:
        raise PlanError(f"goal {list(g)} has no node (add one with add_goal)")
    target = ctrl.goals[g]
    if ctrl.kind == "tree":
        d = np.linalg.norm(ctrl.equilibria[holders] - s, axis=1)
        path = [int(holders[np.argmin(d)])]
        while ctrl.parents[path[-1]] is not None:
            path.append(int(ctrl.parents[path[-1]]))
        if path[-1] != target:
            raise PlanError("the tree's root is not this goal")
        return path
    dg = ctrl.digraph(weight)
    eq = ctrl.equilibria
    for i in holders:
        dg.add_edge("start", int(i), weight=float(np.linalg.norm(eq[i] - s))
                    if weight == "distance" else 1.0)
    try:
        return [int(v) for v in nx.dijkstra_path(dg, "start", target)[1:]]
    except nx.NetworkXNoPath:
        raise PlanError(f"no path from start {list(s)} to goal {list(g)}") from None
