"""A planar robot with inertia in the paper's terrain: a point mass pushed by a bounded force
through the paper's potential field, with viscous damping,

    p' = v,   v' = f(p) - c v + sat(u),   |u_i| <= u_max,

where p is the position in the paper's box [-bound, bound]^2, v the velocity in
[-speed_bound, speed_bound]^2, f = grad h the paper's drift (:class:`GaussianField`, the same
Gaussian bumps) and c the damping coefficient. The state (p1, p2, v1, v2) is 4-D and the
control 2-D: the force changes the velocity, not the position (underactuated), so a node's
funnel must hold a body that is still moving when it arrives.

The rest points are (p*, 0) with the holding force u* = -f(p*) within the bound; the paper's
drift is at most 0.11 against its bound 0.5, so with ``rest_margin`` up to 0.78 every position
of the box is one: the rest set is the plane v = 0 through the 4-D box, the planner draws its
centres there and its coverage grid lies over it. Obstacles are the paper's discs in the
position plane (``plane`` = (p1, p2)), cylinders in the state space: a ball funnel is clear of
one when its projection onto the plane is.

The enclosure is the drift's exact interval bound (:meth:`GaussianField.drift_bounds`) plus
terms monotone in one variable each.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
import numpy as np

from ..core.fields import option
from .base import Array, System, grid, ns
from .paper import GaussianField, _gaussian_rows


@dataclass(frozen=True)
class InertialRobot(System):
    """p' = v, v' = grad h(p) - c v + sat(u) on [-bound, bound]^2 x [-speed_bound,
    speed_bound]^2; h is the paper's sum of Gaussian bumps."""

    name = "robot"
    summary = ("a point mass in the paper's terrain: p' = v, v' = grad h(p) - c v + sat(u), "
               "4 states, 2 forces")
    state_names = ("p1", "p2", "v1", "v2")
    control_names = ("u1", "u2")
    plane = (0, 1)

    gaussians: tuple[tuple[float, float, float, float], ...] = option(
        "Gaussian bumps (a_i, mu_i1, mu_i2, sigma_i) of the potential h (the paper's)",
        parse=_gaussian_rows)
    damping: float = option("viscous damping c [1 / s]: v' = f(p) - c v + sat(u)", 0.0, 1e3)
    u_max: float = option("force saturation |u_i| <= u_max (per unit mass)", 0.0, 1e3,
                          open_lo=True)
    bound: float = option("the position box [-bound, bound]^2", 0.0, 1e3, open_lo=True)
    speed_bound: float = option("the velocity box [-speed_bound, speed_bound]^2", 0.0, 1e3,
                                open_lo=True)
    dt: float = option("explicit Euler step [s]", 0.0, 1.0, open_lo=True)
    rest_margin: float = option("a rest point is held with at most (1 - margin) u_max",
                                0.0, 0.9)

    # ---- the protocol's sizes and bounds
    @property
    def lo(self) -> np.ndarray:
        return -self.hi

    @property
    def hi(self) -> np.ndarray:
        return np.array([self.bound, self.bound, self.speed_bound, self.speed_bound])

    @property
    def u_bound(self) -> np.ndarray:
        return np.full(2, self.u_max)

    @property
    def state_labels(self) -> tuple[str, ...]:
        return ("$p_1$", "$p_2$", "$v_1$", "$v_2$")

    @property
    def field(self) -> GaussianField:
        """The paper's system over the same terrain: its drift f = grad h and potential h."""
        return _field(self.gaussians, self.u_max, self.bound)

    # ---- the dynamics
    def drift(self, p: Array) -> Array:
        """f(p) = grad h(p).  p: (batch, 2) -> (batch, 2)."""
        return self.field.drift(p)

    def dynamics(self, x: Array, u: Array) -> Array:
        """(p, v)' = (v, f(p) - c v + sat(u)).  x: (batch, 4), u: (batch, 2) -> (batch, 4)."""
        xp = ns(x)
        p, v = x[:, :2], x[:, 2:]
        acc = self.drift(p) - self.damping * v + self.saturate(u)
        return xp.concatenate([v, acc], -1) if xp is np else xp.cat([v, acc], -1)

    def scalar_field(self, x: np.ndarray) -> np.ndarray:
        """The terrain's potential h at each state's position (what the figures shade)."""
        return self.field.potential(np.asarray(x)[:, :2])

    def energy(self, x: Array) -> Array:
        """E = |v|^2 / 2 - h(p) (per unit mass; the drift is +grad h, so -h is the potential
        energy): without damping and force it is conserved, and dE/dt = -c |v|^2 + u . v.
        x: (batch, 4) -> (batch,)."""
        v = x[:, 2:]
        return 0.5 * (v * v).sum(-1) - self.field.potential(x[:, :2])

    def enclosure(self, x_lo: np.ndarray, x_hi: np.ndarray, u_lo: np.ndarray,
                  u_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """p' = v is the velocity's interval; v' is the sum of f(p) (its exact bound), -c v
        (decreasing in v) and sat(u) (increasing). The magnitude is the terms' largest
        absolute values."""
        x_lo, x_hi = np.asarray(x_lo, dtype=np.float64), np.asarray(x_hi, dtype=np.float64)
        u_lo = np.clip(np.asarray(u_lo, dtype=np.float64), -self.u_max, self.u_max)
        u_hi = np.clip(np.asarray(u_hi, dtype=np.float64), -self.u_max, self.u_max)
        f_lo, f_hi = self.field.drift_bounds(x_lo[:, :2], x_hi[:, :2])
        v_lo, v_hi = x_lo[:, 2:], x_hi[:, 2:]
        c = self.damping
        acc_lo = f_lo - c * v_hi + u_lo
        acc_hi = f_hi - c * v_lo + u_hi
        v_mag = np.maximum(np.abs(v_lo), np.abs(v_hi))
        acc_mag = np.maximum(np.abs(f_lo), np.abs(f_hi)) + c * v_mag \
            + np.maximum(np.abs(u_lo), np.abs(u_hi))
        return (np.concatenate([v_lo, acc_lo], -1), np.concatenate([v_hi, acc_hi], -1),
                np.concatenate([v_mag, acc_mag], -1))

    def jacobian_bounds(self, x_lo: np.ndarray, x_hi: np.ndarray, u_lo: np.ndarray,
                        u_hi: np.ndarray) -> tuple[np.ndarray, ...]:
        """dF/dx = [[0, I], [df/dp, -c I]] with df/dp bounded by
        :meth:`GaussianField.drift_jacobian_bounds`; dF/du = [[0], [I]] (sat is the identity
        inside the bound)."""
        x_lo = np.asarray(x_lo, dtype=np.float64)
        N = len(x_lo)
        H_lo, H_hi = self.field.drift_jacobian_bounds(x_lo[:, :2], np.asarray(x_hi)[:, :2])
        Jx = np.zeros((N, 4, 4))
        Jx[:, 0, 2] = Jx[:, 1, 3] = 1.0
        Jx[:, 2, 2] = Jx[:, 3, 3] = -self.damping
        Jx_lo, Jx_hi = Jx.copy(), Jx.copy()
        Jx_lo[:, 2:, :2], Jx_hi[:, 2:, :2] = H_lo, H_hi
        Ju = np.zeros((N, 4, 2))
        Ju[:, 2, 0] = Ju[:, 3, 1] = 1.0
        return Jx_lo, Jx_hi, Ju, Ju.copy()

    # ---- rest points: the plane v = 0
    def rest_control(self, x: np.ndarray) -> np.ndarray:
        """u* = -f(p) at v = 0; NaN off the rest plane or past u_max."""
        x = np.asarray(x, dtype=np.float64)
        u = -self.drift(x[:, :2])
        off = np.any(np.abs(x[:, 2:]) > 1e-9, axis=-1, keepdims=True)
        return np.where(off | (np.abs(u) > self.u_max), np.nan, u)

    def is_rest(self, x: np.ndarray, margin: float | None = None) -> np.ndarray:
        """Whether each state is a rest point held within (1 - margin) u_max (by default the
        system's own ``rest_margin``)."""
        return super().is_rest(x, self.rest_margin if margin is None else margin)

    def _rest(self, p: np.ndarray) -> np.ndarray:
        """(k, 2) positions -> (k,): whether (p, 0) is a rest point within the margin."""
        u = -self.drift(np.asarray(p, dtype=np.float64))
        return np.all(np.abs(u) <= (1 - self.rest_margin) * self.u_max * (1 + 1e-12), -1)

    def _at_rest(self, p: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(p, dtype=np.float64))
        return np.concatenate([p, np.zeros_like(p)], -1)

    def sample_centre(self, rng: np.random.Generator) -> np.ndarray:
        """p* uniform over the rest positions of the box (a uniform draw, redrawn until it is
        one: with the paper's field, the first), v* = 0."""
        while True:
            p = rng.uniform(-self.bound, self.bound, size=2)
            if self._rest(p[None])[0]:
                return self._at_rest(p)[0]

    def sample_centre_in(self, rng: np.random.Generator, center: np.ndarray, r: float
                         ) -> np.ndarray:
        """A rest point inside the ball: p* uniform over the disc the plane v = 0 cuts from
        it (an angle, then a distance), v* = 0; the ball's centre where 64 draws find no rest
        position there (the planner's spacing rule then refuses it)."""
        c = np.asarray(center, dtype=np.float64)
        half = float(np.sqrt(max(r * r - float(c[2:] @ c[2:]), 0.0)))
        for _ in range(64):
            a, d = rng.uniform(0, 2 * np.pi), half * np.sqrt(rng.uniform(0, 1))
            p = c[:2] + d * np.array([np.cos(a), np.sin(a)])
            if self._rest(p[None])[0]:
                return self._at_rest(p)[0]
        return c.copy()

    def coverage_grid(self, k: int) -> np.ndarray:
        """The rest positions among a k x k grid over the position box, at v = 0."""
        p = grid(-np.full(2, self.bound), np.full(2, self.bound), k)
        return self._at_rest(p[self._rest(p)])


@functools.lru_cache(maxsize=16)
def _field(gaussians: tuple, u_max: float, bound: float) -> GaussianField:
    """The paper's system with these bumps (its step is unused here)."""
    return GaussianField(gaussians=gaussians, u_max=u_max, bound=bound, dt=0.01)
