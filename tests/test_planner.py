"""Candidate rule, parents, edges, Dijkstra and growth on hand-made nodes (no training)."""

import dataclasses

import numpy as np
import pytest

from conftest import SYSTEM
from lyapgraph.planning.execute import simulate
from lyapgraph.core.params import Obstacle, Query, Scenario
from lyapgraph.planning.planner import (ControllerGraph, Ellipsoid, PlanError, Trusted, add_goal,
                                        candidate_ok, coverage, grow, plan, trusted_radius)

OB = Obstacle((2.0, 0.0), 1.0, 2.5)


def graph_of(nodes, kind="graph", parents=None, goals=None, obstacles=()):
    return ControllerGraph(kind=kind, system=SYSTEM, obstacles=tuple(obstacles), region="ball",
                           nodes=list(nodes), parents=parents or [None] * len(nodes),
                           goals=goals or {}, rejected=[],
                           keys=["k%d" % i for i in range(len(nodes))])


def test_candidate_rule():
    centers = np.array([[0.0, 0.0], [2.0, 2.0]])
    blocked = np.array([[-3.0, -3.0]])
    ok = lambda x, obs=(): candidate_ok(np.array(x), centers, blocked, 1.1, SYSTEM, obs)  # noqa
    assert ok([1.2, 0.0])
    assert not ok([1.0, 0.0])            # within rho of a center (for ALL, not exists)
    assert not ok([-3.5, -3.0])          # within rho of a rejected point
    assert not ok([5.1, 0.0])            # outside the box
    assert not ok([4.0, -0.5], [OB])     # within the clearance alpha of the obstacle
    assert ok([4.6, -0.5], [OB])


def test_edges_are_directed_by_radius(make_node):
    big, small = make_node([0, 0], radius=2.0), make_node([1.5, 0], radius=1.0)
    g = graph_of([big, small])
    assert g.edges() == [(1, 0)]   # small's center lies in big's ball, not the reverse


def test_dijkstra_prefers_the_shorter_chain(make_node):
    # 0 -> 1 -> 3 is shorter than 0 -> 2 -> 3 in distance; both exist.
    n = [make_node([0, 0], 1.6), make_node([1.5, 0], 1.6), make_node([0, 1.5], 1.6),
         make_node([3.0, 0], 1.6)]
    n[2] = make_node([0.0, 1.5], 1.6)
    g = graph_of(n, goals={(3.0, 0.0): 3})
    assert plan(g, [-0.5, 0.0], [3.0, 0.0]) == [0, 1, 3]
    assert plan(g, [3.0, 0.2], [3.0, 0.0]) == [3]
    with pytest.raises(PlanError, match="outside the covered region"):
        plan(g, [-4.0, -4.0], [3.0, 0.0])
    with pytest.raises(PlanError, match="has no node"):
        plan(g, [0.0, 0.0], [1.0, 1.0])
    lonely = graph_of(n + [make_node([-4, -4], 1.2)], goals={(3.0, 0.0): 3})
    with pytest.raises(PlanError, match="no path"):
        plan(lonely, [-4.0, -4.0], [3.0, 0.0])


def test_tree_path_follows_parents(make_node):
    n = [make_node([0, 0], 1.6), make_node([1.4, 0], 1.6), make_node([2.8, 0], 1.6)]
    t = graph_of(n, "tree", parents=[None, 0, 1], goals={(0.0, 0.0): 0})
    assert plan(t, [3.5, 0.0], [0.0, 0.0]) == [2, 1, 0]
    assert t.edges() == [(1, 0), (2, 1)]


def test_obstacle_shrinks_regions(make_node):
    n = make_node([4.6, 0.0], radius=2.0)
    assert trusted_radius(n, "ball", [OB], SYSTEM) == pytest.approx(1.6)
    assert trusted_radius(n, "ball", [], SYSTEM) == 2.0


def fake_synth(make_node, radius=1.8, reject=lambda c: False):
    calls = []

    def synth(centers):
        calls.append([tuple(map(float, c)) for c in centers])
        return [make_node(c, radius=0.5 if reject(c) else radius, accepted=not reject(c))
                for c in centers]
    synth.calls = calls
    return synth


def synth_calls(graph):
    return graph.info["calls"]


def tree_scenario(obstacles=()):
    return Scenario("t", "tree", 1, tuple(obstacles), (Query((4.0, 4.0), ((-4.0, -4.0),)),))


