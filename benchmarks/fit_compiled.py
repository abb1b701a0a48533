"""The Lyapunov fit three ways, same data and seed: step by step as Python (the previous
library: ``_risk_terms`` run uncompiled, then fused Adam, one call a step), step by step with
the compiled gradient (``fused_step``) and whole epochs compiled (the default,
``lyapunov._fit_epoch``).

    python benchmarks/fit_compiled.py OUT.json [REPEATS]

For the paper's, the pendulum's and the robot's ``node.lyapunov`` (their own sample counts,
epochs and nets) on states about a stable loop, each path's seconds a fit (the median of
REPEATS, default 3, the paths interleaved so that the machine's noise falls on all of them)
and whether the three give every float the same (the epochs' risks and the net's weights).
One torch thread, as a build's workers run."""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np
import torch

from lyapgraph.kit.results import read_params
from lyapgraph.node import lyapunov as LY

PARAMS = {"paper": "params.yaml", "pendulum": "systems/params.yaml",
          "robot": "systems/params_robot.yaml"}


def python_step(V: LY.LyapunovNet, cfg) -> LY.Step:
    """:func:`lyapgraph.node.lyapunov.fused_step` with the gradient run as Python."""
    lin = LY._layers(V)
    params = list(V.parameters())
    m, v2, steps = LY._adam_state(params)

    def step(x: torch.Tensor, xdot: torch.Tensor) -> float:
        with torch.no_grad():
            loss, grads = LY._risk_terms(x - V.equilibrium, xdot, [t.weight for t in lin],
                                         [t.bias for t in lin], float(cfg.margin))
            LY._adam_update(params, grads, m, v2, steps, cfg.learning_rate)
        return float(loss)
    return step


def main(out: str, repeats: int = 3) -> None:
    torch.set_num_threads(1)
    rows = []
    for name, path in PARAMS.items():
        p = read_params(path)
        cfg = p.node.lyapunov
        n = p.system.state_dim
        rng = np.random.default_rng(0)
        x = rng.uniform(-1, 1, (cfg.n_samples, n))
        xd = -x + 0.3 * np.sin(3 * np.roll(x, 1, axis=1))
        eq = np.zeros(n)
        paths = {"python_steps": python_step, "compiled_steps": LY.fused_step,
                 "compiled_epochs": None}
        secs = {k: [] for k in paths}
        res = {}
        LY.fit_lyapunov(x[:64], xd[:64], eq, cfg, 0)            # compile once, untimed
        for _ in range(repeats):
            for k, step in paths.items():
                t0 = time.perf_counter()
                V, losses = LY.fit_lyapunov(x, xd, eq, cfg, 7, make_step=step)
                secs[k].append(time.perf_counter() - t0)
                res[k] = (losses, [t.detach().clone() for t in V.state_dict().values()])
        ref = res["python_steps"]
        same = all(np.array_equal(r[0], ref[0]) and all(torch.equal(a, b)
                                                        for a, b in zip(r[1], ref[1]))
                   for r in res.values())
        med = {k: statistics.median(v) for k, v in secs.items()}
        rows.append({"system": name, "params": path, "n_samples": cfg.n_samples,
                     "epochs": cfg.epochs, "hidden": list(cfg.hidden), "seconds": med,
                     "speedup": med["python_steps"] / med["compiled_epochs"],
                     "same_floats": same})
        print(name, {k: round(v, 3) for k, v in med.items()},
              f"x{rows[-1]['speedup']:.2f}", "same floats" if same else "DIFFERENT", flush=True)
    with open(out, "w") as f:
        json.dump({"repeats": repeats, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1], *(int(a) for a in sys.argv[2:3]))
