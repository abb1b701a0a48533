import numpy as np
import torch

from lyapgraph import system


def test_drift_is_gradient_of_potential(params):
    rng = np.random.default_rng(0)
    x = rng.uniform(-5, 5, (50, 2))
    h = 1e-6
    fd = np.stack([(system.potential(x + h * e, params.system)
                    - system.potential(x - h * e, params.system)) / (2 * h)
                   for e in np.eye(2)], -1)
    np.testing.assert_allclose(system.drift(x, params.system), fd, atol=1e-8)


def test_potential_matches_paper_table_at_a_mean(params):
    # At mu_1 the first Gaussian contributes a_1 exactly; the minus sign makes the others decay.
    g = np.asarray(params.system.gaussians)
    x = g[:1, 1:3]
    expect = sum(a * np.exp(-((x[0] - m) ** 2).sum() / (2 * s ** 2))
                 for a, *m, s in g.tolist())
    assert np.isclose(system.potential(x, params.system)[0], expect)
    assert abs(system.potential(np.array([[50.0, 50.0]]), params.system)[0]) < 1e-12


def test_numpy_and_torch_agree(params):
    x = np.random.default_rng(1).uniform(-5, 5, (20, 2))
    u = np.random.default_rng(2).uniform(-1, 1, (20, 2))
    xt = torch.as_tensor(x, dtype=torch.float64)
    ut = torch.as_tensor(u, dtype=torch.float64)
    out = system.step(xt, ut, params.system)
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.numpy(), system.step(x, u, params.system), atol=1e-12)


def test_drift_is_small_next_to_control_bound(params):
    # max |f| = 0.1093 (at about [0, 2.5]); the env's observation bound relies on < 0.11
    g = np.linspace(-30, 30, 601)
    x = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    assert np.linalg.norm(system.drift(x, params.system), axis=1).max() < 0.11


def test_step_saturates_control(params):
    x = np.zeros((1, 2))
    big = system.step(x, np.array([[10.0, -10.0]]), params.system)
    edge = system.step(x, np.array([[0.5, -0.5]]), params.system)
    np.testing.assert_allclose(big, edge)


def test_sample_disc_stays_in_annulus():
    rng = np.random.default_rng(0)
    for by in ("area", "radius"):
        pts = system.sample_disc(rng, np.array([1.0, -2.0]), 0.5, 1.5, 1000, by)
        r = np.linalg.norm(pts - [1.0, -2.0], axis=1)
        assert r.min() >= 0.5 and r.max() <= 1.5
    # by area: half the points beyond the radius that halves the area
    pts = system.sample_disc(rng, np.zeros(2), 0.0, 1.0, 20000)
    assert abs(np.mean(np.linalg.norm(pts, axis=1) < np.sqrt(0.5)) - 0.5) < 0.02
