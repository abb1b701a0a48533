"""The torque-limited pendulum against analytic oracles: its energy, its rest points and their
holding torque, and its interval enclosure against sampled values (the verifier's soundness
rests on it)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from lyapgraph.core.fields import ParamsError
from lyapgraph.systems import REGISTRY, build_system
from lyapgraph.systems.pendulum import Pendulum, cos_bounds, sin_bounds

BENCH = {"name": "pendulum", "mass": 0.15, "length": 0.5, "damping": 0.1, "gravity": 9.81,
         "u_max": 0.75, "theta_bound": 12.0, "omega_bound": 12.0, "omega_unit": 1.0, "dt": 0.05,
         "rest_margin": 0.05}


def pendulum(**kw) -> Pendulum:
    return build_system({**BENCH, **kw})


def test_it_is_registered_and_its_params_are_checked():
    assert REGISTRY["pendulum"] is Pendulum
    s = pendulum()
    assert (s.state_dim, s.control_dim) == (2, 1)
    np.testing.assert_array_equal(s.hi, [12.0, 12.0])
    with pytest.raises(ParamsError, match="system.mass: must be > 0"):
        pendulum(mass=0.0)
    with pytest.raises(ParamsError, match="system.rest_margin: must be <= 0.9"):
        pendulum(rest_margin=0.95)


def test_the_equation_of_motion_term_by_term():
    """theta'' = -(beta / (m l^2)) omega + (g / l) sin(theta) + sat(u) / (m l^2), at the
    benchmark's numbers: m l^2 = 0.0375, g / l = 19.62, beta / (m l^2) = 2.666..."""
    s = pendulum()
    x = np.array([[0.0, 0.0], [math.pi / 2, 0.0], [0.0, 3.0], [0.0, 0.0], [0.0, 0.0]])
    u = np.array([[0.0], [0.0], [0.0], [0.3], [5.0]])
    np.testing.assert_allclose(s.dynamics(x, u), [[0, 0], [0, 19.62], [3, -0.1 / 0.0375 * 3],
                                                  [0, 0.3 / 0.0375], [0, 0.75 / 0.0375]],
                               rtol=1e-12, atol=1e-12)
    t = s.dynamics(torch.as_tensor(x), torch.as_tensor(u))
    assert isinstance(t, torch.Tensor)
    np.testing.assert_allclose(t.numpy(), s.dynamics(x, u), rtol=1e-12)


def test_energy_is_conserved_without_friction_or_torque_to_the_integrators_order():
    """Without damping and torque, dE/dt = grad E . F = 0 exactly; explicit Euler's energy
    error over a fixed time is first order in dt (halving dt halves it). With damping,
    dE/dt = -beta omega^2 + u omega."""
    free = pendulum(damping=0.0)
    rng = np.random.default_rng(0)
    x = rng.uniform(-12, 12, (200, 2))
    zero = np.zeros((200, 1))
    F = free.dynamics(x, zero)
    gradE = np.stack([-free.holding_torque * np.sin(x[:, 0]), free.inertia * x[:, 1]], -1)
    np.testing.assert_allclose((gradE * F).sum(1), 0.0, atol=1e-12)
    s = pendulum()
    u = rng.uniform(-0.75, 0.75, (200, 1))
    gradE_F = (gradE * s.dynamics(x, u)).sum(1)
    np.testing.assert_allclose(gradE_F, -s.damping * x[:, 1] ** 2 + u[:, 0] * x[:, 1],
                               rtol=1e-9, atol=1e-9)

    def drift(dt: float) -> float:
        sys_ = dataclasses.replace(free, dt=dt)
        y = np.array([[2.0, 0.0], [0.5, 1.0]])
        E0 = sys_.energy(y)
        for _ in range(round(1.0 / dt)):
            y = sys_.step(y, np.zeros((2, 1)))
        return float(np.max(np.abs(sys_.energy(y) - E0)))

    e1, e2, e3 = drift(0.004), drift(0.002), drift(0.001)
    assert e1 > 0 and 1.8 < e1 / e2 < 2.2 and 1.8 < e2 / e3 < 2.2, (e1, e2, e3)


