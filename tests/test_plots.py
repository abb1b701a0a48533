"""Figure regression: every plot function against a committed baseline image (pytest-mpl).

The inputs are small fixture builds committed under tests/fixtures (made on the smoke
parameters: controller.json, trajectories, node folders without the SB3 zip), so a change that
alters a figure fails here. Regenerate baselines deliberately with
``pytest tests/test_plots.py --mpl-generate-path=tests/baseline``.
"""

import dataclasses
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from lyapgraph.kit import workflows  # noqa: E402
from lyapgraph.report import plots  # noqa: E402
from lyapgraph.kit.results import load_audit, load_build, verify_report  # noqa: E402

FIX = Path(__file__).parent / "fixtures"


@pytest.fixture(scope="module")
def tree(tiny):
    b = load_build(FIX / "tpc", tiny)
    return b.graph, [r.trajectory for r in b.runs], b.metrics


@pytest.fixture(scope="module")
def graph(tiny):
    b = load_build(FIX / "gpc", tiny)
    return b.graph, [r.trajectory for r in b.runs], b.metrics


def fig_ax(w=5, h=5):
    fig, ax = plt.subplots(figsize=(w, h), dpi=80)
    return fig, ax


@pytest.mark.mpl_image_compare
def test_fig_system(params):
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 4), dpi=80)
    plots.plot_potential(a, params.system, n=41)
    plots.plot_vector_field(b, params.system, n=11)
    return fig


@pytest.mark.mpl_image_compare
def test_fig_training(tree):
    graph = tree[0]
    fig, (a, b) = plt.subplots(2, 1, figsize=(5, 6), dpi=80)
    grid, R = workflows.reward_matrix(graph.nodes, n=50)
    plots.plot_rewards(a, grid, R, "rewards")
    plots.plot_losses(b, np.array([n.lyapunov_loss for n in graph.nodes]), "risk")
    return fig


@pytest.mark.mpl_image_compare
def test_fig_tree_snapshot_and_trajectory(tree, tiny):
    graph, trajs, *_ = tree
    q = tiny.scenarios["tpc"].queries[0]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 4.5), dpi=80)
    plots.plot_controller(a, graph, upto=2, goal=q.goal, starts=q.starts, title="snapshot")
    plots.plot_controller(b, graph, path=list(trajs[0].path), goal=q.goal, starts=q.starts)
    plots.plot_trajectory(b, graph.system, trajs[0])
    return fig


@pytest.mark.mpl_image_compare
def test_fig_graph_queries(graph, tiny):
    graph, trajs, *_ = graph
    q = tiny.scenarios["gpc"].queries[0]
    fig, ax = fig_ax()
    plots.plot_controller(ax, graph, arrows=True, goal=q.goal, starts=q.starts)
    for i, tr in enumerate(trajs):
        plots.plot_path(ax, graph, tr.path, plots.START_COLORS[i % 3])
        plots.plot_trajectory(ax, graph.system, tr, plots.START_COLORS[i % 3])
    return fig


@pytest.mark.mpl_image_compare
def test_fig_funnel(tree):
    graph, trajs, *_ = tree
    fig = plt.figure(figsize=(9, 4), dpi=80)
    a = fig.add_subplot(1, 2, 1, projection="3d")
    b = fig.add_subplot(1, 2, 2)
    plots.plot_funnels(a, b, graph, trajs[0], range(len(trajs[0].path)), n=31)
    return fig


DENSITY = [{"scenario": "tpc", "eta_ub": eta, "rho": rho, "rim": 0.0,
            "nodes_mean": 40 / rho / eta, "nodes_min": 36 / rho / eta,
            "nodes_max": 44 / rho / eta} for eta in (2.0, 2.9)
           for rho in np.round(np.arange(eta / 2 + 0.1, eta, 0.1), 2)]


@pytest.mark.mpl_image_compare
def test_fig_density():
    fig, ax = fig_ax(5, 4)
    plots.plot_density(ax, DENSITY, "tpc", paper=12, chosen=(2.0, 1.5, 0.0))
    return fig