@pytest.mark.parametrize("obstacles", [(), (OB,)])
def test_tree_growth_invariants(make_node, tiny, obstacles):
    planner = dataclasses.replace(tiny.planner, max_nodes=200, max_samples=20000)
    graph = grow(tree_scenario(obstacles), SYSTEM, "ball", planner, fake_synth(make_node),
                np.random.default_rng(0))
    c, eq, r = graph.centers, graph.equilibria, graph.radii
    d = np.linalg.norm(c[:, None] - c[None], axis=-1) + 1e9 * np.eye(len(c))
    assert d.min() >= planner.rho
    for i, p in enumerate(graph.parents):
        if p is not None:
            assert p < i and np.linalg.norm(eq[i] - eq[p]) < r[p]
            holders = graph.containing(eq[i])
            holders = holders[holders < i]
            assert p == holders[np.argmin(np.linalg.norm(eq[holders] - eq[i], axis=1))]
    for ob in obstacles:
        assert np.all(np.linalg.norm(c - ob.center, axis=1) >= ob.clearance)
    path = plan(graph, [-4.0, -4.0], [4.0, 4.0])
    assert path[-1] == 0 and len(graph.containing([-4.0, -4.0])) > 0
    # the start got covered by the last node added: the tree stops right there
    assert len(graph_of(graph.nodes[:-1]).containing([-4.0, -4.0])) == 0


def test_tree_growth_is_deterministic_and_blocks_rejected(make_node, tiny):
    planner = dataclasses.replace(tiny.planner, max_nodes=200, max_samples=20000)
    reject = lambda c: c[0] > 2.5 and c[1] < 2.0  # noqa: E731
    sa = fake_synth(make_node, reject=reject)
    a = grow(tree_scenario(), SYSTEM, "ball", planner, sa, np.random.default_rng(3))
    a.info["calls"] = sa.calls
    b = grow(tree_scenario(), SYSTEM, "ball", planner, fake_synth(make_node, reject=reject),
             np.random.default_rng(3))
    np.testing.assert_array_equal(a.centers, b.centers)
    assert a.rejected and all(not reject(c) for c in a.centers.tolist())
    # no node is ever placed within rho of a point that was rejected before it
    order = {tuple(c): i for i, c in enumerate(sum(synth_calls(a), []))}
    for r in a.rejected:
        t_rej = order[tuple(r["center"].tolist())]
        for c in a.centers.tolist():
            if order.get(tuple(c), -1) > t_rej:
                assert np.linalg.norm(np.array(c) - r["center"]) >= planner.rho


def test_graph_covers_the_box_and_adds_goals(make_node, tiny):
    planner = dataclasses.replace(tiny.planner, max_nodes=300, max_samples=50000,
                                  stall_samples=3000, coverage_grid=41, graph_batch=3)
    sc = Scenario("g", "graph", 3, (), (Query((4.0, 4.0), ((-4.0, -4.0),)),))
    synth = fake_synth(make_node)
    g = grow(sc, SYSTEM, "ball", planner, synth, np.random.default_rng(0))
    assert coverage(g, 41) == 1.0
    assert len(synth.calls[0]) == 1 and max(len(c) for c in synth.calls) == 3
    n = len(g.nodes)
    assert g.goals == {(4.0, 4.0): n - 1}
    assert add_goal(g, (4.0, 4.0), synth) == n - 1          # an existing goal costs nothing
    new = add_goal(g, (-0.75, -1.0), synth)                 # a new goal costs one node
    assert new == n and len(g.nodes) == n + 1
    for start in ([-4.0, -4.0], [-3.5, 2.25], [4.5, -3.0]):
        path = plan(g, start, (-0.75, -1.0))
        assert path[-1] == new
        tr = simulate(path, g.nodes, start, (-0.75, -1.0), tiny.system, tiny.execution)
        assert tr.reached and tr.goal_error < tiny.execution.switch_tol
        assert list(dict.fromkeys(tr.active.tolist())) == path
    # a caller planning many starts passes the digraph and the holders it computed once:
    # the same paths for both weights, and the digraph it passed is left as it was
    pts = np.random.default_rng(1).uniform(-5, 5, (60, 2))
    H = g.holds(pts)
    for weight in ("distance", "hops"):
        dg = g.digraph(weight)
        edges = sorted(dg.edges(data="weight"))
        for x, row in zip(pts, H):
            if row.any():
                assert plan(g, x, (-0.75, -1.0), weight, dg, np.flatnonzero(row)) \
                    == plan(g, x, (-0.75, -1.0), weight)
        assert sorted(dg.edges(data="weight")) == edges and "start" not in dg


def test_simulation_detects_collisions(make_node, tiny):
    # a straight hop through the obstacle: the execution reports it
    n = [make_node([0.0, 0.0], 3.0), make_node([4.0, 0.0], 5.0)]
    ex = dataclasses.replace(tiny.execution, max_steps_per_node=3000)
    tr = simulate([0, 1], n, [0.0, 0.0], [4.0, 0.0], tiny.system, ex, [OB])
    assert tr.collided and tr.reached
    clear = simulate([0, 1], n, [0.0, 0.0], [4.0, 0.0], tiny.system, ex, ())
    assert not clear.collided


def fake_prover(radius=lambda c: 1.3):
    calls = []

    def prove(nodes, keys):
        calls.append(list(keys))
        return [Trusted(float(radius(n.center))) for n in nodes]
    prove.calls = calls
    return prove


