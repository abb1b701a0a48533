"""Lyapunov network, Lyapunov risk, and the region-of-attraction search (Algorithm 1, steps 2-3).

The network is the paper's n-100-100-1 with ReLU, ReLU, GELU, fed the offset e = x - x_eq from
the closed-loop equilibrium (stored in the state dict). The loss is the Lyapunov risk of Chang
et al. (eq. lyapunov_loss) with an optional margin m (``margin = 0`` is the paper's loss):

    mean( relu(m |e|^2 - V(x)) + relu(dV(x) + m |e|^2) ) + V(x_eq)^2

The margin rules out the trivial minimizer V = 0, and the checks ask for strict inequalities, so a
V that vanishes is never certified. V and dV both vanish at x_eq, so a small ball around it is
left out of the fit and of the checks (``exclude_radius``). dV is the Lie derivative along the
closed-loop velocity estimated from simulator transitions, (x_next - x) / dt: model-free in the
paper's sense. The gradient of V is exact (autograd) unless ``derivative: finite_difference``
asks for the paper's forward differences with step h.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Callable, List, Tuple

import numpy as np
import torch
from torch import nn

from ..core.params import LyapunovParams, RoAParams
from ..systems import sample_shell, sphere_directions
from .nets import linear_layers, make_mlp, mlp_forward


class LyapunovNet(nn.Module):
    """V(x) = net(x - x_eq).  forward: (batch, n) -> (batch,)."""

    def __init__(self, hidden: tuple[int, ...], equilibrium: np.ndarray) -> None:
        super().__init__()
        self.net = make_mlp(len(equilibrium), hidden, 1, nn.ReLU, nn.GELU)
        self.register_buffer("equilibrium", torch.as_tensor(equilibrium, dtype=torch.float32))
        self._layers = linear_layers(self.net)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # the layers called as functions: self.net's kernels, bit for bit, without the
        # Module call per layer (the audit evaluates V at every step of its rollouts)
        e = x - self.equilibrium
        if e.dim() != 2:
            return self.net(e).squeeze(-1)
        return mlp_forward(e, self._layers).squeeze(-1)


def lie_derivative(V: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor,
                   xdot: torch.Tensor, method: str = "autograd", h: float = 1e-3,
                   create_graph: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """(V(x), grad V(x) . xdot), both (batch,). ``method`` 'autograd' or 'finite_difference'."""
    if method == "finite_difference":
        v = V(x)
        dv = torch.zeros_like(v)
        for i in range(x.shape[1]):
            step = torch.zeros_like(x)
            step[:, i] = h
            dv = dv + (V(x + step) - v) / h * xdot[:, i]
        return v, dv
    x = x.detach().requires_grad_(True)
    with torch.enable_grad():
        v = V(x)
        (g,) = torch.autograd.grad(v.sum(), x, create_graph=create_graph)
    return v, (g * xdot).sum(-1)


def lyapunov_risk(V: LyapunovNet, x: torch.Tensor, xdot: torch.Tensor, cfg: LyapunovParams
                  ) -> torch.Tensor:
    """The (margin) Lyapunov risk on a batch; scalar tensor."""
    v, dv = lie_derivative(V, x, xdot, cfg.derivative, cfg.fd_step, create_graph=True)
    e2 = ((x - V.equilibrium) ** 2).sum(-1)
    v0 = V(V.equilibrium[None])[0]
    return (torch.relu(cfg.margin * e2 - v) + torch.relu(dv + cfg.margin * e2)).mean() + v0 ** 2


def _risk_terms(e: torch.Tensor, xdot: torch.Tensor, Ws: List[torch.Tensor],
                bs: List[torch.Tensor], margin: float
                ) -> Tuple[torch.Tensor, List[torch.Tensor]]:
    """:func:`risk_gradient`'s arithmetic on the offsets e = x - x_eq (B, n), for the layers'
    weights Ws and biases bs (ReLU hidden layers, an exact GELU output): -> (loss, [dW, db
    per layer]). Written for TorchScript (:func:`_compiled`); the same ops run uncompiled."""
    B = e.shape[0]
    a = torch.cat([e, e.new_zeros(1, e.shape[1])])        # (B + 1, n): the last row is x_eq
    t = xdot                                              # the tangent, (B, n)
    ins: List[torch.Tensor] = []
    tans: List[torch.Tensor] = []
    masks: List[torch.Tensor] = []
    last = len(Ws) - 1
    for k in range(last):                                 # ReLU layers
        z = torch.addmm(bs[k], a, Ws[k].t())
        mask = z > 0
        ins.append(a)
        tans.append(t)
        masks.append(mask)
        a = torch.relu(z)
        t = torch.mm(t, Ws[k].t()).mul_(mask[:B])
    W = Ws[last]
    z = torch.addmm(bs[last], a, W.t())                   # (B + 1, 1)
    phi = torch.exp(-0.5 * z * z) * 0.3989422804014327   # 1 / sqrt(2 pi) (TorchScript takes
    cdf = 0.5 * (1 + torch.erf(z * 0.7071067811865475))  # no float globals), 1 / sqrt(2)
    v = z * cdf                                           # GELU
    d1 = cdf + z * phi                                    # GELU'
    t3 = torch.mm(t, W.t())                               # (B, 1)
    dv = d1[:B] * t3
    e2 = margin * (e * e).sum(1, keepdim=True)
    r1 = e2 - v[:B]
    r2 = dv + e2
    v0 = v[B]
    loss = (torch.relu(r1) + torch.relu(r2)).mean() + v0[0] * v0[0]
    gv = torch.cat([(r1 > 0).to(z.dtype) * (-1.0 / B), 2 * v0[None]])   # d loss / d V
    gdv = (r2 > 0).to(z.dtype) * (1.0 / B)                              # d loss / d dV
    gz = gv * d1
    gz[:B] += gdv * (phi[:B] * (2 - z[:B] * z[:B])) * t3                  # GELU'' path
    gt = gdv * d1[:B]                                                    # d loss / d t3
    grads: List[torch.Tensor] = [torch.mm(gz.t(), a) + torch.mm(gt.t(), t), gz.sum(0)]
    ga = torch.mm(gz, W)
    gt = torch.mm(gt, W)
    for k in range(last - 1, -1, -1):
        gz = ga.mul_(masks[k])
        gt = gt.mul_(masks[k][:B])
        grads.insert(0, gz.sum(0))
        grads.insert(0, torch.mm(gz.t(), ins[k]) + torch.mm(gt.t(), tans[k]))
        if k > 0:
            ga = torch.mm(gz, Ws[k])
            gt = torch.mm(gt, Ws[k])
    return loss, grads


def _adam_update(params: List[torch.Tensor], grads: List[torch.Tensor],
                 m: List[torch.Tensor], v2: List[torch.Tensor], steps: List[torch.Tensor],
                 lr: float) -> None:
    """One Adam step on all parameters at once, PyTorch's fused kernel (it rounds as
    ``torch.optim.Adam(fused=True)``); ``m``, ``v2``, ``steps``: its state
    (:func:`_adam_state`). Called under ``torch.no_grad()``."""
    for s in steps:
        s += 1
    torch._fused_adam_(params, grads, m, v2, [], steps, lr=lr, beta1=0.9, beta2=0.999,
                       weight_decay=0.0, eps=1e-8, amsgrad=False, maximize=False)


def _adam_state(params: list[torch.Tensor]) -> tuple[list[torch.Tensor], ...]:
    """A fresh Adam state for ``params``: the two moments and the step counts."""
    return ([torch.zeros_like(p) for p in params], [torch.zeros_like(p) for p in params],
            [torch.zeros(()) for _ in params])


def _fit_epoch(X: torch.Tensor, Xd: torch.Tensor, perm: torch.Tensor, batch: int,
               eq: torch.Tensor, Ws: List[torch.Tensor], bs: List[torch.Tensor],
               params: List[torch.Tensor], m: List[torch.Tensor], v2: List[torch.Tensor],
               steps: List[torch.Tensor], lr: float, margin: float) -> float:
    """One epoch of :func:`fit_lyapunov` with the exact Lie derivative: the minibatches of
    ``perm`` in order, each one :func:`_risk_terms` gradient and one fused Adam step, exactly
    as :func:`fused_step` takes them one call at a time. -> the epoch's mean risk."""
    total = 0.0
    N = X.shape[0]
    for start in range(0, N, batch):
        idx = perm[start:start + batch]
        loss, grads = _risk_terms(X[idx] - eq, Xd[idx], Ws, bs, margin)
        _adam_update(params, grads, m, v2, steps, lr)
        total += loss.item() * idx.shape[0]
    return total / N


