"""Sound bounds over boxes and a branch-and-bound prover for a node's funnel.

The proofs are about the functions the execution really runs: the policy's float32 weights
evaluated as exact real arithmetic plus a bound on float32's rounding, the Gaussian drift, and
the Lyapunov net V = GELU(z(x - x_eq)) with z a ReLU MLP. Every bound is computed in float64
on batches of boxes ``lo, hi`` of shape (N, 2) and widened by a rounding margin (``PAD``) far
above float64's accumulated error for nets of these sizes.

- :func:`ibp`: interval bounds through an MLP, layer by layer (and the pre-activation bounds
  that the other bounds reuse);
- :func:`crown`: linear (CROWN) bounds on the outputs, from the same pre-activation bounds;
- :func:`gradient_bounds`: an interval of the gradient of an MLP's scalar output: a ReLU whose
  pre-activation interval holds 0 contributes every slope in [0, 1], which covers every
  one-sided and generalized gradient at the kinks;
- :func:`closed_loop_bounds`: the velocity F = f(x) + u_max clip(mu(x / bound)) of the closed
  loop, policy rounding, drift (:func:`lyapgraph.systems.drift_bounds`) and a disturbance
  ``delta`` included;
- :func:`decrease_bounds`: an upper bound of grad z . F over a box, and of the same over the
  box swept by one Euler step (the mean-value form of V(x + dt F(x)) - V(x)).

V > 0 exactly when z > 0, GELU is increasing for z > -0.75 and GELU' > 0 there, so on the band
c0 <= V <= c (c0 > 0) the sign of dV is the sign of grad z . F, and {V < c} = {z < GELU^-1(c)}.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import nn

from ..systems import System
from ..core.params import show
from ..core.pool import run_ordered
from ..core.store import ProofWarning, StoreError, read_json, write_json

PAD = 1e-9          # relative and absolute widening of every computed bound (float64 rounding)
EPS32 = 2.0 ** -24  # float32's unit roundoff

Layer = tuple[np.ndarray, np.ndarray, float | None]
"""(W^T of shape (in, out), b, activation slope for the layer's output: 0 for ReLU, the
negative slope for a leaky ReLU, None for no activation)"""


def layers_of(seq: nn.Sequential) -> list[Layer]:
    """An MLP of Linear, (Leaky)ReLU and a final GELU (dropped: bounded separately) as float64
    layers; the float32 weights convert exactly."""
    mods = [m for m in seq if not isinstance(m, nn.GELU)]
    out: list[Layer] = []
    for i, m in enumerate(mods):
        if not isinstance(m, nn.Linear):
            continue
        nxt = mods[i + 1] if i + 1 < len(mods) else None
        if nxt is None:
            slope = None
        elif isinstance(nxt, nn.LeakyReLU):
            slope = float(nxt.negative_slope)
        elif isinstance(nxt, nn.ReLU):
            slope = 0.0
        else:
            raise ValueError(f"no bounds for {type(nxt).__name__}")
        if slope is not None and not 0.0 <= slope <= 1.0:
            raise ValueError(f"leaky slope {slope} outside [0, 1]")
        out.append((m.weight.detach().double().numpy().T.copy(),
                    m.bias.detach().double().numpy().copy(), slope))
    return out


def _act(x: np.ndarray, slope: float | None) -> np.ndarray:
    return x if slope is None else np.maximum(x, slope * x)


def forward(layers: Sequence[Layer], x: np.ndarray) -> np.ndarray:
    """The MLP at points x (N, n_in), float64."""
    for Wt, b, slope in layers:
        x = _act(x @ Wt + b, slope)
    return x


def _pad(lo: np.ndarray, hi: np.ndarray, mag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[lo, hi] widened by PAD (1 + mag), ``mag`` a bound on the magnitudes that went into
    them: float64's rounding error is relative to those magnitudes, whatever the sign."""
    m = PAD * (1.0 + mag)
    return lo - m, hi + m