def test_a_verified_tree_trusts_the_proved_balls_and_rejects_unproved_nodes(make_node, tiny):
    planner = dataclasses.replace(tiny.planner, max_nodes=200, max_samples=20000)
    unproved = lambda c: c[0] < -1 and c[1] > 0                      # noqa: E731
    prove = fake_prover(lambda c: 0.0 if unproved(c) else 1.3 + 0.1 * np.tanh(c[0]))
    key_of = lambda c: "%.6f,%.6f" % tuple(c)                         # noqa: E731
    tol = 0.05
    g = grow(tree_scenario(), SYSTEM, "verified", planner, fake_synth(make_node),
             np.random.default_rng(0), key_of, prove=prove, handover=tol)
    assert g.region == "verified" and g.handover == tol
    np.testing.assert_allclose(g.radii, [1.3 + 0.1 * np.tanh(c[0]) for c in g.centers])
    assert set(g.keys) <= {k for call in prove.calls for k in call}    # proved by key
    assert not any(unproved(c) for c in g.centers)
    assert any(r["reason"] == "not proved" for r in g.rejected)
    eq, r = g.equilibria, g.radii
    for i, p in enumerate(g.parents):       # the parent's proved ball holds the switching ball
        if p is not None:
            assert np.linalg.norm(eq[i] - eq[p]) + tol < r[p]
    # the same draws with the sampled ball: a different, ball-trusting tree; no proofs asked
    calls = len(prove.calls)
    b = grow(tree_scenario(), SYSTEM, "ball", planner, fake_synth(make_node),
             np.random.default_rng(0), key_of, prove=prove, handover=tol)
    assert len(prove.calls) == calls and b.handover == 0.0 and np.all(b.radii == 1.8)


def test_a_verified_graph_needs_the_switching_ball_inside_for_an_edge(make_node):
    nodes = [make_node([0, 0], 2.0), make_node([1.0, 0], 2.0)]
    g = ControllerGraph("graph", SYSTEM, (), "verified", nodes, [None, None], {}, [],
                        ["a", "b"], proved=[1.02, 0.99], handover=0.01)
    assert g.edges() == [(1, 0)]          # 1.0 + 0.01 < 1.02, but not < 0.99
    with pytest.raises(PlanError, match="could not be proved"):
        add_goal(g, (3.0, 3.0), lambda cs: [make_node(c, 2.0) for c in cs],
                 prove=fake_prover(lambda c: 0.0))


def test_a_verified_graph_does_not_start_from_a_ball_too_small_to_grow(make_node, tiny):
    """A first node whose proved ball is within rho admits no candidate (each must be >= rho
    from it and inside its ball): it is rejected and the next draw starts the graph."""
    planner = dataclasses.replace(tiny.planner, max_nodes=60, max_samples=20000,
                                  stall_samples=500, coverage_grid=21)
    sc = Scenario("g", "graph", 3, (), (Query((1.0, 1.0), ((-1.0, -1.0),)),))
    seen = []

    def small_first(c):                  # the first node proved gets a small ball
        seen.append(c)
        return 0.5 if len(seen) == 1 else 1.6
    g = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(0),
             prove=fake_prover(small_first), handover=0.01)
    first = [r for r in g.rejected if r["reason"] == "first node's proved set within rho"]
    assert first and g.radii[0] == 1.6 and len(g.nodes) > 5


def test_a_verified_goal_at_the_rim_is_bridged_into_the_graph(make_node, tiny):
    """Proved balls stop at the box's edge, so a goal near a corner has a ball that holds no
    node's switching ball: an island. Bridge nodes drawn in the island's balls, rho / 2 from
    every center, join it to the graph's core; without bridges there is no path."""
    from lyapgraph.planning.planner import bridge_goal
    planner = dataclasses.replace(tiny.planner, rho=1.1, graph_batch=2, stall_samples=2000)

    def island_graph():
        nodes = [make_node([0.0, 0.0], 2.0), make_node([1.2, 0.0], 2.0),
                 make_node([2.9, 0.0], 2.0)]
        return ControllerGraph("graph", SYSTEM, (), "verified", nodes, [None] * 3,
                               {(2.9, 0.0): 2}, [], ["a", "b", "g"], proved=[1.6, 1.6, 0.9],
                               handover=0.01)
    cut = island_graph()
    with pytest.raises(PlanError, match="no path"):
        plan(cut, (0.0, 0.0), (2.9, 0.0))
    g = island_graph()
    bridge_goal(g, 2, fake_synth(make_node), fake_prover(lambda c: 1.6),
                lambda c: "%.6f,%.6f" % tuple(c), planner, np.random.default_rng(0))
    assert 0 < g.info["bridge_syntheses"] <= planner.bridge_nodes
    path = plan(g, (0.0, 0.0), (2.9, 0.0))
    assert path[-1] == 2 and len(path) >= 3
    for c in g.centers[3:]:           # inside the island's ball, rho / 2 from every center
        assert np.linalg.norm(c - [2.9, 0.0]) < 0.9