@functools.cache
def _compiled() -> tuple[Callable, Callable]:
    """(:func:`_risk_terms`, :func:`_fit_epoch`) compiled by TorchScript once a process.
    A fit is some 3,000 steps of a few dozen small tensor ops, so Python's dispatch of each
    op is most of its time; compiled, the same ops run in the same order on the same
    kernels (every float is the same, ``tests/test_lyapunov.py``) in about half the time.
    TorchScript is deprecated in favour of torch.compile, which fuses and so rounds
    differently; a torch without it runs the functions as Python."""
    script = getattr(getattr(torch, "jit", None), "script", None)
    if script is None:
        return _risk_terms, _fit_epoch
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return script(_risk_terms), script(_fit_epoch)


def _layers(V: LyapunovNet) -> list[nn.Linear]:
    """V's linear layers, its activations checked to be what :func:`risk_gradient` covers
    (ReLU hidden layers, an exact GELU output)."""
    lin = [m for m in V.net if isinstance(m, nn.Linear)]
    acts = [m for m in V.net if not isinstance(m, nn.Linear)]
    if (any(not isinstance(m, nn.ReLU) for m in acts[:-1]) or not isinstance(acts[-1], nn.GELU)
            or acts[-1].approximate != "none"):
        raise ValueError("risk_gradient covers ReLU hidden layers and an exact GELU output")
    return lin


