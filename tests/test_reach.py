"""Reach proofs (lyapgraph.checks.verify.reach): every proved start box against sampled runs,
a validated point run against simulation, a planted fault that must not be proved, and the
hops read from a proof row."""

from __future__ import annotations

import numpy as np
import pytest

from lyapgraph.checks import verify as V
from lyapgraph.checks.verify import reach as R
from test_robot import FLAT, robot


def _pd_funnel(s, depth: float, half: float = 0.05) -> V.Funnel:
    """u = -p - v on flat terrain as a ReLU policy whose units pass each coordinate on as
    relu(x + 10) - 10 (active on the whole box: no kink where the runs go, so the policy's
    affine bounds are exact there), plus a planted tent in u1 of half-width ``half`` about
    p1 = 0.3 that pushes the body away from the origin (``depth`` scales it; 0: none)."""
    import torch
    hi = s.hi
    p, h = 0.3 / hi[0], half / hi[0]                   # in the observation's units
    W1 = torch.cat([torch.eye(4), torch.tensor([[1.0, 0, 0, 0]] * 3)])
    b1 = torch.cat([torch.full((4,), 10.0), torch.tensor([-(p - h), -p, -(p + h)])])
    gain = torch.tensor([hi[0], hi[1], hi[2], hi[3]]) / s.u_max
    W2 = torch.zeros(2, 7)
    for i in range(2):
        W2[i, i], W2[i, 2 + i] = -gain[i], -gain[2 + i]
    W2[0, 4:] = torch.tensor([depth, -2 * depth, depth])
    b2 = 10.0 * torch.stack([gain[0] + gain[2], gain[1] + gain[3]])
    first, second = torch.nn.Linear(4, 7), torch.nn.Linear(7, 2)
    with torch.no_grad():
        first.weight.copy_(W1), first.bias.copy_(b1)
        second.weight.copy_(W2), second.bias.copy_(b2)
    policy = V.layers_of(torch.nn.Sequential(first, torch.nn.ReLU(), second))
    z = [(np.eye(4), np.zeros(4), V.Leaky(0.0)), (np.ones((4, 1)), np.zeros(1), V.IDENTITY)]
    return V.Funnel(z, policy, np.zeros(4), s)


def _target(f: V.Funnel, tol: float = 0.2) -> tuple[V.Quadratic, float]:
    q = V.quadratic_of(f, np.zeros(4))
    return q, V.quadratic_terminal(q, np.zeros(4), tol)


def _ell(q: V.Quadratic, level: float) -> R.Target:
    return R.ellipsoid(q, level)


def _runs(f: V.Funnel, q: V.Quadratic, level: float, x: np.ndarray, steps: int
          ) -> tuple[np.ndarray, np.ndarray]:
    """Per state (N, 4): the first Euler step at which W < level (-1: none within ``steps``)
    and whether every state on the way up to it stayed in the box."""
    first = np.full(len(x), -1)
    inside = np.ones(len(x), dtype=bool)
    for k in range(steps + 1):
        w, _ = q.at(x)
        new = (first < 0) & (w < level)
        first[new] = k
        inside &= (first >= 0) & (first < k) | f.system.in_box(x)
        x = x + f.system.dt * V.closed_loop(f, x)
    return first, inside


