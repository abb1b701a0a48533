"""The verifier's bounds against sampled values, an independent interval library, analytic
funnels whose exact answer is known, and a planted violation that sampling misses."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from lyapgraph.checks import verify as V
from lyapgraph.checks.verify import bounds
from lyapgraph.node.lyapunov import certify_radius
from lyapgraph.node.nets import make_mlp
from lyapgraph.core.params import Obstacle, RoAParams, VerifyParams
from lyapgraph.systems.paper import GaussianField

from conftest import SYSTEM
from oracles.zonotope import directional_dense

FLAT = GaussianField(gaussians=((0.0, 0.0, 0.0, 1.0),), u_max=0.5, bound=1.0, dt=0.01)

CFG = VerifyParams(min_width=2e-3, max_boxes=400_000, terminal_radius=0.05, terminal_tries=1,
                   region_factor=1.5, delta=0.0, robustness_steps=0, step_boxes=4000,
                   workers=1, trust="ball", cell_width=0.05)
"""the verifier's options for the analytic funnels (one terminal box [x_eq +- 0.05])"""


def cfg(**kw) -> VerifyParams:
    """CFG with some options changed."""
    import dataclasses
    return dataclasses.replace(CFG, **kw)


def random_funnel(seed: int, scale: float = 1.0) -> tuple[V.Funnel, nn.Sequential]:
    torch.manual_seed(seed)
    z = make_mlp(2, [8, 8], 1, nn.ReLU, nn.GELU)
    pol = make_mlp(2, [8, 8], 2, nn.LeakyReLU)
    with torch.no_grad():
        for p in list(z.parameters()) + list(pol.parameters()):
            p.mul_(scale * 2)
    eq = np.random.default_rng(seed).uniform(-3, 3, 2)
    return V.Funnel(V.layers_of(z), V.layers_of(pol), eq, SYSTEM), pol


def random_boxes(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    c = rng.uniform(-4.5, 4.5, (n, 2))
    w = 10.0 ** rng.uniform(-3, -0.3, (n, 1)) * rng.uniform(0.3, 1, (n, 2))
    return c - w, c + w


def inside(rng, lo, hi, k):
    """k points in every box, corners included: (n, k, 2)."""
    t = rng.uniform(0, 1, (len(lo), k, 2))
    t[:, :4] = np.array([[0, 0], [0, 1], [1, 0], [1, 1]])
    return lo[:, None] + t * (hi - lo)[:, None]


@pytest.mark.parametrize("seed", range(12))
def test_every_bound_encloses_sampled_values(seed):
    f, pol = random_funnel(seed)
    rng = np.random.default_rng(100 + seed)
    lo, hi = random_boxes(rng, 150)
    X = inside(rng, lo, hi, 24)
    n, k, _ = X.shape
    pts = X.reshape(-1, 2)
    rep = lambda a: np.repeat(a, k, axis=0)      # noqa: E731  a box's bound for its points
    # z: interval and linear bounds
    zl, zu, pre = f.z_bounds(lo, hi)
    z, g = V.z_and_grad(f, pts)
    assert np.all((rep(zl) <= z) & (z <= rep(zu)))
    il, iu, _ = V.ibp(f.z, lo - f.eq, hi - f.eq)
    cl, cu = V.crown(f.z, lo - f.eq, hi - f.eq, pre)
    assert np.all((rep(cl[:, 0]) <= z) & (z <= rep(cu[:, 0])))
    assert np.mean(cu - cl) <= np.mean(iu - il)              # CROWN is the tighter one here
    # the gradient of z (one-sided where a sample sits on a kink)
    gl, gh = V.gradient_bounds(f.z, pre)
    assert np.all((rep(gl) <= g) & (g <= rep(gh)))
    # the closed loop, with the float32 policy the execution runs
    Fl, Fh = V.closed_loop_bounds(f, lo, hi)
    F = V.closed_loop(f, pts)
    with torch.no_grad():
        a32 = pol(torch.as_tensor(pts / SYSTEM.bound, dtype=torch.float32)).double().numpy()
    F32 = SYSTEM.drift(pts) + SYSTEM.u_max * np.clip(a32, -1, 1)
    for FF in (F, F32):
        assert np.all((rep(Fl) <= FF) & (FF <= rep(Fh)))
    # the decrease: continuous, and the Euler step as dt times the mean-value bound
    cont, euler, bzl, _ = V.decrease_bounds(f, lo, hi)
    dv = (g * F).sum(1)
    assert np.all(dv <= rep(cont))
    dz = V.z_and_grad(f, pts + SYSTEM.dt * F)[0] - z
    assert np.all(dz <= SYSTEM.dt * rep(euler) + 1e-12)
    # the directional bound (zonotope tangent) on the box itself
    dlo, dhi = V.directional_bounds(f.z, pre, Fl, Fh)
    assert np.all((rep(dlo) <= dv) & (dv <= rep(dhi)))


@pytest.mark.parametrize("hidden", [[8, 8], [30, 20], [12, 10, 9]])
def test_the_blocked_tangent_zonotope_is_the_dense_one(hidden):
    """directional_bounds keeps a layer's new generators as shared weight products scaled
    per box; the numbers are the dense zonotope's (the oracle) to float64 rounding,
    deeper nets included (a scaled block turns dense after a second activation), and both
    hold grad z . v at sampled states and tangents."""
    torch.manual_seed(len(hidden))
    z = make_mlp(2, hidden, 1, nn.ReLU, nn.GELU)
    with torch.no_grad():
        for q in z.parameters():
            q.mul_(2.0)
    layers = V.layers_of(z)
    rng = np.random.default_rng(7)
    lo, hi = random_boxes(rng, 1500)                 # over two chunks of boxes
    _, _, pre = V.ibp(layers, lo, hi)
    vlo = rng.uniform(-2, 1, lo.shape)
    vhi = vlo + rng.uniform(0, 1, lo.shape)
    blo, bhi = V.directional_bounds(layers, pre, vlo, vhi)
    parts = [directional_dense(layers, [(l[i:i + 1024], u[i:i + 1024]) for l, u in pre],
                                      vlo[i:i + 1024], vhi[i:i + 1024])
             for i in range(0, 1500, 1024)]
    dlo, dhi = np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])
    scale = 1.0 + np.abs(dlo) + np.abs(dhi)
    assert np.max(np.abs(blo - dlo) / scale) < 1e-12
    assert np.max(np.abs(bhi - dhi) / scale) < 1e-12
    X = inside(rng, lo, hi, 6).reshape(-1, 2)
    v = np.repeat(vlo, 6, axis=0) + rng.uniform(0, 1, X.shape) * np.repeat(vhi - vlo, 6, axis=0)
    f = V.Funnel(layers, random_funnel(0)[0].policy, np.zeros(2), SYSTEM)
    dv = (V.z_and_grad(f, X)[1] * v).sum(1)       # grad z, z before V's GELU
    rep = lambda a: np.repeat(a, 6)                  # noqa: E731
    assert np.all((rep(blo) <= dv) & (dv <= rep(bhi)))
    assert np.all(np.isfinite(blo) & np.isfinite(bhi)) and np.any(dv > 0) and np.any(dv < 0)


