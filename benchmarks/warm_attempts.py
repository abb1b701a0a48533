"""A build's warm attempts trained again from their stored starts, under a variant.

    python benchmarks/warm_attempts.py PARAMS NODES_DIR WHICH VARIANT OUT.json

NODES_DIR is a build's node cache (``data/systems/robot/gpc/nodes``) and PARAMS the params
file it was built with. WHICH picks its warm-started centers: ``fallback`` (the warm attempt
the certificate rejected, so the node is the cold one) or ``warm`` (the warm node it kept).
Each center's warm attempt is trained again from the node it started from, with its own seed,
all of them as one batched stack (a member's result does not depend on its stack), and
certified as a build certifies it. VARIANT: ``as_built`` (the params' warm start, which gives
back what the build got), ``long`` (the warm budget with no early stop: the saturation
stop's floor raised to ``node.warm.total_timesteps``), ``lyapunov`` (``node.warm.lyapunov:
nearest``: each fit starts from the start node's Lyapunov net) or ``refit``
(``node.lyapunov.refit: counterexamples``: a restart trains the net it failed with on the
radius search's counterexamples) or ``restarts_11``, ``restarts_17`` (``node.warm.restarts``
11 or 17: 12 or 18 fits instead of the params' 6, fresh or refits as ``lyapunov.refit`` says:
what the fits alone can do for a center before a cold PPO run). OUT.json holds per center
its stored radius, the attempt's radius, acceptance, fits and seconds, and the totals
(benchmarks/README.md, "Why warm nodes fall back")."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lyapgraph.kit.results import read_params
from lyapgraph.node.cache import load_node, read_start
from lyapgraph.node.synthesis import aim_policy, certify_node, train_policies, warm_ppo

VARIANTS = ("as_built", "long", "lyapunov", "refit", "restarts_11", "restarts_17")


def warm_nodes(root: Path) -> tuple[list[tuple[str, dict]], list[tuple[str, dict]]]:
    """A node cache's warm-started nodes, (folder name, node.json), in folder order: those
    that fell back and those kept."""
    fallback, kept = [], []
    for f in sorted(root.glob("*/node.json")):
        m = json.loads(f.read_text())
        if m.get("warm"):
            (fallback if m["warm"]["fallback"] else kept).append((f.parent.name, m))
    return fallback, kept


def replay(p, cfg, root: Path, metas: list[dict], ppo) -> tuple[list, list]:
    """The warm attempts of these nodes trained again from their stored starts (with the
    start's Lyapunov net where ``cfg.warm.lyapunov`` is 'nearest'), as one batched stack.
    -> (starts, trained policies)"""
    starts = []
    for m in metas:
        folder = root / m["warm"]["start"]
        starts.append(read_start(folder, load_node(folder, p.system, cfg),
                                 cfg.warm.lyapunov == "nearest"))
    trained = train_policies([m["center"] for m in metas], [m["seed"] for m in metas],
                             p.system, cfg.env, ppo, starts=starts)
    return starts, trained


def aimed(p, cfg, metas: list[dict], trained: list) -> list[tuple]:
    """Each replayed policy re-aimed at its node's center, as a build re-aims it before the
    fit (:func:`lyapgraph.node.synthesis.aim_policy`). -> [(controller, rest point)]"""
    return [aim_policy(t.policy, np.asarray(m["center"], dtype=np.float64), p.system,
                       cfg.equilibrium)[:2] for m, t in zip(metas, trained)]


def main(params: str, nodes_dir: str, which: str, variant: str, out: str) -> None:
    if which not in ("fallback", "warm") or variant not in VARIANTS:
        raise SystemExit(f"WHICH: fallback or warm; VARIANT: one of {', '.join(VARIANTS)}")
    torch.set_num_threads(1)
    p = read_params(params)
    cfg = p.node
    if variant == "lyapunov":
        cfg = dataclasses.replace(cfg, warm=dataclasses.replace(cfg.warm, lyapunov="nearest"))
    if variant == "refit":
        cfg = dataclasses.replace(cfg, lyapunov=dataclasses.replace(cfg.lyapunov,
                                                                    refit="counterexamples"))
    if variant.startswith("restarts_"):    # the warm attempt's fits, as node.warm.restarts
        cfg = dataclasses.replace(cfg, warm=dataclasses.replace(
            cfg.warm, restarts=int(variant.split("_")[1])))
    root = Path(nodes_dir)
    fallback, kept = warm_nodes(root)
    todo = fallback if which == "fallback" else kept
    ppo = warm_ppo(cfg.ppo, cfg.warm)
    if variant == "long":
        ppo = dataclasses.replace(ppo, min_timesteps=cfg.warm.total_timesteps)
    t0 = time.perf_counter()
    starts, trained = replay(p, cfg, root, [m for _, m in todo], ppo)
    rows = []
    for (name, m), t, s in zip(todo, trained, starts):
        n = certify_node(np.asarray(m["center"], dtype=np.float64), t.policy, t.curve,
                         p.system, cfg, m["seed"], t.seconds, init=s.lyapunov,
                         restarts=cfg.warm.restarts)
        rows.append({"node": name, "stored_radius": m["radius"], "radius": n.radius,
                     "accepted": n.accepted, "fits": n.lyapunov_fits,
                     "timesteps": int(t.curve.timesteps[-1]), "seconds": n.seconds})
        print(json.dumps({k: rows[-1][k] for k in ("node", "radius", "accepted", "fits")}),
              flush=True)
    summary = {"params": params, "nodes": nodes_dir, "which": which, "variant": variant,
               "centers": len(rows), "accepted": sum(r["accepted"] for r in rows),
               "stored_accepted": sum(r["stored_radius"] > cfg.roa.eta_lb for r in rows),
               "fits": sum(r["fits"] for r in rows),
               "lyapunov_seconds": sum(r["seconds"]["lyapunov"] for r in rows),
               "wall_seconds": time.perf_counter() - t0}
    print(json.dumps(summary), flush=True)
    Path(out).write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 6:
        raise SystemExit(__doc__)
    main(*sys.argv[1:])
