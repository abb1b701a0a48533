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
# # Funnels (fig:funnel)
# The paper's Figure 1 borrows Burridge et al.'s picture of funnels handing a system down to a
# goal. This one is drawn from our own nodes: three consecutive hops of the tpc execution.
# (a) Each node's Lyapunov function over its sublevel set {V < c}, scaled by c, as a funnel;
# the trajectory (black) rides the funnel of the node in control and drops into the next at
# each switch. (b) The same funnels from above, as nested sublevel sets {V < c/4}, {V < c/2},
# {V < c}, with the trajectory colored by the node in control and its switching points.

# %% tags=["parameters"]
params_file = "params.yaml"
scenario = "tpc"
hops = [0, 1, 2]
figure = "fig_funnel.png"

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
from lyapgraph.kit.results import load_build, read_params

p = read_params(paths.root() / params_file)
build = load_build(paths.data(scenario), p)
tr = build.runs[0].trajectory
shown = [h for h in hops if h < len(tr.path)]

# %%
fig = plt.figure(figsize=(11, 5), layout="constrained")
a = fig.add_subplot(1, 2, 1, projection="3d")
b = fig.add_subplot(1, 2, 2)
plots.plot_funnels(a, b, build.graph, tr, shown)
a.set_title("(a) funnels $V/c$ over their sublevel sets")
b.set_title("(b) sublevel sets and the switching trajectory")
fig.savefig(paths.figures(figure), dpi=110)
