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
# # Radius and density (ours)
# (a)-(d) Node counts of each of the paper's scenarios against the spacing rho, one line per
# cap eta_ub (mean over the draw seeds, band: min-max), from the density sweep: the planner
# itself, run with every node at its cap and resting at its center, which is what every
# trained node measures (e). Dashed: the paper's count; star: the defaults. For the graph
# with the obstacle the sweep's coverage rim is the default's. (e) The sampled radius eta and
# the proved inscribed radius r_in of every node of the four builds.
#
# The sweep is a study (`dvc repro studies/dvc.yaml:sweep`, part of `make studies`): its result
# is kept in git, so the default `dvc repro` draws it without running the sweep.

# %% tags=["parameters"]
params_file = "params.yaml"
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle"]

# %%
import matplotlib.pyplot as plt
import numpy as np

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import load_sweep, load_verify, read_params

p = read_params(paths.root() / params_file)
sweep = load_sweep(paths.data("sweep", "density.json"))
verify = {s: load_verify(paths.data(s, "verify.json")) for s in scenarios}
chosen = (p.node.roa.eta_ub, p.planner.rho, p.planner.coverage_rim)

# %%
fig, axs = plt.subplots(2, 3, figsize=(13, 7.5), layout="constrained")
for ax, tag, s in zip(axs.ravel(), "abcd", scenarios):
    plots.plot_density(ax, sweep["summary"], s, tables.PAPER[s]["nodes"], chosen,
                       rim=p.planner.coverage_rim)
    ax.set_title(f"({tag}) {s}")
e = axs[1, 1]
eta = np.concatenate([[n.eta for n in verify[s].nodes] for s in scenarios])
r_in = np.concatenate([[n.r_in for n in verify[s].nodes] for s in scenarios])
bins = np.linspace(0, max(eta.max(), r_in.max()) * 1.05, 30)
e.hist(eta, bins, color="0.5", alpha=0.7, label="sampled $\\eta$")
e.hist(r_in, bins, color="tab:purple", alpha=0.6, label="proved $r_{in}$")
e.set(xlabel="radius", ylabel="nodes", title=f"(e) radii of the {len(eta)} nodes built")
e.legend(fontsize="small")
axs[1, 2].axis("off")
fig.savefig(paths.figures("fig_density.png"), dpi=110)

# %%
text = tables.density_table(sweep["paper_fit"], chosen)
paths.tables("density.tex").write_text(text)
print(text)