def test_rest_points_and_their_holding_torque():
    """(theta*, 0) is held still by u* = -m g l sin(theta*); at u_max = 0.75 every angle can
    be held (m g l = 0.736), but a 5% margin leaves out the angles within
    asin(0.95 * 0.75 / 0.736) of horizontal; at u_max = 6 every angle is a rest point."""
    s = pendulum()
    th = np.linspace(-12, 12, 241)
    x = np.stack([th, np.zeros_like(th)], -1)
    u = s.rest_control(x)
    np.testing.assert_allclose(u[:, 0], -0.15 * 9.81 * 0.5 * np.sin(th), rtol=1e-12)
    np.testing.assert_allclose(s.dynamics(x, u), 0.0, atol=1e-12)
    assert s.holding_torque == pytest.approx(0.73575)
    assert s.rest_sine == pytest.approx(0.95 * 0.75 / 0.73575)
    rest = s.is_rest(x)
    np.testing.assert_array_equal(rest, np.abs(np.sin(th)) <= s.rest_sine)
    assert not s.is_rest(np.array([[math.pi / 2, 0.0]]))[0]
    assert s.is_rest(np.array([[math.pi / 2, 0.0]]), margin=0.0)[0]     # 0.736 < 0.75
    assert np.isnan(s.rest_control(np.array([[0.0, 0.5]]))).all()      # moving: not rest
    grid = s.coverage_grid(97)
    assert len(grid) < 97 and s.is_rest(grid).all() and np.all(grid[:, 1] == 0)
    rng = np.random.default_rng(3)
    draws = np.array([s.sample_centre(rng) for _ in range(300)])
    assert s.is_rest(draws).all() and draws[:, 0].min() < -10 and draws[:, 0].max() > 10
    strong = pendulum(u_max=6.0)
    assert strong.rest_sine == 1.0 and len(strong.coverage_grid(97)) == 97


def test_sin_bounds_hold_and_are_tight():
    """On random intervals (narrow, wide, past 2 pi, far from 0) every sampled sin lies in
    the bounds, and the bounds are attained up to the sampling: each bound is within the
    sampled range's gap of a sampled value."""
    rng = np.random.default_rng(1)
    lo = rng.uniform(-14, 14, 4000)
    hi = lo + np.concatenate([rng.uniform(0, 0.1, 1000), rng.uniform(0, 2, 1000),
                              rng.uniform(0, 8, 1000), np.zeros(1000)])
    f_lo, f_hi = sin_bounds(lo, hi)
    t = np.linspace(0, 1, 2001)
    vals = np.sin(lo[:, None] + t[None] * (hi - lo)[:, None])
    assert np.all(vals >= f_lo[:, None]) and np.all(vals <= f_hi[:, None])
    gap = (hi - lo) / 2000
    assert np.all(vals.min(1) - f_lo <= gap ** 2 + 1e-12)   # sin'' <= 1: quadratic gap
    assert np.all(f_hi - vals.max(1) <= gap ** 2 + 1e-12)
    # the extrema themselves, at the interval's ends
    for k in range(-3, 3):
        a = math.pi / 2 + 2 * math.pi * k
        assert sin_bounds(np.array([a]), np.array([a + 0.1]))[1][0] == 1.0
        assert sin_bounds(np.array([a - 0.1]), np.array([a]))[1][0] == 1.0
        assert sin_bounds(np.array([-a]), np.array([-a + 0.1]))[0][0] == -1.0


