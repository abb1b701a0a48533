"""The inertial robot (p' = v, v' = grad h(p) - c v + sat(u), 4 states, 2 forces) against
analytic oracles: the damped case without terrain (the velocity decays as exp(-c t)), its
energy balance, its rest plane and holding force, its interval enclosure against sampled
values (the verifier's soundness rests on it), the planner's coverage over the rest plane on
hand-made nodes, and a fault planted in a 4-D funnel that the verifier must find."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import fake_node
from lyapgraph.core.fields import ParamsError
from lyapgraph.core.params import Obstacle
from lyapgraph.planning.planner import ControllerGraph, coverage, trusted_radius
from lyapgraph.systems import REGISTRY, build_system
from lyapgraph.systems.paper import GaussianField
from lyapgraph.systems.robot import InertialRobot

PAPER = ((-0.1, -1.4, 2.5, 1.8), (0.2, 1.3, 2.2, 1.5), (0.3, -3.4, -2.5, 2.0))
BASE = {"name": "robot", "gaussians": [list(g) for g in PAPER], "damping": 0.5, "u_max": 0.5,
        "bound": 5.0, "speed_bound": 2.0, "dt": 0.05, "rest_margin": 0.05}
FLAT = [[0.0, 0.0, 0.0, 1.0]]          # a bump of height 0: no terrain, f = 0


def robot(**kw) -> InertialRobot:
    return build_system({**BASE, **kw})


def test_it_is_registered_and_its_params_are_checked():
    assert REGISTRY["robot"] is InertialRobot
    s = robot()
    assert (s.state_dim, s.control_dim) == (4, 2) and s.plane == (0, 1)
    np.testing.assert_array_equal(s.hi, [5, 5, 2, 2])
    np.testing.assert_array_equal(s.lo, -s.hi)
    with pytest.raises(ParamsError, match="system.speed_bound"):
        robot(speed_bound=0.0)
    with pytest.raises(ParamsError, match="system.gaussians"):
        robot(gaussians=[[0.1, 0.0, 0.0]])


def test_the_equation_of_motion_term_by_term():
    """p' is the velocity; v' is the paper's drift at p, the damping and the force clipped to
    the bound, in numpy and torch alike."""
    s = robot()
    rng = np.random.default_rng(0)
    x = rng.uniform(s.lo, s.hi, (64, 4))
    u = rng.uniform(-1.5, 1.5, (64, 2))
    f = GaussianField(gaussians=PAPER, u_max=0.5, bound=5.0, dt=0.05).drift(x[:, :2])
    want = np.concatenate([x[:, 2:], f - 0.5 * x[:, 2:] + np.clip(u, -0.5, 0.5)], -1)
    np.testing.assert_allclose(s.dynamics(x, u), want, rtol=1e-12, atol=1e-15)
    t = s.dynamics(torch.as_tensor(x), torch.as_tensor(u))
    assert isinstance(t, torch.Tensor)
    np.testing.assert_allclose(t.numpy(), want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s.step(x, u), x + 0.05 * want, rtol=1e-12)


@pytest.mark.parametrize("c", [0.5, 1.3])
def test_without_terrain_the_velocity_decays_as_exp_minus_c_t(c):
    """f = 0 and u = 0: v(t) = v0 exp(-c t) and p(t) = p0 + v0 (1 - exp(-c t)) / c. Explicit
    Euler reaches them to first order in dt: halving dt halves the error at t = 2 s."""
    errors = []
    x0 = np.array([[1.0, -2.0, 1.5, -0.7]])
    T = 2.0
    for dt in (0.02, 0.01, 0.005):
        s = robot(gaussians=FLAT, damping=c, dt=dt)
        x = x0.copy()
        for _ in range(round(T / dt)):
            x = s.step(x, np.zeros((1, 2)))
        decay = math.exp(-c * T)
        exact = np.concatenate([x0[:, :2] + x0[:, 2:] * (1 - decay) / c, x0[:, 2:] * decay], -1)
        # Euler's own closed form: v_k = (1 - c dt)^k v0
        np.testing.assert_allclose(x[:, 2:], x0[:, 2:] * (1 - c * dt) ** round(T / dt),
                                   rtol=1e-10)
        errors.append(float(np.abs(x - exact).max()))
    assert errors[2] < 0.02
    for a, b in zip(errors, errors[1:]):
        assert 1.8 < a / b < 2.2


def test_the_energy_balance():
    """E = |v|^2 / 2 - h(p): along the field, dE/dt = grad E . F = -c |v|^2 + sat(u) . v
    exactly (the drift's work cancels the potential's change)."""
    s = robot()
    rng = np.random.default_rng(1)
    x = torch.as_tensor(rng.uniform(s.lo, s.hi, (200, 4)), dtype=torch.float64)
    u = torch.as_tensor(rng.uniform(-0.8, 0.8, (200, 2)), dtype=torch.float64)
    x.requires_grad_(True)
    (g,) = torch.autograd.grad(s.energy(x).sum(), x)
    with torch.no_grad():
        rate = (g * s.dynamics(x, u)).sum(-1)
        v, us = x[:, 2:], s.saturate(u)
        want = -0.5 * (v * v).sum(-1) + (us * v).sum(-1)
    np.testing.assert_allclose(rate.numpy(), want.numpy(), atol=1e-12)


def test_the_rest_plane_and_its_holding_force():
    """(p*, 0) is held by u* = -f(p*): F(x*, u*) = 0. A moving state is no rest point; every
    position of the paper's terrain is one (its drift, < 0.11, is far inside 0.95 u_max),
    and the draws and the coverage grid lie on the plane v = 0."""
    s = robot()
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.uniform(-5, 5, (100, 2)), np.zeros((100, 2))], -1)
    u = s.rest_control(x)
    assert np.all(np.isfinite(u)) and np.abs(u).max() < 0.11
    np.testing.assert_allclose(s.dynamics(x, u), 0.0, atol=1e-15)
    assert s.is_rest(x).all()
    moving = x + np.array([0.0, 0.0, 0.0, 0.1])
    assert np.isnan(s.rest_control(moving)).all() and not s.is_rest(moving).any()
    # a bound below the drift leaves the steep positions out
    weak = robot(u_max=0.06)
    assert 0 < weak.is_rest(x).mean() < 1
    c = np.array([s.sample_centre(rng) for _ in range(200)])
    assert np.all(c[:, 2:] == 0) and s.in_box(c).all()
    assert c[:, 0].min() < -4 and c[:, 0].max() > 4
    gridded = s.coverage_grid(11)
    assert gridded.shape == (121, 4) and np.all(gridded[:, 2:] == 0)
    assert len(weak.coverage_grid(11)) < 121 and weak.is_rest(weak.coverage_grid(11)).all()


def test_the_draw_inside_a_ball_stays_on_the_rest_plane():
    """The planner's candidates inside a trusted ball are rest points (a uniform point in a
    4-D ball almost never is), inside the ball, spread over the disc it cuts from the plane
    (radius sqrt(r^2 - |v_c|^2) for a moving centre)."""
    s = robot()
    rng = np.random.default_rng(7)
    for c in (np.array([1.0, 0.5, 0.0, 0.0]), np.array([-2.0, 1.0, 0.6, -0.8])):
        r = 1.5
        x = np.array([s.sample_centre_in(rng, c, r) for _ in range(400)])
        assert s.is_rest(x).all() and np.all(np.linalg.norm(x - c, axis=1) <= r + 1e-12)
        disc = math.sqrt(r * r - float(c[2:] @ c[2:]))
        d = np.linalg.norm(x[:, :2] - c[:2], axis=1)
        assert d.max() > 0.9 * disc and np.mean(d < disc / math.sqrt(2)) == pytest.approx(
            0.5, abs=0.08)


def test_the_enclosure_holds_on_random_boxes():
    """F over boxes of states and inputs (inputs past the bound included: the plant clips
    them) against sampled states and inputs in each box and the boxes' corners; a system
    with 10% more damping escapes the bounds."""
    s = robot()
    rng = np.random.default_rng(3)
    lo = rng.uniform(s.lo, s.hi - 0.5, (500, 4))
    hi = lo + rng.uniform(0, 1, (500, 4)) * np.array([[3.0, 3.0, 1.0, 1.0]])
    ul = rng.uniform(-0.9, 0.6, (500, 2))
    uh = ul + rng.uniform(0, 0.8, (500, 2))
    fl, fh, mag = s.enclosure(lo, hi, ul, uh)
    assert np.all(mag >= np.maximum(np.abs(fl), np.abs(fh)) - 1e-12)
    tol = 1e-14 * mag
    for _ in range(40):
        x, u = rng.uniform(lo, hi), rng.uniform(ul, uh)
        f = s.dynamics(x, u)
        assert np.all(f >= fl - tol) and np.all(f <= fh + tol)
    for cx in (lo, hi):
        for cu in (ul, uh):
            f = s.dynamics(cx, cu)
            assert np.all(f >= fl - tol) and np.all(f <= fh + tol)
    # the bounds are tight: on a point box they are F itself
    x = rng.uniform(s.lo, s.hi, (200, 4))
    u = rng.uniform(-0.5, 0.5, (200, 2))
    pl, ph, _ = s.enclosure(x, x, u, u)
    np.testing.assert_allclose(pl, s.dynamics(x, u), atol=1e-12)
    np.testing.assert_allclose(ph, s.dynamics(x, u), atol=1e-12)
    # a planted error: 10% more damping leaves the bounds of moving states' small boxes
    stiff = dataclasses.replace(s, damping=1.1 * s.damping)
    v = np.concatenate([rng.uniform(-4, 4, (300, 2)), rng.uniform(0.5, 2, (300, 2))], -1)
    fl, fh, _ = s.enclosure(v - 1e-4, v + 1e-4, np.zeros((300, 2)), np.zeros((300, 2)))
    assert np.all(stiff.dynamics(v, np.zeros((300, 2)))[:, 2:] < fl[:, 2:])


def _graph(nodes, obstacles=()):
    s = robot()
    return ControllerGraph("graph", s, tuple(obstacles), "ball", list(nodes),
                           [None] * len(nodes), {}, [])


def test_coverage_is_the_share_of_the_rest_plane_inside_the_balls():
    """Hand-made 4-D nodes at rest: a ball of radius r covers the disc of radius r it cuts
    from the plane v = 0, so the coverage is the grid's share inside those discs (and
    outside the obstacle); a node's trusted ball stops at the obstacle's cylinder."""
    s = robot()
    nodes = [fake_node([0.0, 0.0, 0.0, 0.0], 2.0), fake_node([3.0, -3.0, 0.0, 0.0], 1.5)]
    pts = s.coverage_grid(101)[:, :2]
    inside = (np.linalg.norm(pts, axis=1) < 2.0) | (np.linalg.norm(pts - [3, -3], axis=1) < 1.5)
    assert coverage(_graph(nodes), 101) == pytest.approx(inside.mean())
    assert inside.mean() == pytest.approx((4 * math.pi + 2.25 * math.pi) / 100, rel=0.03)
    ob = Obstacle((2.0, 0.0), 1.0, 2.5)
    g = _graph(nodes, (ob,))
    far = np.linalg.norm(pts - [2, 0], axis=1) > 1.0
    # the origin's ball is trusted out to the obstacle's edge only (radius 1)
    shrunk = (np.linalg.norm(pts, axis=1) < 1.0) | (np.linalg.norm(pts - [3, -3], axis=1) < 1.5)
    assert coverage(g, 101) == pytest.approx(shrunk[far].mean())
    assert trusted_radius(nodes[0], "ball", (ob,), s) == pytest.approx(1.0)
    assert trusted_radius(nodes[1], "ball", (ob,), s) == pytest.approx(1.5)


def _pd_funnel(s: InertialRobot, depth: float, half: float = 0.05):
    """The funnel of u = -K p - D v (K = 1, D = 1) on flat terrain as a ReLU policy, plus a
    planted tent in u1 of half-width ``half`` at p1 = 0.3 that pushes the body away from
    the origin (``depth`` scales it; 0: no fault). The first layer passes each coordinate
    as relu(x) - relu(-x)."""
    from lyapgraph.checks import verify as V
    K, D = 1.0, 1.0
    hi = s.hi
    p, h = 0.3 / hi[0], half / hi[0]                   # in the observation's units
    eye = torch.eye(4)
    W1 = torch.cat([eye, -eye, torch.tensor([[1.0, 0, 0, 0]] * 3)])
    b1 = torch.cat([torch.zeros(8), torch.tensor([-(p - h), -p, -(p + h)])])
    gain = torch.tensor([K * hi[0], K * hi[1], D * hi[2], D * hi[3]]) / s.u_max
    W2 = torch.zeros(2, 11)
    for i in range(2):
        W2[i, i], W2[i, 4 + i] = -gain[i], gain[i]
        W2[i, 2 + i], W2[i, 6 + i] = -gain[2 + i], gain[2 + i]
    W2[0, 8:] = torch.tensor([depth, -2 * depth, depth])
    first, second = torch.nn.Linear(4, 11), torch.nn.Linear(11, 2)
    with torch.no_grad():
        first.weight.copy_(W1), first.bias.copy_(b1)
        second.weight.copy_(W2), second.bias.zero_()
    policy = V.layers_of(torch.nn.Sequential(first, torch.nn.ReLU(), second))
    z = [(np.eye(4), np.zeros(4), V.Leaky(0.0)), (np.ones((4, 1)), np.zeros(1), V.IDENTITY)]
    return V.Funnel(z, policy, np.zeros(4), s)


def _verify_cfg(step_boxes: int):
    """The verifier's options for the analytic 4-D funnels (one terminal box [x_eq +- 0.05])."""
    from lyapgraph.core.params import VerifyParams
    return VerifyParams(min_width=2e-3, max_boxes=400_000, terminal_radius=0.05,
                        terminal_tries=1, region_factor=1.5, delta=0.0, robustness_steps=0,
                        step_boxes=step_boxes, workers=1, trust="ball", cell_width=0.05)


