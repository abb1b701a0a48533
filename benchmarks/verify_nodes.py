"""Run the verifier's node prover (lyapgraph.checks.verify.prove_node, without the claim and the
robustness bisection) on every node of built scenarios and print one row a node and a
summary a scenario.

    python benchmarks/verify_nodes.py [SCENARIO ...] [--params params.yaml] [--workers 2]

Reads data/<scenario>/controller.json (a `dvc repro` build); proves for each node the largest
band c0 <= V <= c (S_c inside the box and off the obstacles, V decreasing along the continuous
closed loop and along every Euler step), and reports the proved set's inscribed radius beside
the paper's sampled radius eta and the sampled sublevel ball, the terminal set's outer radius,
the boxes explored and the seconds (one core a node)."""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import time

import numpy as np

from lyapgraph.kit import paths
from lyapgraph.kit.results import load_controller, read_params
from lyapgraph.checks.verify import node_funnel, prove_node


def _one(args):
    import torch
    torch.set_num_threads(1)
    params_file, scenario, i = args
    p = read_params(params_file)
    graph = load_controller(paths.data(scenario), p)
    node = graph.nodes[i]
    cfg = dataclasses.replace(p.verify, robustness_steps=0)     # no disturbance bisection
    t0 = time.process_time()
    pr = prove_node(node_funnel(node, p.system, cfg.delta), node.radius, node.equilibrium,
                    p.execution.switch_tol, graph.obstacles, cfg)
    n, q = pr.neural, pr.quadratic
    return {"scenario": scenario, "id": i, "proved": pr.proved, "r_in": pr.r_in,
            "linked": pr.linked, "neural_proved": n.proved, "zc": n.zc, "zc0": n.zc0,
            "r_in_neural": n.r_in, "r_out0": n.r_out0, "r_in_quadratic": q.r_in,
            "eta": node.radius, "sublevel_radius": node.sublevel_radius,
            "boxes": n.boxes + q.boxes, "seconds": time.process_time() - t0,
            "reason": q.reason, "counterexample": n.counterexample or q.counterexample}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenarios", nargs="*", default=["tpc", "tpc_obstacle", "gpc",
                                                     "gpc_obstacle"])
    ap.add_argument("--params", default=str(paths.root() / "params.yaml"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    p = read_params(a.params)
    tasks = [(a.params, s, i) for s in a.scenarios
             for i in range(len(load_controller(paths.data(s), p).nodes))]
    rows = []
    with cf.ProcessPoolExecutor(a.workers) as pool:
        for r in pool.map(_one, tasks):
            rows.append(r)
            print(f"{r['scenario']:13s} {r['id']:3d} proved {r['proved']!s:5s} r_in "
                  f"{r['r_in']:.3f} (eta {r['eta']:.2f}, sampled sublevel ball "
                  f"{r['sublevel_radius']:.3f}) quadratic {r['r_in_quadratic']:.3f} V "
                  f"{r['r_in_neural']:.3f} linked {r['linked']!s:5s} boxes "
                  f"{r['boxes']:6d} {r['seconds']:5.1f} s {r['reason']}", flush=True)
    print("\n| scenario | nodes | proved | r_in median (min-max) | eta | r_out0 median | "
          "seconds median / max | boxes median |\n|---|---|---|---|---|---|---|---|")
    for s in a.scenarios:
        rs = [r for r in rows if r["scenario"] == s]
        ok = [r for r in rs if r["proved"]]
        rin = np.array([r["r_in"] for r in ok]) if ok else np.zeros(1)
        print(f"| {s} | {len(rs)} | {len(ok)} | {np.median(rin):.3f} ({rin.min():.3f}-"
              f"{rin.max():.3f}) | {np.median([r['eta'] for r in rs]):.2f} | "
              f"{np.median([r['r_out0'] for r in rs if r['neural_proved']] or [np.nan]):.3f} | "
              f"{np.median([r['seconds'] for r in rs]):.1f} / "
              f"{max(r['seconds'] for r in rs):.1f} | "
              f"{np.median([r['boxes'] for r in rs]):.0f} |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
