"""How often one Lyapunov fit certifies a fixed policy, under variants of the fit.

    python benchmarks/fit_rates.py PARAMS NODES_DIR SEEDS VARIANT[,VARIANT...] OUT.json

The policies are the warm attempts of a build (NODES_DIR, built with PARAMS): those of its
first six fallback centers and of its first four kept warm nodes, trained again from their
stored starts (as ``benchmarks/warm_attempts.py`` does) and re-aimed. Each policy is fitted
SEEDS times under each variant of ``node.lyapunov`` (a fresh draw of states and initial
weights per seed, as a build's restarts are) and each fit goes through the radius search;
a fit succeeds when it certifies eta > eta_lb, and it has collapsed when |V| < 1e-6 at every
training state (the output stuck below GELU's knee, where no gradient brings it back).
OUT.json holds, per variant, the successes and collapses of each policy and the two groups'
rates (benchmarks/README.md, "Why warm nodes fall back")."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lyapgraph.kit.results import read_params
from lyapgraph.node.lyapunov import certify_radius, fit_lyapunov, lyapunov_check
from lyapgraph.node.synthesis import closed_loop_velocity, warm_ppo
from warm_attempts import aimed, replay, warm_nodes     # this folder's replay of warm attempts

VARIANTS = {"as_built": {}, "margin_0.03": {"margin": 0.03}, "margin_0.3": {"margin": 0.3},
            "margin_1": {"margin": 1.0}, "epochs_60": {"epochs": 60},
            "samples_6000_epochs_15": {"n_samples": 6000, "epochs": 15},
            "exclude_0.3": {"exclude_radius": 0.3}, "exclude_0.4": {"exclude_radius": 0.4},
            "lr_0.003": {"learning_rate": 0.003}, "lr_0.001": {"learning_rate": 0.001}}


def main(params: str, nodes_dir: str, seeds: str, variants: str, out: str) -> None:
    torch.set_num_threads(1)
    names = variants.split(",")
    if any(v not in VARIANTS for v in names):
        raise SystemExit(f"VARIANT: one of {', '.join(VARIANTS)}")
    p = read_params(params)
    cfg = p.node
    root = Path(nodes_dir)
    fallback, kept = warm_nodes(root)
    todo = [m for _, m in fallback[:6] + kept[:4]]
    _, trained = replay(p, cfg, root, todo, warm_ppo(cfg.ppo, cfg.warm))
    policies = aimed(p, cfg, todo, trained)
    result = {"params": params, "nodes": nodes_dir, "seeds": int(seeds),
              "groups": ["fallback"] * min(6, len(fallback)) + ["warm"] * min(4, len(kept)),
              "variants": {}}
    for name in names:
        lc = dataclasses.replace(cfg.lyapunov, **VARIANTS[name])
        t0 = time.perf_counter()
        wins, dead = [], []
        for policy, eq in policies:
            vel = closed_loop_velocity(policy, p.system)
            won = died = 0
            for s in range(int(seeds)):
                rng = np.random.default_rng(1000 + s)
                xs = p.system.sample_ball(rng, eq, lc.exclude_radius, lc.sample_radius,
                                          lc.n_samples, lc.sampling)
                V, _ = fit_lyapunov(xs, vel(xs), eq, lc, 1000 + s)
                eta = certify_radius(lyapunov_check(V, vel, lc.derivative, lc.fd_step), eq,
                                     cfg.roa, lc.exclude_radius, rng)
                won += eta > cfg.roa.eta_lb
                with torch.no_grad():
                    died += bool(V(torch.as_tensor(xs, dtype=torch.float32)).abs().max() < 1e-6)
            wins.append(won)
            dead.append(died)
        g = np.asarray(result["groups"])
        w = np.asarray(wins, dtype=float) / int(seeds)
        result["variants"][name] = {
            "successes": wins, "collapsed": dead, "fallback_rate": float(w[g == "fallback"].mean()),
            "warm_rate": float(w[g == "warm"].mean()),
            "seconds_a_fit": (time.perf_counter() - t0) / (len(wins) * int(seeds))}
        print(name, json.dumps(result["variants"][name]), flush=True)
    Path(out).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 6:
        raise SystemExit(__doc__)
    main(*sys.argv[1:])
