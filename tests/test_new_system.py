"""A system the kit has never seen, added by one module and its registration (linear_system.py):
three states, one saturated input, rest points on a line. The whole chain runs on it: the
params choose it by name, nodes train on tiny budgets (a control narrower than the state),
certify, join a tree over the rest line, drive the start to the goal, pass the audit and are
proved by the verifier. The verifier's quadratic certificate is checked against the level its
Lyapunov equation gives in closed form."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from linear_system import rim_steps  # (importing it registers "linear3")
from conftest import ROOT, TINY
from lyapgraph.checks import verify as V
from lyapgraph.core.params import load_params
from lyapgraph.kit.workflows import audit_build, build, verify_build
from lyapgraph.systems import REGISTRY, build_system

import yaml

SYSTEM = {"name": "linear3", "rate": 1.0, "damping": 0.5, "decay": 1.0, "u_max": 1.0,
          "bound": 2.0, "dt": 0.02, "rest_margin": 0.1}


def linear_params(region: str = "ball"):
    d = yaml.safe_load(TINY.read_text())
    d["system"] = dict(SYSTEM)
    d["baseline"]["goal"] = [0.0, 0.0, 0.0]
    # the fit's states are a shell in 3-D: the paper's 1000 (the plane's tiny 300 leave V
    # rising too slowly to certify); radii sized to the box [-2, 2]^3
    d["node"]["lyapunov"].update(n_samples=1000, sample_radius=0.6)
    d["node"]["env"]["init_radius"] = 0.6
    d["node"]["roa"].update(eta_ub=0.6, eta_lb=0.42)
    d["planner"]["rho"] = 0.36
    # a switching ball the verifier's boxes resolve in 3-D at min_width 0.01 (at the plane's
    # 0.01 the quadratic's terminal set is narrower than its boxes)
    d["execution"]["switch_tol"] = 0.2
    d["verify"].update(min_width=0.01, max_boxes=30000)
    start = REGISTRY["linear3"](**{k: v for k, v in SYSTEM.items() if k != "name"}
                                ).rest_point(np.array([0.8]))[0]
    d["scenarios"] = {"line": {"kind": "tree", "seed": 1, "region": region, "obstacles": [],
                               "queries": [{"goal": [0.0, 0.0, 0.0],
                                            "starts": [[round(float(c), 6) for c in start]]}]}}
    return load_params(d)


def test_the_params_choose_it_by_name_and_check_its_fields():
    p = linear_params()
    assert p.system.name == "linear3" and (p.system.state_dim, p.system.control_dim) == (3, 1)
    with pytest.raises(ValueError, match="system.decay: must be > 0"):
        build_system({**SYSTEM, "decay": 0.0})
    with pytest.raises(ValueError, match="expected a state of 3 coordinates|expected a point"):
        d = yaml.safe_load(TINY.read_text())
        d["system"] = dict(SYSTEM)
        d["baseline"]["goal"] = [0.0, 0.0]
        load_params(d)


def test_a_module_named_in_the_environment_registers_its_system(tmp_path):
    """`lyapgraph` in a fresh process knows linear3 only when $LYAPGRAPH_SYSTEMS names its
    module; a name that does not import is refused in one line."""
    import os
    import subprocess
    import sys
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests")}
    cmd = [sys.executable, "-m", "lyapgraph", "systems"]
    plain = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert plain.returncode == 0 and "linear3" not in plain.stdout
    named = subprocess.run(cmd, capture_output=True, text=True,
                           env={**env, "LYAPGRAPH_SYSTEMS": "linear_system"})
    assert named.returncode == 0 and "linear3: a test system" in named.stdout
    bad = subprocess.run(cmd, capture_output=True, text=True,
                         env={**env, "LYAPGRAPH_SYSTEMS": "no_such_module"})
    assert bad.returncode == 2 and "LYAPGRAPH_SYSTEMS" in bad.stderr, bad.stderr


def test_its_rest_points_are_held_and_its_enclosure_holds():
    s = linear_params().system
    line = s.coverage_grid(9)
    np.testing.assert_allclose(s.dynamics(line, s.rest_control(line)), 0, atol=1e-12)
    assert s.is_rest(line).all() and not s.is_rest(line + [0.1, 0.0, 0.0]).any()
    rng = np.random.default_rng(0)
    lo = rng.uniform(-2, 1.5, (200, 3))
    hi = lo + rng.uniform(0, 0.5, (200, 3))
    ul = rng.uniform(-1, 0.5, (200, 1))
    uh = ul + rng.uniform(0, 0.5, (200, 1))
    fl, fh, _ = s.enclosure(lo, hi, ul, uh)
    for _ in range(20):
        x, u = rng.uniform(lo, hi), rng.uniform(ul, uh)
        f = s.dynamics(x, u)
        assert np.all(f >= fl - 1e-12) and np.all(f <= fh + 1e-12)
    xt = torch.as_tensor(lo)
    np.testing.assert_allclose(s.step(xt, torch.as_tensor(ul)).numpy(), s.step(lo, ul))


def test_the_quadratic_certificate_reaches_the_lyapunov_equations_level():
    """u = -k x3, unsaturated while |x3| <= u_max / k: there the loop is x' = A_cl x exactly,
    and W = x' P x with A_cl' P + P A_cl = -I decreases. The largest {W < g} inside that slab
    and the box has g* = min(u_max^2 / (k^2 (P^-1)_33), min_i bound^2 / (P^-1)_ii): the
    verifier must prove at least 0.95 g*, within the box, and its step bound must hold for
    starts on the proved ellipsoid's rim."""
    p = linear_params()
    s, k = p.system, 1.5
    mu = torch.nn.Linear(3, 1)
    with torch.no_grad():
        mu.weight.copy_(torch.tensor([[0.0, 0.0, -k * s.bound / s.u_max]]))
        mu.bias.zero_()
    f = V.Funnel([(np.eye(3), np.zeros(3), V.Leaky(0.0)), (np.ones((3, 1)), np.zeros(1),
                                                         V.IDENTITY)],
                 V.layers_of(torch.nn.Sequential(mu)), np.zeros(3), s)
    A_cl = s.A - s.B @ np.array([[0.0, 0.0, k]])
    q = V.quadratic_of(f, np.array([0.01, -0.02, 0.01]))
    assert np.allclose(A_cl.T @ q.P + q.P @ A_cl, -np.eye(3), atol=1e-6)
    Pinv = np.linalg.inv(q.P)
    g_sat = (s.u_max / k) ** 2 / Pinv[2, 2]
    g_box = min(s.bound ** 2 / Pinv[i, i] for i in range(3))
    g_star = min(g_sat, g_box)
    assert g_sat < g_box                   # the input's bound, not the box, limits it
    cfg = dataclasses.replace(p.verify, min_width=0.005, max_boxes=400_000)
    pr = V.prove_quadratic(q, np.zeros(3), 0.2, s.bound, (), cfg)
    assert pr.proved, pr.reason
    assert 0.95 * g_star <= pr.zc <= g_box
    steps, entered = rim_steps(q, pr, f, 100, 50000)
    assert entered and steps.max() <= pr.steps


