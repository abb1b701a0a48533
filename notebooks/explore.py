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
# # Explore: plan and fly any query on a built controller
# Set a scenario, a start and a goal below. On a graph, a goal that has no node yet gets one
# (trained and cached in the scenario's folder, so only the first run pays for it); a new start
# costs nothing. The node path comes from Dijkstra (graph) or the parents (tree).

# %% tags=["parameters"]
params_file = "params.yaml"
scenario = "gpc"
start = [-4.0, 4.0]
goal = [4.0, 4.0]
figure = ""          # e.g. "explore.png" to save the figure into paper/figures

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
from lyapgraph.kit.results import load_controller, read_params
from lyapgraph.kit.workflows import query

p = read_params(paths.root() / params_file)
folder = paths.data(scenario)
graph = load_controller(folder, p)
result, _ = query(graph, p, start, goal, folder / "nodes")   # a new goal gets its node
path, tr = list(result.path), result.trajectory
print(f"path {path}: reached {tr.reached}, collided {tr.collided}, "
      f"goal error {tr.goal_error:.4f}, {tr.t[-1]:.1f} s of system time")

# %%
fig, ax = plt.subplots(figsize=(6, 6), layout="constrained")
plots.plot_controller(ax, graph, arrows=graph.kind == "graph", goal=goal, starts=[start],
                      path=path if graph.kind == "tree" else None,
                      title=f"{scenario}: {len(path)} nodes")
plots.plot_path(ax, graph, path, plots.START_COLORS[0])
plots.plot_trajectory(ax, graph.system, tr)
if figure:
    fig.savefig(paths.figures(figure), dpi=110)