def risk_gradient(V: LyapunovNet, x: torch.Tensor, xdot: torch.Tensor, margin: float
                  ) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The risk of :func:`lyapunov_risk` (exact Lie derivative) and its gradient in V's
    parameters, written out: -> (loss, [dW, db per layer]), without autograd.

    dV = grad V(x) . xdot is V's directional derivative, so it is carried as a tangent through
    the ReLU layers (masks fixed, ReLU'' = 0) and GELU' of the output; its parameter gradient
    then needs GELU'' = phi (2 - z^2) and the tangents' own matrix products. The equilibrium
    row (e = 0, for the V(x_eq)^2 term) rides along as one more row of the batch. Equal to
    autograd's double backward up to float32 rounding (``tests/test_lyapunov.py``), without
    building autograd's graph of small nodes at every step (:func:`_risk_terms`, compiled).
    """
    lin = _layers(V)
    kernel, _ = _compiled()
    with torch.no_grad():
        return kernel(x - V.equilibrium, xdot, [m.weight for m in lin], [m.bias for m in lin],
                      float(margin))


Step = Callable[[torch.Tensor, torch.Tensor], float]
"""one optimizer step on a batch (states, velocities) -> the batch's risk before the step"""

StepFactory = Callable[["LyapunovNet", LyapunovParams], Step]
"""builds the optimizer step for a fresh net (the library's :func:`fused_step`, or another
implementation of the same fit, e.g. the benchmark's plain PyTorch reference)"""


