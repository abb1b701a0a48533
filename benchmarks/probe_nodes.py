"""Probe nodes: what radius does sampling claim, and what does the proof give, once the cap
eta_ub is lifted? (issue #12, item 5; the fidelity work uses the answer.)

    python benchmarks/probe_nodes.py [--eta-ub 2 3 4] [--centers "0,0" "4,4" "-3,2"]
                                     [--workers 2] [--cache data/probes] [--json FILE]
                                     [--init-follows]

Each probe is a node synthesized with the default params except node.roa.eta_ub (and the
Lyapunov samples' radius, sample_radius = eta_ub + 0.2, so the fit sees the whole claim),
in a node cache of its own (reruns are free). For each: the sampled eta (Algorithm 1), the
sublevel ball, and the verifier's proof with the default verify settings: the quadratic
funnel's and the paper's V's inscribed radius, the node's proved radius, and the paper's
claim (V > 0, dV < 0 on the annulus up to eta) proved, refuted or undecided. No obstacles.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from lyapgraph.kit import paths
from lyapgraph.kit.results import read_params
from lyapgraph.node.cache import Synthesizer
from lyapgraph.checks.verify import node_funnel, proof_row, prove_node


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--params", default=str(paths.root() / "params.yaml"))
    ap.add_argument("--eta-ub", type=float, nargs="+", default=[2.0, 3.0, 4.0])
    ap.add_argument("--centers", nargs="+", default=["0,0", "4,4", "-3,2"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=str(paths.data("probes")))
    ap.add_argument("--json", default=None)
    ap.add_argument("--init-follows", action="store_true",
                    help="train over the claim too: node.env.init_radius = max(default, eta_ub)")
    a = ap.parse_args()
    p = read_params(a.params)
    centers = [tuple(float(v) for v in c.split(",")) for c in a.centers]
    rows = []
    for ub in a.eta_ub:
        node_p = dataclasses.replace(
            p.node, roa=dataclasses.replace(p.node.roa, eta_ub=ub),
            lyapunov=dataclasses.replace(p.node.lyapunov, sample_radius=ub + 0.2))
        if a.init_follows:
            node_p = dataclasses.replace(node_p, env=dataclasses.replace(
                p.node.env, init_radius=max(p.node.env.init_radius, ub)))
        ex = dataclasses.replace(p.executor, workers=a.workers)
        synth = Synthesizer(p.system, node_p, p.seed, paths.root() / a.cache, ex)
        try:
            nodes = synth(centers)
        finally:
            synth.close()
        cfg = dataclasses.replace(p.verify, robustness_steps=0)
        for c, node in zip(centers, nodes):
            t0 = time.process_time()
            pr = prove_node(node_funnel(node, p.system), node.radius, node.equilibrium,
                            p.execution.switch_tol, (), cfg, p.node.lyapunov.exclude_radius)
            r = proof_row(pr, time.process_time() - t0)
            row = {"eta_ub": ub, "init_radius": node_p.env.init_radius, "center": list(c),
                   "eta": node.radius, "offset": node.offset,
                   "sublevel_radius": node.sublevel_radius, "accepted": node.accepted,
                   "r_in": r["r_in"], "r_in_quadratic": r["quadratic"]["r_in"],
                   "quadratic_stopped_by": r["quadratic"]["stopped_by"],
                   "r_in_neural": r["neural"]["r_in"], "neural_proved": r["neural"]["proved"],
                   "claim": r["claim"]["status"], "seconds": r["seconds"]}
            rows.append(row)
            print(f"eta_ub {ub:g} center {list(c)}: sampled eta {node.radius:.2f} (sublevel "
                  f"ball {node.sublevel_radius:.2f}); proved radius {r['r_in']:.2f} "
                  f"(quadratic {row['r_in_quadratic']:.2f}, stopped by "
                  f"{row['quadratic_stopped_by']}; V {row['r_in_neural']:.2f}); the claim "
                  f"at eta: {row['claim']}", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
