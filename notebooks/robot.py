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
# # The inertial robot (fig:robot, fig:robot_time, fig:robot_scaling, tab:robot, tab:robot_scaling)
# A point mass pushed by a bounded force through the paper's terrain (4 states, 2 forces).
# The position plane with the funnels' projections (the sampled balls shaded, the proved
# sets where there are any), the paths and trajectories of the tree and of the graph over
# the obstacle; the speed and the force against their bounds along a query that starts
# moving; the node counts beside the paper's 2-D ones; and the verifier's cost against the
# state's dimension.

# %% tags=["parameters"]
system_dir = "systems/robot"
params_file = "systems/params_robot.yaml"
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle"]
tree = "tpc"
graph = "gpc_obstacle"
verified = "gpc_verified"
verified_params = "systems/params_robot_verified.yaml"
moving_start = [3.0, -3.75, 0.0, 1.5]
results_file = "docs/results.json"
scaling_file = "systems/scaling/scaling.json"

# %%
import matplotlib.pyplot as plt
import numpy as np

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import (load_audit, load_baseline_metrics, load_build, load_results,
                                   load_scaling, load_share, load_verify, read_params)

p = read_params(paths.root() / params_file)
pv = read_params(paths.root() / verified_params)
params_of = {**{name: p for name in scenarios}, verified: pv}
builds = {s: load_build(paths.data(system_dir, s), params_of[s]) for s in params_of}
verifies = {s: load_verify(paths.data(system_dir, s, "verify.json")) for s in params_of}
audits = {s: load_audit(paths.data(system_dir, s, "audit.json")) for s in params_of}
paper = load_results(paths.root() / results_file)["scenarios"]
scaling = load_scaling(paths.data(scaling_file))
s = p.system


def funnels(ax, name, runs):
    """The build's funnels projected on the position plane, the first ``runs`` queries'
    paths and trajectories (coloured by the node in control for one run)."""
    b, v = builds[name], verifies[name]
    g = b.graph
    plots.plot_controller(ax, g, muted=True)
    for i, row in enumerate(v.nodes):
        if row.proved:
            plots.plot_proof(ax, s, g.nodes[i], row)
    for k, r in enumerate(b.runs[:runs]):
        tr = r.trajectory
        if not tr.path:
            continue
        color = plots.START_COLORS[k % len(plots.START_COLORS)]
        plots.plot_path(ax, g, tr.path, color)
        if k == 0:
            plots.plot_active(ax, s, tr)
        else:
            plots.plot_trajectory(ax, s, tr, color)
    for q in params_of[name].scenarios[name].queries:
        plots.plot_points(ax, s, q.goal, q.starts)
    reached = sum(r.trajectory.reached for r in b.runs)
    sm = v.summary
    ax.set_title(f"{name}: {len(g.nodes)} nodes, {reached}/{len(b.runs)} reached\nproved: "
                 f"{sm.nodes_proved}/{sm.nodes} nodes, {sm.edges_proved}/{sm.edges} edges, "
                 f"{sm.queries_proved}/{sm.queries} queries", fontsize=10)


# %%
fig, axs = plt.subplots(1, 2, figsize=(12, 6), layout="constrained")
funnels(axs[0], tree, 1)
funnels(axs[1], graph, 4)
fig.suptitle("the inertial robot: funnels projected on the position plane (4-D balls as "
             "discs), paths and trajectories; the first one coloured by the node in control")
fig.savefig(paths.systems("fig_robot.png"), dpi=110)

# %%
fig, ax = plt.subplots(figsize=(7, 7), layout="constrained")
funnels(ax, verified, len(builds[verified].runs))
fig.suptitle("the verified graph: every edge a hop proved by reach (node i's controller\n"
             "carries node j's switching ball into its own), all queries' trajectories",
             fontsize=10)
fig.savefig(paths.systems("fig_robot_verified.png"), dpi=110)

# %%
g_build = builds[graph]
run = next(r for r in g_build.runs
           if np.allclose(r.trajectory.x[0], moving_start) and r.trajectory.path)