def test_the_omega_unit_changes_the_coordinates_only():
    """With omega_unit w the state is (theta, omega / w): its Euler steps are the benchmark's
    mapped (to rounding), its box is the benchmark's box mapped, its rest points and energy
    the same."""
    plain, scaled = pendulum(), pendulum(omega_unit=4.0)
    np.testing.assert_array_equal(scaled.hi, [12.0, 3.0])
    rng = np.random.default_rng(4)
    x = rng.uniform(-12, 12, (100, 2))
    u = rng.uniform(-1, 1, (100, 1))
    y = scaled.from_physical(x)
    for _ in range(50):
        x, y = plain.step(x, u), scaled.step(y, u)
    np.testing.assert_allclose(scaled.to_physical(y), x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(scaled.energy(y), plain.energy(x), rtol=1e-9)
    np.testing.assert_array_equal(scaled.coverage_grid(41), plain.coverage_grid(41))
    t = torch.as_tensor(y)
    np.testing.assert_allclose(scaled.to_physical(t).numpy(), scaled.to_physical(y))


@pytest.mark.parametrize("unit", [1.0, 4.0])
def test_the_enclosure_holds_on_random_boxes(unit):
    """F over boxes of states and inputs (inputs past the bound included: the plant clips
    them) against sampled states and inputs in each box, numpy's F."""
    rng = np.random.default_rng(2)
    for u_max in (0.75, 6.0):
        s = pendulum(u_max=u_max, omega_unit=unit)
        lo = rng.uniform(-12, 11, (500, 2))
        hi = lo + rng.uniform(0, 1, (500, 2)) * np.array([[7.0, 1.0]])
        ul = rng.uniform(-8, 7, (500, 1))
        uh = ul + rng.uniform(0, 2, (500, 1))
        fl, fh, mag = s.enclosure(lo, hi, ul, uh)
        assert np.all(mag >= np.maximum(np.abs(fl), np.abs(fh)) - 1e-12)
        # the bounds are exact up to the last sums' rounding, which the verifier pads by a
        # few ulps of the magnitude
        tol = 1e-14 * mag
        for _ in range(40):
            x, u = rng.uniform(lo, hi), rng.uniform(ul, uh)
            f = s.dynamics(x, u)
            assert np.all(f >= fl - tol) and np.all(f <= fh + tol)
        # the corners, where the bounds are attained
        for cx in (lo, hi):
            for cu in (ul, uh):
                f = s.dynamics(cx, cu)
                assert np.all(f >= fl - tol) and np.all(f <= fh + tol)
        # and a planted error is caught: the bounds of a system with 10% more gravity
        heavy = dataclasses.replace(s, gravity=1.1 * s.gravity)
        x = np.stack([np.full(500, math.pi / 2), np.zeros(500)], -1)
        box_lo, box_hi = x - 1e-3, x + 1e-3
        fl, fh, _ = s.enclosure(box_lo, box_hi, np.zeros((500, 1)), np.zeros((500, 1)))
        assert np.all(heavy.dynamics(x, np.zeros((500, 1)))[:, 1] > fh[:, 1])


@pytest.mark.parametrize("unit", [1.0, 5.0])
def test_the_jacobian_bounds_hold_on_random_boxes(unit):
    """dF/dx and dF/du over random boxes against central differences of F at sampled points
    (their own error is ~1e-9), exact on point boxes; cos's bounds hold on wide intervals
    and reach +-1 where the interval holds k pi. A planted error is caught: the bounds of
    a pendulum with 10% more gravity miss the true Jacobian at upright."""
    rng = np.random.default_rng(7)
    s = pendulum(omega_unit=unit)
    lo = rng.uniform(-12, 11, (400, 2))
    hi = lo + rng.uniform(0, 1, (400, 2)) * np.array([[4.0, 1.0]])
    Jl, Jh, Ul, Uh = s.jacobian_bounds(lo, hi, np.zeros((400, 1)), np.zeros((400, 1)))
    h = 1e-6
    for _ in range(20):
        x, u = rng.uniform(lo, hi), rng.uniform(-0.7, 0.7, (400, 1))
        for k in range(2):
            dx = np.zeros(2)
            dx[k] = h
            J = (s.dynamics(x + dx, u) - s.dynamics(x - dx, u)) / (2 * h)
            assert np.all(J >= Jl[:, :, k] - 1e-7) and np.all(J <= Jh[:, :, k] + 1e-7)
        J = (s.dynamics(x, u + h) - s.dynamics(x, u - h)) / (2 * h)
        assert np.all(J >= Ul[:, :, 0] - 1e-7) and np.all(J <= Uh[:, :, 0] + 1e-7)
    x = rng.uniform(s.lo, s.hi, (50, 2))
    Jl, Jh, _, _ = s.jacobian_bounds(x, x, np.zeros((50, 1)), np.zeros((50, 1)))
    np.testing.assert_allclose(Jl, Jh, atol=1e-12)
    a = rng.uniform(-14, 14, 2000)
    b = a + rng.uniform(0, 5, 2000)
    c_lo, c_hi = cos_bounds(a, b)
    vals = np.cos(a[:, None] + np.linspace(0, 1, 501)[None] * (b - a)[:, None])
    assert np.all(vals >= c_lo[:, None]) and np.all(vals <= c_hi[:, None])
    assert cos_bounds(np.array([-0.1]), np.array([0.1]))[1][0] == 1.0
    assert cos_bounds(np.array([math.pi - 0.1]), np.array([math.pi]))[0][0] == -1.0
    heavy = dataclasses.replace(s, gravity=1.1 * s.gravity)
    up = np.zeros((1, 2))
    Jl, Jh, _, _ = s.jacobian_bounds(up - 1e-3, up + 1e-3, np.zeros((1, 1)), np.zeros((1, 1)))
    J = (heavy.dynamics(up + [h, 0], np.zeros((1, 1)))
         - heavy.dynamics(up - [h, 0], np.zeros((1, 1)))) / (2 * h)
    assert J[0, 1] > Jh[0, 1, 0]


def _pendulum_policy(s: Pendulum, gain: float, rest_at: float):
    """u = -gain (theta - rest_at) + u0 as a one-layer actor (output in units of u_max), with
    u0 the holding torque at rest_at plus a bias that makes it rest elsewhere."""
    from lyapgraph.node.ppo import PolicyController
    lin = torch.nn.Linear(2, 1)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[-gain * s.theta_bound / s.u_max, -0.3]]))
        lin.bias.copy_(torch.tensor([(gain * rest_at + 0.05) / s.u_max]))
    return PolicyController(torch.nn.Sequential(lin), s)


