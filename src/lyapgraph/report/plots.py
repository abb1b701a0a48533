"""Every figure of the paper: values in, artists out.

Each function draws on the ``ax`` it is given from values the library produced (a
:class:`~lyapgraph.planning.planner.ControllerGraph`, a
:class:`~lyapgraph.planning.execute.Trajectory`, node curves, the typed audit and
verification of :mod:`lyapgraph.checks.reports`) and returns the artists it added. States of
any dimension are drawn in the system's plane (``system.plane``, :meth:`System.project`),
the axes named by its ``state_names``. Styles follow the paper's legends: goal red cross,
start green/yellow/cyan crosses, node centers blue dots, regions shaded blue, the union R_k
dashed, edges black, obstacle red circle, clearance dashed black circle, bound black square.
"""

from __future__ import annotations

import re
import warnings
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle, Ellipse, FancyArrowPatch, Rectangle

from ..checks.reports import AuditReport, NodeProof
from ..node.synthesis import Node
from ..planning.execute import Trajectory
from ..planning.planner import ControllerGraph
from ..systems import System

START_COLORS = ("tab:green", "gold", "c")
BLUE = "tab:blue"


def _plane_grid(system: System, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X, Y over the drawn plane of the box and the states there (others at the box's
    centre): n points per axis."""
    (i, j), mid = system.plane, (system.lo + system.hi) / 2
    X, Y = np.meshgrid(np.linspace(system.lo[i], system.hi[i], n),
                       np.linspace(system.lo[j], system.hi[j], n))
    S = np.tile(mid, (X.size, 1))
    S[:, i], S[:, j] = X.ravel(), Y.ravel()
    return X, Y, S


def _label(system: System, i: int) -> str:
    """Coordinate i's axis label: the system's own where it has one, else its name in TeX."""
    labels = system.state_labels
    return labels[i] if labels is not None else f"${_tex(system.state_names[i])}$"


def _plane_labels(system: System) -> dict[str, str]:
    i, j = system.plane
    return {"xlabel": _label(system, i), "ylabel": _label(system, j)}


def _tex(name: str) -> str:
    """x1 -> x_1, theta -> \\theta: a coordinate's name as TeX math."""
    m = re.fullmatch(r"([A-Za-z]+)(\d*)", name)
    if not m:
        return name
    base = m.group(1)
    base = "\\" + base if base in ("theta", "omega", "phi", "psi") else base
    return f"{base}_{m.group(2)}" if m.group(2) else base


def plot_potential(ax: Axes, system: System, n: int = 101) -> list[Any]:
    """fig:system (left): contour map of the system's scalar field (the paper's h) over the
    drawn plane."""
    X, Y, S = _plane_grid(system, n)
    H = system.scalar_field(S).reshape(X.shape)
    cs = ax.contourf(X, Y, H, levels=20, cmap="viridis")
    lines = ax.contour(X, Y, H, levels=20, colors="k", linewidths=0.3)
    ax.set(**_plane_labels(system), title="potential $h(x)$", aspect="equal")
    return [cs, lines]


def plot_vector_field(ax: Axes, system: System, n: int = 21) -> list[Any]:
    """fig:system (right): the unforced field F(x, 0) (the paper's drift f = grad h) in the
    drawn plane as arrows, colored by magnitude."""
    X, Y, S = _plane_grid(system, n)
    F = system.project(system.unforced(S))
    mag = np.linalg.norm(F, axis=1)
    q = ax.quiver(X.ravel(), Y.ravel(), F[:, 0], F[:, 1], mag, cmap="viridis")
    (i, j), mid, half = system.plane, (system.lo + system.hi) / 2, (system.hi - system.lo) / 2
    ax.set(**_plane_labels(system), title="vector field $f = \\nabla h$", aspect="equal",
           xlim=(mid[i] - half[i] * 1.05, mid[i] + half[i] * 1.05),
           ylim=(mid[j] - half[j] * 1.05, mid[j] + half[j] * 1.05))
    return [q]


def _band(ax: Axes, x: np.ndarray, ys: np.ndarray, label: str, color: str = "k",
          band: str = "0.6", band_label: str = "min-max") -> list[Any]:
    """Mean line and min-max band over the rows, NaN ignored (an all-NaN column: a gap)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # all-NaN columns give NaN
        mean, lo, hi = np.nanmean(ys, 0), np.nanmin(ys, 0), np.nanmax(ys, 0)
    fill = ax.fill_between(x, lo, hi, color=band, alpha=0.5, lw=0, label=band_label)
    (line,) = ax.plot(x, mean, color=color, lw=1.5, label=label)
    return [fill, line]


def plot_rewards(ax: Axes, grid: np.ndarray, rewards: np.ndarray, title: str = "",
                 budget: float | None = None, warm: np.ndarray | None = None) -> list[Any]:
    """fig:tr / fig:gr: mean episode reward across the nodes still training (NaN past a
    node's last rollout: an early-stopped curve ends where it stopped), the min-max band, and
    on a second axis how many nodes are still training. ``budget``: the x axis runs to the
    paper's budget of PPO steps, so the early stop shows as curves that end. ``warm``: which
    rows are warm-started nodes (``node.init: nearest``); they get a band of their own, so the
    cold nodes' curve is the paper's from-scratch training."""
    warm = np.zeros(len(rewards), bool) if warm is None else np.asarray(warm, bool)
    arts: list[Any] = []
    if (~warm).any():
        k = int((~warm).sum())
        arts += _band(ax, grid, rewards[~warm],
                      f"mean over the nodes training ({k} node{'s' * (k != 1)}"
                      + (" from scratch)" if warm.any() else ")"))
    if warm.any():
        arts += _band(ax, grid, rewards[warm],
                      f"warm-started nodes ({int(warm.sum())}), mean", color="tab:orange",
                      band="tab:orange", band_label="warm min-max")
    ax.set(xlabel="timesteps", ylabel="episode reward", title=title)
    if budget is not None:
        ax.set_xlim(0, budget)
    twin = ax.twinx()
    training = np.sum(np.isfinite(rewards), axis=0)
    arts += twin.plot(grid, training, color="tab:purple", lw=1.0, ls=":",
                      label="nodes training (right axis)")
    twin.set(ylabel="nodes training", ylim=(0, len(rewards) * 1.05))
    twin.tick_params(axis="y", colors="tab:purple")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = twin.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="center right", fontsize="small")
    return arts


LOSS_LINTHRESH = 1e-4
"""The Lyapunov risk is drawn on a symlog axis, linear below this: an exact zero (the risk
is a sum of hinge terms) shows as zero, and float32 rounding noise far below it does not fill
decades of a log axis."""


def plot_losses(ax: Axes, losses: np.ndarray, title: str = "") -> list[Any]:
    """fig:tv / fig:gv: Lyapunov risk per epoch across nodes, mean and min-max band, on a
    symlog axis (:data:`LOSS_LINTHRESH`); zeros count in the mean as the zeros they are."""
    arts = _band(ax, np.arange(1, losses.shape[1] + 1), losses, f"mean of {len(losses)} nodes")
    ax.set_yscale("symlog", linthresh=LOSS_LINTHRESH)
    ax.set(xlabel="epoch", ylabel="Lyapunov risk", title=title, ylim=(0, None))
    ax.legend(loc="upper right", fontsize="small")
    return arts


def plot_bound(ax: Axes, system: System) -> list[Any]:
    """The state box's outline in the drawn plane, the axes set to it with a margin of 8%
    and labelled with the two coordinates' names."""
    (i, j), lo, hi = system.plane, system.lo, system.hi
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    r = Rectangle((lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], fill=False, ec="k", lw=1.5)
    ax.add_patch(r)
    ax.set(xlim=(mid[i] - half[i] * 1.08, mid[i] + half[i] * 1.08),
           ylim=(mid[j] - half[j] * 1.08, mid[j] + half[j] * 1.08), aspect="equal",
           **_plane_labels(system))
    return [r]


def plot_obstacles(ax: Axes, graph: ControllerGraph) -> list[Any]:
    arts: list[Any] = []
    for ob in graph.obstacles:
        arts.append(ax.add_patch(Circle(ob.center, ob.radius, color="tab:red", alpha=0.6,
                                        lw=0)))
        arts.append(ax.add_patch(Circle(ob.center, ob.clearance, fill=False, ec="k", ls="--",
                                        lw=1)))
    return arts


def plot_regions(ax: Axes, graph: ControllerGraph, ids: Sequence[int]) -> list[Any]:
    """Shaded node regions, the dashed outline of their union R_k, and the centers, projected
    onto the drawn plane: a ball projects to the disc of its radius, so the outline is the
    projection of the union."""
    arts: list[Any] = []
    system = graph.system
    eq, r = system.project(graph.equilibria), graph.radii
    for i in ids:
        arts.append(ax.add_patch(Circle(eq[i], r[i], color=BLUE, alpha=0.12, lw=0)))
    if len(ids):
        (a, b), mid, half = system.plane, (system.lo + system.hi) / 2, \
            (system.hi - system.lo) / 2
        X, Y = np.meshgrid(np.linspace(mid[a] - half[a] * 1.5, mid[a] + half[a] * 1.5, 301),
                           np.linspace(mid[b] - half[b] * 1.5, mid[b] + half[b] * 1.5, 301))
        P = np.stack([X.ravel(), Y.ravel()], -1)
        ii = np.asarray(ids)
        d = np.min(np.linalg.norm(P[:, None] - eq[ii][None], axis=-1) - r[ii][None], axis=1)
        arts.append(ax.contour(X, Y, d.reshape(X.shape), levels=[0.0], colors=BLUE,
                               linestyles="--", linewidths=1.0))
        c = system.project(graph.centers[ii])
        arts.append(ax.plot(c[:, 0], c[:, 1], "o", color=BLUE, ms=3.5, zorder=4)[0])
    return arts


def plot_edges(ax: Axes, graph: ControllerGraph, ids: Sequence[int], arrows: bool = False,
               highlight: Sequence[int] = (), muted: bool = False) -> list[Any]:
    """Black tree/graph edges among ``ids``; the node path ``highlight`` drawn thick.
    ``muted``: thin grey edges, a backdrop for paths and trajectories drawn over them."""
    keep = set(ids)
    eq = graph.system.project(graph.equilibria)
    arts: list[Any] = []
    hl = set(zip(highlight[:-1], highlight[1:]))
    color, lw = ("0.55", 0.4) if muted else ("k", 0.8)
    for j, i in graph.edges():
        if j in keep and i in keep:
            on = (j, i) in hl
            if arrows:
                arts.append(ax.add_patch(FancyArrowPatch(
                    eq[j], eq[i], arrowstyle="-|>", mutation_scale=6 if not on else 9,
                    color=color, lw=lw / 2 if not on else 2.2, shrinkA=2, shrinkB=2,
                    zorder=3)))
            else:
                arts.append(ax.plot(*zip(eq[j], eq[i]), color=color,
                                    lw=lw if not on else 2.4, zorder=3)[0])
    return arts


def plot_points(ax: Axes, system: System, goal: Sequence[float] | None,
                starts: Sequence[Sequence[float]] = ()) -> list[Any]:
    """The goal (red cross) and the starts (crosses in their colors), states of ``system``
    drawn in its plane, white-edged so they stay visible over shaded regions and lines."""
    arts: list[Any] = []
    edge = [patheffects.withStroke(linewidth=4.5, foreground="white")]
    if goal is not None:
        g = system.project(np.asarray(goal, dtype=np.float64))
        arts.append(ax.plot(g[0], g[1], "x", color="tab:red", ms=11, mew=2.8, zorder=7,
                            path_effects=edge)[0])
    for k, s in enumerate(starts):
        x = system.project(np.asarray(s, dtype=np.float64))
        arts.append(ax.plot(x[0], x[1], "x", color=START_COLORS[k % 3], ms=10, mew=2.6,
                            zorder=7, path_effects=edge)[0])
    return arts


def plot_path(ax: Axes, graph: ControllerGraph, path: Sequence[int], color: str = "k"
              ) -> list[Any]:
    """A planned (Dijkstra) node path: a wide translucent band through the equilibria with
    hollow circles at its nodes, in the start's color; the trajectory
    (:func:`plot_trajectory`) is the thin solid line drawn over it."""
    eq = graph.system.project(graph.equilibria[list(path)])
    return (ax.plot(eq[:, 0], eq[:, 1], "-", color=color, lw=7.0, alpha=0.3,
                    solid_capstyle="round", zorder=4)
            + ax.plot(eq[:, 0], eq[:, 1], "o", color=color, ms=6.5, mfc="white", mew=1.6,
                      zorder=4))


def plot_trajectory(ax: Axes, system: System, tr: Trajectory, color: str = "tab:green"
                    ) -> list[Any]:
    """The closed-loop trajectory of ``system`` in its drawn plane: a thin solid line,
    dark-edged so it reads over its path."""
    xy = system.project(tr.x)
    (line,) = ax.plot(xy[:, 0], xy[:, 1], color=color, lw=1.5, zorder=5,
                      path_effects=[patheffects.withStroke(linewidth=2.6, foreground="0.15")])
    return [line]


def plot_controller(ax: Axes, graph: ControllerGraph, upto: int | None = None,
                    path: Sequence[int] | None = None, arrows: bool = False,
                    goal: Sequence[float] | None = None, starts: Sequence[Sequence[float]] = (),
                    title: str = "", muted: bool = False) -> list[Any]:
    """A snapshot of the first ``upto`` nodes (all by default). With ``path``, only the path's
    nodes and edges are drawn for a tree (pruned), or the path is highlighted on a graph.
    ``muted``: grey edges, for panels whose paths and trajectories are drawn on top."""
    n = len(graph.nodes) if upto is None else min(upto, len(graph.nodes))
    ids = list(range(n))
    if path is not None and graph.kind == "tree":
        ids = list(path)
    arts = plot_bound(ax, graph.system) + plot_obstacles(ax, graph) + plot_regions(ax, graph,
                                                                                   ids)
    arts += plot_edges(ax, graph, ids, arrows, highlight=path or (), muted=muted)
    arts += plot_points(ax, graph.system, goal, starts)
    ax.set_title(title)
    return arts


def _pooled(a: AuditReport, key: str) -> tuple[int, int, float] | None:
    """(passed, rollouts, one-sided 95% lower bound) of a region's pooled audit, or None."""
    sm = a.summary
    n, lo = getattr(sm, f"{key}_rollouts"), getattr(sm, f"{key}_pass_lower95")
    if not n or lo is None:
        return None
    return getattr(sm, f"{key}_passed"), n, lo


def plot_audit(ax_share: Axes, ax_time: Axes, audits: Mapping[str, AuditReport]) -> list[Any]:
    """The soundness audit of each scenario. ``ax_share``: the pooled share of rollouts that
    converge without leaving the region (the paper's ball, the sublevel set) with its
    one-sided 95% lower confidence bound, labelled passed/rollouts. ``ax_time``: the
    distribution of the time a ball rollout takes to come within the audit's tol of the
    equilibrium (violins: all rollouts of all nodes; bar: the median)."""
    arts: list[Any] = []
    names = list(audits)
    lowest = 0.96
    for k, name in enumerate(names):
        for off, key, color in ((-0.12, "ball", BLUE), (0.12, "sublevel", "tab:orange")):
            pooled = _pooled(audits[name], key)
            if pooled is None:
                continue
            passed, n, lo = pooled
            share = passed / n
            lowest = min(lowest, lo - 0.01)
            arts.append(ax_share.errorbar([k + off], [share], yerr=[[share - lo], [0]],
                                          fmt="o", color=color, capsize=4, ms=5,
                                          label=key if k == 0 else None))
            arts.append(ax_share.annotate(f"{passed}/{n}\n$\\geq${100 * lo:.2f}%",
                                          (k + off, lo), textcoords="offset points",
                                          xytext=(-4 if off < 0 else 4, -2), va="top",
                                          ha="right" if off < 0 else "left", fontsize=7,
                                          color=color))
    ax_share.set_xticks(range(len(names)), names, fontsize="small")
    ax_share.set(ylabel="share of rollouts that converge\nwithout leaving the region",
                 ylim=(lowest, 1.004), xlim=(-0.6, len(names) - 0.4))
    ax_share.legend(loc="lower right", fontsize="small")
    times = [np.array([t for nd in audits[name].nodes for t in nd.ball_seconds if t >= 0])
             for name in names]
    shown = [(k, t) for k, t in enumerate(times) if len(t)]
    if shown:
        parts = ax_time.violinplot([t for _, t in shown], positions=[k for k, _ in shown],
                                   showmedians=True, showextrema=True, widths=0.7)
        for body in parts["bodies"]:
            body.set(facecolor=BLUE, alpha=0.35)
        arts.append(parts)
    ax_time.set_xticks(range(len(names)), names, fontsize="small")
    ax_time.set(ylabel="seconds to reach the equilibrium\n(ball rollouts)", ylim=(0, None),
                xlim=(-0.6, len(names) - 0.4))
    return arts


def lyapunov_at(node: Node, x: np.ndarray) -> np.ndarray:
    """The node's Lyapunov net V at states x (batch, n) (float32, as fitted) -> (batch,)."""
    import torch
    pts = torch.as_tensor(np.asarray(x), dtype=torch.float32)
    with torch.no_grad():
        return node.lyapunov(pts).double().numpy().reshape(len(pts))


def lyapunov_values(system: System, node: Node, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """V on a grid of the drawn plane through the node's equilibrium (X, Y: the plane's two
    coordinates; the others at the equilibrium's) -> X's shape."""
    (i, j) = system.plane
    S = np.tile(np.asarray(node.equilibrium, dtype=np.float64), (X.size, 1))
    S[:, i], S[:, j] = X.ravel(), Y.ravel()
    return lyapunov_at(node, S).reshape(X.shape)


def plot_boxes(ax: Axes, lo: np.ndarray, hi: np.ndarray, kind: np.ndarray) -> list[Any]:
    """A proof's branch-and-bound boxes (lo, hi: (N, 2) corners in the drawn plane), faint:
    grey where V >= c (outside the set), green where its decrease is proved, orange in the
    terminal set."""
    colors = np.array(["0.75", "tab:green", "tab:orange"], dtype=object)
    order = {0: 0, 2: 1, 1: 2}                       # verify.OUT, DECREASE, TERMINAL
    rects = [Rectangle(tuple(a), *(b - a)) for a, b in zip(lo, hi)]
    pc = PatchCollection(rects, facecolor="none", lw=0.25, alpha=0.5,
                         edgecolor=[colors[order[int(k)]] for k in kind])
    ax.add_collection(pc)
    return [pc]


def _plane_matrix(system: System, P: np.ndarray) -> np.ndarray:
    """The matrix of the ellipse {y^T Q y <= g} that the ellipsoid {x^T P x <= g} projects
    to in the drawn plane: Q = ((P^-1) restricted to the plane)^-1; in the plane itself, P's
    own entries in the plane's order (no inversion, the same numbers)."""
    ix = np.ix_(system.plane, system.plane)
    if len(P) == 2:
        return P[ix]
    return np.linalg.inv(np.linalg.inv(P)[ix])


def plot_proof(ax: Axes, system: System, node: Node, row: NodeProof,
               boxes: dict[str, np.ndarray] | None = None, color: str = "tab:purple",
               trust_ellipse: bool = False, cells: bool = False) -> list[Any]:
    """One node's proof against its claim, in the drawn plane: the paper's sampled ball of
    radius eta (dashed), the proved quadratic funnel E_g (an ellipse: the ellipsoid's
    projection) and the proved set of the paper's V, S_c (the contour V = c on the plane
    through the equilibrium, dotted), the inscribed ball the planner may trust (shaded; with
    ``trust_ellipse``, under ``verify.trust: ellipsoid``, E_g shaded too; with ``cells``,
    the proved cells of its basin proof shaded, :func:`plot_cells`), and, with ``boxes``
    (keys lo, hi, kind: the state boxes), the branch and bound's boxes."""
    eq = system.project(np.asarray(node.equilibrium, dtype=np.float64))
    arts: list[Any] = []
    if cells and getattr(row, "cells", None) is not None and row.proved:
        arts.append(plot_cells(ax, system, row.cells, color))
    if boxes is not None:
        arts += plot_boxes(ax, system.project(boxes["lo"]), system.project(boxes["hi"]),
                           boxes["kind"])
    arts.append(ax.add_patch(Circle(eq, node.radius, fill=False, ec="k", ls="--", lw=1.0)))
    q = row.quadratic
    if q.proved:
        w, v = np.linalg.eigh(_plane_matrix(system, np.asarray(q.P)))
        ang = np.degrees(np.arctan2(v[1, 0], v[0, 0]))
        arts.append(ax.add_patch(Ellipse(system.project(np.asarray(q.center)),
                                         2 * np.sqrt(q.g / w[0]), 2 * np.sqrt(q.g / w[1]),
                                         angle=ang, fill=False, ec=color, lw=1.6)))
        if trust_ellipse and row.proved:
            arts.append(ax.add_patch(Ellipse(system.project(np.asarray(q.center)),
                                             2 * np.sqrt(q.g / w[0]), 2 * np.sqrt(q.g / w[1]),
                                             angle=ang, color=color, alpha=0.15, lw=0)))
    n = row.neural
    if n.proved:
        r = 1.6 * node.radius
        g = np.linspace(-r, r, 241)
        X, Y = np.meshgrid(eq[0] + g, eq[1] + g)
        arts.append(ax.contour(X, Y, lyapunov_values(system, node, X, Y), levels=[n.c],
                               colors=[color], linestyles=":", linewidths=1.3))
    if row.r_in > 0:
        arts.append(ax.add_patch(Circle(eq, row.r_in, color=color, alpha=0.15, lw=0)))
    arts.append(ax.plot(*eq, "o", color=color, ms=3)[0])
    return arts


def plot_cells(ax: Axes, system: System, cells: Any, color: str = "tab:green",
               alpha: float = 0.22) -> Any:
    """A plane's proved cells (a :class:`~lyapgraph.checks.verify.cells.CellSet` over the
    state plane), shaded in ``color`` as one image over their grid."""
    from matplotlib.colors import ListedColormap
    if len(cells.shape) != 2:
        raise ValueError("plot_cells draws a grid over the plane (a 2-D system's cells)")
    lo, hi = system.project(np.asarray(cells.lo)), system.project(np.asarray(cells.hi))
    grid = cells.mask.reshape(cells.shape).T.astype(float)
    return ax.imshow(np.ma.masked_equal(grid, 0.0), origin="lower",
                     extent=(lo[0], hi[0], lo[1], hi[1]), cmap=ListedColormap([color]),
                     alpha=alpha, interpolation="nearest", aspect="auto", zorder=0.5)


FUNNEL_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown")


def _funnel_grid(system: System, node: Node, half: float, n: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V / c on an n x n grid of the drawn plane, of half-width ``half`` about the node's
    equilibrium."""
    eq = system.project(np.asarray(node.equilibrium, dtype=np.float64))
    g = np.linspace(-half, half, n)
    X, Y = np.meshgrid(eq[0] + g, eq[1] + g)
    return X, Y, lyapunov_values(system, node, X, Y) / node.level


def plot_funnels(ax3d: Any, ax: Axes, graph: ControllerGraph, tr: Trajectory,
                 hops: Sequence[int], n: int = 61) -> list[Any]:
    """fig:funnel, drawn from real nodes: the funnels of consecutive hops of an execution.

    ``ax3d`` (a 3-D axes): each node's V / c over its sublevel set {V < c} as a surface over
    the drawn plane (through the node's equilibrium), a funnel whose rim is the set's
    boundary; the trajectory (projected) rides the active node's surface (z = V_active(x) /
    c_active, at the trajectory's own states) and drops into the next funnel at each switch.
    ``ax``: the same funnels as nested sublevel sets {V < s c}, s = 1/4, 1/2, 1, over the
    plane, and the trajectory colored by the node in control, with the switching points
    (dots). ``hops``: indices into the trajectory's path."""
    arts: list[Any] = []
    system = graph.system
    ids = [tr.path[h] for h in hops]
    last: tuple[float, float, float] | None = None
    for k, i in enumerate(ids):
        node, color = graph.nodes[i], FUNNEL_COLORS[k % len(FUNNEL_COLORS)]
        X, Y, Z = _funnel_grid(system, node, 1.05 * node.radius, n)
        Zm = np.where(Z < 1.0, Z, np.nan)
        arts.append(ax3d.plot_surface(X, Y, Zm, color=color, alpha=0.22, lw=0,
                                      antialiased=False, rstride=1, cstride=1))
        arts.append(ax.contour(X, Y, Z, levels=[0.25, 0.5, 1.0], colors=[color],
                               linewidths=[0.8, 1.1, 1.8]))
        arts.append(ax.plot(*system.project(np.asarray(node.equilibrium, dtype=np.float64)),
                            "o", color=color, ms=4, zorder=5)[0])
        on = tr.active == i
        if on.any():
            xs = tr.x[on]
            v = lyapunov_at(node, xs) / node.level
            z = np.where(v <= 1.0, v, np.nan)      # on the funnel: inside its sublevel set
            xy = system.project(xs)
            arts.append(ax3d.plot(xy[:, 0], xy[:, 1], z, color="k", lw=2.0, zorder=10)[0])
            if last is not None and np.isfinite(z[0]):   # the handover: a drop to V_next
                arts.append(ax3d.plot([last[0], xy[0, 0]], [last[1], xy[0, 1]],
                                      [last[2], z[0]], color="k", ls=":", lw=1.4)[0])
            fin = np.flatnonzero(np.isfinite(z))
            last = (xy[-1, 0], xy[-1, 1], float(z[fin[-1]])) if len(fin) else None
            arts.append(ax.plot(xy[:, 0], xy[:, 1], color=color, lw=2.0, zorder=6)[0])
            arts.append(ax.plot(*xy[0], "o", color="k", ms=4, zorder=7)[0])
    labels = _plane_labels(system)
    ax3d.set(**labels, zlabel="$V / c$", zlim=(0, 1.05))
    ax3d.view_init(elev=32, azim=-60)
    ax.set(**labels, aspect="equal")
    return arts


def plot_density(ax: Axes, summary: Sequence[dict[str, Any]], scenario: str,
                 paper: float | None = None, chosen: tuple[float, float, float] | None = None,
                 rim: float = 0.0) -> list[Any]:
    """The density sweep of one scenario: nodes against rho, one line per eta_ub (mean over
    the draw seeds, band: min-max), at coverage rim ``rim`` (graphs with obstacles); the
    paper's count (dashed) and the chosen (eta_ub, rho, rim) (star)."""
    arts: list[Any] = []
    rows = [r for r in summary if r["scenario"] == scenario and r["nodes_mean"] is not None]
    rims = {r["rim"] for r in rows}
    use = rim if rim in rims else 0.0
    etas = sorted({r["eta_ub"] for r in rows})
    cmap = _shades(len(etas))
    for k, eta in enumerate(etas):
        rr = sorted((r for r in rows if r["eta_ub"] == eta and r["rim"] == use),
                    key=lambda r: r["rho"])
        x = np.array([r["rho"] for r in rr])
        arts.append(ax.fill_between(x, [r["nodes_min"] for r in rr],
                                    [r["nodes_max"] for r in rr], color=cmap[k], alpha=0.15,
                                    lw=0))
        arts += ax.plot(x, [r["nodes_mean"] for r in rr], "-o", color=cmap[k], ms=2.5,
                        lw=1.4, label=f"$\\eta_{{ub}}$ = {eta:g}")
    if paper is not None:
        arts.append(ax.axhline(paper, color="k", ls="--", lw=1.0, label=f"paper: {paper:g}"))
    if chosen is not None:
        match = [r for r in rows if (r["eta_ub"], r["rho"]) == chosen[:2] and r["rim"] == use]
        if match:
            arts += ax.plot([chosen[1]], [match[0]["nodes_mean"]], "*", color="k", ms=12,
                            label="default", zorder=6)
    ax.set(xlabel="$\\rho$", ylabel="nodes", ylim=(0, None))
    ax.legend(fontsize="x-small", loc="upper right")
    return arts


def _shades(n: int) -> list[Any]:
    """n colors of viridis, dark to light (one per eta_ub of the density figure)."""
    from matplotlib import colormaps
    cm = colormaps["viridis"]
    return [cm(0.1 + 0.75 * k / max(n - 1, 1)) for k in range(n)]


def _active_colors(tr: Trajectory, cmap: str) -> np.ndarray:
    """(T, 4): each sample's colour, the node in control's place along the path (first to
    last) through ``cmap``."""
    import matplotlib as mpl
    order = {k: i for i, k in enumerate(tr.path)}
    place = np.array([order.get(int(k), 0) for k in tr.active])
    return mpl.colormaps[cmap](place / max(len(tr.path) - 1, 1))


def plot_active(ax: Axes, system: System, tr: Trajectory, cmap: str = "viridis"
                ) -> list[Any]:
    """The closed-loop trajectory in the drawn plane, each stretch coloured by the node in
    control (its place along the path: first to last through ``cmap``), dark-edged."""
    from matplotlib.collections import LineCollection
    xy = system.project(tr.x)
    colors = _active_colors(tr, cmap)[:-1]
    segs = np.stack([xy[:-1], xy[1:]], 1)
    under = LineCollection(segs, colors="0.15", linewidths=3.0, zorder=5)
    over = LineCollection(segs, colors=colors, linewidths=1.8, zorder=6)
    return [ax.add_collection(under), ax.add_collection(over)]


def plot_time_series(axes: Sequence[Axes], system: System, tr: Trajectory,
                     cmap: str = "viridis", state_bounds: Sequence[int] = ()) -> list[Any]:
    """One panel per state coordinate and per input against time, the input's bound
    dashed (+-u_bound) and the samples coloured by the node in control as in
    :func:`plot_active`. ``axes``: state_dim + control_dim axes. ``state_bounds``: the state
    coordinates whose box edges are drawn dashed too (a speed against its bound)."""
    c = _active_colors(tr, cmap)
    arts: list[Any] = []
    names = [_label(system, i) for i in range(system.state_dim)] + \
        [f"${_tex(n)}$" for n in system.control_names]
    series = [tr.x[:, i] for i in range(system.state_dim)] + \
        [tr.u[:, j] for j in range(system.control_dim)]
    for k, (ax, y, name) in enumerate(zip(axes, series, names)):
        arts.append(ax.plot(tr.t, y, color="0.6", lw=0.8)[0])
        arts.append(ax.scatter(tr.t, y, c=c, s=3, zorder=3))
        if k >= system.state_dim:
            b = float(system.u_bound[k - system.state_dim])
            arts += [ax.axhline(b, color="tab:red", ls="--", lw=1.0),
                     ax.axhline(-b, color="tab:red", ls="--", lw=1.0)]
        elif k in state_bounds:
            arts += [ax.axhline(float(system.hi[k]), color="tab:red", ls="--", lw=1.0),
                     ax.axhline(float(system.lo[k]), color="tab:red", ls="--", lw=1.0)]
        ax.set_ylabel(name)
    axes[-1].set_xlabel("t [s]")
    return arts
