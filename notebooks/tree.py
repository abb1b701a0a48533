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
# # Tree-structured controller (fig:t, fig:to)
# (a), (b) snapshots of the growing tree; (c) the final tree with the branches that do not lead
# from the start to the goal pruned; (d) the closed-loop trajectory along that path.

# %% tags=["parameters"]
params_file = "params.yaml"
scenario = "tpc"
snapshots = [5, 15]
figure = "fig_t.png"

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
from lyapgraph.kit.results import load_build, read_params

p = read_params(paths.root() / params_file)
build = load_build(paths.data(scenario), p)
graph, metrics = build.graph, build.metrics
trajs = [r.trajectory for r in build.runs]
q = p.scenarios[scenario].queries[0]
goal, start = q.goal, q.starts[0]
tr = trajs[0]

# %%
fig, axs = plt.subplots(2, 2, figsize=(10, 10), layout="constrained")
a, b, c, d = axs.ravel()
for ax, k, tag in ((a, snapshots[0], "(a)"), (b, snapshots[1], "(b)")):
    plots.plot_controller(ax, graph, upto=k, goal=goal, starts=[start],
                          title=f"{tag} snapshot with {min(k, len(graph.nodes))} nodes")
plots.plot_controller(c, graph, path=list(tr.path), goal=goal, starts=[start],
                      title=f"(c) {len(graph.nodes)} nodes; pruned path of {len(tr.path)} nodes")
plots.plot_controller(d, graph, path=list(tr.path), goal=goal, starts=[start],
                      title="(d) closed-loop trajectory", muted=True)
plots.plot_path(d, graph, tr.path, plots.START_COLORS[0])
plots.plot_trajectory(d, graph.system, tr)
fig.savefig(paths.figures(figure), dpi=110)
metrics
