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
# # TPC vs GPC (tab:comparison)
# The paper's qualitative comparison with the numbers measured by the four builds beside it.

# %% tags=["parameters"]
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle"]

# %%
import json

from lyapgraph import paths, tables

metrics = {s: json.loads(paths.data(s, "metrics.json").read_text()) for s in scenarios}
text = tables.comparison_table(metrics)
paths.tables("comparison.tex").parent.mkdir(parents=True, exist_ok=True)
paths.tables("comparison.tex").write_text(text)
print(text)

# %%
for s, m in metrics.items():
    print(f"{s:13s} nodes {m['nodes']:3d}  rejected {m['rejected']:3d}  coverage {m['coverage']:.3f}"
          f"  build {m['build_seconds']:.0f} s  paths {[q['path_nodes'] for q in m['queries']]}"
          f"  reached {[q['reached'] for q in m['queries']]}")
