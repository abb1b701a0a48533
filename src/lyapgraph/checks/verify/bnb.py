"""Branch and bound over boxes of the state space: a band of a certificate's levels proved
(:func:`prove_band`), the largest such band (:func:`prove_top`), the paper's sampled claim
checked as a proof (:func:`prove_claim`), and the Euler steps a proved band takes
(:func:`band_steps`).

A proof's region D = [eq - r, eq + r]^n within the system's box is cut into a grid of boxes
(:func:`initial_grid`); a box that is not decided is split (:func:`split`): in the plane into
its four quarters, in n dimensions in two along its widest coordinate, widths measured
against D's, until a side is narrower than ``min_width``. Obstacles are discs in the system's
drawn plane (cylinders in the state space). Every setting comes from one
:class:`~lyapgraph.core.params.VerifyParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from ...core.params import VerifyParams
from ...systems import System, grid
from .certificates import flow_bound

Certificate = Any
"""A :class:`~.certificates.Funnel` (the neural V, valued by z) or a
:class:`~.certificates.Quadratic` (W): ``eq``, ``system``, ``loop``, ``bounds(lo, hi)``,
``decreases(lo, hi)``, ``decrease_step(lo, hi)`` and ``at(x)``; a certificate whose sets are
convex may also give ``border_level(D_lo, D_hi)`` (:func:`exact_border`)."""


def exact_border(f: Certificate, D_lo: np.ndarray, D_hi: np.ndarray) -> float | None:
    """The least level at which the certificate's set about eq reaches the border of D,
    where the certificate knows it exactly (a quadratic's ellipsoids, :meth:`~.certificates.
    Quadratic.border_level`), else None. Below it the set lies inside D whatever the boxes
    say, so a search need not refine the boxes along D's faces to find that level."""
    level = getattr(f, "border_level", None)
    return None if level is None else level(D_lo, D_hi)

Leaves = tuple[np.ndarray, ...]
"""lo, hi (N, n), kind code, value lower and upper bound, step change upper bound (decrease
leaves; NaN elsewhere)"""


@dataclass(frozen=True)
class Proof:
    """The outcome of :func:`prove_band` for levels zc0 < zc of z."""

    proved: bool
    zc: float
    zc0: float
    boxes: int                       # boxes examined
    r_in: float                      # the ball of this radius around eq lies in S_c
    r_out0: float                    # S_c0 lies in the ball of this radius around eq
    area: float                      # a lower bound of the area (volume, in n-D) of S_c
    reason: str = ""                 # why not proved
    counterexample: dict | None = None
    leaves: Leaves | None = None
    steps: float = math.inf          # Euler steps that take S_c into S_c0, at most


def refused(zc: float, zc0: float, boxes: int, reason: str,
            counterexample: dict | None = None) -> Proof:
    """A proof that failed, for ``reason``."""
    return Proof(False, zc, zc0, boxes, 0.0, math.inf, 0.0, reason, counterexample)


OUT, TERMINAL, DECREASE = 0, 1, 2    # leaf kinds: V >= c; V < c0; V decreases there

GRID = 8            # the initial grid's boxes per axis in the plane (GRID^2 boxes; about as
                    # many in n dimensions, :func:`initial_grid`)
SLABS = 48          # level slabs of the step count (:func:`band_steps`)
BORDER_POINTS = 400  # points per edge of D (in the plane) that cap the top level
INSCRIBED_ROUNDS = 60
INSCRIBED_BATCH = 1024  # in n > 2 dimensions, the nearest boxes split per round (below)
CLAIM_GRID = 9      # points per axis of the claim's last search inside a box (in the plane)


# ------------------------------------------------------------------------ boxes

def region(f: Certificate, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """D = [eq - radius, eq + radius]^n within the box: (lo, hi), each (n,)."""
    return np.maximum(f.eq - radius, f.system.lo), np.minimum(f.eq + radius, f.system.hi)


def per_axis(k: int, dim: int) -> int:
    """Points or boxes per axis so that a grid in ``dim`` dimensions has about as many as
    k per axis gives in the plane (k^2): k itself in the plane."""
    return k if dim == 2 else max(1, int(round(k ** (2 / dim))))


def initial_grid(D_lo: np.ndarray, D_hi: np.ndarray, grid: int = GRID
                 ) -> tuple[np.ndarray, np.ndarray]:
    """D cut into a regular grid of boxes: grid x grid in the plane, :func:`per_axis` boxes
    per axis in n dimensions (the first coordinate slowest)."""
    n = len(D_lo)
    g = np.linspace(0, 1, per_axis(grid, n) + 1)[:-1]
    mesh = np.meshgrid(*[g] * n, indexing="ij")
    lo = D_lo + np.stack([m.ravel() for m in mesh], -1) * (D_hi - D_lo)
    return lo, lo + (D_hi - D_lo) / len(g)


def split(lo: np.ndarray, hi: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every box split: in the plane into its four quarters (the order every stored proof was
    made with: all lower-left quarters, then lower-right, upper-left, upper-right); in n
    dimensions into two halves along the coordinate widest against ``scale`` (n,), D's
    widths (all lower halves, then all upper ones)."""
    mid = (lo + hi) / 2
    if lo.shape[1] == 2:
        return (np.concatenate([lo, np.stack([mid[:, 0], lo[:, 1]], 1),
                                np.stack([lo[:, 0], mid[:, 1]], 1), mid]),
                np.concatenate([mid, np.stack([hi[:, 0], mid[:, 1]], 1),
                                np.stack([mid[:, 0], hi[:, 1]], 1), hi]))
    axis = np.argmax((hi - lo) / scale, axis=1)
    rows = np.arange(len(lo))
    lo_hi, hi_lo = hi.copy(), lo.copy()
    lo_hi[rows, axis] = mid[rows, axis]
    hi_lo[rows, axis] = mid[rows, axis]
    return np.concatenate([lo, hi_lo]), np.concatenate([lo_hi, hi])


def narrow(lo: np.ndarray, hi: np.ndarray, min_width: float) -> np.ndarray:
    """(N,) bool: a side of the box is narrower than ``min_width`` (it is not split again)."""
    return np.any(hi - lo < min_width, axis=1)


def at_border(system: System, lo: np.ndarray, hi: np.ndarray, D_lo: np.ndarray,
              D_hi: np.ndarray, obstacles: Sequence, border: bool = True) -> np.ndarray:
    """(N,) bool: the box touches the border of D (when ``border``: False where the level
    is known to keep the set inside D, :func:`exact_border`) or meets an obstacle (a disc in
    the drawn plane: the box's projection there comes within its radius of its centre)."""
    obstacle = meets_obstacles(system, lo, hi, obstacles)
    if not border:
        return obstacle
    return np.any((lo <= D_lo + 1e-12) | (hi >= D_hi - 1e-12), axis=1) | obstacle


def meets_obstacles(system: System, lo: np.ndarray, hi: np.ndarray,
                    obstacles: Sequence) -> np.ndarray:
    """(N,) bool: the box's projection on the drawn plane comes within an obstacle's disc."""
    out = np.zeros(len(lo), dtype=bool)
    if len(obstacles):
        plo, phi = system.project(lo), system.project(hi)
        for ob in obstacles:
            c = np.asarray(ob.center)
            out |= np.linalg.norm(np.clip(c, plo, phi) - c, axis=1) <= ob.radius
    return out


def border_points(D_lo: np.ndarray, D_hi: np.ndarray) -> np.ndarray:
    """Points on the border of D: on each face a grid of :data:`BORDER_POINTS` points per
    axis in the plane (the faces' order: the last coordinate's low and high, then the
    previous ones'), about as many in n dimensions."""
    n = len(D_lo)
    k = BORDER_POINTS if n == 2 else max(2, int(round(BORDER_POINTS ** (1 / (n - 1)))))
    t = np.linspace(0, 1, k)
    faces = []
    for axis in reversed(range(n)):
        others = [i for i in range(n) if i != axis]
        mesh = np.meshgrid(*[t] * len(others), indexing="ij")
        for side in (D_lo[axis], D_hi[axis]):
            cols = [None] * n
            for i, m in zip(others, mesh):
                cols[i] = D_lo[i] + m.ravel() * (D_hi[i] - D_lo[i])
            cols[axis] = np.full_like(mesh[0].ravel(), side)
            faces.append(np.stack(cols, 1))
    return np.concatenate(faces)


def _counterexample(x: np.ndarray, v: float, dv: float) -> dict[str, Any]:
    return {"x": [float(t) for t in x], "value": float(v), "derivative": float(dv)}


# ------------------------------------------------------------------------ step bounds

def _slab_edges(zc0: float, zc: float, slabs: int) -> np.ndarray:
    """Slab edges over [zc0, zc]: geometric in the value when zc0 > 0 (a value that shrinks
    like itself, as a quadratic's does near its centre, then spends about as many steps in
    each slab), else geometric in the distance above zc0."""
    if zc0 > 0:
        e = np.geomspace(zc0, zc, slabs + 1)
    else:
        e = zc0 + (zc - zc0) * np.concatenate([[0.0], np.geomspace(1e-6, 1.0, slabs)])
    e[0], e[-1] = zc0, zc
    return e


def _slab_min(zl: np.ndarray, zu: np.ndarray, d: np.ndarray, edges: np.ndarray
              ) -> np.ndarray:
    """Per slab [a_j, a_{j+1}): the least d over the leaves meeting it (zl < a_{j+1}, zu >=
    a_j; inf where none does)."""
    S = len(edges) - 1
    jlo = np.clip(np.searchsorted(edges, zl, side="right") - 1, 0, S - 1)
    jhi = np.clip(np.searchsorted(edges, zu, side="right") - 1, 0, S - 1)
    keep = (zl < edges[-1]) & (zu >= edges[0])
    idx = np.flatnonzero(keep)
    cnt = jhi[idx] - jlo[idx] + 1
    leaf = np.repeat(idx, cnt)
    slab = np.repeat(jlo[idx], cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt,
                                                                         cnt))
    best = np.full(S, np.inf)
    np.minimum.at(best, slab, d[leaf])
    return best


def _slab_steps(best: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Steps spent in each slab, at most: m steps in a slab of width w lower the value by
    (m - 1) d_j < w, so m <= ceil(w / d_j) (0 where no leaf meets it: the slab holds no
    point of the proof's region)."""
    w = np.diff(edges)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.maximum(np.ceil(w / best * (1 + 1e-9)), 1.0)
    return np.where(np.isfinite(best), n, 0.0)


def band_steps(f: Certificate, leaves: Leaves, zc0: float, zc: float, max_boxes: int,
               scale: np.ndarray) -> float:
    """A proved bound on the Euler steps a trajectory spends in the band zc0 <= value < zc,
    from a proof's leaves. Every point of the band lies in a decrease leaf, where one step
    lowers the value by at least d_i = -(the leaf's step bound) > 0. The band is cut into
    :data:`SLABS` level slabs [a_j, a_{j+1}) (:func:`_slab_edges`); a trajectory's value
    falls, so its steps with a value in slab j are consecutive and at most
    ceil((a_{j+1} - a_j) / d_j), d_j the least decrease over the leaves meeting the slab. The
    sum over slabs bounds the steps before the value drops below zc0.

    A leaf's d is loose where the branch and bound stopped as soon as the sign was decided,
    so the leaves that set the costliest slabs' d_j are split (:func:`split`, widths against
    ``scale``; the children's bounds, each also capped by the parent's, replace them) while
    that lowers the bound, up to ``max_boxes`` boxes (VerifyParams.step_boxes). -> steps (inf
    when a leaf's decrease is not positive)."""
    if not zc > zc0:
        return 0.0
    lo, hi, kind, zl, zu, step = leaves
    dec = (kind == DECREASE) & (zl < zc) & (zu >= zc0)
    lo, hi, zl, zu, d = lo[dec], hi[dec], zl[dec], zu[dec], -step[dec]
    if not len(d):
        return 0.0          # the band holds no point of the proof's region
    if np.any(~(d > 0)):
        return math.inf
    edges = _slab_edges(zc0, zc, SLABS)
    best = _slab_min(zl, zu, d, edges)
    total = float(_slab_steps(best, edges).sum())
    spent = 0
    while spent < max_boxes:
        worst = np.flatnonzero(_slab_steps(best, edges) > 1)
        if not len(worst):
            break
        # the leaves that hold a slab's least decrease (within 1%), the smallest first
        meet = np.zeros(len(d), dtype=bool)
        for j in worst:
            meet |= (zl < edges[j + 1]) & (zu >= edges[j]) & (d <= 1.01 * best[j])
        pick = np.flatnonzero(meet)
        pick = pick[np.argsort(d[pick])][:max(1, min(512, (max_boxes - spent) // 4))]
        cl, ch = split(lo[pick], hi[pick], scale)
        czl, czu = f.bounds(cl, ch)
        ok, cstep = f.decrease_step(cl, ch)
        parent = np.tile(np.arange(len(pick)), len(cl) // len(pick))
        czl = np.maximum(czl, zl[pick][parent])
        czu = np.minimum(czu, zu[pick][parent])
        cd = np.maximum(np.where(ok, -cstep, 0.0), d[pick][parent])
        spent += len(cl)
        rest = np.ones(len(d), dtype=bool)
        rest[pick] = False
        lo, hi = np.concatenate([lo[rest], cl]), np.concatenate([hi[rest], ch])
        zl, zu = np.concatenate([zl[rest], czl]), np.concatenate([zu[rest], czu])
        d = np.concatenate([d[rest], cd])
        best = _slab_min(zl, zu, d, edges)
        total = min(total, float(_slab_steps(best, edges).sum()))
    return total


def _counted(f: Certificate, pr: Proof, cfg: VerifyParams, count_steps: bool,
             scale: np.ndarray) -> Proof:
    """``pr`` with its step bound (:func:`band_steps`) when ``count_steps``."""
    if not count_steps:
        return pr
    return replace(pr, steps=band_steps(f, pr.leaves, pr.zc0, pr.zc, cfg.step_boxes, scale))


# ------------------------------------------------------------------------ proofs of a band

def prove_band(f: Certificate, zc: float, zc0: float, radius: float, obstacles: Sequence,
               cfg: VerifyParams, *, keep_leaves: bool = False, measure: bool = True,
               count_steps: bool = True) -> Proof:
    """Branch and bound over D = [eq - radius, eq + radius]^n within the box, outside
    obstacles. Proves: z >= zc on every box at the border of D or meeting an obstacle (so the
    component S_c of {z < zc} around eq stays in D and off the obstacles), z(eq) < zc0, and
    on every box that meets zc0 <= z < zc, grad z . F < 0 both at each point and along each
    Euler step from it. A box that cannot be decided is split (:func:`split`) down to
    ``cfg.min_width``, ``cfg.max_boxes`` boxes in all; a box whose centre violates the
    decrease is a counterexample. ``measure``: also the inscribed radius of S_c (refined),
    the outer radius of S_c0 and the volume of S_c; ``count_steps``: also the step bound
    (:func:`band_steps`, tightened with ``cfg.step_boxes`` boxes)."""
    D_lo, D_hi = region(f, radius)
    zeq, _ = f.at(f.eq[None])
    if not zeq[0] < zc0:
        return refused(zc, zc0, 0, f"z(eq) = {zeq[0]:.3g} >= zc0")
    exact = exact_border(f, D_lo, D_hi)
    pr = _band_search(f, zc, zc0, D_lo, D_hi, obstacles, cfg, exact is None or zc > exact)
    if not pr.proved:
        return pr
    return _concluded(f, pr, radius, cfg, D_hi - D_lo, keep_leaves=keep_leaves,
                      measure=measure, count_steps=count_steps)


def _band_search(f: Certificate, zc: float, zc0: float, D_lo: np.ndarray, D_hi: np.ndarray,
                 obstacles: Sequence, cfg: VerifyParams, border: bool = True) -> Proof:
    """:func:`prove_band`'s branch and bound over D = [D_lo, D_hi], from its initial grid:
    each round decides what it can (:func:`_band_round`), stops at a counterexample or a box
    that stays undecided at the smallest width (:func:`_band_refusal`) and splits the rest.
    ``border``: D's border is checked (False: zc is known to keep the set inside D).
    -> the proof with its leaves, not yet counted or measured, or why it failed."""
    scale = D_hi - D_lo
    lo, hi = initial_grid(D_lo, D_hi)
    leaves: list[Leaves] = []
    boxes = 0
    while len(lo):
        boxes += len(lo)
        if boxes > cfg.max_boxes:
            return refused(zc, zc0, boxes, "box budget spent")
        leaf, tl, th, bad = _band_round(f, lo, hi, zc, zc0, D_lo, D_hi, obstacles, border)
        leaves.append(leaf)
        if not len(tl):
            break
        failed = _band_refusal(f, tl, th, bad, zc, zc0, boxes, cfg.min_width)
        if failed is not None:
            return failed
        lo, hi = split(tl, th, scale)
    L = tuple(np.concatenate(v) for v in zip(*leaves))
    return Proof(True, zc, zc0, boxes, 0.0, math.inf, 0.0, leaves=L)


def _band_round(f: Certificate, lo: np.ndarray, hi: np.ndarray, zc: float, zc0: float,
                D_lo: np.ndarray, D_hi: np.ndarray, obstacles: Sequence, border: bool = True
                ) -> tuple[Leaves, np.ndarray, np.ndarray, np.ndarray]:
    """One round of :func:`prove_band` over the boxes lo, hi (N, n): a box is done when
    z >= zc on it (OUT), z < zc0 on it away from the border and obstacles (TERMINAL), or it
    lies in the band and its decrease is proved (DECREASE). -> the done boxes' leaves, the
    boxes left (lo, hi) and which of those lie in the band (the rest meet the border of D
    or an obstacle)."""
    zl, zu = f.bounds(lo, hi)
    edge = at_border(f.system, lo, hi, D_lo, D_hi, obstacles, border)
    out = zl >= zc
    term = (zu < zc0) & ~edge
    band = ~out & ~term & ~edge
    ok, step = _decrease_where(f, lo, hi, band)
    done = out | term | ok
    kind = np.where(out, OUT, np.where(term, TERMINAL, DECREASE))
    todo = ~done
    return ((lo[done], hi[done], kind[done], zl[done], zu[done], step[done]),
            lo[todo], hi[todo], band[todo])


def _band_refusal(f: Certificate, lo: np.ndarray, hi: np.ndarray, bad: np.ndarray,
                  zc: float, zc0: float, boxes: int, min_width: float) -> Proof | None:
    """Why :func:`prove_band` fails on the undecided boxes lo, hi (``bad``: those in the
    band), if it does: the first band box whose centre lies in the band and violates the
    decrease (a counterexample), else the first box narrower than ``min_width`` (it cannot
    be split again). None when every box may still be split."""
    ctr = (lo + hi) / 2
    cz, cd = f.at(ctr)
    viol = bad & (cz >= zc0) & (cz < zc) & (cd >= 0)
    if viol.any():
        i = int(np.flatnonzero(viol)[0])
        return refused(zc, zc0, boxes, "counterexample", _counterexample(ctr[i], cz[i], cd[i]))
    thin = narrow(lo, hi, min_width)
    if thin.any():
        i = int(np.flatnonzero(thin)[0])
        why = "undecided at the border of D or an obstacle" if not bad[i] else \
            "decrease undecided"
        return refused(zc, zc0, boxes, f"{why} near {np.round(ctr[i], 4).tolist()} (min width)")
    return None


def _decrease_where(f: Certificate, lo: np.ndarray, hi: np.ndarray, band: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The decrease proved on the boxes where ``band`` (N,) holds: (ok (N,) bool, the step
    change's upper bound (N,), NaN off the band); the certificate is asked only about those
    boxes."""
    ok = np.zeros(len(lo), dtype=bool)
    step = np.full(len(lo), np.nan)
    if band.any():
        ok[band], step[band] = f.decrease_step(lo[band], hi[band])
    return ok, step


def _concluded(f: Certificate, pr: Proof, radius: float, cfg: VerifyParams,
               scale: np.ndarray, *, keep_leaves: bool, measure: bool, count_steps: bool
               ) -> Proof:
    """A proved band made whole: its step bound when ``count_steps`` (:func:`_counted`),
    then its sets measured when ``measure`` (:func:`measured`); the leaves stay only when
    ``keep_leaves``."""
    pr = _counted(f, pr, cfg, count_steps, scale)
    if not measure:
        return pr if keep_leaves else replace(pr, leaves=None)
    return measured(f, pr, radius, cfg, keep_leaves)


def measured(f: Certificate, pr: Proof, radius: float, cfg: VerifyParams,
             keep_leaves: bool = False) -> Proof:
    """A proof with its sets measured from its leaves: the radius of a ball around eq inside
    S_c (refined by :func:`inscribed_radius` down to ``cfg.min_width``), of a ball holding
    S_c0, and S_c's volume (a lower bound: the boxes where z < zc everywhere)."""
    eq = f.eq
    L_lo, L_hi, _, L_zl, L_zu, _ = pr.leaves
    D_lo, D_hi = region(f, radius)
    far = np.linalg.norm(np.maximum(np.abs(L_lo - eq), np.abs(L_hi - eq)), axis=1)
    r_in = min(inscribed_radius(f, pr.zc, L_lo[L_zu >= pr.zc], L_hi[L_zu >= pr.zc],
                                cfg.min_width, D_hi - D_lo),
               float(np.min(np.concatenate([eq - D_lo, D_hi - eq]))))
    r_out0 = float(far[L_zl < pr.zc0].max()) if np.any(L_zl < pr.zc0) else 0.0
    area = float(np.prod(L_hi - L_lo, axis=1)[L_zu < pr.zc].sum())
    return replace(pr, r_in=r_in, r_out0=r_out0, area=area,
                   leaves=pr.leaves if keep_leaves else None)


def inscribed_radius(f: Certificate, zc: float, lo: np.ndarray, hi: np.ndarray,
                     min_width: float, scale: np.ndarray) -> float:
    """A lower bound of the distance from eq to any point where z may be >= zc, given boxes
    that hold all such points of D: the boxes nearest to eq are split (:func:`split`,
    children with zu < zc dropped) until the nearest is narrower than ``min_width``.

    Each round splits the boxes within one width of the nearest: in the plane all of them
    (the level curve is short); in n > 2 dimensions, where a round level set puts a whole
    sphere of boxes within that width, the ``INSCRIBED_BATCH`` nearest. Either way the result
    is the distance of the nearest box left, a lower bound whatever was split."""
    eq = f.eq
    for _ in range(INSCRIBED_ROUNDS):
        if not len(lo):
            return math.inf
        near = np.linalg.norm(np.clip(eq, lo, hi) - eq, axis=1)
        width = (hi - lo).max(1)
        first = near.min()
        pick = near <= first + width[near.argmin()]
        pick &= width > min_width
        if not pick.any():
            return float(first)
        if lo.shape[1] > 2 and pick.sum() > INSCRIBED_BATCH:
            idx = np.flatnonzero(pick)
            keep = idx[np.argsort(near[idx], kind="stable")[:INSCRIBED_BATCH]]
            pick = np.zeros_like(pick)
            pick[keep] = True
        keep_lo, keep_hi = lo[~pick], hi[~pick]
        cl, ch = split(lo[pick], hi[pick], scale)
        _, zu = f.bounds(cl, ch)
        lo = np.concatenate([keep_lo, cl[zu >= zc]])
        hi = np.concatenate([keep_hi, ch[zu >= zc]])
    return float(np.linalg.norm(np.clip(eq, lo, hi) - eq, axis=1).min()) if len(lo) else \
        math.inf


def prove_top(f: Certificate, zc0: float, radius: float, obstacles: Sequence,
              cfg: VerifyParams, *, keep_leaves: bool = False, measure: bool = True,
              count_steps: bool = True) -> Proof:
    """The largest top level in one branch and bound: the same conditions as
    :func:`prove_band`, with zc not fixed but lowered to whatever stops the proof (a border or
    obstacle box that stays below it at the smallest width, an undecided box, a
    counterexample's z). Boxes above the current level are done; every other box is kept
    only if it is terminal (z < zc0) or its decrease is proved, so the leaves prove the band
    at the final level. When ``cfg.max_boxes`` is spent the level drops below every box still
    open. -> the proof (measured) or why no band above zc0 exists."""
    D_lo, D_hi = region(f, radius)
    exact = exact_border(f, D_lo, D_hi)
    # no set above this level stays in D: the exact one where the certificate knows it (the
    # boxes along D's faces then need no refining), else the least value on D's border points
    level = exact if exact is not None else float(f.at(border_points(D_lo, D_hi))[0].min())
    if not f.at(f.eq[None])[0][0] < zc0 < level:
        return refused(level, zc0, 0, "no level above the terminal box")
    pr = _top_search(f, zc0, level, D_lo, D_hi, obstacles, cfg, exact is None)
    if not pr.proved:
        return pr
    return _concluded(f, pr, radius, cfg, D_hi - D_lo, keep_leaves=keep_leaves,
                      measure=measure, count_steps=count_steps)


def _top_search(f: Certificate, zc0: float, level: float, D_lo: np.ndarray,
                D_hi: np.ndarray, obstacles: Sequence, cfg: VerifyParams,
                border: bool = True) -> Proof:
    """:func:`prove_top`'s branch and bound over D = [D_lo, D_hi], from the top level
    ``level`` the border of D allows: each round lowers the level to what stops it (the box
    budget, :func:`_spent_level`; a counterexample, :func:`_counterexample_level`; a box
    undecided at the smallest width, :func:`_undecided_level`), keeps the boxes it decides
    and splits the rest. -> the proof at the final level with its leaves (not yet counted
    or measured; its reason says what set the level), or why the level fell to zc0.
    ``border``: boxes along D's border are refined (False: ``level`` is at most
    :func:`exact_border`, so the set stays inside D however those boxes' bounds fall)."""
    scale = D_hi - D_lo
    lo, hi = initial_grid(D_lo, D_hi)
    kept: list[Leaves] = []
    boxes, stop, cex = 0, "the border of D", None
    while len(lo):
        boxes += len(lo)
        zl, zu = f.bounds(lo, hi)
        edge = at_border(f.system, lo, hi, D_lo, D_hi, obstacles, border)
        term = (zu < zc0) & ~edge
        if boxes > cfg.max_boxes:
            level, stop = _spent_level(zl, term, level, stop)
            if level <= zc0:
                return refused(level, zc0, boxes, "box budget spent at or below zc0", cex)
            kept.append((lo, hi, np.where(term, TERMINAL, OUT), zl, zu,
                         np.full(len(lo), np.nan)))
            break
        band = ~term & ~edge & (zl < level)
        ok, step = _decrease_where(f, lo, hi, band)
        thin = narrow(lo, hi, cfg.min_width)
        fail = band & ~ok
        level, stop, cex = _counterexample_level(f, lo, hi, fail, zc0, level, stop, cex)
        # boxes that stay undecided at the smallest width cap the level at their z lower bound
        capped = thin & ((fail & (zl < level)) | (edge & (zl < level)))
        level, stop = _undecided_level(zl, edge, capped, level, stop)
        if level <= zc0:
            return refused(level, zc0, boxes, f"stopped at or below zc0 by {stop}", cex)
        done = term | ok | (zl >= level) | capped
        kept.append((lo[done], hi[done], np.where(ok[done], DECREASE, np.where(
            term[done], TERMINAL, OUT)), zl[done], zu[done], step[done]))
        lo, hi = split(lo[~done], hi[~done], scale)
    L = tuple(np.concatenate(v) for v in zip(*kept))
    # the final level is below every capped box's z: those leaves are outside S_c
    return Proof(True, level, zc0, boxes, 0.0, math.inf, 0.0, reason=stop,
                 counterexample=cex, leaves=L)


def _spent_level(zl: np.ndarray, term: np.ndarray, level: float, stop: str
                 ) -> tuple[float, str]:
    """The level once the box budget is spent: below every box still open (terminal ones
    excepted; z's lower bound ``zl`` (N,) under ``level``), which then lie outside S_c.
    -> (level, what stopped it)."""
    open_ = ~term & (zl < level)
    if open_.any():
        level, stop = min(level, float(zl[open_].min())), "the box budget"
    return level, stop


def _counterexample_level(f: Certificate, lo: np.ndarray, hi: np.ndarray, fail: np.ndarray,
                          zc0: float, level: float, stop: str, cex: dict | None
                          ) -> tuple[float, str, dict | None]:
    """The level capped by the failed band boxes (``fail`` (N,)): the lowest centre at or
    above zc0 and under ``level`` where the decrease is violated sets the level to its z (no
    proved band can hold it). -> (level, what stopped it, the counterexample)."""
    if fail.any():
        ctr = (lo[fail] + hi[fail]) / 2
        cz, cd = f.at(ctr)
        viol = (cz >= zc0) & (cd >= 0)
        if viol.any() and cz[viol].min() < level:
            j = np.flatnonzero(viol)[np.argmin(cz[viol])]
            level, stop = float(cz[j]), "a counterexample"
            cex = _counterexample(ctr[j], cz[j], cd[j])
    return level, stop, cex


def _undecided_level(zl: np.ndarray, edge: np.ndarray, capped: np.ndarray, level: float,
                     stop: str) -> tuple[float, str]:
    """The level capped by the boxes that stay undecided at the smallest width (``capped``
    (N,): failed band boxes or boxes at the border of D or an obstacle): the least of their
    z lower bounds ``zl``, so they lie outside S_c. -> (level, what stopped it)."""
    if capped.any() and zl[capped].min() < level:
        level = float(zl[capped].min())
        stop = "the border of D or an obstacle" if np.any(edge & capped & (
            zl <= level)) else "an undecided decrease"
    return level, stop


# ------------------------------------------------------------------------ the paper's claim

@dataclass(frozen=True)
class Claim:
    """The paper's certificate checked as a proof: V > 0 and dV/dt < 0 on the annulus
    r0 <= |x - eq| <= eta (Algorithm 1 samples it). ``status``: 'proved', 'refuted' (a
    counterexample: a point of the annulus where V <= 0 or dV >= 0) or 'undecided' (the box
    budget or the smallest width was reached first)."""

    status: str
    boxes: int
    counterexample: dict | None = None


def prove_claim(f: Certificate, eta: float, r0: float, cfg: VerifyParams) -> Claim:
    """Branch and bound over the boxes of [eq +- eta]^n that meet the annulus, down to
    ``cfg.min_width`` and ``cfg.max_boxes``: a box is done when z > 0 (V > 0) and
    grad z . F < 0 on it (dV has its sign where V > 0)."""
    eq = f.eq
    lo, hi = initial_grid(eq - eta, eq + eta)
    scale = np.full(len(eq), 2 * eta)
    boxes = 0
    while len(lo):
        near = np.linalg.norm(np.clip(eq, lo, hi) - eq, axis=1)
        far = np.linalg.norm(np.maximum(np.abs(lo - eq), np.abs(hi - eq)), axis=1)
        meets = (near <= eta) & (far >= r0)
        lo, hi = lo[meets], hi[meets]
        boxes += len(lo)
        if not len(lo):
            break
        if boxes > cfg.max_boxes:
            return Claim("undecided", boxes)
        cont, zl, _ = flow_bound(f, lo, hi)
        todo = ~((zl > 0) & (cont < 0))
        lo, hi = lo[todo], hi[todo]
        if not len(lo):
            break
        ctr = (lo + hi) / 2
        r = np.linalg.norm(ctr - eq, axis=1)
        cz, cd = f.at(ctr)
        bad = (r >= r0) & (r <= eta) & ((cz <= 0) | (cd >= 0))
        if bad.any():
            i = int(np.flatnonzero(bad)[np.argmin(r[bad])])
            return Claim("refuted", boxes, _counterexample(ctr[i], cz[i], cd[i]))
        if narrow(lo, hi, cfg.min_width).any():
            # the smallest boxes left: look for a violation on a grid inside them
            cex = _claim_violation(f, lo, hi, eta, r0)
            return Claim("refuted" if cex else "undecided", boxes, cex)
        lo, hi = split(lo, hi, scale)
    return Claim("proved", boxes)


def _claim_violation(f: Certificate, lo: np.ndarray, hi: np.ndarray, eta: float, r0: float
                     ) -> dict | None:
    """A point of the annulus in one of the boxes where V <= 0 or dV >= 0 (a grid of
    :data:`CLAIM_GRID` points per axis in each box, in the plane; about as many in n
    dimensions), nearest to the equilibrium; None if the grid finds none."""
    n = lo.shape[1]
    u = grid(np.zeros(n), np.ones(n), per_axis(CLAIM_GRID, n))
    pts = (lo[:, None] + u[None] * (hi - lo)[:, None]).reshape(-1, n)
    r = np.linalg.norm(pts - f.eq, axis=1)
    pts, r = pts[(r >= r0) & (r <= eta)], r[(r >= r0) & (r <= eta)]
    if not len(pts):
        return None
    z, dz = f.at(pts)
    bad = (z <= 0) | (dz >= 0)
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[np.argmin(r[bad])])
    return _counterexample(pts[i], z[i], dz[i])
