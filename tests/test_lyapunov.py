"""Lyapunov and radius code against systems whose region of attraction is known in closed form."""

import dataclasses

import numpy as np
import pytest
import torch

from lyapgraph.node.lyapunov import (certify_radius, fit_lyapunov, lie_derivative, lyapunov_check,
                                sublevel_region)


def quad(P):
    P = torch.as_tensor(P, dtype=torch.float32)
    return lambda x: torch.einsum("bi,ij,bj->b", x, P.to(x.dtype), x)


@pytest.fixture
def roa(tiny):
    return dataclasses.replace(tiny.node.roa, eta_ub=2.0, d_eta=0.05, n_check=500)


def test_linear_system_is_certified_to_the_upper_bound(roa):
    values = lyapunov_check(quad(np.eye(2)), lambda x: -x)
    assert certify_radius(values, np.zeros(2), roa, 0.01, np.random.default_rng(0)) == 2.0


def test_cubic_system_radius_is_one(roa):
    # x' = -x (1 - |x|^2): V = |x|^2 gives dV = -2|x|^2 (1 - |x|^2) < 0 exactly for |x| < 1.
    flow = lambda x: -x * (1 - (x ** 2).sum(-1, keepdims=True))  # noqa: E731
    eta = certify_radius(lyapunov_check(quad(np.eye(2)), flow), np.zeros(2), roa, 0.01,
                         np.random.default_rng(0))
    assert eta == pytest.approx(1.0, abs=1e-9)


def test_center_offset_is_respected(roa):
    c = np.array([2.0, -1.0])
    flow = lambda x: -(x - c) * (1 - ((x - c) ** 2).sum(-1, keepdims=True) / 0.25)  # noqa: E731
    V = lambda x: ((x - torch.as_tensor(c, dtype=x.dtype)) ** 2).sum(-1)  # noqa: E731
    eta = certify_radius(lyapunov_check(V, flow), c, roa, 0.01, np.random.default_rng(0))
    assert eta == pytest.approx(0.5, abs=1e-9)


def test_trivial_V_is_never_certified(roa):
    zero = lambda x: 0.0 * x.sum(-1)  # noqa: E731
    assert certify_radius(lyapunov_check(zero, lambda x: -x), np.zeros(2), roa, 0.01,
                          np.random.default_rng(0)) == 0.0


def test_finite_difference_approaches_autograd():
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(2, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))
    V = lambda x: net(x).squeeze(-1)  # noqa: E731
    x = torch.randn(16, 2)
    xd = torch.randn(16, 2)
    _, a = lie_derivative(V, x, xd, "autograd")
    _, f = lie_derivative(V, x, xd, "finite_difference", 1e-3)
    torch.testing.assert_close(a, f, atol=5e-3, rtol=5e-2)


def test_sublevel_set_of_anisotropic_quadratic():
    # V = x1^2 + 4 x2^2 on the ball of radius 1: c = min on circle = 1, {V < 1} holds the ball
    # of radius 1/2 and no larger one.
    P = np.diag([1.0, 4.0])
    V = lambda x: np.einsum("bi,ij,bj->b", x, P, x)  # noqa: E731
    s = sublevel_region(V, np.zeros(2), 1.0, 256, 0.0)
    assert s.level == pytest.approx(1.0)
    assert s.radius == pytest.approx(0.5, abs=1.0 / 256 + 1e-9)
    iso = sublevel_region(lambda x: (x ** 2).sum(-1), np.zeros(2), 1.0, 64, 0.0)
    assert iso.radius == pytest.approx(1.0)


@pytest.mark.parametrize("plain", [False, True])     # written-out gradient, plain PyTorch
def test_fit_learns_a_certifiable_V_for_a_linear_system(tiny, roa, plain):
    from lyapgraph.kit.bench import plain_step
    step = plain_step if plain else None
    cfg = dataclasses.replace(tiny.node.lyapunov, epochs=15, n_samples=400, margin=0.1)
    rng = np.random.default_rng(0)
    r = rng.uniform(0.02, 1.1, 400)
    th = rng.uniform(0, 2 * np.pi, 400)
    x = np.stack([r * np.cos(th), r * np.sin(th)], -1)
    flow = lambda x: -np.asarray(x)  # noqa: E731
    V, loss = fit_lyapunov(x, flow(x), np.zeros(2), cfg, seed=0, make_step=step)
    assert loss[-1] < loss[0]
    eta = certify_radius(lyapunov_check(V, flow), np.zeros(2),
                         dataclasses.replace(roa, eta_ub=1.0), 0.05, np.random.default_rng(1))
    assert eta >= 0.5
    V2, loss2 = fit_lyapunov(x, flow(x), np.zeros(2), cfg, seed=0, make_step=step)
    np.testing.assert_array_equal(loss, loss2)


@pytest.mark.parametrize("hidden", [(100, 100), (8,), (8, 6, 4)])
@pytest.mark.parametrize("margin", [0.0, 0.1])
def test_written_out_risk_gradient_equals_autograd(tiny, hidden, margin):
    """risk_gradient (the fit's path) against autograd's double backward of lyapunov_risk."""
    from lyapgraph.node.lyapunov import LyapunovNet, lyapunov_risk, risk_gradient
    cfg = dataclasses.replace(tiny.node.lyapunov, hidden=hidden, margin=margin,
                              derivative="autograd")
    torch.manual_seed(0)
    V = LyapunovNet(hidden, np.array([0.3, -0.2]))
    with torch.no_grad():
        for p in V.parameters():
            p.add_(0.3 * torch.randn_like(p))
    x = torch.randn(32, 2) * 1.5
    xd = -x * 0.3 + 0.2 * torch.randn(32, 2)
    ref = lyapunov_risk(V, x, xd, cfg)
    expected = torch.autograd.grad(ref, list(V.parameters()))
    loss, grads = risk_gradient(V, x, xd, margin)
    torch.testing.assert_close(loss, ref.detach(), rtol=1e-6, atol=1e-7)
    assert max(float(g.abs().max()) for g in expected) > 1e-2
    for g, e in zip(grads, expected):
        torch.testing.assert_close(g, e, rtol=1e-5, atol=1e-6)


def test_written_out_fit_follows_the_plain_fit(tiny):
    """The fit with risk_gradient + fused Adam against autograd + torch.optim.Adam, same data
    and seed: the first epochs' mean risks agree (later ones drift apart by rounding alone)."""
    cfg = dataclasses.replace(tiny.node.lyapunov, epochs=3, n_samples=256, margin=0.1,
                              derivative="autograd")
    rng = np.random.default_rng(2)
    x = rng.uniform(-1.5, 1.5, (256, 2))
    xd = -x + 0.3 * np.sin(3 * x[:, ::-1])
    _, written = fit_lyapunov(x, xd, np.array([0.1, -0.1]), cfg, seed=4)
    from lyapgraph.kit.bench import plain_step
    _, plain = fit_lyapunov(x, xd, np.array([0.1, -0.1]), cfg, seed=4, make_step=plain_step)
    assert written[0] > 1e-3
    np.testing.assert_allclose(written[:2], plain[:2], rtol=1e-3)