tr = run.trajectory
fig, axs = plt.subplots(6, 1, figsize=(9, 9), sharex=True, layout="constrained")
plots.plot_time_series(axs, s, tr, state_bounds=(2, 3))
speed = np.linalg.norm(tr.x[:, 2:], axis=1)
axs[0].set_title(f"{graph}, the start {moving_start}: top speed {speed.max():.2f} against "
                 f"{s.speed_bound:g} per axis, the largest force {np.abs(tr.u).max():.3f} "
                 f"against {s.u_max:g} (bounds dashed)", fontsize=9)
fig.savefig(paths.systems("fig_robot_time.png"), dpi=110)

# %%
rows = []
for name in params_of:
    b, a, v = builds[name], audits[name].summary, verifies[name].summary
    rows.append({"name": name, "paper_nodes": tables.PAPER.get(name, {}).get("nodes"),
                 "nodes_2d": paper.get(name, {}).get("build", {}).get("nodes"),
                 "nodes": len(b.graph.nodes),
                 "path_nodes": [len(r.trajectory.path) for r in b.runs],
                 "reached": sum(r.trajectory.reached for r in b.runs), "queries": len(b.runs),
                 "collisions": sum(r.trajectory.collided for r in b.runs),
                 "ball_pass": a.ball_pass, "nodes_proved": v.nodes_proved,
                 "edges_proved": v.edges_proved, "edges": v.edges,
                 "queries_proved": v.queries_proved})
text = tables.dimension_table(rows, "The inertial robot (4-D) beside the paper's system "
                              "(2-D): nodes, paths, queries, the audit and what is proved: "
                              "nodes (by their certificates), edges and queries (by reach "
                              "where containment does not prove them)", "tab:robot")
paths.systems("robot.tex").write_text(text)
print(text)

# %%
ctrl = scaling["controlled"]
fig, axs = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
dims = sorted({r["dim"] for r in ctrl})
n_axis = np.linspace(2, 4, 50)
octave = {}
for bound, style in (("interval", "o"), ("second-order", "D")):
    octave[bound] = [max(r["boxes"] for r in ctrl if r["dim"] == n and r["bound"] == bound)
                     for n in dims]
    fit = scaling["fit"][bound]
    line = axs[0].semilogy(dims, octave[bound], style, ms=6,
                           label=f"one octave of a linear funnel, {bound} bound")[0]
    axs[0].semilogy(n_axis, fit["at_2"] * fit["per_dimension"] ** (n_axis - 2), "--",
                    color=line.get_color(), lw=1,
                    label=f"fit: x{fit['per_dimension']:.0f} per dimension")
node_colors = {r["name"]: f"C{k + 2}" for k, r in enumerate(scaling["nodes"])}
for r in scaling["nodes"]:
    axs[0].semilogy(r["dim"], r["boxes_median"], "s", ms=7, color=node_colors[r["name"]],
                    label=f"{r['name']}: trained node (median, {r['nodes_proved']}/"
                          f"{r['nodes']} proved)")
axs[0].set(xlabel="state dimension n", ylabel="boxes", xticks=dims)
axs[0].legend(fontsize=7, loc="lower right")
for r in scaling["nodes"]:
    axs[1].plot(r["dim"], 100 * r["radius_share_median"], "s", ms=7,
                color=node_colors[r["name"]], label=r["name"])
axs[1].set(xlabel="state dimension n", ylabel="proved radius / eta [%] (median)",
           xticks=dims, ylim=(-3, 100))
axs[1].legend(fontsize=8)
fig.suptitle("the verifier against the state's dimension")
fig.savefig(paths.systems("fig_robot_scaling.png"), dpi=110)
text = tables.scaling_table(ctrl, scaling["nodes"], "The verifier against the state's "
                            "dimension: one octave of a linear funnel's quadratic certificate "
                            "(interval and second-order bounds) and the pipelines' trained "
                            "nodes (medians)", "tab:robot_scaling")
paths.systems("robot_scaling.tex").write_text(text)
print(text)