def test_a_start_on_an_island_is_bridged_to_its_goal(make_node, tiny):
    """Two nodes past the reach of the goal's balls hold the start and lead only to each
    other (as the balls on the far side of an obstacle may): no path. Bridge nodes drawn in
    the start's island, rho / 2 from every center, join it to the goal; a start that already
    has a path draws nothing, not even from the generator."""
    from lyapgraph.planning.planner import bridge_start
    planner = dataclasses.replace(tiny.planner, rho=1.1, graph_batch=2, stall_samples=2000)
    nodes = [make_node([0.0, 0.0], 2.0), make_node([1.2, 0.0], 2.0),
             make_node([3.6, 0.0], 1.5), make_node([4.4, 0.8], 1.5)]
    g = graph_of(nodes, goals={(1.2, 0.0): 1})
    with pytest.raises(PlanError, match="no path"):
        plan(g, (4.0, 0.0), (1.2, 0.0))
    key = lambda c: "%.6f,%.6f" % tuple(c)                                  # noqa: E731
    rng = np.random.default_rng(0)
    before = rng.bit_generator.state
    bridge_start(g, (0.5, 0.0), (1.2, 0.0), fake_synth(make_node), None, key, planner, rng)
    assert len(g.nodes) == 4 and rng.bit_generator.state == before
    bridge_start(g, (4.0, 0.0), (1.2, 0.0), fake_synth(make_node), None, key, planner, rng)
    assert 0 < g.info["bridge_syntheses"] <= planner.bridge_nodes
    path = plan(g, (4.0, 0.0), (1.2, 0.0))
    assert path[-1] == 1 and any(i >= 4 for i in path)
    for c in g.centers[4:]:           # inside the island's balls, rho / 2 from every center
        assert min(np.linalg.norm(c - [3.6, 0.0]) - 1.5, np.linalg.norm(c - [4.4, 0.8]) - 1.5) < 0
        others = np.delete(g.centers, np.flatnonzero((g.centers == c).all(1)), axis=0)
        assert np.linalg.norm(others - c, axis=1).min() >= planner.rho / 2


def test_a_round_closes_when_its_region_is_full(make_node, tiny):
    """A round of 50 around one node of radius 1.8 (rho 1.1): few candidates fit, and the round
    closes after round_stall fruitless draws instead of spending the draw budget."""
    from lyapgraph.planning.planner import CandidateStream
    planner = dataclasses.replace(tiny.planner, rho=1.1, tree_batch=50, round_stall=200,
                                  max_samples=50000, max_nodes=100)
    g = graph_of([make_node([0, 0], radius=1.8)], "tree", parents=[None])
    stream = CandidateStream(np.random.default_rng(0), planner)
    got = stream.round(g, need_rk=True, stop_on_stall=False)
    assert 1 <= len(got) < 12          # the ball's area holds no more points rho apart
    assert stream.stall == 200 and stream.draws < 5000
    pts = np.array(got)
    assert np.all(np.linalg.norm(pts, axis=1) < 1.8)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + 10 * np.eye(len(pts))
    assert d.min() >= 1.1 and np.all(np.linalg.norm(pts, axis=1) >= 1.1)
    # the next round starts afresh: its first valid draw resets the count
    g2 = graph_of([make_node([0, 0], radius=1.8), make_node([3.0, 0], radius=1.8)], "tree",
                  parents=[None, 0])
    assert stream.round(g2, need_rk=True, stop_on_stall=False)


def test_the_last_hop_ends_at_the_requested_goal(make_node, tiny):
    """A goal node resting within switch_tol of the goal: the run ends within switch_tol of
    the goal itself; one resting farther: it ends at the node's rest point, as every hop."""
    tol = tiny.execution.switch_tol
    near = make_node([1.0, 1.0], equilibrium=[1.0 + 0.4 * tol, 1.0])
    tr = simulate([0], [near], [0.0, 0.5], [1.0, 1.0], tiny.system, tiny.execution)
    assert tr.reached and tr.goal_error < tol
    assert np.linalg.norm(tr.x[-2] - [1.0, 1.0]) >= tol       # it stopped as it entered
    far = make_node([1.0, 1.0], equilibrium=[1.0 + 3 * tol, 1.0])
    tr = simulate([0], [far], [0.0, 0.5], [1.0, 1.0], tiny.system, tiny.execution)
    assert tr.reached and np.linalg.norm(tr.x[-1] - far.equilibrium) < tol
    assert tr.goal_error > 2 * tol


def test_the_coverage_rim_leaves_out_the_ring_about_an_obstacle(make_node):
    ob = Obstacle((0.0, 0.0), 1.0, 2.5)
    nodes = [make_node([3.5, 0.0], radius=2.4)]
    g = ControllerGraph("graph", SYSTEM, (ob,), "ball", nodes, [None], {}, [])
    full, rim = coverage(g, 101), coverage(g, 101, rim=0.5)
    # the grid points the rim drops are the ones between r and r + 0.5 about the obstacle
    pts = np.stack(np.meshgrid(*[np.linspace(-5, 5, 101)] * 2), -1).reshape(-1, 2)
    d = np.linalg.norm(pts, axis=1)
    ball = np.linalg.norm(pts - g.equilibria[0], axis=1) < g.radii[0]
    assert full == pytest.approx(ball[d > 1.0].mean())
    assert rim == pytest.approx(ball[d > 1.5].mean())


