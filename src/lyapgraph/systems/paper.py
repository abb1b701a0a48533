"""The paper's system: x' = grad h(x) + sat(u) on [-bound, bound]^2 (eq. system, eq. h).

The state and the control both have two components; the drift f = grad h is the gradient of
a sum of Gaussian bumps, small (max |f| < 0.11) next to the control bound 0.5, so a constant
control holds every state of the box still: the rest set is the whole box.

The paper prints the Gaussian exponent without its minus sign; a Gaussian needs it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.fields import ParamsError, check_number, option
from .base import Array, System, grid, ns


def _gaussian_rows(key: str, value: Any) -> tuple[tuple[float, float, float, float], ...]:
    """params.yaml's ``system.gaussians``: 1 to 64 rows [a, mu1, mu2, sigma], sigma > 0."""
    if not isinstance(value, list) or not value or len(value) > 64:
        raise ParamsError(f"{key}: expected a list of 1 to 64 [a, mu1, mu2, sigma]")
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != 4:
            raise ParamsError(f"{key}[{i}]: expected [a, mu1, mu2, sigma]")
        a, m1, m2 = (check_number(f"{key}[{i}]", v, float, {"lo": -1e3, "hi": 1e3})
                     for v in row[:3])
        s = check_number(f"{key}[{i}].sigma", row[3], float,
                         {"lo": 0, "open_lo": True, "hi": 1e3})
        rows.append((a, m1, m2, s))
    return tuple(rows)


@functools.lru_cache(maxsize=16)
def _gaussians(gaussians: tuple[tuple[float, ...], ...]) -> tuple[np.ndarray, ...]:
    """a, mu, sigma, 2 sigma^2 and sigma^2 of the bumps, computed once per parameter set."""
    g = np.asarray(gaussians, dtype=np.float64)
    a, m, s = g[:, 0], g[:, 1:3], g[:, 3]
    out = (a, m, s, 2 * s ** 2, s ** 2)
    for v in out:
        v.flags.writeable = False     # shared by every call
    return out