def _up(s: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """An upper bound of a computed sum ``s`` whose terms have magnitudes summing to at most
    ``mag``: s + PAD (1 + mag), sound for sums of either sign and any size (a relative pad
    s (1 + PAD) moves a negative sum the wrong way)."""
    return s + PAD * (1.0 + mag)


def ibp(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """Interval bounds of the outputs over boxes [lo, hi] (N, n_in), and the pre-activation
    bounds of every layer."""
    pre = []
    for Wt, b, slope in layers:
        c, r = (lo + hi) / 2, (hi - lo) / 2
        aW = np.abs(Wt)
        yc, yr = c @ Wt + b, r @ aW
        l, u = _pad(yc - yr, yc + yr, np.abs(c) @ aW + yr + np.abs(b))
        pre.append((l, u))
        lo, hi = _act(l, slope), _act(u, slope)
    return lo, hi, pre


def _relax(l: np.ndarray, u: np.ndarray, slope: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linear lower and upper bounds a x + b of y = max(x, slope x) for x in [l, u]."""
    pos, neg = l >= 0, u <= 0
    cross = ~(pos | neg)
    width = np.where(cross, u - l, 1.0)
    a_up = np.where(pos, 1.0, np.where(neg, slope, (u - slope * l) / width))
    b_up = np.where(cross, u - a_up * u, 0.0)
    a_lo = np.where(pos, 1.0, np.where(neg, slope, np.where(u >= -l, 1.0, slope)))
    return a_lo, np.zeros_like(l), a_up, b_up


def crown(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray,
          pre: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """CROWN bounds of the outputs over the boxes, from ``pre`` (:func:`ibp`'s pre-activation
    bounds): each activation is relaxed by two lines, propagated back to the input, and the
    linear bounds are minimized and maximized over the box. -> (N, n_out) twice."""
    N = len(lo)
    WtL, bL, _ = layers[-1]
    A_up = np.broadcast_to(WtL.T, (N,) + WtL.T.shape).copy()      # (N, n_out, width)
    A_lo = A_up.copy()
    c_up = np.broadcast_to(bL, (N, len(bL))).copy()
    c_lo = c_up.copy()
    mag = np.abs(c_up)
    for k in range(len(layers) - 2, -1, -1):
        Wt, b, slope = layers[k]
        l, u = pre[k]
        a_lo, b_lo, a_up, b_up = _relax(l, u, slope)
        P, M = np.maximum(A_up, 0), np.minimum(A_up, 0)
        c_up = c_up + (P * b_up[:, None]).sum(-1) + (M * b_lo[:, None]).sum(-1)
        A_up = P * a_up[:, None] + M * a_lo[:, None]
        P, M = np.maximum(A_lo, 0), np.minimum(A_lo, 0)
        c_lo = c_lo + (P * b_lo[:, None]).sum(-1) + (M * b_up[:, None]).sum(-1)
        A_lo = P * a_lo[:, None] + M * a_up[:, None]
        mag = mag + (np.abs(A_up) * np.abs(b_up)[:, None]).sum(-1)
        c_up, c_lo = c_up + A_up @ b, c_lo + A_lo @ b
        mag = mag + np.abs(A_up) @ np.abs(b)
        A_up, A_lo = A_up @ Wt.T, A_lo @ Wt.T
    xc, xr = (lo + hi) / 2, (hi - lo) / 2
    up = np.einsum("noi,ni->no", A_up, xc) + np.einsum("noi,ni->no", np.abs(A_up), xr) + c_up
    low = np.einsum("noi,ni->no", A_lo, xc) - np.einsum("noi,ni->no", np.abs(A_lo), xr) + c_lo
    mag = mag + np.einsum("noi,ni->no", np.abs(A_up) + np.abs(A_lo), np.abs(xc) + xr)
    return _pad(low, up, mag)


def output_bounds(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """The tighter of :func:`ibp` and :func:`crown` for every output; and ibp's pre-activation
    bounds."""
    il, iu, pre = ibp(layers, lo, hi)
    cl, cu = crown(layers, lo, hi, pre)
    return np.maximum(il, cl), np.minimum(iu, cu), pre


def _mul(al: np.ndarray, au: np.ndarray, bl: np.ndarray, bu: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    p = np.stack([al * bl, al * bu, au * bl, au * bu])
    return p.min(0), p.max(0)


def gradient_bounds(layers: Sequence[Layer], pre: list[tuple[np.ndarray, np.ndarray]]
                    ) -> tuple[np.ndarray, np.ndarray]:
    """An interval of the gradient of a scalar-output MLP with respect to its input, over the
    boxes whose pre-activation bounds are ``pre``. -> (N, n_in) twice."""
    WtL = layers[-1][0]
    N = len(pre[0][0])
    g_lo = np.broadcast_to(WtL[:, 0], (N, WtL.shape[0])).copy()
    g_hi = g_lo.copy()
    for k in range(len(layers) - 2, -1, -1):
        Wt, _, slope = layers[k]
        l, u = pre[k]
        s_lo = np.where(l > 0, 1.0, slope)              # the slopes the activation can take
        s_hi = np.where(u >= 0, 1.0, slope)
        g_lo, g_hi = _mul(g_lo, g_hi, s_lo, s_hi)
        c, r = (g_lo + g_hi) / 2, (g_hi - g_lo) / 2
        gc, gr = c @ Wt.T, r @ np.abs(Wt).T
        g_lo, g_hi = _pad(gc - gr, gc + gr, np.abs(c) @ np.abs(Wt).T + gr)
    return g_lo, g_hi


def _erf(x: np.ndarray) -> np.ndarray:
    return torch.special.erf(torch.as_tensor(np.asarray(x, dtype=np.float64))).numpy()


def directional_bounds(layers: Sequence[Layer], pre: list[tuple[np.ndarray, np.ndarray]],
                       vlo: np.ndarray, vhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of grad z(y) . v for a scalar-output MLP z, over every y whose pre-activations
    lie in ``pre`` and every v in [vlo, vhi] (N, n_in): the tangent v is carried forward as a
    zonotope (a centre and generators), so its correlations survive the linear layers; a
    neuron whose pre-activation interval holds 0 scales the tangent by some s in [slope, 1],
    taken as the middle factor plus one new generator for the rest. Tighter than
    :func:`gradient_bounds` dotted with v, at more cost. -> (N,) twice."""
    N, n_in = vlo.shape
    c = (vlo + vhi) / 2
    G = np.zeros((N, n_in, n_in))
    idx = np.arange(n_in)
    G[:, idx, idx] = (vhi - vlo) / 2
    mag = np.abs(c) + (vhi - vlo) / 2
    for k, (Wt, _, slope) in enumerate(layers):
        aW = np.abs(Wt)
        c = c @ Wt
        G = np.einsum("nim,io->nom", G, Wt)
        mag = mag @ aW
        if slope is None:
            break
        l, u = pre[k]
        r = np.abs(G).sum(-1)
        on, off = l > 0, u < 0
        mid = np.where(on, 1.0, np.where(off, slope, (1 + slope) / 2))
        nu = np.where(on | off, 0.0, (1 - slope) / 2 * (np.abs(c) + r))
        c, G = c * mid, G * mid[..., None]
        w = nu.shape[1]
        extra = np.zeros((N, w, w))
        extra[:, np.arange(w), np.arange(w)] = nu
        G = np.concatenate([G, extra], axis=2)
        mag = mag * np.maximum(mid, 1.0) + nu
    r = np.abs(G).sum(-1)[:, 0]
    return _pad(c[:, 0] - r, c[:, 0] + r, mag[:, 0])


def gelu(z: np.ndarray) -> np.ndarray:
    """The exact GELU z Phi(z), float64."""
    return z * 0.5 * (1 + _erf(z / math.sqrt(2)))


def gelu_prime(z: np.ndarray) -> np.ndarray:
    """GELU'(z) = Phi(z) + z phi(z)."""
    return 0.5 * (1 + _erf(z / math.sqrt(2))) + z * np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)


def gelu_prime_bounds(zl: np.ndarray, zu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GELU' over [zl, zu]: increasing on [-sqrt 2, sqrt 2] (its minimum and maximum sit at
    the ends of that range), decreasing outside."""
    ends = np.stack([gelu_prime(zl), gelu_prime(zu)])
    lo, hi = ends.min(0), ends.max(0)
    r2 = math.sqrt(2)
    hi = np.where((zl <= r2) & (r2 <= zu), gelu_prime(np.asarray(r2)), hi)
    lo = np.where((zl <= -r2) & (-r2 <= zu), gelu_prime(np.asarray(-r2)), lo)
    return _pad(lo, hi, np.abs(hi))


@dataclass(frozen=True)
class Funnel:
    """What a node's proof needs: its nets as float64 layers, its equilibrium, the plant."""

    z: list[Layer]           # V = GELU(z(x - eq))
    policy: list[Layer]      # action mean mu(x / bound); u = u_max clip(mu, -1, 1)
    eq: np.ndarray
    system: System
    delta: float = 0.0       # additive disturbance bound |w_i| <= delta on F

    def z_bounds(self, lo: np.ndarray, hi: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
        zl, zu, pre = output_bounds(self.z, lo - self.eq, hi - self.eq)
        return zl[:, 0], zu[:, 0], pre

    # the certificate interface the provers use (shared with :class:`Quadratic`): the value
    # is z, whose levels are V's (V = GELU(z) is increasing where it matters)
    def bounds(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of z over the boxes."""
        zl, zu, _ = self.z_bounds(lo, hi)
        return zl, zu

    def decreases(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N,) bool: V decreases on the box along the flow and along every Euler step."""
        return self.decrease_step(lo, hi)[0]

    def decrease_step(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) bool as :meth:`decreases`, and an upper bound of z(x + dt F(x)) - z(x) over
        each box (dt times the Euler step's mean-value bound), for the step count."""
        cont, euler, bzl, szl = decrease_bounds(self, lo, hi)
        dt = self.system.dt
        return ((cont < 0) & (euler < 0) & (bzl > -0.75) & (szl > -0.75),
                _up(dt * euler, dt * np.abs(euler)))

    def at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """z and grad z . F at points (N, 2), for counterexamples."""
        z, g = z_and_grad(self, x)
        return z, (g * closed_loop(self, x)).sum(1)

    @property
    def loop(self) -> "Funnel":
        return self


def policy_rounding(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray,
                    pre: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """A bound on |float32 evaluation - exact evaluation| of the MLP's outputs over the boxes
    (N, n_out): the input's rounding, then per layer the propagated error |W| e and the dot
    products' own rounding gamma_n (|W| |h| + |b|), gamma_n = n u / (1 - n u)."""
    h = np.maximum(np.abs(lo), np.abs(hi))
    e = EPS32 * h
    for k, (Wt, b, slope) in enumerate(layers):
        n = Wt.shape[0] + 1
        gamma = n * EPS32 / (1 - n * EPS32)
        aW = np.abs(Wt)
        e = e @ aW + gamma * (h @ aW + np.abs(b))
        l, u = pre[k]
        h = np.maximum(np.abs(l), np.abs(u))
        if slope is not None:
            e = e + EPS32 * h                     # the leaky slope's product rounds once
    return e


def closed_loop_bounds(f: Funnel, lo: np.ndarray, hi: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """F(x, u) with u = u_max clip(mu(obs(x)), -1, 1) (+ w, |w_i| <= delta) over the boxes:
    the policy's output bounds (and its float32 rounding) give the input's box, and the
    system's enclosure gives F over the state box and that input box."""
    system = f.system
    olo, ohi = system.normalize(lo), system.normalize(hi)     # increasing in each coordinate
    al, au, pre = output_bounds(f.policy, olo, ohi)
    err = policy_rounding(f.policy, olo, ohi, pre)
    fl, fh, mag = system.enclosure(lo, hi, system.control(al - err), system.control(au + err))
    # the Euler step's own float64 rounding, as a disturbance: |x| ulp over dt
    w = f.delta + 4e-16 * (_extent(system) + 1) / system.dt
    return _pad(fl - w, fh + w, mag)


def _extent(system: System) -> float:
    """The largest |x_i| in the system's box."""
    return float(np.max(np.maximum(np.abs(system.lo), np.abs(system.hi))))


def _dot(gl: np.ndarray, gh: np.ndarray, fl: np.ndarray, fh: np.ndarray) -> np.ndarray:
    """An upper bound of g . F over g in [gl, gh], F in [fl, fh], (N,)."""
    _, hi = _mul(gl, gh, fl, fh)
    return _up(hi.sum(-1), np.abs(hi).sum(-1))


def flow_bound(f: Funnel, lo: np.ndarray, hi: np.ndarray, Fl: np.ndarray | None = None,
               Fh: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Over each box: an upper bound of grad z . F (the interval dot product, tightened by
    the tangent's zonotope where it is not negative), and z's lower and upper bounds.
    -> three (N,) arrays."""
    if Fl is None or Fh is None:
        Fl, Fh = closed_loop_bounds(f, lo, hi)
    zl, zu, pre = f.z_bounds(lo, hi)
    gl, gh = gradient_bounds(f.z, pre)
    cont = _dot(gl, gh, Fl, Fh)
    loose = np.flatnonzero(cont >= 0)
    if len(loose):
        _, dhi = directional_bounds(f.z, [(pl[loose], pu[loose]) for pl, pu in pre],
                                    Fl[loose], Fh[loose])
        cont[loose] = np.minimum(cont[loose], dhi)
    return cont, zl, zu


def decrease_bounds(f: Funnel, lo: np.ndarray, hi: np.ndarray, pieces: int = 8
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Over each box B: an upper bound of grad z . F (continuous time); an upper bound of
    grad z(y) . F(x) over x in B and y on the Euler step from x (explicit Euler:
    z(x + dt F(x)) - z(x) = dt int_0^1 grad z(x + s dt F(x)) . F(x) ds, a mean-value form);
    and lower bounds of z on B and on the swept region (GELU' > 0 needs z > -0.75 there).

    The step's region is covered first by one box; where that is not enough, by ``pieces``
    boxes along the step (s in [k/K, (k+1)/K]), each crossing fewer ReLU kinks, so its
    gradient interval is tighter. -> four (N,) arrays."""
    Fl, Fh = closed_loop_bounds(f, lo, hi)
    cont, zl, _ = flow_bound(f, lo, hi, Fl, Fh)
    dt = f.system.dt

    def swept(s0: float, s1: float, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b_ = Fl[idx], Fh[idx]
        slo = lo[idx] + dt * np.minimum(s0 * a, s1 * a)
        shi = hi[idx] + dt * np.maximum(s0 * b_, s1 * b_)
        szl, _, spre = f.z_bounds(slo, shi)
        sgl, sgh = gradient_bounds(f.z, spre)
        up = _dot(sgl, sgh, a, b_)
        loose = np.flatnonzero(up >= 0)
        if len(loose):       # the tangent's zonotope, where the interval dot is not enough
            _, dhi = directional_bounds(f.z, [(pl[loose], pu[loose]) for pl, pu in spre],
                                        a[loose], b_[loose])
            up[loose] = np.minimum(up[loose], dhi)
        return up, szl

    everyone = np.arange(len(lo))
    euler, szl = swept(0.0, 1.0, everyone)
    again = np.flatnonzero((euler >= 0) & (cont < 0))
    if len(again) and pieces > 1:
        worst = np.full(len(again), -np.inf)
        low = np.full(len(again), np.inf)
        for k in range(pieces):
            e_k, z_k = swept(k / pieces, (k + 1) / pieces, again)
            worst, low = np.maximum(worst, e_k), np.minimum(low, z_k)
        euler[again], szl[again] = worst, low
    return cont, euler, zl, szl


def closed_loop(f: Funnel, x: np.ndarray) -> np.ndarray:
    """F at points (float64 policy), for counterexamples."""
    a = forward(f.policy, f.system.normalize(x))
    return f.system.dynamics(x, f.system.control(a))


def z_and_grad(f: Funnel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z(x - eq) and one (the right-sided, at kinks) gradient, at points (N, 2)."""
    h = x - f.eq
    masks = []
    for Wt, b, slope in f.z:
        pre = h @ Wt + b
        if slope is not None:
            masks.append(np.where(pre > 0, 1.0, slope))
        h = _act(pre, slope)
    g = np.broadcast_to(f.z[-1][0][:, 0], (len(x), f.z[-1][0].shape[0]))
    for k in range(len(f.z) - 2, -1, -1):
        g = (g * masks[k]) @ f.z[k][0].T
    return h[:, 0], g


# ---------------------------------------------------------------- the quadratic certificate

@dataclass(frozen=True)
class Quadratic:
    """W(x) = (x - eq)^T P (x - eq), P symmetric positive definite: a Lyapunov candidate for
    the closed loop of ``loop``'s policy, the certificate LyZNet and the classical local
    argument use near an equilibrium. W is exact arithmetic of our own (no network), so its
    bounds are exact up to float64 rounding; the closed loop's bounds are the neural ones."""

    P: np.ndarray
    eq: np.ndarray
    loop: Funnel

    @property
    def system(self) -> System:
        return self.loop.system

    @property
    def lam(self) -> tuple[float, float]:
        """P's smallest and largest eigenvalue."""
        w = np.linalg.eigvalsh(self.P)
        return float(w[0]), float(w[-1])

    def bounds(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """W over boxes: the upper bound at the worst corner (W is convex), the lower bound
        by interval arithmetic (exact squares), never below lambda_min |dist(eq, box)|^2."""
        P = self.P
        a, b = lo - self.eq, hi - self.eq
        sq_lo = np.where((a <= 0) & (b >= 0), 0.0, np.minimum(a * a, b * b))
        cl, ch = _mul(a[:, 0], b[:, 0], a[:, 1], b[:, 1])
        low = P[0, 0] * sq_lo[:, 0] + P[1, 1] * sq_lo[:, 1] + 2 * np.minimum(P[0, 1] * cl,
                                                                              P[0, 1] * ch)
        d = np.clip(0.0, a, b)
        low = np.maximum(low, self.lam[0] * (d * d).sum(1))
        corners = np.stack([np.stack([x, y], 1) for x in (a[:, 0], b[:, 0])
                            for y in (a[:, 1], b[:, 1])])                  # (4, N, 2)
        up = np.einsum("kni,ij,knj->kn", corners, P, corners).max(0)
        return _pad(low, up, up)

    def decreases(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N,) bool: W decreases on the box along the flow and along every Euler step."""
        return self.decrease_step(lo, hi)[0]

    def decrease_step(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) bool as :meth:`decreases`, and an upper bound of W(x + dt F(x)) - W(x)."""
        cont, euler = self.decrease_bounds(lo, hi)
        return (cont < 0) & (euler < 0), euler

    def decrease_bounds(self, lo: np.ndarray, hi: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Upper bounds over each box of grad W . F and of W(x + dt F) - W(x) = dt grad W . F
        + dt^2 F^T P F (exact for a quadratic: no mean-value step needed). -> (N,) twice."""
        P, dt = self.P, self.system.dt
        Fl, Fh = closed_loop_bounds(self.loop, lo, hi)
        c, r = (lo + hi) / 2 - self.eq, (hi - lo) / 2
        gc, gr = 2 * c @ P, 2 * r @ np.abs(P)
        gl, gh = _pad(gc - gr, gc + gr, np.abs(gc) + gr)
        cont = _dot(gl, gh, Fl, Fh)
        sq = np.maximum(Fl * Fl, Fh * Fh)
        cl, ch = _mul(Fl[:, 0], Fh[:, 0], Fl[:, 1], Fh[:, 1])
        fpf = P[0, 0] * sq[:, 0] + P[1, 1] * sq[:, 1] + 2 * np.maximum(P[0, 1] * cl,
                                                                        P[0, 1] * ch)
        fmag = (P[0, 0] * sq[:, 0] + P[1, 1] * sq[:, 1]
                + 2 * abs(P[0, 1]) * np.maximum(np.abs(cl), np.abs(ch)))
        euler = _up(dt * cont + dt * dt * fpf, dt * np.abs(cont) + dt * dt * fmag)
        return cont, euler

    def at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """W and grad W . F at points (N, 2)."""
        e = x - self.eq
        return (np.einsum("ni,ij,nj->n", e, self.P, e),
                2 * np.einsum("ni,ij,nj->n", e, self.P, closed_loop(self.loop, x)))


def jacobian(f: Funnel, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """dF/dx at x by central differences (a proof never relies on its accuracy)."""
    cols = [(closed_loop(f, (x + h * e)[None])[0] - closed_loop(f, (x - h * e)[None])[0])
            / (2 * h) for e in np.eye(len(x))]
    return np.stack(cols, 1)


def lyapunov_matrix(A: np.ndarray) -> np.ndarray | None:
    """P solving A^T P + P A = -I (None when A is not Hurwitz: no positive definite P)."""
    n = len(A)
    K = np.kron(np.eye(n), A.T) + np.kron(A.T, np.eye(n))
    try:
        P = np.linalg.solve(K, -np.eye(n).ravel()).reshape(n, n)
    except np.linalg.LinAlgError:
        return None
    P = (P + P.T) / 2
    return P if np.linalg.eigvalsh(P)[0] > 0 else None


def quadratic_of(f: Funnel, start: np.ndarray, iters: int = 30) -> Quadratic | None:
    """The quadratic certificate of a node's closed loop: Newton's method from ``start`` for
    the equilibrium x* (F(x*) = 0 up to rounding), the closed loop's Jacobian A there, and
    W = (x - x*)^T P (x - x*) with A^T P + P A = -I. None when A is not Hurwitz. Whatever
    x* and P come out, the proof is about this W as it is: their accuracy only decides how
    much it can prove."""
    x = np.asarray(start, dtype=np.float64).copy()
    for _ in range(iters):
        try:
            dx = np.linalg.solve(jacobian(f, x), closed_loop(f, x[None])[0])
        except np.linalg.LinAlgError:
            break
        x = x - dx
        if np.linalg.norm(dx) < 1e-14 or np.linalg.norm(x - start) > 1.0:
            break
    if np.linalg.norm(x - start) > 1.0:       # Newton left: keep the simulated rest point
        x = np.asarray(start, dtype=np.float64).copy()
    P = lyapunov_matrix(jacobian(f, x))
    return None if P is None else Quadratic(P, x, f)


# ------------------------------------------------------------------------ branch and bound

@dataclass(frozen=True)
class Proof:
    """The outcome of :func:`prove_band` for levels zc0 < zc of z."""

    proved: bool
    zc: float
    zc0: float
    boxes: int                       # boxes examined
    r_in: float                      # the ball of this radius around eq lies in S_c
    r_out0: float                    # S_c0 lies in the ball of this radius around eq
    area: float                      # a lower bound of the area of S_c
    reason: str = ""                 # why not proved
    counterexample: dict | None = None
    leaves: tuple[np.ndarray, ...] | None = None   # lo, hi, kind code, z lower, z upper,
                                                   # step change upper bound (decrease leaves)
    steps: float = math.inf          # Euler steps that take S_c into S_c0, at most


OUT, TERMINAL, DECREASE = 0, 1, 2    # leaf kinds: V >= c; V < c0; V decreases there

Certificate = Any
"""A :class:`Funnel` (the neural V, valued by z) or a :class:`Quadratic` (W): ``eq``,
``system``, ``loop``, ``bounds(lo, hi)``, ``decreases(lo, hi)``, ``decrease_step(lo, hi)`` and
``at(x)``."""

SLABS = 48          # level slabs of the step count (:func:`band_steps`)
STEP_BOXES = 4000   # boxes a band's step count may split (VerifyParams.step_boxes)


def _slab_edges(zc0: float, zc: float, slabs: int) -> np.ndarray:
    """Slab edges over [zc0, zc]: geometric in the value when zc0 > 0 (a value that shrinks
    like itself, as a quadratic's does near its centre, then spends about as many steps in
    each slab), else geometric in the distance above zc0."""
    if zc0 > 0:
        e = np.geomspace(zc0, zc, slabs + 1)
    else:
        e = zc0 + (zc - zc0) * np.concatenate([[0.0], np.geomspace(1e-6, 1.0, slabs)])
    e[0], e[-1] = zc0, zc
    return e


def _slab_min(zl: np.ndarray, zu: np.ndarray, d: np.ndarray, edges: np.ndarray
              ) -> np.ndarray:
    """Per slab [a_j, a_{j+1}): the least d over the leaves meeting it (zl < a_{j+1}, zu >=
    a_j; inf where none does)."""
    S = len(edges) - 1
    jlo = np.clip(np.searchsorted(edges, zl, side="right") - 1, 0, S - 1)
    jhi = np.clip(np.searchsorted(edges, zu, side="right") - 1, 0, S - 1)
    keep = (zl < edges[-1]) & (zu >= edges[0])
    idx = np.flatnonzero(keep)
    cnt = jhi[idx] - jlo[idx] + 1
    leaf = np.repeat(idx, cnt)
    slab = np.repeat(jlo[idx], cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt,
                                                                         cnt))
    best = np.full(S, np.inf)
    np.minimum.at(best, slab, d[leaf])
    return best


def _slab_steps(best: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Steps spent in each slab, at most: m steps in a slab of width w lower the value by
    (m - 1) d_j < w, so m <= ceil(w / d_j) (0 where no leaf meets it: the slab holds no
    point of the proof's region)."""
    w = np.diff(edges)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.maximum(np.ceil(w / best * (1 + 1e-9)), 1.0)
    return np.where(np.isfinite(best), n, 0.0)


def band_steps(f: "Certificate", leaves: tuple[np.ndarray, ...], zc0: float, zc: float,
               max_boxes: int = STEP_BOXES, slabs: int = SLABS) -> float:
    """A proved bound on the Euler steps a trajectory spends in the band zc0 <= value < zc,
    from a proof's leaves. Every point of the band lies in a decrease leaf, where one step
    lowers the value by at least d_i = -(the leaf's step bound) > 0. The band is cut into
    level slabs [a_j, a_{j+1}) (:func:`_slab_edges`); a trajectory's value falls, so its steps
    with a value in slab j are consecutive and at most ceil((a_{j+1} - a_j) / d_j), d_j the
    least decrease over the leaves meeting the slab. The sum over slabs bounds the steps
    before the value drops below zc0.

    A leaf's d is loose where the branch and bound stopped as soon as the sign was decided,
    so the leaves that set the costliest slabs' d_j are split (the children's bounds, each
    also capped by the parent's, replace them) while that lowers the bound, up to
    ``max_boxes`` boxes. -> steps (inf when a leaf's decrease is not positive)."""
    if not zc > zc0:
        return 0.0
    lo, hi, kind, zl, zu, step = leaves
    dec = (kind == DECREASE) & (zl < zc) & (zu >= zc0)
    lo, hi, zl, zu, d = lo[dec], hi[dec], zl[dec], zu[dec], -step[dec]
    if not len(d):
        return 0.0          # the band holds no point of the proof's region
    if np.any(~(d > 0)):
        return math.inf
    edges = _slab_edges(zc0, zc, slabs)
    best = _slab_min(zl, zu, d, edges)
    total = float(_slab_steps(best, edges).sum())
    spent = 0
    while spent < max_boxes:
        worst = np.flatnonzero(_slab_steps(best, edges) > 1)
        if not len(worst):
            break
        # the leaves that hold a slab's least decrease (within 1%), the smallest first
        meet = np.zeros(len(d), dtype=bool)
        for j in worst:
            meet |= (zl < edges[j + 1]) & (zu >= edges[j]) & (d <= 1.01 * best[j])
        pick = np.flatnonzero(meet)
        pick = pick[np.argsort(d[pick])][:max(1, min(512, (max_boxes - spent) // 4))]
        cl, ch = _quarters(lo[pick], hi[pick])
        czl, czu = f.bounds(cl, ch)
        ok, cstep = f.decrease_step(cl, ch)
        parent = np.tile(np.arange(len(pick)), 4)
        czl = np.maximum(czl, zl[pick][parent])
        czu = np.minimum(czu, zu[pick][parent])
        cd = np.maximum(np.where(ok, -cstep, 0.0), d[pick][parent])
        spent += len(cl)
        rest = np.ones(len(d), dtype=bool)
        rest[pick] = False
        lo, hi = np.concatenate([lo[rest], cl]), np.concatenate([hi[rest], ch])
        zl, zu = np.concatenate([zl[rest], czl]), np.concatenate([zu[rest], czu])
        d = np.concatenate([d[rest], cd])
        best = _slab_min(zl, zu, d, edges)
        total = min(total, float(_slab_steps(best, edges).sum()))
    return total


def _counterexample(x: np.ndarray, v: float, dv: float) -> dict[str, Any]:
    return {"x": [float(t) for t in x], "value": float(v), "derivative": float(dv)}


def _region(f: Funnel, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """D = [eq - radius, eq + radius]^n within the box: (lo, hi), each (n,)."""
    return np.maximum(f.eq - radius, f.system.lo), np.minimum(f.eq + radius, f.system.hi)


def _grid(D_lo: np.ndarray, D_hi: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """D cut into n x n boxes."""
    g = np.linspace(0, 1, n + 1)[:-1]
    gx, gy = np.meshgrid(g, g, indexing="ij")
    lo = D_lo + np.stack([gx.ravel(), gy.ravel()], -1) * (D_hi - D_lo)
    return lo, lo + (D_hi - D_lo) / n


def _at_border(lo: np.ndarray, hi: np.ndarray, D_lo: np.ndarray, D_hi: np.ndarray,
               obstacles: Sequence) -> np.ndarray:
    """(N,) bool: the box touches the border of D or meets an obstacle's disc."""
    edge = np.any((lo <= D_lo + 1e-12) | (hi >= D_hi - 1e-12), axis=1)
    for ob in obstacles:
        c = np.asarray(ob.center)
        edge |= np.linalg.norm(np.clip(c, lo, hi) - c, axis=1) <= ob.radius
    return edge


def _quarters(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every box split into its four quarters."""
    mid = (lo + hi) / 2
    return (np.concatenate([lo, np.stack([mid[:, 0], lo[:, 1]], 1),
                            np.stack([lo[:, 0], mid[:, 1]], 1), mid]),
            np.concatenate([mid, np.stack([hi[:, 0], mid[:, 1]], 1),
                            np.stack([mid[:, 0], hi[:, 1]], 1), hi]))


def prove_band(f: Certificate, zc: float, zc0: float, radius: float,
               obstacles: Sequence = (), min_width: float = 2e-3, max_boxes: int = 400_000,
               grid: int = 8, keep_leaves: bool = False, measure: bool = True,
               step_boxes: int | None = STEP_BOXES) -> Proof:
    """Branch and bound over D = [eq - radius, eq + radius]^2 within the box, outside
    obstacles. Proves: z >= zc on every box at the border of D or meeting an obstacle (so the
    component S_c of {z < zc} around eq stays in D and off the obstacles), z(eq) < zc0, and
    on every box that meets zc0 <= z < zc, grad z . F < 0 both at each point and along each
    Euler step from it. A box that cannot be decided is split in four down to ``min_width``;
    a box whose centre violates the decrease is a counterexample. ``measure``: also the
    inscribed radius of S_c (refined), the outer radius of S_c0 and the area of S_c;
    ``step_boxes``: also the step bound (:func:`band_steps`, tightened with that many boxes;
    None: not counted)."""
    eq = f.eq
    D_lo, D_hi = _region(f, radius)
    zeq, _ = f.at(eq[None])
    if not zeq[0] < zc0:
        return Proof(False, zc, zc0, 0, 0.0, math.inf, 0.0, f"z(eq) = {zeq[0]:.3g} >= zc0")
    lo, hi = _grid(D_lo, D_hi, grid)
    leaves: list[tuple[np.ndarray, ...]] = []
    boxes = 0
    while len(lo):
        boxes += len(lo)
        if boxes > max_boxes:
            return Proof(False, zc, zc0, boxes, 0.0, math.inf, 0.0, "box budget spent")
        zl, zu = f.bounds(lo, hi)
        edge = _at_border(lo, hi, D_lo, D_hi, obstacles)
        out = zl >= zc
        term = (zu < zc0) & ~edge
        band = ~out & ~term & ~edge
        ok = np.zeros(len(lo), dtype=bool)
        step = np.full(len(lo), np.nan)
        if band.any():
            ok[band], step[band] = f.decrease_step(lo[band], hi[band])
        done = out | term | ok
        kind = np.where(out, OUT, np.where(term, TERMINAL, DECREASE))
        leaves.append((lo[done], hi[done], kind[done], zl[done], zu[done], step[done]))
        todo = ~done
        if not todo.any():
            break
        tl, th = lo[todo], hi[todo]
        bad = band[todo]
        ctr = (tl + th) / 2
        cz, cd = f.at(ctr)
        viol = bad & (cz >= zc0) & (cz < zc) & (cd >= 0)
        if viol.any():
            i = int(np.flatnonzero(viol)[0])
            return Proof(False, zc, zc0, boxes, 0.0, math.inf, 0.0, "counterexample",
                         _counterexample(ctr[i], cz[i], cd[i]))
        if np.any(th - tl < min_width):
            i = int(np.flatnonzero(np.any(th - tl < min_width, axis=1))[0])
            why = "undecided at the border of D or an obstacle" if not bad[i] else \
                "decrease undecided"
            return Proof(False, zc, zc0, boxes, 0.0, math.inf, 0.0,
                         f"{why} near {np.round(ctr[i], 4).tolist()} (min width)")
        lo, hi = _quarters(tl, th)
    L = tuple(np.concatenate(v) for v in zip(*leaves))
    pr = Proof(True, zc, zc0, boxes, 0.0, math.inf, 0.0, leaves=L,
               steps=math.inf if step_boxes is None else band_steps(f, L, zc0, zc,
                                                                      step_boxes))
    if not measure:
        return pr if keep_leaves else replace(pr, leaves=None)
    return measured(f, pr, radius, min_width, keep_leaves)


def measured(f: Funnel, pr: Proof, radius: float, min_width: float,
             keep_leaves: bool = False) -> Proof:
    """A proof with its sets measured from its leaves: the radius of a ball around eq inside
    S_c (refined by :func:`inscribed_radius`), of a ball holding S_c0, and S_c's area (a lower
    bound: the boxes where z < zc everywhere)."""
    eq = f.eq
    L_lo, L_hi, _, L_zl, L_zu, _ = pr.leaves
    D_lo, D_hi = _region(f, radius)
    far = np.linalg.norm(np.maximum(np.abs(L_lo - eq), np.abs(L_hi - eq)), axis=1)
    r_in = min(inscribed_radius(f, pr.zc, L_lo[L_zu >= pr.zc], L_hi[L_zu >= pr.zc], min_width),
               float(np.min(np.concatenate([eq - D_lo, D_hi - eq]))))
    r_out0 = float(far[L_zl < pr.zc0].max()) if np.any(L_zl < pr.zc0) else 0.0
    area = float(np.prod(L_hi - L_lo, axis=1)[L_zu < pr.zc].sum())
    return replace(pr, r_in=r_in, r_out0=r_out0, area=area,
                   leaves=pr.leaves if keep_leaves else None)


def inscribed_radius(f: Funnel, zc: float, lo: np.ndarray, hi: np.ndarray,
                     min_width: float, rounds: int = 60) -> float:
    """A lower bound of the distance from eq to any point where z may be >= zc, given boxes
    that hold all such points of D: the boxes nearest to eq are split (children with
    zu < zc dropped) until the nearest is narrower than ``min_width``."""
    eq = f.eq
    for _ in range(rounds):
        if not len(lo):
            return math.inf
        near = np.linalg.norm(np.clip(eq, lo, hi) - eq, axis=1)
        width = (hi - lo).max(1)
        first = near.min()
        pick = near <= first + width[near.argmin()]
        pick &= width > min_width
        if not pick.any():
            return float(first)
        keep_lo, keep_hi = lo[~pick], hi[~pick]
        cl, ch = _quarters(lo[pick], hi[pick])
        _, zu = f.bounds(cl, ch)
        lo = np.concatenate([keep_lo, cl[zu >= zc]])
        hi = np.concatenate([keep_hi, ch[zu >= zc]])
    return float(np.linalg.norm(np.clip(eq, lo, hi) - eq, axis=1).min()) if len(lo) else \
        math.inf


def prove_top(f: Certificate, zc0: float, radius: float, obstacles: Sequence = (),
              min_width: float = 2e-3, max_boxes: int = 400_000, grid: int = 8,
              keep_leaves: bool = False, measure: bool = True,
              step_boxes: int | None = STEP_BOXES) -> Proof:
    """The largest top level in one branch and bound: the same conditions as
    :func:`prove_band`, with zc not fixed but lowered to whatever stops the proof (a border or
    obstacle box that stays below it at the smallest width, an undecided box, a
    counterexample's z). Boxes above the current level are done; every other box is kept
    only if it is terminal (z < zc0) or its decrease is proved, so the leaves prove the band
    at the final level. -> the proof (measured) or why no band above zc0 exists."""
    eq = f.eq
    D_lo, D_hi = _region(f, radius)
    t = np.linspace(0, 1, 400)
    border_pts = np.concatenate(
        [np.stack([D_lo[0] + t * (D_hi[0] - D_lo[0]), np.full_like(t, y)], 1)
         for y in (D_lo[1], D_hi[1])]
        + [np.stack([np.full_like(t, x), D_lo[1] + t * (D_hi[1] - D_lo[1])], 1)
           for x in (D_lo[0], D_hi[0])])
    level = float(f.at(border_pts)[0].min())     # no set above it stays in D
    if not f.at(eq[None])[0][0] < zc0 < level:
        return Proof(False, level, zc0, 0, 0.0, math.inf, 0.0,
                     "no level above the terminal box")
    lo, hi = _grid(D_lo, D_hi, grid)
    kept: list[tuple[np.ndarray, ...]] = []
    boxes, stop, cex = 0, "the border of D", None
    while len(lo):
        boxes += len(lo)
        zl, zu = f.bounds(lo, hi)
        edge = _at_border(lo, hi, D_lo, D_hi, obstacles)
        term = (zu < zc0) & ~edge
        if boxes > max_boxes:
            # the budget is spent: the level drops below every box still open (terminal
            # ones excepted), which then lie outside S_c
            open_ = ~term & (zl < level)
            if open_.any():
                level, stop = min(level, float(zl[open_].min())), "the box budget"
            if level <= zc0:
                return Proof(False, level, zc0, boxes, 0.0, math.inf, 0.0,
                             "box budget spent at or below zc0", cex)
            kept.append((lo, hi, np.where(term, TERMINAL, OUT), zl, zu,
                         np.full(len(lo), np.nan)))
            break
        band = ~term & ~edge & (zl < level)
        ok = np.zeros(len(lo), dtype=bool)
        step = np.full(len(lo), np.nan)
        if band.any():
            ok[band], step[band] = f.decrease_step(lo[band], hi[band])
        narrow = np.any(hi - lo < min_width, axis=1)
        # a failed band box whose centre violates the decrease caps the level at its z
        fail = band & ~ok
        if fail.any():
            ctr = (lo[fail] + hi[fail]) / 2
            cz, cd = f.at(ctr)
            viol = (cz >= zc0) & (cd >= 0)
            if viol.any() and cz[viol].min() < level:
                j = np.flatnonzero(viol)[np.argmin(cz[viol])]
                level, stop = float(cz[j]), "a counterexample"
                cex = _counterexample(ctr[j], cz[j], cd[j])
        # boxes that stay undecided at the smallest width cap the level at their z lower bound
        capped = narrow & ((fail & (zl < level)) | (edge & (zl < level)))
        if capped.any() and zl[capped].min() < level:
            level = float(zl[capped].min())
            stop = "the border of D or an obstacle" if np.any(edge & capped & (
                zl <= level)) else "an undecided decrease"
        if level <= zc0:
            return Proof(False, level, zc0, boxes, 0.0, math.inf, 0.0,
                         f"stopped at or below zc0 by {stop}", cex)
        done = term | ok | (zl >= level) | capped
        kept.append((lo[done], hi[done], np.where(ok[done], DECREASE, np.where(
            term[done], TERMINAL, OUT)), zl[done], zu[done], step[done]))
        lo, hi = _quarters(lo[~done], hi[~done])
    L = tuple(np.concatenate(v) for v in zip(*kept))
    # the final level is below every capped box's z: those leaves are outside S_c
    pr = Proof(True, level, zc0, boxes, 0.0, math.inf, 0.0, reason=stop, counterexample=cex,
               leaves=L, steps=math.inf if step_boxes is None else band_steps(
                   f, L, zc0, level, step_boxes))
    if not measure:
        return pr if keep_leaves else replace(pr, leaves=None)
    return measured(f, pr, radius, min_width, keep_leaves)


def prove_neural(f: Funnel, radius: float, obstacles: Sequence = (),
                 r0s: Sequence[float] = (0.05, 0.1, 0.2), min_width: float = 2e-3,
                 max_boxes: int = 400_000, region_factor: float = 1.5,
                 keep_leaves: bool = False, step_boxes: int | None = STEP_BOXES) -> Proof:
    """The paper's V: the largest proved band in D = [eq +- region_factor * radius]^2 within
    the box, for the smallest terminal box [eq +- r0] (zc0 = its z upper bound) that admits
    one (:func:`prove_top`)."""
    last: Proof | None = None
    for r0 in r0s:
        _, zu = f.bounds((f.eq - r0)[None], (f.eq + r0)[None])
        pr = prove_top(f, float(zu[0]), region_factor * radius, obstacles, min_width,
                       max_boxes, keep_leaves=keep_leaves, step_boxes=step_boxes)
        if pr.proved:
            return pr
        last = pr
    assert last is not None
    return last


@dataclass(frozen=True)
class Claim:
    """The paper's certificate checked as a proof: V > 0 and dV/dt < 0 on the annulus
    r0 <= |x - eq| <= eta (Algorithm 1 samples it). ``status``: 'proved', 'refuted' (a
    counterexample: a point of the annulus where V <= 0 or dV >= 0) or 'undecided' (the box
    budget or the smallest width was reached first)."""

    status: str
    boxes: int
    counterexample: dict | None = None


def prove_claim(f: Funnel, eta: float, r0: float, min_width: float = 2e-3,
                max_boxes: int = 400_000, grid: int = 8) -> Claim:
    """Branch and bound over the boxes of [eq +- eta]^2 that meet the annulus: a box is done
    when z > 0 (V > 0) and grad z . F < 0 on it (dV has its sign where V > 0)."""
    eq = f.eq
    lo, hi = _grid(eq - eta, eq + eta, grid)
    boxes = 0
    while len(lo):
        near = np.linalg.norm(np.clip(eq, lo, hi) - eq, axis=1)
        far = np.linalg.norm(np.maximum(np.abs(lo - eq), np.abs(hi - eq)), axis=1)
        meets = (near <= eta) & (far >= r0)
        lo, hi = lo[meets], hi[meets]
        boxes += len(lo)
        if not len(lo):
            break
        if boxes > max_boxes:
            return Claim("undecided", boxes)
        cont, zl, _ = flow_bound(f, lo, hi)
        todo = ~((zl > 0) & (cont < 0))
        lo, hi = lo[todo], hi[todo]
        if not len(lo):
            break
        ctr = (lo + hi) / 2
        r = np.linalg.norm(ctr - eq, axis=1)
        cz, cd = f.at(ctr)
        bad = (r >= r0) & (r <= eta) & ((cz <= 0) | (cd >= 0))
        if bad.any():
            i = int(np.flatnonzero(bad)[np.argmin(r[bad])])
            return Claim("refuted", boxes, _counterexample(ctr[i], cz[i], cd[i]))
        if np.any(hi - lo < min_width):
            # the smallest boxes left: look for a violation on a grid inside them
            cex = _claim_violation(f, lo, hi, eta, r0)
            return Claim("refuted" if cex else "undecided", boxes, cex)
        lo, hi = _quarters(lo, hi)
    return Claim("proved", boxes)


def _claim_violation(f: Funnel, lo: np.ndarray, hi: np.ndarray, eta: float, r0: float,
                     n: int = 9) -> dict | None:
    """A point of the annulus in one of the boxes where V <= 0 or dV >= 0 (an n x n grid in
    each box), nearest to the equilibrium; None if the grid finds none."""
    t = np.linspace(0, 1, n)
    tx, ty = np.meshgrid(t, t)
    u = np.stack([tx.ravel(), ty.ravel()], -1)
    pts = (lo[:, None] + u[None] * (hi - lo)[:, None]).reshape(-1, 2)
    r = np.linalg.norm(pts - f.eq, axis=1)
    pts, r = pts[(r >= r0) & (r <= eta)], r[(r >= r0) & (r <= eta)]
    if not len(pts):
        return None
    z, dz = f.at(pts)
    bad = (z <= 0) | (dz >= 0)
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[np.argmin(r[bad])])
    return _counterexample(pts[i], z[i], dz[i])


def quadratic_terminal(q: Quadratic, switch_at: np.ndarray, switch_tol: float) -> float:
    """The level g0 with {W < g0} inside the switching ball |x - switch_at| < switch_tol:
    lambda_min(P) rho^2 for rho = switch_tol - |x* - switch_at| (0 when x* is outside)."""
    rho = switch_tol - float(np.linalg.norm(q.eq - switch_at))
    return q.lam[0] * rho * rho * (1 - 1e-6) if rho > 0 else 0.0


def prove_quadratic(q: Quadratic, switch_at: np.ndarray, switch_tol: float, radius: float,
                    obstacles: Sequence = (), min_width: float = 2e-3,
                    max_boxes: int = 400_000, region_factor: float = 1.5,
                    step_boxes: int | None = STEP_BOXES) -> Proof:
    """The quadratic certificate's largest band g0 <= W < g with {W < g0} in the switching
    ball (:func:`quadratic_terminal`) and {W < g} in D and off the obstacles. The ellipse
    {W < g} is convex, hence the component: its inscribed ball about x* has radius
    sqrt(g / lambda_max) and its area is pi g / sqrt(det P), both exact."""
    g0 = quadratic_terminal(q, switch_at, switch_tol)
    if g0 <= 0:
        return Proof(False, 0.0, 0.0, 0, 0.0, math.inf, 0.0,
                     "the equilibrium lies outside the switching ball")
    pr = prove_top(q, g0, region_factor * radius, obstacles, min_width, max_boxes,
                   measure=False, step_boxes=step_boxes)   # radii and area: exact, below
    if not pr.proved:
        return pr
    lmin, lmax = q.lam
    return replace(pr, zc0=g0, r_in=math.sqrt(pr.zc / lmax) * (1 - 1e-9),
                   r_out0=math.sqrt(g0 / lmin),
                   area=math.pi * pr.zc / math.sqrt(np.linalg.det(q.P)))


def robustness(q: Quadratic, g: float, g0: float, radius: float, obstacles: Sequence = (),
               min_width: float = 2e-3, max_boxes: int = 400_000, steps: int = 6,
               samples: int = 720) -> tuple[float, float]:
    """How much disturbance the quadratic funnel tolerates: the closed loop F + w with
    |w_i| <= delta, the same levels g0 < g. -> (a delta proved, a delta refuted): the
    refuted one is the smallest -grad W . F / |grad W|_1 over sampled points of the band
    (there w = delta sign(grad W) stops the decrease); the proved one comes from ``steps``
    bisection steps of :func:`prove_band` below it. The largest tolerated delta lies
    between the two."""
    lmin, lmax = q.lam
    th = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    L = np.linalg.cholesky(np.linalg.inv(q.P))              # e = sqrt(level) L u, |u| = 1
    u = np.stack([np.cos(th), np.sin(th)], 1)
    levels = np.geomspace(g0, g, 24)
    pts = np.concatenate([q.eq + np.sqrt(c) * u @ L.T for c in levels])
    e = pts - q.eq
    grad = 2 * e @ q.P
    margin = -(grad * closed_loop(q.loop, pts)).sum(1) / np.abs(grad).sum(1)
    refuted = hi = max(float(margin.min()), 0.0)
    lo = 0.0
    for _ in range(steps):
        mid = (lo + hi) / 2
        qd = Quadratic(q.P, q.eq, replace(q.loop, delta=q.loop.delta + mid))
        if prove_band(qd, g, g0, radius, obstacles, min_width, max_boxes,
                      measure=False, step_boxes=None).proved:
            lo = mid
        else:
            hi = mid
    return lo, refuted


def terminal_inside(neural: Proof, q: Quadratic, level: float) -> bool:
    """Whether every leaf of the neural proof that may hold a point of {z < zc0} lies in
    {W < level}: then a trajectory that reaches the neural terminal set is inside the
    quadratic funnel."""
    if neural.leaves is None:
        raise ValueError("the neural proof was run without keep_leaves")
    lo, hi, _, zl, _, _ = neural.leaves
    pick = zl < neural.zc0
    if not pick.any():
        return True
    _, wu = q.bounds(lo[pick], hi[pick])
    return bool(np.all(wu < level))


@dataclass(frozen=True)
class NodeProof:
    """What is proved of one node, for the paper's switching rule (hand over when
    |x - x_eq| < switch_tol).

    ``quadratic`` proves that every trajectory from E_g = {W < g} reaches the switching ball
    without leaving E_g; ``neural`` proves that every trajectory from S_c reaches S_c0 without
    leaving S_c; ``linked``: S_c0 lies in E_g, so S_c's trajectories go on to the switching
    ball too. The node is proved when the quadratic part is; its proved set is E_g, joined by
    S_c when linked, and ``r_in`` is the radius of a ball about the switching centre inside
    it."""

    neural: Proof
    quadratic: Proof
    linked: bool
    r_in: float
    center: np.ndarray | None       # x*, W's centre
    P: np.ndarray | None
    claim: Claim | None = None      # the paper's ball of radius eta, proved or refuted
    delta: tuple[float, float] | None = None   # disturbance proved / refuted (quadratic)

    @property
    def proved(self) -> bool:
        return self.quadratic.proved

    @property
    def steps(self) -> float:
        """Euler steps from anywhere in the proved set into the switching ball, at most: the
        quadratic band's, plus the neural band's when S_c is joined (inf when not proved)."""
        if not self.proved:
            return math.inf
        return self.quadratic.steps + (self.neural.steps if self.linked else 0.0)


def prove_node(f: Funnel, radius: float, switch_at: np.ndarray, switch_tol: float,
               obstacles: Sequence = (), r0s: Sequence[float] = (0.05, 0.1, 0.2),
               min_width: float = 2e-3, max_boxes: int = 400_000,
               region_factor: float = 1.5, claim_r0: float | None = None,
               robustness_steps: int = 0, step_boxes: int | None = STEP_BOXES) -> NodeProof:
    """Both certificates of a node (:func:`prove_neural`, :func:`prove_quadratic`) and their
    link (:func:`terminal_inside`); radii are measured about ``switch_at``, the point the
    execution's switching rule is measured from. ``claim_r0``: also check the paper's claim
    on r0 <= |x - eq| <= radius (:func:`prove_claim`); ``robustness_steps``: also bisect the
    disturbance the quadratic funnel tolerates (:func:`robustness`)."""
    s = np.asarray(switch_at, dtype=np.float64)
    neural = prove_neural(f, radius, obstacles, r0s, min_width, max_boxes, region_factor,
                          keep_leaves=True, step_boxes=step_boxes)
    q = quadratic_of(f, s)
    if q is None:
        quad = Proof(False, 0.0, 0.0, 0, 0.0, math.inf, 0.0,
                     "the closed loop's Jacobian at the equilibrium is not Hurwitz")
    else:
        quad = prove_quadratic(q, s, switch_tol, radius, obstacles, min_width, max_boxes,
                               region_factor, step_boxes)
    linked = bool(neural.proved and quad.proved and q is not None
                  and terminal_inside(neural, q, quad.zc))
    r_in = 0.0
    if quad.proved:
        r_in = quad.r_in - float(np.linalg.norm(q.eq - s))
        if linked:
            r_in = max(r_in, neural.r_in - float(np.linalg.norm(f.eq - s)))
    neural = replace(neural, leaves=None)
    # the claim's margins are thin at its inner edge (V and dV ~ 1e-4 at r0): finer boxes
    claim = None if claim_r0 is None else prove_claim(f, radius, claim_r0, min_width / 4,
                                                      max_boxes)
    delta = None
    if robustness_steps and quad.proved and q is not None:
        delta = robustness(q, quad.zc, quad.zc0, region_factor * radius, obstacles,
                           min_width, max_boxes, robustness_steps)
    return NodeProof(neural, quad, linked, max(r_in, 0.0), None if q is None else q.eq,
                     None if q is None else q.P, claim, delta)


# ------------------------------------------------------------------------ nodes of a build

REVISION = 4   # part of every stored proof's key: bump when a proof's arithmetic or its
               # row changes (CHANGELOG.md lists the revisions)


def node_funnel(node: Any, system: System, delta: float = 0.0) -> Funnel:
    """A node's nets as a :class:`Funnel` (the Lyapunov net's own float32 equilibrium)."""
    eq = node.lyapunov.equilibrium.detach().double().numpy().copy()
    return Funnel(layers_of(node.lyapunov.net), layers_of(node.controller.actor), eq, system,
                  delta)


def _steps(n: float) -> int | None:
    """A step bound as JSON holds it: an integer, None for no bound."""
    return int(n) if math.isfinite(n) else None


def _part(pr: Proof) -> dict[str, Any]:
    return {"proved": pr.proved, "r_in": pr.r_in if pr.proved else 0.0,
            "r_out0": pr.r_out0 if pr.proved else None, "area": pr.area,
            "steps": _steps(pr.steps) if pr.proved else None,
            "boxes": pr.boxes, "stopped_by": pr.reason, "counterexample": pr.counterexample}


def proof_row(np_: NodeProof, seconds: float) -> dict[str, Any]:
    """A node's proof as verify.json holds it: proved (the paper's rule), the proved set's
    inscribed radius about the switching centre, the link, then each certificate: the neural
    V's levels (c = GELU(zc)) and sets, the quadratic's levels, centre and matrix."""
    n, q = np_.neural, np_.quadratic
    return {"proved": np_.proved, "r_in": np_.r_in, "linked": np_.linked,
            "steps": _steps(np_.steps), "boxes": n.boxes + q.boxes, "seconds": seconds,
            "neural": {**_part(n), "c0": float(gelu(np.asarray(n.zc0))),
                       "c": float(gelu(np.asarray(n.zc))), "zc0": n.zc0, "zc": n.zc},
            "quadratic": {**_part(q), "g0": q.zc0, "g": q.zc,
                          "center": None if np_.center is None else np_.center.tolist(),
                          "P": None if np_.P is None else np_.P.tolist(),
                          "delta_proved": None if np_.delta is None else np_.delta[0],
                          "delta_refuted": None if np_.delta is None else np_.delta[1]},
            "claim": None if np_.claim is None else {
                "status": np_.claim.status, "boxes": np_.claim.boxes,
                "counterexample": np_.claim.counterexample}}


def terminal_boxes(cfg: Any) -> tuple[float, ...]:
    """The terminal boxes' half-widths a neural proof tries (VerifyParams): terminal_radius,
    then twice that, terminal_tries in all."""
    return tuple(cfg.terminal_radius * 2 ** k for k in range(cfg.terminal_tries))


def _prove_task(args: tuple) -> dict[str, Any]:
    import time
    f, radius, switch_at, tol, obstacles, r0s, min_width, max_boxes, factor, r0, steps, \
        step_boxes = args
    torch.set_num_threads(1)
    t0 = time.process_time()
    pr = prove_node(f, radius, switch_at, tol, obstacles, r0s, min_width, max_boxes, factor,
                    r0, steps, step_boxes)
    return proof_row(pr, time.process_time() - t0)


def prove_nodes(funnels: Sequence[Funnel], radii: Sequence[float],
                switch_at: Sequence[np.ndarray], switch_tol: float, obstacles: Sequence,
                cfg: Any, progress: Any = None, claim_r0: float | None = None
                ) -> list[dict[str, Any]]:
    """:func:`prove_node` for every funnel (with the settings of
    :class:`~lyapgraph.core.params.VerifyParams`), on ``cfg.workers`` processes; one row each, in
    order. ``seconds`` is each proof's own CPU time (one core)."""
    r0s = terminal_boxes(cfg)
    tasks = [(f, float(r), np.asarray(s, dtype=np.float64), switch_tol, tuple(obstacles), r0s,
              cfg.min_width, cfg.max_boxes, cfg.region_factor, claim_r0,
              cfg.robustness_steps, cfg.step_boxes) for f, r, s in zip(funnels, radii, switch_at)]
    return run_ordered(_prove_task, tasks, cfg.workers, progress)


def funnel_digest(f: Funnel, radius: float, switch_at: np.ndarray) -> str:
    """A digest of everything of a node a proof reads: the bytes of both nets' weights and
    biases (float32 values, held exactly as float64), their activation slopes, V's
    equilibrium, the ball radius eta and the switching centre. A proof stored under it is
    reused only for these very nets (:func:`lyapgraph.kit.workflows.proof_keys`)."""
    import hashlib
    h = hashlib.sha256()
    for name, layers in (("z", f.z), ("policy", f.policy)):
        h.update(name.encode())
        for Wt, b, slope in layers:
            for a in (Wt, b):
                a = np.ascontiguousarray(a, dtype=np.float64)
                h.update(repr(a.shape).encode())
                h.update(a.tobytes())
            h.update(repr(slope).encode())
    for a in (f.eq, np.asarray(switch_at, dtype=np.float64), np.float64(radius)):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def prove_goal_hop(f: Funnel, row: dict[str, Any], goal: Sequence[float], switch_tol: float,
                   radius: float, obstacles: Sequence, cfg: Any) -> dict[str, Any]:
    """The last hop of a query, into the goal's own ball |x - goal| < switch_tol (the
    executor's target when the goal node rests within switch_tol of the goal): the node's
    quadratic certificate (its P, centre and top level, from ``row``, a :func:`proof_row`)
    proved again down to the level whose ellipse lies in that ball. -> proved, steps (from the
    node's proved set into the goal's ball: the neural band's when linked, plus this band's),
    and why not."""
    qd = row.get("quadratic") or {}
    if not row.get("proved") or qd.get("P") is None:
        return {"proved": False, "steps": None, "reason": "the goal node is not proved"}
    q = Quadratic(np.asarray(qd["P"], dtype=np.float64),
                  np.asarray(qd["center"], dtype=np.float64), f)
    g0 = quadratic_terminal(q, np.asarray(goal, dtype=np.float64), switch_tol)
    if g0 <= 0:
        return {"proved": False, "steps": None,
                "reason": "the goal node's rest point lies outside the goal's ball"}
    pr = prove_band(q, float(qd["g"]), g0, cfg.region_factor * radius, obstacles,
                    cfg.min_width, cfg.max_boxes, measure=False, step_boxes=cfg.step_boxes)
    if not pr.proved:
        return {"proved": False, "steps": None, "reason": pr.reason}
    before = (row["neural"].get("steps") or 0) if row.get("linked") else 0
    return {"proved": True, "steps": _steps(pr.steps + before), "reason": ""}


# ------------------------------------------------------------------ stored proofs

def save_proof(folder: Path, key: str, row: dict[str, Any]) -> None:
    """A node's proof row as ``folder/KEY.json``, atomically."""
    write_json(Path(folder) / f"{key}.json", row)


def _num(v: Any, lo: float, hi: float) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v <= hi


def proof_problem(row: Any, key: str, limit: float) -> str | None:
    """What is wrong with a stored proof row, or None: it must be an object lyapgraph wrote
    for this key (``key`` inside it), with the types and ranges a proof can have; its radii
    lie within ``limit`` (the half-width of the proof's region, region_factor * eta), and a
    proved node has a finite step bound and its quadratic certificate (centre and a positive
    definite 2 x 2 P) for the goal hop's proof."""
    if not isinstance(row, dict):
        return "not a JSON object"
    if row.get("key") != key:
        return f"holds the proof of key {show(row.get('key'))[:40]}, not {key}"
    proved, linked = row.get("proved"), row.get("linked")
    if not isinstance(proved, bool) or not isinstance(linked, bool):
        return "proved and linked must be true or false"
    if not _num(row.get("r_in"), 0.0, limit) or (not proved and row["r_in"] != 0):
        return f"r_in must be in [0, {limit:.6g}] (0 when not proved), got " \
               f"{show(row.get('r_in'))[:40]}"
    steps = row.get("steps")
    if proved != (steps is not None) or (steps is not None and not (
            isinstance(steps, int) and not isinstance(steps, bool) and 0 <= steps < 10 ** 12)):
        return "steps must be a step count (an integer) exactly when proved"
    if not _num(row.get("boxes"), 0, 10 ** 12) or not _num(row.get("seconds"), 0, 1e9):
        return "boxes and seconds must be non-negative numbers"
    parts = [row.get("neural"), row.get("quadratic")]
    if not all(isinstance(d, dict) and isinstance(d.get("proved"), bool)
               and _num(d.get("r_in"), 0.0, limit) for d in parts):
        return "neural and quadratic must each hold proved and r_in in range"
    if proved:
        q = parts[1]
        try:
            P = np.asarray(q.get("P"), dtype=np.float64)
            c = np.asarray(q.get("center"), dtype=np.float64)
        except (TypeError, ValueError):
            return "quadratic.P and center must be numbers"
        if P.shape != (2, 2) or c.shape != (2,) or not (np.isfinite(P).all()
                                                       and np.isfinite(c).all()):
            return "quadratic.P must be 2 x 2 and center a point, all finite"
        if not (np.allclose(P, P.T, rtol=0, atol=0) and np.all(np.linalg.eigvalsh(P) > 0)):
            return "quadratic.P must be symmetric positive definite"
        if not (q.get("proved") is True and _num(q.get("g"), 0.0, 1e300)
                and _num(q.get("g0"), 0.0, 1e300) and q["g0"] < q["g"]):
            return "a proved node's quadratic part must be proved with 0 < g0 < g"
        if linked and not (parts[0]["proved"] is True
                           and isinstance(parts[0].get("steps"), int)):
            return "a linked node's neural part must be proved with a step count"
    return None


def read_proof(folder: Path, key: str, limit: float) -> dict[str, Any] | None:
    """The stored proof ``folder/KEY.json`` when it is there and valid
    (:func:`proof_problem`); None when it is absent, and None with a :class:`ProofWarning`
    naming the file when it is not valid: such a proof is never reported, it is proved
    anew."""
    import warnings
    path = Path(folder) / f"{key}.json"
    if not path.is_file():
        return None
    try:
        row = read_json(path)
    except StoreError as err:
        warnings.warn(f"{err}; proving it anew", ProofWarning, stacklevel=2)
        return None
    problem = proof_problem(row, key, limit)
    if problem is not None:
        warnings.warn(f"{path}: not a valid proof ({problem}); proving it anew", ProofWarning,
                      stacklevel=2)
        return None
    return row

