"""The two certificates a node's proof is about, with the closed loop they are checked on.

- :class:`Funnel`: the paper's V = GELU(z(x - x_eq)), z an MLP, on the closed loop of the
  node's float32 policy: F = F(x, u), u = u_bound clip(mu(obs(x)), -1, 1), the system's
  enclosure of F over a box of states and of inputs (:meth:`lyapgraph.systems.System.enclosure`),
  the policy's rounding and a disturbance ``delta`` included (:func:`closed_loop_bounds`);
- :class:`Quadratic`: W = (x - x*)^T P (x - x*) with A^T P + P A = -I at the closed loop's
  equilibrium x* (:func:`quadratic_of`), an ellipsoid in the system's n dimensions.

V > 0 exactly when z > 0, GELU is increasing for z > -0.75 and GELU' > 0 there, so on the band
c0 <= V <= c (c0 > 0) the sign of dV is the sign of grad z . F, and {V < c} = {z < GELU^-1(c)}.

Both offer the certificate interface the provers use (:data:`lyapgraph.checks.verify.bnb.
Certificate`): ``eq``, ``system``, ``loop``, ``bounds(lo, hi)``, ``decreases(lo, hi)``,
``decrease_step(lo, hi)`` and ``at(x)``, on boxes (N, n) and points (N, n).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ...systems import System
from .activations import Layer
from .bounds import (Pre, directional_bounds, dot_up, forward, gradient_bounds,
                     linear_output_bounds, output_bounds, policy_rounding)
from .rounding import mul, pad, up


@dataclass(frozen=True)
class Funnel:
    """What a node's proof needs: its nets as float64 layers, its equilibrium, the plant."""

    z: list[Layer]           # V = GELU(z(x - eq))
    policy: list[Layer]      # action mean mu(obs(x)); u = u_bound clip(mu, -1, 1)
    eq: np.ndarray
    system: System
    delta: float = 0.0       # additive disturbance bound |w_i| <= delta on F (0: none)

    def z_bounds(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, Pre]:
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
                up(dt * euler, dt * np.abs(euler)))

    def at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """z and grad z . F at points (N, n), for counterexamples."""
        z, g = z_and_grad(self, x)
        return z, (g * closed_loop(self, x)).sum(1)

    @property
    def loop(self) -> "Funnel":
        return self


