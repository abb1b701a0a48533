"""The System protocol: what every part of the kit knows about a plant, and nothing more.

A system is a frozen dataclass of its parameters (the ``system:`` section of ``params.yaml``
less its ``name``) that also carries the behaviour the kit needs:

- ``state_dim`` n and ``control_dim`` m; the state box ``lo <= x <= hi`` per coordinate and
  the control bound ``|u_i| <= u_bound_i`` per input;
- :meth:`System.dynamics` ``x' = F(x, u)`` with the input saturated inside, batched over
  ``(batch, n)`` states and ``(batch, m)`` controls, on numpy arrays or torch tensors
  (returned as given), and :meth:`System.step`, the explicit Euler step of ``dt`` that the
  simulator, the envs, execution, the audit and the verifier all take;
- the rest points a node may be centred on (:meth:`System.rest_control`: the constant control
  that holds a state still), how to draw a centre from them and lay a coverage grid over them;
- :meth:`System.enclosure`: F over a box of states and a box of inputs, for the verifier
  (and, optionally, :meth:`System.jacobian_bounds`: F's Jacobians over such boxes, which
  tighten the verifier's quadratic certificate);
- the observation normalisation, the coordinates that wrap, and the two coordinates a
  figure draws (``plane``) with their names.

Every method here is batched; a concrete system implements the abstract ones in its own
module under :mod:`lyapgraph.systems` and registers itself there. Nothing outside that
package names a concrete system.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Sequence, TypeVar

import numpy as np

Array = TypeVar("Array")  # np.ndarray or torch.Tensor, returned as given


def ns(x: Any) -> Any:
    """The array namespace of ``x``: numpy, or torch for a tensor (imported only then)."""
    if type(x).__module__.startswith("torch"):
        import torch
        return torch
    return np


class System(ABC):
    """The protocol every registered system implements (see the module's docstring).

    Subclasses are frozen dataclasses; their fields are the system's parameters, validated by
    :func:`lyapgraph.core.fields.build` like every other options group."""

    name: ClassVar[str]                     # the registry's key, `system.name` in params.yaml
    summary: ClassVar[str]                  # one line for `lyapgraph systems`
    state_names: ClassVar[tuple[str, ...]]  # one per coordinate, for tables and axes
    control_names: ClassVar[tuple[str, ...]]
    plane: ClassVar[tuple[int, int]] = (0, 1)   # the coordinates a figure draws
    wraps: ClassVar[tuple[int, ...]] = ()        # coordinates that are angles modulo 2 pi

    # ---- sizes and bounds
    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def control_dim(self) -> int:
        return len(self.control_names)

    @property
    @abstractmethod
    def lo(self) -> np.ndarray:
        """(n,): the state box's lower corner."""

    @property
    @abstractmethod
    def hi(self) -> np.ndarray:
        """(n,): the state box's upper corner."""

    @property
    @abstractmethod
    def u_bound(self) -> np.ndarray:
        """(m,): the control bound per input, |u_i| <= u_bound_i."""

    dt: float        # every system has this field: the simulator's explicit Euler step [s]

    @property
    def state_labels(self) -> tuple[str, ...] | None:
        """The coordinates' axis labels (TeX) where their names do not say them (a scaled
        coordinate); None: the figures name each by ``state_names``."""
        return None

    max_speed: ClassVar[float | None] = None   # a bound on |x'| over all states, if any

    @property
    def scale(self) -> float:
        """The largest half-width of the state box: the size a velocity or speed bound is
        measured against."""
        return float(np.max((self.hi - self.lo) / 2))

    # ---- dynamics
    @abstractmethod
    def dynamics(self, x: Array, u: Array) -> Array:
        """x' = F(x, sat(u)).  x: (batch, n), u: (batch, m) -> (batch, n)."""

    def unforced(self, x: Array) -> Array:
        """F(x, 0), the field a figure draws arrows of."""
        xp = ns(x)
        zeros = np.zeros((x.shape[0], self.control_dim)) if xp is np else x.new_zeros(
            (x.shape[0], self.control_dim))
        return self.dynamics(x, zeros)

    def scalar_field(self, x: np.ndarray) -> np.ndarray | None:
        """A scalar over states a figure may shade (the paper's potential); None: none."""
        return None

    def saturate(self, u: Array) -> Array:
        """Clip each input to [-u_bound_i, u_bound_i]."""
        xp = ns(u)
        if xp is np:
            return np.clip(u, -self.u_bound, self.u_bound)
        import torch
        b = torch.as_tensor(self.u_bound, dtype=u.dtype, device=u.device)
        return torch.clamp(u, -b, b)

    def step(self, x: Array, u: Array) -> Array:
        """One explicit Euler step of length dt.  x: (batch, n), u: (batch, m) -> (batch, n)."""
        return x + self.dt * self.dynamics(x, u)

    def control(self, a: np.ndarray) -> np.ndarray:
        """The plant's input for a policy action in [-1, 1]^m: u = u_bound clip(a, -1, 1)."""
        return self.u_bound * np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)

    def normalize(self, x: Array) -> Array:
        """The policy's observation: the box mapped to [-1, 1]^n."""
        mid, half = (self.hi + self.lo) / 2, (self.hi - self.lo) / 2
        if ns(x) is not np:
            import torch
            mid = torch.as_tensor(mid, dtype=x.dtype, device=x.device)
            half = torch.as_tensor(half, dtype=x.dtype, device=x.device)
        return (x - mid) / half

    def normalize_shift(self, s: np.ndarray) -> np.ndarray:
        """How the observation moves when the state moves by ``s``: obs(x + s) - obs(x)
        (the normalisation is affine)."""
        return np.asarray(s, dtype=np.float64) / ((self.hi - self.lo) / 2)

    @abstractmethod
    def enclosure(self, x_lo: np.ndarray, x_hi: np.ndarray, u_lo: np.ndarray,
                  u_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bounds of F over each box of states and inputs: for every x in [x_lo, x_hi] and u
        in [u_lo, u_hi] (inputs already within the bound), F_lo <= F(x, u) <= F_hi.

        (batch, n), (batch, n), (batch, m), (batch, m) -> F_lo, F_hi and the magnitude of
        their terms, three (batch, n) arrays. The bounds are exact interval arithmetic up to
        the rounding of their last sums; the verifier pads them by the magnitude."""

    def jacobian_bounds(self, x_lo: np.ndarray, x_hi: np.ndarray, u_lo: np.ndarray,
                        u_hi: np.ndarray) -> tuple[np.ndarray, ...] | None:
        """Bounds of F's Jacobians over each box of states and inputs (inputs within the
        closed bound, where sat is the identity): for every x in [x_lo, x_hi] and u in
        [u_lo, u_hi], Jx_lo <= dF/dx <= Jx_hi and Ju_lo <= dF/du <= Ju_hi entrywise (at the
        bound, the one-sided derivatives from inside it).
        -> (batch, n, n) twice and (batch, n, m) twice; None (the default): not given, and
        the verifier's quadratic certificate uses the enclosure alone."""
        return None

    # ---- rest points
    @abstractmethod
    def rest_control(self, x: np.ndarray) -> np.ndarray:
        """(batch, n) -> (batch, m): the constant control that holds each state still
        (F(x, u) = 0), NaN where no control within the bound does."""

    def is_rest(self, x: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(batch, n) -> (batch,): whether a control within (1 - margin) u_bound holds x."""
        u = self.rest_control(np.asarray(x, dtype=np.float64))
        return np.all(np.abs(u) <= (1 - margin) * self.u_bound, axis=-1)

    @abstractmethod
    def sample_centre(self, rng: np.random.Generator) -> np.ndarray:
        """(n,): one candidate centre drawn from the rest set (the planner's draw)."""

    def sample_centre_in(self, rng: np.random.Generator, center: np.ndarray, r: float
                         ) -> np.ndarray:
        """(n,): a candidate centre drawn from the rest set inside the ball of radius r about
        ``center`` (the planner's draw inside a trusted ball). This default is for a system
        whose every state is a rest point: uniform in the ball (in the plane an angle, then
        a distance, the draw every stored build was made with); a system with a smaller
        rest set draws from it."""
        center = np.asarray(center, dtype=np.float64)
        if len(center) == 2:
            a, d = rng.uniform(0, 2 * np.pi), r * np.sqrt(rng.uniform(0, 1))
            return center + d * np.array([np.cos(a), np.sin(a)])
        return sample_shell(rng, center, 0.0, r, 1, "area", len(center))[0]

    @abstractmethod
    def coverage_grid(self, k: int) -> np.ndarray:
        """(K, n): k points per free axis of the rest set, the planner's coverage test."""

    # ---- geometry
    def sample_state(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """States uniform in the box: (n,) for one, else (n_states, n)."""
        return rng.uniform(self.lo, self.hi, None if n is None else (n, self.state_dim))

    def in_box(self, x: np.ndarray) -> np.ndarray:
        """(batch, n) -> (batch,): whether each state lies in the box."""
        x = np.asarray(x, dtype=np.float64)
        return np.all((x >= self.lo) & (x <= self.hi), axis=-1)

    def project(self, x: np.ndarray) -> np.ndarray:
        """(..., n) -> (..., 2): the two coordinates a figure draws and obstacles live in."""
        return np.asarray(x)[..., list(self.plane)]

    def sample_ball(self, rng: np.random.Generator, center: np.ndarray, r_in: float,
                    r_out: float, n: int, by: str = "area") -> np.ndarray:
        """n states with r_in <= |x - center| <= r_out: uniform in volume ('area') or uniform
        in distance ('radius', denser near the centre).  -> (n, state_dim)."""
        return sample_shell(rng, center, r_in, r_out, n, by, self.state_dim)

    def describe(self) -> dict[str, Any]:
        """The parameters as plain values, for `lyapgraph systems` and tables."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def key_fields(self) -> dict[str, Any]:
        """What names this system in a cache or proof key: its name and its parameters."""
        return {"system": self.name, **self.describe()}


def sample_shell(rng: np.random.Generator, center: Any, r_in: float, r_out: float, n: int,
                 by: str, dim: int) -> np.ndarray:
    """n points in the shell r_in <= |x - center| <= r_out of R^dim, by volume ('area') or
    by distance ('radius').  -> (n, dim).

    In the plane the direction is an angle drawn after the radius (the draw every stored
    build was made with); in other dimensions it is a normalised Gaussian vector."""
    if by == "area":
        r = (rng.uniform(r_in ** dim, r_out ** dim, size=n)) ** (1.0 / dim) if dim != 2 \
            else np.sqrt(rng.uniform(r_in ** 2, r_out ** 2, size=n))
    else:
        r = rng.uniform(r_in, r_out, size=n)
    c = np.asarray(center, dtype=np.float64)
    if dim == 2:
        th = rng.uniform(0.0, 2 * np.pi, size=n)
        return c + np.stack([r * np.cos(th), r * np.sin(th)], -1)
    d = rng.standard_normal((n, dim))
    d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
    return c + r[:, None] * d


def sphere_directions(k: int, dim: int) -> np.ndarray:
    """(D, dim) unit vectors spread over the sphere: in the plane k evenly spaced angles
    (D = k); otherwise the 2 dim axis directions and k dim more from a fixed-seed Gaussian
    draw (D = (k + 2) dim), the same on every call."""
    if dim == 2:
        th = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
        return np.stack([np.cos(th), np.sin(th)], -1)
    d = np.random.default_rng(0).standard_normal((k * dim, dim))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.concatenate([np.eye(dim), -np.eye(dim), d])


def ball_volume(radius: Any, dim: int) -> Any:
    """The volume of a ball of ``radius`` in R^dim (pi r^2 in the plane)."""
    if dim == 2:
        return np.pi * np.asarray(radius) ** 2
    return math.pi ** (dim / 2) / math.gamma(dim / 2 + 1) * np.asarray(radius) ** dim


def obstacle_distance(points: np.ndarray, obstacles: Sequence[Any]) -> np.ndarray:
    """(batch, 2) points in a system's drawn plane -> (batch,): the distance to the nearest
    obstacle surface (< 0 inside); inf if there is none. Obstacles are discs there (any
    value with ``center`` and ``radius``)."""
    out = np.full(np.asarray(points).shape[0], np.inf)
    for ob in obstacles:
        out = np.minimum(out, np.linalg.norm(points - np.asarray(ob.center), axis=-1)
                         - ob.radius)
    return out


def grid(lo: Sequence[float], hi: Sequence[float], k: int) -> np.ndarray:
    """(k^d, d): a regular grid over the box [lo, hi] of R^d (in the plane the first
    coordinate runs fastest, as numpy's meshgrid lays it; otherwise the last)."""
    axes = [np.linspace(a, b, k) for a, b in zip(lo, hi)]
    mesh = np.meshgrid(*axes, indexing="xy") if len(axes) == 2 else np.meshgrid(*axes,
                                                                                 indexing="ij")
    return np.stack([m.ravel() for m in mesh], -1)