def test_a_scaled_generator_block_is_its_dense_matrix():
    """Every step of a scaled block (diag(R) A diag(C)) against the dense (N, w, g) matrix it
    stands for: linear maps before and after a row scaling, two in a row, row sums of |.|."""
    rng = np.random.default_rng(3)
    N, w = 5, 6
    C = rng.uniform(0, 1, (N, w))
    blk, dense = bounds._Scaled(C), np.einsum("ij,nj->nij", np.eye(w), C)
    for op in ("lin", "abs", "lin", "abs", "rows", "abs", "rows", "lin", "abs"):
        if op == "lin":
            Wt = rng.normal(size=(dense.shape[1], int(rng.integers(3, 7))))
            blk, dense = blk.linear(Wt), np.matmul(Wt.T, dense)
            if isinstance(blk, np.ndarray):
                assert np.allclose(blk, dense, rtol=1e-13, atol=1e-13)
                break
        elif op == "rows":
            mid = rng.uniform(-1, 1, (N, dense.shape[1]))
            blk.scale_rows(mid)
            dense = dense * mid[..., None]
        else:
            assert np.allclose(blk.row_abs(), np.abs(dense).sum(-1), rtol=1e-13, atol=1e-13)
    else:
        raise AssertionError("the block never turned dense")


def test_policy_rounding_bounds_float32_against_exact():
    f, pol = random_funnel(3, scale=3.0)
    rng = np.random.default_rng(0)
    lo, hi = random_boxes(rng, 50)
    pts = inside(rng, lo, hi, 20)
    olo, ohi = lo / SYSTEM.bound, hi / SYSTEM.bound
    _, _, pre = V.ibp(f.policy, olo, ohi)
    err = V.policy_rounding(f.policy, olo, ohi, pre)
    x = pts.reshape(-1, 2) / SYSTEM.bound
    with torch.no_grad():
        a32 = pol(torch.as_tensor(x, dtype=torch.float32)).double().numpy()
    gap = np.abs(a32 - V.forward(f.policy, x)).reshape(len(lo), -1, 2).max(1)
    assert np.all(gap <= err) and np.all(err < 1e-3)     # sound, and small next to |a| <= 1


def test_gelu_derivative_bounds():
    rng = np.random.default_rng(1)
    a = rng.uniform(-4, 4, 400)
    b = a + 10.0 ** rng.uniform(-3, 0.8, 400)
    lo, hi = V.gelu_prime_bounds(a, b)
    t = a[:, None] + rng.uniform(0, 1, (400, 50)) * (b - a)[:, None]
    d = V.gelu_prime(t)
    assert np.all((lo[:, None] <= d) & (d <= hi[:, None]))
    # GELU' > 0 for z > -0.75, the fact the band's sign argument needs
    assert V.gelu_prime(np.linspace(-0.75, 10, 1000)).min() > 0


def test_drift_bounds_agree_with_mpmath_intervals():
    mp = pytest.importorskip("mpmath")
    iv = mp.iv
    rng = np.random.default_rng(2)
    lo, hi = random_boxes(rng, 60)
    ours = SYSTEM.drift_bounds(lo, hi)
    for n in range(len(lo)):
        x = [iv.mpf([lo[n, j], hi[n, j]]) for j in range(2)]
        f = [iv.mpf(0), iv.mpf(0)]
        for a, m1, m2, s in SYSTEM.gaussians:
            d = [x[0] - m1, x[1] - m2]
            e = iv.exp(-(d[0] ** 2 + d[1] ** 2) / (2 * s * s))
            f = [f[j] + (-a / (s * s)) * e * d[j] for j in range(2)]
        for j in range(2):
            a_, b_ = float(f[j].a), float(f[j].b)
            assert ours[0][n, j] <= a_ + 1e-12 and b_ - 1e-12 <= ours[1][n, j]
            assert abs(ours[0][n, j] - a_) < 1e-9 and abs(ours[1][n, j] - b_) < 1e-9


# ------------------------------------------------------------------ analytic funnels

def layers(*spec):
    """Float64 layers from (W, b, leaky slope or None for no activation)."""
    return [(np.asarray(W, dtype=float).T, np.asarray(b, dtype=float),
             V.IDENTITY if s is None else V.Leaky(s)) for W, b, s in spec]


ABS = [[1, 0], [-1, 0], [0, 1], [0, -1]]           # relu of these = |x1|, |x2| in parts


def l1_funnel(k: float = 2.0) -> V.Funnel:
    """z = |x1| + |x2| (a ReLU net) and u = -k x (a leaky-ReLU net: leaky(x) - leaky(-x)
    = (1 + slope) x), with no drift: z decreases everywhere but at 0, and {z < c} is the
    diamond of radius c."""
    z = layers((ABS, [0] * 4, 0.0), ([[1, 1, 1, 1]], [0], None))
    s = 0.01
    w = -k * FLAT.bound / FLAT.u_max / (1 + s)
    pol = layers((ABS, [0] * 4, s), ([[w, -w, 0, 0], [0, 0, w, -w]], [0, 0], None))
    return V.Funnel(z, pol, np.zeros(2), FLAT)


