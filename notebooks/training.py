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
# # Training curves (fig:trv, fig:grv)
# (a) Mean episode reward during PPO training across the nodes of a build (black line, min-max
# band), on the paper's axis of 1e6 steps. A node whose training stopped early (the
# saturation stop, `node.ppo.early_stop`) ends where it stopped: the band is over the nodes
# still training, and the dotted line (right axis) counts them. (b) The Lyapunov risk per
# epoch across nodes, on a symlog axis (linear below 1e-4), so an exact zero shows as zero.

# %% tags=["parameters"]
params_file = "params.yaml"
scenario = "tpc"
figure = "fig_trv.png"

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
import lyapgraph.kit.workflows as workflows
from lyapgraph.kit.results import load_controller, read_params

p = read_params(paths.root() / params_file)
graph = load_controller(paths.data(scenario), p)
name = {"tree": "TPC", "graph": "GPC"}[graph.kind]

# %%
import numpy as np

grid, rewards = workflows.reward_matrix(graph.nodes)
losses = np.array([n.lyapunov_loss for n in graph.nodes])
fig, (a, b) = plt.subplots(2, 1, figsize=(6.4, 7.2), layout="constrained")
plots.plot_rewards(a, grid, rewards, f"(a) PPO episode reward, {name}",
                   budget=p.node.ppo.total_timesteps,
                   warm=[n.warm_started for n in graph.nodes])
plots.plot_losses(b, losses, f"(b) Lyapunov risk, {name}")
fig.savefig(paths.figures(figure), dpi=120)
