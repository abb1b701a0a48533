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
# # The system and the hyperparameter tables
# fig:system: the potential $h$ and its gradient field $f$ over $[-5, 5]^2$; the tables of
# Gaussian, PPO and Lyapunov parameters, rendered from `params.yaml` so they cannot drift from
# what ran.

# %% tags=["parameters"]
params_file = "params.yaml"

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import read_params

p = read_params(paths.root() / params_file)

# %%
fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.6), layout="constrained")
fig.colorbar(plots.plot_potential(a, p.system)[0], ax=a, label="$h$")
fig.colorbar(plots.plot_vector_field(b, p.system)[0], ax=b, label="$|f|$")
fig.savefig(paths.figures("fig_system.png"), dpi=120)

# %%
for name, text in tables.parameter_tables(p).items():
    paths.tables(name).write_text(text)
    print(text)