def test_analytic_funnel_is_proved_up_to_the_box_and_refused_above():
    f = l1_funnel()
    ok = V.prove_band(f, 0.95, 0.05, 2.0, (), CFG)
    assert ok.proved, ok.reason
    # the inscribed ball of the diamond of radius 0.95 has radius 0.95 / sqrt 2
    assert 0.5 < ok.r_in <= 0.95 / math.sqrt(2) + 1e-9
    assert 0.05 / math.sqrt(2) <= ok.r_out0 < 0.2
    assert ok.area <= 2 * 0.95 ** 2
    # above z = 1 (the box's half-width) the diamond leaves the box [-1, 1]^2
    bad = V.prove_band(f, 1.05, 0.05, 2.0, (), CFG)
    assert not bad.proved and "border" in bad.reason


def test_analytic_funnel_respects_an_obstacle():
    f = l1_funnel()
    ob = (Obstacle((0.7, 0.0), 0.1, 0.5),)        # its nearest point: |x|_1 = 0.6
    assert V.prove_band(f, 0.55, 0.05, 2.0, ob, CFG).proved
    assert not V.prove_band(f, 0.65, 0.05, 2.0, ob, CFG).proved


def dip_funnel(p=(0.5, 0.2), w=1e-3, depth=3.0) -> V.Funnel:
    """z = |x|_1 minus a tent of half-width w at p: on one side of p, grad z points along
    the flow, so z rises: a violation of the decrease inside the band."""
    first = ABS + [[1, 0], [-1, 0], [0, 1], [0, -1]]
    b1 = [0] * 4 + [-p[0], p[0], -p[1], p[1]]
    second = [[1, 0, 0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0, 0, 0],
              [0, 0, 0, 1, 0, 0, 0, 0], [0, 0, 0, 0, -1, -1, -1, -1]]
    z = layers((first, b1, 0.0), (second, [0, 0, 0, 0, w], 0.0),
               ([[1, 1, 1, 1, -depth]], [0], None))
    return V.Funnel(z, l1_funnel().policy, np.zeros(2), FLAT)


def test_a_planted_dip_is_found_and_sampling_misses_it():
    f = dip_funnel()
    pr = V.prove_band(f, 0.95, 0.05, 2.0, (), cfg(min_width=2e-4))
    assert not pr.proved and pr.reason == "counterexample"
    x = np.asarray(pr.counterexample["x"])
    assert np.abs(x - [0.5, 0.2]).sum() < 2e-3 and pr.counterexample["derivative"] >= 0

    def values(pts):          # the paper's sampled check on the same V = GELU(z)
        z, g = V.z_and_grad(f, pts)
        return V.gelu(z), V.gelu_prime(z) * (g * V.closed_loop(f, pts)).sum(1)
    roa = RoAParams(eta_ub=0.9, eta_lb=0.5, d_eta=0.05, n_check=1000, n_level=32)
    assert certify_radius(values, np.zeros(2), roa, 0.05, np.random.default_rng(0)) == 0.9


def test_the_node_prover_finds_the_largest_level():
    f = l1_funnel()
    pr = V.prove_neural(f, 1.5, (), CFG)
    assert pr.proved and 0.9 < pr.zc <= 1.0 + 1e-9


def test_the_euler_step_is_proved_not_assumed():
    """x' = -3x decreases |x|_1 in continuous time, but an Euler step of dt = 1 maps x to
    -2x: the same funnel is proved at dt = 0.01 and refused at dt = 1."""
    import dataclasses
    f = l1_funnel(k=3.0)
    assert V.prove_band(f, 0.95, 0.05, 2.0, (), CFG).proved
    coarse = dataclasses.replace(f, system=dataclasses.replace(FLAT, dt=1.0))
    pr = V.prove_band(coarse, 0.95, 0.05, 2.0, (), cfg(min_width=0.02))
    assert not pr.proved and "decrease" in pr.reason


def test_the_policy_rounding_is_in_the_closed_loop_bounds():
    """At a point (a box of width 0) the only width left is float32's rounding of the
    policy: the float32 closed loop must still lie inside."""
    f, pol = random_funnel(5, scale=0.3)
    x = np.random.default_rng(3).uniform(-4, 4, (500, 2))
    Fl, Fh = V.closed_loop_bounds(f, x, x)
    with torch.no_grad():
        a32 = pol(torch.as_tensor(x / SYSTEM.bound, dtype=torch.float32)).double().numpy()
    assert np.abs(a32).max() < 1                 # unclipped: the rounding shows in u
    F32 = SYSTEM.drift(x) + SYSTEM.u_max * a32
    assert np.all((Fl <= F32) & (F32 <= Fh))


def test_the_level_stops_below_a_planted_dip():
    """The one-pass prover lowers the top level to the dip: proved below it, with the dip's
    counterexample reported."""
    f = dip_funnel()
    pr = V.prove_top(f, 0.05, 2.0, (), cfg(min_width=2e-4))
    assert pr.proved and pr.counterexample is not None
    assert pr.zc <= pr.counterexample["value"] < 0.72
    assert np.abs(np.asarray(pr.counterexample["x"]) - [0.5, 0.2]).sum() < 2e-3


def test_a_spent_box_budget_lowers_the_level_instead_of_failing():
    f = l1_funnel()
    full = V.prove_top(f, 0.05, 1.5, (), CFG)
    cut = V.prove_top(f, 0.05, 1.5, (), cfg(max_boxes=600))      # the full proof takes 736
    assert full.proved and cut.proved and cut.reason == "the box budget"
    assert 0.05 < cut.zc <= full.zc <= 1.0 + 1e-9


# ------------------------------------------------------------------ the quadratic certificate

def random_quadratic(seed: int) -> tuple[V.Quadratic, nn.Sequential]:
    f, pol = random_funnel(seed)
    rng = np.random.default_rng(200 + seed)
    M = rng.normal(size=(2, 2))
    return V.Quadratic(M @ M.T + 0.1 * np.eye(2), f.eq + rng.normal(0, 0.5, 2), f), pol