def test_a_fault_planted_in_a_4d_funnel_is_found():
    """The quadratic certificate of a PD funnel on flat terrain is proved on the band through
    p1 = 0.35 without the fault, and refuted with a counterexample on the planted tent (where
    the force pushes the body away) with it: the branch and bound splits 4-D boxes."""
    from lyapgraph.checks import verify as V
    s = robot(gaussians=FLAT)
    cfg = _verify_cfg(step_boxes=4000)
    clean = V.quadratic_of(_pd_funnel(s, 0.0), np.zeros(4))
    g0 = V.quadratic_terminal(clean, np.zeros(4), 0.2)
    g = float(clean.P[0, 0]) * 0.35 ** 2
    ok = V.prove_band(clean, g, g0, 1.0, (), cfg)
    assert ok.proved, ok.reason
    assert ok.boxes > 16                  # it split boxes: the decrease is not decided at once
    faulty = V.Quadratic(clean.P, clean.eq, _pd_funnel(s, 400.0))
    x = np.array([[0.3, 0.0, 0.0, 0.0]])
    assert V.closed_loop(faulty.loop, x)[0, 2] > 0        # the tent pushes away at its peak
    bad = V.prove_band(faulty, g, g0, 1.0, (), cfg)
    assert not bad.proved and bad.reason == "counterexample", bad.reason
    cx = np.asarray(bad.counterexample["x"])
    assert abs(cx[0] - 0.3) < 0.05 + 0.05 and bad.counterexample["derivative"] >= 0


