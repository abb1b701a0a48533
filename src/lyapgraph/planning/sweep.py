"""How many nodes a tree or graph needs against the radius and density choices, by geometry.

The planner sees a node only through :class:`lyapgraph.planning.planner.Funnel`: its rest point,
its radii and whether it was accepted.
Measured on real nodes (``benchmarks/probe_radii.json``, and every build since the first
release), every node certifies the cap: eta = eta_ub; and a re-aimed node rests within
``aim_tol`` of its center. So a build's node count, path length and coverage are a function of
(rho, eta_ub, the stopping rule, the scenario and its draw seed) that the planner computes in
milliseconds with a stand-in synthesizer: every candidate becomes a node resting at its center
with radius eta_ub (:class:`CappedNode`). :func:`sweep` runs the real planner
(:func:`lyapgraph.planning.planner.grow`) this way over a grid of choices and seeds; the
pipeline's real builds check it at the defaults.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..core.params import PlannerParams, Scenario, SweepParams
from ..core.pool import run_ordered
from ..systems import System
from .planner import PlanError, grow, plan


@dataclass(frozen=True, eq=False)
class CappedNode:
    """A stand-in node for the planner (a :class:`~lyapgraph.planning.planner.Funnel`): it
    rests at its center and certifies the cap eta, as its ball and its sublevel ball."""

    center: np.ndarray
    radius: float
    accepted: bool = True
    synthesis_seconds: float = 0.0

    @property
    def equilibrium(self) -> np.ndarray:
        return self.center

    def region_radius(self, region: str) -> float:
        return self.radius

    @classmethod
    def at(cls, center: Sequence[float], eta: float) -> "CappedNode":
        return cls(center=np.asarray(center, dtype=np.float64), radius=float(eta))


def capped_build(scenario: Scenario, system: System, planner: PlannerParams, eta: float,
                 seed: int) -> dict[str, Any]:
    """One build with every node at the cap: its counts (nodes, mean path nodes over the
    queries that plan, edges, coverage, draws, what stopped it); ``failed`` (and None
    counts) when the tree did not reach its start."""
    synth = lambda cs: [CappedNode.at(c, eta) for c in cs]   # noqa: E731
    try:
        g = grow(scenario, system, "ball", planner, synth, np.random.default_rng(seed))
    except PlanError:
        return {"nodes": None, "path_nodes": None, "edges": None, "coverage": None,
                "draws": None, "queries_planned": 0.0, "bridge_syntheses": 0, "failed": True}
    paths, asked = [], 0
    for q in scenario.queries:
        for s in q.starts:
            asked += 1
            try:
                paths.append(len(plan(g, s, q.goal)))
            except PlanError:
                pass
    return {"nodes": len(g.nodes), "path_nodes": float(np.mean(paths)) if paths else None,
            "queries_planned": len(paths) / asked,
            "bridge_syntheses": g.info.get("bridge_syntheses", 0),
            "edges": len(g.edges()), "coverage": g.info["coverage"], "draws": g.info["draws"],
            "stopped_by": g.info["stopped_by"], "failed": False}


def settings(cfg: SweepParams) -> list[tuple[float, float]]:
    """(eta_ub, rho) of the sweep: rho from just above eta_ub / 2 to below eta_ub in steps of
    ``rho_step`` (eta_lb, free between rho and eta_ub, then rejects nothing at the cap)."""
    out = []
    for eta in cfg.eta_ub:
        k0 = math.floor(eta / 2 / cfg.rho_step + 1e-9) + 1
        for k in itertools.count(k0):
            rho = round(k * cfg.rho_step, 6)
            if rho >= eta:
                break
            out.append((float(eta), rho))
    return out


def _task(args: tuple) -> dict[str, Any]:
    sc, system, planner, eta, rho, rim, seed = args
    pl = dataclasses.replace(planner, rho=rho, coverage_rim=rim)
    return {"scenario": sc.name, "eta_ub": eta, "rho": rho, "rim": rim, "seed": seed,
            **capped_build(sc, system, pl, eta, seed)}


def sweep(scenarios: Iterable[Scenario], system: System, planner: PlannerParams,
          cfg: SweepParams, progress: Callable[[int, int], None] | None = None
          ) -> list[dict[str, Any]]:
    """Every (eta_ub, rho) of :func:`settings` x coverage rim (graphs with obstacles; 0 for
    the rest, where it changes nothing) x scenario x draw seed 1..seeds: one
    :func:`capped_build` row each, on ``cfg.workers`` processes."""
    tasks = []
    for sc in scenarios:
        rims = cfg.rim if (sc.kind == "graph" and sc.obstacles) else (0.0,)
        for (eta, rho), rim, seed in itertools.product(settings(cfg), rims,
                                                      range(1, cfg.seeds + 1)):
            tasks.append((sc, system, planner, eta, rho, float(rim), seed))
    return run_ordered(_task, tasks, cfg.workers, progress)


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean, min and max of nodes and path nodes over the seeds of each setting."""
    out = []
    key = lambda r: (r["scenario"], r["eta_ub"], r["rho"], r["rim"])   # noqa: E731
    for k, grp in itertools.groupby(sorted(rows, key=key), key=key):
        grp = list(grp)
        n = np.array([r["nodes"] for r in grp if not r["failed"]], dtype=float)
        pn = np.array([r["path_nodes"] for r in grp if r["path_nodes"] is not None],
                      dtype=float)
        planned = [r["queries_planned"] for r in grp if not r["failed"]]
        out.append({"scenario": k[0], "eta_ub": k[1], "rho": k[2], "rim": k[3],
                    "seeds": len(grp), "failed": int(sum(r["failed"] for r in grp)),
                    # builds in which some query found no path
                    "unplanned": int(sum(q < 1 for q in planned)),
                    "nodes_mean": float(n.mean()) if len(n) else None,
                    "nodes_min": float(n.min()) if len(n) else None,
                    "nodes_max": float(n.max()) if len(n) else None,
                    "path_mean": float(pn.mean()) if len(pn) else None})
    return out


def paper_fit(summary: Sequence[dict[str, Any]], paper: dict[str, float]
              ) -> list[dict[str, Any]]:
    """Each (eta_ub, rho, rim) setting that every scenario of ``paper`` was swept at: whether
    each paper count lies within the seeds' [min, max] (``inside``: all do), and the mean
    relative gap |mean - paper| / paper; best first (inside, then the gap)."""
    by: dict[tuple, dict[str, dict[str, Any]]] = {}
    for r in summary:
        if r["scenario"] in paper:
            # a scenario swept without rims stands for every rim
            by.setdefault((r["eta_ub"], r["rho"]), {}).setdefault(r["rim"], {})[
                r["scenario"]] = r
    out = []
    for (eta, rho), rims in by.items():
        base = rims.get(0.0, {})
        for rim, rows in rims.items():
            full = {**base, **rows}
            if set(full) != set(paper) or any(v["nodes_mean"] is None for v in full.values()):
                continue
            inside = {s: full[s]["nodes_min"] <= paper[s] <= full[s]["nodes_max"]
                      for s in paper}
            gap = float(np.mean([abs(full[s]["nodes_mean"] - paper[s]) / paper[s]
                                 for s in paper]))
            out.append({"eta_ub": eta, "rho": rho, "rim": rim, "inside": all(inside.values()),
                        "inside_by": inside, "gap": gap,
                        "nodes": {s: full[s]["nodes_mean"] for s in paper}})
    return sorted(out, key=lambda r: (not r["inside"], r["gap"]))
