"""The box's shares a graph brings to a goal (lyapgraph share) on hand-made nodes: the batched
switching controller against the one-start simulation, the proved share against the area of
the proved balls, and Hoeffding's bound against its formula."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import SYSTEM, fake_node
from lyapgraph.core.params import ExecutionParams, Obstacle
from lyapgraph.kit.workflows import Share, box_shares
from lyapgraph.planning.execute import reached_many, simulate
from lyapgraph.planning.planner import ControllerGraph, PlanError, plan

EXE = ExecutionParams(switch_tol=0.01, max_steps_per_node=800)


def graph_of(nodes, goals, obstacles=()):
    return ControllerGraph(kind="graph", system=SYSTEM, obstacles=tuple(obstacles),
                           region="ball", nodes=list(nodes), parents=[None] * len(nodes),
                           goals=goals, rejected=[], keys=["k%d" % i for i in range(len(nodes))])


def three():
    """Three nodes in a row, the goal's at [2, 0]: every ball holds its neighbour's centre."""
    nodes = [fake_node([-2.0, 0.0], 2.5), fake_node([0.0, 0.0], 2.5),
             fake_node([2.0, 0.0], 2.5)]
    return graph_of(nodes, {(2.0, 0.0): 2})


@pytest.mark.parametrize("obstacles", [(), (Obstacle((0.0, 1.5), 0.4, 2.0),)])
def test_the_batched_run_reaches_what_one_start_at_a_time_reaches(obstacles):
    g = graph_of(three().nodes, {(2.0, 0.0): 2}, obstacles)
    rng = np.random.default_rng(0)
    starts = rng.uniform(-4.5, 4.5, (120, 2))
    paths = {}
    for s in starts:
        try:
            paths[tuple(s)] = tuple(plan(g, s, (2.0, 0.0)))
        except PlanError:            # outside every ball, or no path past the disc
            pass
    starts = np.array(list(paths))
    for path in set(paths.values()):
        group = np.array([s for s in starts if paths[tuple(s)] == path])
        got = reached_many(path, g.nodes, group, (2.0, 0.0), SYSTEM, EXE, g.obstacles)
        want = []
        for s in group:
            tr = simulate(path, g.nodes, s, (2.0, 0.0), SYSTEM, EXE, g.obstacles)
            want.append(tr.reached and not tr.collided and bool(SYSTEM.in_box(tr.x).all()))
        np.testing.assert_array_equal(got, want)
    assert len(set(paths.values())) >= 2


def test_a_short_budget_fails_the_runs_it_cuts():
    g = three()
    s = np.array([[-3.5, 0.5], [-1.9, 0.05]])
    ok = reached_many((0, 1, 2), g.nodes, s, (2.0, 0.0), SYSTEM, EXE)
    short = reached_many((0, 1, 2), g.nodes, s, (2.0, 0.0), SYSTEM,
                         ExecutionParams(switch_tol=0.01, max_steps_per_node=3))
    assert ok.all() and not short[0]


def test_the_proved_share_is_the_area_of_the_proved_balls_on_proved_paths(params):
    """Three balls of radius 1.2 at x1 = -1, 0, 1, the goal's the last, each proved whole
    (r_in = 1.2), the hops 1 -> 2 proved and 0 -> 1 not: from a state in ball 1 or 2 the
    planned path enters the nearer of them (the triangle inequality), so the proved set is
    the union of balls 1 and 2 (two discs at distance 1 less their lens), against the box's
    100; with the goal's last hop unproved, nothing is proved."""
    r, d = 1.2, 1.0
    g = graph_of([fake_node([-1.0, 0.0], r), fake_node([0.0, 0.0], r),
                  fake_node([1.0, 0.0], r)], {(1.0, 0.0): 2})
    nodes = [{"proved": True, "r_in": r}] * 3
    edges = [{"from": a, "to": b, "proved": (a, b) != (0, 1)} for a, b in g.edges()]
    verify = {"nodes": nodes, "edges": edges,
              "queries": [{"goal": [1.0, 0.0], "last_hop": {"proved": True}}]}
    out = box_shares(g, verify, (1.0, 0.0), params, 40000, 400, seed=3)
    lens = 2 * r * r * math.acos(d / (2 * r)) - d / 2 * math.sqrt(4 * r * r - d * d)
    want = (2 * math.pi * r * r - lens) / 100
    pr = out["proved"]
    assert pr["lower"] <= want <= pr["upper"], (pr, want)
    xs = np.linspace(-2.5, 2.5, 1001)                 # the three balls' union on a grid
    X, Y = np.meshgrid(xs, xs)
    inside = sum((X - c) ** 2 + Y ** 2 < r * r for c in (-1.0, 0.0, 1.0)) > 0
    covered = inside.mean() * 25 / 100
    assert out["covered"]["lower"] <= covered <= out["covered"]["upper"]
    assert out["goal_hop_proved"]
    assert 0 < out["simulated"]["share"] <= out["covered"]["upper"]
    assert out["proved_not_reached"] == 0             # the balls hold, as the audit finds
    unproved_end = dict(verify, queries=[{"goal": [1.0, 0.0], "last_hop": {"proved": False}}])
    assert box_shares(g, unproved_end, (1.0, 0.0), params, 2000, 10, seed=3)[
        "proved"]["hits"] == 0


