"""The audit on analytic nodes: what it must find, and that workers do not change it."""

import dataclasses

import numpy as np

from lyapgraph.audit import audit
from lyapgraph.params import Query, Scenario
from lyapgraph.planner import ControllerGraph

from conftest import fake_node


def chain(params):
    """Three analytic nodes along a line, each holding its neighbours' equilibria: a graph
    whose every claim is true (linear controllers, quadratic V)."""
    nodes = [fake_node(c, radius=1.6) for c in ([-1.0, 0.0], [0.0, 0.0], [1.0, 0.0])]
    graph = ControllerGraph("graph", params.system.bound, (), "ball", nodes, [None] * 3,
                           {(1.0, 0.0): 2}, [], ["a", "b", "c"])
    sc = Scenario("g", "graph", 0, (), (Query((1.0, 0.0), ((-1.5, 0.3),)),))
    cfg = dataclasses.replace(params.audit, rollouts=24, steps=600, random_starts=3)
    return graph, sc, cfg


def test_audit_passes_true_claims(params):
    graph, sc, cfg = chain(params)
    res = audit(graph, sc, params.system, params.execution, cfg, "distance")
    sm = res.summary
    assert sm["nodes"] == 3 and sm["ball_pass"] == 1.0 and sm["sublevel_pass"] == 1.0
    assert sm["edges"] == 4 and sm["edges_verified"] == 4      # 0<->1, 1<->2
    assert (sm["queries_reached"], sm["random_reached"], sm["random_starts"]) == (1, 3, 3)
    assert sm["collisions"] == 0


def test_audit_finds_a_false_claim(params):
    graph, sc, cfg = chain(params)
    # node 1's controller really attracts to (0, 0.5): its ball claim around (0, 0) is false
    bad = fake_node([0.0, 0.0], radius=1.6)
    bad.controller.c = np.array([0.0, 0.5])
    graph.nodes[1] = bad
    res = audit(graph, sc, params.system, params.execution, cfg, "distance")
    assert res.nodes[1]["ball_pass"] == 0.0
    assert res.nodes[0]["ball_pass"] == 1.0


def test_audit_does_not_depend_on_workers(params):
    graph, sc, cfg = chain(params)
    one = audit(graph, sc, params.system, params.execution, cfg, "distance", workers=1)
    two = audit(graph, sc, params.system, params.execution, cfg, "distance", workers=2)
    assert one == two