class _Refined:
    """A quadratic certificate without its exact border level: the search refines the boxes
    along D's faces to find it, as for a neural certificate."""

    def __init__(self, q):
        self._q = q

    def __getattr__(self, name):
        if name == "border_level":
            raise AttributeError(name)
        return getattr(self._q, name)


def test_the_exact_border_proves_a_4d_ellipsoid_with_fewer_boxes_and_finds_a_planted_fault():
    """The PD funnel's quadratic on flat terrain in D = [+- 0.25]^4: the level at which its
    ellipsoid touches D, known exactly, is proved with a fraction of the boxes that refining
    D's faces takes, at least as high, and the proved band holds on sampled states (inside
    D, W falling along the flow and along each Euler step). With the tent planted at p1 = 0.3
    inside a wider D the level stays below the fault (its failing boxes set it)."""
    from lyapgraph.checks import verify as V
    s = robot(gaussians=FLAT)
    cfg = _verify_cfg(step_boxes=0)
    q = V.quadratic_of(_pd_funnel(s, 0.0), np.zeros(4))
    g0 = V.quadratic_terminal(q, np.zeros(4), 0.1)
    exact = V.prove_top(q, g0, 0.25, (), cfg, measure=False)
    refined = V.prove_top(_Refined(q), g0, 0.25, (), cfg, measure=False)
    assert exact.proved and refined.proved and exact.reason == "the border of D"
    assert exact.zc == pytest.approx(q.border_level(-0.25 * np.ones(4), 0.25 * np.ones(4)))
    assert refined.zc <= exact.zc and exact.boxes * 3 < refined.boxes
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.25, 0.25, (200_000, 4))
    w, dw = q.at(x)
    band = (w >= g0) & (w < exact.zc)
    assert band.sum() > 1000 and np.all(dw[band] < 0)
    step = x[band] + s.dt * V.closed_loop(q.loop, x[band])
    assert np.all(q.at(step)[0] < w[band])
    inside = 0.25 * (1 - 1e-9) * np.eye(4)                 # D's faces: W there >= the level
    assert np.all(q.at(np.concatenate([inside, -inside]))[0] >= exact.zc)
    faulty = V.Quadratic(q.P, q.eq, _pd_funnel(s, 400.0))
    bad = V.prove_top(faulty, g0, 0.5, (), cfg, measure=False)
    tent = q.at(np.array([[0.3, 0.0, 0.0, 0.0]]))[0][0]
    assert bad.reason in ("a counterexample", "an undecided decrease"), bad.reason
    assert not bad.proved or bad.zc < tent


