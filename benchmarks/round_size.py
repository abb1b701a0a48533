"""Round size: node counts, wasted syntheses and build time against the planner's round size.

    python benchmarks/round_size.py [--scenarios tpc gpc] [--sizes 2 4 8 16]
                                    [--baseline] [--workers N] [--strict]
                                    [--cache data/rounds] [--json FILE]

Each (scenario, round size) is a build with the default params except planner.tree_batch and
graph_batch, from an empty node cache of its own (so every wall time is a cold build's), on
the default executor. ``--baseline`` adds the previous default beside them: ``update: fused``
(one node per process) with rounds of 2. Per build: accepted nodes, syntheses, wasted
syntheses (synthesized but not in the graph: rejected, or dropped when a tree reached its
start mid-round), path nodes, rounds, coverage, wall seconds and wall seconds per accepted
node. ``--workers`` overrides executor.workers (how a build scales); ``--strict`` runs the
paper-strict profile (1e6 PPO steps a node, one Lyapunov fit). The JSON keeps every row; the
table goes to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

from lyapgraph.kit import paths
from lyapgraph.kit.results import read_params
from lyapgraph.kit.workflows import build


def row(p, scenario: str, size: int, cache: Path, label: str) -> dict:
    q = dataclasses.replace(p, planner=dataclasses.replace(
        p.planner, tree_batch=size, graph_batch=size))
    shutil.rmtree(cache, ignore_errors=True)
    rounds = []
    t0 = time.perf_counter()
    b = build(q, scenario, cache, on_round=lambda g: rounds.append(len(g.nodes)))
    wall = time.perf_counter() - t0
    m = b.metrics
    # every synthesis of this build (the cache started empty): the graph's goal nodes too
    synthesized = b.graph.info["computed_nodes"]
    return {"scenario": scenario, "setup": label, "round_size": size,
            "strict": not q.node.ppo.early_stop,
            "update": q.node.ppo.update, "workers": q.executor.workers,
            "nodes": m["nodes"], "synthesized": synthesized,
            "wasted": synthesized - m["nodes"], "rejected": m["rejected"],
            "path_nodes": max(x["path_nodes"] for x in m["queries"]),
            "all_reached": m["all_reached"], "rounds": len(rounds),
            "coverage": m["coverage"], "wall_s": wall,
            "wall_per_node_s": wall / max(m["nodes"], 1)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--params", default=str(paths.root() / "params.yaml"))
    ap.add_argument("--scenarios", nargs="+", default=["tpc", "gpc"])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16])
    ap.add_argument("--baseline", action="store_true")
    ap.add_argument("--cache", default=str(paths.data("rounds")))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--strict", action="store_true")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    p = read_params(a.params)
    if a.workers:
        p = dataclasses.replace(p, executor=dataclasses.replace(p.executor, workers=a.workers))
    if a.strict:
        p = dataclasses.replace(p, node=dataclasses.replace(
            p.node, ppo=dataclasses.replace(p.node.ppo, early_stop=False),
            lyapunov=dataclasses.replace(p.node.lyapunov, restarts=0)))
    rows = []
    fused = dataclasses.replace(p, node=dataclasses.replace(
        p.node, ppo=dataclasses.replace(p.node.ppo, update="fused")))
    for s in a.scenarios:
        plan = [(p, n, "batched") for n in a.sizes]
        if a.baseline:
            plan.insert(0, (fused, 2, "fused (previous default)"))
        for q, n, label in plan:
            r = row(q, s, n, Path(a.cache) / f"{s}-{label.split()[0]}-{n}", label)
            rows.append(r)
            print(json.dumps(r), flush=True)
            if a.json:
                Path(a.json).write_text(json.dumps(rows, indent=1) + "\n")
    print("\n| scenario | setup | round | nodes | syntheses | wasted | path | rounds | "
          "wall s | s per node |\n|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['setup']} | {r['round_size']} | {r['nodes']} | "
              f"{r['synthesized']} | {r['wasted']} | {r['path_nodes']} | {r['rounds']} | "
              f"{r['wall_s']:.0f} | {r['wall_per_node_s']:.2f} |")


if __name__ == "__main__":
    main()
