"""A node's quadratic proof with its exact border level against the same proof refining the
boxes along D's faces (as before proof revision 7), node by node.

    python benchmarks/border_ab.py PARAMS NODES_DIR N OUT.json

The first N nodes of a node cache (``data/systems/robot/gpc/nodes``), one core: per node and
way its CPU seconds, boxes, inscribed radius, step bound and what stopped the level
(``prove_quadratic``, the node's own switching ball and region; no obstacles)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from lyapgraph.checks import verify as V
from lyapgraph.kit.results import read_params
from lyapgraph.node.cache import load_node


class Refined:
    """A quadratic certificate without its exact border level: the search refines the boxes
    along D's faces to find it, as it does for the neural V."""

    def __init__(self, q):
        self._q = q

    def __getattr__(self, name):
        if name == "border_level":
            raise AttributeError(name)
        return getattr(self._q, name)


def main(params: str, nodes: str, n: int, out: str) -> None:
    torch.set_num_threads(1)
    p = read_params(params)
    rows = []
    folders = sorted(d for d in Path(nodes).iterdir() if (d / "node.json").exists())[:n]
    with threadpool_limits(limits=1, user_api="blas"):
        for d in folders:
            node = load_node(d, p.system, p.node)
            f = V.node_funnel(node, p.system, 0.0)
            s = np.asarray(node.equilibrium, dtype=np.float64)
            q = V.quadratic_of(f, s)
            if q is None:
                continue
            row = {"node": d.name}
            for way, cert in (("refined", Refined(q)), ("exact", q)):
                t0 = time.process_time()
                pr = V.prove_quadratic(cert, s, p.execution.switch_tol, node.radius, (),
                                       p.verify)
                row[way] = {"seconds": time.process_time() - t0, "proved": bool(pr.proved),
                            "boxes": int(pr.boxes), "r_in": float(pr.r_in),
                            "steps": float(pr.steps), "reason": pr.reason}
            rows.append(row)
            print(d.name, {w: {k: (round(v, 4) if isinstance(v, float) else v)
                               for k, v in row[w].items()} for w in ("refined", "exact")},
                  flush=True)
    total = {w: sum(r[w]["seconds"] for r in rows) for w in ("refined", "exact")}
    print("seconds", {w: round(t, 1) for w, t in total.items()})
    with open(out, "w") as fh:
        json.dump({"params": params, "nodes": nodes, "rows": rows, "seconds": total}, fh,
                  indent=1)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4])
