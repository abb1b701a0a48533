"""A node's basin proved cell by cell: the closed loop's images over a regular grid.

A Lyapunov certificate proves a set only as far as one function's levels reach, and at a
saturated torque a node's quadratic funnel is a few tenths wide while its controller brings
most of the box home in simulation. This proof needs no certificate: it grids D (a box in the
state space) into cells and bounds, for each cell c, where one Euler step of the closed loop
takes it, x + dt F(x) for x in c (:func:`step_images`: the interval box c + dt F(c), cut by
a mean-value form through the system's Jacobians and the policy's affine bounds). A cell is
proved (:func:`prove_cells`) when

- it lies in the target T (the switching ball, or the quadratic certificate's proved
  ellipse, from which that proof brings every run into the switching ball), or
- every cell its image meets is proved earlier, or is c itself and c is *transient*: one of
  F's coordinates keeps a sign on c with |F_i| >= a > 0, so a run stays in c for at most
  floor(w_i / (dt a)) + 1 states in a row, or
- every cell its image after k steps meets is proved earlier, and every state on the way
  stays in D and off the obstacles (k in :data:`MULTI_STEPS`, tried where one step stalls).

By induction on the order cells are proved, a run from a proved cell reaches T without
leaving D or meeting an obstacle: it either stays in its cell (a bounded number of times) or
moves, one step or k steps on, into cells proved earlier. (It need not stay in proved cells
on the way of k steps, nor, once in the ellipse, in cells at all: what is proved is the
arrival and the box, not an invariant set of cells.) The step bound of a cell is its stay (or
k) plus the largest bound among the cells its image meets (:attr:`CellProof.steps`); a way
whose bound reaches the executor's budget is dropped, and cells no other way proves are left
out, with every cell that depends on them.

The cells are closed boxes (a point on a shared face lies in both); an image's cells are
every cell its box meets, with a margin against the grid's own rounding. The grid costs
width^-n cells: meant for the plane (the pendulum, the paper's system), usable in three
dimensions at coarse widths.
"""

from __future__ import annotations

import base64
import functools
import zlib
from dataclasses import dataclass, fields
from typing import Any, Sequence

import numpy as np

from ...systems import System
from .bnb import meets_obstacles
from .certificates import Funnel, Quadratic, _extent, closed_loop_bounds, policy_affine
from .rounding import pad

REVISION = 5        # part of a cells proof's key (beside the verifier's): bump when the
                    # cells' arithmetic or their row changes
CHUNK = 2048        # cells bounded at once: the policy pass's arrays stay in the cache (x1.5
                    # against 40,000 a pass on one core)
SNAP = 1e-9         # an image's cell range widened by this share of a cell (grid rounding)


