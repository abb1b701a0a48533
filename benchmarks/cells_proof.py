"""One core's time for each node's proof under ``verify.trust: cells``, node by node.

    python benchmarks/cells_proof.py NODES_DIR PARAMS OUT.json

NODES_DIR is a build's node cache (``data/systems/pendulum/rest_graph/nodes``), PARAMS the
params file whose ``verify`` section (trust ``cells``, ``cell_width``) and executor budget the
proofs use. Each node is proved as ``lyapgraph verify`` proves it (``verify.prove_node``: both
certificates, then the cells toward the switching ball or the proved ellipse), one at a time
on one thread, and OUT.json holds per node its proved cells, largest step bound and CPU
seconds. Run it with another checkout's ``src`` on ``PYTHONPATH`` to time that revision on the
same nodes (benchmarks/README.md, "The pendulum")."""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import torch
from threadpoolctl import threadpool_limits

from lyapgraph.checks import verify
from lyapgraph.kit.results import read_params
from lyapgraph.node.cache import load_node


def main(nodes_dir: str, params: str, out: str) -> None:
    p = read_params(params)
    if p.verify.trust != "cells":
        sys.exit(f"{params}: verify.trust is {p.verify.trust!r}, not 'cells'")
    torch.set_num_threads(1)
    rows = []
    for folder in sorted(d for d in Path(nodes_dir).iterdir() if d.is_dir()
                         and not d.name.startswith(".")):
        node = load_node(folder, p.system, p.node)
        f = verify.node_funnel(node, p.system, p.verify.delta)
        t0 = time.process_time()
        with threadpool_limits(limits=1, user_api="blas"):
            pr = verify.prove_node(f, node.radius, node.equilibrium, p.execution.switch_tol, (),
                                   p.verify, budget=p.execution.max_steps_per_node)
        rows.append({"node": folder.name, "cells": int(pr.cells.cells.mask.sum()),
                     "steps": pr.cells.max_steps, "seconds": time.process_time() - t0})
        print(f"{folder.name}: {rows[-1]['cells']} cells, {rows[-1]['steps']} steps, "
              f"{rows[-1]['seconds']:.1f} s", flush=True)
    Path(out).write_text(json.dumps(rows, indent=1) + "\n")
    print(f"median {statistics.median(r['seconds'] for r in rows):.2f} s a node -> {out}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