@pytest.fixture(scope="module")
def line_tree(tmp_path_factory):
    p = linear_params()
    cache = tmp_path_factory.mktemp("nodes")
    return p, build(p, "line", cache)


def test_a_tree_over_its_rest_line_reaches_the_goal(line_tree):
    p, b = line_tree
    g = b.graph
    assert g.dim == 3 and len(g.nodes) >= 2
    assert all(p.system.is_rest(n.center[None], 0.0)[0] for n in g.nodes)
    (run,) = b.runs
    assert run.trajectory.reached and run.trajectory.u.shape[1] == 1
    assert np.all(np.abs(run.trajectory.u) <= p.system.u_max + 1e-12)
    assert np.linalg.norm(run.trajectory.x[-1]) < p.execution.switch_tol


def test_its_nodes_pass_the_audit(line_tree):
    p, b = line_tree
    a = audit_build(b.graph, p, "line")
    assert a.summary["ball_pass"] == 1.0 and a.summary["queries_reached"] == 1


@pytest.mark.slow
def test_its_nodes_and_query_are_proved(line_tree, tmp_path):
    """The verifier in 3-D on trained nodes (minutes a node on one core). Every node's funnel
    is proved with a step bound inside the budget. The query's hops are not all proved: the
    trusted region here is the paper's ball, so the tree places a child up to eta from its
    parent, farther than the parent's proved radius less the 0.2 switching ball; a verified
    region (``planner.region: verified``) admits only proved hand-overs."""
    p, b = line_tree
    v = verify_build(b.graph, p, "line", tmp_path / "proofs")
    s = v.summary
    assert s["nodes_proved"] == s["nodes"] == len(b.graph.nodes), json.dumps(s)[:400]
    assert all(r["r_in"] > 0 and r["steps"] < p.execution.max_steps_per_node for r in v.nodes)
    assert s["queries"] == 1 and s["queries_proved"] <= 1
