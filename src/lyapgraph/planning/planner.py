"""Trees and graphs of certified controllers: eq. pcond, Algorithm 2 (TPC), Algorithm 3 (GPC).

A :class:`ControllerGraph` is the value every build returns: the accepted nodes in order of
addition, each with the radius the planner trusts (the paper's ball, the sublevel ball or the
proved ball, shrunk so it never reaches into an obstacle; a verified region may trust the
node's proved ellipsoid beside its ball), tree parents or graph edges, and the rejected
candidates. The planner reads a node only through :class:`Funnel` (its center,
rest point, radii and acceptance): a build's nodes are :class:`lyapgraph.node.synthesis.Node`
values, the node-count sweep's are stand-ins of its own (:mod:`lyapgraph.planning.sweep`).
Positions are (n,) states; obstacles are discs in the system's drawn plane.

Our reading of the paper: a candidate must be at least rho from *every* earlier center
and every rejected point, at least alpha from every obstacle center, and (for the tree always,
for the graph after its first node) inside R_k, the union of the accepted regions. Containment is
tested at a node's closed-loop equilibrium, the point its controller actually hands over from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Protocol, Sequence

import networkx as nx
import numpy as np

from ..core.params import Obstacle, PlannerParams, Scenario, show
from ..systems import System


class Funnel(Protocol):
    """What the planner reads from a node."""

    @property
    def center(self) -> np.ndarray:
        """(n,): the point the node was synthesized for."""

    @property
    def equilibrium(self) -> np.ndarray:
        """(n,): where its closed loop rests, the centre of its balls."""

    @property
    def radius(self) -> float:
        """eta, the certified ball's radius (recorded with a rejection)."""

    @property
    def accepted(self) -> bool:
        """Whether eta > eta_lb."""

    @property
    def synthesis_seconds(self) -> float:
        """Wall seconds its synthesis took (recorded with a rejection)."""

    def region_radius(self, region: str) -> float:
        """The radius of the ball a 'ball' or 'sublevel' region trusts."""


