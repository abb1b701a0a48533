"""The basin proof over cells (lyapgraph.checks.verify.cells): its sets against brute force,
its images against sampled runs, its fixed point against a plain reference, every proved
cell against simulation, and a planted fault it must not prove."""

from __future__ import annotations

import numpy as np
import pytest

from lyapgraph.checks import verify as V
from lyapgraph.checks.verify import cells as C
from test_pendulum import _stripe_funnel, pd_funnel, pendulum


def _random_set(rng: np.random.Generator, shape: tuple[int, ...], p: float = 0.7) -> C.CellSet:
    lo = rng.uniform(-2, 0, len(shape))
    return C.CellSet(lo, lo + rng.uniform(1, 3, len(shape)), shape, rng.random(np.prod(shape)) < p)


@pytest.mark.parametrize("shape", [(7, 5), (4, 3, 5)])
def test_box_sums_and_holds_match_brute_force(shape):
    """The summed-volume table counts every index box as a loop over its cells does, and a
    point (or a ball about it) is held exactly when every cell its bounding box meets is."""
    rng = np.random.default_rng(3)
    cs = _random_set(rng, shape)
    grid = cs.mask.reshape(shape)
    S = C._summed(grid)
    a = np.stack([rng.integers(0, s, 50) for s in shape], 1)
    b = np.minimum(a + np.stack([rng.integers(0, 3, 50) for _ in shape], 1),
                   np.asarray(shape) - 1)
    want = [grid[tuple(slice(i, j + 1) for i, j in zip(ai, bi))].sum() for ai, bi in zip(a, b)]
    assert C._box_sum(S, a, b).tolist() == want
    pts = cs.lo + rng.random((400, len(shape))) * (cs.hi - cs.lo)
    for margin in (0.0, 0.13):
        got = cs.holds(pts, margin)
        w = cs.width
        for x, g in zip(pts, got):
            lo_i = np.maximum(np.floor((x - margin - cs.lo) / w).astype(int), 0)
            hi_i = np.minimum(np.floor((x + margin - cs.lo) / w).astype(int),
                              np.asarray(shape) - 1)      # the ball cut to the grid
            ok = grid[tuple(slice(i, j + 1) for i, j in zip(lo_i, hi_i))].all()
            assert g == ok
    assert not cs.holds(cs.lo[None] - 0.01)[0]          # outside the grid: never held
    full = C.CellSet(cs.lo, cs.hi, shape, np.ones(cs.mask.shape, bool))
    assert full.holds(cs.lo[None], 0.5)[0]              # a ball poking out: its inside part


def test_a_cell_set_survives_its_row_and_a_forged_one_is_refused():
    rng = np.random.default_rng(4)
    cs = _random_set(rng, (33, 17))
    back = C.CellSet.from_row(cs.row())
    assert back.shape == cs.shape and np.array_equal(back.mask, cs.mask)
    assert np.array_equal(back.lo, cs.lo) and np.array_equal(back.hi, cs.hi)
    short = {**cs.row(), "shape": [33, 18]}               # a mask for another grid
    with pytest.raises(ValueError):
        C.CellSet.from_row(short)
    with pytest.raises(ValueError):
        C.CellSet.from_row({**cs.row(), "mask": "not base64!"})


