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
import hashlib
import json
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from lyapgraph.checks import verify
from lyapgraph.kit.results import read_params
from lyapgraph.node.cache import load_node


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("nodes", nargs="+", type=Path)
    ap.add_argument("--params", required=True)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    torch.set_num_threads(1)
    p = read_params(a.params)
    rows = {}
    for folder in a.nodes:
        node = load_node(folder, p.system, p.node)
        f = verify.node_funnel(node, p.system, p.verify.delta)
        t0 = time.process_time()
        with threadpool_limits(limits=1, user_api="blas"):
            pr = verify.prove_node(f, node.radius, node.equilibrium, p.execution.switch_tol,
                                   (), p.verify, p.node.lyapunov.exclude_radius)
        row = verify.proof_row(pr, time.process_time() - t0)
        seconds = row.pop("seconds")
        digest = hashlib.sha256(json.dumps(row, sort_keys=True, default=str).encode()).hexdigest()
        rows[folder.name] = {"seconds": seconds, "digest": digest[:16], "proved": pr.proved,
                             "r_in": pr.r_in}
        print(f"{folder.name} {seconds:6.2f} s proved {pr.proved!s:5s} r_in {pr.r_in:.4f} "
              f"row {digest[:16]}", flush=True)
    s = [r["seconds"] for r in rows.values()]
    print(f"median {np.median(s):.2f} s, max {max(s):.2f} s over {len(s)} nodes")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