Synth = Callable[[Sequence[Sequence[float]]], list[Funnel]]
"""centers -> their nodes, in order (synthesized or loaded from the node cache)"""
KeyOf = Callable[[Sequence[float]], str]
"""center -> the node's cache key, recorded beside each node"""


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """A proved ellipsoid {x : (x - center)' P (x - center) < level}: a node's quadratic
    certificate's funnel, which a verified region trusts beside the node's proved ball
    (``verify.trust: ellipsoid``)."""

    center: np.ndarray      # (n,)
    P: np.ndarray           # (n, n), symmetric positive definite
    level: float

    def holds(self, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(m,): whether the ball of radius ``margin`` about each row of ``pts`` lies inside:
        the P-norm of x - center plus margin * sqrt(lambda_max(P)) below sqrt(level) (the
        triangle inequality in the P-norm, since |y|_P <= sqrt(lambda_max) |y|; exact for
        margin 0)."""
        e = np.atleast_2d(np.asarray(pts, dtype=np.float64)) - self.center
        pn = np.sqrt(np.maximum(np.einsum("mi,ij,mj->m", e, self.P, e), 0.0))
        grow = margin * math.sqrt(float(np.linalg.eigvalsh(self.P)[-1])) if margin else 0.0
        return pn + grow < math.sqrt(self.level)


@dataclass(frozen=True)
class Trusted:
    """What a verified region trusts of a node: the proved ball of ``radius`` about its rest
    point (0: not proved) and, where given, a proved ellipsoid that holds that ball."""

    radius: float
    ellipsoid: Ellipsoid | None = None
    cells: Any = None          # a proved CellSet (lyapgraph.checks.verify.cells), or None

    def reach(self, eq: np.ndarray) -> float:
        """How far from ``eq`` (the node's rest point) the trusted set reaches, at most: the
        ball's radius, the ellipsoid's farthest point (its centre's distance plus its
        longest semi-axis), the proved cells' farthest corner."""
        eq = np.asarray(eq, dtype=np.float64)
        far = float(self.radius)
        if self.ellipsoid is not None:
            e = self.ellipsoid
            far = max(far, float(np.linalg.norm(eq - e.center))
                      + math.sqrt(e.level / float(np.linalg.eigvalsh(e.P)[0])))
        if self.cells is not None and self.cells.mask.any():
            lo, hi = self.cells.boxes(np.flatnonzero(self.cells.mask))
            corner = np.maximum(np.abs(lo - eq), np.abs(hi - eq))
            far = max(far, float(np.linalg.norm(corner, axis=1).max()))
        return far

    def holds(self, eq: np.ndarray, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(m,): whether the ball of radius ``margin`` about each row of ``pts`` lies in the
        ball about ``eq`` (the node's rest point), in the ellipsoid or in the cells."""
        pts = np.atleast_2d(np.asarray(pts, dtype=np.float64))
        out = np.linalg.norm(pts - np.asarray(eq, dtype=np.float64), axis=1) + margin \
            < self.radius
        if self.ellipsoid is not None:
            out |= self.ellipsoid.holds(pts, margin)
        if self.cells is not None:
            out |= self.cells.holds(pts, margin)
        return out


Prove = Callable[[Sequence[Funnel], Sequence[str]], list[Trusted]]
"""nodes and their keys -> what is proved about each (:class:`Trusted`; radius 0: nothing);
what ``region: verified`` trusts"""

HopProver = Callable[["ControllerGraph", Sequence[tuple[Funnel, int]]], list[bool]]
"""graph, pairs (a node, the id of an accepted node i) -> per pair, whether node i's controller
provably brings every state of the node's switching ball into its own switching ball within
the executor's budget (a hop the executor makes): what a verified region trusting 'reach'
asks of an edge"""


def _no_key(center: Sequence[float]) -> str:
    return ""


class PlanError(ValueError):
    """A query cannot be planned (start not covered, goal unknown, no path)."""


@dataclass(frozen=True, eq=False)
class ControllerGraph:
    """A built TPC or GPC. Node i is ``nodes[i]`` (order of addition); radii[i] is trusted."""

    kind: str                                  # 'tree' or 'graph'
    system: System
    obstacles: tuple[Obstacle, ...]
    region: str                                # 'ball', 'sublevel' or 'verified'
    nodes: list[Funnel]                        # a build's: lyapgraph.node.synthesis.Node
    parents: list[int | None]                  # tree: parent id; graph: all None
    goals: dict[tuple[float, ...], int]        # goal state -> node id
    rejected: list[dict]                       # {'center', 'radius', 'reason'}
    keys: list[str] = field(default_factory=list)   # node folder names, parallel to nodes
    info: dict = field(default_factory=dict)   # draws, coverage, build seconds
    proved: list[float] = field(default_factory=list)  # 'verified': proved radii, parallel
    ellipsoids: list[Ellipsoid | None] = field(default_factory=list)  # 'verified': proved
                                # ellipsoids, parallel to nodes (empty: none trusted)
    cells: list[Any] = field(default_factory=list)   # 'verified': proved CellSets (trust:
                                # cells), parallel to nodes (empty: none trusted)
    handover: float = 0.0       # 'verified': the switching ball's radius, which an edge's
                                # target must hold around the source's equilibrium
    hops: dict[tuple[int, int], bool] | None = None   # 'verified' under trust 'reach': each
                                # edge j -> i the balls admit, proved or not (None: edges are
                                # the balls' containments alone)
    hop_prover: "HopProver | None" = field(default=None, repr=False)  # proves new pairs

    @property
    def dim(self) -> int:
        return self.system.state_dim

    @property
    def centers(self) -> np.ndarray:
        return np.array([n.center for n in self.nodes]).reshape(-1, self.dim)

    @property
    def equilibria(self) -> np.ndarray:
        return np.array([n.equilibrium for n in self.nodes]).reshape(-1, self.dim)

    @property
    def radii(self) -> np.ndarray:
        if self.region == "verified":
            return np.asarray(self.proved, dtype=np.float64).reshape(len(self.nodes))
        return np.array([trusted_radius(n, self.region, self.obstacles, self.system)
                         for n in self.nodes])

    def holds(self, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(m, k): whether node k's trusted region (its ball, and its proved ellipsoid and
        proved cells where the graph has them) holds the ball of radius ``margin`` about
        point m."""
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, self.dim)
        d = np.linalg.norm(pts[:, None] - self.equilibria[None], axis=-1)
        out = d + margin < self.radii[None]
        for k, e in enumerate(self.ellipsoids):
            if e is not None:
                out[:, k] |= e.holds(pts, margin)
        for k, c in enumerate(self.cells):
            if c is not None:
                out[:, k] |= c.holds(pts, margin)
        return out

    def containing(self, x: Sequence[float], margin: float = 0.0) -> np.ndarray:
        """Ids of the nodes whose trusted region holds the ball of radius ``margin`` about x."""
        if not self.nodes:
            return np.zeros(0, dtype=int)
        return np.flatnonzero(self.holds(np.asarray(x, dtype=np.float64), margin)[0])

    def holding(self, node: Funnel) -> np.ndarray:
        """Ids of the nodes that can take over from ``node``: their balls hold its equilibrium
        (Algorithm 3), and for a verified region its whole switching ball."""
        return self.containing(node.equilibrium, self.handover)

    def edges(self) -> list[tuple[int, int]]:
        """Directed edges j -> i: node i can take over from node j (:meth:`holding`), and
        where the graph keeps proved hops (:attr:`hops`), only those proved (the pairs not
        yet asked are proved now, all at once, by :attr:`hop_prover`; without one they are
        not edges)."""
        if self.kind == "tree":
            return [(i, p) for i, p in enumerate(self.parents) if p is not None]
        if not self.nodes:
            return []
        h = self.holds(self.equilibria, self.handover)
        pairs = [(j, i) for j in range(len(h)) for i in range(len(h)) if i != j and h[j, i]]
        if self.hops is None:
            return pairs
        new = [e for e in pairs if e not in self.hops]
        if new:
            found = (self.hop_prover(self, [(self.nodes[j], i) for j, i in new])
                     if self.hop_prover is not None else [False] * len(new))
            self.hops.update(zip(new, map(bool, found)))
        return [e for e in pairs if self.hops[e]]

    def digraph(self, weight: str = "distance") -> nx.DiGraph:
        g = nx.DiGraph()
        g.add_nodes_from(range(len(self.nodes)))
        eq = self.equilibria
        for j, i in self.edges():
            g.add_edge(j, i, weight=float(np.linalg.norm(eq[j] - eq[i]))
                       if weight == "distance" else 1.0)
        return g


def trusted_radius(node: Funnel, region: str, obstacles: Sequence[Obstacle], system: System
                   ) -> float:
    """The region radius, shrunk so the ball never reaches into an obstacle (a disc in the
    drawn plane: the projection moves no point farther, so the ball stays off the cylinder
    over the disc when its projection does)."""
    r = node.region_radius(region)
    eq = system.project(node.equilibrium)
    for ob in obstacles:
        r = min(r, float(np.linalg.norm(eq - np.asarray(ob.center))) - ob.radius)
    return max(r, 0.0)


def candidate_ok(x: np.ndarray, centers: np.ndarray, blocked: np.ndarray, rho: float,
                 system: System, obstacles: Sequence[Obstacle]) -> bool:
    """eq. pcond without the R_k term: in the box, >= rho from every center and every rejected
    point, >= alpha (the obstacle's clearance) from every obstacle center (in the plane)."""
    if not system.in_box(x[None])[0]:
        return False
    for pts in (centers, blocked):
        if len(pts) and np.min(np.linalg.norm(pts - x, axis=1)) < rho:
            return False
    p = system.project(x)
    return all(math.dist(p, ob.center) >= ob.clearance for ob in obstacles)


def coverage(graph: ControllerGraph, n: int, rim: float = 0.0) -> float:
    """Share of the system's coverage grid over its rest set (n points per free axis; the
    paper's n x n grid over the box), outside obstacles and the ``rim`` about each, inside
    some trusted ball.

    The rim: a ball's center keeps the clearance alpha from an obstacle's center and its
    radius stops at the obstacle's edge, so a point just outside the edge is covered only by
    a center on the ray through it, which random draws at spacing rho never hit; a graph
    that must cover it stalls instead of finishing (``planner.coverage_rim``)."""
    pts = graph.system.coverage_grid(n)
    for ob in graph.obstacles:
        far = np.linalg.norm(graph.system.project(pts) - np.asarray(ob.center), axis=1)
        pts = pts[far > ob.radius + rim]
    if not graph.nodes:
        return 0.0
    return float(np.mean(np.any(graph.holds(pts), axis=1)))


@dataclass
class CandidateStream:
    """The candidate draws Algorithms 2 and 3 share: uniform in the box, filtered by eq. pcond.

    Counts what the stopping rules need: draws so far, draws in a row that found no valid
    candidate (``stall``), and nodes synthesized."""

    rng: np.random.Generator
    planner: PlannerParams
    prove: Prove | None = None      # 'verified' regions: what is proved of the nodes
    key_of: KeyOf = _no_key
    draws: int = 0
    stall: int = 0
    synthesized: int = 0

    def open(self) -> bool:
        """Budget left: fewer than max_samples draws and max_nodes syntheses so far."""
        return (self.draws < self.planner.max_samples
                and self.synthesized < self.planner.max_nodes)

    def round(self, graph: ControllerGraph, need_rk: bool, stop_on_stall: bool
              ) -> list[np.ndarray]:
        """Up to ``size`` valid candidates (the scenario kind's ``planner.tree_batch`` or
        ``graph_batch``), mutually >= rho apart, in draw order.

        ``need_rk``: each must lie in R_k (the tree always, the graph after its first node),
        with the handover's margin (a verified region's switching ball; 0 for the others);
        without it the first valid candidate ends the round. A round holding a candidate
        closes after ``round_stall`` fruitless draws in a row: R_k has no room left for
        another until the round's nodes join it. ``stop_on_stall``: an empty round also ends
        after ``stall_samples`` fruitless draws in a row (the graph's stopping rule)."""
        p = self.planner
        batch: list[np.ndarray] = []
        blocked = _blocked(graph)
        limit = self._room(graph)
        while len(batch) < limit and self.draws < p.max_samples:
            x = graph.system.sample_centre(self.rng)
            self.draws += 1
            ok = candidate_ok(x, np.vstack([graph.centers] + batch) if batch else graph.centers,
                              blocked, p.rho, graph.system, graph.obstacles)
            # inside R_k shrunk by the handover: a centre nearer its rim would rest where no
            # node holds its switching ball, be rejected and block rho about it
            if ok and (not need_rk or len(graph.containing(x, graph.handover)) > 0):
                batch.append(x[None])
                self.stall = 0
            else:
                self.stall += 1
            if not need_rk and batch:
                break
            if batch and self.stall >= p.round_stall:
                break
            if stop_on_stall and self.stall >= p.stall_samples:
                break
        return [b[0] for b in batch]

    def _room(self, graph: ControllerGraph) -> int:
        """Candidates a round may hold: the kind's batch, within the node budget."""
        p = self.planner
        size = p.tree_batch if graph.kind == "tree" else p.graph_batch
        return min(size, p.max_nodes - self.synthesized)

    def inside_round(self, graph: ControllerGraph, stall_after: int,
                     blocked: np.ndarray | None = None) -> list[np.ndarray]:
        """A round drawn inside the trusted balls at rho / 2 (:func:`_inside_balls`), for a
        verified region whose ordinary draws stalled; when it finds any, the stall count is
        set to ``stall_after`` (how close the ordinary draws then are to stalling again)."""
        candidates = _inside_balls(graph, range(len(graph.nodes)), self.planner, self.rng,
                                   self._room(graph), self.planner.rho / 2, blocked)
        if candidates:
            self.stall = stall_after
            graph.info["inside_rounds"] = graph.info.get("inside_rounds", 0) + 1
        return candidates

    def synthesize(self, graph: ControllerGraph, candidates: Sequence[np.ndarray],
                   synth: Synth) -> Iterator[tuple[Funnel, np.ndarray, Trusted]]:
        """Synthesize a round together, then yield its admissible nodes in draw order with the
        ids of the nodes that can take over from them (their possible parents) and what is
        proved of them (verified regions; else radius 0). A node with eta <= eta_lb, an
        unproved node (verified regions), or one whose equilibrium lies outside R_k is
        recorded as rejected. Lazy: a node yielded and accepted counts for the containment
        of the next."""
        nodes = synth(candidates)
        self.synthesized += len(nodes)
        trusted = proved_sets(graph, nodes, self.prove, self.key_of)
        for node, r in zip(nodes, trusted):
            if not node.accepted:
                graph.rejected.append(_rejection(node, "eta <= eta_lb"))
                continue
            if graph.region == "verified" and r.radius <= 0:
                graph.rejected.append(_rejection(node, "not proved"))
                continue
            if graph.region == "verified" and not graph.nodes \
                    and r.reach(node.equilibrium) <= self.planner.rho:
                # every later candidate must be >= rho from it and inside its trusted set
                graph.rejected.append(_rejection(node, "first node's proved set within rho"))
                continue
            holders = graph.holding(node)
            if graph.nodes and len(holders) == 0:
                graph.rejected.append(_rejection(node, "equilibrium outside R_k"))
                continue
            yield node, holders, r


NOTHING = Trusted(0.0)


def proved_sets(graph: ControllerGraph, nodes: Sequence[Funnel], prove: Prove | None,
                 key_of: KeyOf) -> list[Trusted]:
    """What is proved of the accepted nodes for a verified region (nothing for the rest),
    else nothing."""
    if graph.region != "verified":
        return [NOTHING] * len(nodes)
    if prove is None:
        raise ValueError("a verified region needs a prover")
    ok = [n for n in nodes if n.accepted]
    found = iter(prove(ok, [key_of(n.center) for n in ok]) if ok else [])
    return [next(found) if n.accepted else NOTHING for n in nodes]


def _rejection(node: Funnel, reason: str) -> dict:
    return {"center": node.center, "radius": node.radius, "reason": reason,
            "seconds": node.synthesis_seconds}


def _accept(graph: ControllerGraph, node: Funnel, parent: int | None, key_of: KeyOf,
            proved: Trusted = NOTHING) -> int:
    graph.nodes.append(node)
    graph.parents.append(parent)
    graph.keys.append(key_of(node.center))
    if graph.region == "verified":
        graph.proved.append(float(proved.radius))
        graph.ellipsoids.extend([None] * (len(graph.nodes) - 1 - len(graph.ellipsoids)))
        graph.ellipsoids.append(proved.ellipsoid)
        if proved.cells is not None or graph.cells:
            graph.cells.extend([None] * (len(graph.nodes) - 1 - len(graph.cells)))
            graph.cells.append(proved.cells)
    return len(graph.nodes) - 1


def _goal_node(graph: ControllerGraph, goal: Sequence[float], synth: Synth,
               prove: Prove | None, key_of: KeyOf) -> tuple[Funnel, Trusted]:
    """The node at a goal, with what is proved of it; PlanError when rejected or unproved."""
    (node,) = synth([goal])
    if not node.accepted:
        raise PlanError(f"the goal node at {show(list(goal))} was rejected "
                        f"(eta {node.radius:g})")
    (r,) = proved_sets(graph, [node], prove, key_of)
    if graph.region == "verified" and r.radius <= 0:
        raise PlanError(f"the goal node at {show(list(goal))} could not be proved")
    return node, r


def grow_tree(scenario: Scenario, system: System, region: str, planner: PlannerParams,
              synth: Synth, rng: np.random.Generator, key_of: KeyOf = _no_key,
              on_round: Callable[[ControllerGraph], None] | None = None,
              prove: Prove | None = None, handover: float = 0.0,
              hop_prover: HopProver | None = None) -> ControllerGraph:
    """Algorithm 2 (TPC): a tree rooted at the goal, grown until it holds the start.

    Each round draws up to ``planner.tree_batch`` candidates, synthesizes them together, then
    accepts them in draw order, each with the closest node whose region holds its equilibrium
    as parent; the outcome depends on the seed and the batch size only. The build stops as
    soon as the start is covered (later nodes of that round are dropped, though cached).
    A verified region (``prove``) trusts each node's proved ball and admits a child only
    where its parent's ball holds the child's whole switching ball (``handover``). Proved
    balls stop at the box's rim, so a root near a corner may prove a ball smaller than rho,
    where no candidate can lie in R_k and rho from the root: there a round that finds none in
    ``planner.stall_samples`` draws is followed by one drawn inside the trusted balls at
    rho / 2 (:func:`_inside_balls`, as a graph's bridge nodes are), and the ordinary draws
    resume."""
    graph = _empty("tree", scenario, system, region, handover, hop_prover)
    start = np.asarray(scenario.queries[0].starts[0])
    goal = scenario.queries[0].goal
    root, r = _goal_node(graph, goal, synth, prove, key_of)
    graph.goals[tuple(goal)] = _accept(graph, root, None, key_of, r)
    draws = CandidateStream(rng, planner, prove, key_of)
    done = len(graph.containing(start)) > 0
    verified = region == "verified"
    while not done and draws.open():
        candidates = draws.round(graph, need_rk=True, stop_on_stall=verified)
        if not candidates and verified:
            candidates = draws.inside_round(graph, stall_after=0)
        if not candidates:
            break
        for node, holders, r in draws.synthesize(graph, candidates, synth):
            if graph.hops is not None:          # only a parent the hop is proved into
                assert graph.hop_prover is not None
                ok = graph.hop_prover(graph, [(node, int(h)) for h in holders])
                holders = holders[np.asarray(ok, dtype=bool)]
                if not len(holders):
                    graph.rejected.append(_rejection(node, "no proved hop to a holder"))
                    continue
            d = np.linalg.norm(graph.equilibria[holders] - node.equilibrium, axis=1)
            _accept(graph, node, int(holders[np.argmin(d)]), key_of, r)
            if len(graph.containing(start)) > 0:
                done = True
                break
        if on_round:
            on_round(graph)
    if not done:
        raise PlanError(f"the tree did not reach the start {show(list(start))} within "
                        f"{planner.max_samples} draws / {planner.max_nodes} nodes")
    graph.info.update(draws=draws.draws, synthesized=draws.synthesized + 1,
                      coverage=coverage(graph, planner.coverage_grid, planner.coverage_rim),
                      stopped_by="start covered")
    return graph


def grow_graph(scenario: Scenario, system: System, region: str, planner: PlannerParams,
               synth: Synth, rng: np.random.Generator, key_of: KeyOf = _no_key,
               on_round: Callable[[ControllerGraph], None] | None = None,
               prove: Prove | None = None, handover: float = 0.0,
               hop_prover: HopProver | None = None) -> ControllerGraph:
    """Algorithm 3 (GPC): nodes until the box is covered, then one node per query goal, and
    bridge nodes for a query's start on an island (:func:`bridge_start`).

    Rounds as in :func:`grow_tree`; the first node needs no R_k, every later one does. The
    graph stops at full grid coverage, after ``stall_samples`` draws in a row found no valid
    candidate, or when the budget is spent. ``prove`` and ``handover``: as for
    :func:`grow_tree`. A verified region's proved balls are small beside the box's rim and
    the obstacle, so the valid candidates (in R_k, rho from every center) may be slivers
    that uniform draws over the box seldom hit, or empty where a ball is hardly larger than
    rho: there a stalled round is followed by one drawn inside the trusted balls at rho / 2
    (the rejected points blocked), as a tree's and a goal's bridge nodes are, after which the
    ordinary draws get ``planner.round_stall`` tries before the next such round; the graph
    stops when that finds none either.

    With ``planner.plateau_rounds`` > 0 the graph also stops once that many rounds in a row
    admitted nodes that covered no new grid point (rounds that admit none do not count):
    where some of the rest set lies in no node's region (states at the box's edge that
    leave it under any control), full coverage never comes, and regions that already hold
    the rest are otherwise packed with nodes rho apart that add nothing to them."""
    graph = _empty("graph", scenario, system, region, handover, hop_prover)
    draws = CandidateStream(rng, planner, prove, key_of)
    done = False
    inside = region == "verified"
    covered, flat = 0.0, 0      # coverage so far; rounds in a row whose nodes added none
    plateau = False
    while not done and draws.open():
        candidates = draws.round(graph, need_rk=len(graph.nodes) > 0, stop_on_stall=True)
        if not candidates and inside and graph.nodes:
            # the ordinary draws then get planner.round_stall tries before the next such
            # round, so the draw budget (max_samples) lasts for many of them
            candidates = draws.inside_round(
                graph, max(planner.stall_samples - planner.round_stall, 0), _blocked(graph))
        if not candidates:
            break
        before = len(graph.nodes)
        for node, _, r in draws.synthesize(graph, candidates, synth):
            _accept(graph, node, None, key_of, r)
        if on_round:
            on_round(graph)
        now = coverage(graph, planner.coverage_grid, planner.coverage_rim)
        if len(graph.nodes) > before:
            flat = flat + 1 if now <= covered else 0
        covered, done = now, now >= 1.0
        plateau = 0 < planner.plateau_rounds <= flat
        if plateau or (draws.stall >= planner.stall_samples and not inside):
            break
    graph.info.update(draws=draws.draws, synthesized=draws.synthesized, coverage=covered,
                      stopped_by=("full coverage" if covered >= 1 else "plateau" if plateau
                                  else "stall" if draws.stall >= planner.stall_samples
                                  else "budget"))
    for q in scenario.queries:
        add_goal(graph, q.goal, synth, key_of, prove, planner, rng)
    for q in scenario.queries:
        for start in q.starts:
            bridge_start(graph, start, q.goal, synth, prove, key_of, planner, rng)
    return graph


def _empty(kind: str, scenario: Scenario, system: System, region: str, handover: float,
           hop_prover: HopProver | None = None) -> ControllerGraph:
    return ControllerGraph(kind=kind, system=system, obstacles=scenario.obstacles,
                           region=region, nodes=[], parents=[], goals={}, rejected=[],
                           handover=handover if region == "verified" else 0.0,
                           hops=None if hop_prover is None else {}, hop_prover=hop_prover)


def grow(scenario: Scenario, system: System, region: str, planner: PlannerParams, synth: Synth,
         rng: np.random.Generator, key_of: KeyOf = _no_key,
         on_round: Callable[[ControllerGraph], None] | None = None,
         prove: Prove | None = None, handover: float = 0.0,
         hop_prover: HopProver | None = None) -> ControllerGraph:
    """:func:`grow_tree` or :func:`grow_graph`, by the scenario's kind; with ``hop_prover``
    (a verified region trusting 'reach'), an edge or a parent is one whose hop it proves."""
    grower = grow_tree if scenario.kind == "tree" else grow_graph
    return grower(scenario, system, region, planner, synth, rng, key_of, on_round, prove,
                  handover, hop_prover)


def add_goal(graph: ControllerGraph, goal: Sequence[float], synth: Synth,
             key_of: KeyOf = _no_key, prove: Prove | None = None,
             planner: PlannerParams | None = None, rng: np.random.Generator | None = None
             ) -> int:
    """Graph: one new node at ``goal`` (Algorithm 3, last steps); returns its id. When no
    path from the graph's core reaches the new goal, :func:`bridge_goal` adds nodes near it
    (with ``planner`` and ``rng``)."""
    g = tuple(float(v) for v in goal)
    if g in graph.goals:
        return graph.goals[g]
    node, r = _goal_node(graph, g, synth, prove, key_of)
    graph.goals[g] = _accept(graph, node, None, key_of, r)
    if planner is not None and rng is not None:
        bridge_goal(graph, graph.goals[g], synth, prove, key_of, planner, rng)
    return graph.goals[g]


def _core_reach(graph: ControllerGraph) -> set[int]:
    """The nodes reached from the graph's largest strongly connected component."""
    dg = graph.digraph()
    core = max(nx.strongly_connected_components(dg), key=len)
    return set(core) | nx.descendants(dg, next(iter(core)))


def _blocked(graph: ControllerGraph) -> np.ndarray:
    """The rejected candidates' centers (k, n): no candidate is drawn within rho of them."""
    return np.array([r["center"] for r in graph.rejected]).reshape(-1, graph.dim)


def _inside_balls(graph: ControllerGraph, pool: Sequence[int], planner: PlannerParams,
                  rng: np.random.Generator, count: int, spacing: float | None = None,
                  blocked: np.ndarray | None = None) -> list[np.ndarray]:
    """Up to ``count`` candidates, each drawn from the rest set inside the trusted ball of a
    node drawn from ``pool`` less the handover (:meth:`System.sample_centre_in`), so the
    node holds the candidate's switching ball, and at least ``spacing``
    (default rho / 2) from every center, every other candidate and every ``blocked`` point (at
    most ``planner.stall_samples`` draws)."""
    eq, r = graph.equilibria, graph.radii
    balls = [(eq[k], r[k] - graph.handover) for k in pool]
    return _draw_in(graph, balls, planner, rng, count, spacing, blocked)


def _draw_in(graph: ControllerGraph, balls: Sequence[tuple[np.ndarray, float]],
             planner: PlannerParams, rng: np.random.Generator, count: int,
             spacing: float | None = None, blocked: np.ndarray | None = None
             ) -> list[np.ndarray]:
    """Up to ``count`` candidates, each drawn from the rest set inside a ball (center,
    radius) drawn from ``balls`` (one of radius <= 0 holds none: its draw is spent), at least
    ``spacing`` (default rho / 2) from every center, every other candidate and every
    ``blocked`` point (at most ``planner.stall_samples`` draws)."""
    if not balls:
        return []
    spacing = planner.rho / 2 if spacing is None else spacing
    blocked = np.zeros((0, graph.dim)) if blocked is None else blocked
    batch: list[np.ndarray] = []
    for _ in range(planner.stall_samples):
        if len(batch) >= count:
            break
        c, radius = balls[int(rng.integers(len(balls)))]
        if radius <= 0:
            continue
        x = graph.system.sample_centre_in(rng, c, radius)
        pts = np.vstack([graph.centers] + batch)
        if candidate_ok(x, pts, blocked, spacing, graph.system, graph.obstacles):
            batch.append(x[None])
    return [b[0] for b in batch]


def bridge_goal(graph: ControllerGraph, goal: int, synth: Synth, prove: Prove | None,
                key_of: KeyOf, planner: PlannerParams, rng: np.random.Generator) -> None:
    """A goal no path from the graph's core (its largest strongly connected component)
    reaches gets bridge nodes. It happens where trusted balls are small: a verified graph's
    goal near the box's rim (its proved set must stay in the box) may hold no other node's
    switching ball, and beside an obstacle the balls shrink to its edge, so a ring of nodes
    about it may lead only away from itself. Then rounds of ``planner.graph_batch``
    candidates, each drawn in the trusted ball of a node of the goal's island (the goal and
    the nodes that lead to it, none reached from the core) and at least rho / 2 from every
    center, are synthesized (and proved, for a verified region) and admitted as ordinary
    nodes, until the core reaches the goal or ``bridge_nodes`` syntheses are spent."""
    def draw(count: int) -> list[np.ndarray]:
        reach = _core_reach(graph)
        if goal in reach:
            return []
        island = sorted((nx.ancestors(graph.digraph(), goal) | {goal}) - reach)
        return _inside_balls(graph, island, planner, rng, count)
    _bridge(graph, draw, synth, prove, key_of, planner)


def bridge_start(graph: ControllerGraph, start: Sequence[float], goal: Sequence[float],
                 synth: Synth, prove: Prove | None, key_of: KeyOf, planner: PlannerParams,
                 rng: np.random.Generator) -> None:
    """A query's start gets bridge nodes where the graph has no path from it to the goal's
    node, within one budget of ``planner.bridge_nodes`` syntheses (rounds of
    ``planner.graph_batch``, synthesized, proved for a verified region, and admitted as
    ordinary nodes).

    A start outside every trusted region first gets candidates drawn from the rest set within
    2 rho of it (2 rho > eta_ub, so every center whose largest ball could hold the start) and
    rho / 2 from every center and rejected candidate, until a node holds it. It happens at
    the box's corners: a graph that stops at its coverage of the rest set, or whose draws
    stall, may leave a corner start in no node's region. A start that lies in the graph's
    regions but from whose nodes no path leads to the goal gets candidates drawn in the
    trusted balls of its island (the nodes whose regions hold it and every node they lead
    to), as :func:`bridge_goal` gives a goal's island: it happens where an obstacle splits
    the box, with the balls on one side leading only among themselves. A start that already
    has a path draws nothing (and takes nothing from ``rng``)."""
    target = graph.goals.get(tuple(float(v) for v in goal))
    if target is None:
        return
    x = np.asarray(start, dtype=np.float64)

    def draw(count: int) -> list[np.ndarray]:
        holders = [int(h) for h in graph.containing(x)]
        if not holders:
            return _draw_in(graph, [(x, 2 * planner.rho)], planner, rng, count,
                            blocked=_blocked(graph))
        dg = graph.digraph()
        reach = set(holders).union(*(nx.descendants(dg, h) for h in holders))
        return [] if target in reach else _inside_balls(graph, sorted(reach), planner, rng,
                                                        count)
    _bridge(graph, draw, synth, prove, key_of, planner)


def _bridge(graph: ControllerGraph, draw: Callable[[int], list[np.ndarray]], synth: Synth,
            prove: Prove | None, key_of: KeyOf, planner: PlannerParams) -> None:
    """Rounds of up to ``planner.graph_batch`` bridge candidates from ``draw(count)`` (empty
    once no bridge is needed or none fits), synthesized (and proved, for a verified region)
    and admitted as ordinary nodes, until ``draw`` gives none or ``planner.bridge_nodes``
    syntheses are spent; the syntheses are counted in ``graph.info["bridge_syntheses"]``."""
    spent = 0
    while spent < planner.bridge_nodes:
        batch = draw(min(planner.graph_batch, planner.bridge_nodes - spent))
        if not batch:
            break
        nodes = synth(batch)
        spent += len(nodes)
        for node, pr in zip(nodes, proved_sets(graph, nodes, prove, key_of)):
            if node.accepted and (pr.radius > 0 or graph.region != "verified"):
                _accept(graph, node, None, key_of, pr)
            else:
                graph.rejected.append(_rejection(
                    node, "bridge node not proved" if node.accepted else "eta <= eta_lb"))
    graph.info["bridge_syntheses"] = graph.info.get("bridge_syntheses", 0) + spent


def plan(graph: ControllerGraph, start: Sequence[float], goal: Sequence[float],
         weight: str = "distance", digraph: nx.DiGraph | None = None,
         holders: np.ndarray | None = None) -> list[int]:
    """Node ids from the start's node to the goal's node.

    Tree: the closest node whose ball holds the start, then parents to the root. Graph: Dijkstra
    (networkx) from a virtual source joined to every node whose ball holds the start.
    ``digraph`` (``graph.digraph(weight)``, left unchanged) and ``holders`` (``graph.
    containing(start)``): the same, computed once by a caller that plans many starts.
    """
    s = np.asarray(start, dtype=np.float64)
    if holders is None:
        holders = graph.containing(s)
    if len(holders) == 0:
        raise PlanError(f"start {show(list(s))} is outside the covered region R_k")
    g = tuple(float(v) for v in goal)
    if g not in graph.goals:
        raise PlanError(f"goal {show(list(g))} has no node (add one with add_goal)")
    target = graph.goals[g]
    if graph.kind == "tree":
        d = np.linalg.norm(graph.equilibria[holders] - s, axis=1)
        path = [int(holders[np.argmin(d)])]
        while graph.parents[path[-1]] is not None:
            path.append(int(graph.parents[path[-1]]))
        if path[-1] != target:
            raise PlanError("the tree's root is not this goal")
        return path
    dg = graph.digraph(weight) if digraph is None else digraph
    eq = graph.equilibria
    for i in holders:
        dg.add_edge("start", int(i), weight=float(np.linalg.norm(eq[i] - s))
                    if weight == "distance" else 1.0)
    try:
        return [int(v) for v in nx.dijkstra_path(dg, "start", target)[1:]]
    except nx.NetworkXNoPath:
        raise PlanError(f"no path from start {show(list(s))} to goal "
                        f"{show(list(g))}") from None
    finally:
        dg.remove_node("start")          # a caller's digraph is left as it was passed