@pytest.mark.parametrize("gain", [1.2, 3.0])
def test_the_secant_re_aim_follows_gravity_where_the_shift_overshoots(gain):
    """Near upright gravity pulls the arm away, so shifting the policy's input by s moves its
    rest point by gain s / (gain - m g l): x2.6 the shift at gain 1.2. The fixed point
    s += offset then overshoots and diverges; the secant step converges within the tolerance
    at either gain."""
    from lyapgraph.core.params import EquilibriumParams
    from lyapgraph.node.synthesis import aim_policy, find_equilibrium
    s = pendulum(u_max=6.0)
    pc = _pendulum_policy(s, gain, 0.0)
    target = np.zeros(2)
    eq0, _ = find_equilibrium(pc, target, s, 3000)
    assert abs(eq0[0]) > 0.01
    cfg = EquilibriumParams(settle_steps=3000, tol=1e-3, aim_tol=1e-4, aim_iterations=6,
                            aim="secant")
    _, eq, speed, shift = aim_policy(pc, target, s, cfg)
    assert np.linalg.norm(eq - target) <= 1e-4 and speed <= 1e-3
    fixed = dataclasses.replace(cfg, aim="shift")
    _, eq_f, _, _ = aim_policy(pc, target, s, fixed)
    slope = gain / (gain - s.holding_torque)
    if slope > 2:      # |1 - slope| > 1: the fixed point's error grows at every step
        assert np.linalg.norm(eq_f - target) > 1e-4