def test_the_fixed_point_matches_a_plain_reference():
    """Kahn's count-down (:class:`_Propagation`) proves the same cells with the same step
    bounds as rounds that test every way against the cells proved before them."""
    rng = np.random.default_rng(5)
    shape = (9, 8)
    n = int(np.prod(shape))
    sub = np.stack(np.unravel_index(np.arange(n), shape), 1)
    steps = np.full(n, -1, dtype=np.int64)
    steps[rng.choice(n, 6, replace=False)] = rng.integers(0, 5, 6)
    ways, m = [], 60
    for _ in range(2):                                     # two ways for many cells
        cell = rng.choice(n, m, replace=False)
        a = np.clip(sub[cell] + rng.integers(-1, 1, (m, 2)), -1, None)
        b = a + rng.integers(0, 2, (m, 2))
        own = np.all((a <= sub[cell]) & (sub[cell] <= b), axis=1) & (rng.random(m) < 0.8)
        ways.append(C._Hops(cell, a, b, own, rng.integers(1, 6, m)))
    budget = 25
    ref = steps.copy()
    dropped = [np.zeros(m, bool) for _ in ways]
    while True:
        best: dict[int, int] = {}
        for w, gone in zip(ways, dropped):
            for i in range(m):
                c = int(w.cell[i])
                if ref[c] >= 0 or gone[i] or np.any(w.a[i] < 0) or np.any(w.b[i] >= shape):
                    continue
                box = [(x, y) for x in range(w.a[i, 0], w.b[i, 0] + 1)
                       for y in range(w.a[i, 1], w.b[i, 1] + 1)
                       if not (w.own[i] and (x, y) == tuple(sub[c]))]
                vals = [ref[np.ravel_multi_index(xy, shape)] for xy in box]
                if all(v >= 0 for v in vals):
                    s = int(w.length[i] + max(vals, default=0))
                    if s >= budget:
                        gone[i] = True
                    else:
                        best[c] = min(best.get(c, s), s)
        if not best:
            break
        for c, s in best.items():
            ref[c] = s
    prop = C._Propagation(steps, shape, budget)
    for w in ways:
        prop.add(w)
    prop.run()
    assert np.array_equal(steps, ref)
    assert (ref >= 0).sum() > 10                          # the case proves something


def _sampled_in(cs: C.CellSet, which: np.ndarray, rng: np.random.Generator, k: int
                ) -> np.ndarray:
    lo, hi = cs.boxes(which)
    return lo[:, None] + rng.random((len(lo), k, lo.shape[1])) * (hi - lo)[:, None]


def test_images_hold_every_sampled_run():
    """One step's image and the image of 4 and 16 steps (with the boxes on the way) hold
    the runs from sampled states of each box, near upright where the policy is linear and
    far from it, where it stays clipped."""
    from lyapgraph.checks.verify.certificates import closed_loop
    s = pendulum(u_max=6.0, omega_unit=4.0)
    f = _stripe_funnel(s, 0.0)
    rng = np.random.default_rng(6)
    c = np.concatenate([rng.uniform([-1.5, -1.5], [1.5, 1.5], (60, 2)),
                        rng.uniform([-8.0, -2.0], [8.0, 2.0], (60, 2))])   # clipped there
    lo, hi = c - 0.02, c + 0.02
    x = lo[:, None] + rng.random((120, 30, 2)) * (hi - lo)[:, None]
    ilo, ihi, _, _ = C.step_images(f, lo, hi)
    y = x + s.dt * closed_loop(f, x.reshape(-1, 2)).reshape(x.shape)
    assert np.all((y >= ilo[:, None]) & (y <= ihi[:, None]))
    for k in (4, 16):
        mlo, mhi, ok, wlo, whi = C.mean_value_images(f, lo, hi, k, way=True)
        assert ok.sum() > 10
        y = x.reshape(-1, 2)
        for _ in range(k):
            y = y + s.dt * closed_loop(f, y)
            yy = y.reshape(x.shape)[ok]
            assert np.all((yy >= wlo[ok][:, None]) & (yy <= whi[ok][:, None]))
        yy = y.reshape(x.shape)[ok]
        assert np.all((yy >= mlo[ok][:, None]) & (yy <= mhi[ok][:, None]))
        assert np.median((mhi - mlo)[ok]) < 0.2            # and they are not vacuous