@pytest.mark.parametrize("seed", range(8))
def test_quadratic_bounds_enclose_sampled_values(seed):
    q, _ = random_quadratic(seed)
    rng = np.random.default_rng(300 + seed)
    lo, hi = random_boxes(rng, 200)
    lo[:20] = q.eq - 10.0 ** rng.uniform(-3, 0, (20, 1))     # boxes holding the centre
    hi[:20] = q.eq + 10.0 ** rng.uniform(-3, 0, (20, 1))
    X = inside(rng, lo, hi, 24)
    pts = X.reshape(-1, 2)
    rep = lambda a: np.repeat(a, X.shape[1], axis=0)      # noqa: E731
    wl, wu = q.bounds(lo, hi)
    w, dw = q.at(pts)
    assert np.all((rep(wl) <= w) & (w <= rep(wu)))
    assert np.all(wu[:20] >= 0) and np.all(wl[:20] <= 1e-12)
    cont, euler = q.decrease_bounds(lo, hi)
    assert np.all(dw <= rep(cont))
    step = pts + SYSTEM.dt * V.closed_loop(q.loop, pts)
    assert np.all(q.at(step)[0] - w <= rep(euler) + 1e-12)


def test_the_lyapunov_matrix_solves_its_equation_and_refuses_an_unstable_loop():
    A = np.array([[-1.0, 2.0], [-0.5, -0.3]])
    P = V.lyapunov_matrix(A)
    assert np.allclose(A.T @ P + P @ A, -np.eye(2)) and np.all(np.linalg.eigvalsh(P) > 0)
    assert V.lyapunov_matrix(np.array([[0.1, 0.0], [0.0, -1.0]])) is None


def test_the_quadratic_of_a_linear_loop_is_proved_up_to_the_box_and_refused_above():
    """F = -2x near 0 (saturating at |x_i| = 0.25, still pointing inward): Newton finds 0,
    A = -2I gives P = I/4, and the largest circle in the box [-1, 1]^2 has W = 1/4."""
    f = l1_funnel()
    q = V.quadratic_of(f, np.array([0.003, -0.002]))
    assert np.abs(q.eq).max() < 1e-12 and np.allclose(q.P, np.eye(2) / 4, atol=1e-6)
    pr = V.prove_quadratic(q, np.zeros(2), 0.01, 2.0, (), CFG)
    assert pr.proved and 0.24 < pr.zc < 0.25 and 0.97 < pr.r_in < 1.0
    assert pr.r_out0 <= 0.01 and abs(pr.area - math.pi * pr.zc * 4) < 1e-9
    assert not V.prove_band(q, 0.26, pr.zc0, 2.0, (), CFG).proved
    ob = (Obstacle((0.7, 0.0), 0.1, 0.5),)                # nearest point at |x| = 0.6
    with_ob = V.prove_quadratic(q, np.zeros(2), 0.01, 2.0, ob, CFG)
    assert with_ob.proved and 0.55 < with_ob.r_in < 0.6


@pytest.mark.parametrize("n", [2, 3, 4])
def test_a_quadratics_border_level_is_where_its_ellipsoid_first_touches_the_box(n):
    """For random W = e^T P e and boxes D about (and once beside) eq: every sampled point of
    {W < g} lies in D for g = border_level, and the ellipsoid's farthest point along the
    tightest axis (x* + g P^-1 e_i / sqrt(g P^-1_ii), the exact maximiser) lies on D's face
    with W = g: a level any higher leaves D."""
    rng = np.random.default_rng(n)
    for trial in range(20):
        M = rng.normal(size=(n, n))
        P = M @ M.T + 0.1 * np.eye(n)
        eq = rng.uniform(-1, 1, n)
        lo, hi = eq - rng.uniform(0.05, 1.0, n), eq + rng.uniform(0.05, 1.0, n)
        q = V.Quadratic(P, eq, None)
        g = q.border_level(lo, hi)
        L = np.linalg.cholesky(np.linalg.inv(P))          # W(eq + sqrt(g) L u) = g |u|^2
        u = rng.normal(size=(20_000, n))
        u *= (rng.uniform(size=(20_000, 1)) ** (1 / n)) / np.linalg.norm(u, axis=1,
                                                                          keepdims=True)
        x = eq + math.sqrt(g) * u @ L.T
        assert np.all((x > lo) & (x < hi))
        Pi = np.linalg.inv(P)
        d = np.minimum(eq - lo, hi - eq)
        i = int(np.argmin(d * d / np.diag(Pi)))
        top = eq + math.sqrt(g) * Pi[:, i] / math.sqrt(Pi[i, i])
        assert (top - eq) @ P @ (top - eq) == pytest.approx(g, rel=1e-9)
        assert top[i] == pytest.approx(eq[i] + d[i], abs=1e-9)
    assert V.Quadratic(P, hi + 0.1, None).border_level(lo, hi) == 0.0   # eq outside D


def test_the_quadratic_euler_step_is_proved_not_assumed():
    """x' = -3x at dt = 1 maps x to -2x: W = |x|^2 / 6 grows though grad W . F < 0, and
    only the dt^2 F^T P F term says so."""
    import dataclasses
    f = l1_funnel(k=3.0)
    q = V.quadratic_of(f, np.zeros(2))
    assert V.prove_band(q, 0.1, 1e-4, 2.0, (), CFG).proved
    coarse = dataclasses.replace(q, loop=dataclasses.replace(f, system=dataclasses.replace(
        FLAT, dt=1.0)))
    pr = V.prove_band(coarse, 0.1, 1e-4, 2.0, (), cfg(min_width=0.01))
    assert not pr.proved and "decrease" in pr.reason


def test_the_node_proof_links_the_neural_funnel_to_the_switching_ball():
    f = l1_funnel()
    pr = V.prove_node(f, 1.5, np.zeros(2), 0.01, (), CFG)
    assert pr.proved and pr.neural.proved and pr.quadratic.proved and pr.linked
    # the union's inscribed ball: the circle's (about 1), larger than the diamond's
    assert pr.r_in == pytest.approx(pr.quadratic.r_in) and pr.r_in > pr.neural.r_in
    row = V.proof_row(pr, 0.0)
    assert row["neural"]["c0"] < row["neural"]["c"] and row["quadratic"]["g0"] < \
        row["quadratic"]["g"]
    # a switching ball the equilibrium is not in cannot be reached
    off = V.prove_node(f, 1.5, np.array([0.02, 0.0]), 0.01, (), CFG)
    assert not off.proved and off.r_in == 0.0


