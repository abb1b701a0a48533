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
# For every node, the share of closed-loop rollouts from uniform states inside each claimed
# region that converge without leaving it: the paper's ball versus the sublevel set
# {V < c}. Plus graph edges verified, queries and random starts reached, collisions.

# %% tags=["parameters"]
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle"]

# %%
import json

import matplotlib.pyplot as plt

from lyapgraph import paths, plots, tables

audits = {s: json.loads(paths.data(s, "audit.json").read_text()) for s in scenarios}

# %%
fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
plots.plot_audit(ax, audits)
fig.savefig(paths.figures("fig_audit.png"), dpi=120)

# %%
text = tables.audit_table({s: a["summary"] for s, a in audits.items()})
paths.tables("audit.tex").write_text(text)
print(text)