def test_a_run_taken_on_equals_one_run_of_all_its_steps():
    """The multi-step images go on from where a shorter try stopped (4 steps, then 12 more):
    the boxes and the way's hull are those of one run of 16 steps; one step's mean-value
    image is the same with the caller's policy pass and without."""
    from lyapgraph.checks.verify.certificates import policy_affine
    s = pendulum(u_max=6.0, omega_unit=4.0)
    f = _stripe_funnel(s, 0.0)
    c = np.random.default_rng(8).uniform([-6.0, -2.0], [6.0, 2.0], (50, 2))
    lo, hi = c - 0.02, c + 0.02
    run = C._MeanValueRun.start(lo, hi)
    run.advance(f, 4)
    store = C._Carried(80)
    store.put(np.arange(50) + 30, run)
    on = store.take(np.arange(50) + 30, int(store.done[30]))
    on.advance(f, 12)
    for got, want in zip(on.image(s.dt, way=True), C.mean_value_images(f, lo, hi, 16, way=True)):
        np.testing.assert_array_equal(got, want)
    for got, want in zip(C.mean_value_images(f, lo, hi, 1, affine=policy_affine(f, lo, hi)),
                         C.mean_value_images(f, lo, hi, 1)):
        np.testing.assert_array_equal(got, want)


def _pushed_funnel(s, push: float) -> V.Funnel:
    """The upright funnel of u = -K theta - D omega (:func:`test_pendulum.pd_funnel`) with a
    planted fault: + push relu(theta - 0.5), which beyond theta of about 0.55 overpowers the
    controller and throws the arm over (0: no fault)."""
    return pd_funnel(s, (((1.0, 0.0), -0.5 / s.hi[0], push * s.hi[0] / s.u_max),))


def _runs_reach(f: V.Funnel, x: np.ndarray, steps: int, tol: float) -> np.ndarray:
    """Per state (N, n): whether the Euler run enters |x| < tol within ``steps`` steps."""
    from lyapgraph.checks.verify.certificates import closed_loop
    hit = np.linalg.norm(x, axis=1) < tol
    for _ in range(steps):
        x = x + f.system.dt * closed_loop(f, x)
        hit |= np.linalg.norm(x, axis=1) < tol
    return hit


def test_every_proved_cell_reaches_the_switching_ball_and_a_planted_fault_is_not_proved():
    """On the upright funnel (u = -K theta - D omega, saturating at u_max): every sampled
    state of every proved cell reaches the switching ball within its cell's step bound, and
    the cells hold most of what simulation brings home. With the planted push beyond
    theta = 0.5, no state whose run it throws over lies in a proved cell, and again every
    proved cell's runs arrive."""
    s = pendulum(u_max=6.0, omega_unit=4.0)
    rng = np.random.default_rng(7)
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    tol = 0.1
    proofs = {}
    for depth in (0.0, 40.0):
        f = _pushed_funnel(s, depth)
        pr = C.prove_cells(f, lo, hi, 0.025, np.zeros(2), tol, 3000)
        proofs[depth] = pr
        cs = pr.cells
        proved = np.flatnonzero(cs.mask)
        pick = rng.choice(proved, min(300, len(proved)), replace=False)
        x = _sampled_in(cs, pick, rng, 4).reshape(-1, 2)
        bound = np.repeat(pr.steps[pick], 4)
        assert pr.max_steps < 3000
        for b in np.unique(bound):                      # each within its own cell's bound
            sel = bound == b
            assert _runs_reach(f, x[sel], int(b), tol).all(), (depth, b)
    clean, faulty = proofs[0.0], proofs[40.0]
    g = np.stack(np.meshgrid(np.linspace(-0.99, 0.99, 45), np.linspace(-0.99, 0.99, 45)),
                 -1).reshape(-1, 2)
    fails = ~_runs_reach(_pushed_funnel(s, 40.0), g, 3000, tol)
    assert fails.sum() >= 100                            # the fault throws many runs over
    assert _runs_reach(_pushed_funnel(s, 0.0), g[fails], 3000, tol).all()
    assert clean.cells.holds(g[fails]).mean() > 0.5      # which the clean loop proves
    assert not faulty.cells.holds(g[fails]).any()        # and the faulty one must not
    assert clean.cells.mask.sum() > faulty.cells.mask.sum()


