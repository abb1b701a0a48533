"""Prove node folders one after another on one core, as the verify stage proves each node
(lyapgraph.checks.verify.prove_node with the paper's claim and the disturbance bisection), and
print each proof's CPU seconds and a digest of its row without the seconds: run it with two
commits' sources to compare their cost on the same nodes and check that they prove the same.

    PYTHONPATH=SRC python benchmarks/proof_rows.py --params P NODE_FOLDER ... [--json OUT]

SRC is the src/ folder of the code under test (a second clone or `git worktree` for the
other commit); P the params file the nodes were built with. No obstacles (the nodes' own
proofs; a build's obstacles only cut the proved sets)."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from lyapgraph.checks import verify
from lyapgraph.kit.results import read_params
from lyapgraph.node.cache import load_node


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("nodes", nargs="+", type=Path)
    ap.add_argument("--params", required=True)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    p = read_params(a.params)
    nodes = [load_node(folder, p.system, p.node) for folder in a.nodes]
    rows = {}

    def keep(k: int, row: dict) -> None:             # the verify stage's rows, one core each
        row = dict(row)
        seconds = row.pop("seconds")
        digest = hashlib.sha256(json.dumps(row, sort_keys=True, default=str).encode()).hexdigest()
        name = a.nodes[k].name
        rows[name] = {"seconds": seconds, "digest": digest[:16], "proved": row["proved"],
                      "r_in": row["r_in"]}
        print(f"{name} {seconds:6.2f} s proved {row['proved']!s:5s} r_in {row['r_in']:.4f} "
              f"row {digest[:16]}", flush=True)

    verify.prove_nodes([verify.node_funnel(n, p.system, p.verify.delta) for n in nodes],
                       [n.radius for n in nodes], [n.equilibrium for n in nodes],
                       p.execution.switch_tol, (), dataclasses.replace(p.verify, workers=1),
                       claim_r0=p.node.lyapunov.exclude_radius, each=keep)
    s = [r["seconds"] for r in rows.values()]
    print(f"median {np.median(s):.2f} s, max {max(s):.2f} s over {len(s)} nodes")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
