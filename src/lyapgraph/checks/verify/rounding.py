"""The rounding every bound of the verifier is widened by.

The bounds are computed in float64 and widened by ``PAD`` relative to the magnitudes that
went into them, far above float64's accumulated error for nets of these sizes; the policy the
execution runs is float32, whose unit roundoff is ``EPS32``."""

from __future__ import annotations

import numpy as np

PAD = 1e-9          # relative and absolute widening of every computed bound (float64 rounding)
EPS32 = 2.0 ** -24  # float32's unit roundoff


def pad(lo: np.ndarray, hi: np.ndarray, mag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[lo, hi] widened by PAD (1 + mag), ``mag`` a bound on the magnitudes that went into
    them: float64's rounding error is relative to those magnitudes, whatever the sign."""
    m = PAD * (1.0 + mag)
    return lo - m, hi + m


def up(s: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """An upper bound of a computed sum ``s`` whose terms have magnitudes summing to at most
    ``mag``: s + PAD (1 + mag), sound for sums of either sign and any size (a relative pad
    s (1 + PAD) moves a negative sum the wrong way)."""
    return s + PAD * (1.0 + mag)


def mul(al: np.ndarray, au: np.ndarray, bl: np.ndarray, bu: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray]:
    """The interval product [al, au] [bl, bu], elementwise (exact products, then min/max)."""
    p = np.stack([al * bl, al * bu, au * bl, au * bu])
    return p.min(0), p.max(0)