@dataclass(frozen=True)
class GaussianField(System):
    """The paper's system (eq. system, eq. h, Table of Gaussian parameters)."""

    name = "paper"
    summary = "the paper's 2-D system: x' = grad h(x) + sat(u), h a sum of Gaussian bumps"
    state_names = ("x1", "x2")
    control_names = ("u1", "u2")

    gaussians: tuple[tuple[float, float, float, float], ...] = option(
        "Gaussian bumps (a_i, mu_i1, mu_i2, sigma_i) of the potential h", parse=_gaussian_rows)
    u_max: float = option("control saturation |u_i| <= u_max", 0.0, 1e3, open_lo=True)
    bound: float = option("half-width of the region of interest [-bound, bound]^2", 0.0, 1e3,
                          open_lo=True)
    dt: float = option("explicit Euler integration step [s] (not in the paper)", 0.0, 1.0,
                       open_lo=True)

    # ---- the protocol's sizes and bounds
    @property
    def lo(self) -> np.ndarray:
        return np.full(2, -self.bound)

    @property
    def hi(self) -> np.ndarray:
        return np.full(2, self.bound)

    @property
    def u_bound(self) -> np.ndarray:
        return np.full(2, self.u_max)

    def key_fields(self) -> dict[str, Any]:
        """The node cache's view of the system: its four parameters, as every stored node of
        the paper's system was keyed before systems had names (other systems add theirs)."""
        return {"gaussians": self.gaussians, "u_max": self.u_max, "bound": self.bound,
                "dt": self.dt}

    @property
    def max_speed(self) -> float:     # type: ignore[override]
        """|x'| <= sqrt(2) u_max + max |f|, and max |f| < 0.11 (a test checks it)."""
        return np.sqrt(2) * self.u_max + 0.11

    # ---- the Gaussian field
    def _consts(self, x: Any) -> tuple[Any, ...]:
        """(a, mu, sigma, 2 sigma^2, sigma^2) in x's array kind (numpy: cached, read-only)."""
        consts = _gaussians(self.gaussians)
        if ns(x) is np:
            return consts
        import torch
        a, m, s = (torch.tensor(v, dtype=x.dtype, device=x.device) for v in consts[:3])
        return a, m, s, 2 * s ** 2, s ** 2      # in x's precision, as the formulas round

    def potential(self, x: Array) -> Array:
        """h(x) = sum_i a_i exp(-|x - m_i|^2 / (2 s_i^2)).  x: (batch, 2) -> (batch,)."""
        xp = ns(x)
        a, m, _, two_s2, _ = self._consts(x)
        d = x[:, None, :] - m[None]
        return (a * xp.exp(-(d ** 2).sum(-1) / two_s2)).sum(-1)

    scalar_field = potential      # what the system figure shades

    def drift(self, x: Array) -> Array:
        """f(x) = grad h(x), analytic.  x: (batch, 2) -> (batch, 2), state units per second."""
        xp = ns(x)
        a, m, _, two_s2, s2 = self._consts(x)
        d = x[:, None, :] - m[None]                                   # (batch, G, 2)
        g = a * xp.exp(-(d ** 2).sum(-1) / two_s2) / s2               # (batch, G)
        return -(g[..., None] * d).sum(1)

    unforced = drift

    def drift_bounds(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of f over each box [lo, hi]: for every x in the box,
        f_lo <= f(x) <= f_hi componentwise.  lo, hi: (batch, 2) -> two (batch, 2) arrays.

        Each bump contributes c_i e_i(x) d(x), d = x - m_i, c_i = -a_i / s_i^2 and
        e_i = exp(-|d|^2 / (2 s_i^2)) in (0, 1]; interval arithmetic on d, |d|^2 and the
        monotone exp encloses every factor, and the product of intervals encloses the
        product. The result is widened by a few ulps of its terms' magnitudes for float64
        rounding."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        a, m, s, two_s2, s2 = _gaussians(self.gaussians)
        d_lo = lo[:, None, :] - m[None]                          # (batch, G, 2)
        d_hi = hi[:, None, :] - m[None]
        # |d_j|^2 over [d_lo, d_hi]: 0 if the interval holds 0, else the nearer end squared
        sq_min = np.where((d_lo <= 0) & (d_hi >= 0), 0.0, np.minimum(d_lo ** 2, d_hi ** 2))
        sq_max = np.maximum(d_lo ** 2, d_hi ** 2)
        e_lo = np.exp(-sq_max.sum(-1) / two_s2)[..., None]       # (batch, G, 1)
        e_hi = np.exp(-sq_min.sum(-1) / two_s2)[..., None]
        # e > 0, so e * d ranges over [min(e_lo d_lo, e_hi d_lo), max(e_lo d_hi, e_hi d_hi)]
        p_lo = np.minimum(e_lo * d_lo, e_hi * d_lo)
        p_hi = np.maximum(e_lo * d_hi, e_hi * d_hi)
        c = (-a / s2)[None, :, None]
        q_lo, q_hi = np.where(c >= 0, c * p_lo, c * p_hi), np.where(c >= 0, c * p_hi, c * p_lo)
        # a few ulps of every term (exp, products and sums each round once)
        pad = 1e-12 * (np.abs(q_lo) + np.abs(q_hi)).sum(1) + 1e-300
        return q_lo.sum(1) - pad, q_hi.sum(1) + pad

    def drift_jacobian_bounds(self, lo: np.ndarray, hi: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the drift's Jacobian df/dx (the Hessian of h) over each box: for every x
        in [lo, hi], J_lo <= df/dx(x) <= J_hi entrywise.  lo, hi: (batch, 2) -> two
        (batch, 2, 2) arrays.

        Each bump contributes c_i e_i(x) (d_j d_k / s_i^2 - delta_jk), c_i = a_i / s_i^2: the
        same enclosure of e_i as :meth:`drift_bounds`, exact squares on the diagonal and
        interval products off it, widened by a few ulps of the terms."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        a, m, s, two_s2, s2 = _gaussians(self.gaussians)
        d_lo = lo[:, None, :] - m[None]                          # (batch, G, 2)
        d_hi = hi[:, None, :] - m[None]
        sq_min = np.where((d_lo <= 0) & (d_hi >= 0), 0.0, np.minimum(d_lo ** 2, d_hi ** 2))
        sq_max = np.maximum(d_lo ** 2, d_hi ** 2)
        e_lo = np.exp(-sq_max.sum(-1) / two_s2)                  # (batch, G)
        e_hi = np.exp(-sq_min.sum(-1) / two_s2)
        c = a / s2
        J_lo = np.zeros((len(lo), 2, 2))
        J_hi = np.zeros((len(lo), 2, 2))
        mag = np.zeros((len(lo), 2, 2))
        for j in range(2):
            for k in range(2):
                if j == k:
                    t_lo, t_hi = sq_min[..., j] / s2 - 1.0, sq_max[..., j] / s2 - 1.0
                else:
                    p = np.stack([d_lo[..., j] * d_lo[..., k], d_lo[..., j] * d_hi[..., k],
                                  d_hi[..., j] * d_lo[..., k], d_hi[..., j] * d_hi[..., k]])
                    t_lo, t_hi = p.min(0) / s2, p.max(0) / s2
                q = np.stack([e_lo * t_lo, e_lo * t_hi, e_hi * t_lo, e_hi * t_hi])
                q_lo, q_hi = q.min(0), q.max(0)                 # e t over the box
                r_lo = np.where(c >= 0, c * q_lo, c * q_hi)
                r_hi = np.where(c >= 0, c * q_hi, c * q_lo)
                J_lo[:, j, k], J_hi[:, j, k] = r_lo.sum(-1), r_hi.sum(-1)
                mag[:, j, k] = (np.abs(r_lo) + np.abs(r_hi)).sum(-1)
        pad = 1e-12 * mag + 1e-300
        return J_lo - pad, J_hi + pad

    # ---- the protocol's dynamics
    def saturate(self, u: Array) -> Array:
        """Clip each control component to [-u_max, u_max]."""
        return ns(u).clip(u, -self.u_max, self.u_max)

    def dynamics(self, x: Array, u: Array) -> Array:
        """x' = f(x) + sat(u).  x, u: (batch, 2) -> (batch, 2)."""
        return self.drift(x) + self.saturate(u)

    def control(self, a: np.ndarray) -> np.ndarray:
        """u = u_max clip(a, -1, 1): the paper's saturation of the policy's action."""
        return self.u_max * np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)

    def normalize(self, x: Array) -> Array:
        """Map the box [-bound, bound]^2 to [-1, 1]^2 (the policy's observation)."""
        return x / self.bound

    def normalize_shift(self, s: np.ndarray) -> np.ndarray:
        return np.asarray(s, dtype=np.float64) / self.bound

    def enclosure(self, x_lo: np.ndarray, x_hi: np.ndarray, u_lo: np.ndarray,
                  u_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """f's bounds (:meth:`drift_bounds`) plus the input's; the magnitude is |f|'s bounds
        and the input's full range."""
        dl, du = self.drift_bounds(x_lo, x_hi)
        return dl + u_lo, du + u_hi, np.abs(dl) + np.abs(du) + 2 * self.u_max

    # ---- rest points: every state of the box
    def rest_control(self, x: np.ndarray) -> np.ndarray:
        """u = -f(x) holds x still; NaN where that exceeds u_max (never inside the box)."""
        u = -self.drift(np.asarray(x, dtype=np.float64))
        return np.where(np.abs(u) <= self.u_max, u, np.nan)

    def sample_centre(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform in the box (the paper's draw of x_k)."""
        return rng.uniform(-self.bound, self.bound, size=2)

    def coverage_grid(self, k: int) -> np.ndarray:
        """A k x k grid over the whole box."""
        return grid(self.lo, self.hi, k)
