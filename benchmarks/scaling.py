"""How the verifier's branch and bound grows with the state's dimension.

    python benchmarks/scaling.py [--out benchmarks/scaling.json]
        [--node NAME:DIM:FILE[:SCENARIO] ...] [--skip-controlled]

Part one, controlled: one certificate of one kind in 2, 3 and 4 dimensions. Each of the kit's
systems of that size (the paper's x' = f + sat(u), the 3-D test system x' = A x + B sat(u), the
inertial robot p' = v, v' = f - c v + sat(u)) runs without terrain under a linear feedback
written as a ReLU policy (exactly affine), and the quadratic certificate of its linearisation
(:func:`lyapgraph.checks.verify.quadratic_of`) is proved on one octave of its levels: from
the ellipsoid inside the switching ball of radius r to the one twice its size (levels g0 and
4 g0). The closed loop is linear, so the count does not depend on r (two radii show it); it
is what one octave of a proof costs in that dimension. A box of width w decides the decrease
2 e' P F < 0 only when w is below a fixed share of its distance to the equilibrium, so an
octave takes about k^n boxes for some k: log(boxes) is fitted as a line in n, once for the
interval product of the gradient's and the field's boxes (its error grows as w |e|, the
decrease as |e|^2) and once for the second-order bound that the systems' Jacobians allow
(error w^2; :func:`lyapgraph.checks.verify.certificates.linear_decrease_bound`).

Part two, the pipelines' nodes: for each ``--node NAME:DIM:FILE[:SCENARIO]`` (a build's
verify.json, or the paper's docs/results.json and a scenario), the boxes and seconds per
node and the proved share of each funnel (the proved ball's radius over eta, and the proved
set's volume over the ball's), as medians.

Writes ``--out`` (JSON) and prints a table."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from lyapgraph.checks import verify as V
from lyapgraph.core.params import VerifyParams
from lyapgraph.core.store import write_text
from lyapgraph.systems import System, build_system

FLAT = [[0.0, 0.0, 0.0, 1.0]]       # one bump of height 0: no terrain

CFG = VerifyParams(min_width=1e-4, max_boxes=4_000_000, terminal_radius=0.05,
                   terminal_tries=1, region_factor=1.5, delta=0.0, robustness_steps=0,
                   step_boxes=0, workers=1, trust="ball", cell_width=0.05)


def interval_only(s):
    """The system without its Jacobians' bounds: the verifier's quadratic certificate then
    uses the interval product alone."""
    cls = type(s)
    sub = type(cls.__name__ + "Interval", (cls,), {"jacobian_bounds": System.jacobian_bounds})
    return sub(**{f.name: getattr(s, f.name) for f in dataclasses.fields(s)})


def with_jacobians(s, jx, ju):
    """The system with constant Jacobians' bounds dF/dx = jx, dF/du = ju (its dynamics are
    linear here: no terrain), so the second-order bound applies to it too."""
    cls = type(s)

    def jacobian_bounds(self, x_lo, x_hi, u_lo, u_hi):
        n = len(x_lo)
        Jx = np.broadcast_to(jx, (n,) + jx.shape).copy()
        Ju = np.broadcast_to(ju, (n,) + ju.shape).copy()
        return Jx, Jx.copy(), Ju, Ju.copy()
    sub = type(cls.__name__ + "Jacobian", (cls,), {"jacobian_bounds": jacobian_bounds})
    return sub(**{f.name: getattr(s, f.name) for f in dataclasses.fields(s)})


def systems() -> list[tuple[str, object, np.ndarray]]:
    """(name, system, gain K: u = -K x) for each dimension, without terrain."""
    paper = build_system({"name": "paper", "gaussians": FLAT, "u_max": 0.5, "bound": 5.0,
                          "dt": 0.01})
    robot = build_system({"name": "robot", "gaussians": FLAT, "damping": 0.5, "u_max": 0.5,
                          "bound": 5.0, "speed_bound": 2.0, "dt": 0.05, "rest_margin": 0.05})
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import linear_system                                  # registers linear3
    line = build_system({"name": "linear3", "rate": 1.0, "damping": 0.5, "decay": 1.0,
                         "u_max": 1.0, "bound": 2.0, "dt": 0.02, "rest_margin": 0.1})
    del linear_system
    return [("paper (2-D)", paper, np.eye(2), (np.zeros((2, 2)), np.eye(2))),
            ("linear3 (3-D)", line, np.array([[0.0, 0.0, 1.5]]),
             (np.asarray(line.A), np.asarray(line.B))),
            ("robot (4-D)", robot, np.hstack([np.eye(2), np.eye(2)]), None)]


def linear_funnel(system, K: np.ndarray) -> V.Funnel:
    """u = -K x as a one-layer policy over the observation (the box mapped to [-1, 1]^n), in
    units of the input bound; V's net is a placeholder (only the quadratic is proved)."""
    n = system.state_dim
    half = (system.hi - system.lo) / 2
    lin = torch.nn.Linear(n, K.shape[0])
    with torch.no_grad():
        lin.weight.copy_(torch.as_tensor(-K * half[None] / system.u_bound[:, None]))
        lin.bias.zero_()
    z = [(np.eye(n), np.zeros(n), V.Leaky(0.0)), (np.ones((n, 1)), np.zeros(1), V.IDENTITY)]
    return V.Funnel(z, V.layers_of(torch.nn.Sequential(lin)), np.zeros(n), system)


