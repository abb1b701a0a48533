"""Hops proved by carrying boxes of states to a node's proved funnel: reach proofs.

A node's certificates prove a funnel a few tenths wide about its rest point (the quadratic's
ellipse E = {W < g}, whose runs reach the switching ball), while in four dimensions its
neighbours rest a metre or more away, so the switching ball of node j never lies in node i's
proved set and no edge j -> i is proved by containment. Its controller may still bring that
ball home: :func:`prove_reach` carries a box of start states through the closed loop's Euler
steps with the mean-value form (:class:`~lyapgraph.checks.verify.cells._MeanValueRun`: a
centre, an interval matrix T_k acting on the start's offset and a box of accumulated error,
so the rotation and contraction of many steps are those of the product of the steps'
Jacobians, not of boxes wrapped at every step) until the box of every state after k steps
lies in E. The hop is proved when every state on the way, from the start box to that step,
stays in the state box and off the obstacles. A start box whose run fails (the form grows
past :data:`GROWTH` times the box, leaves the state box, meets an obstacle or the horizon
runs out) is split in two along its widest coordinate against the state box's widths, down
to ``min_width``; the start is proved when every leaf is.

From a proved start box, every run enters E within the proof's step bound, without leaving
the state box or meeting an obstacle on the way; from E, the quadratic's own proof brings it
into the switching ball within its step bound. A point (a query's start) is the box of zero
width: its run is a validated simulation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .bnb import meets_obstacles, narrow, split
from .cells import _MeanValueRun
from .certificates import Funnel, Quadratic
from .rounding import up

GROWTH = 6.0        # a run fails once its image's widest side is this many times its start's
                    # (or the target's diameter, where that is wider): the accumulated error
                    # then grows faster than the loop contracts, and halves of it fare better
CHUNK = 1024        # start boxes carried at once
FALSIFY_AFTER = 2000  # a start that has run this many boxes has the centres of its failing
                      # boxes run as points: one that fails ends the start (no split of a box
                      # around it can be proved), instead of the rest of its budget


@dataclass(frozen=True)
class Reach:
    """A reach proof of some start boxes: per start, ``proved`` and the largest step count
    over its leaves into the target (-1 where not proved); ``boxes``: every box run, all
    starts together; ``reason``: why the first unproved start was left (empty when all are
    proved)."""

    proved: np.ndarray          # (M,) bool
    steps: np.ndarray           # (M,) int
    boxes: int
    reason: str


@dataclass(frozen=True)
class Target:
    """Where a reach proof carries its boxes: the proved ellipsoid {W < level} of a node's
    quadratic certificate, or (``quadratic`` None) the switching ball |x - center| <
    radius. ``holds(lo, hi)``: (N,) whether each box lies in it; ``extent``: its widest
    bounding-box side."""

    center: np.ndarray
    radius: float = 0.0
    quadratic: Quadratic | None = None
    level: float = 0.0

    def holds(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        if self.quadratic is not None:
            _, wu = self.quadratic.bounds(lo, hi)
            return wu < self.level
        far = np.maximum(np.abs(lo - self.center), np.abs(hi - self.center))
        sq = (far * far).sum(1)
        return up(sq, sq) < self.radius * self.radius * (1 - 1e-12)

    @property
    def extent(self) -> float:
        if self.quadratic is not None:      # the ellipsoid's box: 2 sqrt(level (P^-1)_ii)
            return float(2 * np.sqrt(self.level * np.diag(np.linalg.inv(self.quadratic.P)))
                         .max())
        return 2 * self.radius


def ellipsoid(q: Quadratic, level: float) -> Target:
    return Target(q.eq, 0.0, q, level)


def carry(f: Funnel, lo: np.ndarray, hi: np.ndarray, target: Target, horizon: int,
          obstacles: Sequence = ()) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (N, n) of start states carried step by step (:class:`_MeanValueRun`) until each
    one's image lies in the target. -> (N,) the step it entered (-1: it failed first: the
    form stopped applying, the image grew past :data:`GROWTH` times its start, left the state
    box or met an obstacle, or ``horizon`` steps passed) and (N,) why it failed (0 entered,
    1 grew, 2 left the box or met an obstacle, 3 horizon)."""
    system = f.system
    N = len(lo)
    entered = np.full(N, -1, dtype=np.int64)
    why = np.full(N, 3, dtype=np.int64)
    start_ok = np.all((lo >= system.lo) & (hi <= system.hi), axis=1) \
        & ~meets_obstacles(system, lo, hi, obstacles)
    entered[start_ok & target.holds(lo, hi)] = 0
    why[entered == 0] = 0
    why[~start_ok] = 2
    act = np.flatnonzero(start_ok & (entered < 0))
    if not len(act) or horizon <= 0:
        return entered, why
    cap = np.maximum(GROWTH * (hi - lo).max(1), target.extent)
    run = _MeanValueRun.start(lo[act], hi[act])
    for k in range(1, horizon + 1):
        run.advance(f, 1)
        ilo, ihi, ok = run.image(system.dt)
        with np.errstate(invalid="ignore"):
            grew = ~ok | ~np.all(ihi - ilo <= cap[act, None], axis=1)
            safe_lo, safe_hi = np.where(grew[:, None], 0.0, ilo), np.where(grew[:, None], 0.0, ihi)
            out = ~grew & (~np.all((safe_lo >= system.lo) & (safe_hi <= system.hi), axis=1)
                           | meets_obstacles(system, safe_lo, safe_hi, obstacles))
        live = ~grew & ~out
        inn = np.zeros(len(act), dtype=bool)
        if live.any():
            inn[live] = target.holds(ilo[live], ihi[live])
        entered[act[inn]] = k
        why[act[inn]] = 0
        why[act[grew]] = 1
        why[act[out]] = 2
        keep = live & ~inn
        if not keep.any():
            break
        if not keep.all():
            run = run.take(np.flatnonzero(keep))
            act = act[keep]
    return entered, why


