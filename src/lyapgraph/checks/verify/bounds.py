"""Sound bounds of an MLP over boxes, in float64, from its layers' bound objects
(:mod:`.activations`), and the bound on float32's rounding of the policy the execution runs.

Every bound is computed on batches of boxes ``lo, hi`` of shape (N, n_in) and widened by the
rounding pad (:mod:`.rounding`).

- :func:`ibp`: interval bounds through an MLP, layer by layer (and the pre-activation bounds
  that the other bounds reuse);
- :func:`crown`: linear (CROWN) bounds on the outputs, from the same pre-activation bounds
  (:func:`crown_linear`: the linear bounds themselves);
- :func:`gradient_bounds`: an interval of the gradient of an MLP's scalar output, from each
  activation's derivative range (a ReLU whose pre-activation interval holds 0 contributes
  every slope in [0, 1], which covers every one-sided and generalized gradient at the kinks);
- :func:`directional_bounds`: the same dotted with a box of tangents, carried as a zonotope;
- :func:`policy_rounding`: |float32 evaluation - exact evaluation| of the policy's outputs.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .activations import Layer
from .rounding import EPS32, mul, pad, up

Pre = list[tuple[np.ndarray, np.ndarray]]
"""every layer's pre-activation bounds (l, u), each (N, width)"""


def forward(layers: Sequence[Layer], x: np.ndarray) -> np.ndarray:
    """The MLP at points x (N, n_in), float64."""
    for Wt, b, act in layers:
        x = act.value(x @ Wt + b)
    return x


def ibp(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray, Pre]:
    """Interval bounds of the outputs over boxes [lo, hi] (N, n_in), and the pre-activation
    bounds of every layer."""
    pre = []
    for Wt, b, act in layers:
        c, r = (lo + hi) / 2, (hi - lo) / 2
        aW = np.abs(Wt)
        yc, yr = c @ Wt + b, r @ aW
        l, u = pad(yc - yr, yc + yr, np.abs(c) @ aW + yr + np.abs(b))
        pre.append((l, u))
        lo, hi = act.interval(l, u)
    return lo, hi, pre


def crown(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray, pre: Pre
          ) -> tuple[np.ndarray, np.ndarray]:
    """CROWN bounds of the outputs over the boxes, from ``pre`` (:func:`ibp`'s pre-activation
    bounds): each activation is relaxed by two lines, propagated back to the input, and the
    linear bounds are minimized and maximized over the box. -> (N, n_out) twice."""
    return concretize(lo, hi, *crown_linear(layers, pre, len(lo)))