def test_hoeffdings_bound():
    s = Share(10000, 2500, 0.95)
    assert s.share == 0.25
    assert s.half_width == pytest.approx(math.sqrt(math.log(40) / 20000))
    assert s.lower == pytest.approx(0.25 - s.half_width) and Share(10, 0, 0.95).lower == 0.0


def test_the_proved_share_trusts_the_proved_ellipse_only_under_verify_trust_ellipsoid(params):
    """One node, the goal's, proved a ball of 0.5 and the ellipse of semi-axes 2 and 1:
    under ``verify.trust: ellipsoid`` the proved share is the ellipse's area (2 pi / 100),
    under 'ball' the ball's (pi / 16 / 100) on the same graph and samples; an unproved
    quadratic part lends nothing."""
    import dataclasses
    from lyapgraph.kit.workflows import path_proved, trusted_of
    from lyapgraph.planning.planner import Ellipsoid
    P = np.diag([0.25, 1.0])
    g = ControllerGraph(kind="graph", system=SYSTEM, obstacles=(), region="verified",
                        nodes=[fake_node([0.0, 0.0], 2.5)], parents=[None],
                        goals={(0.0, 0.0): 0}, rejected=[], keys=["k0"], proved=[0.5],
                        ellipsoids=[Ellipsoid(np.zeros(2), P, 1.0)], handover=0.01)
    row = {"proved": True, "r_in": 0.5,
           "quadratic": {"proved": True, "center": [0.0, 0.0], "P": P.tolist(), "g": 1.0}}
    verify = {"nodes": [row], "edges": [],
              "queries": [{"goal": [0.0, 0.0], "last_hop": {"proved": True}}]}

    def share(trust):
        p = dataclasses.replace(params, verify=dataclasses.replace(params.verify, trust=trust))
        return box_shares(g, verify, (0.0, 0.0), p, 40000, 10, seed=5)["proved"]
    ell, ball = share("ellipsoid"), share("ball")
    assert ell["lower"] <= 2 * math.pi / 100 <= ell["upper"], ell
    assert ball["lower"] <= math.pi / 16 / 100 <= ball["upper"], ball
    t = trusted_of(row, "ellipsoid")
    assert t.radius == 0.5 and t.ellipsoid is not None and trusted_of(row, "ball").ellipsoid \
        is None
    assert path_proved([0], [1.9, 0.0], [row], g.equilibria, set(), "ellipsoid")
    assert not path_proved([0], [1.9, 0.0], [row], g.equilibria, set(), "ball")
    unq = dict(row, quadratic=dict(row["quadratic"], proved=False))
    assert trusted_of(unq, "ellipsoid").ellipsoid is None
    assert trusted_of(dict(row, proved=False), "ellipsoid").radius == 0.0


def test_an_edge_is_proved_when_the_switching_ball_lies_in_the_targets_proved_ellipse():
    """Node 1 rests 1.2 from node 0, outside node 0's proved ball (0.6) but inside its
    proved ellipse (semi-axes 1.5 and 0.4): the edge 1 -> 0 is proved under 'ellipsoid' and
    not under 'ball'; with node 1 unproved it is not proved at all."""
    from lyapgraph.kit.workflows import edge_rows
    from lyapgraph.planning.planner import Ellipsoid
    P = np.diag([1 / 1.5 ** 2, 1 / 0.4 ** 2])
    e = Ellipsoid(np.zeros(2), P, 1.0)
    g = ControllerGraph(kind="graph", system=SYSTEM, obstacles=(), region="verified",
                        nodes=[fake_node([0.0, 0.0], 2.5), fake_node([1.2, 0.0], 2.5)],
                        parents=[None, None], goals={}, rejected=[], keys=["a", "b"],
                        proved=[0.6, 0.6], ellipsoids=[e, None], handover=0.01)
    q = {"proved": True, "center": [0.0, 0.0], "P": P.tolist(), "g": 1.0}
    rows = [{"proved": True, "r_in": 0.6, "quadratic": q},
            {"proved": True, "r_in": 0.6, "quadratic": dict(q, center=[1.2, 0.0])}]
    assert g.edges() == [(1, 0)]
    assert edge_rows(g, rows, 0.01, "ellipsoid") == [{"from": 1, "to": 0, "proved": True}]
    assert edge_rows(g, rows, 0.01, "ball") == [{"from": 1, "to": 0, "proved": False}]
    assert edge_rows(g, rows, 0.35, "ellipsoid")[0]["proved"] is False   # the margin counts
    rows[1] = dict(rows[1], proved=False)
    assert edge_rows(g, rows, 0.01, "ellipsoid")[0]["proved"] is False


