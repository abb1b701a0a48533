# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The torque-limited pendulum (fig:pendulum, fig:pendulum_time, fig:pendulum_graph, fig:pendulum_verified, tab:pendulum)
# The swing-up tree from hanging to upright over the phase plane, its funnels (the sampled
# ball dashed, the proved sets solid and dotted, the ball the planner may trust shaded), the
# trajectory coloured by the node in control; theta, omega / unit and the torque against
# time, the torque limit dashed; the graph over the rest line with its queries; the graph at
# u_max 0.75 and 6 built from proved sets only, with every node's proved cells; and the shares of
# the box each graph brings to upright, proved and simulated, beside the best published
# single certificate and our own single policy.

# %% tags=["parameters"]
system_dir = "systems/pendulum"
system_u6_dir = "systems/pendulum_u6"
params_file = "systems/params.yaml"
params_u6_file = "systems/params_u6.yaml"
params_u6v_file = "systems/params_u6_verified.yaml"
params_v_file = "systems/params_verified.yaml"
tree = "swing_up"
graph = "rest_graph"
shares = ["swing_up", "rest_graph", "rest_graph_obstacle"]
shares_u6 = ["rest_graph"]
verified_u6 = "rest_graph_verified"   # u_max 6, from proved sets only
verified = ["swing_up_verified", "rest_graph_verified", "rest_graph_obstacle_verified"]
verified_graph = "rest_graph_verified"  # u_max 0.75, from proved sets only (trust: cells)
anchors_file = "systems/anchors.yaml"

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import (load_anchors, load_audit, load_baseline_metrics, load_build,
                                   load_share, load_verify, read_params)

p = read_params(paths.root() / params_file)
p6 = read_params(paths.root() / params_u6_file)
p6v = read_params(paths.root() / params_u6v_file)
pv = read_params(paths.root() / params_v_file)
t_build = load_build(paths.data(system_dir, tree), p)
t_verify = load_verify(paths.data(system_dir, tree, "verify.json"))
g_build = load_build(paths.data(system_dir, graph), p)
anchors = load_anchors(paths.root() / anchors_file, "pendulum")


def share_row(folder, name, params, label):
    d = load_share(paths.data(folder, name, "share.json"))
    up = next(r for r in d["goals"] if r["goal"] == [0.0, 0.0])
    nodes = load_verify(paths.data(folder, name, "verify.json")).summary.nodes
    return {"name": label, "u_max": params.system.u_max, "nodes": nodes, **up}


def draw_queries(ax, build, query):
    """The trajectories of a build's first query (its first six runs), its starts and goal."""
    for k, r in enumerate(build.runs[:len(query.starts)]):
        if r.trajectory.path:
            plots.plot_trajectory(ax, build.graph.system, r.trajectory,
                                  plots.START_COLORS[k % len(plots.START_COLORS)])
    plots.plot_points(ax, build.graph.system, query.goal, query.starts)


# %%
tg = t_build.graph
tr = t_build.runs[0].trajectory
fig, ax = plt.subplots(figsize=(12, 3.7), layout="constrained")
plots.plot_bound(ax, tg.system)
cells = p.verify.trust == "cells"       # each node's proved cells shaded
for k, i in enumerate(tr.path):
    plots.plot_proof(ax, tg.system, tg.nodes[i], t_verify.nodes[i], cells=cells,
                     color=plots.FUNNEL_COLORS[k % len(plots.FUNNEL_COLORS)])
plots.plot_active(ax, tg.system, tr)
q = p.scenarios[tree].queries[0]
plots.plot_points(ax, tg.system, q.goal, q.starts)
sm = t_verify.summary
ax.set_title(f"{tree}: hanging to upright over {len(tr.path)} funnels "
             f"({sm.nodes_proved}/{sm.nodes} nodes, {sm.edges_proved}/{sm.edges} edges, "
             f"{sm.queries_proved}/{sm.queries} queries proved); |u| <= {p.system.u_max:g}")
ax.set_aspect("equal")
fig.savefig(paths.systems("fig_pendulum.png"), dpi=110)

# %%
fig, axs = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True, layout="constrained")
plots.plot_time_series(axs, tg.system, tr)
axs[0].set_title(f"the swing-up in time: the largest torque {abs(tr.u).max():.3f} "
                 f"against the limit {p.system.u_max:g} (dashed)")
fig.savefig(paths.systems("fig_pendulum_time.png"), dpi=110)

# %%
gg = g_build.graph
fig, ax = plt.subplots(figsize=(12, 3.7), layout="constrained")
plots.plot_controller(ax, gg, arrows=False, muted=True)
draw_queries(ax, g_build, p.scenarios[graph].queries[0])
reached = sum(r.trajectory.reached for r in g_build.runs)
ax.set_title(f"{graph}: {len(gg.nodes)} nodes over the rest line; {reached}/"
             f"{len(g_build.runs)} queries reached")
