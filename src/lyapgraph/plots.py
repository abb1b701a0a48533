"""Every figure of the paper: values in, artists out.

Each function draws on the ``ax`` it is given from values the library produced (a
:class:`~lyapgraph.planner.ControllerGraph`, a :class:`~lyapgraph.execute.Trajectory`, node
curves) and returns the artists it added. Styles follow the paper's legends: goal red cross,
start green/yellow/cyan crosses, node centers blue dots, regions shaded blue, the union R_k
dashed, edges black, obstacle red circle, clearance dashed black circle, bound black square.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle, Ellipse, FancyArrowPatch, Rectangle

from . import system
from .execute import Trajectory
from .node import Node
from .params import SystemParams
from .planner import ControllerGraph

START_COLORS = ("tab:green", "gold", "c")
BLUE = "tab:blue"


def plot_potential(ax: Axes, sys: SystemParams, n: int = 101) -> list[Any]:
    """fig:system (left): contour map of h over the box."""
    g = np.linspace(-sys.bound, sys.bound, n)
    X, Y = np.meshgrid(g, g)
    H = system.potential(np.stack([X.ravel(), Y.ravel()], -1), sys).reshape(X.shape)
    cs = ax.contourf(X, Y, H, levels=20, cmap="viridis")
    lines = ax.contour(X, Y, H, levels=20, colors="k", linewidths=0.3)
    ax.set(xlabel="$x_1$", ylabel="$x_2$", title="potential $h(x)$", aspect="equal")
    return [cs, lines]


def plot_vector_field(ax: Axes, sys: SystemParams, n: int = 21) -> list[Any]:
    """fig:system (right): the drift f = grad h as arrows, colored by magnitude."""
    g = np.linspace(-sys.bound, sys.bound, n)
    X, Y = np.meshgrid(g, g)
    F = system.drift(np.stack([X.ravel(), Y.ravel()], -1), sys)
    mag = np.linalg.norm(F, axis=1)
    q = ax.quiver(X.ravel(), Y.ravel(), F[:, 0], F[:, 1], mag, cmap="viridis")
    ax.set(xlabel="$x_1$", ylabel="$x_2$", title="vector field $f = \\nabla h$",
           aspect="equal", xlim=(-sys.bound * 1.05, sys.bound * 1.05),
           ylim=(-sys.bound * 1.05, sys.bound * 1.05))
    return [q]


def _band(ax: Axes, x: np.ndarray, ys: np.ndarray, label: str) -> list[Any]:
    mean, lo, hi = np.nanmean(ys, 0), np.nanmin(ys, 0), np.nanmax(ys, 0)
    fill = ax.fill_between(x, lo, hi, color="0.6", alpha=0.5, lw=0, label="min-max")
    (line,) = ax.plot(x, mean, color="k", lw=1.5, label=label)
    return [fill, line]


def plot_rewards(ax: Axes, grid: np.ndarray, rewards: np.ndarray, title: str = "") -> list[Any]:
    """fig:tr / fig:gr: mean episode reward across nodes, with the min-max band."""
    arts = _band(ax, grid, rewards, f"mean of {len(rewards)} nodes")
    ax.set(xlabel="timesteps", ylabel="episode reward", title=title)
    ax.legend(loc="lower right", fontsize="small")
    return arts


def plot_losses(ax: Axes, losses: np.ndarray, title: str = "") -> list[Any]:
    """fig:tv / fig:gv: Lyapunov risk per epoch across nodes (log scale), mean and band."""
    floor = np.where(losses > 0, losses, np.nan)
    arts = _band(ax, np.arange(1, losses.shape[1] + 1), floor, f"mean of {len(losses)} nodes")
    ax.set(xlabel="epoch", ylabel="Lyapunov risk", yscale="log", title=title)
    ax.legend(loc="upper right", fontsize="small")
    return arts


def plot_bound(ax: Axes, bound: float) -> list[Any]:
    r = Rectangle((-bound, -bound), 2 * bound, 2 * bound, fill=False, ec="k", lw=1.5)
    ax.add_patch(r)
    ax.set(xlim=(-bound * 1.08, bound * 1.08), ylim=(-bound * 1.08, bound * 1.08),
           aspect="equal", xlabel="$x_1$", ylabel="$x_2$")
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
    """Shaded node regions, the dashed outline of their union R_k, and the centers."""
    arts: list[Any] = []
    eq, r = graph.equilibria, graph.radii
    for i in ids:
        arts.append(ax.add_patch(Circle(eq[i], r[i], color=BLUE, alpha=0.12, lw=0)))
    if len(ids):
        g = np.linspace(-graph.bound * 1.5, graph.bound * 1.5, 301)
        X, Y = np.meshgrid(g, g)
        P = np.stack([X.ravel(), Y.ravel()], -1)
        ii = np.asarray(ids)
        d = np.min(np.linalg.norm(P[:, None] - eq[ii][None], axis=-1) - r[ii][None], axis=1)
        arts.append(ax.contour(X, Y, d.reshape(X.shape), levels=[0.0], colors=BLUE,
                               linestyles="--", linewidths=1.0))
        c = graph.centers[ii]
        arts.append(ax.plot(c[:, 0], c[:, 1], "o", color=BLUE, ms=3.5, zorder=4)[0])
    return arts


def plot_edges(ax: Axes, graph: ControllerGraph, ids: Sequence[int], arrows: bool = False,
               highlight: Sequence[int] = ()) -> list[Any]:
    """Black tree/graph edges among ``ids``; the node path ``highlight`` drawn thick."""
    keep = set(ids)
    eq = graph.equilibria
    arts: list[Any] = []
    hl = set(zip(highlight[:-1], highlight[1:]))
    for j, i in graph.edges():
        if j in keep and i in keep:
            on = (j, i) in hl
            if arrows:
                arts.append(ax.add_patch(FancyArrowPatch(
                    eq[j], eq[i], arrowstyle="-|>", mutation_scale=6 if not on else 9,
                    color="k", lw=0.4 if not on else 2.2, shrinkA=2, shrinkB=2, zorder=3)))
            else:
                arts.append(ax.plot(*zip(eq[j], eq[i]), color="k", lw=0.8 if not on else 2.4,
                                    zorder=3)[0])
    return arts


def plot_points(ax: Axes, goal: Sequence[float] | None, starts: Sequence[Sequence[float]] = ()
                ) -> list[Any]:
    arts: list[Any] = []
    if goal is not None:
        arts.append(ax.plot(goal[0], goal[1], "x", color="tab:red", ms=9, mew=2.5, zorder=6)[0])
    for k, s in enumerate(starts):
        arts.append(ax.plot(s[0], s[1], "x", color=START_COLORS[k % 3], ms=9, mew=2.5,
                            zorder=6)[0])
    return arts


def plot_path(ax: Axes, graph: ControllerGraph, path: Sequence[int], color: str = "k"
              ) -> list[Any]:
    """A planned node path as a thick line through the equilibria, in the start's color."""
    eq = graph.equilibria[list(path)]
    return ax.plot(eq[:, 0], eq[:, 1], "-", color=color, lw=3.0, alpha=0.45, zorder=3)