def fit_lyapunov(x: np.ndarray, xdot: np.ndarray, equilibrium: np.ndarray, cfg: LyapunovParams,
                 seed: int, make_step: StepFactory | None = None,
                 init: dict[str, torch.Tensor] | None = None
                 ) -> tuple[LyapunovNet, np.ndarray]:
    """Train V on states x (N, n) with closed-loop velocities xdot (N, n).

    Returns the net and the mean risk of each epoch, (epochs,). Deterministic for a seed.
    Each epoch visits the states in a fresh random order, in minibatches of ``cfg.batch_size``,
    each one step of ``make_step(V, cfg)`` (default :func:`fused_step`). ``init``: the
    weights the fit starts from (a neighbour's net, ``V.net``'s state dict), else the seed's
    initial weights.
    """
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    V = LyapunovNet(cfg.hidden, equilibrium)
    if init is not None:
        V.net.load_state_dict(init)
    X = torch.as_tensor(x, dtype=torch.float32)
    Xd = torch.as_tensor(xdot, dtype=torch.float32)
    losses = np.zeros(cfg.epochs)
    if make_step is None and cfg.derivative == "autograd":
        # the library's step, a whole epoch at a time (:func:`_fit_epoch`, compiled)
        lin = _layers(V)
        _, epoch_fn = _compiled()
        params = list(V.parameters())
        m, v2, steps = _adam_state(params)
        Ws, bs = [t.weight for t in lin], [t.bias for t in lin]
        with torch.no_grad():
            for epoch in range(cfg.epochs):
                perm = torch.randperm(len(X), generator=gen)
                losses[epoch] = epoch_fn(X, Xd, perm, cfg.batch_size, V.equilibrium, Ws, bs,
                                         params, m, v2, steps, cfg.learning_rate,
                                         float(cfg.margin))
        return V.eval(), losses
    step = (make_step or fused_step)(V, cfg)
    for epoch in range(cfg.epochs):
        perm = torch.randperm(len(X), generator=gen)
        total = 0.0
        for start in range(0, len(X), cfg.batch_size):
            idx = perm[start:start + cfg.batch_size]
            total += step(X[idx], Xd[idx]) * len(idx)
        losses[epoch] = total / len(X)
    return V.eval(), losses


def fused_step(V: LyapunovNet, cfg: LyapunovParams) -> Step:
    """The library's step: the exact Lie derivative takes :func:`risk_gradient`'s written-out
    gradient (finite differences go through autograd), and Adam is PyTorch's fused kernel on
    all parameters at once (it rounds as ``torch.optim.Adam(fused=True)``)."""
    params = list(V.parameters())
    m, v2, steps = _adam_state(params)

    def step(x: torch.Tensor, xdot: torch.Tensor) -> float:
        if cfg.derivative == "autograd":
            loss, grads = risk_gradient(V, x, xdot, cfg.margin)
        else:
            loss = lyapunov_risk(V, x, xdot, cfg)
            grads = list(torch.autograd.grad(loss, params))
        with torch.no_grad():
            _adam_update(params, grads, m, v2, steps, cfg.learning_rate)
        return float(loss)
    return step