ax.set_aspect("equal")
fig.savefig(paths.systems("fig_pendulum_graph.png"), dpi=110)

# %%
def draw_verified(build, verify, params, name, out):
    """A graph built from proved sets only, with its first query's trajectories: under
    verify.trust: cells each node's proved cells shaded (from every state of them the node's
    own controller provably reaches its switching ball; the darker, the more nodes' cells hold
    the state) and the rest points; else every node's proved funnel and the sets the planner
    trusts (the inscribed ball, and the proved ellipse under verify.trust: ellipsoid). -> the
    proofs' summary."""
    g = build.graph
    cells = params.verify.trust == "cells"
    fig, ax = plt.subplots(figsize=(12, 3.7), layout="constrained")
    plots.plot_bound(ax, g.system)
    for i, node in enumerate(g.nodes):
        if not cells:
            plots.plot_proof(ax, g.system, node, verify.nodes[i],
                             trust_ellipse=params.verify.trust == "ellipsoid")
            continue
        if verify.nodes[i].cells is not None and verify.nodes[i].proved:
            plots.plot_cells(ax, g.system, verify.nodes[i].cells,
                             plots.FUNNEL_COLORS[i % len(plots.FUNNEL_COLORS)], alpha=0.15)
        ax.plot(*g.system.project(node.equilibrium), "ko", ms=3)
    draw_queries(ax, build, params.scenarios[name].queries[0])
    sm = verify.summary
    ax.set_title(f"{name} at |u| <= {params.system.u_max:g}: {sm.nodes_proved}/{sm.nodes} "
                 f"nodes, {sm.edges_proved}/{sm.edges} edges, {sm.queries_proved}/{sm.queries} "
                 f"queries proved" + ("; every node's proved cells shaded" if cells else ""))
    ax.set_aspect("equal")
    fig.savefig(out, dpi=110)
    return sm


# the graph at u_max 0.75 built from proved sets only (verify.trust: cells)
c_build = load_build(paths.data(system_dir, verified_graph), pv)
cg = c_build.graph
sc = draw_verified(c_build, load_verify(paths.data(system_dir, verified_graph, "verify.json")),
                   pv, verified_graph, paths.systems("fig_pendulum_cells.png"))

# %%
# the graph at u_max 6 built from proved sets only
v_build = load_build(paths.data(system_u6_dir, verified_u6), p6v)
v_verify = load_verify(paths.data(system_u6_dir, verified_u6, "verify.json"))
vg6 = v_build.graph
sv = draw_verified(v_build, v_verify, p6v, verified_u6, paths.systems("fig_pendulum_verified.png"))

# %%
rows = [share_row(system_dir, s, p, s.replace("_", " ")) for s in shares]
rows += [share_row(system_u6_dir, s, p6, s.replace("_", " ")) for s in shares_u6]
rows += [share_row(system_dir, s, pv, s.replace("_", " ")) for s in verified]
rows += [share_row(system_u6_dir, verified_u6, p6v, verified_u6.replace("_", " "))]
single = []
for folder, params in ((system_dir, p), (system_u6_dir, p6)):
    b = load_baseline_metrics(paths.data(folder, "baseline", "metrics.json"))
    single.append({"name": "one policy (ours)", "u_max": params.system.u_max,
                   "proved": b.get("proved_share"), "simulated": b["converged_share"]})
single += [{"name": "Yang, Dai et al.", **r} for r in anchors["rows"]]
text = tables.share_table(rows, single, "The pendulum: the share of the box brought to "
                          "upright, proved (with its 95\\% lower bound) and simulated",
                          "tab:pendulum")
paths.systems("pendulum.tex").write_text(text)
print(text)

