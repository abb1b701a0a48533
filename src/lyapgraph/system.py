"""The paper's system: x' = grad h(x) + sat(u), in one batched function (eq. system, eq. h).

Every part of the project (the gymnasium env, the vectorized env, the Lyapunov fit, the radius
check, closed-loop execution, the figures) calls :func:`drift` / :func:`step` below on arrays of
shape (batch, 2). Both accept numpy arrays or torch tensors and return the same kind.

The paper prints the Gaussian exponent without its minus sign; a Gaussian needs it (DESIGN.md).
"""

from __future__ import annotations

import functools
from typing import Any, Sequence, TypeVar

import numpy as np

from .params import Obstacle, SystemParams

Array = TypeVar("Array")  # np.ndarray or torch.Tensor, returned as given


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


def in_box(x: np.ndarray, bound: float) -> np.ndarray:
    """(batch, 2) -> (batch,) bool: inside [-bound, bound]^2."""
    return np.all(np.abs(x) <= bound, axis=-1)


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