def test_density_marks_the_default_and_the_paper():
    fig, ax = fig_ax()
    plots.plot_density(ax, DENSITY, "tpc", paper=12, chosen=(2.0, 1.5, 0.0))
    labels = ax.get_legend_handles_labels()[1]
    assert "default" in labels and "paper: 12" in labels
    star = [ln for ln in ax.lines if ln.get_marker() == "*"][0]
    assert star.get_xdata()[0] == 1.5 and star.get_ydata()[0] == pytest.approx(40 / 1.5 / 2.0)
    plt.close(fig)


def test_reward_band_ends_where_training_stopped():
    """A curve is NaN past its node's last rollout (not held flat), so the band and the mean
    are over the nodes still training."""
    from conftest import fake_node
    import dataclasses
    from lyapgraph.node.ppo import TrainingCurve
    a, b = fake_node([0.0, 0.0]), fake_node([1.0, 0.0])
    a = dataclasses.replace(a, curve=TrainingCurve(np.array([1.0, 2.0]), np.array([-4.0, -2.0]),
                                                   np.zeros(1), np.zeros(1), True))
    b = dataclasses.replace(b, curve=TrainingCurve(np.array([1.0, 2.0, 3.0, 4.0]),
                                                   np.array([-6.0, -4.0, -2.0, -1.0]),
                                                   np.zeros(1), np.zeros(1), False))
    grid, R = workflows.reward_matrix([a, b], n=7)          # 0, 2/3, ..., 4
    np.testing.assert_array_equal(np.isfinite(R[0]), (grid >= 1) & (grid <= 2))
    np.testing.assert_array_equal(np.isfinite(R[1]), grid >= 1)
    fig, ax = fig_ax()
    plots.plot_rewards(ax, grid, R, budget=10.0)
    assert ax.get_xlim() == (0.0, 10.0)
    plt.close(fig)


@pytest.mark.mpl_image_compare
def test_fig_audit():
    audits = {s: load_audit(FIX / s / "audit.json") for s in ("tpc", "gpc")}
    fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3.5), dpi=80, layout="constrained")
    plots.plot_audit(a, b, audits)
    return fig


def test_plot_functions_return_their_artists(tree):
    graph = tree[0]
    fig, ax = fig_ax()
    arts = plots.plot_controller(ax, graph)
    assert arts and all(a is not None for a in arts)
    # nodes, regions, union outline, bound: the figure holds what the function says it drew
    assert len(ax.patches) >= len(graph.nodes) + 1
    plt.close(fig)


def test_the_proof_figure_draws_the_proved_sets_and_the_table_counts_them(graph, tiny,
                                                                          tmp_path):
    from matplotlib.patches import Circle, Ellipse

    from lyapgraph.report import tables
    g = graph[0]
    result = workflows.verify_build(g, tiny, "gpc", tmp_path / "proofs")
    report = verify_report(dataclasses.asdict(result))
    i = next(k for k, r in enumerate(report.nodes) if r.proved)     # the fixture proves some
    leaves = workflows.proof_leaves(g, tiny, i)
    row = report.nodes[i]
    assert len(leaves["quadratic_lo"]) == len(leaves["quadratic_kind"])
    fig, ax = fig_ax()
    boxes = {"lo": leaves["quadratic_lo"], "hi": leaves["quadratic_hi"],
             "kind": leaves["quadratic_kind"]}
    plots.plot_proof(ax, g.system, g.nodes[i], row, boxes)
    (ell,) = [a for a in ax.patches if isinstance(a, Ellipse) and not isinstance(a, Circle)]
    lam = np.linalg.eigvalsh(np.asarray(row.quadratic.P))
    assert ell.width == pytest.approx(2 * np.sqrt(row.quadratic.g / lam[0]))
    radii = sorted(c.radius for c in ax.patches if isinstance(c, Circle))
    assert radii == pytest.approx(sorted([row.r_in, g.nodes[i].radius]))
    assert len(ax.collections[0].get_paths()) == len(boxes["lo"])    # every box drawn
    plt.close(fig)
    text = tables.verify_table({"gpc": report.summary})
    sm = result.summary
    assert f"{sm['nodes_proved']}/{sm['nodes']}" in text and "gpc" in text
    assert f"{sm['edges_proved']}/{sm['edges']}" in text


