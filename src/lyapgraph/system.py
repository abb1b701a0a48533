"""The paper's system: x' = grad h(x) + sat(u), in one batched function (eq. system, eq. h).

This module is the one place the dynamics live. Every part of the project (the gymnasium env,
the vectorized env, the Lyapunov fit, the radius check, closed-loop execution, the figures)
calls :func:`drift` / :func:`step` below on arrays of shape (batch, STATE_DIM); both accept
numpy arrays or torch tensors and return the same kind. What a system provides is:

- ``STATE_DIM`` and the box ``[-bound, bound]^n`` (``SystemParams.bound``);
- :func:`drift` f(x) (and :func:`potential` h for the paper's figure);
- :func:`velocity` / :func:`step`: f + sat(u) and one explicit Euler step of ``dt``;
- :func:`drift_bounds`: an enclosure of f over boxes, for proofs over regions.

Another system replaces the drift section and its parameters; the rest of the kit is written
against the functions above.

The paper prints the Gaussian exponent without its minus sign; a Gaussian needs it.
"""

from __future__ import annotations

import functools
from typing import Any, Sequence, TypeVar

import numpy as np

from .params import Obstacle, SystemParams

Array = TypeVar("Array")  # np.ndarray or torch.Tensor, returned as given

STATE_DIM = 2   # the state and the control have this many components


def _ns(x: Any) -> Any:
    """The array namespace of ``x``: numpy, or torch for a tensor (imported only then)."""
    if type(x).__module__.startswith("torch"):
        import torch
        return torch
    return np


@functools.lru_cache(maxsize=16)
def _gaussians(gaussians: tuple[tuple[float, ...], ...]) -> tuple[np.ndarray, ...]:
    """a, mu, sigma, 2 sigma^2 and sigma^2 of the bumps, computed once per parameter set."""
    g = np.asarray(gaussians, dtype=np.float64)
    a, m, s = g[:, 0], g[:, 1:3], g[:, 3]
    out = (a, m, s, 2 * s ** 2, s ** 2)
    for v in out:
        v.flags.writeable = False     # shared by every call
    return out


def _consts(sys: SystemParams, x: Any) -> tuple[Any, ...]:
    """(a, mu, sigma, 2 sigma^2, sigma^2) in x's array kind (numpy: cached, read-only)."""
    consts = _gaussians(sys.gaussians)
    if _ns(x) is np:
        return consts
    import torch
    a, m, s = (torch.tensor(v, dtype=x.dtype, device=x.device) for v in consts[:3])
    return a, m, s, 2 * s ** 2, s ** 2      # in x's precision, as the formulas round


def potential(x: Array, sys: SystemParams) -> Array:
    """h(x) = sum_i a_i exp(-|x - m_i|^2 / (2 s_i^2)).  x: (batch, 2) -> (batch,)."""
    xp = _ns(x)
    a, m, _, two_s2, _ = _consts(sys, x)
    d = x[:, None, :] - m[None]
    return (a * xp.exp(-(d ** 2).sum(-1) / two_s2)).sum(-1)


def drift(x: Array, sys: SystemParams) -> Array:
    """f(x) = grad h(x), analytic.  x: (batch, 2) -> (batch, 2), units of state per second."""
    xp = _ns(x)
    a, m, _, two_s2, s2 = _consts(sys, x)
    d = x[:, None, :] - m[None]                                   # (batch, G, 2)
    g = a * xp.exp(-(d ** 2).sum(-1) / two_s2) / s2               # (batch, G)
    return -(g[..., None] * d).sum(1)


def drift_bounds(lo: np.ndarray, hi: np.ndarray, sys: SystemParams
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of f over each box [lo, hi]: for every x in the box,
    f_lo <= f(x) <= f_hi componentwise.  lo, hi: (batch, 2) -> two (batch, 2) arrays.

    Each bump contributes c_i e_i(x) d(x), d = x - m_i, c_i = -a_i / s_i^2 and
    e_i = exp(-|d|^2 / (2 s_i^2)) in (0, 1]; interval arithmetic on d, |d|^2 and the monotone
    exp encloses every factor, and the product of intervals encloses the product. The result
    is widened by a few ulps of its terms' magnitudes for float64 rounding."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    a, m, s, two_s2, s2 = _gaussians(sys.gaussians)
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


def saturate(u: Array, sys: SystemParams) -> Array:
    """Clip each control component to [-u_max, u_max]."""
    return _ns(u).clip(u, -sys.u_max, sys.u_max)


def velocity(x: Array, u: Array, sys: SystemParams) -> Array:
    """x' = f(x) + sat(u).  x, u: (batch, 2) -> (batch, 2)."""
    return drift(x, sys) + saturate(u, sys)


def step(x: Array, u: Array, sys: SystemParams) -> Array:
    """One explicit Euler step of length sys.dt.  x, u: (batch, 2) -> (batch, 2)."""
    return x + sys.dt * velocity(x, u, sys)


def normalize(x: Array, sys: SystemParams) -> Array:
    """Map the box [-bound, bound]^2 to [-1, 1]^2 (the policy's observation)."""
    return x / sys.bound


def obstacle_distance(x: np.ndarray, obstacles: Sequence[Obstacle]) -> np.ndarray:
    """(batch, 2) -> (batch,): distance to the nearest obstacle surface (<0 inside); inf if none."""
    out = np.full(x.shape[0], np.inf)
    for ob in obstacles:
        out = np.minimum(out, np.linalg.norm(x - np.asarray(ob.center), axis=-1) - ob.radius)
    return out


def sample_disc(rng: np.random.Generator, center: np.ndarray, r_in: float, r_out: float,
                n: int, by: str = "area") -> np.ndarray:
    """n states in the annulus r_in <= |x - center| <= r_out, uniform by 'area' or by
    'radius' (uniform distance, denser near the center).  -> (n, 2)."""
    if by == "area":
        r = np.sqrt(rng.uniform(r_in ** 2, r_out ** 2, size=n))
    else:
        r = rng.uniform(r_in, r_out, size=n)
    th = rng.uniform(0.0, 2 * np.pi, size=n)
    return np.asarray(center, dtype=np.float64) + np.stack([r * np.cos(th), r * np.sin(th)], -1)
