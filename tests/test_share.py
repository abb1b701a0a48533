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
    unproved_end = dict(verify, queries=[{"goal": [1.0, 0.0], "last_hop": {"proved": False}}])
    assert box_shares(g, unproved_end, (1.0, 0.0), params, 2000, 10, seed=3)[
        "proved"]["hits"] == 0


def test_hoeffdings_bound():
    s = Share(10000, 2500, 0.95)
    assert s.share == 0.25
    assert s.half_width == pytest.approx(math.sqrt(math.log(40) / 20000))
    assert s.lower == pytest.approx(0.25 - s.half_width) and Share(10, 0, 0.95).lower == 0.0
