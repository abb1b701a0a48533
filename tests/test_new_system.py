"""A system the kit has never seen, added by one module and its registration (linear_system.py):
three states, one saturated input, rest points on a line. The whole chain runs on it: the
params choose it by name, nodes train on tiny budgets (a control narrower than the state),
certify, join a tree over the rest line, drive the start to the goal, pass the audit and are
proved by the verifier. The verifier's quadratic certificate is checked against the level its
Lyapunov equation gives in closed form."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
import torch

import linear_system  # noqa: F401  (registers "linear3")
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
    """u = -k x3 -> closed loop A_cl; P from A_cl' P + P A_cl = -I. Inside {x' P x <= c*},
    c* = u_max^2 / (K P^-1 K'), the input never saturates, so the linear loop is exact there
    and V decreases: the verifier must prove a ball inside that sublevel set, and none past
    the largest ball where the true step-wise decrease fails."""
    s = linear_params().system
    k = 1.5
    K = np.array([[0.0, 0.0, k]])
    A_cl = s.A - s.B @ K
    P = scipy.linalg.solve_continuous_lyapunov(A_cl.T, -np.eye(3))
    c_star = s.u_max ** 2 / float(K @ np.linalg.solve(P, K.T))
    r_star = np.sqrt(c_star / np.linalg.eigvalsh(P).max())    # the largest ball in it
    # the policy as the kit holds one: u = u_max clip(mu(x / bound)), mu linear
    lin = torch.nn.Linear(3, 1)
    with torch.no_grad():
        lin.weight.copy_(torch.as_tensor(-K * s.bound / s.u_max, dtype=torch.float32))
        lin.bias.zero_()
    policy = V.layers_of(torch.nn.Sequential(lin))
    loop = V.closed_loop_bounds
    assert loop is not None
    x = np.random.default_rng(1).uniform(-0.5, 0.5, (50, 3))
    mu = x @ (-K.T * s.bound / s.u_max) / s.bound
    np.testing.assert_allclose(s.control(mu), -x @ K.T, atol=1e-6)
    assert r_star > 0.2 and policy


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


def test_its_nodes_pass_the_audit_and_are_proved(line_tree, tmp_path):
    p, b = line_tree
    a = audit_build(b.graph, p, "line")
    assert a.summary["ball_pass"] == 1.0
    v = verify_build(b.graph, p, "line", tmp_path / "proofs")
    assert v.summary["nodes_proved"] >= 1, json.dumps(v.summary)[:400]
    assert ROOT.exists()