REASONS = {1: "the mean-value form grew past the box at the smallest width",
           2: "a run leaves the state box or meets an obstacle",
           3: "no run enters the target within the horizon"}


def prove_reach(f: Funnel, lo: np.ndarray, hi: np.ndarray, target: Target, horizon: int,
                obstacles: Sequence = (), min_width: float = 0.005,
                max_boxes: int = 20_000, falsify_after: int | None = FALSIFY_AFTER) -> Reach:
    """Whether every run from each start box (M, n) under the funnel's controller enters
    the target (:class:`Target`) within ``horizon`` Euler steps, the way in the state box
    and off the obstacles (the module's argument). Failed boxes are split (:func:`split`,
    against the state box's widths) until proved, until a failed box has a side below
    ``min_width`` (its start is left), or until a start's boxes number ``max_boxes`` (it is
    left; the others go on).

    Once a start has run ``falsify_after`` boxes (None: never), the centre of each of its
    failed boxes is also run as a point (a validated run of a box of zero width): a centre
    whose run fails leaves the start at once, since every box around it would fail as it
    does. A hop that holds a real counterexample (a state at the rim that leaves the box) is
    then refused after a few thousand boxes instead of its whole budget; what is proved does
    not change."""
    system = f.system
    M = len(lo)
    proved = np.ones(M, dtype=bool)
    steps = np.zeros(M, dtype=np.int64)
    scale = system.hi - system.lo
    qlo, qhi, owner = np.asarray(lo, np.float64), np.asarray(hi, np.float64), np.arange(M)
    spent, reason = np.zeros(M, dtype=np.int64), ""
    while len(qlo):
        over = spent + np.bincount(owner, minlength=M) > max_boxes
        if over[owner].any():                    # these starts' budgets are spent
            proved[over & proved] = False
            reason = reason or f"the budget of {max_boxes} boxes a start is spent"
            keep = ~over[owner]
            qlo, qhi, owner = qlo[keep], qhi[keep], owner[keep]
            if not len(qlo):
                break
        spent += np.bincount(owner, minlength=M)
        entered = np.empty(len(qlo), dtype=np.int64)
        why = np.empty(len(qlo), dtype=np.int64)
        for s0 in range(0, len(qlo), CHUNK):
            part = slice(s0, s0 + CHUNK)
            entered[part], why[part] = carry(f, qlo[part], qhi[part], target, horizon,
                                             obstacles)
        ok = entered >= 0
        np.maximum.at(steps, owner[ok], entered[ok])
        bad = ~ok
        # a box at the smallest width (a point among them) is not split again
        stuck = bad & narrow(qlo, qhi, min_width)
        if stuck.any():
            proved[owner[stuck]] = False
            reason = reason or REASONS[int(why[stuck][0])]
        if falsify_after is not None:
            reason = _falsify(f, qlo, qhi, owner, bad & ~stuck & proved[owner]
                              & (spent[owner] >= falsify_after), proved, target, horizon,
                              obstacles, reason)
        redo = bad & ~stuck & proved[owner]
        if not redo.any():
            break
        qlo, qhi = split(qlo[redo], qhi[redo], scale)
        owner = np.tile(owner[redo], len(qlo) // int(redo.sum()))
    steps[~proved] = -1
    return Reach(proved, steps, int(spent.sum()), reason)


def _falsify(f: Funnel, lo: np.ndarray, hi: np.ndarray, owner: np.ndarray, which: np.ndarray,
             proved: np.ndarray, target: Target, horizon: int, obstacles: Sequence,
             reason: str) -> str:
    """The centres of the failed boxes ``which`` run as points: the starts (``owner``) of
    those whose runs fail are marked not proved, in place. -> the reason, the first point's
    where there was none yet."""
    idx = np.flatnonzero(which)
    for s0 in range(0, len(idx), CHUNK):
        part = idx[s0:s0 + CHUNK]
        part = part[proved[owner[part]]]          # a start already left needs no more
        if not len(part):
            continue
        mid = 0.5 * (lo[part] + hi[part])
        entered, why = carry(f, mid, mid, target, horizon, obstacles)
        failed = entered < 0
        if failed.any():
            proved[owner[part[failed]]] = False
            reason = reason or "a state of the start fails: " + REASONS[int(why[failed][0])]
    return reason


def target_of(row: dict, funnel: Funnel, switch_at: np.ndarray, switch_tol: float
              ) -> tuple[Target, int]:
    """Where the hops into a node end, from its proof row (a verifier's node row): its
    quadratic certificate's proved ellipsoid {W < g}, with that proof's step bound into the
    switching ball, where it is proved; else the switching ball |x - switch_at| < switch_tol
    itself (0 steps more): a hop proved into it needs no certificate of the node."""
    q = row.get("quadratic") or {}
    if q.get("proved") and q.get("P") is not None and q.get("steps") is not None:
        quad = Quadratic(np.asarray(q["P"], dtype=np.float64),
                         np.asarray(q["center"], dtype=np.float64), funnel)
        return ellipsoid(quad, float(q["g"])), int(q["steps"])
    return Target(np.asarray(switch_at, dtype=np.float64), float(switch_tol)), 0


def _reach_task(args: tuple) -> dict:
    """One node's hops (a process pool's task): the start boxes carried into its target,
    with the CPU seconds."""
    import time

    from threadpoolctl import threadpool_limits
    f, target, horizon, lo, hi, obstacles, min_width, max_boxes = args
    t0 = time.process_time()
    with threadpool_limits(limits=1, user_api="blas"):
        r = prove_reach(f, lo, hi, target, horizon, obstacles, min_width, max_boxes)
    return {"proved": r.proved.tolist(), "steps": r.steps.tolist(), "boxes": r.boxes,
            "reason": r.reason, "seconds": time.process_time() - t0}


def prove_hops(funnels: Mapping[int, Funnel], rows: Sequence[dict],
               switch_at: Sequence[np.ndarray], switch_tol: float, hops: Sequence[tuple],
               budget: int, obstacles: Sequence, min_width: float, max_boxes: int,
               workers: int = 1, progress=None) -> tuple[list[dict], list[dict]]:
    """Hops (i, lo, hi): whether node i's controller brings every state of the box [lo, hi]
    (a neighbour's switching ball's bounding box, or a start's point) into its switching
    ball (about ``switch_at[i]``) within the executor's ``budget`` steps a hop: into node
    i's proved ellipsoid within the budget less the ellipsoid's own step bound, and from
    there by the quadratic's proof, or straight into the switching ball where the node's
    certificate is not proved (:func:`target_of`, :func:`prove_reach`). One task per node,
    on ``workers`` processes, ``max_boxes`` for each hop. -> per hop {proved, steps (the hop's
    bound), by: 'reach', into: 'ellipsoid' or 'ball', reason}, and per node proved into
    {node, hops, boxes, seconds (one core's)}."""
    from ...core.pool import run_ordered
    by_node: dict[int, list[int]] = {}
    for h, (i, _, _) in enumerate(hops):
        by_node.setdefault(int(i), []).append(h)
    tasks, owners = [], []
    for i, idx in by_node.items():
        target, extra = target_of(rows[i], funnels[i], switch_at[i], switch_tol)
        lo = np.array([hops[h][1] for h in idx], dtype=np.float64)
        hi = np.array([hops[h][2] for h in idx], dtype=np.float64)
        tasks.append((funnels[i], target, budget - 1 - extra, lo, hi, tuple(obstacles),
                      min_width, max_boxes))
        owners.append((i, idx, extra, "ball" if target.quadratic is None else "ellipsoid"))
    results = run_ordered(_reach_task, tasks, workers, progress)
    out: list[dict] = [{} for _ in hops]
    spent = []
    for (i, idx, extra, into), r in zip(owners, results):
        for k, h in enumerate(idx):
            ok = bool(r["proved"][k])
            out[h] = {"proved": ok, "steps": r["steps"][k] + extra if ok else None,
                      "by": "reach", "into": into, "reason": "" if ok else r["reason"]}
        spent.append({"node": i, "hops": len(idx), "boxes": r["boxes"],
                      "seconds": r["seconds"]})
    return out, spent