def concretize(lo: np.ndarray, hi: np.ndarray, A_lo: np.ndarray, c_lo: np.ndarray,
               A_up: np.ndarray, c_up: np.ndarray, mag: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`crown_linear`'s bounds minimized and maximized over the boxes [lo, hi], padded
    for their rounding. -> (N, n_out) twice."""
    xc, xr = (lo + hi) / 2, (hi - lo) / 2
    hi_ = np.einsum("noi,ni->no", A_up, xc) + np.einsum("noi,ni->no", np.abs(A_up), xr) + c_up
    low = np.einsum("noi,ni->no", A_lo, xc) - np.einsum("noi,ni->no", np.abs(A_lo), xr) + c_lo
    mag = mag + np.einsum("noi,ni->no", np.abs(A_up) + np.abs(A_lo), np.abs(xc) + xr)
    return pad(low, hi_, mag)


def crown_linear(layers: Sequence[Layer], pre: Pre, N: int) -> tuple[np.ndarray, ...]:
    """CROWN's linear bounds of the outputs over N boxes, before they are concretised: for
    every input y of box k, A_lo[k] y + c_lo[k] <= mlp(y) <= A_up[k] y + c_up[k] (up to the
    rounding pad of ``mag``, the magnitude of what went into the offsets). -> A_lo, c_lo,
    A_up, c_up ((N, n_out, n_in) and (N, n_out)) and mag (N, n_out)."""
    WtL, bL, _ = layers[-1]
    A_up = np.broadcast_to(WtL.T, (N,) + WtL.T.shape).copy()      # (N, n_out, width)
    A_lo = A_up.copy()
    c_up = np.broadcast_to(bL, (N, len(bL))).copy()
    c_lo = c_up.copy()
    mag = np.abs(c_up)
    for k in range(len(layers) - 2, -1, -1):
        Wt, b, act = layers[k]
        l, u = pre[k]
        a_lo, b_lo, a_up, b_up = act.relax(l, u)
        P, M = np.maximum(A_up, 0), np.minimum(A_up, 0)
        c_up = c_up + (P * b_up[:, None]).sum(-1) + (M * b_lo[:, None]).sum(-1)
        A_up = P * a_up[:, None] + M * a_lo[:, None]
        P, M = np.maximum(A_lo, 0), np.minimum(A_lo, 0)
        c_lo = c_lo + (P * b_lo[:, None]).sum(-1) + (M * b_up[:, None]).sum(-1)
        A_lo = P * a_lo[:, None] + M * a_up[:, None]
        mag = mag + (np.abs(A_up) * np.abs(b_up)[:, None]).sum(-1) \
            + (np.abs(A_lo) * np.abs(b_lo)[:, None]).sum(-1)
        c_up, c_lo = c_up + A_up @ b, c_lo + A_lo @ b
        mag = mag + np.abs(A_up) @ np.abs(b)
        A_up, A_lo = A_up @ Wt.T, A_lo @ Wt.T
    return A_lo, c_lo, A_up, c_up, mag


def output_bounds(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, Pre]:
    """The tighter of :func:`ibp` and :func:`crown` for every output; and ibp's pre-activation
    bounds."""
    return linear_output_bounds(layers, lo, hi)[:3]


def linear_output_bounds(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, Pre, tuple[np.ndarray, ...]]:
    """:func:`output_bounds`, and the CROWN linear bounds they came from
    (:func:`crown_linear`'s five arrays), for a caller that needs both from one pass."""
    il, iu, pre = ibp(layers, lo, hi)
    linear = crown_linear(layers, pre, len(lo))
    cl, cu = concretize(lo, hi, *linear)
    return np.maximum(il, cl), np.minimum(iu, cu), pre, linear


def gradient_bounds(layers: Sequence[Layer], pre: Pre) -> tuple[np.ndarray, np.ndarray]:
    """An interval of the gradient of a scalar-output MLP with respect to its input, over the
    boxes whose pre-activation bounds are ``pre``. -> (N, n_in) twice."""
    WtL = layers[-1][0]
    N = len(pre[0][0])
    g_lo = np.broadcast_to(WtL[:, 0], (N, WtL.shape[0])).copy()
    g_hi = g_lo.copy()
    for k in range(len(layers) - 2, -1, -1):
        Wt, _, act = layers[k]
        s_lo, s_hi = act.derivative(*pre[k])          # the slopes the activation can take
        g_lo, g_hi = mul(g_lo, g_hi, s_lo, s_hi)
        c, r = (g_lo + g_hi) / 2, (g_hi - g_lo) / 2
        gc, gr = c @ Wt.T, r @ np.abs(Wt).T
        g_lo, g_hi = pad(gc - gr, gc + gr, np.abs(c) @ np.abs(Wt).T + gr)
    return g_lo, g_hi


def directional_bounds(layers: Sequence[Layer], pre: Pre, vlo: np.ndarray, vhi: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of grad z(y) . v for a scalar-output MLP z, over every y whose pre-activations
    lie in ``pre`` and every v in [vlo, vhi] (N, n_in): the tangent v is carried forward as a
    zonotope (a centre and generators), so its correlations survive the linear layers; a
    neuron whose activation's derivative ranges over [s_lo, s_hi] scales the tangent by some s
    there, taken as the middle factor plus one new generator for the rest. Tighter than
    :func:`gradient_bounds` dotted with v, at more cost. -> (N,) twice.

    The generators a layer adds are a diagonal matrix, and the next layers act on them as
    shared weight products scaled per box (:class:`_Scaled`), so no box carries a dense
    (width, n_in + the widths so far) stack of them; the boxes go through in chunks of
    :data:`DIRECTIONAL_CHUNK` (each box's bounds are its own: the chunks change no number)."""
    N = len(vlo)
    if N > DIRECTIONAL_CHUNK:
        parts = [_directional(layers, [(l[i:i + DIRECTIONAL_CHUNK], u[i:i + DIRECTIONAL_CHUNK])
                                       for l, u in pre],
                              vlo[i:i + DIRECTIONAL_CHUNK], vhi[i:i + DIRECTIONAL_CHUNK])
                 for i in range(0, N, DIRECTIONAL_CHUNK)]
        return np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])
    return _directional(layers, pre, vlo, vhi)


DIRECTIONAL_CHUNK = 1024   # boxes a zonotope pass holds at once


class _Scaled:
    """Generators diag(R) A diag(C) of a tangent zonotope, per box: A (w, g) shared by every
    box (None: the identity, a layer's new generators), R (N, w) the row factors the later
    activations applied (None: none yet), C (N, g) >= 0 the generators' own sizes. A linear
    layer maps the shared A alone while no activation has scaled the rows; after one it
    returns the dense (N, out, g) block. In a net of two hidden layers that is the output
    layer's (N, 1, g): no per-box matrix product of two hidden widths is ever formed."""

    def __init__(self, C: np.ndarray) -> None:
        self.A: np.ndarray | None = None
        self.R: np.ndarray | None = None
        self.C = C

    def linear(self, Wt: np.ndarray) -> "_Scaled | np.ndarray":
        """Wt.T times the generators: shared while R is None, else a dense (N, out, g)."""
        if self.R is None:
            self.A = Wt.T if self.A is None else Wt.T @ self.A
            return self
        M = Wt.T[None] * self.R[:, None, :]                    # (N, out, w)
        M = M * self.C[:, None, :] if self.A is None else np.matmul(M, self.A) * self.C[:, None, :]
        return M

    def row_abs(self) -> np.ndarray:
        """(N, w): the sum of |generator| over the generators of each row."""
        s = self.C if self.A is None else self.C @ np.abs(self.A).T
        return s if self.R is None else s * np.abs(self.R)

    def scale_rows(self, mid: np.ndarray) -> None:
        self.R = mid if self.R is None else self.R * mid


def _row_abs(blocks: list) -> np.ndarray:
    return sum(b.row_abs() if isinstance(b, _Scaled) else np.abs(b).sum(-1) for b in blocks)


def _directional(layers: Sequence[Layer], pre: Pre, vlo: np.ndarray, vhi: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`directional_bounds` on one chunk of boxes, the generators kept as dense blocks
    and :class:`_Scaled` ones (the all-dense form is the tests' oracle,
    tests/oracles/zonotope.py)."""
    N, n_in = vlo.shape
    c = (vlo + vhi) / 2
    G = np.zeros((N, n_in, n_in))
    idx = np.arange(n_in)
    G[:, idx, idx] = (vhi - vlo) / 2
    blocks: list = [G]                 # dense (N, w, g) arrays and _Scaled blocks
    mag = np.abs(c) + (vhi - vlo) / 2
    for k, (Wt, _, act) in enumerate(layers):
        c = c @ Wt
        blocks = [b.linear(Wt) if isinstance(b, _Scaled) else np.matmul(Wt.T, b)
                  for b in blocks]
        mag = mag @ np.abs(Wt)
        if k == len(layers) - 1:
            break
        s_lo, s_hi = act.derivative(*pre[k])
        r = _row_abs(blocks)
        mid = (s_lo + s_hi) / 2
        nu = (s_hi - s_lo) / 2 * (np.abs(c) + r)
        c = c * mid
        for b in blocks:
            if isinstance(b, _Scaled):
                b.scale_rows(mid)
            else:
                b *= mid[..., None]
        blocks.append(_Scaled(nu))
        mag = mag * np.maximum(mid, 1.0) + nu
    r = _row_abs(blocks)[:, 0]
    return pad(c[:, 0] - r, c[:, 0] + r, mag[:, 0])


def policy_rounding(layers: Sequence[Layer], lo: np.ndarray, hi: np.ndarray, pre: Pre
                    ) -> np.ndarray:
    """A bound on |float32 evaluation - exact evaluation| of the MLP's outputs over the boxes
    (N, n_out): the input's rounding, then per layer the propagated error |W| e and the dot
    products' own rounding gamma_n (|W| |h| + |b|), gamma_n = n u / (1 - n u), and what the
    activation's own evaluation adds (:meth:`Activation.rounding`)."""
    h = np.maximum(np.abs(lo), np.abs(hi))
    e = EPS32 * h
    for k, (Wt, b, act) in enumerate(layers):
        n = Wt.shape[0] + 1
        gamma = n * EPS32 / (1 - n * EPS32)
        aW = np.abs(Wt)
        e = e @ aW + gamma * (h @ aW + np.abs(b))
        l, u = pre[k]
        h = np.maximum(np.abs(l), np.abs(u))
        e = e + act.rounding(h, e)
    return e


def dot_up(gl: np.ndarray, gh: np.ndarray, fl: np.ndarray, fh: np.ndarray) -> np.ndarray:
    """An upper bound of g . F over g in [gl, gh], F in [fl, fh], (N,)."""
    _, hi = mul(gl, gh, fl, fh)
    return up(hi.sum(-1), np.abs(hi).sum(-1))
