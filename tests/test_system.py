import numpy as np
import torch

from lyapgraph.systems import sample_shell


def test_drift_is_gradient_of_potential(params):
    rng = np.random.default_rng(0)
    x = rng.uniform(-5, 5, (50, 2))
    h = 1e-6
    fd = np.stack([(params.system.potential(x + h * e)
                    - params.system.potential(x - h * e)) / (2 * h)
                   for e in np.eye(2)], -1)
    np.testing.assert_allclose(params.system.drift(x), fd, atol=1e-8)


def test_potential_matches_paper_table_at_a_mean(params):
    # At mu_1 the first Gaussian contributes a_1 exactly; the minus sign makes the others decay.
    g = np.asarray(params.system.gaussians)
    x = g[:1, 1:3]
    expect = sum(a * np.exp(-((x[0] - m) ** 2).sum() / (2 * s ** 2))
                 for a, *m, s in g.tolist())
    assert np.isclose(params.system.potential(x)[0], expect)
    assert abs(params.system.potential(np.array([[50.0, 50.0]]))[0]) < 1e-12


def test_numpy_and_torch_agree(params):
    x = np.random.default_rng(1).uniform(-5, 5, (20, 2))
    u = np.random.default_rng(2).uniform(-1, 1, (20, 2))
    xt = torch.as_tensor(x, dtype=torch.float64)
    ut = torch.as_tensor(u, dtype=torch.float64)
    out = params.system.step(xt, ut)
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.numpy(), params.system.step(x, u), atol=1e-12)


def test_drift_is_small_next_to_control_bound(params):
    # max |f| = 0.1093 (at about [0, 2.5]); the env's observation bound relies on < 0.11
    g = np.linspace(-30, 30, 601)
    x = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    assert np.linalg.norm(params.system.drift(x), axis=1).max() < 0.11


def test_step_saturates_control(params):
    x = np.zeros((1, 2))
    big = params.system.step(x, np.array([[10.0, -10.0]]))
    edge = params.system.step(x, np.array([[0.5, -0.5]]))
    np.testing.assert_allclose(big, edge)


def test_sample_disc_stays_in_annulus():
    rng = np.random.default_rng(0)
    for by in ("area", "radius"):
        pts = sample_shell(rng, np.array([1.0, -2.0]), 0.5, 1.5, 1000, by, 2)
        r = np.linalg.norm(pts - [1.0, -2.0], axis=1)
        assert r.min() >= 0.5 and r.max() <= 1.5
    # by area: half the points beyond the radius that halves the area
    pts = sample_shell(rng, np.zeros(2), 0.0, 1.0, 20000, "area", 2)
    assert abs(np.mean(np.linalg.norm(pts, axis=1) < np.sqrt(0.5)) - 0.5) < 0.02


def test_drift_bounds_enclose_every_sampled_value_and_shrink_to_the_point():
    from conftest import SYSTEM
    rng = np.random.default_rng(0)
    centers = rng.uniform(-5, 5, size=(2000, 2))
    widths = 10.0 ** rng.uniform(-4, 0.5, size=(2000, 1)) * rng.uniform(0.2, 1, size=(2000, 2))
    lo, hi = centers - widths, centers + widths
    f_lo, f_hi = SYSTEM.drift_bounds(lo, hi)
    assert np.all(f_lo <= f_hi)
    for _ in range(20):                 # corners included: the extremes often sit there
        t = rng.uniform(0, 1, size=lo.shape)
        t[:, 0] = np.where(rng.uniform(size=len(t)) < 0.2, rng.integers(0, 2, len(t)), t[:, 0])
        f = SYSTEM.drift(lo + t * (hi - lo))
        assert np.all((f_lo <= f) & (f <= f_hi))
    # a degenerate box gives the point's value; small boxes give tight bounds
    x = rng.uniform(-5, 5, size=(100, 2))
    p_lo, p_hi = SYSTEM.drift_bounds(x, x)
    np.testing.assert_allclose(p_lo, SYSTEM.drift(x), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(p_hi, SYSTEM.drift(x), rtol=1e-10, atol=1e-14)
    s_lo, s_hi = SYSTEM.drift_bounds(x - 1e-3, x + 1e-3)
    assert np.max(s_hi - s_lo) < 1e-3         # |grad f| < 0.25 on the box: width ~ 2e-3 * 0.25