def test_the_link_fails_when_the_neural_terminal_set_leaves_the_ellipse():
    f = l1_funnel()
    neural = V.prove_neural(f, 1.5, (), cfg(terminal_radius=0.2), keep_leaves=True)
    q = V.quadratic_of(f, np.zeros(2))
    assert V.terminal_inside(neural, q, 0.25)          # {|x|_1 < 0.4} lies in |x| < 1
    assert not V.terminal_inside(neural, q, 0.01)      # but not in |x| < 0.2


# ------------------------------------------------------------------ the paper's claim, robustness

def test_the_papers_claim_is_proved_on_a_true_certificate_and_refuted_on_planted_faults():
    assert V.prove_claim(l1_funnel(), 0.9, 0.05, CFG).status == "proved"
    dip = V.prove_claim(dip_funnel(), 0.9, 0.05, cfg(min_width=2e-4))
    assert dip.status == "refuted" and dip.counterexample["derivative"] >= 0
    assert np.abs(np.asarray(dip.counterexample["x"]) - [0.5, 0.2]).sum() < 2e-3
    # V <= 0 on |x|_1 < 0.1 (z shifted down): refuted inside the annulus, near its inner edge
    f = l1_funnel()
    Wt, b, s = f.z[-1]
    low = V.Funnel(f.z[:-1] + [(Wt, b - 0.1, s)], f.policy, f.eq, f.system)
    bad = V.prove_claim(low, 0.9, 0.05, CFG)
    x = np.asarray(bad.counterexample["x"])
    assert bad.status == "refuted" and bad.counterexample["value"] <= 0
    assert 0.05 <= np.linalg.norm(x) and np.abs(x).sum() <= 0.1


def test_the_tolerated_disturbance_brackets_the_analytic_answer():
    """F = -2x and W = |x|^2 / 4: a disturbance |w_i| <= delta stops the decrease first on
    the diagonal of the smallest ring, |x| = 0.01: delta* = 2 |x|^2 / |x|_1 = sqrt 2 / 100."""
    f = l1_funnel()
    q = V.quadratic_of(f, np.zeros(2))
    g0 = V.quadratic_terminal(q, np.zeros(2), 0.01)
    lo, hi = V.robustness(q, 0.2, g0, 2.0, (), cfg(robustness_steps=8))
    star = math.sqrt(2) * 0.01 * math.sqrt(1 - 1e-6)
    assert 0.7 * star <= lo <= star * (1 - 1e-9) and star * (1 - 1e-12) <= hi <= star * (1 + 1e-6)
    assert not V.prove_band(V.Quadratic(q.P, q.eq, dataclasses_replace(f, delta=hi * 1.01)),
                            0.2, g0, 2.0, (), CFG).proved


def dataclasses_replace(obj, **kw):
    import dataclasses
    return dataclasses.replace(obj, **kw)


# ------------------------------------------------------------------ mutations the tests catch

def enclosure_misses(seed: int = 0) -> dict[str, int]:
    """How many sampled values fall outside the computed bounds, per bound."""
    f, _ = random_funnel(seed)
    rng = np.random.default_rng(500 + seed)
    lo, hi = random_boxes(rng, 150)
    X = inside(rng, lo, hi, 24)
    pts = X.reshape(-1, 2)
    rep = lambda a: np.repeat(a, X.shape[1], axis=0)      # noqa: E731
    _, _, pre = f.z_bounds(lo, hi)
    _, g = V.z_and_grad(f, pts)
    gl, gh = V.gradient_bounds(f.z, pre)
    Fl, Fh = V.closed_loop_bounds(f, lo, hi)
    F = V.closed_loop(f, pts)
    cont, _, _, _ = V.decrease_bounds(f, lo, hi)
    return {"gradient": int(np.sum((g < rep(gl)) | (g > rep(gh)))),
            "closed loop": int(np.sum((F < rep(Fl)) | (F > rep(Fh)))),
            "decrease": int(np.sum((g * F).sum(1) > rep(cont)))}


def test_the_enclosure_check_catches_a_dropped_drift_bound(monkeypatch):
    assert sum(enclosure_misses().values()) == 0
    monkeypatch.setattr(GaussianField, "drift_bounds",
                        lambda self, lo, hi: (np.zeros_like(lo), np.zeros_like(hi)))
    assert enclosure_misses()["closed loop"] > 0


def test_the_enclosure_check_catches_a_gradient_that_ignores_undecided_relus(monkeypatch):
    real = bounds.mul

    def one_sided(al, au, bl, bu):           # every undecided ReLU taken as fully on
        return real(al, au, np.maximum(bl, bu), np.maximum(bl, bu))
    monkeypatch.setattr(bounds, "mul", one_sided)
    assert enclosure_misses()["gradient"] > 0


# ------------------------------------------------------------------ activations as bound objects

def every_activation():
    """The bound object of every activation the policy's params accept, and ReLU (V's)."""
    from lyapgraph.core.params import PPOParams
    from lyapgraph.node.nets import ACTIVATIONS
    import dataclasses
    field = {f.name: f for f in dataclasses.fields(PPOParams)}["activation"]
    names = field.metadata["choices"]
    return {name: V.activation_of(ACTIVATIONS[name]()) for name in names}


def test_every_activation_the_params_accept_has_bounds():
    acts = every_activation()
    assert set(acts) == {"leaky_relu", "relu", "tanh"}
    assert isinstance(acts["tanh"], V.Tanh) and acts["relu"] == V.Leaky(0.0)
    with pytest.raises(ValueError, match="no bounds for"):
        V.layers_of(nn.Sequential(nn.Linear(2, 2), nn.Sigmoid(), nn.Linear(2, 1)))
    with pytest.raises(ValueError, match="no bounds for GELU"):      # only V's last GELU
        V.layers_of(nn.Sequential(nn.Linear(2, 2), nn.GELU(), nn.Linear(2, 1)))
    with pytest.raises(ValueError, match="does not follow a Linear"):
        V.layers_of(nn.Sequential(nn.Linear(2, 2), nn.ReLU(), nn.ReLU(), nn.Linear(2, 1)))