def _sampled(lo: np.ndarray, hi: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k states in each box (with its corners among them), (N * (k + 16), n)."""
    n = lo.shape[1]
    corners = np.array(np.meshgrid(*[[0, 1]] * n)).reshape(n, -1).T
    pts = [lo[:, None] + rng.random((len(lo), k, n)) * (hi - lo)[:, None],
           lo[:, None] + corners[None] * (hi - lo)[:, None]]
    return np.concatenate(pts, 1).reshape(-1, n)


def test_every_proved_start_box_reaches_the_target_within_its_bound():
    """A PD controller on flat terrain (saturating at 0.5) carries boxes of 0.2 at rest up to
    1.5 from the origin into its quadratic ellipse: the proof splits them, and every
    sampled state of every proved box (its corners among them) enters the ellipse within
    the box's step bound, inside the state box all the way."""
    s = robot(gaussians=FLAT)
    f = _pd_funnel(s, 0.0)
    q, level = _target(f)
    rng = np.random.default_rng(1)
    ang = rng.uniform(0, 2 * np.pi, 6)
    d = np.array([0.6, 0.9, 1.2, 1.5, 1.5, 1.0])
    c = np.stack([d * np.cos(ang), d * np.sin(ang), np.zeros(6), np.zeros(6)], 1)
    c[5, 2:] = [0.8, -0.5]                                     # one moving start
    lo, hi = c - 0.1, c + 0.1
    r = R.prove_reach(f, lo, hi, _ell(q, level), 3000, min_width=0.005, max_boxes=20_000)
    assert r.proved.all(), r.reason
    assert r.boxes > len(lo)                                   # it had to split
    for i in range(len(lo)):
        x = _sampled(lo[i:i + 1], hi[i:i + 1], 200, rng)
        first, inside = _runs(f, q, level, x, int(r.steps[i]))
        assert (first >= 0).all() and first.max() <= r.steps[i] and inside.all(), i
    # a point's proof is a validated run: its step count is the simulated one, or a step
    # or two more (the target test bounds W over the run's thin box, not at its point)
    pts = R.prove_reach(f, c, c, _ell(q, level), 3000)
    assert pts.proved.all()
    first, _ = _runs(f, q, level, c, 3000)
    assert np.all(pts.steps >= first) and np.all(pts.steps <= first + 2)


def test_a_planted_push_is_not_proved_and_the_clean_loop_is():
    """With a wide tent in u1 about p1 = 0.3 (:func:`test_robot._pd_funnel`, half-width 0.2)
    that pushes the body away from the origin, runs from p1 = 0.8 stall at the tent's edge
    and never enter the ellipse: the reach proof must leave those starts, while the same
    starts are proved on the clean loop."""
    s = robot(gaussians=FLAT)
    clean = _pd_funnel(s, 0.0, half=0.2)
    q, level = _target(clean)
    faulty = _pd_funnel(s, 400.0, half=0.2)
    qf = V.Quadratic(q.P, q.eq, faulty)
    c = np.array([[0.8, 0.0, 0.0, 0.0], [0.8, 0.15, 0.0, 0.0], [0.9, -0.1, -0.1, 0.0]])
    first, _ = _runs(faulty, qf, level, _sampled(c - 0.02, c + 0.02, 20,
                                                 np.random.default_rng(2)), 3000)
    assert (first < 0).all()                         # the fault stops every sampled run
    bad = R.prove_reach(faulty, c - 0.02, c + 0.02, _ell(qf, level), 3000, max_boxes=4000)
    assert not bad.proved.any() and (bad.steps == -1).all() and bad.reason
    # a start from the other side never crosses the tent: proved beside the failed ones,
    # whose spent budgets are their own
    both = np.vstack([c, [[-0.8, 0.0, 0.0, 0.0]]])
    mixed = R.prove_reach(faulty, both - 0.02, both + 0.02, _ell(qf, level), 3000,
                          max_boxes=300)
    assert mixed.proved.tolist() == [False, False, False, True], mixed.reason
    point = R.prove_reach(faulty, c, c, _ell(qf, level), 3000)
    assert not point.proved.any()
    good = R.prove_reach(clean, c - 0.02, c + 0.02, _ell(q, level), 3000, max_boxes=4000)
    assert good.proved.all(), good.reason


def test_a_start_holding_a_counterexample_is_refused_early_and_nothing_proved_changes():
    """A start box at the speed box's edge whose states head out (the oracle: sampled runs
    leave the box) is refused either way; with its failing boxes' centres run as points it
    is refused after far fewer boxes than its budget, with a point's reason. A start that
    is proved (the clean loop's, and the far side of the planted push) stays proved when
    every failed box's centre is checked from the first round."""
    s = robot(gaussians=FLAT)
    f = _pd_funnel(s, 0.0)
    q, level = _target(f)
    rim = np.array([[4.85, 0.0, 1.9, 0.0]])
    _, inside = _runs(f, q, level, _sampled(rim - 0.1, rim + 0.1, 20,
                                            np.random.default_rng(3)), 3000)
    assert not inside.all()                               # some of its states leave the box
    lo, hi = rim - 0.1, rim + 0.1
    slow = R.prove_reach(f, lo, hi, _ell(q, level), 3000, max_boxes=4000, falsify_after=None)
    fast = R.prove_reach(f, lo, hi, _ell(q, level), 3000, max_boxes=4000, falsify_after=100)
    assert not slow.proved[0] and not fast.proved[0]
    assert fast.boxes < slow.boxes / 4, (fast.boxes, slow.boxes)
    assert fast.reason.startswith("a state of the start fails"), fast.reason
    c = np.array([[0.8, 0.0, 0.0, 0.0], [0.8, 0.15, 0.0, 0.0], [-0.8, 0.0, 0.0, 0.0]])
    good = R.prove_reach(f, c - 0.02, c + 0.02, _ell(q, level), 3000, max_boxes=4000,
                         falsify_after=0)
    assert good.proved.all(), good.reason
    clean = _pd_funnel(s, 0.0, half=0.2)
    qc, lc = _target(clean)
    faulty = _pd_funnel(s, 400.0, half=0.2)
    qf = V.Quadratic(qc.P, qc.eq, faulty)
    both = R.prove_reach(faulty, c - 0.02, c + 0.02, _ell(qf, lc), 3000, max_boxes=300,
                         falsify_after=0)
    assert both.proved.tolist() == [False, False, True], both.reason


def test_a_start_that_leaves_the_box_or_meets_an_obstacle_is_not_proved():
    """A body at the speed box's edge heading out leaves it before the controller stops it,
    and a start box inside an obstacle's disc meets it at step 0: neither is proved."""
    from lyapgraph.core.params import Obstacle
    s = robot(gaussians=FLAT)
    f = _pd_funnel(s, 0.0)
    q, level = _target(f)
    fast = np.array([[4.8, 0.0, 1.99, 0.0]])
    first, inside = _runs(f, q, level, fast, 3000)
    assert not inside.all()                               # the oracle: it leaves the box
    assert not R.prove_reach(f, fast, fast, _ell(q, level), 3000).proved[0]
    ob = Obstacle(center=(1.0, 1.0), radius=0.3, clearance=0.5)
    box = np.array([[1.0, 1.0, 0.0, 0.0]])
    r = R.prove_reach(f, box - 0.05, box + 0.05, _ell(q, level), 3000, (ob,), max_boxes=200)
    assert not r.proved[0]


def test_hops_are_read_from_a_proof_row_and_fit_the_budget():
    """prove_hops takes the target from a verifier's node row: the quadratic's proved
    ellipse, whose step bound it adds to the run's, or the switching ball itself where the
    node's certificate is not proved; a hop whose runs need more than the budget leaves is
    refused, and the ball's hop agrees with sampled runs."""
    s = robot(gaussians=FLAT)
    f = _pd_funnel(s, 0.0)
    q, level = _target(f)
    row = {"proved": True, "quadratic": {"proved": True, "P": q.P.tolist(),
                                         "center": q.eq.tolist(), "g": level, "steps": 300}}
    unproved = {"proved": False, "quadratic": {"proved": False}}
    at, tol = np.zeros((2, 4)), 0.1
    x = np.array([1.0, 0.5, 0.0, 0.0])
    hops = [(0, x - 0.1, x + 0.1), (0, x, x), (1, x - 0.05, x + 0.05)]
    out, spent = R.prove_hops({0: f, 1: f}, [row, unproved], at, tol, hops, 5000, (), 0.005,
                              20_000)
    assert [h["proved"] for h in out] == [True, True, True], out
    assert [h["into"] for h in out] == ["ellipsoid", "ellipsoid", "ball"]
    point = R.prove_reach(f, x[None], x[None], _ell(q, level), 5000)
    assert out[1]["steps"] == int(point.steps[0]) + 300
    assert sorted((t["node"], t["hops"]) for t in spent) == [(0, 2), (1, 1)]
    # the ball's hop: every sampled run is inside |x| < tol by the hop's bound
    xs = _sampled((x - 0.05)[None], (x + 0.05)[None], 300, np.random.default_rng(3))
    for _ in range(out[2]["steps"]):
        xs = xs + s.dt * V.closed_loop(f, xs)
        done = np.linalg.norm(xs, axis=1) < tol
        xs = np.where(done[:, None], 0.0, xs)                # arrived: the executor switches
    assert (np.linalg.norm(xs, axis=1) < tol).all()
    # a budget the run does not fit: the horizon is what the ellipse's 300 steps leave
    short, _ = R.prove_hops({0: f}, [row], at, tol, [(0, x, x)], int(point.steps[0]) + 300, (),
                            0.005, 20_000)
    assert not short[0]["proved"]
    fits, _ = R.prove_hops({0: f}, [row], at, tol, [(0, x, x)], int(point.steps[0]) + 301, (),
                           0.005, 20_000)
    assert fits[0]["proved"]


@pytest.mark.parametrize("n", [2, 4])
def test_a_run_taken_apart_equals_the_whole(n):
    """Dropping finished runs (``_MeanValueRun.take``) leaves the others' boxes as they are."""
    from lyapgraph.checks.verify.cells import _MeanValueRun
    s = robot(gaussians=FLAT)
    f = _pd_funnel(s, 0.0)
    rng = np.random.default_rng(5)
    lo = rng.uniform(-1, 1, (6, 4)) * np.array([1, 1, 0.5, 0.5])
    hi = lo + 0.05
    whole = _MeanValueRun.start(lo, hi)
    part = _MeanValueRun.start(lo, hi)
    whole.advance(f, n)
    part.advance(f, n // 2)
    part = part.take(np.array([1, 3, 4]))
    part.advance(f, n - n // 2)
    for a, b in zip(whole.take(np.array([1, 3, 4])).image(s.dt), part.image(s.dt)):
        np.testing.assert_array_equal(a, b)