# %%
# the numbers the report's robot section quotes
vt, vg = verifies[tree].summary, verifies[graph].summary
share = load_share(paths.data(system_dir, "gpc", "share.json"))["goals"][0]
one = load_baseline_metrics(paths.data(system_dir, "baseline", "metrics.json"))
# the top speed along an axis that the force alone reaches with the terrain's help: c v = u_max
# + the drift's largest component (over a fine grid of the position plane)
drift_max = np.abs(s.drift(s.coverage_grid(201)[:, :2])).max()
all_runs = [r for name in scenarios for r in builds[name].runs]
vv = verifies[verified].summary
vshare = load_share(paths.data(system_dir, verified, "share.json"))["goals"]
reach_rows = [verifies[name].summary.stored for name in scenarios]
reach_edges = sum(r["edges_reach_proved"] for r in reach_rows)
reach_tried = sum(r["edges_reach_tried"] for r in reach_rows)
reach_secs = sum(r["reach_seconds"] for r in reach_rows)
robot_row = next(r for r in scaling["nodes"] if r["name"] == "robot")   # the tree's proofs
macros = {
    "RobDamping": f"{s.damping:g}",
    "RobSpeed": f"{s.speed_bound:g}",
    "RobUmax": f"{s.u_max:g}",
    "RobTopSpeed": f"{(s.u_max + drift_max) / s.damping:.1f}" if s.damping else "--",
    "RobEtaUb": f"{p.node.roa.eta_ub:g}",
    "RobRho": f"{p.planner.rho:g}",
    "RobSwitchTol": f"{p.execution.switch_tol:g}",
    "RobMaxBoxes": f"{p.verify.max_boxes:,}",
    "RobTreeNodes": str(len(builds[tree].graph.nodes)),
    "RobGraphNodes": str(len(builds[graph].graph.nodes)),
    "RobReached": f"{sum(r.trajectory.reached for r in all_runs)}/{len(all_runs)}",
    "RobCollisions": str(sum(r.trajectory.collided for r in all_runs)),
    "RobNodesProved": str(sum(verifies[n].summary.nodes_proved for n in scenarios)),
    "RobNodes": str(sum(verifies[n].summary.nodes for n in scenarios)),
    "RobEdgesProved": str(sum(verifies[n].summary.edges_proved for n in scenarios)),
    "RobEdges": str(sum(verifies[n].summary.edges for n in scenarios)),
    "RobQueriesProved": str(sum(verifies[n].summary.queries_proved for n in scenarios)),
    "RobQueries": str(sum(verifies[n].summary.queries for n in scenarios)),
    "RobReachEdges": f"{reach_edges}/{reach_tried}",
    "RobReachSeconds": f"{reach_secs / max(reach_tried, 1):.1f}",
    "RobReachBoxes": f"{p.verify.reach_boxes:,}",
    "RobVerNodes": str(vv.nodes),
    "RobVerEdges": f"{vv.edges_proved}/{vv.edges}",
    "RobVerQueries": f"{vv.queries_proved}/{vv.queries}",
    "RobVerReached": f"{sum(r.trajectory.reached for r in builds[verified].runs)}/"
                     f"{len(builds[verified].runs)}",
    "RobVerProved": f"{100 * vshare[0]['proved']['share']:.1f}\\%",
    "RobVerProvedLow": f"{100 * vshare[0]['proved']['lower']:.1f}\\%",
    "RobVerSimulated": f"{100 * vshare[0]['simulated']['share']:.1f}\\%",
    "RobProofSeconds": f"{vt.node_seconds_median:.1f}",
    "RobProofBoxes": f"{robot_row['boxes_median']:,.0f}",
    "RobSimulated": f"{100 * share['simulated']['share']:.1f}\\%",
    "RobCovered": f"{100 * share['covered']['share']:.1f}\\%",
    "RobOneConverged": f"{100 * one['converged_share']:.0f}\\%",
    "RobTopSpeedRun": f"{speed.max():.2f}",
    "RobForceRun": f"{np.abs(tr.u).max():.3f}",
    "RobOctaveTwo": f"{octave['interval'][0]:,}",
    "RobOctaveThree": f"{octave['interval'][1]:,}",
    "RobOctaveFour": f"{octave['interval'][2]:,}",
    "RobPerDim": f"{scaling['fit']['interval']['per_dimension']:.0f}",
    "RobOctaveThreeSecond": f"{octave['second-order'][1]:,}",
    "RobOctaveFourSecond": f"{octave['second-order'][2]:,}",
    "RobPerDimSecond": f"{scaling['fit']['second-order']['per_dimension']:.0f}",
}
numbers = "".join(f"\\newcommand{{\\{k}}}{{{v}}}\n" for k, v in macros.items())
paths.systems("robot_numbers.tex").write_text(numbers)
print(numbers)
