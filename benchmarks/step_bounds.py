"""The verifier's proved step bound of each node's hop against the slowest simulated start.

    python benchmarks/step_bounds.py SCENARIO [SCENARIO ...] [--params params.yaml]
        [--starts 64] [--out benchmarks/step_bounds.json]

Reads data/<scenario>/controller.json and verify.json (a `dvc repro` build and its
`verify@<scenario>` stage). For every proved node it runs the executor's closed loop
(lyapgraph.planning.execute.simulate, one hop to the node's own rest point) from ``--starts`` points
on the rim of the node's proved ball (radius r_in, just inside; directions evenly spaced in the
plane, spread over the sphere in n dimensions) and records the most Euler
steps any start took to reach the switching ball, beside the proved bound. The bound must
hold (every simulated count at or below it; the script fails otherwise); the ratio says how
tight it is."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from lyapgraph.kit import paths
from lyapgraph.kit.results import load_controller, read_params
from lyapgraph.planning.execute import simulate
from lyapgraph.systems import sphere_directions


def measure(scenario: str, params_file: str, starts: int) -> list[dict]:
    p = read_params(params_file)
    graph = load_controller(paths.data(scenario), p)
    rows = json.loads(paths.data(scenario, "verify.json").read_text())["nodes"]
    directions = sphere_directions(starts, p.system.state_dim)   # evenly spaced, in the plane
    out = []
    for i, (node, row) in enumerate(zip(graph.nodes, rows)):
        if not row["certified"]:
            continue
        worst = 0
        for d in directions:
            x0 = node.equilibrium + row["r_in"] * (1 - 1e-6) * d
            tr = simulate([i], graph.nodes, x0, node.equilibrium, p.system, p.execution,
                          graph.obstacles)
            if not tr.reached:
                raise SystemExit(f"{scenario} node {i}: a start in the proved ball did not "
                                 f"arrive within the budget")
            worst = max(worst, len(tr.t) - 1)
        out.append({"scenario": scenario, "id": i, "r_in": row["r_in"], "bound": row["steps"],
                    "simulated_max": worst, "ratio": row["steps"] / max(worst, 1)})
        if worst > row["steps"]:
            raise SystemExit(f"{scenario} node {i}: {worst} simulated steps exceed the proved "
                             f"bound {row['steps']}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenarios", nargs="+")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--starts", type=int, default=64)
    ap.add_argument("--out", default="benchmarks/step_bounds.json")
    a = ap.parse_args()
    rows = [r for s in a.scenarios for r in measure(s, a.params, a.starts)]
    print("| scenario | nodes | bound, median (max) | slowest simulated start, median (max) "
          "| bound / simulated, median (min-max) |")
    print("|---|---|---|---|---|")
    for s in a.scenarios:
        rs = [r for r in rows if r["scenario"] == s]
        if not rs:
            continue
        b = [r["bound"] for r in rs]
        w = [r["simulated_max"] for r in rs]
        q = [r["ratio"] for r in rs]
        print(f"| {s} | {len(rs)} | {np.median(b):.0f} ({max(b)}) | {np.median(w):.0f} "
              f"({max(w)}) | {np.median(q):.2f} ({min(q):.2f}-{max(q):.2f}) |")
    with open(a.out, "w") as fh:
        json.dump({"starts": a.starts, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
