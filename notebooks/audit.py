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
# # Soundness audit (ours; not in the paper)
# (a) Over all nodes of a scenario, the share of closed-loop rollouts from uniform states
# inside each claimed region that converge without leaving it (the paper's ball versus the
# sublevel set {V < c}), with its one-sided 95% Clopper-Pearson lower bound: n of n passing
# shows a share of at least 0.05^(1/n). (b) How long a rollout from the ball takes to come
# within the audit's tolerance of the equilibrium. The table adds graph edges verified,
# queries and random starts reached, and collisions.

# %% tags=["parameters"]
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle", "tpc_verified",
             "tpc_obstacle_verified", "gpc_verified", "gpc_obstacle_verified"]   # the table
drawn = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle"]                          # the figure

# %%
import matplotlib.pyplot as plt

import lyapgraph.kit.paths as paths
import lyapgraph.report.plots as plots
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import load_audit

audits = {s: load_audit(paths.data(s, "audit.json")) for s in scenarios}

# %%
fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
plots.plot_audit(a, b, {s: audits[s] for s in drawn})
a.set_title("(a) pooled pass share, one-sided 95% lower bound")
b.set_title("(b) time to converge from the ball")
fig.savefig(paths.figures("fig_audit.png"), dpi=120)

# %%
text = tables.audit_table({s: a.summary for s, a in audits.items()})
paths.tables("audit.tex").write_text(text)
print(text)
