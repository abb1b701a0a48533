"""The sampling check the issue used, made dense: V <= 0 or dV >= 0 anywhere on a polar grid
over each node's claimed annulus 0.05 <= |x - x_eq| <= eta?

    python benchmarks/dense_grid.py [SCENARIO] [--radii 400] [--angles 720]

Evaluates the node's nets in float64 (the verifier's ``Funnel.at``: z and grad z . F, whose
signs are V's and dV's where V > 0) on radii x angles points per node of a built scenario and
prints every node with a violating point: how many, at what distance, the smallest z."""

from __future__ import annotations

import argparse

import numpy as np

from lyapgraph.kit import paths
from lyapgraph.kit.results import load_controller, read_params
from lyapgraph.checks.verify import node_funnel


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", nargs="?", default="tpc")
    ap.add_argument("--params", default=str(paths.root() / "params.yaml"))
    ap.add_argument("--radii", type=int, default=400)
    ap.add_argument("--angles", type=int, default=720)
    a = ap.parse_args()
    p = read_params(a.params)
    graph = load_controller(paths.data(a.scenario), p)
    r0 = p.node.lyapunov.exclude_radius
    found = 0
    for i, node in enumerate(graph.nodes):
        f = node_funnel(node, p.system)
        R, T = np.meshgrid(np.linspace(r0, node.radius, a.radii),
                           np.linspace(0, 2 * np.pi, a.angles, endpoint=False))
        pts = f.eq + np.stack([R.ravel() * np.cos(T.ravel()), R.ravel() * np.sin(T.ravel())], 1)
        z, dz = f.at(pts)
        bad = (z <= 0) | (dz >= 0)
        if bad.any():
            found += 1
            r = np.linalg.norm(pts[bad] - f.eq, axis=1)
            print(f"node {i}: {int(bad.sum())} points, r {r.min():.4f}-{r.max():.4f}, "
                  f"z min {z[bad].min():.2e}")
    print(f"{a.scenario}: {found} of {len(graph.nodes)} nodes with a violating grid point")


if __name__ == "__main__":
    main()