@pytest.mark.parametrize("name", ["leaky_relu", "relu", "tanh"])
def test_each_activations_bounds_enclose_sampled_values(name):
    """Interval image, both relaxation lines and the derivative range against the activation
    at points of each interval (ends included), over narrow and wide intervals on either
    side of 0 and across it."""
    act = every_activation()[name]
    rng = np.random.default_rng(7)
    c = rng.uniform(-6, 6, 3000)
    w = 10.0 ** rng.uniform(-9, 1.2, 3000)
    l, u = c - w, c + w
    l[:50] = u[:50] = c[:50]                                  # point intervals
    t = rng.uniform(0, 1, (3000, 64))
    t[:, 0], t[:, 1] = 0, 1
    x = np.clip(l[:, None] + t * (u - l)[:, None], l[:, None], u[:, None])
    y = act.value(x)
    lo, hi = act.interval(l, u)
    assert np.all((lo[:, None] <= y) & (y <= hi[:, None]))
    a_lo, b_lo, a_up, b_up = act.relax(l, u)
    assert np.all(a_lo[:, None] * x + b_lo[:, None] <= y + 1e-15 * (1 + np.abs(x)))
    assert np.all(y <= a_up[:, None] * x + b_up[:, None] + 1e-15 * (1 + np.abs(x)))
    s_lo, s_hi = act.derivative(l, u)
    d = act.grad(x)
    assert np.all((s_lo[:, None] <= d) & (d <= s_hi[:, None]))


def test_tanh_relaxation_is_tight_on_one_side_of_zero():
    """On a concave piece (l >= 0) the chord is the lower line and on a convex one (u <= 0)
    the upper; the other line is the tangent parallel to it, |tanh''| w^2 / 8 away at most
    (|tanh''| < 0.77)."""
    act = V.Tanh()
    l, u = np.array([0.2, 1.0, -3.0, -0.41]), np.array([1.5, 1.01, -0.4, -0.4])
    a, b_lo, _, b_hi = act.relax(l, u)
    chord = np.where(l >= 0, a * l + b_lo, a * l + b_hi)
    assert np.allclose(chord, np.tanh(l), atol=1e-8)
    assert np.all(b_hi - b_lo <= 0.77 * (u - l) ** 2 / 8 + 1e-8)


def test_torch_float32_tanh_is_within_the_bound_the_verifier_allows():
    """The rounding model of V.Tanh.rounding against torch's own float32 tanh on this
    machine: |tanh32(y) - tanh(y)| over float32 inputs y, tiny, moderate and saturated."""
    from lyapgraph.checks.verify.activations import TANH_ABS, TANH_ULPS
    rng = np.random.default_rng(3)
    y = np.concatenate([rng.uniform(-10, 10, 200_000), 10.0 ** rng.uniform(-40, 1, 100_000)
                        * rng.choice([-1, 1], 100_000)]).astype(np.float32)
    t32 = torch.tanh(torch.as_tensor(y)).double().numpy()
    exact = np.tanh(y.astype(np.float64))
    allowed = TANH_ULPS * 2 * V.EPS32 * np.abs(exact) + TANH_ABS
    assert np.all(np.abs(t32 - exact) <= allowed)
    # and the model is not vacuous: torch's error is within one ulp of it on this machine
    ulp = np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
    assert np.max(np.abs(t32 - exact) / ulp) <= 2


def tanh_funnel(seed: int, scale: float = 1.0) -> tuple[V.Funnel, nn.Sequential]:
    """A random funnel whose z net and policy both have tanh hidden layers."""
    torch.manual_seed(seed)
    z = make_mlp(2, [8, 8], 1, nn.Tanh, nn.GELU)
    pol = make_mlp(2, [8, 8], 2, nn.Tanh)
    with torch.no_grad():
        for p in list(z.parameters()) + list(pol.parameters()):
            p.mul_(scale * 2)
    eq = np.random.default_rng(seed).uniform(-3, 3, 2)
    return V.Funnel(V.layers_of(z), V.layers_of(pol), eq, SYSTEM), pol


@pytest.mark.parametrize("seed", range(6))
def test_every_bound_of_a_tanh_net_encloses_sampled_values(seed):
    f, pol = tanh_funnel(seed)
    assert all(isinstance(a, V.Tanh) for _, _, a in f.z[:-1] + f.policy[:-1])
    rng = np.random.default_rng(700 + seed)
    lo, hi = random_boxes(rng, 150)
    X = inside(rng, lo, hi, 24)
    k = X.shape[1]
    pts = X.reshape(-1, 2)
    rep = lambda a: np.repeat(a, k, axis=0)      # noqa: E731
    zl, zu, pre = f.z_bounds(lo, hi)
    z, g = V.z_and_grad(f, pts)
    assert np.all((rep(zl) <= z) & (z <= rep(zu)))
    cl, cu = V.crown(f.z, lo - f.eq, hi - f.eq, pre)
    assert np.all((rep(cl[:, 0]) <= z) & (z <= rep(cu[:, 0])))
    gl, gh = V.gradient_bounds(f.z, pre)
    assert np.all((rep(gl) <= g) & (g <= rep(gh)))
    Fl, Fh = V.closed_loop_bounds(f, lo, hi)
    with torch.no_grad():
        a32 = pol(torch.as_tensor(pts / SYSTEM.bound, dtype=torch.float32)).double().numpy()
    F32 = SYSTEM.drift(pts) + SYSTEM.u_max * np.clip(a32, -1, 1)
    for FF in (V.closed_loop(f, pts), F32):
        assert np.all((rep(Fl) <= FF) & (FF <= rep(Fh)))
    cont, euler, _, _ = V.decrease_bounds(f, lo, hi)
    dv = (g * V.closed_loop(f, pts)).sum(1)
    assert np.all(dv <= rep(cont))
    dz = V.z_and_grad(f, pts + SYSTEM.dt * V.closed_loop(f, pts))[0] - z
    assert np.all(dz <= SYSTEM.dt * rep(euler) + 1e-12)
    dlo, dhi = V.directional_bounds(f.z, pre, Fl, Fh)
    assert np.all((rep(dlo) <= dv) & (dv <= rep(dhi)))


