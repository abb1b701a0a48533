"""The density sweep: the stand-in planner runs against the real one, its grid and its fit."""

import dataclasses

import numpy as np
import pytest

from lyapgraph.planning.sweep import capped_build, paper_fit, settings, summarize, sweep
from lyapgraph.core.params import Obstacle
from lyapgraph.planning.planner import grow, plan

from conftest import SYSTEM, fake_node


def test_capped_build_equals_the_planner_with_analytic_nodes(params):
    """The same draws with analytic nodes at the cap (a real controller and V, equilibrium at
    the center) give the same graph as the stand-in nodes."""
    sc = params.scenarios["tpc_obstacle"]
    pl = dataclasses.replace(params.planner, rho=1.5)
    row = capped_build(sc, params.system, pl, 2.4, seed=7)
    g = grow(sc, params.system, "ball", pl, lambda cs: [fake_node(c, 2.4) for c in cs],
             np.random.default_rng(7))
    assert row["nodes"] == len(g.nodes) and not row["failed"]
    q = sc.queries[0]
    assert row["path_nodes"] == len(plan(g, q.starts[0], q.goal))
    assert row["draws"] == g.info["draws"]


def test_bigger_balls_and_spacing_need_fewer_nodes(params):
    sc = params.scenarios["gpc"]
    small = [capped_build(sc, SYSTEM, dataclasses.replace(params.planner, rho=1.1), 2.0, s)["nodes"]
             for s in (1, 2, 3)]
    big = [capped_build(sc, SYSTEM, dataclasses.replace(params.planner, rho=1.8), 2.9, s)["nodes"]
           for s in (1, 2, 3)]
    assert max(big) < min(small)


def test_settings_keep_the_paper_inequality(params):
    cfg = dataclasses.replace(params.sweep, eta_ub=(2.0, 2.9), rho_step=0.1)
    grid = settings(cfg)
    assert all(eta / 2 < rho < eta for eta, rho in grid)
    assert [r for e, r in grid if e == 2.0] == pytest.approx([1.1 + 0.1 * k for k in range(9)])
    assert min(r for e, r in grid if e == 2.9) == pytest.approx(1.5)


def test_sweep_rims_only_where_they_matter(tiny):
    sc = tiny.scenarios["tpc"]
    ob = dataclasses.replace(tiny.scenarios["gpc"], name="gob",
                             obstacles=(Obstacle((0.5, 0.5), 0.2, 1.2),))
    rows = sweep([sc, ob], tiny.system, tiny.planner,
                 dataclasses.replace(tiny.sweep, eta_ub=(1.0,), seeds=1))
    assert {r["rim"] for r in rows if r["scenario"] == "tpc"} == {0.0}
    assert {r["rim"] for r in rows if r["scenario"] == "gob"} == set(tiny.sweep.rim)


def test_paper_fit_ranks_the_settings_that_hold_the_paper():
    def row(s, eta, rho, rim, lo, mean, hi):
        return {"scenario": s, "eta_ub": eta, "rho": rho, "rim": rim, "nodes_min": lo,
                "nodes_mean": mean, "nodes_max": hi}
    summary = [row("a", 2.0, 1.1, 0.0, 30, 34, 40), row("b", 2.0, 1.1, 0.0, 50, 55, 60),
               row("b", 2.0, 1.1, 0.5, 35, 38, 41),
               row("a", 2.0, 1.5, 0.0, 20, 24, 28), row("b", 2.0, 1.5, 0.0, 30, 36, 39)]
    fit = paper_fit(summary, {"a": 23, "b": 37})
    assert [(f["rho"], f["rim"], f["inside"]) for f in fit] == [
        (1.5, 0.0, True), (1.1, 0.5, False), (1.1, 0.0, False)]
    assert fit[0]["gap"] == pytest.approx((1 / 23 + 1 / 37) / 2)
    assert fit[1]["inside_by"] == {"a": False, "b": True}


def test_summarize_skips_failed_builds():
    rows = [{"scenario": "a", "eta_ub": 2.0, "rho": 1.1, "rim": 0.0, "seed": s,
             "nodes": n, "path_nodes": p, "failed": n is None, "queries_planned": q}
            for s, n, p, q in ((1, 10, 4.0, 1.0), (2, None, None, 0.0), (3, 14, 6.0, 0.5))]
    (s,) = summarize(rows)
    assert (s["nodes_mean"], s["nodes_min"], s["nodes_max"], s["failed"]) == (12, 10, 14, 1)
    assert s["path_mean"] == 5.0 and s["unplanned"] == 1


def test_an_island_goal_is_bridged_in_every_region(params):
    """The default gpc_obstacle draw at the sweep's first setting (eta_ub 2.3, rho 1.3, rim
    0.25) leaves the goal [4, 4] on an island that the core does not reach unless it is
    bridged; with bridging every query plans."""
    sc = params.scenarios["gpc_obstacle"]
    pl = dataclasses.replace(params.planner, rho=1.3, coverage_rim=0.25)
    bridged = capped_build(sc, params.system, pl, 2.3, seed=4)
    assert bridged["queries_planned"] == 1.0 and bridged["bridge_syntheses"] > 0
    alone = capped_build(sc, params.system, dataclasses.replace(pl, bridge_nodes=0),
                         2.3, seed=4)
    assert alone["queries_planned"] < 1.0 and alone["bridge_syntheses"] == 0