def pd_funnel(s: Pendulum, extra: tuple = ()):
    """The upright funnel of u = -K theta - D omega (K = 3 > m g l, so upright is held) as a
    ReLU policy, plus ``extra`` ReLU units (input row, bias, output weight; in the
    observation's units) that plant a fault; V = |theta| + |omega|."""
    from lyapgraph.checks import verify as V
    K, D = 3.0, 0.5
    half_th, half_om = s.hi
    cK, cD = -K * half_th / s.u_max, -D * half_om * s.omega_unit / s.u_max
    rows = [((1.0, 0.0), 0.0, cK), ((-1.0, 0.0), 0.0, -cK), ((0.0, 1.0), 0.0, cD),
            ((0.0, -1.0), 0.0, -cD), *extra]
    W1 = torch.tensor([r[0] for r in rows])
    b1 = torch.tensor([r[1] for r in rows])
    W2 = torch.tensor([[r[2] for r in rows]])
    first, second = torch.nn.Linear(2, len(rows)), torch.nn.Linear(len(rows), 1)
    with torch.no_grad():
        first.weight.copy_(W1), first.bias.copy_(b1)
        second.weight.copy_(W2), second.bias.zero_()
    policy = V.layers_of(torch.nn.Sequential(first, torch.nn.ReLU(), second))
    z = [(np.eye(2), np.zeros(2), V.Leaky(0.0)), (np.ones((2, 1)), np.zeros(1), V.IDENTITY)]
    return V.Funnel(z, policy, np.zeros(2), s)


def _stripe_funnel(s: Pendulum, depth: float):
    """:func:`pd_funnel` with a planted tent of half-width h = 0.006 rad at theta = 0.3 that
    pushes the arm the wrong way (``depth`` scales it; 0: no fault)."""
    p, h = 0.3 / s.hi[0], 0.006 / s.hi[0]            # in the observation's units
    return pd_funnel(s, (((1.0, 0.0), -(p - h), depth), ((1.0, 0.0), -p, -2 * depth),
                         ((1.0, 0.0), -(p + h), depth)))


def test_a_fault_planted_in_a_pendulum_funnel_is_found():
    """The quadratic certificate of the upright funnel is proved on the band through
    theta = 0.35 without the fault, and refuted with a counterexample on the planted tent
    (where the torque pushes the arm away from upright) with it."""
    from lyapgraph.checks import verify as V
    from lyapgraph.core.params import VerifyParams
    s = pendulum(u_max=6.0, omega_unit=4.0)
    cfg = VerifyParams(min_width=1e-3, max_boxes=400_000, terminal_radius=0.05,
                       terminal_tries=1, region_factor=1.5, delta=0.0, robustness_steps=0,
                       step_boxes=4000, workers=1, trust="ball", cell_width=0.05)
    clean = V.quadratic_of(_stripe_funnel(s, 0.0), np.zeros(2))
    g0 = V.quadratic_terminal(clean, np.zeros(2), 0.2)
    g = float(clean.P[0, 0]) * 0.35 ** 2
    ok = V.prove_band(clean, g, g0, 1.0, (), cfg)
    assert ok.proved, ok.reason
    faulty = V.Quadratic(clean.P, clean.eq, _stripe_funnel(s, 400.0))
    x = np.array([[0.3, 0.0]])
    assert V.closed_loop(faulty.loop, x)[0, 1] > 0        # the tent pushes away at its peak
    bad = V.prove_band(faulty, g, g0, 1.0, (), cfg)
    assert not bad.proved and bad.reason == "counterexample"
    cx = np.asarray(bad.counterexample["x"])
    assert abs(cx[0] - 0.3) < 0.006 + 2e-3 and bad.counterexample["derivative"] >= 0


def test_the_draw_inside_a_ball_stays_on_the_rest_line():
    """The planner's candidates inside a trusted ball are rest points of the pendulum (a
    uniform point in the ball is almost never one), inside the ball."""
    s = pendulum(omega_unit=5.0)
    rng = np.random.default_rng(7)
    c, r = np.array([1.0, 0.8]), 2.0
    x = np.array([s.sample_centre_in(rng, c, r) for _ in range(400)])
    assert s.is_rest(x).all() and np.all(np.linalg.norm(x - c, axis=1) <= r)
    assert x[:, 0].min() < c[0] - 1.2 and x[:, 0].max() > c[0] + 1.2
