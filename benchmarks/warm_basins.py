"""Whether a build's rejected warm policies are worse controllers than their cold twins:
the closed loop of each, not its certificate.

    python benchmarks/warm_basins.py PARAMS NODES_DIR WHICH OUT.json

NODES_DIR is a build's node cache and PARAMS the params file it was built with; WHICH is
``fallback`` (the centers whose warm attempt the certificate rejected) or ``warm`` (those it
kept), as in ``benchmarks/warm_attempts.py``, whose replay trains the warm attempts again.
Per center, for the warm attempt (re-aimed) and for the stored node (the cold twin where the
attempt fell back, the warm node itself where it was kept): the closed loop's eigenvalues
at its rest point (central differences of the saturated continuous field), the torque or
force it holds there against the bound, and its basin in balls of radius 1.0, 1.6 and 2.5
about the rest point (the share of 400 states drawn uniformly in each ball, inside the state
box, whose runs of 1,500 steps stay in the box and end within 0.05 of the rest point).
OUT.json holds the rows (benchmarks/README.md, "The pendulum's fits collapse")."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from lyapgraph.checks.audit import rollout_region
from lyapgraph.kit.results import read_params
from lyapgraph.node.cache import load_node
from lyapgraph.node.synthesis import warm_ppo
from warm_attempts import aimed, replay, warm_nodes     # this folder's replay of warm attempts

RADII = (1.0, 1.6, 2.5)


def linearized(system, controller, eq: np.ndarray, h: float = 1e-4) -> tuple[list, float]:
    """The eigenvalues of the saturated closed loop's Jacobian at eq, and max |u(eq)|."""
    n = len(eq)
    X = np.concatenate([eq + h * np.eye(n), eq - h * np.eye(n)])
    F = system.dynamics(X, system.saturate(controller(X)))
    J = ((F[:n] - F[n:]) / (2 * h)).T
    return np.linalg.eigvals(J).tolist(), float(np.abs(controller(eq[None])[0]).max())


def basin(system, controller, eq: np.ndarray, r: float, rng: np.random.Generator,
          n: int = 400) -> float:
    """The share of n states uniform in the ball of radius r about eq (those in the box)
    brought within 0.05 of eq in 1,500 steps without leaving the box."""
    d = rng.normal(size=(n, len(eq)))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = eq + d * r * rng.uniform(0, 1, (n, 1)) ** (1 / len(eq))
    x = x[system.in_box(x)]
    loop = SimpleNamespace(equilibrium=eq, controller=controller)   # what a rollout reads
    passed, _ = rollout_region(loop, x, system, 1500, 0.05, system.in_box)
    return float(passed.mean())


def main(params: str, nodes_dir: str, which: str, out: str) -> None:
    if which not in ("fallback", "warm"):
        raise SystemExit("WHICH: fallback or warm")
    torch.set_num_threads(1)
    p = read_params(params)
    cfg, system, root = p.node, p.system, Path(nodes_dir)
    fallback, kept = warm_nodes(root)
    todo = fallback if which == "fallback" else kept
    metas = [m for _, m in todo]
    _, trained = replay(p, cfg, root, metas, warm_ppo(cfg.ppo, cfg.warm))
    rows = []
    for (name, m), (policy, eq) in zip(todo, aimed(p, cfg, metas, trained)):
        c = np.asarray(m["center"], dtype=np.float64)
        stored = load_node(root / name, system, cfg)
        row = {"node": name, "center": c.tolist(),
               "holding": system.rest_control(c[None])[0].tolist(),
               "u_bound": system.u_bound.tolist()}
        for tag, ctrl, x_eq in (("warm", policy, eq),
                                ("stored", stored.controller, stored.equilibrium)):
            eig, u = linearized(system, ctrl, x_eq)
            row[tag] = {"rest": x_eq.tolist(), "eigenvalues": [[z.real, z.imag] for z in eig],
                        "u_rest": u,
                        "basin": {str(r): basin(system, ctrl, x_eq, r,
                                                np.random.default_rng(0)) for r in RADII}}
        rows.append(row)
        print(json.dumps({"node": name, "warm": row["warm"]["basin"],
                          "stored": row["stored"]["basin"]}), flush=True)
    Path(out).write_text(json.dumps({"params": params, "nodes": nodes_dir, "which": which,
                                     "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 5:
        raise SystemExit(__doc__)
    main(*sys.argv[1:])