def lyapunov_check(V: Callable[[torch.Tensor], torch.Tensor],
                   closed_loop: Callable[[np.ndarray], np.ndarray], method: str = "autograd",
                   h: float = 1e-3) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Values (V, dV) at states (batch, n) along the closed-loop velocity ``closed_loop(x)``."""
    def values(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = torch.as_tensor(x, dtype=torch.float32)
        Xd = torch.as_tensor(closed_loop(x), dtype=torch.float32)
        v, dv = lie_derivative(V, X, Xd, method, h)
        return v.detach().numpy().astype(np.float64), dv.detach().numpy().astype(np.float64)
    return values


def _annuli(center: np.ndarray, cfg: RoAParams, exclude_radius: float,
            rng: np.random.Generator):
    """The radius search's annuli [r, r + d_eta] up to eta_ub, in order: (r_out, the
    ``cfg.n_check`` states drawn in it outside the excluded ball, None where the ball holds
    it all)."""
    eta = 0.0
    while eta < cfg.eta_ub - 1e-12:
        r_out = min(eta + cfg.d_eta, cfg.eta_ub)
        r_in = max(eta, exclude_radius)
        yield r_out, (sample_shell(rng, center, r_in, r_out, cfg.n_check, "area", len(center))
                      if r_out > r_in else None)
        eta = r_out


def certify_radius(values: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                   center: np.ndarray, cfg: RoAParams, exclude_radius: float,
                   rng: np.random.Generator) -> float:
    """Algorithm 1's annulus search: the largest eta (multiple of d_eta, <= eta_ub) such that
    every sampled state in every annulus [r, r + d_eta] up to eta (outside the excluded ball;
    a spherical shell in n dimensions, :func:`lyapgraph.systems.sample_shell`) has V > 0 and
    dV < 0. Returns 0 when the first annulus already fails."""
    eta = 0.0
    for r_out, x in _annuli(center, cfg, exclude_radius, rng):
        if x is not None:
            v, dv = values(x)
            if not (np.all(v > 0) and np.all(dv < 0)):
                break
        eta = r_out
    return float(eta)


def violations(values: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
               center: np.ndarray, cfg: RoAParams, exclude_radius: float,
               rng: np.random.Generator) -> np.ndarray:
    """The states at which V <= 0 or dV >= 0 among ``cfg.n_check`` drawn in each annulus up
    to eta_ub, as :func:`certify_radius` draws them (outside the excluded ball). -> (K, n)"""
    bad = []
    for _, x in _annuli(center, cfg, exclude_radius, rng):
        if x is not None:
            v, dv = values(x)
            bad.append(x[(v <= 0) | (dv >= 0)])
    return np.concatenate(bad) if bad else np.zeros((0, len(center)))


def counterexamples(values: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                    center: np.ndarray, roa: RoAParams, cfg: LyapunovParams,
                    rng: np.random.Generator) -> np.ndarray:
    """What a counterexample refit adds to its training set: up to ``cfg.counterexamples``
    of the states where the net is wrong (:func:`violations`, a random choice of them where
    there are more), each with ``cfg.ce_copies`` copies moved by normal offsets of standard
    deviation ``cfg.ce_jitter`` (the violations come in small patches). -> (K, n)"""
    bad = violations(values, center, roa, cfg.exclude_radius, rng)
    bad = bad[rng.permutation(len(bad))[:cfg.counterexamples]]
    copies = bad[:, None] + rng.normal(0.0, cfg.ce_jitter, (len(bad), cfg.ce_copies,
                                                            bad.shape[1]))
    return np.concatenate([bad, copies.reshape(-1, bad.shape[1])])


def lyapunov_weights(V: LyapunovNet) -> dict[str, torch.Tensor]:
    """A Lyapunov net's weights, a fit's starting point (:func:`fit_lyapunov`'s ``init``;
    the equilibrium buffer left out: the net is a function of the offset from it)."""
    return {k: v.detach().clone() for k, v in V.net.state_dict().items()}


@dataclass(frozen=True)
class Sublevel:
    """The sound region inside a certified ball: {V < level}, and the largest ball in it."""

    level: float    # c = min of V on the ball's boundary sphere
    radius: float   # largest r with {|x - x_eq| < r} inside {V < c}


def sublevel_region(V: Callable[[np.ndarray], np.ndarray], center: np.ndarray, eta: float,
                    n: int, exclude_radius: float) -> Sublevel:
    """Largest sublevel set of V inside the ball of radius eta around ``center``.

    The component of {V < c} containing the equilibrium, with c below the minimum of V on the
    sphere |x - x_eq| = eta, cannot reach the sphere, so it lies in the ball where dV < 0 was
    checked and is forward invariant there (up to the sampling). ``V`` maps (batch, n) states to
    (batch,) values; ``n`` sets the boundary sampling (:func:`sphere_directions`: n points on a
    circle in the plane, (n + 2) dim directions in dim dimensions) and the grid of radii along
    them.
    """
    if eta <= 0:
        return Sublevel(0.0, 0.0)
    dirs = sphere_directions(n, len(center))              # (D, dim) unit vectors
    sphere = center + eta * dirs
    level = float(np.min(V(sphere)))
    radii = np.linspace(0.0, eta, n + 1)[1:-1]   # strictly inside: the sphere itself is c
    pts = (center + radii[:, None, None] * dirs[None]).reshape(-1, len(center))
    outside = V(pts).reshape(len(radii), len(dirs)) >= level
    bad = outside.any(axis=1) & (radii > exclude_radius)
    if not bad.any():
        return Sublevel(level, float(eta))
    first = int(np.argmax(bad))
    return Sublevel(level, float(radii[first - 1]) if first > 0 else 0.0)