def octave(system, K: np.ndarray, r: float) -> dict:
    q = V.quadratic_of(linear_funnel(system, K), np.zeros(system.state_dim))
    g0 = V.quadratic_terminal(q, np.zeros(system.state_dim), r)
    t = time.process_time()
    pr = V.prove_band(q, 4 * g0, g0, 8 * r, (), CFG, measure=False, count_steps=False)
    lam = np.linalg.eigvalsh(q.P)
    return {"r": r, "proved": pr.proved, "reason": pr.reason, "boxes": pr.boxes,
            "seconds": round(time.process_time() - t, 3),
            "P_condition": float(lam[-1] / lam[0])}


def controlled() -> list[dict]:
    """Each system's octave with the interval product alone and with the second-order bound
    (its Jacobians given), at two radii."""
    rows = []
    for name, s, K, jac in systems():
        plain = interval_only(s)
        second = s if jac is None else with_jacobians(s, *jac)
        for bound, system in (("interval", plain), ("second-order", second)):
            for r in (0.1, 0.2):
                row = {"system": name, "dim": s.state_dim, "bound": bound,
                       **octave(system, K, r)}
                print(json.dumps(row))
                rows.append(row)
    return rows


def fit(rows: list[dict], bound: str) -> dict:
    """log(boxes) = a + b n over the proved octaves of one bound: k = e^b per added
    dimension."""
    ok = [r for r in rows if r["proved"] and r["bound"] == bound]
    n = np.array([r["dim"] for r in ok], dtype=float)
    y = np.log([r["boxes"] for r in ok])
    b, a = np.polyfit(n, y, 1)
    return {"per_dimension": float(math.exp(b)), "at_2": float(math.exp(a + 2 * b)),
            "model": "boxes per octave ~ at_2 * per_dimension^(n - 2)"}


def node_rows(spec: str) -> dict:
    """One pipeline's nodes, NAME:DIM:FILE[:SCENARIO] (a verify.json, or a results.json and
    its scenario) -> the medians of its proof summary: boxes, seconds, proved radius over
    eta, proved volume over the ball's."""
    name, dim, path, *scenario = spec.split(":")
    d = json.loads(Path(path).read_text())
    v = d["scenarios"][scenario[0]]["verify"] if scenario else d["summary"]
    return {"name": name, "dim": int(dim), "source": spec, "nodes": v["nodes"],
            "nodes_proved": v["nodes_proved"], "boxes_median": v["boxes_median"],
            "seconds_median": v["node_seconds_median"],
            "radius_share_median": v["r_in_median"] / v["eta_median"],
            "volume_share_median": v["area_ratio_median"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="benchmarks/scaling.json")
    ap.add_argument("--node", action="append", default=[])
    ap.add_argument("--skip-controlled", action="store_true",
                    help="keep the controlled rows already in --out")
    a = ap.parse_args()
    out = Path(a.out)
    old = json.loads(out.read_text()) if out.exists() else {}
    rows = old.get("controlled", []) if a.skip_controlled else controlled()
    result = {"date": time.strftime("%Y-%m-%d"),
              "command": "python benchmarks/scaling.py " + " ".join(
                  f"--node {s}" for s in a.node),
              "controlled": rows,
              "fit": {b: fit(rows, b) for b in ("interval", "second-order")},
              "nodes": [node_rows(s) for s in a.node]}
    write_text(out, json.dumps(result, indent=1) + "\n")
    print(json.dumps(result["fit"]))
    for r in result["nodes"]:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
