"""A test system added as a user would add one: this module and its registration only.

x' = A x + B sat(u) with three states and one input, A Hurwitz (a lightly damped rotation in
(x1, x2) and a decay in x3), B = (0, 1, 1). A constant input u* holds the state still at
x* = -A^-1 B u*, so the rest points form a line through the origin; nodes are centred on it
and the coverage grid lies along it. Nothing in ``src/`` names this system: the tests import
this module (or name it in ``$LYAPGRAPH_SYSTEMS``), and its ``register`` call adds it.
:class:`LinearPlant`, the same dynamics with A and B given whole, serves the unit tests of
the trainers and the verifier.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lyapgraph.core.fields import option
from lyapgraph.systems import System, register
from lyapgraph.systems.base import ns


class _LinearDynamics:
    """x' = A x + B sat(u) for a system with ``A``, ``B``, ``u_max``, ``bound`` and
    ``rest_margin``: the dynamics, their exact interval enclosure, and the rest points
    x* = -A^-1 B u* (a line through the origin for one input)."""

    @property
    def lo(self) -> np.ndarray:
        return np.full(len(self.A), -self.bound)

    @property
    def hi(self) -> np.ndarray:
        return np.full(len(self.A), self.bound)

    @property
    def u_bound(self) -> np.ndarray:
        return np.full(np.shape(self.B)[1], self.u_max)

    def dynamics(self, x, u):
        A, B = np.asarray(self.A, dtype=np.float64), np.asarray(self.B, dtype=np.float64)
        if ns(x) is not np:
            import torch
            A = torch.as_tensor(A, dtype=x.dtype, device=x.device)
            B = torch.as_tensor(B, dtype=x.dtype, device=x.device)
        return x @ A.T + self.saturate(u) @ B.T

    def enclosure(self, x_lo, x_hi, u_lo, u_hi):
        """Interval arithmetic on A x + B u: each term at the end its coefficient's sign picks."""
        M = np.hstack([self.A, self.B])
        lo = np.hstack([x_lo, np.clip(u_lo, -self.u_max, self.u_max)])
        hi = np.hstack([x_hi, np.clip(u_hi, -self.u_max, self.u_max)])
        pos, neg = np.maximum(M, 0), np.minimum(M, 0)
        f_lo = lo @ pos.T + hi @ neg.T
        f_hi = hi @ pos.T + lo @ neg.T
        mag = np.maximum(np.abs(lo), np.abs(hi)) @ np.abs(M).T
        return f_lo, f_hi, mag

    def rest_point(self, u: np.ndarray) -> np.ndarray:
        """(k,) inputs -> (k, n): x* = -A^-1 B u* (one input)."""
        return 0.0 - (np.linalg.solve(self.A, self.B) @ np.atleast_1d(u)[None]).T   # no -0.0

    def rest_control(self, x):
        """The u with A x + B u = 0, least squares; NaN where x is off the rest set or u
        exceeds the bound."""
        A, B = np.asarray(self.A, dtype=np.float64), np.asarray(self.B, dtype=np.float64)
        x = np.asarray(x, dtype=np.float64)
        u = np.linalg.lstsq(B, -(x @ A.T).T, rcond=None)[0].T
        off = np.linalg.norm(x @ A.T + u @ B.T, axis=-1) > 1e-9
        return np.where(off[:, None] | (np.abs(u) > self.u_max), np.nan, u)

    def _u_range(self) -> float:
        return (1 - self.rest_margin) * self.u_max

    def sample_centre(self, rng: np.random.Generator) -> np.ndarray:
        return self.rest_point(rng.uniform(-self._u_range(), self._u_range()))[0]

    def coverage_grid(self, k: int) -> np.ndarray:
        return self.rest_point(np.linspace(-self._u_range(), self._u_range(), k))


@dataclass(frozen=True)
class LinearPlant(_LinearDynamics, System):
    """x' = A x + B sat(u) with A and B given whole: a plant of any size for unit tests
    (not registered: tests build it directly)."""

    name = "linear_plant"
    summary = "x' = A x + B sat(u), A and B given"
    state_names = ("x1", "x2", "x3")
    control_names = ("u",)

    A: tuple = ((-1.0, 1.0, 0.0), (0.0, -1.0, 1.0), (0.0, 0.0, 0.5))
    B: tuple = ((0.0,), (0.0,), (1.0,))
    u_max: float = 4.0
    bound: float = 1.0
    dt: float = 0.01
    rest_margin: float = 0.0


@register
@dataclass(frozen=True)
class Linear3(_LinearDynamics, System):
    """x' = A x + B sat(u): A = [[-damping, rate, 0], [-rate, -damping, 0], [0, 0, -decay]]."""

    name = "linear3"
    summary = "a test system: three states, one saturated input, a line of rest points"
    state_names = ("x1", "x2", "x3")
    control_names = ("u",)

    rate: float = option("rotation rate in (x1, x2)", 0.0, 10.0)
    damping: float = option("damping of (x1, x2)", 0.0, 10.0, open_lo=True)
    decay: float = option("decay rate of x3", 0.0, 10.0, open_lo=True)
    u_max: float = option("input bound |u| <= u_max", 0.0, 10.0, open_lo=True)
    bound: float = option("half-width of the box [-bound, bound]^3", 0.0, 100.0, open_lo=True)
    dt: float = option("explicit Euler step [s]", 0.0, 1.0, open_lo=True)
    rest_margin: float = option("rest points held with at most (1 - margin) u_max", 0.0, 0.9)

    @property
    def A(self) -> np.ndarray:
        return np.array([[-self.damping, self.rate, 0.0], [-self.rate, -self.damping, 0.0],
                         [0.0, 0.0, -self.decay]])

    @property
    def B(self) -> np.ndarray:
        return np.array([[0.0], [1.0], [1.0]])


def rim_steps(q, pr, f, starts: int, limit: int) -> tuple[np.ndarray, bool]:
    """Euler steps each of ``starts`` states on the rim of a proved quadratic's ellipsoid
    {W = pr.zc} (fixed-seed directions) takes to enter its terminal set {W < zc0} under the
    funnel's policy -> (steps per start, whether all entered within ``limit`` steps)."""
    from lyapgraph.checks import verify as V
    s, pr_zc, zc0 = f.system, pr.zc, pr.zc0
    u = np.random.default_rng(0).standard_normal((starts, len(q.eq)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x = np.sqrt(pr_zc) * (1 - 1e-9) * u @ np.linalg.cholesky(np.linalg.inv(q.P)).T
    steps = np.zeros(len(x), dtype=int)
    live = np.ones(len(x), bool)
    for _ in range(limit):
        live = q.at(x)[0] >= zc0
        if not live.any():
            break
        steps += live
        x = np.where(live[:, None], s.step(x, s.control(V.forward(f.policy, s.normalize(x)))),
                     x)
    return steps, not live.any()
