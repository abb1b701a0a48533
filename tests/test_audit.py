"""The audit on analytic nodes: what it must find, and that workers do not change it."""

import dataclasses

import numpy as np
import pytest

from lyapgraph.checks.audit import audit
from lyapgraph.core.params import Query, Scenario
from lyapgraph.planning.planner import ControllerGraph

from conftest import fake_node


def chain(params):
    """Three analytic nodes along a line, each holding its neighbours' equilibria: a graph
    whose every claim is true (linear controllers, quadratic V)."""
    nodes = [fake_node(c, radius=1.6) for c in ([-1.0, 0.0], [0.0, 0.0], [1.0, 0.0])]
    graph = ControllerGraph("graph", params.system, (), "ball", nodes, [None] * 3,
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


def test_lower_bound_is_clopper_pearson():
    from math import comb
    from lyapgraph.checks.audit import lower_bound
    assert lower_bound(200, 200) == pytest.approx(0.05 ** (1 / 200))
    assert lower_bound(200, 200) == pytest.approx(0.98513, abs=1e-5)
    assert lower_bound(9, 10) == pytest.approx(0.60584, abs=1e-4)   # beta.ppf(0.05, 9, 2)
    assert lower_bound(0, 10) == 0.0
    for k, n in ((3, 7), (48, 50), (180, 200)):
        p = lower_bound(k, n)
        tail = sum(comb(n, j) * p ** j * (1 - p) ** (n - j) for j in range(k, n + 1))
        assert tail == pytest.approx(0.05, abs=1e-6) and p < k / n
    # a pooled audit (thousands of rollouts), where the plain binomial terms overflow a
    # float: its bound lies just below the share, by about 1.645 of its standard errors
    p = lower_bound(2140, 2400)
    se = (2140 / 2400 * 260 / 2400 / 2400) ** 0.5
    assert 2140 / 2400 - 2.2 * se < p < 2140 / 2400 - 1.2 * se


def test_convergence_times_are_the_linear_decay(params):
    """u = -k (x - c) - f(x) unsaturated: x_n - c = (1 - k dt)^n (x_0 - c) exactly, so the
    first step within tol is ceil(log(tol / r0) / log(1 - k dt))."""
    from lyapgraph.checks.audit import rollout_region
    node = fake_node([0.5, -0.5], radius=0.2)
    r0 = np.array([0.01, 0.05, 0.1, 0.15])
    starts = node.equilibrium + np.stack([r0, np.zeros(4)], 1)
    tol, k, dt = 0.02, 2.0, params.system.dt
    ok, entered = rollout_region(node, starts, params.system, 800, tol,
                                 lambda x: np.ones(len(x), bool))
    expect = [0 if r < tol else int(np.ceil(np.log(tol / r) / np.log(1 - k * dt))) for r in r0]
    assert ok.all()
    np.testing.assert_array_equal(entered, expect)


def test_a_saved_audit_loads_back_typed_and_whole(params, tmp_path):
    """save_audit then load_audit: the typed summary holds the counts the figures and tables
    read, and keeps the stored summary whole and in order (the results snapshot quotes it
    byte for byte); a malformed field is refused by name."""
    import json

    from lyapgraph.core.store import StoreError
    from lyapgraph.kit.results import load_audit, save_audit
    from lyapgraph.report import tables
    graph, sc, cfg = chain(params)
    res = audit(graph, sc, params.system, params.execution, cfg, "distance")
    save_audit(res, tmp_path / "audit.json")
    a = load_audit(tmp_path / "audit.json")
    sm = res.summary
    assert (a.summary.nodes, a.summary.ball_rollouts, a.summary.ball_passed) == (
        sm["nodes"], sm["ball_rollouts"], sm["ball_passed"])
    assert a.summary.ball_pass_lower95 == sm["ball_pass_lower95"]
    assert list(a.summary.stored.items()) == list(sm.items())
    assert [n.ball_seconds for n in a.nodes] == [tuple(r["ball_seconds"]) for r in res.nodes]
    snap = tables.results_snapshot({"g": {}}, {"g": a.summary}, {})
    assert json.dumps(snap["g"]["audit"]) == json.dumps(sm)
    d = json.loads((tmp_path / "audit.json").read_text())
    d["summary"]["edges_verified"] = "all"
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(StoreError, match=r"bad.json.summary.edges_verified: expected an "
                                         r"integer, got 'all'"):
        load_audit(tmp_path / "bad.json")
    d["summary"]["edges_verified"] = 2
    d["nodes"][0]["ball_seconds"] = [[1.0]]
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(StoreError, match=r"nodes\[0\].ball_seconds"):
        load_audit(tmp_path / "bad.json")


def test_a_verification_loads_back_typed(tiny, tmp_path):
    """verify_report of a stored verification: node rows, certificates and query paths typed,
    the summary whole; a path through a node that does not exist is refused."""
    import json
    from pathlib import Path

    from lyapgraph.core.store import StoreError
    from lyapgraph.kit import workflows
    from lyapgraph.kit.results import load_build, load_verify, save_verify
    b = load_build(Path(__file__).parent / "fixtures" / "gpc", tiny)
    res = workflows.verify_build(b.graph, tiny, "gpc", tmp_path / "proofs")
    save_verify(res, tmp_path / "verify.json")
    v = load_verify(tmp_path / "verify.json")
    assert v.summary.nodes == res.summary["nodes"] == len(v.nodes)
    assert v.summary.edges_proved == res.summary["edges_proved"]
    assert list(v.summary.stored.items()) == list(json.loads(json.dumps(res.summary)).items())
    for row, n in zip(res.nodes, v.nodes):
        assert (n.eta, n.r_in, n.proved) == (row["eta"], row["r_in"], row["proved"])
        assert n.neural.c == row["neural"]["c"] and n.quadratic.g == row["quadratic"]["g"]
        if row["quadratic"]["P"] is not None:
            np.testing.assert_array_equal(np.asarray(n.quadratic.P), row["quadratic"]["P"])
    assert [q.path for q in v.queries] == [tuple(q["path"]) for q in res.queries]
    d = json.loads((tmp_path / "verify.json").read_text())
    d["queries"][0]["path"] = [len(v.nodes)]
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(StoreError, match=r"queries\[0\].path: expected a list of node ids"):
        load_verify(tmp_path / "bad.json")


def _regions(s, system, tol):
    """Each start set of one node's NodeStarts with the region its runs must stay in and
    its steps, for rollout_region (the one-node reference)."""
    from lyapgraph.checks.audit import _V
    eq = s.node.equilibrium
    every = lambda x: np.ones(len(x), bool)
    sub = lambda x: (_V(s.node, x) < s.node.level + 1e-6) | (
        np.linalg.norm(x - eq, axis=1) < tol)
    ball = lambda x: np.linalg.norm(x - eq, axis=1) <= s.radius + 1e-9
    e = s.ellipsoid

    def ell(x):
        d = x - e.center
        return np.einsum("mi,ij,mj->m", d, e.P, d) <= e.level * (1 + 1e-9)
    box = lambda x: np.all((x >= system.lo - 1e-9) & (x <= system.hi + 1e-9), axis=1)
    return ([(s.sub, sub, s.steps), (s.ball, ball, s.steps), (s.ell, ell, s.long_steps),
             (s.cells, box, s.long_steps)] + [(x, every, s.steps) for x in s.edges])


def _lockstep_equals_each_node_alone(nodes, params, steps, hop):
    from lyapgraph.checks.audit import draw_starts, rollout_nodes, rollout_region
    from lyapgraph.planning.planner import Ellipsoid
    cfg = dataclasses.replace(params.audit, rollouts=30, steps=steps)
    system, tol = params.system, cfg.tol
    rng = np.random.default_rng(4)
    draws = []
    for k, n in enumerate(nodes):           # sets of different sizes, one ellipsoid, edges
        ell = Ellipsoid(n.equilibrium, np.diag([4.0, 1.0]), 1.0) if k == 1 else None
        edges = [system.sample_ball(rng, n.equilibrium + 0.3, 0.0, 0.05, 5 + k)
                 for _ in range(k)]
        draws.append(draw_starts(n, 1.0 + 0.2 * k, system, cfg, rng, ell, hop, None, edges))
    got = rollout_nodes(draws, system, tol)
    for s, (ok, entered) in zip(draws, got):
        want = [rollout_region(s.node, x, system, n_steps, tol, inside)
                for x, inside, n_steps in _regions(s, system, tol) if len(x)]
        np.testing.assert_array_equal(ok, np.concatenate([w[0] for w in want]))
        np.testing.assert_array_equal(entered, np.concatenate([w[1] for w in want]))
    return draws, got


def test_nodes_run_in_lockstep_as_each_runs_alone(params):
    """Three analytic nodes (their controllers called node by node), start sets of unequal
    sizes, an ellipsoid run longer than the rest (the hop budget), edges into two of them:
    every run's pass and first arrival are those of the node's own run of that set; the
    false claim (a node attracted elsewhere) still fails."""
    nodes = [fake_node(c, radius=1.6) for c in ([-1.0, 0.0], [0.0, 0.5], [1.0, 0.0])]
    nodes[2].controller.c = np.array([1.0, 0.8])
    draws, got = _lockstep_equals_each_node_alone(nodes, params, 600, 900)
    assert got[0][0].all() and got[1][0].all()
    assert not got[2][0][:len(draws[2].sub) + len(draws[2].ball)].any()


def test_stacked_nets_are_each_nodes_nets(params):
    """Nodes with PPO actors and Lyapunov nets of one shape (random weights) are evaluated
    as one stack: each member's controls and V are its own node's (to float32 rounding),
    and a short lockstep run equals each node's own run; a node of another shape is
    evaluated node by node beside them."""
    import torch
    from lyapgraph.checks.audit import NodeStack, _V
    from lyapgraph.node.lyapunov import LyapunovNet
    from lyapgraph.node.nets import make_actor
    from lyapgraph.node.ppo import PolicyController
    torch.manual_seed(0)

    def net_node(c, arch):
        n = fake_node(c, radius=1.0)
        V = LyapunovNet((16, 16), n.equilibrium)
        return dataclasses.replace(n, controller=PolicyController(
            make_actor(2, arch, "leaky_relu", 2), params.system), lyapunov=V,
            level=float(V(torch.as_tensor(n.equilibrium[None] + 0.5,
                                          dtype=torch.float32)).detach()))
    nodes = [net_node(c, [32, 32]) for c in ([-1.0, 0.0], [0.0, 0.5], [1.0, 0.0])]
    stack = NodeStack(nodes, params.system)
    assert stack.pi is not None and stack.v is not None
    x = np.random.default_rng(1).uniform(-2, 2, (3, 50, 2))
    u, v = stack.control(x), stack.V(x)
    for c, n in enumerate(nodes):
        np.testing.assert_allclose(u[c], n.controller(x[c]), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(v[c], _V(n, x[c]), rtol=1e-5, atol=1e-6)
    _lockstep_equals_each_node_alone(nodes, params, 40, 60)
    mixed = nodes[:2] + [net_node([1.0, 0.0], [16])]
    assert NodeStack(mixed, params.system).pi is None
    _lockstep_equals_each_node_alone(mixed, params, 40, 60)