def test_the_policy_rounding_of_a_tanh_net_bounds_float32_against_exact():
    f, pol = tanh_funnel(4, scale=3.0)
    rng = np.random.default_rng(0)
    lo, hi = random_boxes(rng, 50)
    X = inside(rng, lo, hi, 40).reshape(-1, 2)
    lo, hi = np.concatenate([lo, X]), np.concatenate([hi, X])      # and points
    olo, ohi = lo / SYSTEM.bound, hi / SYSTEM.bound
    _, _, pre = V.ibp(f.policy, olo, ohi)
    err = V.policy_rounding(f.policy, olo, ohi, pre)
    x = np.concatenate([X, X]) / SYSTEM.bound
    with torch.no_grad():
        a32 = pol(torch.as_tensor(x, dtype=torch.float32)).double().numpy()
    gap = np.abs(a32 - V.forward(f.policy, x))
    box = np.concatenate([np.repeat(np.arange(50), 40), 50 + np.arange(len(X))])
    assert np.all(gap <= err[box]) and np.all(err < 1e-3)
    assert gap.max() > 0                       # float32 does round here


def tanh_stripe_funnel(push: float = 2.0) -> V.Funnel:
    """z = |x|_1 and a tanh policy a = -tanh(2 x) (|x|_1 decreases everywhere but at 0),
    plus, for ``push`` > 0, a planted stripe 0.499 < x1 < 0.501 where a tanh bump adds
    ``push`` to a1: the input saturates outward there and z rises."""
    s, sig, p1, w = 2.0, 2e4, 0.5, 1e-3
    first = [[s, 0], [0, s], [sig, 0], [sig, 0]]
    b1 = [0, 0, sig * (w - p1), sig * (-w - p1)]
    out = [[-1, 0, push / 2, -push / 2], [0, -1, 0, 0]]
    pol = [(np.asarray(first, float).T, np.asarray(b1, float), V.Tanh()),
           (np.asarray(out, float).T, np.zeros(2), V.IDENTITY)]
    return V.Funnel(l1_funnel().z, pol, np.zeros(2), FLAT)


def test_a_tanh_policy_is_proved_and_a_planted_tanh_stripe_is_found():
    assert V.prove_band(tanh_stripe_funnel(0.0), 0.95, 0.05, 2.0, (), CFG).proved
    pr = V.prove_band(tanh_stripe_funnel(), 0.95, 0.05, 2.0, (), cfg(min_width=2e-4))
    assert not pr.proved and pr.reason == "counterexample"
    x = np.asarray(pr.counterexample["x"])
    assert abs(x[0] - 0.5) < 1.5e-3 and pr.counterexample["derivative"] >= 0
    top = V.prove_top(tanh_stripe_funnel(), 0.05, 2.0, (), cfg(min_width=2e-4))
    assert top.proved and top.zc <= top.counterexample["value"] < 0.5 + 1e-3 + 1e-9


def test_the_digest_records_each_layers_activation():
    torch.manual_seed(0)
    a = make_mlp(2, [4], 2, nn.Tanh)
    b = make_mlp(2, [4], 2, nn.LeakyReLU)
    b.load_state_dict(a.state_dict())
    z = l1_funnel().z
    fa = V.Funnel(z, V.layers_of(a), np.zeros(2), FLAT)
    fb = V.Funnel(z, V.layers_of(b), np.zeros(2), FLAT)
    assert V.funnel_digest(fa, 1.0, np.zeros(2)) != V.funnel_digest(fb, 1.0, np.zeros(2))


# ------------------------------------------------------------------ n dimensions


from linear_system import LinearPlant, rim_steps  # noqa: E402
from lyapgraph.systems import ball_volume  # noqa: E402


Linear = LinearPlant


CHAIN = Linear()
DIAGONAL = Linear(A=((-1.0, 0.0, 0.0), (0.0, -2.0, 0.0), (0.0, 0.0, 0.5)))


def linear_funnel(system: Linear, k: float) -> V.Funnel:
    """u = -k x3 as the kit holds a policy (u = u_max clip(mu(x / bound)), mu one Linear
    layer), and z = |x|_1 (a ReLU net of the six half-axes)."""
    mu = nn.Linear(3, 1)
    with torch.no_grad():
        mu.weight.copy_(torch.tensor([[0.0, 0.0, -k * system.bound / system.u_max]]))
        mu.bias.zero_()
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    z = layers((axes, [0] * 6, 0.0), ([[1] * 6], [0], None))
    return V.Funnel(z, V.layers_of(nn.Sequential(mu)), np.zeros(3), system)


def test_the_split_of_a_box_halves_its_widest_coordinate_against_the_regions():
    lo, hi = np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.5]])
    cl, ch = V.split(lo, hi, np.array([4.0, 1.0, 1.0]))     # x1 is the narrowest against D
    assert np.allclose(cl, [[0, 0, 0], [0, 0.25, 0]]) and np.allclose(ch, [[1, .25, .5],
                                                                            [1, .5, .5]])
    g_lo, g_hi = V.initial_grid(np.full(3, -1.0), np.full(3, 1.0))
    assert len(g_lo) == 4 ** 3 and np.allclose(g_hi - g_lo, 0.5)
    # in the plane: the four quarters, as every stored proof was made
    q_lo, q_hi = V.split(np.zeros((1, 2)), np.ones((1, 2)), np.ones(2))
    assert q_lo.tolist() == [[0, 0], [0.5, 0], [0, 0.5], [0.5, 0.5]]