def test_a_node_proof_with_cells_keeps_them_in_its_row_and_its_trusted_set():
    """Under trust: cells the node's proof row holds its cells (read back as a valid proof),
    its step bound covers the cells', and what a run trusts of it holds the proved cells."""
    import dataclasses

    from lyapgraph.core.params import VerifyParams
    from lyapgraph.kit.workflows import trusted_of
    s = pendulum(u_max=6.0, omega_unit=4.0)
    f = _stripe_funnel(s, 0.0)
    cfg = VerifyParams(min_width=1e-3, max_boxes=20_000, terminal_radius=0.05,
                       terminal_tries=1, region_factor=0.5, delta=0.0, robustness_steps=0,
                       step_boxes=0, workers=1, trust="cells", cell_width=0.1)
    with pytest.raises(ValueError):
        V.prove_node(f, 1.0, np.zeros(2), 0.2, (), cfg)           # no budget given
    pr = V.prove_node(f, 1.0, np.zeros(2), 0.2, (), cfg, budget=3000)
    row = {"key": "k" * 16, **V.proof_row(pr, 1.0)}
    assert pr.cells is not None and pr.cells_proved and row["cells"]["cells"] > 0
    assert row["steps"] >= row["cells"]["steps"]
    assert V.proof_problem(row, "k" * 16, 100.0) is None
    t = trusted_of(row, "cells")
    cs = pr.cells.cells
    inside = cs.boxes(np.flatnonzero(cs.mask))
    mid = (inside[0] + inside[1]) / 2
    assert t.holds(np.zeros(2), mid).all()
    assert not trusted_of(row, "ellipsoid").holds(np.zeros(2), mid).all()
    forged = {**row, "cells": {**row["cells"], "mask": row["cells"]["mask"][:-4] + "AAAA"}}
    assert V.proof_problem(forged, "k" * 16, 100.0) is not None
    plain = V.prove_node(f, 1.0, np.zeros(2), 0.2, (), dataclasses.replace(cfg, trust="ball"))
    assert plain.cells is None and "cells" not in V.proof_row(plain, 1.0)


def test_a_goal_hop_from_proved_cells_counts_the_cells_steps():
    """A goal node trusted on its cells hands over to the goal's ball only through its own
    switching ball: the hop is proved with the row's steps (the cells') added, and a row
    without a switching centre or budget is refused outright."""
    from lyapgraph.core.params import VerifyParams
    s = pendulum(u_max=6.0, omega_unit=4.0)
    f = _pushed_funnel(s, 0.0)
    cfg = VerifyParams(min_width=1e-3, max_boxes=20_000, terminal_radius=0.05,
                       terminal_tries=1, region_factor=0.5, delta=0.0, robustness_steps=0,
                       step_boxes=0, workers=1, trust="cells", cell_width=0.1)
    row = V.proof_row(V.prove_node(f, 1.0, np.zeros(2), 0.2, (), cfg, budget=3000), 1.0)
    goal = (0.05, 0.0)
    with pytest.raises(ValueError):
        V.prove_goal_hop(f, row, goal, 0.2, 1.0, (), cfg)
    hop = V.prove_goal_hop(f, row, goal, 0.2, 1.0, (), cfg, np.zeros(2), 3000)
    assert hop["proved"] and hop["steps"] > row["steps"]
    x = _sampled_in(C.CellSet.from_row(row["cells"]),
                    np.flatnonzero(C.CellSet.from_row(row["cells"]).mask),
                    np.random.default_rng(8), 2).reshape(-1, 2)
    shifted = x - np.asarray(goal)                       # runs into the goal's ball, in time
    from lyapgraph.checks.verify.certificates import closed_loop
    hit = np.linalg.norm(shifted, axis=1) < 0.2
    for _ in range(hop["steps"]):
        x = x + s.dt * closed_loop(f, x)
        hit |= np.linalg.norm(x - np.asarray(goal), axis=1) < 0.2
    assert hit.all()