def plot_trajectory(ax: Axes, tr: Trajectory, color: str = "tab:green") -> list[Any]:
    (line,) = ax.plot(tr.x[:, 0], tr.x[:, 1], color=color, lw=1.8, zorder=5)
    return [line]


def plot_controller(ax: Axes, graph: ControllerGraph, upto: int | None = None,
                    path: Sequence[int] | None = None, arrows: bool = False,
                    goal: Sequence[float] | None = None, starts: Sequence[Sequence[float]] = (),
                    title: str = "") -> list[Any]:
    """A snapshot of the first ``upto`` nodes (all by default). With ``path``, only the path's
    nodes and edges are drawn for a tree (pruned), or the path is highlighted on a graph."""
    n = len(graph.nodes) if upto is None else min(upto, len(graph.nodes))
    ids = list(range(n))
    if path is not None and graph.kind == "tree":
        ids = list(path)
    arts = plot_bound(ax, graph.bound) + plot_obstacles(ax, graph) + plot_regions(ax, graph, ids)
    arts += plot_edges(ax, graph, ids, arrows, highlight=path or ())
    arts += plot_points(ax, goal, starts)
    ax.set_title(title)
    return arts


def plot_audit(ax: Axes, audits: dict[str, dict[str, Any]]) -> list[Any]:
    """Per-node pass shares (ball vs sublevel set) of each scenario's audit, as strip plots."""
    arts: list[Any] = []
    rng = np.random.default_rng(0)   # jitter only: a fixed draw keeps the figure reproducible
    for k, (name, a) in enumerate(audits.items()):
        for off, key, color in ((-0.15, "ball_pass", BLUE), (0.15, "sublevel_pass", "tab:orange")):
            v = np.array([n[key] for n in a["nodes"] if key in n])
            if len(v):
                x = k + off + rng.uniform(-0.06, 0.06, len(v))
                arts.append(ax.plot(x, v, "o", color=color, ms=3, alpha=0.7,
                                    label=key.replace("_pass", "") if k == 0 else None)[0])
                arts.append(ax.plot([k + off - 0.1, k + off + 0.1], [v.mean()] * 2, "-",
                                    color="k", lw=2)[0])
    ax.set_xticks(range(len(audits)), list(audits))
    ax.set(ylabel="share of rollouts that converge\nwithout leaving the region",
           ylim=(-0.05, 1.05), title="Soundness audit per node (bar: mean)")
    ax.legend(loc="lower left", fontsize="small")
    return arts