@dataclass(frozen=True, eq=False)
class CellSet:
    """A union of closed cells of the regular grid over [lo, hi] with ``shape`` cells per
    axis (C order: the last coordinate fastest): ``mask`` (cells,) marks the set's cells."""

    lo: np.ndarray
    hi: np.ndarray
    shape: tuple[int, ...]
    mask: np.ndarray

    @property
    def width(self) -> np.ndarray:
        return (self.hi - self.lo) / np.asarray(self.shape)

    @property
    def volume(self) -> float:
        """The set's area (volume in n dimensions): its cells' count times a cell's."""
        return float(self.mask.sum() * np.prod(self.width))

    def boxes(self, which: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The cells' boxes (lo, hi) (N, n), all of them or those with flat indices
        ``which``."""
        idx = np.arange(int(np.prod(self.shape))) if which is None else np.asarray(which)
        sub = np.stack(np.unravel_index(idx, self.shape), 1)
        lo = np.where(sub == 0, self.lo, self.lo + sub * self.width)
        hi = np.where(sub == np.asarray(self.shape) - 1, self.hi, self.lo + (sub + 1) * self.width)
        return lo, hi   # the outer faces exactly the grid's: a state on them lies in a cell

    def _range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per box (N, n): the first and last cell index per axis of the cells it meets
        (unclipped: outside the grid when the box leaves it)."""
        w, top = self.width, float(max(self.shape) + 1)
        a = np.floor(np.clip((lo - self.lo) / w - SNAP, -1.0, top)).astype(np.int64)
        b = np.floor(np.clip((hi - self.lo) / w + SNAP, -1.0, top)).astype(np.int64)
        # a box inside the grid's closed extent meets its outer cells only (its faces are
        # the outer cells' own): the snap must not push it past them
        shape = np.asarray(self.shape)
        a = np.where(lo >= self.lo, np.maximum(a, 0), a)
        b = np.where(hi <= self.hi, np.minimum(b, shape - 1), b)
        return a, b

    def holds(self, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(m,): whether the ball of radius ``margin`` about each point, cut to the grid,
        lies in the set: the point lies in the grid and every cell the ball's bounding box
        meets is one of the set's (exact for margin 0 up to the faces, conservative for a
        ball). The cut is what a node's cells need: their grid is the state box, outside
        which no run the proofs admit ever goes, so a switching ball that pokes out of the
        box is held when its part inside is."""
        pts = np.atleast_2d(np.asarray(pts, dtype=np.float64))
        inside = np.all((pts >= self.lo) & (pts <= self.hi), axis=1)
        a, b = self._range(np.maximum(pts - margin, self.lo), np.minimum(pts + margin, self.hi))
        return inside & _all_in(self._table, a, b, np.asarray(self.shape))

    @functools.cached_property
    def _table(self) -> np.ndarray:
        """The mask's summed-volume table, made once (a set's membership tests are many)."""
        return _summed(self.mask.reshape(self.shape))

    def row(self) -> dict[str, Any]:
        """The set as a JSON object: the grid and the mask, bit-packed, deflated, base64."""
        bits = np.packbits(self.mask.astype(np.uint8))
        return {"lo": self.lo.tolist(), "hi": self.hi.tolist(), "shape": list(self.shape),
                "mask": base64.b64encode(zlib.compress(bits.tobytes(), 9)).decode("ascii")}

    @classmethod
    def from_row(cls, row: dict[str, Any]) -> "CellSet":
        """:meth:`row`'s object back; ValueError when its mask does not fit its grid."""
        shape = tuple(int(s) for s in row["shape"])
        count = int(np.prod(shape))
        raw = zlib.decompress(base64.b64decode(row["mask"], validate=True))
        bits = np.unpackbits(np.frombuffer(raw, dtype=np.uint8))
        if len(bits) < count or bits[count:].any() or len(bits) >= count + 8:
            raise ValueError(f"a cell mask of {len(bits)} bits does not fit {count} cells")
        lo, hi = np.asarray(row["lo"], dtype=np.float64), np.asarray(row["hi"], np.float64)
        if lo.shape != (len(shape),) or hi.shape != lo.shape or not np.all(hi > lo):
            raise ValueError("a cell grid needs lo < hi, one entry per axis")
        return cls(lo, hi, shape, bits[:count].astype(bool))


def _summed(grid: np.ndarray) -> np.ndarray:
    """The summed-volume table of a boolean grid, one zero row in front along every axis."""
    S = grid.astype(np.int64)
    for ax in range(S.ndim):
        S = np.cumsum(S, axis=ax)
    return np.pad(S, [(1, 0)] * S.ndim)