def test_an_n_d_system_is_drawn_in_its_plane():
    """A 3-state system drawn in its plane (x1, x3): balls, centres, edges, points, the box,
    the trajectory, the projected funnel ellipsoid and V's slice, and the axes' names."""
    from conftest import fake_node
    from linear_system import Linear3
    from matplotlib.patches import Circle, Ellipse
    from lyapgraph.checks.reports import (NeuralCertificate, NodeProof, QuadraticCertificate)
    from lyapgraph.planning.execute import Trajectory
    from lyapgraph.planning.planner import ControllerGraph

    @dataclasses.dataclass(frozen=True)
    class Side(Linear3):
        plane = (0, 2)
        state_names = ("x1", "x2", "theta")

    system = Side(rate=1.0, damping=0.5, decay=1.0, u_max=1.0, bound=3.0, dt=0.01,
                  rest_margin=0.1)
    centers = np.array([[0.0, 0.5, 1.0], [1.0, -0.5, 0.2], [-1.0, 1.0, -0.8]])
    nodes = [fake_node(c, radius=1.2) for c in centers]
    graph = ControllerGraph("graph", system, (), "verified", nodes, [None] * 3,
                            {tuple(centers[0]): 0}, [], ["a", "b", "c"], {}, [1.2] * 3)
    goal, start = (0.0, 0.5, 1.0), (1.0, -1.0, 0.5)
    fig, ax = fig_ax()
    plots.plot_controller(ax, graph, goal=goal, starts=[start])
    rect = [p for p in ax.patches if type(p).__name__ == "Rectangle"][0]
    assert rect.get_xy() == (-3.0, -3.0) and rect.get_width() == rect.get_height() == 6.0
    assert ax.get_xlabel() == "$x_1$" and ax.get_ylabel() == "$\\theta$"
    discs = sorted(tuple(c.center) for c in ax.patches if isinstance(c, Circle))
    assert discs == sorted(map(tuple, centers[:, [0, 2]]))
    (dots,) = [ln for ln in ax.lines if ln.get_marker() == "o"]
    np.testing.assert_array_equal(dots.get_xdata(), centers[:, 0])
    np.testing.assert_array_equal(dots.get_ydata(), centers[:, 2])
    crosses = [(ln.get_xdata()[0], ln.get_ydata()[0]) for ln in ax.lines
               if ln.get_marker() == "x"]
    assert crosses == [(0.0, 1.0), (1.0, 0.5)]
    x = np.stack([np.linspace(1, 0, 5), np.linspace(-1, 0.5, 5), np.linspace(0.5, 1, 5)], -1)
    tr = Trajectory(np.arange(5) * 0.01, x, np.zeros((5, 1)), np.zeros(5, dtype=int), (0,),
                    True, False, 0.0)
    (line,) = plots.plot_trajectory(ax, system, tr)
    np.testing.assert_array_equal(line.get_xydata(), x[:, [0, 2]])
    plt.close(fig)

    # the funnel: an ellipsoid's projection is the ellipse that holds every projected point
    # of its surface and touches the farthest; V = |x - eq|^2's slice at c is a circle
    L = np.array([[2.0, 0.0, 0.0], [0.6, 1.5, 0.0], [-0.4, 0.3, 1.1]])
    P, g, eq = L @ L.T, 0.8, centers[0]
    row = NodeProof(0, 1.2, 0.5, True, NeuralCertificate(True, 0.49, 0.7),
                    QuadraticCertificate(True, g, tuple(eq), tuple(map(tuple, P))))
    fig, ax = fig_ax()
    plots.plot_proof(ax, system, nodes[0], row)
    (ell,) = [a for a in ax.patches if isinstance(a, Ellipse) and not isinstance(a, Circle)]
    d = np.random.default_rng(0).standard_normal((4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    surface = eq + np.sqrt(g) * np.linalg.solve(L.T, d.T).T        # x^T P x = g
    th = np.radians(ell.angle)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    y = (surface[:, [0, 2]] - ell.center) @ R
    q = (2 * y[:, 0] / ell.width) ** 2 + (2 * y[:, 1] / ell.height) ** 2
    assert q.max() <= 1 + 1e-9 and q.max() > 0.999
    ring = np.concatenate([p.vertices for p in ax.collections[0].get_paths()])
    np.testing.assert_allclose(np.linalg.norm(ring - eq[[0, 2]], axis=1), 0.7, atol=0.01)
    plt.close(fig)