def lyapunov_values(node: Node, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """The node's Lyapunov net V on a grid (float32, as fitted)."""
    import torch
    pts = torch.as_tensor(np.stack([X.ravel(), Y.ravel()], -1), dtype=torch.float32)
    with torch.no_grad():
        return node.lyapunov(pts).double().numpy().reshape(X.shape)


def plot_boxes(ax: Axes, lo: np.ndarray, hi: np.ndarray, kind: np.ndarray) -> list[Any]:
    """A proof's branch-and-bound boxes, faint: grey where V >= c (outside the set), green
    where its decrease is proved, orange in the terminal set."""
    colors = np.array(["0.75", "tab:green", "tab:orange"], dtype=object)
    order = {0: 0, 2: 1, 1: 2}                       # verify.OUT, DECREASE, TERMINAL
    rects = [Rectangle(tuple(a), *(b - a)) for a, b in zip(lo, hi)]
    pc = PatchCollection(rects, facecolor="none", lw=0.25, alpha=0.5,
                         edgecolor=[colors[order[int(k)]] for k in kind])
    ax.add_collection(pc)
    return [pc]


def plot_proof(ax: Axes, node: Node, row: dict[str, Any], boxes: dict[str, np.ndarray] | None
               = None, color: str = "tab:purple") -> list[Any]:
    """One node's proof against its claim: the paper's sampled ball of radius eta (dashed),
    the proved quadratic funnel E_g (ellipse) and the proved set of the paper's V, S_c (the
    contour V = c, dotted), the inscribed ball the planner may trust (solid), and, with
    ``boxes`` (keys lo, hi, kind), the branch and bound's boxes."""
    eq = np.asarray(node.equilibrium)
    arts: list[Any] = []
    if boxes is not None:
        arts += plot_boxes(ax, boxes["lo"], boxes["hi"], boxes["kind"])
    arts.append(ax.add_patch(Circle(eq, node.radius, fill=False, ec="k", ls="--", lw=1.0)))
    q = row["quadratic"]
    if q["proved"]:
        w, v = np.linalg.eigh(np.asarray(q["P"]))
        ang = np.degrees(np.arctan2(v[1, 0], v[0, 0]))
        arts.append(ax.add_patch(Ellipse(q["center"], 2 * np.sqrt(q["g"] / w[0]),
                                         2 * np.sqrt(q["g"] / w[1]), angle=ang, fill=False,
                                         ec=color, lw=1.6)))
    n = row["neural"]
    if n["proved"]:
        r = 1.6 * node.radius
        g = np.linspace(-r, r, 241)
        X, Y = np.meshgrid(eq[0] + g, eq[1] + g)
        arts.append(ax.contour(X, Y, lyapunov_values(node, X, Y), levels=[n["c"]],
                               colors=[color], linestyles=":", linewidths=1.3))
    if row["r_in"] > 0:
        arts.append(ax.add_patch(Circle(eq, row["r_in"], color=color, alpha=0.15, lw=0)))
    arts.append(ax.plot(*eq, "o", color=color, ms=3)[0])
    return arts
