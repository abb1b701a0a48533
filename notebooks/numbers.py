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
import json

import lyapgraph.kit.paths as paths
import lyapgraph.report.tables as tables
from lyapgraph.kit.results import read_params

p = read_params(paths.root() / params_file)
metrics = {s: json.loads(paths.data(s, "metrics.json").read_text()) for s in scenarios}
audits = {s: json.loads(paths.data(s, "audit.json").read_text())["summary"] for s in scenarios}
verifies = {s: json.loads(paths.data(s, "verify.json").read_text())["summary"]
            for s in scenarios}
# the reward curves' ends: the mean over a build's nodes of its first and last rollout's reward
results = tables.results_snapshot(metrics, audits, verifies,
                                  {s: (m["reward_start"], m["reward_end"])
                                   for s, m in metrics.items()})
paths.data("results.json").write_text(json.dumps(results, indent=1) + "\n")
text = tables.numbers_tex(results, p)
paths.tables("numbers.tex").write_text(text)
print(text)