def test_a_verified_tree_rooted_at_the_rim_grows_from_inside_its_small_ball(make_node, tiny):
    """The paper's goal [4, 4] proves a ball of radius 1 at most (it stops at the box's
    edge): smaller than rho, so no candidate lies in R_k and rho from the root. A round that
    stalls is followed by one drawn inside the trusted balls at rho / 2, and the ordinary
    draws resume; without that the tree cannot start."""
    rim = lambda c: max(min(1.6, 5.0 - max(abs(c[0]), abs(c[1])) - 0.07), 0.0)   # noqa: E731
    sc = Scenario("t", "tree", 1, (), (Query((4.0, 4.0), ((-4.0, -4.0),)),))
    planner = dataclasses.replace(tiny.planner, rho=1.3, max_nodes=80, max_samples=20000,
                                  stall_samples=2000, tree_batch=4)
    g = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(1),
             prove=fake_prover(rim), handover=0.01)
    assert g.radii[0] < planner.rho and len(g.containing(np.array([-4.0, -4.0]))) > 0
    eq, r = g.equilibria, g.radii
    near = [i for i in range(1, len(g.nodes))
            if np.min(np.linalg.norm(eq[:i] - eq[i], axis=1)) < planner.rho]
    assert near and len(near) < len(g.nodes) - 1     # some nodes from inside, most ordinary
    for i, p in enumerate(g.parents):
        if p is not None:
            assert np.linalg.norm(eq[i] - eq[p]) + 0.01 < r[p]
    again = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node),
                 np.random.default_rng(1), prove=fake_prover(rim), handover=0.01)
    np.testing.assert_array_equal(again.centers, g.centers)       # the seed decides


def test_a_verified_graph_finds_the_slivers_uniform_draws_miss(make_node, tiny):
    """Beside the rim and the obstacle the proved balls are small, so the valid candidates
    (in R_k, rho from every center) are slivers or none: after a stalled round the graph
    draws inside the trusted balls at rho / 2, and grows on out of the pocket where uniform
    draws stopped."""
    rim = lambda c: max(min(1.6, 5.0 - max(abs(c[0]), abs(c[1])) - 0.07,   # noqa: E731
                            float(np.linalg.norm(np.asarray(c) - [2.0, 0.0])) - 1.0), 0.0)
    ob = Obstacle((2.0, 0.0), 1.0, 2.5)
    sc = Scenario("g", "graph", 4, (ob,), (Query((4.0, 4.0), ((-4.0, -4.0),)),))
    planner = dataclasses.replace(tiny.planner, rho=1.3, max_nodes=120, max_samples=50000,
                                  stall_samples=300, coverage_grid=21, graph_batch=2,
                                  bridge_nodes=0)
    g = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(4),
             prove=fake_prover(rim), handover=0.01)
    assert g.info.get("inside_rounds", 0) > 0
    eq, centers = g.equilibria, g.centers
    grown = [i for i in range(1, len(g.nodes)) if i not in g.goals.values()]
    for i in grown:                     # in R_k, at least rho / 2 from every earlier center
        assert np.min(np.linalg.norm(centers[:i] - centers[i], axis=1)) >= planner.rho / 2
        assert np.any(np.linalg.norm(eq[:i] - eq[i], axis=1) < g.radii[:i])
    assert g.info["coverage"] > 0.6 and len(g.containing(np.array([-4.0, -4.0]))) > 0


# ---------------------------------------------------------------- trusted ellipsoids

