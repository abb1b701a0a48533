"""One row a scenario from its verify.json and audit.json: what the README's and
benchmarks/verify.md's verification tables quote.

    python benchmarks/verify_summary.py SCENARIO [SCENARIO ...]

Reads data/<scenario>/verify.json and audit.json (the `verify@` and `audit@` stages of a
`dvc repro`) and prints a markdown table: nodes proved for the run (certificate and step
bound within the executor's budget) against nodes certified, the proved step bound (median,
max) beside the budget, edges, queries, last hops into the goal's ball, the audit's reached
queries and collisions, and the CPU seconds a node."""

from __future__ import annotations

import json
import sys

import numpy as np

from lyapgraph.kit import paths


def main(scenarios: list[str]) -> int:
    print("| scenario | nodes proved / certified / all | step bound, median (max) / budget | "
          "edges proved | queries proved | last hops into the goal's ball | audit: queries "
          "reached, collisions | CPU s a node, median / max |")
    print("|---|---|---|---|---|---|---|---|")
    for s in scenarios:
        v = json.loads(paths.data(s, "verify.json").read_text())
        a = json.loads(paths.data(s, "audit.json").read_text())["summary"]
        sm = v["summary"]
        steps = [n["steps"] for n in v["nodes"] if n["steps"] is not None]
        print(f"| {s} | {sm['nodes_proved']} / {sm['nodes_certified']} / {sm['nodes']} | "
              f"{np.median(steps):.0f} ({max(steps)}) / {sm['max_steps_per_node']} | "
              f"{sm['edges_proved']}/{sm['edges']} | {sm['queries_proved']}/{sm['queries']} | "
              f"{sm['goal_hops_proved']}/{sm['goal_hops']} | {a['queries_reached']}/"
              f"{a['queries']}, {a['collisions']} | {sm['node_seconds_median']:.1f} / "
              f"{sm['node_seconds_max']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
