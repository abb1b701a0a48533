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
# # Graph-structured controller (fig:gf, fig:gof)
# (a) snapshot while the graph spans the box; (b) the final graph with its directed edges
# (j -> i when node j's equilibrium lies in node i's region); (c), (d) the two query
# experiments, three starts each: the Dijkstra node path dashed through its nodes (hollow
# circles), the closed-loop trajectory solid, in the start's color, over the grey edges.

# %% tags=["parameters"]
params_file = "params.yaml"
scenario = "gpc"
snapshot = 15
figure = "fig_gf.png"

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
from lyapgraph.kit.results import load_build, read_params

p = read_params(paths.root() / params_file)
build = load_build(paths.data(scenario), p)
graph, metrics = build.graph, build.metrics
trajs = [r.trajectory for r in build.runs]
queries = p.scenarios[scenario].queries

# %%
fig, axs = plt.subplots(2, 2, figsize=(10, 10), layout="constrained")
a, b, c, d = axs.ravel()
base = metrics["nodes_before_goals"]
plots.plot_controller(a, graph, upto=min(snapshot, base), arrows=True,
                      title=f"(a) snapshot with {min(snapshot, base)} nodes")
plots.plot_controller(b, graph, arrows=True,
                      title=f"(b) final graph: {len(graph.nodes)} nodes, {metrics['edges']} edges")
k = 0
for ax, tag, q in zip((c, d), ("(c)", "(d)"), queries):
    plots.plot_controller(ax, graph, arrows=False, goal=q.goal, starts=q.starts,
                          title=f"{tag} goal {list(q.goal)}", muted=True)
    for i, s in enumerate(q.starts):
        plots.plot_path(ax, graph, trajs[k].path, plots.START_COLORS[i % 3])
        plots.plot_trajectory(ax, graph.system, trajs[k], plots.START_COLORS[i % 3])
        k += 1
fig.savefig(paths.figures(figure), dpi=110)
metrics