def closed_loop_bounds(f: Funnel, lo: np.ndarray, hi: np.ndarray,
                       outputs: tuple[np.ndarray, np.ndarray] | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """F(x, u) with u = u_bound clip(mu(obs(x)), -1, 1) (+ w, |w_i| <= delta) over the boxes
    (N, n): the policy's m output bounds (and their float32 rounding) give the input's box,
    and the system's enclosure gives F over the state box and that input box. ``outputs``:
    those output bounds, rounding included, where the caller has them over the same boxes
    (:func:`policy_affine`'s last two)."""
    system = f.system
    if outputs is None:
        olo, ohi = system.normalize(lo), system.normalize(hi)     # increasing in each coordinate
        al, au, pre = output_bounds(f.policy, olo, ohi)
        err = policy_rounding(f.policy, olo, ohi, pre)
        outputs = (al - err, au + err)
    fl, fh, mag = system.enclosure(lo, hi, system.control(outputs[0]),
                                   system.control(outputs[1]))
    # the Euler step's own float64 rounding, as a disturbance: |x| ulp over dt
    w = f.delta + 4e-16 * (_extent(system) + 1) / system.dt
    return pad(fl - w, fh + w, mag)


def _extent(system: System) -> float:
    """The largest |x_i| in the system's box."""
    return float(np.max(np.maximum(np.abs(system.lo), np.abs(system.hi))))


def flow_bound(f: Funnel, lo: np.ndarray, hi: np.ndarray, Fl: np.ndarray | None = None,
               Fh: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Over each box: an upper bound of grad z . F (the interval dot product, tightened by
    the tangent's zonotope where it is not negative), and z's lower and upper bounds.
    -> three (N,) arrays."""
    if Fl is None or Fh is None:
        Fl, Fh = closed_loop_bounds(f, lo, hi)
    zl, zu, pre = f.z_bounds(lo, hi)
    gl, gh = gradient_bounds(f.z, pre)
    cont = dot_up(gl, gh, Fl, Fh)
    loose = np.flatnonzero(cont >= 0)
    if len(loose):
        _, dhi = directional_bounds(f.z, [(pl[loose], pu[loose]) for pl, pu in pre],
                                    Fl[loose], Fh[loose])
        cont[loose] = np.minimum(cont[loose], dhi)
    return cont, zl, zu


STEP_PIECES = 8   # boxes along the Euler step where one box over it is not enough


def decrease_bounds(f: Funnel, lo: np.ndarray, hi: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Over each box B: an upper bound of grad z . F (continuous time); an upper bound of
    grad z(y) . F(x) over x in B and y on the Euler step from x (explicit Euler:
    z(x + dt F(x)) - z(x) = dt int_0^1 grad z(x + s dt F(x)) . F(x) ds, a mean-value form);
    and lower bounds of z on B and on the swept region (GELU' > 0 needs z > -0.75 there).

    The step's region is covered first by one box; where that is not enough, by
    :data:`STEP_PIECES` boxes along the step (s in [k/K, (k+1)/K]), each crossing fewer
    kinks, so its gradient interval is tighter. -> four (N,) arrays."""
    Fl, Fh = closed_loop_bounds(f, lo, hi)
    cont, zl, _ = flow_bound(f, lo, hi, Fl, Fh)
    dt = f.system.dt

    def swept(s0: float, s1: float, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b_ = Fl[idx], Fh[idx]
        slo = lo[idx] + dt * np.minimum(s0 * a, s1 * a)
        shi = hi[idx] + dt * np.maximum(s0 * b_, s1 * b_)
        szl, _, spre = f.z_bounds(slo, shi)
        sgl, sgh = gradient_bounds(f.z, spre)
        bound = dot_up(sgl, sgh, a, b_)
        loose = np.flatnonzero(bound >= 0)
        if len(loose):       # the tangent's zonotope, where the interval dot is not enough
            _, dhi = directional_bounds(f.z, [(pl[loose], pu[loose]) for pl, pu in spre],
                                        a[loose], b_[loose])
            bound[loose] = np.minimum(bound[loose], dhi)
        return bound, szl

    everyone = np.arange(len(lo))
    euler, szl = swept(0.0, 1.0, everyone)
    again = np.flatnonzero((euler >= 0) & (cont < 0))
    pieces = STEP_PIECES
    if len(again) and pieces > 1:
        worst = np.full(len(again), -np.inf)
        low = np.full(len(again), np.inf)
        for k in range(pieces):
            e_k, z_k = swept(k / pieces, (k + 1) / pieces, again)
            worst, low = np.maximum(worst, e_k), np.minimum(low, z_k)
        euler[again], szl[again] = worst, low
    return cont, euler, zl, szl


def closed_loop(f: Funnel, x: np.ndarray) -> np.ndarray:
    """F at points (N, n) (float64 policy), for counterexamples."""
    a = forward(f.policy, f.system.normalize(x))
    return f.system.dynamics(x, f.system.control(a))


def z_and_grad(f: Funnel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z(x - eq) and one (the right-sided, at kinks) gradient, at points (N, n)."""
    h = x - f.eq
    slopes = []
    for Wt, b, act in f.z:
        pre = h @ Wt + b
        slopes.append(act.grad(pre))
        h = act.value(pre)
    g = np.broadcast_to(f.z[-1][0][:, 0], (len(x), f.z[-1][0].shape[0]))
    for k in range(len(f.z) - 2, -1, -1):
        g = (g * slopes[k]) @ f.z[k][0].T
    return h[:, 0], g


# ---------------------------------------------------------------- the quadratic certificate

CORNERS_UP_TO = 8
"""W's upper bound over a box is its largest corner value (W is convex) up to this many
dimensions (2^n corners); above, interval arithmetic on the form"""


def _form_low(P: np.ndarray, sq_lo: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A lower bound of e^T P e over e in [a, b] (N, n), sq_lo the least e_i^2: the diagonal
    terms, then each pair's 2 P_ij e_i e_j at its least (interval products)."""
    n = len(P)
    low = P[0, 0] * sq_lo[:, 0]
    for i in range(1, n):
        low = low + P[i, i] * sq_lo[:, i]
    for i, j in itertools.combinations(range(n), 2):
        cl, ch = mul(a[:, i], b[:, i], a[:, j], b[:, j])
        low = low + 2 * np.minimum(P[i, j] * cl, P[i, j] * ch)
    return low


def _form_up(P: np.ndarray, sq_hi: np.ndarray, a: np.ndarray, b: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """An upper bound of e^T P e over e in [a, b] (N, n), sq_hi the largest e_i^2 (P's
    diagonal is positive), and the magnitude of its terms for the rounding pad."""
    n = len(P)
    hi = P[0, 0] * sq_hi[:, 0]
    for i in range(1, n):
        hi = hi + P[i, i] * sq_hi[:, i]
    mag = hi
    for i, j in itertools.combinations(range(n), 2):
        cl, ch = mul(a[:, i], b[:, i], a[:, j], b[:, j])
        hi = hi + 2 * np.maximum(P[i, j] * cl, P[i, j] * ch)
        mag = mag + 2 * abs(P[i, j]) * np.maximum(np.abs(cl), np.abs(ch))
    return hi, mag


@dataclass(frozen=True)
class Quadratic:
    """W(x) = (x - eq)^T P (x - eq), P symmetric positive definite (n x n): a Lyapunov
    candidate for the closed loop of ``loop``'s policy, the certificate LyZNet and the
    classical local argument use near an equilibrium. W is exact arithmetic of our own (no
    network), so its bounds are exact up to float64 rounding; the closed loop's bounds are
    the neural ones."""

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

    def border_level(self, D_lo: np.ndarray, D_hi: np.ndarray) -> float:
        """The least level g at which the ellipsoid {W < g} reaches the border of the box
        D = [D_lo, D_hi] (n,): its half-extent along axis i is sqrt(g (P^-1)_ii), so it stays
        inside D while g < d_i^2 / (P^-1)_ii for every i, d_i the distance from eq to D's
        nearer face along i (0 when eq lies outside D). Rounded down by a relative 1e-9,
        far above float64's error on a well-conditioned P."""
        d = np.maximum(np.minimum(self.eq - D_lo, D_hi - self.eq), 0.0)
        reach = np.diag(np.linalg.inv(self.P))
        return float((d * d / reach).min()) * (1 - 1e-9)

    def bounds(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """W over boxes: the upper bound at the worst corner (W is convex; interval
        arithmetic above :data:`CORNERS_UP_TO` dimensions), the lower bound by interval
        arithmetic (exact squares), never below lambda_min |dist(eq, box)|^2."""
        P = self.P
        a, b = lo - self.eq, hi - self.eq
        sq_lo = np.where((a <= 0) & (b >= 0), 0.0, np.minimum(a * a, b * b))
        low = _form_low(P, sq_lo, a, b)
        d = np.clip(0.0, a, b)
        low = np.maximum(low, self.lam[0] * (d * d).sum(1))
        n = len(P)
        if n <= CORNERS_UP_TO:
            corners = np.stack([np.stack(c, 1) for c in itertools.product(
                *[(a[:, i], b[:, i]) for i in range(n)])])                  # (2^n, N, n)
            top = np.einsum("kni,ij,knj->kn", corners, P, corners).max(0)
        else:
            top, _ = _form_up(P, np.maximum(a * a, b * b), a, b)
        return pad(low, top, top)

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
        + dt^2 F^T P F (exact for a quadratic: no mean-value step needed). grad W . F is the
        interval product of the gradient's and F's boxes, or, where the system gives its
        Jacobians and the policy does not saturate on the box, the tighter of that and
        :func:`linear_decrease_bound`. -> (N,) twice."""
        P, dt = self.P, self.system.dt
        Fl, Fh = closed_loop_bounds(self.loop, lo, hi)
        c, r = (lo + hi) / 2 - self.eq, (hi - lo) / 2
        gc, gr = 2 * c @ P, 2 * r @ np.abs(P)
        gl, gh = pad(gc - gr, gc + gr, np.abs(gc) + gr)
        cont = dot_up(gl, gh, Fl, Fh)
        cont = np.minimum(cont, linear_decrease_bound(self, lo, hi))
        fpf, fmag = _form_up(P, np.maximum(Fl * Fl, Fh * Fh), Fl, Fh)
        euler = up(dt * cont + dt * dt * fpf, dt * np.abs(cont) + dt * dt * fmag)
        return cont, euler

    def at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """W and grad W . F at points (N, n)."""
        e = x - self.eq
        return (np.einsum("ni,ij,nj->n", e, self.P, e),
                2 * np.einsum("ni,ij,nj->n", e, self.P, closed_loop(self.loop, x)))


def policy_affine(f: Funnel, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """The policy's output mu (before the clip) over each box (N, n) as an affine map about
    the box's centre: CROWN's two affine bounds, their mean A_m (per observation unit) and
    its value mu_c at the centre, and gamma, the largest half-gap between them on the box
    plus float32's rounding, so that mu(x) = mu_c + A_m (obs(x) - obs(c)) + eta with
    |eta| <= gamma. -> A_m (N, m, n), mu_c, gamma, the range [a_lo, a_hi] of mu on the box,
    and the interval bounds al - err, au + err (N, m) each."""
    system = f.system
    olo, ohi = system.normalize(lo), system.normalize(hi)
    al, au, pre, (A_lo, c_lo, A_up, c_up, cmag) = linear_output_bounds(f.policy, olo, ohi)
    err = policy_rounding(f.policy, olo, ohi, pre)
    oc, orr = (olo + ohi) / 2, (ohi - olo) / 2
    A_m, c_m = (A_lo + A_up) / 2, (c_lo + c_up) / 2
    dA = A_up - A_lo
    # the half-gap's largest value on the box, and mu's distance to the mean there
    gap = np.einsum("noi,ni->no", dA, oc) + np.einsum("noi,ni->no", np.abs(dA), orr) \
        + (c_up - c_lo)
    gmag = np.einsum("noi,ni->no", np.abs(dA), np.abs(oc) + orr) + 2 * cmag
    gamma_mu = np.maximum(gap, 0.0) / 2 + err + 1e-9 * (1 + gmag)
    mu_c = np.einsum("noi,ni->no", A_m, oc) + c_m
    a_lo = np.minimum(al - err, mu_c - gamma_mu)
    a_hi = np.maximum(au + err, mu_c + gamma_mu)
    return A_m, mu_c, gamma_mu, a_lo, a_hi, al - err, au + err


def linear_decrease_bound(q: Quadratic, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """An upper bound of grad W . F = 2 e^T P F(x) over each box, second order in its width
    (the interval product is first order: it loses w |e| where the decrease is |e|^2).

    On a box with centre c and half-widths r, CROWN bounds the policy between two affine
    maps; their mean is u = K x + k0 and their half-gap, with float32's rounding, bounds the
    rest: u(x) = u_c + K d + eta, d = x - c, |eta| <= gamma. Where the policy's output stays
    strictly inside the bound (no clip) the mean value theorem on F over the box and the
    inputs' range gives F(x) = F_c + M d + J_u eta, F_c = F(c, u_c), M = J_x + J_u K with the
    Jacobians in the system's bounds (:meth:`~lyapgraph.systems.System.jacobian_bounds`).
    With e = e_c + d:

        2 e^T P F = 2 e_c^T P F_c + 2 (P F_c + M^T P e_c) . d + 2 d^T P M d
                    + 2 e^T P J_u eta,

    the linear term bounded by its absolute values times r, the quadratic one by
    r^T |P M| r, each interval (F_c, M, J_u) by its centre and radius. -> (N,): +inf on the
    boxes where the policy may saturate or the system gives no Jacobians."""
    f, system, P = q.loop, q.system, q.P
    N, n = lo.shape
    out = np.full(N, np.inf)
    if type(system).jacobian_bounds is System.jacobian_bounds or not N:
        return out                        # no Jacobians: the interval product alone
    A_m, mu_c, gamma_mu, a_lo, a_hi, _, _ = policy_affine(f, lo, hi)
    ok = np.all((a_lo > -1) & (a_hi < 1), axis=1)
    if not ok.any():
        return out
    ub = system.u_bound
    u_lo, u_hi = ub * a_lo[ok], ub * a_hi[ok]
    jac = system.jacobian_bounds(lo[ok], hi[ok], u_lo, u_hi)
    if jac is None:
        return out
    Jx_lo, Jx_hi, Ju_lo, Ju_hi = jac
    # the policy's mean affine map in state units: obs = S x + s0, u = ub (A_m obs + c_m)
    half = (system.hi - system.lo) / 2
    S = 1.0 / half
    K = ub[None, :, None] * A_m[ok] * S[None, None, :]                  # (k, m, n)
    gamma = ub * gamma_mu[ok]                                          # (k, m)
    c = (lo[ok] + hi[ok]) / 2
    r = (hi[ok] - lo[ok]) / 2
    u_c = ub * mu_c[ok]
    w = f.delta + 4e-16 * (_extent(system) + 1) / system.dt
    Fl, Fh, fmag = system.enclosure(c, c, u_c, u_c)
    Fl, Fh = pad(Fl - w, Fh + w, fmag)
    F_m, F_r = (Fl + Fh) / 2, (Fh - Fl) / 2
    Jx_m, Jx_r = (Jx_lo + Jx_hi) / 2, (Jx_hi - Jx_lo) / 2
    Ju_m, Ju_r = (Ju_lo + Ju_hi) / 2, (Ju_hi - Ju_lo) / 2
    M_m = Jx_m + Ju_m @ K
    M_r = Jx_r + Ju_r @ np.abs(K)
    e_c = c - q.eq
    Pe = e_c @ P                                                        # (k, n)
    aP = np.abs(P)
    t_a = 2 * np.maximum(Pe * Fl, Pe * Fh).sum(1)
    g = 2 * F_m @ P + 2 * np.einsum("kij,ki->kj", M_m, Pe)
    t_b = ((np.abs(g) + 2 * F_r @ aP + 2 * np.einsum("kij,ki->kj", M_r, np.abs(Pe))) * r).sum(1)
    PM = np.abs(np.einsum("ij,kjl->kil", P, M_m)) + np.einsum("ij,kjl->kil", aP, M_r)
    t_d = 2 * np.einsum("ki,kij,kj->k", r, PM, r)
    reach = np.abs(Pe) + r @ aP                                          # |P e| on the box
    t_e = 2 * np.einsum("ki,kij,kj->k", reach, np.abs(Ju_m) + Ju_r, gamma)
    total = t_a + t_b + t_d + t_e
    mag = 2 * (np.abs(Pe) * np.maximum(np.abs(Fl), np.abs(Fh))).sum(1) + t_b + t_d + t_e
    out[ok] = up(total, mag)
    return out


JACOBIAN_STEP = 1e-6    # central differences of the closed loop (never relied on by a proof)
NEWTON_ITERS = 30


def jacobian(f: Funnel, x: np.ndarray) -> np.ndarray:
    """dF/dx at x (n,) by central differences (a proof never relies on its accuracy)."""
    h = JACOBIAN_STEP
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


def quadratic_of(f: Funnel, start: np.ndarray) -> Quadratic | None:
    """The quadratic certificate of a node's closed loop: Newton's method from ``start`` for
    the equilibrium x* (F(x*) = 0 up to rounding), the closed loop's Jacobian A there, and
    W = (x - x*)^T P (x - x*) with A^T P + P A = -I. None when A is not Hurwitz. Whatever
    x* and P come out, the proof is about this W as it is: their accuracy only decides how
    much it can prove."""
    x = np.asarray(start, dtype=np.float64).copy()
    for _ in range(NEWTON_ITERS):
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