def test_the_tables_and_the_time_series_draw_what_they_are_given():
    """The counts beside the paper's 2-D ones and the scaling table hold their rows' numbers;
    the time series draws the speed box's edges for the coordinates it is asked to."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from lyapgraph.planning.execute import Trajectory
    from lyapgraph.report import plots, tables
    row = {"name": "gpc_obstacle", "paper_nodes": 37, "nodes_2d": 34, "nodes": 51,
           "path_nodes": [9, 4], "reached": 8, "queries": 8, "collisions": 0,
           "ball_pass": 0.985, "nodes_proved": 0}
    t = tables.dimension_table([row], "caption", "tab:x")
    assert "& 37 & 34 & 51 & 9, 4 & 8/8 & 0 & 98.5\\% & 0/51" in t and "tab:x" in t
    t = tables.dimension_table([{**row, "edges_proved": 150, "edges": 156,
                                 "queries_proved": 7}], "caption", "tab:x")
    assert "& 0/51, 150/156, 7/8" in t
    ctrl = [{"system": "robot (4-D)", "dim": 4, "boxes": 262751, "seconds": 0.6,
             "P_condition": 4.0}] * 2
    nodes = [{"name": "robot", "dim": 4, "boxes_median": 20450.0, "seconds_median": 12.3,
              "nodes_proved": 0, "nodes": 38, "radius_share_median": 0.0,
              "volume_share_median": 0.0}]
    t = tables.scaling_table(ctrl, nodes, "caption", "tab:y")
    assert t.count("262,751") == 1 and "20,450" in t and "0/38" in t and "interval" in t
    s = robot()
    x = np.array([[0.0, 0.0, 1.5, 0.0], [0.1, 0.0, 1.0, 0.0]])
    tr = Trajectory(t=np.array([0.0, 0.05]), x=x, u=np.zeros((2, 2)), active=np.zeros(2, int),
                    path=(0,), reached=True, collided=False, goal_error=0.0)
    fig, axs = plt.subplots(6, 1)
    plots.plot_time_series(axs, s, tr, state_bounds=(2, 3))
    dashed = [sorted(round(l.get_ydata()[0], 6) for l in ax.lines if l.get_linestyle() == "--")
              for ax in axs]
    assert dashed == [[], [], [-2.0, 2.0], [-2.0, 2.0], [-0.5, 0.5], [-0.5, 0.5]]
    plt.close(fig)


def test_the_drift_jacobian_bounds_hold_on_random_boxes():
    """The terrain's Hessian bounds against central differences of the drift at sampled
    points of random boxes (the differences' own error is ~1e-10), and they are exact on
    point boxes."""
    s = robot()
    rng = np.random.default_rng(4)
    lo = rng.uniform(s.lo, s.hi - 1, (300, 4))
    hi = lo + rng.uniform(0, 1, (300, 4))
    Jl, Jh, Ul, Uh = s.jacobian_bounds(lo, hi, np.zeros((300, 2)), np.zeros((300, 2)))
    h = 1e-6
    for _ in range(20):
        x, u = rng.uniform(lo, hi), rng.uniform(-0.4, 0.4, (300, 2))
        for k in range(4):
            dx = np.zeros(4)
            dx[k] = h
            J = (s.dynamics(x + dx, u) - s.dynamics(x - dx, u)) / (2 * h)
            assert np.all(J >= Jl[:, :, k] - 1e-8) and np.all(J <= Jh[:, :, k] + 1e-8)
        for j in range(2):
            du = np.zeros(2)
            du[j] = h
            J = (s.dynamics(x, u + du) - s.dynamics(x, u - du)) / (2 * h)
            assert np.all(J >= Ul[:, :, j] - 1e-8) and np.all(J <= Uh[:, :, j] + 1e-8)
    x = rng.uniform(s.lo, s.hi, (50, 4))
    Jl, Jh, _, _ = s.jacobian_bounds(x, x, np.zeros((50, 2)), np.zeros((50, 2)))
    np.testing.assert_allclose(Jl, Jh, atol=1e-12)


def _tanh_funnel(s: InertialRobot):
    """A nonlinear policy (a leaky-ReLU layer of 16) on the paper's terrain."""
    from lyapgraph.checks import verify as V
    torch.manual_seed(0)
    first, second = torch.nn.Linear(4, 16), torch.nn.Linear(16, 2)
    with torch.no_grad():
        first.weight.mul_(0.5), first.bias.mul_(0.1), second.weight.mul_(0.5)
    net = torch.nn.Sequential(first, torch.nn.LeakyReLU(0.01), second)
    z = [(np.eye(4), np.zeros(4), V.Leaky(0.0)), (np.ones((4, 1)), np.zeros(1), V.IDENTITY)]
    return V.Funnel(z, V.layers_of(net), np.zeros(4), s)


def test_the_second_order_decrease_bound_holds_and_is_tighter():
    """The quadratic certificate's decrease bound from the policy's linear bounds and the
    Jacobians (certificates.linear_decrease_bound) is never below grad W . F at sampled
    points of its boxes, on a nonlinear policy over the paper's terrain; on small boxes it
    is below the interval product's bound, so it is the one that decides them."""
    from lyapgraph.checks import verify as V
    from lyapgraph.checks.verify import certificates as C
    s = robot()
    f = _tanh_funnel(s)
    q = V.Quadratic(np.diag([1.5, 1.0, 0.8, 1.2]), np.array([0.5, -0.3, 0.0, 0.0]), f)
    rng = np.random.default_rng(5)
    c = q.eq + rng.normal(size=(400, 4)) * 0.4
    for w in (0.01, 0.05, 0.2):
        lo, hi = c - w / 2, c + w / 2
        bound = C.linear_decrease_bound(q, lo, hi)
        assert np.isfinite(bound).mean() > 0.5
        for _ in range(30):
            x = rng.uniform(lo, hi)
            true = q.at(x)[1]
            assert np.all(true <= bound + 1e-12)
    lo, hi = c - 0.005, c + 0.005
    Fl, Fh = C.closed_loop_bounds(f, lo, hi)
    e, r = c - q.eq, np.full_like(c, 0.005)
    gc, gr = 2 * e @ q.P, 2 * r @ np.abs(q.P)
    interval = V.dot_up(gc - gr, gc + gr, Fl, Fh)
    new = C.linear_decrease_bound(q, lo, hi)
    assert np.mean(new < interval) > 0.9


def test_the_scaling_study_and_the_results_snapshot_are_read_checked(tmp_path):
    """The notebook's loaders: a well-formed scaling study and results snapshot pass, a wrong
    bound or a missing count is refused with the key named."""
    import json
    from lyapgraph.core.store import StoreError
    from lyapgraph.kit.results import load_results, load_scaling
    good = {"controlled": [{"dim": 2, "bound": "interval", "boxes": 96}],
            "fit": {b: {"per_dimension": 10.0, "at_2": 96.0} for b in ("interval", "second-order")},
            "nodes": [{"dim": 4, "nodes": 3, "nodes_proved": 2, "boxes_median": 1e5,
                       "seconds_median": 12.0, "radius_share_median": 0.1}]}
    f = tmp_path / "scaling.json"
    f.write_text(json.dumps(good))
    assert load_scaling(f)["fit"]["interval"]["per_dimension"] == 10.0
    good["controlled"][0]["bound"] = "cubic"
    f.write_text(json.dumps(good))
    with pytest.raises(StoreError, match=r"controlled\[0\]\.bound"):
        load_scaling(f)
    r = tmp_path / "results.json"
    r.write_text(json.dumps({"scenarios": {"tpc": {"build": {"nodes": 24}}}}))
    assert load_results(r)["scenarios"]["tpc"]["build"]["nodes"] == 24
    r.write_text(json.dumps({"scenarios": {"tpc": {"build": {}}}}))
    with pytest.raises(StoreError, match="tpc.build"):
        load_results(r)
    assert load_results(Path(__file__).resolve().parents[1] / "docs" / "results.json")
