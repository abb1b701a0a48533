"""The torque-limited inverted pendulum, the field's standard benchmark for verified neural
control (the system and box of Yang, Dai et al., ICML 2024, and of Wu et al., 2023):

    theta' = omega,   omega' = -(beta / (m l^2)) omega + (g / l) sin(theta) + sat(u) / (m l^2)

with theta = 0 upright and no angle wrapping (theta runs over the box as a real number, as
the benchmark's). One input, |u| <= u_max. Holding the arm still at theta* takes the torque
u* = -m g l sin(theta*), so the rest points are (theta*, 0) with |m g l sin(theta*)| within
the bound; with ``rest_margin`` a node's rest point keeps at least that share of the bound
free for control: |m g l sin(theta*)| <= (1 - rest_margin) u_max. At u_max = 0.75 (the hard
case, m g l = 0.736) a margin above 1.9% opens gaps in the rest line about theta = +-pi/2
(mod 2 pi), which only funnels, not rest points, can bridge.

The state's second coordinate is omega / ``omega_unit``: with the unit 1 the state is the
benchmark's (theta, omega); a unit near the natural frequency sqrt(g / l) makes the
pendulum's phase portrait round, so that the kit's funnels, which are balls and sublevel
sets inside balls, fit it. The unit changes the coordinates only: the Euler steps, the box
(scaled with it) and every share of the box are the same.

The enclosure bounds sin over an interval exactly (its ends and the extrema pi/2 + k pi it
contains), and every other term is monotone in one variable. The Jacobians' bounds (cos over
the interval, the same way) let the verifier's quadratic certificate use its second-order
decrease bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.fields import option
from .base import Array, System, ns

_TWO_PI = 2.0 * math.pi


def sin_bounds(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of sin over each interval [lo, hi] (arrays of one shape).

    sin is monotone between its extrema pi/2 + k pi, so its range over [lo, hi] is spanned by
    its values at the ends and +-1 where the interval holds a maximum pi/2 + 2 k pi or a
    minimum -pi/2 + 2 k pi. The ends' values are widened by 4e-16 (numpy's sin is within one
    ulp of the true value, and |sin| <= 1) and clipped to [-1, 1]. An interval of width 2 pi
    or more gets [-1, 1]."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    s_lo, s_hi = np.sin(lo), np.sin(hi)
    f_lo = np.minimum(s_lo, s_hi) - 4e-16
    f_hi = np.maximum(s_lo, s_hi) + 4e-16

    def holds(phase: float) -> np.ndarray:
        # some phase + 2 k pi in [lo, hi]: the first one at or above lo is <= hi. The
        # comparison is widened by 1e-12 rad, so a rounding of the ceil can only add an
        # extremum (a looser bound), never drop one
        k = np.ceil((lo - phase) / _TWO_PI - 1e-12)
        return phase + k * _TWO_PI <= hi + 1e-12

    f_hi = np.where(holds(math.pi / 2), 1.0, np.minimum(f_hi, 1.0))
    f_lo = np.where(holds(-math.pi / 2), -1.0, np.maximum(f_lo, -1.0))
    return f_lo, f_hi


def cos_bounds(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of cos over each interval [lo, hi]: cos x = sin(x + pi/2).

    The shifted ends are rounded once (by at most an ulp of |x| + pi/2, and |sin'| <= 1), so
    they are widened outward by that much before :func:`sin_bounds`."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    a, b = lo + math.pi / 2, hi + math.pi / 2
    slack = 2 * np.spacing(np.maximum(np.abs(a), np.abs(b)) + math.pi)
    return sin_bounds(a - slack, b + slack)


@dataclass(frozen=True)
class Pendulum(System):
    """theta'' = -(beta / (m l^2)) theta' + (g / l) sin(theta) + sat(u) / (m l^2), theta = 0
    upright, on the box [-theta_bound, theta_bound] x [-omega_bound, omega_bound]; the state
    is (theta, omega / omega_unit)."""

    name = "pendulum"
    summary = ("the torque-limited inverted pendulum (theta, omega), theta = 0 upright, "
               "unwrapped; one saturated torque")
    state_names = ("theta", "omega_s")     # omega_s = omega / omega_unit
    control_names = ("u",)

    mass: float = option("bob mass m [kg]", 0.0, 1e3, open_lo=True)
    length: float = option("arm length l [m]", 0.0, 1e3, open_lo=True)
    damping: float = option("viscous friction beta [N m s / rad]", 0.0, 1e3)
    gravity: float = option("gravitational acceleration g [m / s^2]", 0.0, 1e3)
    u_max: float = option("torque bound |u| <= u_max [N m]", 0.0, 1e3, open_lo=True)
    theta_bound: float = option("the box's half-width in theta [rad]", 0.0, 1e3, open_lo=True)
    omega_bound: float = option("the box's half-width in omega [rad / s]", 0.0, 1e3,
                                open_lo=True)
    omega_unit: float = option("the state's second coordinate is omega / omega_unit [rad/s]",
                               0.0, 1e3, open_lo=True)
    dt: float = option("explicit Euler step [s] (the benchmark's: 0.05)", 0.0, 1.0,
                       open_lo=True)
    rest_margin: float = option("a rest point is held with at most (1 - margin) u_max",
                                0.0, 0.9)

    # ---- the protocol's sizes and bounds
    @property
    def lo(self) -> np.ndarray:
        return -self.hi

    @property
    def hi(self) -> np.ndarray:
        return np.array([self.theta_bound, self.omega_bound / self.omega_unit])

    @property
    def u_bound(self) -> np.ndarray:
        return np.array([self.u_max])

    @property
    def state_labels(self) -> tuple[str, ...]:
        unit = f"{self.omega_unit:g}"
        omega = "$\\omega$" if unit == "1" else f"$\\omega / {unit}$"
        return ("$\\theta$ [rad]", f"{omega} [rad/s]")

    # ---- the physics
    @property
    def inertia(self) -> float:
        """m l^2 [kg m^2]."""
        return self.mass * self.length ** 2

    @property
    def holding_torque(self) -> float:
        """m g l: the torque that holds the arm horizontal, the largest a rest point takes."""
        return self.mass * self.gravity * self.length

    def _coefficients(self) -> tuple[float, float, float]:
        """(beta / (m l^2), g / l, 1 / (m l^2)): omega' = -c omega + k sin(theta) + b u."""
        return self.damping / self.inertia, self.gravity / self.length, 1.0 / self.inertia

    def to_physical(self, x: Array) -> Array:
        """(batch, 2) states -> (theta, omega) in rad and rad/s."""
        return x * self._unit(x)

    def from_physical(self, x: Array) -> Array:
        """(batch, 2) (theta, omega) in rad and rad/s -> states."""
        return x / self._unit(x)

    def _unit(self, x: Any) -> Any:
        unit = np.array([1.0, self.omega_unit])
        return unit if ns(x) is np else x.new_tensor(unit)

    def dynamics(self, x: Array, u: Array) -> Array:
        """(theta, omega / unit)' for x: (batch, 2), u: (batch, 1), the torque saturated:
        theta' = unit x2, x2' = -c x2 + (k / unit) sin(theta) + (b / unit) sat(u)."""
        xp = ns(x)
        c, k, b = self._coefficients()
        w = self.omega_unit
        th, om = x[:, 0], x[:, 1]
        acc = -c * om + (k / w) * xp.sin(th) + (b / w) * self.saturate(u)[:, 0]
        return xp.stack([w * om, acc], -1)

    def energy(self, x: Array) -> Array:
        """E = m l^2 omega^2 / 2 + m g l cos(theta): conserved without damping and torque
        (largest, m g l, at rest upright). x: (batch, 2) -> (batch,)."""
        xp = ns(x)
        om = self.omega_unit * x[:, 1]
        return 0.5 * self.inertia * om ** 2 + self.holding_torque * xp.cos(x[:, 0])

    scalar_field = energy     # what the system figure shades

    def enclosure(self, x_lo: np.ndarray, x_hi: np.ndarray, u_lo: np.ndarray,
                  u_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta' = unit x2 is the x2 interval scaled; x2' is the sum of -c x2 (decreasing in
        x2), k sin(theta) / unit (:func:`sin_bounds`) and b sat(u) / unit (increasing). The
        magnitude is the terms' largest absolute values."""
        x_lo, x_hi = np.asarray(x_lo, dtype=np.float64), np.asarray(x_hi, dtype=np.float64)
        u_lo = np.clip(np.asarray(u_lo, dtype=np.float64)[:, 0], -self.u_max, self.u_max)
        u_hi = np.clip(np.asarray(u_hi, dtype=np.float64)[:, 0], -self.u_max, self.u_max)
        c, k, b = self._coefficients()
        w = self.omega_unit
        k, b = k / w, b / w
        s_lo, s_hi = sin_bounds(x_lo[:, 0], x_hi[:, 0])
        om_lo, om_hi = x_lo[:, 1], x_hi[:, 1]
        acc_lo = -c * om_hi + k * s_lo + b * u_lo
        acc_hi = -c * om_lo + k * s_hi + b * u_hi
        om_mag = np.maximum(np.abs(om_lo), np.abs(om_hi))
        acc_mag = c * om_mag + k * np.maximum(np.abs(s_lo), np.abs(s_hi)) \
            + b * np.maximum(np.abs(u_lo), np.abs(u_hi))
        return (np.stack([w * om_lo, acc_lo], -1), np.stack([w * om_hi, acc_hi], -1),
                np.stack([w * om_mag, acc_mag], -1))

    def jacobian_bounds(self, x_lo: np.ndarray, x_hi: np.ndarray, u_lo: np.ndarray,
                        u_hi: np.ndarray) -> tuple[np.ndarray, ...]:
        """dF/dx = [[0, unit], [(k / unit) cos(theta), -c]] with cos over the box's theta
        interval (:func:`cos_bounds`); dF/du = [[0], [b / unit]] (sat is the identity inside
        the bound)."""
        x_lo, x_hi = np.asarray(x_lo, dtype=np.float64), np.asarray(x_hi, dtype=np.float64)
        N = len(x_lo)
        c, k, b = self._coefficients()
        w = self.omega_unit
        co_lo, co_hi = cos_bounds(x_lo[:, 0], x_hi[:, 0])
        Jx = np.zeros((N, 2, 2))
        Jx[:, 0, 1], Jx[:, 1, 1] = w, -c
        Jx_lo, Jx_hi = Jx.copy(), Jx.copy()
        gain = k / w
        slack = 2 * np.spacing(gain)         # the products' rounding (|cos| <= 1)
        Jx_lo[:, 1, 0] = gain * co_lo - slack
        Jx_hi[:, 1, 0] = gain * co_hi + slack
        Ju = np.zeros((N, 2, 1))
        Ju[:, 1, 0] = b / w
        return Jx_lo, Jx_hi, Ju, Ju.copy()

    # ---- rest points: (theta*, 0) with the holding torque inside the margin
    @property
    def rest_sine(self) -> float:
        """The largest |sin(theta*)| of a rest point: (1 - rest_margin) u_max / (m g l),
        capped at 1 (every angle is a rest point)."""
        if self.holding_torque == 0:
            return 1.0
        return min(1.0, (1 - self.rest_margin) * self.u_max / self.holding_torque)

    def rest_control(self, x: np.ndarray) -> np.ndarray:
        """u* = -m g l sin(theta) at omega = 0; NaN off the line omega = 0 or past u_max."""
        x = np.asarray(x, dtype=np.float64)
        u = -self.holding_torque * np.sin(x[:, :1])
        off = np.abs(x[:, 1:2]) > 1e-9
        return np.where(off | (np.abs(u) > self.u_max), np.nan, u)

    def is_rest(self, x: np.ndarray, margin: float | None = None) -> np.ndarray:
        """Whether each state is a rest point held within (1 - margin) u_max (by default the
        system's own ``rest_margin``)."""
        return super().is_rest(x, self.rest_margin if margin is None else margin)

    def _rest_angles(self, theta: np.ndarray) -> np.ndarray:
        """Which angles are rest points (a relative 1e-12 of slack for the grid's ends)."""
        return np.abs(np.sin(theta)) <= self.rest_sine * (1 + 1e-12)

    def sample_centre(self, rng: np.random.Generator) -> np.ndarray:
        """theta* uniform over the rest angles in the box (a uniform draw, redrawn until it
        is one), omega* = 0."""
        while True:
            th = rng.uniform(-self.theta_bound, self.theta_bound)
            if self._rest_angles(np.array([th]))[0]:
                return np.array([th, 0.0])

    def sample_centre_in(self, rng: np.random.Generator, center: np.ndarray, r: float
                         ) -> np.ndarray:
        """A rest point inside the ball: theta* uniform over the chord omega = 0 cuts from
        it, (theta*, 0); the ball's centre itself where the chord holds no rest angle after
        64 draws (the planner's spacing rule then refuses it)."""
        c = np.asarray(center, dtype=np.float64)
        half = float(np.sqrt(max(r * r - c[1] * c[1], 0.0)))
        lo = max(c[0] - half, -self.theta_bound)
        hi = min(c[0] + half, self.theta_bound)
        for _ in range(64):
            th = rng.uniform(lo, hi) if hi > lo else lo
            if self._rest_angles(np.array([th]))[0]:
                return np.array([th, 0.0])
        return c.copy()

    def coverage_grid(self, k: int) -> np.ndarray:
        """The rest angles among k evenly spaced angles over the box, at omega = 0."""
        th = np.linspace(-self.theta_bound, self.theta_bound, k)
        th = th[self._rest_angles(th)]
        return np.stack([th, np.zeros_like(th)], -1)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "holding_torque": self.holding_torque}

    def key_fields(self) -> dict[str, Any]:
        """Its name and parameters (not the derived holding torque)."""
        return {"system": self.name, **System.describe(self)}
