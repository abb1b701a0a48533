"""What is proved of a node, its edges' and queries' last hops, and the stored proof rows.

A node's proof (:func:`prove_node`) joins the neural V's largest band (:func:`prove_neural`)
and the quadratic certificate's (:func:`prove_quadratic`), linked when the neural terminal set
lies in the quadratic funnel (:func:`terminal_inside`). Every setting is one
:class:`~lyapgraph.core.params.VerifyParams`; a proof row (:func:`proof_row`) is what
verify.json and the proof store hold, keyed by everything it reads (:func:`funnel_digest`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from zlib import error as zlib_error

from ...core.params import VerifyParams, show
from ...core.pool import run_ordered
from ...core.store import ProofWarning, StoreError, read_json, write_json
from ...systems import System, ball_volume, sphere_directions
from .activations import GELU, layers_of
from .bnb import Claim, Proof, prove_band, prove_claim, prove_top, refused
from .cells import CellProof, CellSet, prove_cells
from .certificates import Funnel, Quadratic, closed_loop, quadratic_of

CLAIM_REFINE = 4     # the claim's boxes split to min_width / CLAIM_REFINE: its margins are
                     # thin at its inner edge (V and dV ~ 1e-4 at r0)
ROBUSTNESS_SAMPLES = 720   # directions (in the plane) of the sampled refutation of a delta
ROBUSTNESS_LEVELS = 24     # levels of the band they are sampled on
CLAIM_MAX_BOXES = 20_000  # the claim's own budget: a check of the paper's claim, not a proof the
                          # planner uses (every stored 2-D claim took at most 5,189 boxes)


def terminal_boxes(cfg: VerifyParams) -> tuple[float, ...]:
    """The terminal boxes' half-widths a neural proof tries: terminal_radius, then twice that,
    terminal_tries in all."""
    return tuple(cfg.terminal_radius * 2 ** k for k in range(cfg.terminal_tries))


def prove_neural(f: Funnel, radius: float, obstacles: Sequence, cfg: VerifyParams, *,
                 keep_leaves: bool = False, count_steps: bool = True) -> Proof:
    """The paper's V: the largest proved band in D = [eq +- region_factor * radius]^n within
    the box, for the smallest terminal box [eq +- r0] (zc0 = its z upper bound, r0 from
    :func:`terminal_boxes`) that admits one (:func:`prove_top`)."""
    last: Proof | None = None
    for r0 in terminal_boxes(cfg):
        _, zu = f.bounds((f.eq - r0)[None], (f.eq + r0)[None])
        pr = prove_top(f, float(zu[0]), cfg.region_factor * radius, obstacles, cfg,
                       keep_leaves=keep_leaves, count_steps=count_steps)
        if pr.proved:
            return pr
        last = pr
    assert last is not None
    return last


def quadratic_terminal(q: Quadratic, switch_at: np.ndarray, switch_tol: float) -> float:
    """The level g0 with {W < g0} inside the switching ball |x - switch_at| < switch_tol:
    lambda_min(P) rho^2 for rho = switch_tol - |x* - switch_at| (0 when x* is outside)."""
    rho = switch_tol - float(np.linalg.norm(q.eq - switch_at))
    return q.lam[0] * rho * rho * (1 - 1e-6) if rho > 0 else 0.0


def ellipsoid_volume(P: np.ndarray, level: float) -> float:
    """The volume of {e^T P e < level} in R^n: the unit ball's times level^(n/2) / sqrt(det P)
    (pi level / sqrt(det P) in the plane)."""
    n = len(P)
    return float(ball_volume(1.0, n) * level ** (n / 2) / math.sqrt(np.linalg.det(P)))


QUADRATIC_REACH = 4.0   # the quadratic's first region: D = [x* +- 4 switch_tol]


def quadratic_reaches(switch_tol: float, full: float) -> list[float]:
    """The half-widths of D a quadratic proof may take: QUADRATIC_REACH switching radii,
    doubled up to ``full`` (the whole region), which ends the list."""
    reach, out = min(QUADRATIC_REACH * switch_tol, full), []
    while reach < full:
        out.append(reach)
        reach = min(2 * reach, full)
    return out + [full]


def prove_quadratic(q: Quadratic, switch_at: np.ndarray, switch_tol: float, radius: float,
                    obstacles: Sequence, cfg: VerifyParams) -> Proof:
    """The quadratic certificate's largest band g0 <= W < g with {W < g0} in the switching
    ball (:func:`quadratic_terminal`) and {W < g} in D (region_factor * radius) and off the
    obstacles. The search starts in D = [x* +- QUADRATIC_REACH switch_tol] and doubles D
    while the border of D is what stops the level, then tries D whole, and keeps the
    highest level proved: over the whole D at once the box budget is spent long before the
    boxes reach down to a terminal set much smaller than D (a band in a smaller D is a band
    in D: it stays off the border). The ellipsoid {W < g} is convex, hence the component:
    its inscribed ball about x* has radius sqrt(g / lambda_max) and its volume is
    :func:`ellipsoid_volume`, both exact."""
    g0 = quadratic_terminal(q, switch_at, switch_tol)
    if g0 <= 0:
        return refused(0.0, 0.0, 0, "the equilibrium lies outside the switching ball")
    full = cfg.region_factor * radius
    reach = min(QUADRATIC_REACH * switch_tol, full)
    best: Proof | None = None
    while True:
        pr = prove_top(q, g0, reach, obstacles, cfg,
                       measure=False)                 # radii and volume: exact, below
        if pr.proved and (best is None or pr.zc > best.zc):
            best = pr
        if reach >= full:
            break
        # a larger D can only raise a level the border of D stopped; else go to D whole
        reach = min(2 * reach, full) if pr.proved and "border" in pr.reason else full
    if best is None:
        return pr
    pr = best
    lmin, lmax = q.lam
    return replace(pr, zc0=g0, r_in=math.sqrt(pr.zc / lmax) * (1 - 1e-9),
                   r_out0=math.sqrt(g0 / lmin), area=ellipsoid_volume(q.P, pr.zc))


def robustness(q: Quadratic, g: float, g0: float, radius: float, obstacles: Sequence,
               cfg: VerifyParams) -> tuple[float, float]:
    """How much disturbance the quadratic funnel tolerates: the closed loop F + w with
    |w_i| <= delta, the same levels g0 < g in D = [eq +- radius]. -> (a delta proved, a delta
    refuted): the refuted one is the smallest -grad W . F / |grad W|_1 over sampled points of
    the band (there w = delta sign(grad W) stops the decrease); the proved one comes from
    ``cfg.robustness_steps`` bisection steps of :func:`prove_band` below it. The largest
    tolerated delta lies between the two."""
    n = len(q.P)
    L = np.linalg.cholesky(np.linalg.inv(q.P))              # e = sqrt(level) L u, |u| = 1
    u = sphere_directions(ROBUSTNESS_SAMPLES, n)
    levels = np.geomspace(g0, g, ROBUSTNESS_LEVELS)
    pts = np.concatenate([q.eq + np.sqrt(c) * u @ L.T for c in levels])
    e = pts - q.eq
    grad = 2 * e @ q.P
    margin = -(grad * closed_loop(q.loop, pts)).sum(1) / np.abs(grad).sum(1)
    refuted = hi = max(float(margin.min()), 0.0)
    lo = 0.0
    for _ in range(cfg.robustness_steps):
        mid = (lo + hi) / 2
        qd = Quadratic(q.P, q.eq, replace(q.loop, delta=q.loop.delta + mid))
        if prove_band(qd, g, g0, radius, obstacles, cfg, measure=False,
                      count_steps=False).proved:
            lo = mid
        else:
            hi = mid
    return lo, refuted


def terminal_inside(neural: Proof, q: Quadratic, level: float) -> bool:
    """Whether every leaf of the neural proof that may hold a point of {z < zc0} lies in
    {W < level}: then a trajectory that reaches the neural terminal set is inside the
    quadratic funnel."""
    if neural.leaves is None:
        raise ValueError("the neural proof was run without keep_leaves")
    lo, hi, _, zl, _, _ = neural.leaves
    pick = zl < neural.zc0
    if not pick.any():
        return True
    _, wu = q.bounds(lo[pick], hi[pick])
    return bool(np.all(wu < level))


@dataclass(frozen=True)
class NodeProof:
    """What is proved of one node, for the paper's switching rule (hand over when
    |x - x_eq| < switch_tol).

    ``quadratic`` proves that every trajectory from E_g = {W < g} reaches the switching ball
    without leaving E_g; ``neural`` proves that every trajectory from S_c reaches S_c0 without
    leaving S_c; ``linked``: S_c0 lies in E_g, so S_c's trajectories go on to the switching
    ball too; ``cells`` (under ``verify.trust: cells``) proves the cells of the box from which
    every trajectory reaches the switching ball or E_g within the executor's budget
    (:func:`lyapgraph.checks.verify.cells.prove_cells`). The node is proved when the
    quadratic part is or some cell is; its proved set is E_g, joined by S_c when linked and by
    the cells, and ``r_in`` is the radius of a ball about the switching centre inside it."""

    neural: Proof
    quadratic: Proof
    linked: bool
    r_in: float
    center: np.ndarray | None       # x*, W's centre
    P: np.ndarray | None
    claim: Claim | None = None      # the paper's ball of radius eta, proved or refuted
    delta: tuple[float, float] | None = None   # disturbance proved / refuted (quadratic)
    cells: CellProof | None = None  # the basin proof's cells (trust: cells)

    @property
    def proved(self) -> bool:
        return self.quadratic.proved or self.cells_proved

    @property
    def cells_proved(self) -> bool:
        return self.cells is not None and bool(self.cells.cells.mask.any())

    @property
    def steps(self) -> float:
        """Euler steps from anywhere in the proved set into the switching ball, at most: the
        quadratic band's, plus the neural band's when S_c is joined, and the cells' largest
        (inf when not proved)."""
        if not self.proved:
            return math.inf
        own = self.quadratic.steps + (self.neural.steps if self.linked else 0.0) \
            if self.quadratic.proved else 0.0
        return max(own, float(self.cells.max_steps)) if self.cells_proved else own


def prove_node(f: Funnel, radius: float, switch_at: np.ndarray, switch_tol: float,
               obstacles: Sequence, cfg: VerifyParams, claim_r0: float | None = None,
               budget: int | None = None) -> NodeProof:
    """Both certificates of a node (:func:`prove_neural`, :func:`prove_quadratic`) and their
    link (:func:`terminal_inside`); radii are measured about ``switch_at``, the point the
    execution's switching rule is measured from. ``claim_r0``: also check the paper's claim
    on r0 <= |x - eq| <= radius (:func:`prove_claim`); ``cfg.robustness_steps`` > 0: also
    bisect the disturbance the quadratic funnel tolerates (:func:`robustness`); under
    ``cfg.trust`` 'cells', also the cells of the box from which every run reaches the
    switching ball (or the proved E_g) in fewer than ``budget`` steps, the executor's budget
    per hop (:func:`~lyapgraph.checks.verify.cells.prove_cells`)."""
    s = np.asarray(switch_at, dtype=np.float64)
    neural = prove_neural(f, radius, obstacles, cfg, keep_leaves=True)
    q = quadratic_of(f, s)
    if q is None:
        quad = refused(0.0, 0.0, 0, "the closed loop's Jacobian at the equilibrium is not "
                                    "Hurwitz")
    else:
        quad = prove_quadratic(q, s, switch_tol, radius, obstacles, cfg)
    linked = bool(neural.proved and quad.proved and q is not None
                  and terminal_inside(neural, q, quad.zc))
    r_in = 0.0
    if quad.proved:
        r_in = quad.r_in - float(np.linalg.norm(q.eq - s))
        if linked:
            r_in = max(r_in, neural.r_in - float(np.linalg.norm(f.eq - s)))
    neural = replace(neural, leaves=None)
    claim = None if claim_r0 is None else prove_claim(
        f, radius, claim_r0, replace(cfg, min_width=cfg.min_width / CLAIM_REFINE,
                                     max_boxes=min(cfg.max_boxes, CLAIM_MAX_BOXES)))
    delta = None
    if cfg.robustness_steps and quad.proved and q is not None:
        delta = robustness(q, quad.zc, quad.zc0, cfg.region_factor * radius, obstacles, cfg)
    cells = None
    if cfg.trust == "cells":
        if budget is None:
            raise ValueError("the cells' proof needs the executor's step budget")
        target = (q, quad.zc, int(quad.steps)) if quad.proved and q is not None else None
        cells = prove_cells(f, f.system.lo, f.system.hi, cfg.cell_width, s, switch_tol,
                            budget, target, obstacles)
        r_in = max(r_in, inscribed_in_cells(cells.cells, s))
    return NodeProof(neural, quad, linked, max(r_in, 0.0), None if q is None else q.eq,
                     None if q is None else q.P, claim, delta, cells)


def inscribed_in_cells(cells: CellSet, x: np.ndarray) -> float:
    """The radius of the largest ball about x inside the union of the set's cells: the
    distance to the nearest cell not in it, or to the grid's border (0 when x is in no
    cell of it)."""
    if not cells.mask.any() or not cells.holds(np.asarray(x)[None])[0]:
        return 0.0
    lo, hi = cells.boxes(np.flatnonzero(~cells.mask))
    d = np.linalg.norm(np.clip(x, lo, hi) - x, axis=1).min() if len(lo) else math.inf
    border = float(np.min(np.minimum(x - cells.lo, cells.hi - x)))
    return float(min(d, border)) * (1 - 1e-9)


# ------------------------------------------------------------------------ nodes of a build

REVISION = 7   # part of every stored proof's key: bump when a proof's arithmetic or its
               # row changes (CHANGELOG.md lists the revisions)


def node_funnel(node: Any, system: System, delta: float = 0.0) -> Funnel:
    """A node's nets as a :class:`Funnel` (the Lyapunov net's own float32 equilibrium), with
    the disturbance bound ``delta`` (VerifyParams.delta; 0: the nominal plant)."""
    eq = node.lyapunov.equilibrium.detach().double().numpy().copy()
    return Funnel(layers_of(node.lyapunov.net), layers_of(node.controller.actor), eq, system,
                  delta)


def _steps(n: float) -> int | None:
    """A step bound as JSON holds it: an integer, None for no bound."""
    return int(n) if math.isfinite(n) else None


def _part(pr: Proof) -> dict[str, Any]:
    return {"proved": pr.proved, "r_in": pr.r_in if pr.proved else 0.0,
            "r_out0": pr.r_out0 if pr.proved else None, "area": pr.area,
            "steps": _steps(pr.steps) if pr.proved else None,
            "boxes": pr.boxes, "stopped_by": pr.reason, "counterexample": pr.counterexample}


def proof_row(np_: NodeProof, seconds: float) -> dict[str, Any]:
    """A node's proof as verify.json holds it: proved (the paper's rule), the proved set's
    inscribed radius about the switching centre, the link, then each certificate: the neural
    V's levels (c = GELU(zc)) and sets, the quadratic's levels, centre and matrix ("area" is
    a set's volume in n dimensions)."""
    n, q = np_.neural, np_.quadratic
    extra = {} if np_.cells is None else {"cells": np_.cells.row()}
    return {"proved": np_.proved, "r_in": np_.r_in, "linked": np_.linked,
            "steps": _steps(np_.steps), "boxes": n.boxes + q.boxes, "seconds": seconds,
            "neural": {**_part(n), "c0": float(GELU.value(np.asarray(n.zc0))),
                       "c": float(GELU.value(np.asarray(n.zc))), "zc0": n.zc0, "zc": n.zc},
            "quadratic": {**_part(q), "g0": q.zc0, "g": q.zc,
                          "center": None if np_.center is None else np_.center.tolist(),
                          "P": None if np_.P is None else np_.P.tolist(),
                          "delta_proved": None if np_.delta is None else np_.delta[0],
                          "delta_refuted": None if np_.delta is None else np_.delta[1]},
            "claim": None if np_.claim is None else {
                "status": np_.claim.status, "boxes": np_.claim.boxes,
                "counterexample": np_.claim.counterexample}, **extra}


def _prove_task(args: tuple) -> dict[str, Any]:
    import time
    f, radius, switch_at, tol, obstacles, cfg, claim_r0, budget = args
    from threadpoolctl import threadpool_limits
    torch.set_num_threads(1)
    t0 = time.process_time()
    with threadpool_limits(limits=1, user_api="blas"):   # one core a proof: no oversubscription
        pr = prove_node(f, radius, switch_at, tol, obstacles, cfg, claim_r0, budget)
    return proof_row(pr, time.process_time() - t0)


def prove_nodes(funnels: Sequence[Funnel], radii: Sequence[float],
                switch_at: Sequence[np.ndarray], switch_tol: float, obstacles: Sequence,
                cfg: VerifyParams, progress: Any = None, claim_r0: float | None = None,
                each: Any = None, budget: int | None = None) -> list[dict[str, Any]]:
    """:func:`prove_node` for every funnel, on ``cfg.workers`` processes; one row each, in
    order, and ``each(k, row)`` as each comes. ``seconds`` is each proof's own CPU time (one
    core); ``budget``: the executor's steps per hop (the cells' proof needs it)."""
    tasks = [(f, float(r), np.asarray(s, dtype=np.float64), switch_tol, tuple(obstacles), cfg,
              claim_r0, budget) for f, r, s in zip(funnels, radii, switch_at)]
    return run_ordered(_prove_task, tasks, cfg.workers, progress, each=each)


def funnel_digest(f: Funnel, radius: float, switch_at: np.ndarray) -> str:
    """A digest of everything of a node a proof reads: the bytes of both nets' weights and
    biases (float32 values, held exactly as float64), their activations (each one's
    ``key``: a leaky slope, "tanh", None for none), V's equilibrium, the ball radius eta and
    the switching centre. A proof stored under it is reused only for these very nets
    (:func:`lyapgraph.kit.workflows.proof_keys`)."""
    import hashlib
    h = hashlib.sha256()
    for name, layers in (("z", f.z), ("policy", f.policy)):
        h.update(name.encode())
        for Wt, b, act in layers:
            for a in (Wt, b):
                a = np.ascontiguousarray(a, dtype=np.float64)
                h.update(repr(a.shape).encode())
                h.update(a.tobytes())
            h.update(repr(act.key).encode())
    for a in (f.eq, np.asarray(switch_at, dtype=np.float64), np.float64(radius)):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def prove_goal_hop(f: Funnel, row: dict[str, Any], goal: Sequence[float], switch_tol: float,
                   radius: float, obstacles: Sequence, cfg: VerifyParams,
                   switch_at: Sequence[float] | None = None,
                   budget: int | None = None) -> dict[str, Any]:
    """The last hop of a query, into the goal's own ball |x - goal| < switch_tol (the
    executor's target when the goal node rests within switch_tol of the goal): the node's
    quadratic certificate (its P, centre and top level, from ``row``, a :func:`proof_row`)
    proved again down to the level whose ellipsoid lies in that ball. -> proved, steps (from
    the node's proved set into the goal's ball: the neural band's when linked, plus this
    band's), and why not. The band is tried in the regions the node's proof grows through
    (:func:`quadratic_reaches`), smallest first: the top level was found in one of them, and
    another region's grid of boxes can leave a box at the box's edge undecided where that
    one decided it.

    A node whose row holds proved cells (``verify.trust: cells``) is trusted on them, and
    from a cell its proof brings a run only into its own switching ball about ``switch_at``
    (or its ellipse) within the row's steps. So the hop is proved on, either: that ball lies
    in the ellipse whose band is proved (the band's steps follow the row's); or the cells
    from which every run reaches the goal's ball (:func:`prove_cells` with that target,
    within ``budget``) hold that ball (their steps follow the row's)."""
    qd = row.get("quadratic") or {}
    if not row.get("proved"):
        return {"proved": False, "steps": None, "reason": "the goal node is not proved"}
    band, why = _goal_band(f, qd, goal, switch_tol, radius, obstacles, cfg)
    if row.get("cells") is None:
        if band is None:
            return {"proved": False, "steps": None, "reason": why}
        before = (row["neural"].get("steps") or 0) if row.get("linked") else 0
        return {"proved": True, "steps": _steps(band.steps + before), "reason": ""}
    if switch_at is None or budget is None:
        raise ValueError("a goal hop from proved cells needs the switching centre and budget")
    s = np.asarray(switch_at, dtype=np.float64)
    lo, hi = s - switch_tol, s + switch_tol
    if band is not None:
        q = Quadratic(np.asarray(qd["P"], dtype=np.float64),
                      np.asarray(qd["center"], dtype=np.float64), f)
        if q.bounds(lo[None], hi[None])[1][0] < float(qd["g"]):
            return {"proved": True, "steps": _steps(row["steps"] + band.steps), "reason": ""}
    home = prove_cells(f, f.system.lo, f.system.hi, cfg.cell_width,
                       np.asarray(goal, dtype=np.float64), switch_tol, budget, None, obstacles)
    if home.cells.holds(s[None], switch_tol)[0]:
        return {"proved": True, "steps": _steps(row["steps"] + home.max_steps), "reason": ""}
    return {"proved": False, "steps": None,
            "reason": "the cells that reach the goal's ball do not hold the node's switching "
                      "ball" + ("" if band is None else ", nor does the proved ellipse")}


def _goal_band(f: Funnel, qd: dict[str, Any], goal: Sequence[float], switch_tol: float,
               radius: float, obstacles: Sequence, cfg: VerifyParams
               ) -> tuple[Proof | None, str]:
    """The quadratic funnel's band from its top level down to the ellipse inside the goal's
    ball, proved (:func:`prove_goal_hop`) -> (the proof, "") or (None, why not)."""
    if qd.get("P") is None or qd.get("proved") is False:
        return None, "the goal node has no proved quadratic funnel"
    q = Quadratic(np.asarray(qd["P"], dtype=np.float64),
                  np.asarray(qd["center"], dtype=np.float64), f)
    g0 = quadratic_terminal(q, np.asarray(goal, dtype=np.float64), switch_tol)
    if g0 <= 0:
        return None, "the goal node's rest point lies outside the goal's ball"
    for reach in quadratic_reaches(switch_tol, cfg.region_factor * radius):
        pr = prove_band(q, float(qd["g"]), g0, reach, obstacles, cfg, measure=False)
        if pr.proved:
            return pr, ""
    return None, pr.reason


# ------------------------------------------------------------------ stored proofs

def save_proof(folder: Path, key: str, row: dict[str, Any]) -> None:
    """A node's proof row as ``folder/KEY.json``, atomically."""
    write_json(Path(folder) / f"{key}.json", row)


def _num(v: Any, lo: float, hi: float) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v <= hi


def proof_problem(row: Any, key: str, limit: float) -> str | None:
    """What is wrong with a stored proof row, or None: it must be an object lyapgraph wrote
    for this key (``key`` inside it), with the types and ranges a proof can have; its radii
    lie within ``limit`` (the half-width of the proof's region, region_factor * eta), and a
    proved node has a finite step bound and its quadratic certificate (centre and a positive
    definite n x n P) for the goal hop's proof."""
    if not isinstance(row, dict):
        return "not a JSON object"
    if row.get("key") != key:
        return f"holds the proof of key {show(row.get('key'))[:40]}, not {key}"
    proved, linked = row.get("proved"), row.get("linked")
    if not isinstance(proved, bool) or not isinstance(linked, bool):
        return "proved and linked must be true or false"
    if not _num(row.get("r_in"), 0.0, limit) or (not proved and row["r_in"] != 0):
        return f"r_in must be in [0, {limit:.6g}] (0 when not proved), got " \
               f"{show(row.get('r_in'))[:40]}"
    steps = row.get("steps")
    if proved != (steps is not None) or (steps is not None and not (
            isinstance(steps, int) and not isinstance(steps, bool) and 0 <= steps < 10 ** 12)):
        return "steps must be a step count (an integer) exactly when proved"
    if not _num(row.get("boxes"), 0, 10 ** 12) or not _num(row.get("seconds"), 0, 1e9):
        return "boxes and seconds must be non-negative numbers"
    parts = [row.get("neural"), row.get("quadratic")]
    if not all(isinstance(d, dict) and isinstance(d.get("proved"), bool)
               and _num(d.get("r_in"), 0.0, limit) for d in parts):
        return "neural and quadratic must each hold proved and r_in in range"
    cells = row.get("cells")
    if cells is not None:
        try:
            cs = CellSet.from_row(cells)
        except (KeyError, TypeError, ValueError, zlib_error) as err:
            return f"cells must be a cell set (grid and mask): {show(str(err))[:60]}"
        if not isinstance(cells.get("steps"), int) or isinstance(cells.get("steps"), bool):
            return "cells.steps must be a step count"
        if proved and cs.mask.any() and parts[1].get("proved") is not True:
            return None                    # proved by its cells alone
    if proved:
        q = parts[1]
        try:
            P = np.asarray(q.get("P"), dtype=np.float64)
            c = np.asarray(q.get("center"), dtype=np.float64)
        except (TypeError, ValueError):
            return "quadratic.P and center must be numbers"
        if P.ndim != 2 or P.shape != (len(c), len(c)) or c.ndim != 1 or len(c) < 1 or not (
                np.isfinite(P).all() and np.isfinite(c).all()):
            return "quadratic.P must be n x n and center a point of n coordinates, all finite"
        if not (np.allclose(P, P.T, rtol=0, atol=0) and np.all(np.linalg.eigvalsh(P) > 0)):
            return "quadratic.P must be symmetric positive definite"
        if not (q.get("proved") is True and _num(q.get("g"), 0.0, 1e300)
                and _num(q.get("g0"), 0.0, 1e300) and q["g0"] < q["g"]):
            return "a proved node's quadratic part must be proved with 0 < g0 < g"
        if linked and not (parts[0]["proved"] is True
                           and isinstance(parts[0].get("steps"), int)):
            return "a linked node's neural part must be proved with a step count"
    return None


def read_proof(folder: Path, key: str, limit: float) -> dict[str, Any] | None:
    """The stored proof ``folder/KEY.json`` when it is there and valid
    (:func:`proof_problem`); None when it is absent, and None with a :class:`ProofWarning`
    naming the file when it is not valid: such a proof is never reported, it is proved
    anew."""
    import warnings
    path = Path(folder) / f"{key}.json"
    if not path.is_file():
        return None
    try:
        row = read_json(path)
    except StoreError as err:
        warnings.warn(f"{err}; proving it anew", ProofWarning, stacklevel=2)
        return None
    problem = proof_problem(row, key, limit)
    if problem is not None:
        warnings.warn(f"{path}: not a valid proof ({problem}); proving it anew", ProofWarning,
                      stacklevel=2)
        return None
    return row
