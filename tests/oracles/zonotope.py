"""Test oracle: the tangent zonotope of ``directional_bounds`` in its plain form, every
generator of every box stored as a dense (N, width, n_in + widths so far) stack and carried
through each linear layer by a per-box matrix product. It is the form the verifier used up to
2026-12-22; ``test_verify.py`` checks the blocked form (``bounds._Scaled``) against it."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from lyapgraph.checks.verify.activations import Layer
from lyapgraph.checks.verify.bounds import Pre
from lyapgraph.checks.verify.rounding import pad


def directional_dense(layers: Sequence[Layer], pre: Pre, vlo: np.ndarray, vhi: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lyapgraph.checks.verify.bounds.directional_bounds` on one chunk of boxes with
    every generator stored (N, w, n_in + widths so far)."""
    N, n_in = vlo.shape
    c = (vlo + vhi) / 2
    G = np.zeros((N, n_in, n_in))
    idx = np.arange(n_in)
    G[:, idx, idx] = (vhi - vlo) / 2
    mag = np.abs(c) + (vhi - vlo) / 2
    for k, (Wt, _, act) in enumerate(layers):
        c = c @ Wt
        G = np.matmul(Wt.T, G)
        mag = mag @ np.abs(Wt)
        if k == len(layers) - 1:
            break
        s_lo, s_hi = act.derivative(*pre[k])
        r = np.abs(G).sum(-1)
        mid = (s_lo + s_hi) / 2
        nu = (s_hi - s_lo) / 2 * (np.abs(c) + r)
        c, G = c * mid, G * mid[..., None]
        w = nu.shape[1]
        extra = np.zeros((N, w, w))
        extra[:, np.arange(w), np.arange(w)] = nu
        G = np.concatenate([G, extra], axis=2)
        mag = mag * np.maximum(mid, 1.0) + nu
    r = np.abs(G).sum(-1)[:, 0]
    return pad(c[:, 0] - r, c[:, 0] + r, mag[:, 0])