def test_quadratic_bounds_in_three_dimensions_enclose_sampled_values():
    f = linear_funnel(CHAIN, 2.0)
    rng = np.random.default_rng(4)
    M = rng.normal(size=(3, 3))
    q = V.Quadratic(M @ M.T + 0.1 * np.eye(3), rng.uniform(-0.2, 0.2, 3), f)
    c = rng.uniform(-0.9, 0.9, (300, 3))
    w = 10.0 ** rng.uniform(-3, -0.5, (300, 1)) * rng.uniform(0.3, 1, (300, 3))
    lo, hi = c - w, c + w
    t = rng.uniform(0, 1, (300, 16, 3))
    pts = (lo[:, None] + t * (hi - lo)[:, None]).reshape(-1, 3)
    rep = lambda a: np.repeat(a, 16, axis=0)      # noqa: E731
    wl, wu = q.bounds(lo, hi)
    wv, dw = q.at(pts)
    assert np.all((rep(wl) <= wv) & (wv <= rep(wu)))
    cont, euler = q.decrease_bounds(lo, hi)
    assert np.all(dw <= rep(cont))
    step = pts + CHAIN.dt * V.closed_loop(f, pts)
    assert np.all(q.at(step)[0] - wv <= rep(euler) + 1e-12)


def test_a_three_state_linear_loop_is_proved_up_to_its_lyapunov_level():
    """u = -2 x3 gives the Hurwitz A_cl = [[-1, 1, 0], [0, -1, 1], [0, 0, -1.5]]; W = x' P x
    with A_cl' P + P A_cl = -I. |u| <= 2 < u_max on the box, so the loop is linear there
    and W decreases everywhere in it: the largest proved level is the largest ellipsoid in
    the box [-1, 1]^3, g* = min_i 1 / (P^-1)_ii, reached from below."""
    f = linear_funnel(CHAIN, 2.0)
    A_cl = np.array([[-1.0, 1, 0], [0, -1, 1], [0, 0, -1.5]])
    q = V.quadratic_of(f, np.array([0.01, -0.02, 0.01]))
    assert np.abs(q.eq).max() < 1e-9
    assert np.allclose(A_cl.T @ q.P + q.P @ A_cl, -np.eye(3), atol=1e-6)
    g_star = 1 / np.diag(np.linalg.inv(q.P)).max()
    c3 = cfg(min_width=0.005)
    pr = V.prove_quadratic(q, np.zeros(3), 0.2, 2.0, (), c3)
    assert pr.proved, pr.reason
    assert 0.95 * g_star < pr.zc <= g_star
    lmin, lmax = q.lam
    assert pr.r_in == pytest.approx(np.sqrt(pr.zc / lmax), rel=1e-8)
    assert pr.area == pytest.approx(4 / 3 * np.pi * pr.zc ** 1.5 / np.sqrt(np.linalg.det(q.P)))
    assert ball_volume(1.0, 3) == pytest.approx(4 / 3 * np.pi)
    # the step bound holds for the slowest of the starts on the ellipsoid's rim
    steps, _ = rim_steps(q, pr, f, 200, 20000)
    assert steps.max() <= pr.steps < np.inf
    # above g*, the ellipsoid leaves the box: refused
    assert not V.prove_band(q, 1.02 * g_star, pr.zc0, 2.0, (), c3, measure=False,
                            count_steps=False).proved


def test_a_destabilising_gain_is_refused_in_three_dimensions():
    """u = -0.25 x3 leaves x3' = 0.25 x3: the closed loop is not Hurwitz (the node's
    quadratic part is refused), and the good loop's W is refused on the bad loop with a
    point where W does not decrease."""
    good, bad = linear_funnel(CHAIN, 2.0), linear_funnel(CHAIN, 0.25)
    assert V.quadratic_of(bad, np.zeros(3)) is None
    node = V.prove_node(bad, 2.0, np.zeros(3), 0.05, (), cfg(min_width=0.02))
    assert not node.proved and "Hurwitz" in node.quadratic.reason
    q = V.quadratic_of(good, np.zeros(3))
    pr = V.prove_band(V.Quadratic(q.P, q.eq, bad), 0.5 * q.lam[0], 1e-4, 2.0, (),
                      cfg(min_width=0.02), measure=False, count_steps=False)
    assert not pr.proved and pr.reason == "counterexample"
    x = np.asarray(pr.counterexample["x"])
    assert 2 * x @ q.P @ V.closed_loop(bad, x[None])[0] >= 0


def test_the_neural_prover_works_in_three_dimensions():
    """A diagonal loop diag(-1, -2, -1.5) and z = |x|_1: the octahedron {z < c} decreases
    everywhere and leaves the box [-1, 1]^3 at c = 1; with u = -0.25 x3 it does not."""
    c3 = cfg(min_width=0.01)
    pr = V.prove_neural(linear_funnel(DIAGONAL, 2.0), 1.0, (), c3)
    assert pr.proved and 0.9 < pr.zc <= 1.0 + 1e-9, pr.reason
    assert pr.r_in <= pr.zc / np.sqrt(3) + 1e-9 and pr.r_in > 0.45
    bad = V.prove_band(linear_funnel(DIAGONAL, 0.25), 0.9, 0.05, 1.0, (), c3)
    assert not bad.proved and bad.reason == "counterexample"
    x = np.asarray(bad.counterexample["x"])
    assert x[2] * V.closed_loop(linear_funnel(DIAGONAL, 0.25), x[None])[0, 2] > 0


def test_an_obstacle_is_a_cylinder_over_the_drawn_plane():
    """A disc about (0.7, 0) in the (x1, x2) plane: the octahedron is refused once it
    reaches the cylinder |(x1, x2) - (0.7, 0)| < 0.1, at |x|_1 = 0.6, whatever x3."""
    f = linear_funnel(DIAGONAL, 2.0)
    ob = (Obstacle((0.7, 0.0), 0.1, 0.5),)
    c3 = cfg(min_width=0.01)
    assert V.prove_band(f, 0.55, 0.2, 1.0, ob, c3, measure=False, count_steps=False).proved
    out = V.prove_band(f, 0.65, 0.2, 1.0, ob, c3, measure=False, count_steps=False)
    assert not out.proved and "obstacle" in out.reason
    assert V.prove_band(f, 0.65, 0.2, 1.0, (), c3, measure=False, count_steps=False).proved