def test_the_single_policys_proved_share_is_the_area_of_what_is_trusted():
    """The baseline's proved share (:func:`trusted_share`) on a 401 x 401 grid of the box:
    the inscribed ball's area under 'ball', the ellipse's (semi-axes 3 and 1, holding the
    ball of 0.8) under 'ellipsoid', nothing when not proved."""
    from lyapgraph.kit.workflows import trusted_share
    xs = np.linspace(-5, 5, 401)
    box = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2)
    eq = np.array([1.0, 0.5])
    row = {"proved": True, "r_in": 0.8,
           "quadratic": {"proved": True, "center": eq.tolist(),
                         "P": [[1 / 9, 0.0], [0.0, 1.0]], "g": 1.0}}
    assert trusted_share(row, "ball", eq, box) == pytest.approx(math.pi * 0.64 / 100, abs=1e-3)
    assert trusted_share(row, "ellipsoid", eq, box) == pytest.approx(3 * math.pi / 100,
                                                                     abs=1e-3)
    assert trusted_share(dict(row, proved=False), "ellipsoid", eq, box) == 0.0


def test_the_simulated_share_is_the_same_on_two_workers(params):
    """The simulated runs go one planned path a task to the executor's workers: the shares
    of two workers are those of one, for the same samples."""
    import dataclasses
    g = three()
    verify = {"nodes": [{"proved": True, "r_in": 2.5}] * 3,
              "edges": [{"from": a, "to": b, "proved": True} for a, b in g.edges()],
              "queries": [{"goal": [2.0, 0.0], "last_hop": {"proved": True}}]}
    serial = dataclasses.replace(params, executor=dataclasses.replace(
        params.executor, kind="serial", workers=1))
    pooled = dataclasses.replace(params, executor=dataclasses.replace(
        params.executor, kind="process", workers=2))
    one = box_shares(g, verify, (2.0, 0.0), serial, 2000, 300, seed=7)
    two = box_shares(g, verify, (2.0, 0.0), pooled, 2000, 300, seed=7)
    assert one == two and 0 < one["simulated"]["hits"] < 300


def test_a_first_hop_is_run_once_for_all_goals(params, monkeypatch):
    """The states whose planned path is proved but for its first hop run that hop by
    validated run; the same state and first node under a second goal reads the first run's
    answer (a hop's proof does not depend on the goal)."""
    from lyapgraph.kit import workflows
    ran = []

    def fake_reach(graph, rows, hops, p, progress=None):
        ran.extend((i, tuple(lo)) for i, lo, _ in hops)
        return [{"proved": bool(lo[0] > 0)} for _, lo, _ in hops], []

    monkeypatch.setattr(workflows, "_reach_hops", fake_reach)
    xs = np.array([[1.0, 0.0], [-1.0, 0.5], [2.0, 1.0]])
    paths = [(0, 1), (0, 1), None]
    known: dict = {}
    held = [False] * 3
    args = (None, [], paths, xs)
    assert workflows._first_hops_by_run(*args, held, {(0, 1)}, True, params, known) == 1
    assert held == [True, False, False] and len(ran) == 2
    held2 = [False] * 3
    assert workflows._first_hops_by_run(*args, held2, {(0, 1)}, True, params, known) == 1
    assert held2 == held and len(ran) == 2                # nothing run again
    other = [(1, 0), (0, 1), None]                        # a new first node: run once more
    workflows._first_hops_by_run(None, [], other, xs, [False] * 3, {(0, 1), (1, 0)}, True,
                                 params, known)
    assert ran[2:] == [(1, (1.0, 0.0))]
