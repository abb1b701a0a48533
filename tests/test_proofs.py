"""Proofs bound to what they prove and to the run: the sound pad of every sum, the proved
step bound of a hop against an analytic loop and against simulation, the executor's budget,
the goal's own ball, and stored proofs keyed by the bytes of the nets they prove."""

import json
import math
import shutil
from fractions import Fraction

import numpy as np
import pytest
import torch

from lyapgraph.checks import verify as V
from lyapgraph.checks.verify import rounding
from lyapgraph.core.store import StoreError
from lyapgraph.kit.results import load_controller, read_params

from conftest import ROOT, TINY
from test_cli import run
from test_verify import CFG, cfg, l1_funnel

FIXTURE = ROOT / "tests" / "fixtures" / "tpc"


# ------------------------------------------------------------------------------ padding

def test_the_pad_of_a_sum_is_an_upper_bound_for_every_sign_and_size():
    """_dot's upper bound of g . F against the exact rational value, on terms whose signs
    are mixed and whose sizes span 24 decades (cancellation included)."""
    rng = np.random.default_rng(0)
    n, k = 400, 5
    mag = lambda: 10.0 ** rng.uniform(-12, 12, (n, k))   # noqa: E731
    sign = lambda: rng.choice([-1.0, 1.0], (n, k))        # noqa: E731
    gl, fl = sign() * mag(), sign() * mag()
    gh, fh = gl + mag() * rng.uniform(0, 1, (n, k)), fl + mag() * rng.uniform(0, 1, (n, k))
    gh[: n // 4], fh[: n // 4] = gl[: n // 4], fl[: n // 4]         # degenerate intervals
    gl[n // 2:, 1] = -gl[n // 2:, 0] * fl[n // 2:, 0] / fl[n // 2:, 1]   # near-cancellation
    gh[n // 2:, 1] = gl[n // 2:, 1]
    gh[n // 2:, 0], fh[n // 2:, :2] = gl[n // 2:, 0], fl[n // 2:, :2]
    up = V.dot_up(gl, gh, fl, fh)
    for i in range(n):
        exact = sum(max(Fraction(a) * Fraction(b) for a in (gl[i, j], gh[i, j])
                        for b in (fl[i, j], fh[i, j])) for j in range(k))
        assert Fraction(up[i]) >= exact, i


def test_a_negative_sum_is_padded_upward():
    """The finding: s (1 + PAD) + PAD moved an exact -6 to -6.000000005, below it."""
    assert -6.0 * (1 + V.PAD) + V.PAD < -6.0                  # the old pad, unsound
    assert rounding.up(np.array([-6.0]), np.array([6.0]))[0] > -6.0
    g, F = np.array([[-2.0, 1e-300]]), np.array([[3.0, -1e-300]])
    assert V.dot_up(g, g, F, F)[0] >= -6.0


# ------------------------------------------------------------------------ step bounds

def _steps_to_leave(q, x, level):
    """Euler steps of the closed loop from each x until W < level (float64)."""
    steps = np.zeros(len(x), dtype=int)
    live = np.ones(len(x), dtype=bool)
    for k in range(100_000):
        w, _ = q.at(x)
        live &= w >= level
        if not live.any():
            return steps
        steps[live] += 1
        x = np.where(live[:, None], x + q.system.dt * V.closed_loop(q.loop, x), x)
    raise AssertionError("no convergence")


def test_the_step_bound_of_a_linear_loop_holds_and_is_tight():
    """F = -2x (saturating at |x_i| = 0.25) and W = |x|^2 / 4: the bound holds for the
    slowest start on the rim of the proved ellipse and lies within x2 of it."""
    f = l1_funnel()
    q = V.quadratic_of(f, np.array([0.003, -0.002]))
    pr = V.prove_quadratic(q, np.zeros(2), 0.01, 2.0, (), CFG)
    assert pr.proved and math.isfinite(pr.steps)
    th = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    rim = math.sqrt(pr.zc * 4) * (1 - 1e-9) * np.stack([np.cos(th), np.sin(th)], 1)
    worst = int(_steps_to_leave(q, rim, pr.zc0).max())
    assert worst <= pr.steps <= 2 * worst, (worst, pr.steps)


def test_tightening_only_lowers_the_step_bound():
    f = l1_funnel()
    q = V.quadratic_of(f, np.array([0.003, -0.002]))
    loose = V.prove_quadratic(q, np.zeros(2), 0.01, 2.0, (), cfg(step_boxes=0))
    tight = V.prove_quadratic(q, np.zeros(2), 0.01, 2.0, (), cfg(step_boxes=4000))
    assert tight.steps <= loose.steps and loose.zc == tight.zc


@pytest.fixture(scope="module")
def fixture_node():
    p = read_params(TINY)
    g = load_controller(FIXTURE, p)
    return p, g, g.nodes[0]


def test_every_leafs_step_bound_encloses_sampled_steps(fixture_node):
    """The decrease leaves' bound on z(x + dt F(x)) - z(x) against the float64 step at
    sampled points of each leaf, corners included."""
    p, g, node = fixture_node
    f = V.node_funnel(node, p.system)
    _, zu = f.bounds((f.eq - 0.05)[None], (f.eq + 0.05)[None])
    pr = V.prove_top(f, float(zu[0]), 1.5 * node.radius, (), p.verify, keep_leaves=True,
                     measure=False, count_steps=False)
    lo, hi, kind, _, _, step = pr.leaves
    dec = np.flatnonzero(kind == V.DECREASE)
    rng = np.random.default_rng(1)
    pick = rng.choice(dec, min(400, len(dec)), replace=False)
    t = rng.uniform(0, 1, (len(pick), 12, 2))
    t[:, :4] = [[0, 0], [0, 1], [1, 0], [1, 1]]
    x = (lo[pick, None] + t * (hi - lo)[pick, None]).reshape(-1, 2)
    z0, _ = V.z_and_grad(f, x)
    z1, _ = V.z_and_grad(f, x + p.system.dt * V.closed_loop(f, x))
    assert np.all(z1 - z0 <= np.repeat(step[pick], 12))


def test_the_audit_rolls_out_from_the_proved_ellipse_and_finds_a_planted_one(verified,
                                                                            fixture_node):
    """The audit's draws fill the ellipse uniformly (a quarter inside its half-size copy in
    two dimensions); from each node's proved ellipse every rollout stays in it and converges
    within the executor's budget a hop (the audit's own 800 steps are too few from its rim),
    and an ellipse planted beside the rest point (which holds no equilibrium, so every run
    leaves it) fails every rollout; the ball's and sublevel's rows do not change."""
    import dataclasses
    from lyapgraph.checks.audit import audit_node, sample_ellipsoid
    from lyapgraph.kit.workflows import trusted_of
    p, g, _ = fixture_node
    v = json.loads((verified / "verify.json").read_text())
    cfg = dataclasses.replace(p.audit, rollouts=200)
    for i, row in enumerate(v["nodes"]):
        e = trusted_of(row, "ellipsoid").ellipsoid
        x = sample_ellipsoid(np.random.default_rng(0), e, 4000)
        d = x - e.center
        w = np.einsum("mi,ij,mj->m", d, e.P, d) / e.level
        assert w.max() < 1 and abs(np.mean(w < 0.25) - 0.25) < 0.03
        rng = lambda: np.random.default_rng([7, i])             # noqa: E731
        plain = audit_node(g.nodes[i], row["r_in"], p.system, cfg, rng())
        hop = p.execution.max_steps_per_node
        out = audit_node(g.nodes[i], row["r_in"], p.system, cfg, rng(), e, hop)
        assert out["ellipsoid_pass"] == 1.0 and out["ellipsoid_samples"] == 200
        assert {k: out[k] for k in plain} == plain
        axis = np.linalg.eigh(e.P)[1][:, 0] * math.sqrt(e.level / np.linalg.eigvalsh(e.P)[0])
        planted = dataclasses.replace(e, center=e.center + 0.6 * axis, level=e.level * 0.09)
        assert audit_node(g.nodes[i], row["r_in"], p.system, cfg, rng(), planted,
                          hop)["ellipsoid_pass"] == 0.0


def _verified_fixture(tmp_path, trust):
    """The gpc fixture copied into ``tmp_path`` -> (folder, its graph as built, the tiny
    params with a verified region under ``trust``)."""
    import dataclasses
    p = read_params(TINY)
    p = dataclasses.replace(p, planner=dataclasses.replace(p.planner, region="verified"),
                            verify=dataclasses.replace(p.verify, trust=trust))
    d = tmp_path / "gpc"
    shutil.copytree(ROOT / "tests" / "fixtures" / "gpc", d)
    return d, load_controller(d, read_params(TINY)), p


def _ellipse_graph(tmp_path):
    """The gpc fixture as a verified graph whose node 0 trusts a proved ellipse, long along
    x2, that holds node 2's switching ball (an edge no ball gives), saved beside its nodes;
    -> (folder, graph, the params that load it)."""
    import dataclasses
    from lyapgraph.kit.results import save_controller
    from lyapgraph.planning.planner import Ellipsoid
    d, g, p = _verified_fixture(tmp_path, "ellipsoid")
    eq0 = g.equilibria[0]
    e = Ellipsoid(eq0, np.diag([1 / 0.6 ** 2, 1 / 4.6 ** 2]), 1.0)
    v = dataclasses.replace(g, region="verified", proved=[1.0] * len(g.nodes),
                            ellipsoids=[e] + [None] * (len(g.nodes) - 1),
                            handover=p.execution.switch_tol)
    save_controller(v, d)
    return d, v, p


def test_a_controller_keeps_its_trusted_ellipses_and_refuses_forged_ones(tmp_path):
    d, v, p = _ellipse_graph(tmp_path)
    assert (2, 0) in v.edges()
    back = load_controller(d, p)
    assert back.edges() == v.edges() and back.ellipsoids[1:] == [None] * 4
    e, b = v.ellipsoids[0], back.ellipsoids[0]
    assert np.array_equal(e.P, b.P) and np.array_equal(e.center, b.center) \
        and e.level == b.level
    import dataclasses
    ball = dataclasses.replace(p, verify=dataclasses.replace(p.verify, trust="ball"))
    with pytest.raises(StoreError, match=r"nodes\[0\].trusted_ellipsoid.*verify.trust"):
        load_controller(d, ball)
    raw = json.loads((d / "controller.json").read_text())

    def forged(edit, match):
        bad = json.loads(json.dumps(raw))
        edit(bad["nodes"][0]["trusted_ellipsoid"])
        (d / "controller.json").write_text(json.dumps(bad))
        with pytest.raises(StoreError, match=match):
            load_controller(d, p)
    forged(lambda t: t["P"][0].__setitem__(1, 0.5), "symmetric positive definite")
    forged(lambda t: t["P"][0].__setitem__(0, -1.0), "symmetric positive definite")
    forged(lambda t: t.__setitem__("level", 0), "level must be a positive number")
    forged(lambda t: t.__setitem__("center", [9.0, 0.0]), "center must be a point")
    forged(lambda t: t["P"][1].__setitem__(1, 1.0), "edges do not match")   # shrunk: no edge


def test_a_controller_of_proved_hops_keeps_them_and_refuses_forged_ones(tmp_path):
    """A verified graph under trust 'reach' saves every pair its balls admit with its proof's
    outcome (``hops``) and loads back the same edges without a prover; a refused hop is no
    edge, and hops under other params, on missing nodes or out of form are refused."""
    import dataclasses
    from lyapgraph.kit.results import save_controller
    d, g, p = _verified_fixture(tmp_path, "reach")
    radii = [float(r) for r in g.radii]
    v = dataclasses.replace(g, region="verified", proved=radii,
                            ellipsoids=[None] * len(g.nodes), handover=p.execution.switch_tol)
    admitted = v.edges()                       # the balls' pairs with the switching ball
    i0 = max({i for _, i in admitted}, key=[i for _, i in admitted].count)
    v = dataclasses.replace(v, hops={}, hop_prover=lambda gr, ps: [i != i0 for _, i in ps])
    edges = v.edges()
    assert edges and set(edges) < set(admitted) and all(i != i0 for _, i in edges)
    assert any(not ok for ok in v.hops.values())
    save_controller(v, d)
    back = load_controller(d, p)
    assert back.hops == v.hops and back.edges() == edges and back.hop_prover is None
    raw = json.loads((d / "controller.json").read_text())

    def forged(edit, match, params=p):
        bad = json.loads(json.dumps(raw))
        edit(bad)
        (d / "controller.json").write_text(json.dumps(bad))
        with pytest.raises(StoreError, match=match):
            load_controller(d, params)
    forged(lambda c: c["hops"].__setitem__(0, [0, 99, True]), "hops.0. must be")
    forged(lambda c: c["hops"].__setitem__(0, [0, 1, "yes"]), "hops.0. must be")
    forged(lambda c: c.pop("hops"), "hops must be a list")
    forged(lambda c: [h.__setitem__(2, True) for h in c["hops"]], "edges do not match")
    ellipsoid = dataclasses.replace(p, verify=dataclasses.replace(p.verify, trust="ellipsoid"))
    forged(lambda c: None, "hops are kept only by", ellipsoid)


def test_the_hop_prover_reports_its_node_proofs_and_hops_as_they_go(tmp_path):
    """A verified build's hop prover (trust 'reach') reports the target nodes' proofs and
    then the hops, each count rising to its total, and proves the same as without a report."""
    import dataclasses
    from lyapgraph.kit.workflows import hop_prover
    d, g, p = _verified_fixture(tmp_path, "reach")
    p = dataclasses.replace(p, verify=dataclasses.replace(p.verify, workers=1, reach_boxes=200))
    pairs = [(g.nodes[j], i) for j, i in g.edges()[:3]]
    seen = []
    found = hop_prover(p, tmp_path / "proofs", lambda *a: seen.append(a))(g, pairs)
    assert found == hop_prover(p, tmp_path / "proofs")(g, pairs)
    targets = len({i for _, i in pairs})
    for what, total in (("nodes", targets), ("hops", len(pairs))):
        done = [k for w, k, n in seen if w == what and n == total]
        assert done and done == sorted(done) and done[-1] == total, (what, seen)
    assert [w for w, _, _ in seen] == sorted((w for w, _, _ in seen), reverse=True)


# ------------------------------------------------------------- verify, budgets, digests

@pytest.fixture(scope="module")
def verified(tmp_path_factory):
    """The tpc fixture verified once (tiny params: budget 5000 steps a hop)."""
    d = tmp_path_factory.mktemp("verified") / "tpc"
    shutil.copytree(FIXTURE, d)
    assert run("verify", d, "--params", TINY) == 0
    return d


def _copy(verified, tmp_path):
    d = tmp_path / "tpc"
    shutil.copytree(verified, d)
    return d


def _verify(d):
    assert run("verify", d, "--params", TINY) == 0
    return json.loads((d / "verify.json").read_text())


def test_a_hop_is_proved_only_when_its_step_bound_fits_the_budget(verified, tmp_path):
    v = json.loads((verified / "verify.json").read_text())
    assert v["summary"]["nodes_proved"] == v["summary"]["nodes"] == 3
    assert v["summary"]["queries_proved"] == 1
    bound = max(n["steps"] for n in v["nodes"])
    assert 0 < bound < 5000
    # the same proofs at a budget below the bound: no node, edge or query proved
    low = tmp_path / "low.yaml"
    low.write_text(TINY.read_text().replace("max_steps_per_node: 5000",
                                            f"max_steps_per_node: {bound // 2}"))
    d = _copy(verified, tmp_path)
    assert run("verify", d, "--params", low) == 0
    w = json.loads((d / "verify.json").read_text())
    assert w["summary"]["proved_now"] == 0          # the proofs hold; the budget does not
    slow = [n for n in w["nodes"] if n["steps"] >= bound // 2]
    assert slow and not any(n["proved"] for n in slow)
    assert all(n["certified"] for n in w["nodes"]) and w["summary"]["queries_proved"] == 0


def test_an_execution_from_the_proved_set_ends_within_the_bound(verified, fixture_node):
    from lyapgraph.planning.execute import simulate
    p, g, _ = fixture_node
    v = json.loads((verified / "verify.json").read_text())
    rng = np.random.default_rng(2)
    for i, row in enumerate(v["nodes"]):
        node = g.nodes[i]
        th = rng.uniform(0, 2 * np.pi, 24)
        r = row["r_in"] * (1 - 1e-6) * np.sqrt(rng.uniform(0.6, 1, 24))
        for a, s in zip(th, r):
            x0 = node.equilibrium + s * np.array([np.cos(a), np.sin(a)])
            tr = simulate([i], g.nodes, x0, node.equilibrium, p.system, p.execution)
            assert tr.reached and len(tr.t) - 1 <= row["steps"], (i, len(tr.t), row["steps"])


def test_an_execution_from_the_proved_ellipse_ends_within_the_bound(verified, fixture_node):
    """What ``verify.trust: ellipsoid`` trusts: from states drawn in each node's proved
    ellipse E_g (most of them outside its proved ball), the node's own run ends in its
    switching ball within the node's step bound."""
    from lyapgraph.kit.workflows import trusted_of
    from lyapgraph.planning.execute import simulate
    p, g, _ = fixture_node
    v = json.loads((verified / "verify.json").read_text())
    rng = np.random.default_rng(3)
    beyond = 0
    for i, row in enumerate(v["nodes"]):
        node, e = g.nodes[i], trusted_of(row, "ellipsoid").ellipsoid
        L = np.linalg.cholesky(e.P)                  # P = L L'; x = c + sqrt(g) L'^-1 u
        u = rng.normal(size=(24, 2))
        u *= (np.sqrt(rng.uniform(0.5, 1, 24)) * (1 - 1e-6) / np.linalg.norm(u, axis=1))[:, None]
        xs = e.center + math.sqrt(e.level) * np.linalg.solve(L.T, u.T).T
        assert e.holds(xs).all()
        beyond += int(np.sum(np.linalg.norm(xs - node.equilibrium, axis=1) >= row["r_in"]))
        for x0 in xs:
            tr = simulate([i], g.nodes, x0, node.equilibrium, p.system, p.execution)
            assert tr.reached and len(tr.t) - 1 <= row["steps"], (i, len(tr.t), row["steps"])
    assert beyond > 0


def _edit_actor(d, k):
    path = d / "nodes" / k / "actor.pt"
    sd = torch.load(path, weights_only=True)
    last = [n for n in sd if n.endswith("weight")][-1]
    sd[last] = -sd[last]
    torch.save(sd, path)


def _edit_lyapunov(d, k):
    path = d / "nodes" / k / "lyapunov.pt"
    sd = torch.load(path, weights_only=True)
    first = [n for n in sd if n.endswith("bias")][0]
    sd[first] = sd[first] + 1e-3
    torch.save(sd, path)


def _edit_equilibrium(d, k):
    path = d / "nodes" / k / "node.json"
    meta = json.loads(path.read_text())
    meta["equilibrium"][0] += 2e-3
    path.write_text(json.dumps(meta))


@pytest.mark.parametrize("edit", [_edit_actor, _edit_lyapunov, _edit_equilibrium])
def test_an_edited_node_is_proved_anew_not_reused(verified, tmp_path, edit):
    """The finding: node 0's output layer negated, its stored proof was still reported
    (3/3 nodes, the query proved), and executing the query left the box."""
    d = _copy(verified, tmp_path)
    before = json.loads((d / "verify.json").read_text())
    k = json.loads((d / "controller.json").read_text())["nodes"][0]["key"]
    edit(d, k)
    after = _verify(d)
    assert after["summary"]["proved_now"] == 1
    assert after["nodes"][0]["key"] != before["nodes"][0]["key"]
    assert [n["key"] for n in after["nodes"][1:]] == [n["key"] for n in before["nodes"][1:]]
    if edit is _edit_actor:      # pushing outward: nothing of node 0 can be proved
        assert not after["nodes"][0]["proved"] and after["summary"]["queries_proved"] == 0


def test_forged_stored_proofs_are_refused_and_proved_anew(verified, tmp_path):
    from lyapgraph.core.store import ProofWarning
    d = _copy(verified, tmp_path)
    files = sorted((d / "proofs").glob("*.json"))
    assert len(files) == 3
    for f in files:
        row = json.loads(f.read_text())
        row.update(proved=True, r_in=400)
        f.write_text(json.dumps(row))
    with pytest.warns(ProofWarning, match="not a valid proof") as seen:
        v = _verify(d)
    assert v["summary"]["proved_now"] == 3 and v["summary"]["r_in_median"] < 5
    assert len([w for w in seen if "r_in must be" in str(w.message)]) == 3
    # a valid proof stored under another node's key is refused as well
    a, b = sorted((d / "proofs").glob("*.json"))[:2]
    shutil.copy(a, b)
    with pytest.warns(ProofWarning, match="holds the proof of key"):
        v = _verify(d)
    assert v["summary"]["proved_now"] == 1


# ------------------------------------------------------------------------ the goal's ball

def test_the_last_hop_into_the_goals_ball_is_proved_or_refused():
    f = l1_funnel()
    q = V.quadratic_of(f, np.array([0.003, -0.002]))
    tiny = read_params(TINY).verify
    pr = V.prove_quadratic(q, np.zeros(2), 0.01, 1.0, (), tiny)      # as the node's proof
    row = {"proved": True, "linked": False, "neural": {"steps": None},
           "quadratic": {"P": q.P.tolist(), "center": q.eq.tolist(), "g": pr.zc}}
    near = V.prove_goal_hop(f, row, (0.004, 0.0), 0.01, 1.0, (), tiny)
    assert near["proved"] and near["steps"] >= pr.steps          # a smaller ball: later
    far = V.prove_goal_hop(f, row, (0.02, 0.0), 0.01, 1.0, (), tiny)
    assert not far["proved"] and "outside the goal's ball" in far["reason"]


def test_the_last_hop_is_tried_in_the_regions_the_nodes_proof_grows_through(monkeypatch):
    """The node's top level is found in one of the regions D its quadratic proof grows
    through; the last hop is tried in those, smallest first, and stops at the first that
    proves it (a D of another size lays another grid of boxes, and a box at the box's edge
    its grid decided can stay undecided: the pendulum's goal node at u_max 6 did)."""
    from lyapgraph.checks.verify import proofs as P
    from lyapgraph.checks.verify.bnb import refused
    assert P.quadratic_reaches(0.01, 1.5) == [0.04, 0.08, 0.16, 0.32, 0.64, 1.28, 1.5]
    assert P.quadratic_reaches(0.5, 1.5) == [1.5]
    f = l1_funnel()
    q = V.quadratic_of(f, np.array([0.003, -0.002]))
    tiny = read_params(TINY).verify
    pr = V.prove_quadratic(q, np.zeros(2), 0.01, 1.0, (), tiny)
    row = {"proved": True, "linked": False, "neural": {"steps": None},
           "quadratic": {"P": q.P.tolist(), "center": q.eq.tolist(), "g": pr.zc}}
    tried, real = [], P.prove_band

    def spy(refuse: float):
        def band(*args, **kw):
            tried.append(args[3])
            return refused(0.0, 0.0, 0, "no") if args[3] >= refuse else real(*args, **kw)
        return band
    reaches = P.quadratic_reaches(0.01, tiny.region_factor * 1.0)
    g0 = V.quadratic_terminal(q, np.array([0.004, 0.0]), 0.01)
    k = next(i for i, r in enumerate(reaches)
             if real(q, pr.zc, g0, r, (), tiny, measure=False).proved)
    assert k < len(reaches) - 1             # a region smaller than the whole one holds it
    monkeypatch.setattr(P, "prove_band", spy(math.inf))
    assert V.prove_goal_hop(f, row, (0.004, 0.0), 0.01, 1.0, (), tiny)["proved"]
    assert tried == reaches[:k + 1]         # smallest first, up to the first that proves
    tried.clear()                           # the whole region failing does not matter
    monkeypatch.setattr(P, "prove_band", spy(reaches[-1]))
    assert V.prove_goal_hop(f, row, (0.004, 0.0), 0.01, 1.0, (), tiny)["proved"]
    tried.clear()                           # every region failing: refused, all tried
    monkeypatch.setattr(P, "prove_band", spy(0.0))
    hop = V.prove_goal_hop(f, row, (0.004, 0.0), 0.01, 1.0, (), tiny)
    assert not hop["proved"] and tried == reaches


def test_a_verified_query_proves_its_last_hop(verified):
    v = json.loads((verified / "verify.json").read_text())
    (q,) = v["queries"]
    assert q["proved"] and q["last_hop"]["proved"] and q["last_hop"]["into"] == "goal"
    assert v["summary"]["goal_hops_proved"] == v["summary"]["goal_hops"] == 1


def test_a_verified_graph_trusts_its_cells_and_its_controller_keeps_them(tmp_path):
    """A verified graph whose node 0 trusts a proved cell set holding node 2's switching ball
    (far outside its ball) gains that edge, its controller.json round-trips the cells, a
    params file without trust: cells refuses them, and a forged mask is refused."""
    import dataclasses
    from lyapgraph.checks.verify.cells import CellSet
    from lyapgraph.kit.results import save_controller
    p = read_params(TINY)
    p = dataclasses.replace(p, planner=dataclasses.replace(p.planner, region="verified"),
                            verify=dataclasses.replace(p.verify, trust="cells"))
    d = tmp_path / "gpc"
    shutil.copytree(ROOT / "tests" / "fixtures" / "gpc", d)
    g = load_controller(d, read_params(TINY))
    s = p.system
    shape = (50, 50)
    lo, hi = CellSet(s.lo, s.hi, shape, np.zeros(2500, bool)).boxes()
    eq2 = g.equilibria[2]
    near = np.all((hi > eq2 - 0.3) & (lo < eq2 + 0.3), axis=1) \
        | np.all((hi > g.equilibria[0] - 0.3) & (lo < g.equilibria[0] + 0.3), axis=1)
    cells = CellSet(s.lo, s.hi, shape, near)
    plain = dataclasses.replace(g, region="verified", proved=[1e-3] * len(g.nodes),
                                ellipsoids=[], handover=p.execution.switch_tol)
    v = dataclasses.replace(plain, cells=[cells] + [None] * (len(g.nodes) - 1))
    assert (2, 0) in v.edges() and (2, 0) not in plain.edges()
    assert list(v.containing(eq2 + 0.2)) == [0]
    save_controller(v, d)
    back = load_controller(d, p)
    assert back.edges() == v.edges() and back.cells[1:] == [None] * (len(g.nodes) - 1)
    assert np.array_equal(back.cells[0].mask, cells.mask)
    ball = dataclasses.replace(p, verify=dataclasses.replace(p.verify, trust="ball"))
    with pytest.raises(StoreError, match=r"nodes\[0\].trusted_cells.*verify.trust"):
        load_controller(d, ball)
    raw = json.loads((d / "controller.json").read_text())
    raw["nodes"][0]["trusted_cells"]["shape"] = [50, 49]
    (d / "controller.json").write_text(json.dumps(raw))
    with pytest.raises(StoreError, match="trusted_cells"):
        load_controller(d, p)


def test_a_controller_built_trusting_cells_keeps_its_ellipses(tmp_path):
    """Under trust: cells a node trusts its proved ellipse too, so a verified controller
    that holds one loads."""
    import dataclasses
    d, v, p = _ellipse_graph(tmp_path)
    cells = dataclasses.replace(p, verify=dataclasses.replace(p.verify, trust="cells"))
    back = load_controller(d, cells)
    assert back.edges() == v.edges() and back.ellipsoids[0] is not None
