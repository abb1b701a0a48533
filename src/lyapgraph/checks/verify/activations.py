"""The verifier's activations as bound objects: for each, its value, its interval image, its
linear relaxation, its derivative range and the float32 rounding the policy's evaluation of it
adds, in one place; :func:`layers_of` maps an ``nn.Sequential`` to float64 layers of them.

Every activation ``node.ppo.activation`` accepts has one here (leaky_relu, relu: a
:class:`Leaky` of slope 0.01 or 0; tanh: :class:`Tanh`); the Lyapunov net's output GELU has
:class:`Gelu` (bounded on its own: the proofs are about z, V = GELU(z)).

All methods are elementwise on float64 arrays of any shape; ``l <= u`` are interval ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from .rounding import EPS32, pad

Relaxation = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""a_lo, b_lo, a_up, b_up: a_lo x + b_lo <= act(x) <= a_up x + b_up on [l, u]"""


class Activation:
    """The bound interface of a hidden activation (see the module's docstring)."""

    key: ClassVar[Any]     # what a proof's digest records of it (:func:`funnel_digest`)

    def value(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def grad(self, x: np.ndarray) -> np.ndarray:
        """act'(x) at points (the right-sided derivative at a kink)."""
        raise NotImplementedError

    def interval(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of act over [l, u]."""
        raise NotImplementedError

    def relax(self, l: np.ndarray, u: np.ndarray) -> Relaxation:
        """Two lines that bound act on [l, u] (CROWN's relaxation)."""
        raise NotImplementedError

    def derivative(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An interval holding every (generalized, at kinks) derivative of act on [l, u]."""
        raise NotImplementedError

    def rounding(self, h: np.ndarray, e: np.ndarray) -> np.ndarray | float:
        """A bound on what float32's evaluation of act adds to the error of its output, for
        an input of exact magnitude at most ``h`` computed with error at most ``e`` (every
        activation here is 1-Lipschitz, so the input's error passes through unscaled)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Identity(Activation):
    """No activation (a net's output layer)."""

    key: ClassVar[Any] = None

    def value(self, x: np.ndarray) -> np.ndarray:
        return x

    def grad(self, x: np.ndarray) -> np.ndarray:
        return np.ones_like(x)

    def interval(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return l, u

    def relax(self, l: np.ndarray, u: np.ndarray) -> Relaxation:
        one, zero = np.ones_like(l), np.zeros_like(l)
        return one, zero, one, zero

    def derivative(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.ones_like(l), np.ones_like(l)

    def rounding(self, h: np.ndarray, e: np.ndarray) -> float:
        return 0.0


@dataclass(frozen=True)
class Leaky(Activation):
    """max(x, slope x), 0 <= slope <= 1: a leaky ReLU, or a ReLU at slope 0."""

    slope: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.slope <= 1.0:
            raise ValueError(f"leaky slope {self.slope} outside [0, 1]")

    @property
    def key(self) -> float:            # type: ignore[override]
        return self.slope

    def value(self, x: np.ndarray) -> np.ndarray:
        return np.maximum(x, self.slope * x)

    def grad(self, x: np.ndarray) -> np.ndarray:
        return np.where(x > 0, 1.0, self.slope)

    def interval(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.value(l), self.value(u)          # increasing

    def relax(self, l: np.ndarray, u: np.ndarray) -> Relaxation:
        """Exact where [l, u] lies on one side of 0; across it, the chord above and the
        steeper of the two pieces' lines below."""
        slope = self.slope
        pos, neg = l >= 0, u <= 0
        cross = ~(pos | neg)
        width = np.where(cross, u - l, 1.0)
        a_up = np.where(pos, 1.0, np.where(neg, slope, (u - slope * l) / width))
        b_up = np.where(cross, u - a_up * u, 0.0)
        a_lo = np.where(pos, 1.0, np.where(neg, slope, np.where(u >= -l, 1.0, slope)))
        return a_lo, np.zeros_like(l), a_up, b_up

    def derivative(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[slope, 1] where [l, u] holds 0 (every one-sided and generalized derivative at the
        kink), else the piece's slope."""
        return np.where(l > 0, 1.0, self.slope), np.where(u >= 0, 1.0, self.slope)

    def rounding(self, h: np.ndarray, e: np.ndarray) -> np.ndarray:
        """The slope's product rounds once."""
        return EPS32 * h


TANH_ULPS = 4
"""float32 ulps of error allowed to torch's tanh: SLEEF's vectorized tanhf (torch's CPU
kernel) is within 1 ulp, glibc's and CUDA's tanhf within 2; twice the worst of these."""
TANH_ABS = 2.0 ** -126
"""an absolute allowance besides (float32's smallest normal), for a result flushed to zero"""


@dataclass(frozen=True)
class Tanh(Activation):
    """tanh: increasing, with derivative 1 - tanh^2 in (0, 1], largest at 0."""

    key: ClassVar[Any] = "tanh"

    def value(self, x: np.ndarray) -> np.ndarray:
        return np.tanh(x)

    def grad(self, x: np.ndarray) -> np.ndarray:
        return 1.0 - np.tanh(x) ** 2

    def interval(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[tanh l, tanh u] (monotone), widened for float64's tanh and kept in [-1, 1]."""
        tl, tu = np.tanh(l), np.tanh(u)
        lo, hi = pad(tl, tu, np.maximum(np.abs(tl), np.abs(tu)))
        return np.maximum(lo, -1.0), np.minimum(hi, 1.0)

    def relax(self, l: np.ndarray, u: np.ndarray) -> Relaxation:
        """Two lines of the chord's slope k (clipped to [0, 1], tanh's derivative range; the
        derivative at a point interval): k x + min g and k x + max g for g = tanh - k x on
        [l, u]. g is smooth, so its extremes lie at l, u or where tanh' = k, x = +-atanh
        sqrt(1 - k); a tangent point off by rounding moves g by its square only, far inside
        the pad. Sound for any k; the chord's makes the lower line exact on a concave piece
        and the upper one on a convex piece."""
        tl, tu = np.tanh(l), np.tanh(u)
        w = u - l
        with np.errstate(divide="ignore", invalid="ignore"):
            chord = np.where(w > 0, (tu - tl) / np.where(w > 0, w, 1.0), 1.0 - tl * tl)
        k = np.clip(chord, 0.0, 1.0)
        cands = [l, u]
        inner = (k > 0) & (k < 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            xs = np.where(inner, np.arctanh(np.sqrt(np.where(inner, 1.0 - k, 0.0))), 0.0)
        for x in (xs, -xs):
            cands.append(np.clip(x, l, u))       # an extreme of g only where it lies inside
        g = np.stack([np.tanh(x) - k * x for x in cands])
        mag = np.stack([np.abs(x) for x in cands]).max(0) * k + 1.0
        b_lo, b_hi = pad(g.min(0), g.max(0), mag)
        return k, b_lo, k, b_hi

    def derivative(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """1 - tanh^2 rises to 1 at 0 and falls on either side: its least value on [l, u]
        is at an end, its largest at the end nearer 0 or 1 where 0 lies inside; widened for
        rounding and kept in [0, 1]."""
        dl, du = 1.0 - np.tanh(l) ** 2, 1.0 - np.tanh(u) ** 2
        lo = np.minimum(dl, du)
        hi = np.where((l <= 0) & (u >= 0), 1.0, np.maximum(dl, du))
        lo, hi = pad(lo, hi, np.ones_like(lo))
        return np.maximum(lo, 0.0), np.minimum(hi, 1.0)

    def rounding(self, h: np.ndarray, e: np.ndarray) -> np.ndarray:
        """TANH_ULPS ulps of the result (an ulp is at most 2 EPS32 of it) and TANH_ABS; the
        result's magnitude is at most min(1, |computed input|) <= min(1, h + e)."""
        return TANH_ULPS * 2 * EPS32 * np.minimum(1.0, h + e) + TANH_ABS


@dataclass(frozen=True)
class Gelu:
    """The exact GELU z Phi(z) of V's output (V = GELU(z)): positive exactly when z > 0,
    with GELU' > 0 for z > -0.75, the facts the band's sign argument needs."""

    ZMIN: ClassVar[float] = -0.7517915246935645     # GELU's minimum, where GELU' = 0

    def value(self, z: np.ndarray) -> np.ndarray:
        """z Phi(z), float64."""
        return z * 0.5 * (1 + _erf(z / math.sqrt(2)))

    def grad(self, z: np.ndarray) -> np.ndarray:
        """GELU'(z) = Phi(z) + z phi(z)."""
        return 0.5 * (1 + _erf(z / math.sqrt(2))) + z * np.exp(-0.5 * z * z) / math.sqrt(
            2 * math.pi)

    def interval(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decreasing below ZMIN, increasing above: the ends, and GELU(ZMIN) where it lies
        inside, widened for rounding."""
        gl, gu = self.value(l), self.value(u)
        lo = np.where((l <= self.ZMIN) & (self.ZMIN <= u),
                      self.value(np.asarray(self.ZMIN)) - 1e-12, np.minimum(gl, gu))
        hi = np.maximum(gl, gu)
        return pad(lo, hi, np.maximum(np.abs(gl), np.abs(gu)))

    def derivative(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GELU' over [l, u]: increasing on [-sqrt 2, sqrt 2] (its minimum and maximum sit at
        the ends of that range), decreasing outside."""
        ends = np.stack([self.grad(l), self.grad(u)])
        lo, hi = ends.min(0), ends.max(0)
        r2 = math.sqrt(2)
        hi = np.where((l <= r2) & (r2 <= u), self.grad(np.asarray(r2)), hi)
        lo = np.where((l <= -r2) & (-r2 <= u), self.grad(np.asarray(-r2)), lo)
        return pad(lo, hi, np.abs(hi))


def _erf(x: np.ndarray) -> np.ndarray:
    return torch.special.erf(torch.as_tensor(np.asarray(x, dtype=np.float64))).numpy()


GELU = Gelu()
IDENTITY = Identity()

Layer = tuple[np.ndarray, np.ndarray, Activation]
"""(W^T of shape (in, out), b, the activation of the layer's output)"""

MODULES: dict[type[nn.Module], Any] = {
    nn.LeakyReLU: lambda m: Leaky(float(m.negative_slope)),
    nn.ReLU: lambda m: Leaky(0.0),
    nn.Tanh: lambda m: Tanh(),
}
"""nn activation modules -> their bound objects"""


def activation_of(module: nn.Module | None) -> Activation:
    """The bound object of the module after a Linear layer (None or another Linear: none)."""
    if module is None or isinstance(module, nn.Linear):
        return IDENTITY
    make = MODULES.get(type(module))
    if make is None:
        raise ValueError(f"no bounds for {type(module).__name__}")
    return make(module)


def layers_of(seq: nn.Sequential) -> list[Layer]:
    """An MLP of Linear layers and the activations of :data:`MODULES` (and a final GELU,
    dropped: V's GELU is bounded on its own) as float64 layers; the float32 weights convert
    exactly."""
    mods = list(seq)
    if mods and isinstance(mods[-1], nn.GELU):
        mods = mods[:-1]
    out: list[Layer] = []
    for i, m in enumerate(mods):
        if isinstance(m, nn.Linear):
            out.append((m.weight.detach().double().numpy().T.copy(),
                        m.bias.detach().double().numpy().copy(),
                        activation_of(mods[i + 1] if i + 1 < len(mods) else None)))
        elif i == 0 or not isinstance(mods[i - 1], nn.Linear):
            raise ValueError(f"{type(m).__name__} does not follow a Linear layer")
    return out
