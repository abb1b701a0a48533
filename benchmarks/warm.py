"""Warm start against cold, node by node, on the same centers.

For each scenario of a finished warm build (``node.init: nearest``, a repro's ``data/``), every
warm node is set beside the cold node of the same center and seed (``init: scratch``, trained
here into a cache of its own): PPO steps, final deterministic return, certified radius, the
sublevel radius, the proved inner radius (the verifier, the scenario's obstacles; the build's
stored proofs are reused where their keys match) and the audit of its ball. For a subset of
the centers the cold node is trained with two more seeds, so that the warm return can be
placed in the cold seeds' spread.

    python benchmarks/warm.py --root /tmp/warmrepro --cold-root /tmp/coldrepro \
        --out benchmarks/warm.json

(2-core machine; ~20 min for the four paper scenarios.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np

from lyapgraph.checks.audit import audit_node
from lyapgraph.kit.results import load_controller, read_params
from lyapgraph.kit.workflows import prove_rows, scenario_of
from lyapgraph.node.cache import Synthesizer


def final_return(node) -> float:
    return float(node.curve.eval_reward[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, required=True, help="a repro of the warm default")
    ap.add_argument("--scenarios", nargs="+", default=["tpc", "tpc_obstacle", "gpc",
                                                       "gpc_obstacle"])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/lyapgraph-warm-bench"))
    ap.add_argument("--cold-root", type=Path, default=None,
                    help="a repro of the cold build (init: scratch): its nodes and proofs are "
                         "reused where a cold twin has the same key")
    ap.add_argument("--spread-every", type=int, default=4,
                    help="every k-th warm node also gets two more cold seeds")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--table", action="store_true",
                    help="print the markdown table of --out (or of several, merged) and stop")
    a = ap.parse_args()
    if a.table:
        print(table(json.loads(a.out.read_text())))
        return
    p = read_params(a.root / "params.yaml")
    cold_cfg = dataclasses.replace(p.node, init="scratch")
    out = {"date": time.strftime("%Y-%m-%d"), "root": str(a.root),
           "command": "python benchmarks/warm.py --root " + str(a.root), "scenarios": {}}
    for name in a.scenarios:
        graph = load_controller(a.root / "data" / name, p)
        sc = scenario_of(p, name)
        idx = [i for i, n in enumerate(graph.nodes) if n.warm and not n.warm.fallback]
        warm = [graph.nodes[i] for i in idx]
        centers = [tuple(n.center) for n in warm]
        t0 = time.perf_counter()
        cold_dirs = [] if a.cold_root is None else [a.cold_root / "data" / name / d
                                                    for d in ("proofs", "build_proofs")]
        if a.cold_root is not None:        # the cold build's nodes: the same keys, reused
            (a.cache / name).mkdir(parents=True, exist_ok=True)
            for f in (a.cold_root / "data" / name / "nodes").iterdir():
                if f.is_dir() and not (a.cache / name / f.name).exists():
                    shutil.copytree(f, a.cache / name / f.name)
        synth = Synthesizer(p.system, cold_cfg, p.seed, a.cache / name, p.executor)
        try:
            cold = synth(centers)
            cold_keys = [synth.key(c) for c in centers]
        finally:
            synth.close()
        spread_at = list(range(0, len(centers), a.spread_every))
        extra = []
        for r in (1, 2):          # other base seeds: other node seeds at the same centers
            s = Synthesizer(p.system, cold_cfg, p.seed + 7919 * r, a.cache / f"{name}-s{r}",
                            p.executor)
            try:
                extra.append(s([centers[k] for k in spread_at]))
            finally:
                s.close()
        train_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        proofs = a.cache / f"{name}-proofs"
        stored = [a.root / "data" / name / d for d in ("proofs", "build_proofs")]
        w_rows, _ = prove_rows(warm, [graph.keys[i] for i in idx], sc.obstacles, p, proofs,
                               reuse=[d for d in stored if d.is_dir()])
        c_rows, _ = prove_rows(cold, cold_keys, sc.obstacles, p, proofs,
                               reuse=[d for d in cold_dirs if d.is_dir()])
        prove_s = time.perf_counter() - t0
        rows = []
        for k, (w, c, wr, cr) in enumerate(zip(warm, cold, w_rows, c_rows)):
            aw = audit_node(w, w.radius, p.system, p.audit, np.random.default_rng(p.audit.seed))
            ac = audit_node(c, c.radius, p.system, p.audit, np.random.default_rng(p.audit.seed))
            row = {"center": list(w.center),
                   "steps": [w.ppo_timesteps, c.ppo_timesteps],
                   "return": [final_return(w), final_return(c)],
                   "eta": [w.radius, c.radius],
                   "sublevel": [w.sublevel_radius, c.sublevel_radius],
                   "proved_r_in": [float(wr.get("r_in") or 0.0), float(cr.get("r_in") or 0.0)],
                   "proved": [bool(wr.get("proved")), bool(cr.get("proved"))],
                   "audit_ball": [aw.get("ball_pass"), ac.get("ball_pass")],
                   "accepted": [w.accepted, c.accepted]}
            if k in spread_at:
                j = spread_at.index(k)
                row["cold_seed_returns"] = [final_return(c)] + [final_return(e[j])
                                                                for e in extra]
            rows.append(row)
        out["scenarios"][name] = {"warm_nodes": len(warm), "train_seconds": train_s,
                                  "prove_seconds": prove_s, "rows": rows,
                                  "summary": summarize(rows)}
        print(name, json.dumps(out["scenarios"][name]["summary"]), flush=True)
        a.out.write_text(json.dumps(out, indent=1) + "\n")


def summarize(rows: list[dict]) -> dict:
    """Per scenario: means of each measure warm / cold, the step ratio, and how many warm
    returns fall below the least of the cold seeds' returns at the same center."""
    def mean(key: str, j: int) -> float:
        v = [r[key][j] for r in rows if r[key][j] is not None]
        return float(np.mean(v)) if v else float("nan")
    spread = [r for r in rows if "cold_seed_returns" in r]
    return {"nodes": len(rows),
            "steps_warm": mean("steps", 0), "steps_cold": mean("steps", 1),
            "steps_ratio": mean("steps", 1) / mean("steps", 0),
            "return_warm": mean("return", 0), "return_cold": mean("return", 1),
            "eta_warm": mean("eta", 0), "eta_cold": mean("eta", 1),
            "proved_warm": sum(r["proved"][0] for r in rows),
            "proved_cold": sum(r["proved"][1] for r in rows),
            "r_in_warm": mean("proved_r_in", 0), "r_in_cold": mean("proved_r_in", 1),
            "audit_warm_min": min(r["audit_ball"][0] for r in rows),
            "audit_cold_min": min(r["audit_ball"][1] for r in rows),
            "accepted_warm": sum(r["accepted"][0] for r in rows),
            "accepted_cold": sum(r["accepted"][1] for r in rows),
            "spread_centers": len(spread),
            "warm_below_cold_spread": sum(r["return"][0] < min(r["cold_seed_returns"])
                                          for r in spread),
            "warm_above_cold_spread": sum(r["return"][0] > max(r["cold_seed_returns"])
                                          for r in spread)}


def table(result: dict) -> str:
    """The per-scenario markdown table of a result: warm against cold at the same centers."""
    lines = ["| scenario | warm nodes | PPO steps a node, warm / cold | x fewer | final det. "
             "return, warm / cold | warm below / above the cold seeds' range | eta | proved "
             "nodes, warm / cold | proved r_in (mean), warm / cold | audit (least) |",
             "|" + "---|" * 10]
    for name, sc in result["scenarios"].items():
        s = sc["summary"]
        lines.append(
            f"| {name} | {s['nodes']} | {s['steps_warm']:,.0f} / {s['steps_cold']:,.0f} | "
            f"x{s['steps_ratio']:.1f} | {s['return_warm']:.2f} / {s['return_cold']:.2f} | "
            f"{s['warm_below_cold_spread']} / {s['warm_above_cold_spread']} of "
            f"{s['spread_centers']} | {s['eta_warm']:.2f} / {s['eta_cold']:.2f} | "
            f"{s['proved_warm']} / {s['proved_cold']} | {s['r_in_warm']:.3f} / "
            f"{s['r_in_cold']:.3f} | {s['audit_warm_min']:.3f} / {s['audit_cold_min']:.3f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
