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
# The paper's qualitative comparison with the numbers measured by the four builds beside it,
# and the same builds over several seeds (tab:spread).

# %% tags=["parameters"]
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle"]

# %%
import lyapgraph.kit.paths as paths
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import load_baseline_metrics, load_build_metrics, load_spread

metrics = {s: load_build_metrics(paths.data(s, "metrics.json")) for s in scenarios}
# the single-policy baseline (`make studies`), where this checkout holds it (else None)
baseline = load_baseline_metrics(paths.data("baseline", "metrics.json"))
text = tables.comparison_table(metrics, baseline)
paths.tables("comparison.tex").write_text(text)
print(text)

# %% [markdown]
# The seed spread (tab:spread) comes from `make studies` (`dvc repro studies/dvc.yaml`), which
# builds every scenario again with other seeds. It is not a dependency of this stage (the
# default `dvc repro` builds one seed): the table shows the spread the repository holds, as
# of the last `make studies`, and says so when there is none.

# %%
spread = load_spread(paths.data("spread", "summary.json"))
if spread is not None:
    spread_text = tables.spread_table(spread)
else:
    spread_text = ("\\par\\emph{No seed spread in this checkout: run \\texttt{make studies}.}"
                   "\\par\n")
paths.tables("spread.tex").write_text(spread_text)
print(spread_text)

# %%
for s, m in metrics.items():
    print(f"{s:13s} nodes {m['nodes']:3d}  rejected {m['rejected']:3d}  coverage {m['coverage']:.3f}"
          f"  build {m['build_seconds']:.0f} s  paths {[q['path_nodes'] for q in m['queries']]}"
          f"  reached {[q['reached'] for q in m['queries']]}")
