"""The studies beside the reproduction: replicates and their spread, the single-policy
baseline's params, and the tables that show them."""

import dataclasses

import pytest

from lyapgraph.report import tables
from lyapgraph.kit.workflows import (REPLICATE_DRAW_STEP, baseline_node_params, replicate, spread)


def test_replicate_moves_only_the_seeds(params):
    assert replicate(params, "gpc", 0) is params
    r = replicate(params, "gpc", 2)
    assert r.seed == params.seed + 2
    assert r.scenarios["gpc"].seed == params.scenarios["gpc"].seed + 2 * REPLICATE_DRAW_STEP
    assert r.scenarios["tpc"] == params.scenarios["tpc"]
    assert (r.node, r.planner, r.system) == (params.node, params.planner, params.system)
    assert replicate(params, "gpc", 1).scenarios["gpc"].seed != r.scenarios["gpc"].seed


def _metrics(nodes, paths, rejected=0):
    return {"nodes": nodes, "queries": [{"path_nodes": k} for k in paths], "rejected": rejected,
            "edges": 3 * nodes, "coverage": 1.0, "reward_start": -15.0, "reward_end": -4.0,
            "goal_error_max": 0.005, "build_seconds": 10.0, "synthesis_seconds": 20.0}


def test_spread_is_mean_and_range_over_the_replicates():
    s = spread([_metrics(20, [4, 6]), _metrics(26, [5]), _metrics(23, [7, 7], rejected=1)])
    assert s["replicates"] == 3
    assert s["nodes"] == {"mean": 23.0, "min": 20.0, "max": 26.0, "values": [20.0, 26.0, 23.0]}
    assert s["path_nodes"]["values"] == [5.0, 5.0, 7.0]
    assert s["rejected"]["max"] == 1.0
    # a node keeps its synthesis seconds through the cache; a build's wall is not the method's
    assert s["synthesis_seconds"]["mean"] == 20.0 and "build_seconds" not in s


def test_spread_table_shows_the_range_beside_the_paper():
    sp = {"replicates": 2, "scenarios": {
        "tpc": spread([_metrics(20, [9]), _metrics(26, [11]), _metrics(23, [10])])}}
    text = tables.spread_table(sp)
    assert "23.0 \\\\\\relax {\\footnotesize [20, 26]}" in text and "over 3 seeds" in text
    row = [ln for ln in text.splitlines() if ln.startswith("Nodes: paper")][0]
    assert "23" in row


def test_baseline_params_change_only_what_the_baseline_needs(params):
    cfg = baseline_node_params(params, 123_456)
    b = params.baseline
    assert cfg.ppo.total_timesteps == 123_456 and cfg.ppo.early_stop == b.early_stop
    assert cfg.env.init_radius == b.init_radius and cfg.env.episode_steps == b.episode_steps
    assert cfg.roa.eta_ub == b.eta_ub and cfg.lyapunov.sample_radius >= b.eta_ub
    same = dataclasses.replace(cfg, env=params.node.env, ppo=params.node.ppo,
                               roa=params.node.roa, lyapunov=params.node.lyapunov)
    assert same == params.node


def test_comparison_table_takes_the_baseline_column(params):
    m = {s: {**_metrics(20, [9]), "strongly_connected": True, "new_goal_seconds": 5.0,
             "queries": [{"path_nodes": 9, "reached": True, "plan_ms": 0.1}]}
         for s in ("tpc", "tpc_obstacle", "gpc", "gpc_obstacle")}
    assert "One policy" not in tables.comparison_table(m)
    b = {"goal": [4, 4], "queries": [{"reached": True}, {"reached": False}],
         "certified_share": 0.25, "proved_share": 0.125, "eta": 2.5, "r_in": 1.75,
         "synthesis_seconds": 300.0,
         "timesteps": 8_000_000, "converged_share": 0.5}
    text = tables.comparison_table(m, b)
    assert "One policy" in text and "1/2 (to [4, 4])" in text
    assert "0.25 ($\\eta$ 2.50; proved $r_{in}$ 1.75)" in text and "50\\% of the box" in text
    with pytest.raises(KeyError):
        tables.comparison_table(m, {"goal": [4, 4]})
