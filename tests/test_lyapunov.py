"""Lyapunov and radius code against systems whose region of attraction is known in closed form."""

import dataclasses

import numpy as np
import pytest
import torch

from lyapgraph.node.lyapunov import (certify_radius, counterexamples, fit_lyapunov,
                                     fused_step, lie_derivative, lyapunov_check,
                                     lyapunov_weights, sublevel_region, violations)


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


@pytest.mark.parametrize("hidden", [(100, 100), (8, 6, 4)])
def test_the_compiled_fit_is_the_step_by_step_fit_float_for_float(tiny, hidden):
    """The default fit runs whole epochs compiled (TorchScript); a fit through fused_step one
    call a step, and risk_gradient's compiled arithmetic against the same function run as
    Python, give every float the same: the compiled path changes the speed, not the net."""
    from lyapgraph.node import lyapunov as LY
    kernel, epoch = LY._compiled()
    assert isinstance(kernel, torch.jit.ScriptFunction)      # the fast path is really taken
    assert isinstance(epoch, torch.jit.ScriptFunction)
    cfg = dataclasses.replace(tiny.node.lyapunov, hidden=hidden, epochs=3, n_samples=300,
                              margin=0.1, derivative="autograd")
    rng = np.random.default_rng(5)
    x = rng.uniform(-1.5, 1.5, (300, 2))
    xd = -x + 0.3 * np.sin(3 * x[:, ::-1])
    V, compiled = fit_lyapunov(x, xd, np.array([0.1, -0.1]), cfg, seed=4)
    W, stepwise = fit_lyapunov(x, xd, np.array([0.1, -0.1]), cfg, seed=4, make_step=fused_step)
    np.testing.assert_array_equal(compiled, stepwise)
    for a, b in zip(V.state_dict().values(), W.state_dict().values()):
        assert torch.equal(a, b)
    xs = torch.as_tensor(x[:32], dtype=torch.float32)
    xds = torch.as_tensor(xd[:32], dtype=torch.float32)
    lin = [m for m in V.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        args = (xs - V.equilibrium, xds, [m.weight for m in lin], [m.bias for m in lin], 0.1)
        (l1, g1), (l2, g2) = kernel(*args), LY._risk_terms(*args)
    assert torch.equal(l1, l2) and all(torch.equal(a, b) for a, b in zip(g1, g2))


def _cubic_values():
    """x' = -x (1 - |x|^2) with V = |x|^2: dV >= 0 exactly where |x| >= 1."""
    flow = lambda x: -x * (1 - (x ** 2).sum(-1, keepdims=True))  # noqa: E731
    return lyapunov_check(quad(np.eye(2)), flow)


def test_violations_are_the_states_the_radius_search_would_find_wrong(roa):
    """Every annulus up to eta_ub drawn as the radius search draws it: the violations are
    exactly the drawn states with |x| >= 1 (the oracle), none inside the unit disc."""
    values = _cubic_values()
    bad = violations(values, np.zeros(2), roa, 0.01, np.random.default_rng(4))
    r = np.linalg.norm(bad, axis=1)
    assert len(bad) > 0 and (r >= 1.0 - 1e-9).all() and (r <= roa.eta_ub + 1e-9).all()
    # the same draws, replayed: the violations are all of those outside the unit disc
    rng, drawn, eta = np.random.default_rng(4), [], 0.0
    from lyapgraph.systems import sample_shell
    while eta < roa.eta_ub - 1e-12:
        drawn.append(sample_shell(rng, np.zeros(2), max(eta, 0.01), eta + roa.d_eta,
                                  roa.n_check, "area", 2))
        eta += roa.d_eta
    drawn = np.concatenate(drawn)
    far = lambda x: x[np.abs(np.linalg.norm(x, axis=1) - 1.0) > 1e-4]  # noqa: E731
    # (float32 rounding decides the states on the unit circle itself)
    expected = far(drawn)[np.linalg.norm(far(drawn), axis=1) > 1.0]
    assert far(bad).shape == expected.shape and np.allclose(far(bad), expected, atol=1e-12)
    assert len(violations(lyapunov_check(quad(np.eye(2)), lambda x: -x), np.zeros(2), roa,
                          0.01, np.random.default_rng(4))) == 0


def test_counterexamples_are_capped_and_their_copies_stay_near(tiny, roa):
    lc = dataclasses.replace(tiny.node.lyapunov, counterexamples=50, ce_copies=3,
                             ce_jitter=0.01)
    ce = counterexamples(_cubic_values(), np.zeros(2), roa, lc, np.random.default_rng(2))
    assert ce.shape == (50 * 4, 2)
    origins, copies = ce[:50], ce[50:].reshape(50, 3, 2)
    assert (np.linalg.norm(origins, axis=1) >= 1.0 - 1e-9).all()
    assert (np.abs(copies - origins[:, None]) < 6 * 0.01).all()
    again = counterexamples(_cubic_values(), np.zeros(2), roa, lc, np.random.default_rng(2))
    assert np.array_equal(ce, again)                     # determined by the generator


@pytest.mark.parametrize("refit", ["fresh", "counterexamples"])
def test_a_refit_trains_on_from_the_net_it_failed_with(tiny, refit):
    """A node that no fit can pass (eta_lb = eta_ub) runs every restart. With refit
    'counterexamples' each restart starts from the net before it and trains refit_epochs
    over a training set that grows by its counterexamples; with 'fresh' each starts anew on
    n_samples states. Either way the node is the same when made twice."""
    from lyapgraph.node.ppo import PolicyController
    from lyapgraph.node.synthesis import certify_node, train_policies
    lc = dataclasses.replace(tiny.node.lyapunov, refit=refit, restarts=2, refit_epochs=3)
    cfg = dataclasses.replace(tiny.node, lyapunov=lc,
                              roa=dataclasses.replace(tiny.node.roa, eta_lb=tiny.node.roa.eta_ub))
    (t,) = train_policies([(1.0, 1.0)], [3], tiny.system, cfg.env, cfg.ppo)
    fits = []

    def spy(V, lc_):
        fits.append({"V": V, "start": lyapunov_weights(V), "epochs": lc_.epochs, "seen": 0})
        # the first fit leaves its initial weights (a net wrong in places, so the radius
        # search finds counterexamples); the others train
        inner = fused_step(V, lc_) if len(fits) > 1 else (lambda x, xdot: 0.0)

        def step(x, xdot):
            fits[-1]["seen"] += len(x)
            return inner(x, xdot)
        return step

    def made():
        fits.clear()
        return certify_node(np.array([1.0, 1.0]), t.policy, t.curve, tiny.system, cfg, 3,
                            0.0, spy)
    node = made()
    assert not node.accepted and node.lyapunov_fits == 3 and len(fits) == 3
    assert len(node.lyapunov_loss) == lc.epochs
    sizes = [f["seen"] // f["epochs"] for f in fits]
    for before, f in zip(fits, fits[1:]):
        same = all(torch.equal(a, b) for a, b in
                   zip(lyapunov_weights(before["V"]).values(), f["start"].values()))
        assert same == (refit == "counterexamples")
        assert f["epochs"] == (lc.refit_epochs if refit == "counterexamples" else lc.epochs)
    if refit == "counterexamples":
        assert sizes[0] == lc.n_samples and sizes[0] < sizes[1] <= sizes[2]
    else:
        assert sizes == [lc.n_samples] * 3
    again = made()
    assert again.radius == node.radius and np.array_equal(again.lyapunov_loss,
                                                          node.lyapunov_loss)
    assert isinstance(node.controller, PolicyController)