def _box_sum(S: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per row: the count of marked cells with indices a..b (inclusive, in the grid) per axis,
    by inclusion and exclusion over the table's 2^n corners."""
    n = a.shape[1]
    tot = np.zeros(len(a), dtype=np.int64)
    for corner in range(2 ** n):
        idx, sign = [], 1
        for ax in range(n):
            if corner >> ax & 1:
                idx.append(b[:, ax] + 1)
            else:
                idx.append(a[:, ax])
                sign = -sign
        tot += sign * S[tuple(idx)]
    return tot


def _all_in(S: np.ndarray, a: np.ndarray, b: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Per row: the index box a..b lies in the grid and every cell of it is marked."""
    inside = np.all((a >= 0) & (b < shape), axis=1)
    out = np.zeros(len(a), dtype=bool)
    if inside.any():
        ai, bi = a[inside], b[inside]
        out[inside] = _box_sum(S, ai, bi) == np.prod(bi - ai + 1, axis=1)
    return out


# ------------------------------------------------------------------------ one step's image

def step_images(f: Funnel, lo: np.ndarray, hi: np.ndarray, mean_value: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Over each box (N, n): a box holding x + dt F(x) for every x in it, and the interval
    box of F itself. The image is the interval box [lo + dt F_lo, hi + dt F_hi] cut by the
    mean-value form where it applies (:func:`mean_value_images`), which is second order in
    the box's width and shrinks along contracting directions. -> image lo, hi, F lo, F hi."""
    dt = f.system.dt
    affine = policy_affine(f, lo, hi)                 # one policy pass for both images
    Fl, Fh = closed_loop_bounds(f, lo, hi, outputs=affine[5:])
    ilo, ihi = lo + dt * Fl, hi + dt * Fh
    ilo, ihi = pad(ilo, ihi, np.abs(lo) + np.abs(hi) + dt * (np.abs(Fl) + np.abs(Fh)))
    if not mean_value:
        return ilo, ihi, Fl, Fh
    mlo, mhi, _ = mean_value_images(f, lo, hi, affine=affine)
    return np.maximum(ilo, mlo), np.minimum(ihi, mhi), Fl, Fh


def mean_value_images(f: Funnel, lo: np.ndarray, hi: np.ndarray, steps: int = 1,
                      way: bool = False, affine: tuple | None = None
                      ) -> tuple[np.ndarray, ...]:
    """Boxes holding the state after ``steps`` Euler steps from each box (N, n), from the
    mean value theorem on the closed loop, and the box of every state on the way (-inf, inf
    and False where it does not apply: the system gives no Jacobians). -> lo, hi (N, n), and
    (N,) whether it applied; with ``way``, also the hull (lo, hi) of the start box and every
    box on the way. ``affine``: :func:`policy_affine` over the boxes themselves (the first
    step's), where the caller has it. The runs themselves: :class:`_MeanValueRun`."""
    run = _MeanValueRun.start(lo, hi)
    run.advance(f, steps, affine)
    return run.image(f.system.dt, way)


@dataclass
class _MeanValueRun:
    """Boxes (N, n) carried through Euler steps by the mean value theorem on the closed loop.

    Over a box with centre c (:func:`_linearized`): u(x) = u_c + K d + eta, d = x - c,
    |eta| <= gamma (K an interval where the policy's output may cross its bound), so
    F(x) = F_c + M d + J_u eta with M = J_x + J_u K, the Jacobians in the system's bounds
    over the box and the inputs' range. The state after j steps is kept as
    c_j + T_j d_0 + b_j (d_0 the start's offset in its box, radius r; T_j an interval
    matrix as midpoint and radius; |b_j| a box): one step maps it to
    c_j + dt F_c + (I + dt M)(T_j d_0 + b_j) + dt J_u eta, so the rotation and contraction
    of many steps are those of the product of the steps' matrices, not of boxes wrapped at
    every step. A run can be taken on where it stopped (the cells' 16 steps go on from
    their 4)."""

    lo: np.ndarray              # the start boxes
    hi: np.ndarray
    c: np.ndarray
    r: np.ndarray
    T_m: np.ndarray
    T_r: np.ndarray
    b: np.ndarray
    w_lo: np.ndarray            # the hull of the boxes on the way so far
    w_hi: np.ndarray
    ok: np.ndarray              # (N,) the form applied at every step so far
    done: int = 0               # steps taken

    @classmethod
    def start(cls, lo: np.ndarray, hi: np.ndarray) -> "_MeanValueRun":
        N, n = lo.shape
        return cls(lo, hi, (lo + hi) / 2, (hi - lo) / 2,
                   np.broadcast_to(np.eye(n), (N, n, n)).copy(), np.zeros((N, n, n)),
                   np.zeros((N, n)), lo.copy(), hi.copy(), np.ones(N, dtype=bool))

    def take(self, idx: np.ndarray) -> "_MeanValueRun":
        """The runs of boxes ``idx`` alone, where they stand (a caller drops finished runs)."""
        return _MeanValueRun(*(getattr(self, k.name)[idx] for k in fields(self)
                               if k.name != "done"), done=self.done)

    def _half(self) -> np.ndarray:
        return np.einsum("kij,kj->ki", np.abs(self.T_m) + self.T_r, self.r) + self.b

    def advance(self, f: Funnel, steps: int, affine: tuple | None = None) -> None:
        """``steps`` more Euler steps (``affine``: :func:`policy_affine` over the start boxes,
        for a run that has taken none)."""
        n, dt = self.lo.shape[1], f.system.dt
        c, T_m, T_r, b, ok = self.c, self.T_m, self.T_r, self.b, self.ok
        for _ in range(steps):
            idx = np.flatnonzero(ok)
            if self.done == 0:           # the boxes themselves (T = I, b = 0)
                lin = _linearized(f, self.lo, self.hi, affine)
            else:
                half = self._half()
                self.w_lo = np.minimum(self.w_lo, c - half)
                self.w_hi = np.maximum(self.w_hi, c + half)
                lin = _linearized(f, c[idx] - half[idx], c[idx] + half[idx])
            self.done += 1
            if lin is None:
                ok[:] = False
                return
            good, F_m, F_r, M_m, M_r, Ju_abs, gamma = lin
            ok[idx[~good]] = False
            idx = idx[good]
            G_m = np.eye(n)[None] + dt * M_m
            G_r = dt * M_r
            Tm, Tr = T_m[idx], T_r[idx]
            T_m[idx] = G_m @ Tm
            T_r[idx] = np.abs(G_m) @ Tr + G_r @ (np.abs(Tm) + Tr)
            b[idx] = np.einsum("kij,kj->ki", np.abs(G_m) + G_r, b[idx]) \
                + dt * np.einsum("kij,kj->ki", Ju_abs, gamma) + dt * F_r
            c[idx] = c[idx] + dt * F_m

    def image(self, dt: float, way: bool = False) -> tuple[np.ndarray, ...]:
        """:func:`mean_value_images`' boxes after the steps taken."""
        N, n = self.lo.shape
        out_lo, out_hi = np.full((N, n), -np.inf), np.full((N, n), np.inf)
        ok = self.ok.copy()
        half = self._half()
        mag = np.abs(self.c) + half + self.done * dt * np.abs(self.c)
        plo, phi = pad(self.c - half, self.c + half, mag)
        out_lo[ok], out_hi[ok] = plo[ok], phi[ok]
        if not way:
            return out_lo, out_hi, ok
        return out_lo, out_hi, ok, np.minimum(self.w_lo, out_lo), np.maximum(self.w_hi, out_hi)


def _linearized(f: Funnel, lo: np.ndarray, hi: np.ndarray, affine: tuple | None = None
                ) -> tuple[np.ndarray, ...] | None:
    """The closed loop about the centres of boxes (N, n): CROWN bounds each policy output mu
    between two affine maps, so mu(x) = mu_c + A d + eta with |eta| <= gamma (the maps'
    half-gap and float32's rounding). The input is u = u_bound clip(mu): where mu stays
    inside the bound on the box, u(x) = u_c + K d + eta' (K = u_bound A S, S the
    observation's scale); where it stays beyond, u is constant (K = 0, gamma = 0); where it
    may cross, clip(mu(x)) - clip(mu_c) = s (mu(x) - mu_c) with a secant slope s in [0, 1]
    (clip is monotone and 1-Lipschitz), so the input's gain is s K: K / 2 +- |K| / 2.
    -> (N,) True (every box has it) and F_c's midpoint and radius (the enclosure at the
    centre, with the disturbance), M = J_x + J_u K as midpoint and radius, |J_u| and gamma;
    None when the system gives no Jacobians. ``affine``: :func:`policy_affine` over these
    boxes, where the caller has it."""
    system = f.system
    N, n = lo.shape
    if type(system).jacobian_bounds is System.jacobian_bounds:
        return None
    A_m, mu_c, gamma_mu, a_lo, a_hi, i_lo, i_hi = affine if affine is not None \
        else policy_affine(f, lo, hi)
    free = (a_lo > -1) & (a_hi < 1)                      # the clip is the identity
    top, bottom = i_lo >= 1, i_hi <= -1                  # the clip is constant
    const = ~free & (top | bottom)
    cross = ~free & ~const                               # the clip may bend on the box
    ub = system.u_bound
    u_lo = ub * np.clip(a_lo, -1.0, 1.0)
    u_hi = ub * np.clip(a_hi, -1.0, 1.0)
    jac = system.jacobian_bounds(lo, hi, u_lo, u_hi)
    if jac is None:
        return None
    Jx_lo, Jx_hi, Ju_lo, Ju_hi = jac
    S = 2.0 / (system.hi - system.lo)                    # obs = S x + s0
    K = np.where(const[:, :, None], 0.0, ub[None, :, None] * A_m * S[None, None, :])
    gain_m = np.where(cross[:, :, None], K / 2, K)       # s K with s in [0, 1] where crossing
    gain_r = np.where(cross[:, :, None], np.abs(K) / 2, 0.0)
    gamma = np.where(const, 0.0, ub * gamma_mu)
    # the centre's input: the constant where the output stays clipped (CROWN's mean there
    # need not lie beyond the bound when the interval bound is the tighter), else the clip
    # of the mean, the point the secant slopes are taken from
    u_c = np.where(const, ub * np.where(top, 1.0, -1.0), ub * np.clip(mu_c, -1.0, 1.0))
    c = (lo + hi) / 2
    w = f.delta + 4e-16 * (_extent(system) + 1) / system.dt
    Fl, Fh, fmag = system.enclosure(c, c, u_c, u_c)
    Fl, Fh = pad(Fl - w, Fh + w, fmag)
    Jx_m, Jx_r = (Jx_lo + Jx_hi) / 2, (Jx_hi - Jx_lo) / 2
    Ju_m, Ju_r = (Ju_lo + Ju_hi) / 2, (Ju_hi - Ju_lo) / 2
    M_m = Jx_m + Ju_m @ gain_m
    M_r = Jx_r + np.abs(Ju_m) @ gain_r + Ju_r @ (np.abs(gain_m) + gain_r)
    return (np.ones(N, dtype=bool), (Fl + Fh) / 2, (Fh - Fl) / 2, M_m, M_r,
            np.abs(Ju_m) + Ju_r, gamma)


# ------------------------------------------------------------------------ the proof

@dataclass(frozen=True, eq=False)
class CellProof:
    """The proved cells of one node: ``cells`` (:class:`CellSet`), each proved cell's step
    bound (Euler steps into the target, at most; -1 for cells not proved), the rounds of the
    fixed point and why cells were left (counts)."""

    cells: CellSet
    steps: np.ndarray
    rounds: int
    target: int                 # cells in the target
    over_budget: int            # ways dropped for a step bound at the budget (a cell may
                                # count more than once, and be proved by another way)

    @property
    def max_steps(self) -> int:
        s = self.steps[self.cells.mask]
        return int(s.max()) if len(s) else 0

    def row(self) -> dict[str, Any]:
        """What verify.json keeps of it."""
        return {**self.cells.row(), "cells": int(self.cells.mask.sum()),
                "area": self.cells.volume, "steps": self.max_steps, "rounds": self.rounds,
                "target": self.target, "over_budget": self.over_budget}


def cell_grid(system: System, D_lo: np.ndarray, D_hi: np.ndarray, width: float
              ) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """The grid over D: cells of at most ``width`` a side in the system's own units, aligned
    to the box (the grid over the whole box, cut to the cells that meet D), so two nodes'
    grids share their cells."""
    box_lo, box_hi = system.lo, system.hi
    per = np.ceil((box_hi - box_lo) / width - 1e-9).astype(np.int64)
    w = (box_hi - box_lo) / per
    a = np.floor((D_lo - box_lo) / w + 1e-9).astype(np.int64)
    b = np.ceil((D_hi - box_lo) / w - 1e-9).astype(np.int64)
    a, b = np.clip(a, 0, per), np.clip(b, 0, per)
    lo = np.where(a == 0, box_lo, box_lo + a * w)      # the box's own faces where they meet
    hi = np.where(b == per, box_hi, box_lo + b * w)
    return lo, hi, tuple(int(v) for v in b - a)


MULTI_STEPS = (4, 16, 64)
"""The runs of Euler steps a cell's image is taken over where one step is not enough: one
step's image of a cell on a slow approach to the equilibrium overlaps the cells beside it,
and theirs overlap it back, so neither is proved first; a few steps on, the image has moved
past them."""


@dataclass
class _Hops:
    """One way to prove cells: for cell ``cell[i]``, after ``length[i]`` steps (or, where
    ``own[i]``, after a stay of at most ``length[i]`` states in the cell) the run lies in the
    cells with indices a[i]..b[i]."""

    cell: np.ndarray
    a: np.ndarray
    b: np.ndarray
    own: np.ndarray
    length: np.ndarray


def prove_cells(f: Funnel, D_lo: np.ndarray, D_hi: np.ndarray, width: float,
                switch_at: np.ndarray, switch_tol: float, budget: int,
                quadratic: tuple[Quadratic, float, int] | None = None,
                obstacles: Sequence = ()) -> CellProof:
    """The cells of the grid over D (:func:`cell_grid`) from which every run of the closed
    loop reaches the target within ``budget`` - 1 Euler steps (the module's argument). The
    target: the cells inside the switching ball (|x - switch_at| < switch_tol), and with
    ``quadratic`` = (W, g, steps), a proved funnel {W < g} whose runs reach the switching ball
    within ``steps``, the cells inside it (counted with those steps). A cell that meets an
    obstacle (a disc in the system's drawn plane) is never proved, nor one whose image, or
    any state on the way to it, leaves D.

    One step's images first (:func:`step_images`); where the proof then stalls, the cells on
    its frontier (their one-step image meets a proved cell) are tried with the images of
    :data:`MULTI_STEPS` steps (:func:`mean_value_images`), and the fixed point goes on."""
    system = f.system
    g_lo, g_hi, shape = cell_grid(system, np.asarray(D_lo, np.float64),
                                  np.asarray(D_hi, np.float64), width)
    grid = CellSet(g_lo, g_hi, shape, np.zeros(int(np.prod(shape)), dtype=bool))
    count = int(np.prod(shape))
    if count == 0:
        return CellProof(grid, np.zeros(0, dtype=np.int64), 0, 0, 0)
    lo, hi = grid.boxes()
    dt, n = system.dt, lo.shape[1]
    a = np.empty((count, n), np.int64)
    b = np.empty((count, n), np.int64)
    stay = np.empty(count)
    for s in range(0, count, CHUNK):
        sl = slice(s, s + CHUNK)
        ilo, ihi, Fl, Fh = step_images(f, lo[sl], hi[sl])
        if np.any(ilo > ihi):               # two enclosures that do not meet: a bug, not a proof
            raise ArithmeticError("a cell's interval and mean-value images do not intersect")
        a[sl], b[sl] = grid._range(ilo, ihi)
        speed = np.where(Fl > 0, Fl, np.where(Fh < 0, -Fh, 0.0))      # |F_i| on the cell
        with np.errstate(divide="ignore"):
            runs = np.where(speed > 0, np.floor((hi[sl] - lo[sl]) / (dt * speed)) + 1,
                            np.inf)
        stay[sl] = runs.min(1)
    sub = np.stack(np.unravel_index(np.arange(count), shape), 1)
    own = np.all((a <= sub) & (sub <= b), axis=1)        # the image meets the cell itself
    steps = np.full(count, -1, dtype=np.int64)
    far = np.linalg.norm(np.maximum(np.abs(lo - switch_at), np.abs(hi - switch_at)), axis=1)
    steps[far * (1 + 1e-9) + 1e-12 < switch_tol] = 0
    if quadratic is not None and quadratic[2] < budget:
        q, g, q_steps = quadratic
        _, wu = q.bounds(lo, hi)
        steps[(wu < g) & (steps < 0)] = q_steps
    blocked = meets_obstacles(system, lo, hi, obstacles)
    steps[blocked] = -1
    target = int((steps >= 0).sum())
    usable = ~blocked & (steps < 0)
    one = usable & (~own | np.isfinite(stay))
    idx = np.flatnonzero(one)
    prop = _Propagation(steps, shape, budget)
    # a stay of the budget or more never fits (and is kept from int64's overflow)
    stay_steps = np.minimum(np.where(own[idx], stay[idx], 1), budget).astype(np.int64)
    prop.add(_Hops(idx, a[idx], b[idx], own[idx], stay_steps))
    prop.run()
    tried = {k: np.zeros(count, dtype=bool) for k in MULTI_STEPS}
    carried = _Carried(count)
    inside = np.all((a >= 0) & (b < np.asarray(shape)), axis=1)
    progress = True
    while progress:                  # the shortest runs first, again after every gain
        progress = False
        for k in MULTI_STEPS:
            S = _summed((steps >= 0).reshape(shape))
            near = np.zeros(count, dtype=bool)
            near[inside] = _box_sum(S, a[inside], b[inside]) > 0
            front = np.flatnonzero(near & usable & (steps < 0) & ~tried[k])
            if not len(front):
                continue
            tried[k][front] = True
            way = _multi_hops(f, grid, lo, hi, front, k, sub, obstacles, carried)
            if len(way.cell):
                prop.add(way)
                if prop.run():
                    progress = True
                    break
    rounds, over = prop.rounds, prop.over
    mask = steps >= 0
    return CellProof(CellSet(g_lo, g_hi, shape, mask), steps, rounds, target, over)


_RUN_ARRAYS = tuple(f.name for f in fields(_MeanValueRun) if f.name != "done")


class _Carried:
    """The cells' runs of :func:`_multi_hops` where they stopped, so that a cell tried with 16
    steps after 4 takes 12 more, not 16 (rows indexed by cell; ``done`` 0 where none is
    kept)."""

    def __init__(self, count: int) -> None:
        self.count = count
        self.done = np.zeros(count, np.int64)
        self.fields: dict[str, np.ndarray] = {}

    def put(self, cells: np.ndarray, run: _MeanValueRun) -> None:
        for k in _RUN_ARRAYS:
            v = getattr(run, k)
            if k not in self.fields:
                self.fields[k] = np.zeros((self.count,) + v.shape[1:], v.dtype)
            self.fields[k][cells] = v
        self.done[cells] = run.done

    def take(self, cells: np.ndarray, done: int) -> _MeanValueRun:
        """The runs of cells that all stopped after ``done`` steps."""
        return _MeanValueRun(**{k: self.fields[k][cells] for k in _RUN_ARRAYS}, done=done)


def _multi_hops(f: Funnel, grid: CellSet, lo: np.ndarray, hi: np.ndarray, cells: np.ndarray,
                k: int, sub: np.ndarray, obstacles: Sequence, carried: _Carried) -> _Hops:
    """The cells' images after k steps (:class:`_MeanValueRun`, taken on from ``carried``
    where a cell's run stopped earlier) as a way to prove them: kept where every state on
    the way stays in the grid and off the obstacles and the last image leaves the cell
    itself."""
    keep_c, keep_a, keep_b = [], [], []
    shp = np.asarray(grid.shape)
    for s in range(0, len(cells), CHUNK):
        chunk = cells[s:s + CHUNK]
        done = carried.done[chunk]
        done = np.where(done < k, done, 0)          # a longer run kept: start again
        for d in np.unique(done):
            c = chunk[done == d]
            run = carried.take(c, int(d)) if d else _MeanValueRun.start(lo[c], hi[c])
            run.advance(f, k - int(d))
            carried.put(c, run)
            ilo, ihi, ok, wlo, whi = run.image(f.system.dt, way=True)
            a, b = grid._range(ilo, ihi)
            wa, wb = grid._range(wlo, whi)
            good = ok & np.all((wa >= 0) & (wb < shp), axis=1) \
                & ~np.all((a <= sub[c]) & (sub[c] <= b), axis=1)
            if len(obstacles):
                good &= ~meets_obstacles(f.system, wlo, whi, obstacles)
            keep_c.append(c[good])
            keep_a.append(a[good])
            keep_b.append(b[good])
    cell = np.concatenate(keep_c)
    return _Hops(cell, np.concatenate(keep_a), np.concatenate(keep_b),
                 np.zeros(len(cell), dtype=bool), np.full(len(cell), k, dtype=np.int64))


class _Propagation:
    """The fixed point of the proof as a count of unproved successors per way (Kahn's
    algorithm in rounds): a way's successors are the cells of its image (its own cell left
    out where the way stays there); when a cell is proved, every way that waits on it counts
    one down, and a way that reaches zero proves its cell, with the step bound its length
    plus the largest bound among its successors (all proved by then). A bound that reaches
    the budget is not taken. ``steps`` (cells,) is updated in place: -1 not proved."""

    def __init__(self, steps: np.ndarray, shape: tuple[int, ...], budget: int) -> None:
        self.steps, self.shape, self.budget = steps, shape, budget
        self.cell = np.zeros(0, np.int64)          # per way: its cell, length, and the
        self.length = np.zeros(0, np.int64)        # count of successors not yet proved
        self.waiting = np.zeros(0, np.int64)
        self.succ_ptr = np.zeros(1, np.int64)      # CSR: way -> its successor cells
        self.succ = np.zeros(0, np.int64)
        self.pred_ptr = np.zeros(int(np.prod(shape)) + 1, np.int64)   # cell -> ways
        self.pred = np.zeros(0, np.int64)
        self.pred_key = np.zeros(0, np.int64)
        self.rounds = self.over = 0

    def add(self, way: _Hops) -> None:
        """New ways (their images inside the grid), counted against the cells proved now."""
        shp = np.asarray(self.shape)
        inside = np.all((way.a >= 0) & (way.b < shp), axis=1) & (self.steps[way.cell] < 0)
        cell, a, b = way.cell[inside], way.a[inside], way.b[inside]
        own, length = way.own[inside], way.length[inside]
        ext = b - a + 1
        count = np.prod(ext, axis=1)
        w = np.repeat(np.arange(len(cell)), count)
        t = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        coords = np.empty((len(w), len(self.shape)), np.int64)
        for ax in range(len(self.shape) - 1, -1, -1):
            e = ext[w, ax]
            coords[:, ax] = a[w, ax] + t % e
            t = t // e
        flat = np.ravel_multi_index(tuple(coords.T), self.shape)
        keep = ~(own[w] & (flat == cell[w]))
        w, flat = w[keep], flat[keep]
        base = len(self.cell)
        per = np.bincount(w, minlength=len(cell))
        self.cell = np.concatenate([self.cell, cell])
        self.length = np.concatenate([self.length, length])
        self.waiting = np.concatenate([self.waiting, np.bincount(
            w, weights=(self.steps[flat] < 0), minlength=len(cell)).astype(np.int64)])
        self.succ = np.concatenate([self.succ, flat])
        self.succ_ptr = np.concatenate([self.succ_ptr, self.succ_ptr[-1] + np.cumsum(per)])
        # the reverse lists: (cell waited on, way) pairs ordered by cell; the new batch's
        # sorted, then inserted after the pairs of the same cell already there
        order = np.argsort(flat, kind="stable")
        at = np.searchsorted(self.pred_key, flat[order], side="right")
        self.pred_key = np.insert(self.pred_key, at, flat[order])
        self.pred = np.insert(self.pred, at, base + w[order])
        self.pred_ptr = np.concatenate([[0], np.cumsum(np.bincount(
            self.pred_key, minlength=len(self.pred_ptr) - 1))])

    def run(self) -> int:
        """Rounds until nothing more is proved, from the ways ready now. -> cells proved."""
        steps, proved_now = self.steps, 0
        ready = np.flatnonzero((self.waiting == 0) & (steps[self.cell] < 0))
        while len(ready):
            s0, s1 = self.succ_ptr[ready], self.succ_ptr[ready + 1]
            worst = np.zeros(len(ready), np.int64)
            has = s1 > s0
            if has.any():
                worst[has] = _segment_max(steps, self.succ, s0[has], s1[has])
            cand = self.length[ready] + worst
            fits = cand < self.budget
            self.over += int((~fits).sum())
            self.waiting[ready[~fits]] = -1                  # dropped
            ready, cand = ready[fits], cand[fits]
            if not len(ready):
                break
            # the least bound per cell among its ways that are ready
            order = np.lexsort((cand, self.cell[ready]))
            c_sorted = self.cell[ready][order]
            first = np.concatenate([[True], c_sorted[1:] != c_sorted[:-1]])
            cells, bound = c_sorted[first], cand[order][first]
            new = steps[cells] < 0
            cells, bound = cells[new], bound[new]
            if not len(cells):
                break
            steps[cells] = bound
            proved_now += len(cells)
            self.rounds += 1
            self.waiting[ready] = -1                         # used
            p0, p1 = self.pred_ptr[cells], self.pred_ptr[cells + 1]
            waits = _segments(self.pred, p0, p1)
            np.subtract.at(self.waiting, waits, 1)
            ready = np.unique(waits[(self.waiting[waits] == 0)
                                    & (steps[self.cell[waits]] < 0)])
        return proved_now


def _segments(values: np.ndarray, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """values[start[i]:stop[i]] for every i, concatenated."""
    count = stop - start
    idx = np.repeat(start - np.concatenate([[0], np.cumsum(count)[:-1]]), count) \
        + np.arange(int(count.sum()))
    return values[idx]


def _segment_max(values: np.ndarray, index: np.ndarray, start: np.ndarray, stop: np.ndarray
                 ) -> np.ndarray:
    """max(values[index[start[i]:stop[i]]]) for every i (every segment non-empty)."""
    seg = values[_segments(index, start, stop)]
    count = stop - start
    return np.maximum.reduceat(seg, np.concatenate([[0], np.cumsum(count)[:-1]]))


__all__ = ["CellProof", "CellSet", "cell_grid", "mean_value_images",
           "prove_cells", "step_images"]