def _ellipse(center, axes, angle=0.0):
    """The ellipse of semi-axes ``axes`` turned by ``angle``, as an Ellipsoid of level 1."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    return Ellipsoid(np.asarray(center, dtype=float), R @ np.diag(1 / np.square(axes)) @ R.T,
                     1.0)


def test_an_ellipsoid_holds_a_ball_only_when_every_sampled_point_of_it_is_inside():
    """Margin 0 is the P-norm test itself; with a margin, every point of each held ball
    (its rim sampled at 256 angles) lies inside, and the held balls are those the triangle
    inequality in the P-norm admits (|x - c|_P + margin sqrt(lambda_max(P)) < sqrt(level))."""
    rng = np.random.default_rng(4)
    A = rng.normal(size=(2, 2))
    e = Ellipsoid(np.array([0.5, -0.2]), A @ A.T + 0.3 * np.eye(2), 2.0)
    pts = e.center + rng.uniform(-4, 4, (6000, 2))

    def inside(x):
        d = x - e.center
        return np.einsum("mi,ij,mj->m", d, e.P, d) < e.level
    np.testing.assert_array_equal(e.holds(pts), inside(pts))
    th = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    for margin in (0.05, 0.3):
        held = e.holds(pts, margin)
        assert 50 < held.sum() < inside(pts).sum()
        ring = margin * np.stack([np.cos(th), np.sin(th)], 1)
        for x in pts[held]:
            assert inside(x + ring).all()
        lmax = np.linalg.eigvalsh(e.P)[-1]          # the bound's own rule, as an oracle
        d = pts - e.center
        pn = np.sqrt(np.einsum("mi,ij,mj->m", d, e.P, d))
        np.testing.assert_array_equal(held, pn + margin * np.sqrt(lmax) < np.sqrt(e.level))


def test_a_trusted_sets_reach_bounds_its_farthest_point():
    """The reach against the farthest of 4096 points on the ellipse's rim (off-centre by
    0.1), and a ball's reach its radius: a first node whose proved ellipse reaches past rho
    is not refused for a ball within it."""
    e = _ellipse([0.1, 0.0], [2.0, 0.5], angle=0.7)
    t = Trusted(0.4, e)
    th = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    w, v = np.linalg.eigh(e.P)
    rim = e.center + (v @ (np.sqrt(e.level / w)[:, None] * np.stack([np.cos(th),
                                                                      np.sin(th)]))).T
    far = np.linalg.norm(rim, axis=1).max()
    assert far <= t.reach(np.zeros(2)) <= far + 0.1 + 1e-9
    assert Trusted(0.4).reach(np.zeros(2)) == 0.4


def test_a_first_node_whose_proved_ellipse_reaches_past_rho_starts_the_graph(make_node, tiny):
    planner = dataclasses.replace(tiny.planner, max_nodes=30, max_samples=5000,
                                  stall_samples=300, coverage_grid=21)
    sc = Scenario("g", "graph", 3, (), (Query((1.0, 1.0), ((-1.0, -1.0),)),))

    def prover(ellipse):
        return lambda nodes, keys: [Trusted(0.5, _ellipse(n.equilibrium, [2.5, 1.5])
                                            if ellipse else None) for n in nodes]
    g = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(0),
             prove=prover(True), handover=0.01)
    reason = "first node's proved set within rho"
    assert not [r for r in g.rejected if r["reason"] == reason] and len(g.nodes) > 3
    b = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(0),
             prove=prover(False), handover=0.01)
    assert [r for r in b.rejected if r["reason"] == reason]


def test_a_trusted_set_is_its_ball_or_its_ellipsoid():
    e = _ellipse([0.0, 0.0], [2.0, 0.5])
    t = Trusted(1.0, e)
    pts = np.array([[0.9, 0.0], [1.5, 0.0], [0.0, 0.9], [0.0, 1.1], [2.1, 0.0]])
    np.testing.assert_array_equal(t.holds(np.zeros(2), pts), [True, True, True, False, False])
    np.testing.assert_array_equal(Trusted(1.0).holds(np.zeros(2), pts),
                                  [True, False, True, False, False])
    assert not Trusted(0.0).holds(np.zeros(2), np.zeros((1, 2)))[0]


def test_a_verified_graph_trusting_ellipsoids_gets_the_edges_and_starts_they_hold(make_node):
    """Node 0's proved ball (0.6) holds neither node 1's switching ball nor the start at
    [-1.3, 0]; its proved ellipse, long along x1, holds both. Without the ellipse the graph
    has no edge, plans no path and covers only the balls."""
    nodes = [make_node([0, 0], 2.0), make_node([1.2, 0], 2.0)]

    def graph(ells):
        return ControllerGraph("graph", SYSTEM, (), "verified", nodes, [None, None],
                               {(0.0, 0.0): 0}, [], ["a", "b"], proved=[0.6, 0.6],
                               ellipsoids=ells, handover=0.01)
    ball, ell = graph([]), graph([_ellipse([0.0, 0.0], [1.5, 0.4]), None])
    assert ball.edges() == [] and ell.edges() == [(1, 0)]
    assert list(ell.containing([-1.3, 0.0])) == [0] and len(ball.containing([-1.3, 0.0])) == 0
    assert plan(ell, [1.7, 0.0], [0.0, 0.0]) == [1, 0]
    with pytest.raises(PlanError):
        plan(ball, [1.7, 0.0], [0.0, 0.0])
    assert list(ell.containing([1.48, 0.0], margin=0.01)) == [1]    # margin counts
    xs = np.linspace(-5, 5, 2001)                     # the union of the three on a grid
    X, Y = np.meshgrid(xs, xs)
    union = (X ** 2 + Y ** 2 < 0.36) | ((X - 1.2) ** 2 + Y ** 2 < 0.36) \
        | ((X / 1.5) ** 2 + (Y / 0.4) ** 2 < 1)
    assert coverage(ball, 301) == pytest.approx(2 * np.pi * 0.36 / 100, abs=0.002)
    assert coverage(ell, 301) == pytest.approx(union.mean(), abs=0.002)


def test_a_verified_tree_grows_through_its_proved_ellipses(make_node, tiny):
    """Each node is proved a ball of 0.9 (below rho's reach from a centre) and an ellipse
    long along x1: every parent's trusted set holds its child's switching ball, some hops are
    held by the ellipse alone, and the tree reaches its start with fewer nodes than the same
    draws trusting the balls."""
    planner = dataclasses.replace(tiny.planner, max_nodes=200, max_samples=20000)
    key_of = lambda c: "%.6f,%.6f" % tuple(c)                         # noqa: E731
    tol = 0.05

    def prover(with_ellipse):
        def prove(nodes, keys):
            return [Trusted(0.9, _ellipse(n.equilibrium, [2.2, 1.0]) if with_ellipse
                            else None) for n in nodes]
        return prove
    sc = Scenario("t", "tree", 1, (), (Query((4.0, 0.0), ((-4.0, 0.0),)),))
    g = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(0),
             key_of, prove=prover(True), handover=tol)
    assert len(g.ellipsoids) == len(g.nodes) and all(e is not None for e in g.ellipsoids)
    eq = g.equilibria
    by_ellipse = 0
    for i, p in enumerate(g.parents):
        if p is None:
            continue
        assert Trusted(g.proved[p], g.ellipsoids[p]).holds(eq[p], eq[i], tol)[0]
        by_ellipse += not np.linalg.norm(eq[i] - eq[p]) + tol < g.proved[p]
    assert by_ellipse > 0 and len(g.containing([-4.0, 0.0])) > 0
    b = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(0),
             key_of, prove=prover(False), handover=tol)
    assert b.ellipsoids == [None] * len(b.nodes)
    assert len(b.containing([-4.0, 0.0])) > 0 and len(g.nodes) < len(b.nodes)   # 69 vs 121


def test_a_verified_graph_draws_where_a_node_can_hold_the_switching_ball(make_node, tiny):
    """A candidate drawn inside R_k but within the handover of its rim would be rejected once
    synthesized (no trusted set holds its switching ball), and its rejection blocks rho about
    it: a stall where the graph had room. So a verified graph draws inside R_k shrunk by the
    handover: with rest points at their centres, no node is rejected for its equilibrium
    (drawn inside R_k itself: 16 such rejections beside 65 nodes)."""
    planner = dataclasses.replace(tiny.planner, max_nodes=80, max_samples=20000,
                                  stall_samples=500, coverage_grid=21)
    sc = Scenario("g", "graph", 3, (), (Query((1.0, 1.0), ((-1.0, -1.0),)),))
    g = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(0),
             prove=fake_prover(lambda c: 1.6), handover=0.3)
    assert len(g.nodes) > 5
    assert not [r for r in g.rejected if r["reason"] == "equilibrium outside R_k"]


def _hop_prover(refused):
    """A stand-in for the reach proofs: every hop into node i is proved unless the source's
    centre is refused (``refused(source centre, i)``); the pairs asked are kept."""
    asked = []

    def prove(graph, pairs):
        asked.append([(tuple(np.round(n.center, 6)), int(i)) for n, i in pairs])
        return [not refused(n.center, int(i)) for n, i in pairs]
    prove.asked = asked
    return prove


def test_a_graph_of_proved_hops_keeps_only_the_proved_edges_and_asks_each_pair_once(make_node,
                                                                                  tiny):
    """Under trust 'reach' a verified graph's edges are the balls' containments whose hop the
    prover proves: each pair asked once (the results kept in ``hops``), a refused pair never
    an edge, a start planned over proved hops only; the same draws as a ball graph (its
    sampled balls are what the planner trusts)."""
    planner = dataclasses.replace(tiny.planner, max_nodes=60, max_samples=20000,
                                  stall_samples=2000, coverage_grid=21, graph_batch=3)
    sc = Scenario("g", "graph", 3, (), (Query((4.0, 4.0), ((-4.0, -4.0),)),))
    refused = lambda c, i: c[0] < -2 and i % 2 == 1                  # noqa: E731
    hp = _hop_prover(refused)
    prove = fake_prover(lambda c: 1.8)               # what node_prover lends: the ball
    g = grow(sc, SYSTEM, "verified", planner, fake_synth(make_node), np.random.default_rng(0),
             prove=prove, handover=0.05, hop_prover=hp)
    edges = g.edges()
    plain = dataclasses.replace(g, hops=None, hop_prover=None).edges()
    assert set(edges) < set(plain)                   # some containments are refused hops
    assert set(edges) == {(j, i) for j, i in plain if not refused(g.centers[j], i)}
    asked = [p for call in hp.asked for p in call]
    assert len(asked) == len(set(asked)) == len(g.hops)          # each pair once
    assert set(g.hops) == set(plain) and sorted(e for e, ok in g.hops.items() if ok) \
        == sorted(edges)
    n_calls = len(hp.asked)
    g.edges()
    assert len(hp.asked) == n_calls                  # nothing new: nothing asked
    assert len(g.nodes) > 10
    import networkx as nx
    linked = sorted(nx.ancestors(g.digraph(), g.goals[(4.0, 4.0)]))   # nodes with a path
    far = linked[int(np.argmax(np.linalg.norm(g.centers[linked] - [4.0, 4.0], axis=1)))]
    path = plan(g, g.equilibria[far], [4.0, 4.0])
    assert len(path) > 2 and all(e in set(edges) for e in zip(path, path[1:]))
    # a graph with hops but no prover: pairs not asked are not edges
    bare = dataclasses.replace(g, hops={}, hop_prover=None)
    assert bare.edges() == []


def test_a_tree_of_proved_hops_takes_a_parent_only_through_a_proved_hop(make_node, tiny):
    """A tree child whose holders' hops are all refused is rejected ('no proved hop to a
    holder'); every parent is a holder whose hop was proved."""
    planner = dataclasses.replace(tiny.planner, max_nodes=200, max_samples=20000)
    refused = lambda c, i: i == 0 and c[0] < 3.2                    # noqa: E731
    hp = _hop_prover(refused)
    g = grow(tree_scenario(), SYSTEM, "verified", planner, fake_synth(make_node),
             np.random.default_rng(0), prove=fake_prover(lambda c: 1.8), handover=0.05,
             hop_prover=hp)
    for i, p in enumerate(g.parents):
        if p is not None:
            assert not refused(g.centers[i], p)
    asked = {p for call in hp.asked for p in call}
    for r in g.rejected:
        if r["reason"] == "no proved hop to a holder":
            assert all(refused(np.array(c), i) for c, i in asked
                       if np.allclose(c, r["center"]))
    assert any(r["reason"] == "no proved hop to a holder" for r in g.rejected)


def test_a_graph_stops_once_its_rounds_add_no_coverage(make_node, tiny):
    """Nodes in the top-right quadrant are rejected, so the grid points near its corner lie in
    no admissible ball and full coverage never comes. Without a plateau rule the graph packs
    the covered box with nodes until its draws stall; with ``plateau_rounds`` it stops after
    that many rounds in a row whose nodes covered nothing new: the same draws up to there, so
    its nodes are the first of the other graph's. A ball graph's later rounds may still add a
    little (small balls fill the gaps between big ones), which is why the paper's params keep
    the rule off."""
    quadrant = lambda c: c[0] > 2.5 and c[1] > 2.5                  # noqa: E731
    planner = dataclasses.replace(tiny.planner, max_nodes=300, max_samples=50000,
                                  stall_samples=3000, coverage_grid=41, graph_batch=3)
    sc = Scenario("g", "graph", 3, (), ())
    runs = {}
    for rounds in (0, 2):
        seen = []
        g = grow(sc, SYSTEM, "ball", dataclasses.replace(planner, plateau_rounds=rounds),
                 fake_synth(make_node, reject=quadrant), np.random.default_rng(0),
                 on_round=lambda g: seen.append((len(g.nodes), coverage(g, 41))))
        runs[rounds] = g, seen
    (full, seen_full), (flat, seen) = runs[0], runs[2]
    assert full.info["stopped_by"] == "stall" and flat.info["stopped_by"] == "plateau"
    assert coverage(full, 41) < 1.0
    assert len(flat.nodes) < len(full.nodes)
    np.testing.assert_array_equal(flat.centers, full.centers[:len(flat.nodes)])
    assert seen == seen_full[:len(seen)]
    grew = [c for (n, c), (m, _) in zip(seen[1:], seen) if n > m]   # rounds that admitted
    assert grew[-1] == grew[-2] == grew[-3] and grew[-3] > grew[-4]   # the last two added none
    assert coverage(full, 41) - 0.02 < coverage(flat, 41) <= coverage(full, 41)


def test_a_start_outside_every_region_gets_a_node_near_it(make_node, tiny):
    """A corner start in no node's ball: candidates are drawn within 2 rho of it (rho / 2
    from every center and rejected point) until a node holds it, and then joined to the
    goal as an island start is; a rejected candidate blocks its neighbourhood."""
    from lyapgraph.planning.planner import bridge_start
    planner = dataclasses.replace(tiny.planner, rho=1.1, graph_batch=1, stall_samples=2000,
                                  bridge_nodes=8)
    nodes = [make_node([0.0, 0.0], 3.0), make_node([1.5, 0.0], 3.0)]
    g = graph_of(nodes, goals={(0.0, 0.0): 0})
    start = (3.6, 3.2)
    with pytest.raises(PlanError, match="outside the covered region"):
        plan(g, start, (0.0, 0.0))
    first = []

    def reject_first(c):                  # the first candidate fails; later ones do not
        first.append(tuple(c)) if not first else None
        return tuple(c) == first[0]
    key = lambda c: "%.6f,%.6f" % tuple(c)                                  # noqa: E731
    bridge_start(g, start, (0.0, 0.0), fake_synth(make_node, radius=2.0, reject=reject_first),
                 None, key, planner, np.random.default_rng(0))
    path = plan(g, start, (0.0, 0.0))
    assert path[-1] == 0 and path[0] >= 2
    assert 1 < g.info["bridge_syntheses"] <= planner.bridge_nodes
    assert len(g.rejected) == 1
    new = g.centers[2:]
    assert (np.linalg.norm(new - start, axis=1) < 2 * planner.rho).any()
    assert (np.linalg.norm(new - g.rejected[0]["center"], axis=1) >= planner.rho / 2).all()
