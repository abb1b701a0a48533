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
# # The numbers the report and the README quote
# Every count, share and radius the report's text states comes from here: the builds'
# metrics, the audits and the verifications, collected into `data/results.json` (the snapshot
# `make gallery` commits as `docs/results.json` and `make readme` turns into the README's
# results table) and written as LaTeX macros to `paper/tables/numbers.tex`.

# %% tags=["parameters"]
scenarios = ["tpc", "tpc_obstacle", "gpc", "gpc_obstacle", "tpc_verified",
             "tpc_obstacle_verified", "gpc_verified", "gpc_obstacle_verified"]
params_file = "params.yaml"

# %%
import lyapgraph.kit.paths as paths
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import (load_audit, load_build_metrics, load_verify, read_params,
                                   save_results)

p = read_params(paths.root() / params_file)
metrics = {s: load_build_metrics(paths.data(s, "metrics.json")) for s in scenarios}
audits = {s: load_audit(paths.data(s, "audit.json")).summary for s in scenarios}
verifies = {s: load_verify(paths.data(s, "verify.json")).summary for s in scenarios}
# the reward curves' ends: the mean over a build's nodes trained from scratch of its first and
# last rollout's reward (a warm node's curve starts where its neighbour's ended; a build whose
# every node started warm has none)
results = tables.results_snapshot(metrics, audits, verifies,
                                  {s: (m["reward_start"], m["reward_end"])
                                   for s, m in metrics.items()
                                   if m["reward_start"] is not None})
save_results(results, paths.data("results.json"))
text = tables.numbers_tex(results, p)
paths.tables("numbers.tex").write_text(text)
print(text)
