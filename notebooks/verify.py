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
# # Formal verification (ours; the paper samples its certificates)
# (a) The nodes of the tpc query's path: the paper's sampled ball of radius eta (dashed), the
# proved quadratic funnel (ellipse, solid) and the proved sublevel set of the paper's V
# (dotted), the ball the planner may trust (shaded), and for the path's first node the
# branch and bound's boxes (grey: outside the set; green: decrease proved; orange: terminal).
# (b) gpc_verified, the paper's gpc built from proved balls only: every node, edge and query
# is proved. The table counts what is proved in each scenario.

# %% tags=["parameters"]
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle", "tpc_verified",
             "tpc_obstacle_verified", "gpc_verified", "gpc_obstacle_verified"]
funnels = "tpc"
proved_graph = "gpc_verified"
params_file = "params.yaml"

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import load_build, load_leaves, load_verify, read_params

p = read_params(paths.root() / params_file)
verified = {s: load_verify(paths.data(s, "verify.json")) for s in scenarios}
tree = load_build(paths.data(funnels), p)
boxes = load_leaves(paths.data(funnels, "verify_leaves.npz"))
graph_build = load_build(paths.data(proved_graph), p)

# %%
fig, (a, b) = plt.subplots(1, 2, figsize=(12, 6), layout="constrained")
v = verified[funnels]
path = next((q.path for q in v.queries if q.path), (0,))
plots.plot_bound(a, tree.graph.system)
plots.plot_obstacles(a, tree.graph)
first = int(boxes["node"])
for i in path:
    leaves = None
    if i == first and "quadratic_lo" in boxes:
        leaves = {"lo": boxes["quadratic_lo"], "hi": boxes["quadratic_hi"],
                  "kind": boxes["quadratic_kind"]}
    plots.plot_proof(a, tree.graph.system, tree.graph.nodes[i], v.nodes[i], leaves)
q0 = p.scenarios[funnels].queries[0]
plots.plot_points(a, tree.graph.system, q0.goal, q0.starts)
sm = v.summary
a.set_title(f"(a) {funnels}: the query's {len(path)} nodes, sampled ball vs proved sets\n"
            f"{sm.nodes_proved}/{sm.nodes} nodes, {sm.edges_proved}/{sm.edges} "
            f"edges proved")

g, vg = graph_build.graph, verified[proved_graph]
plots.plot_controller(b, g, arrows=True)
for k, r in enumerate(graph_build.runs[:3]):
    plots.plot_path(b, g, r.trajectory.path, plots.START_COLORS[k % 3])
    plots.plot_trajectory(b, g.system, r.trajectory, plots.START_COLORS[k % 3])
q = p.scenarios[proved_graph].queries[0]
plots.plot_points(b, g.system, q.goal, q.starts)
sg = vg.summary
b.set_title(f"(b) {proved_graph}: proved balls only\n{sg.nodes_proved}/{sg.nodes} "
            f"nodes, {sg.edges_proved}/{sg.edges} edges, {sg.queries_proved}/"
            f"{sg.queries} queries proved")
fig.savefig(paths.figures("fig_verify.png"), dpi=110)

# %%
text = tables.verify_table({s: x.summary for s, x in verified.items()})
paths.tables("verify.tex").write_text(text)
print(text)