# %%
# the numbers the report's pendulum section quotes
vg = load_verify(paths.data(system_dir, graph, "verify.json")).summary
ver = {r["name"]: r for r in rows if r["u_max"] == p.system.u_max}
six = next(r for r in rows if r["u_max"] == p6.system.u_max)
six_v = rows[-1]
best = ver[graph.replace("_", " ")]
cells_row = ver[verified_graph.replace("_", " ")]
tree_v = load_verify(paths.data(system_dir, verified[0], "verify.json")).summary
obst_v = load_verify(paths.data(system_dir, verified[2], "verify.json")).summary
anchor = next(r for r in anchors["rows"] if r["u_max"] == p.system.u_max)
anchor6 = next(r for r in anchors["rows"] if r["u_max"] == p6.system.u_max)
runs = g_build.runs
g_audit = load_audit(paths.data(system_dir, graph, "audit.json")).summary
one = load_baseline_metrics(paths.data(system_dir, "baseline", "metrics.json"))
macros = {
    "PendUmax": f"{p.system.u_max:g}",
    "PendHold": f"{p.system.holding_torque:.3f}",
    "PendHeld": f"{100 * (1 - p.system.rest_margin):g}\\%",
    "PendUnit": f"{p.system.omega_unit:g}",
    "PendSwitchTol": f"{p.execution.switch_tol:g}",
    "PendUmaxSix": f"{p6.system.u_max:g}",
    "PendEtaLb": f"{p.node.roa.eta_lb:g}",
    "PendEtaUb": f"{p.node.roa.eta_ub:g}",
    "PendTreeNodes": str(len(tg.nodes)),
    "PendTreePath": str(len(tr.path)),
    "PendTreeTorque": f"{abs(tr.u).max():.3f}",
    "PendTreeSeconds": f"{tr.t[-1]:.1f}",
    "PendGraphNodes": str(len(gg.nodes)),
    "PendGraphReached": f"{sum(r.trajectory.reached for r in runs)}/{len(runs)}",
    "PendNodesProved": f"{vg.nodes_proved}/{vg.nodes}",
    "PendQueriesProved": f"{vg.queries_proved}/{vg.queries}",
    "PendProofSeconds": f"{vg.node_seconds_median:.1f}",
    "PendRin": f"{vg.r_in_median:.2f}",
    "PendProved": f"{100 * best['proved']['share']:.1f}\\%",
    "PendProvedLower": f"{100 * best['proved']['lower']:.1f}\\%",
    "PendSimulated": f"{100 * best['simulated']['share']:.1f}\\%",
    "PendCovered": f"{100 * best['covered']['share']:.1f}\\%",
    "PendProvedSix": f"{100 * six['proved']['share']:.1f}\\%",
    "PendSimulatedSix": f"{100 * six['simulated']['share']:.1f}\\%",
    "PendVerifiedNodes": str(len(vg6.nodes)),
    "PendVerifiedQueriesProved": f"{sv.queries_proved}/{sv.queries}",
    "PendVerifiedEdgesProved": f"{sv.edges_proved}/{sv.edges}",
    "PendProvedSixVerified": f"{100 * six_v['proved']['share']:.1f}\\%",
    "PendProvedSixVerifiedLower": f"{100 * six_v['proved']['lower']:.1f}\\%",
    "PendSimulatedSixVerified": f"{100 * six_v['simulated']['share']:.1f}\\%",
    "PendBallPass": f"{100 * g_audit.ball_pass:.0f}\\%",
    "PendSublevelPass": f"{100 * g_audit.sublevel_pass:.0f}\\%",
    "PendOneConverged": f"{100 * one['converged_share']:.0f}\\%",
    "PendOneStarts": str(one["box_starts"]),
    "PendOneEta": f"{one['eta']:.2f}",
    "PendOneProved": f"{100 * one['proved_share']:.1f}\\%",
    "PendCellWidth": f"{p.verify.cell_width:g}",
    "PendCellsNodes": str(len(cg.nodes)),
    "PendCellsEdgesProved": f"{sc.edges_proved}/{sc.edges}",
    "PendCellsQueriesProved": f"{sc.queries_proved}/{sc.queries}",
    "PendCellsProofSeconds": f"{sc.node_seconds_median:.1f}",
    "PendCellsProved": f"{100 * cells_row['proved']['share']:.1f}\\%",
    "PendCellsProvedLower": f"{100 * cells_row['proved']['lower']:.1f}\\%",
    "PendCellsSimulated": f"{100 * cells_row['simulated']['share']:.1f}\\%",
    "PendTreeProved": f"{100 * ver['swing up']['proved']['share']:.1f}\\%",
    "PendCellsTreeNodes": str(tree_v.nodes),
    "PendCellsTreeProved": f"{100 * ver['swing up verified']['proved']['share']:.1f}\\%",
    "PendCellsObstacleNodes": str(obst_v.nodes),
    "PendCellsObstacleQueriesProved": f"{obst_v.queries_proved}/{obst_v.queries}",
    "PendCellsObstacleProved":
        f"{100 * ver['rest graph obstacle verified']['proved']['share']:.1f}\\%",
    "PendObstacleProved": f"{100 * ver['rest graph obstacle']['proved']['share']:.1f}\\%",
    "PendAnchorProved": f"{100 * anchor['proved']:.1f}\\%",
    "PendAnchorSimulated": f"{100 * anchor['simulated']:.1f}\\%",
    "PendAnchorProvedSix": f"{100 * anchor6['proved']:.1f}\\%",
    "PendAnchorSimulatedSix": f"{100 * anchor6['simulated']:.1f}\\%",
}
numbers = "".join(f"\\newcommand{{\\{k}}}{{{v}}}\n" for k, v in macros.items())
paths.systems("pendulum_numbers.tex").write_text(numbers)
print(numbers)
