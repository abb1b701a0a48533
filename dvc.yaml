# The reproduction pipeline. `dvc repro` runs it with params.yaml; see README.md for profiles.
# A build stage trains its nodes (PPO), fits their Lyapunov nets and grows the tree or graph in
# one loop: Algorithms 2 and 3 need each node's certified region before they draw the next
# candidate, so "train nodes" and "fit Lyapunov nets" cannot be stages of their own without
# changing the algorithm. Trained nodes live in a persistent, content-addressed cache
# (data/<scenario>/nodes/<hash of center, system and node params>), so a change to one
# scenario retrains only the nodes it must, and an interrupted build resumes.
# Each stage depends on the source its command imports, not the whole package: the builds,
# audits and proofs on core, systems, node, planning (less the sweep), checks and the kit's
# workflows, results and cli; the notebooks on these, the report package, kit/paths.py and
# kit/render.py; the report on the cli and the renderer. So a change to a figure's code
# reruns only the notebooks (docs/design.md, "What each stage depends on";
# tests/test_dvc_deps.py recomputes the imports and checks these lists cover them).
stages:
  build:
    foreach: [tpc, tpc_obstacle, gpc, gpc_obstacle]
    do:
      cmd: lyapgraph build ${item} --out data/${item}
      deps:
        - src/lyapgraph/__init__.py
        - src/lyapgraph/core
        - src/lyapgraph/systems
        - src/lyapgraph/node
        - src/lyapgraph/planning/__init__.py
        - src/lyapgraph/planning/planner.py
        - src/lyapgraph/planning/execute.py
        - src/lyapgraph/checks
        - src/lyapgraph/kit/__init__.py
        - src/lyapgraph/kit/workflows.py
        - src/lyapgraph/kit/results.py
        - src/lyapgraph/kit/cli.py
      params:
        - seed
        - system
        - node
        - planner
        - execution
        - scenarios.${item}
      outs:
        - data/${item}/nodes:
            persist: true
        - data/${item}/controller.json
        - data/${item}/trajectories.json
      metrics:
        - data/${item}/metrics.json:
            cache: false
      plots:
        - data/${item}/reward.csv:
            cache: false
        - data/${item}/lyapunov.csv:
            cache: false

  # ---- each of the paper's four scenarios again, trusting only formally proved balls: every
  # node is proved as it comes (lyapgraph.checks.verify), with a step bound within the executor's
  # budget, so the tree or graph is correct by construction
  build_verified:
    foreach: [tpc_verified, tpc_obstacle_verified, gpc_verified, gpc_obstacle_verified]
    do:
      cmd: lyapgraph build ${item} --out data/${item}
      deps:
        - src/lyapgraph/__init__.py
        - src/lyapgraph/core
        - src/lyapgraph/systems
        - src/lyapgraph/node
        - src/lyapgraph/planning/__init__.py
        - src/lyapgraph/planning/planner.py
        - src/lyapgraph/planning/execute.py
        - src/lyapgraph/checks
        - src/lyapgraph/kit/__init__.py
        - src/lyapgraph/kit/workflows.py
        - src/lyapgraph/kit/results.py
        - src/lyapgraph/kit/cli.py
      params:
        - seed
        - system
        - node
        - planner
        - execution
        - verify
        - scenarios.${item}
      outs:
        - data/${item}/nodes:
            persist: true
        - data/${item}/build_proofs:
            persist: true
        - data/${item}/controller.json
        - data/${item}/trajectories.json
      metrics:
        - data/${item}/metrics.json:
            cache: false
      plots:
        - data/${item}/reward.csv:
            cache: false
        - data/${item}/lyapunov.csv:
            cache: false

  audit:
    foreach: [tpc, tpc_obstacle, gpc, gpc_obstacle, tpc_verified, tpc_obstacle_verified, gpc_verified, gpc_obstacle_verified]
    do:
      cmd: lyapgraph audit data/${item} --scenario ${item}
      deps:
        - src/lyapgraph/__init__.py
        - src/lyapgraph/core
        - src/lyapgraph/systems
        - src/lyapgraph/node
        - src/lyapgraph/planning/__init__.py
        - src/lyapgraph/planning/planner.py
        - src/lyapgraph/planning/execute.py
        - src/lyapgraph/checks
        - src/lyapgraph/kit/__init__.py
        - src/lyapgraph/kit/workflows.py
        - src/lyapgraph/kit/results.py
        - src/lyapgraph/kit/cli.py
        - data/${item}/controller.json
        - data/${item}/nodes
      params:
        - audit
        - execution
        - planner.edge_weight
      metrics:
        - data/${item}/audit.json:
            cache: false

  # ---- the formal verification of every node, edge and query (branch and bound; the paper's
  # four scenarios keep the paper's region, so their counts stay comparable; proofs are kept
  # per node in data/<scenario>/proofs, keyed by everything they depend on)
  verify:
    foreach: [tpc, tpc_obstacle, gpc, gpc_obstacle, tpc_verified, tpc_obstacle_verified, gpc_verified, gpc_obstacle_verified]
    do:
      cmd: lyapgraph verify data/${item} --scenario ${item}
      deps:
        - src/lyapgraph/__init__.py
        - src/lyapgraph/core
        - src/lyapgraph/systems
        - src/lyapgraph/node
        - src/lyapgraph/planning/__init__.py
        - src/lyapgraph/planning/planner.py
        - src/lyapgraph/planning/execute.py
        - src/lyapgraph/checks
        - src/lyapgraph/kit/__init__.py
        - src/lyapgraph/kit/workflows.py
        - src/lyapgraph/kit/results.py
        - src/lyapgraph/kit/cli.py
        - data/${item}/controller.json
        - data/${item}/nodes
      params:
        - verify
        - system
        - node.lyapunov.exclude_radius
        - execution.switch_tol
        - execution.max_steps_per_node
        - planner.edge_weight
      outs:
        - data/${item}/proofs:
            persist: true
        - data/${item}/verify_leaves.npz
      metrics:
        - data/${item}/verify.json:
            cache: false

  # ---- notebooks: they only load the outputs above (kit.results) and call report.plots /
  # report.tables
  system:
    cmd: lyapgraph notebook notebooks/system.py --out data/notebooks/system.ipynb
    deps:
      - notebooks/system.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/node
      - src/lyapgraph/planning/__init__.py
      - src/lyapgraph/planning/planner.py
      - src/lyapgraph/planning/execute.py
      - src/lyapgraph/checks
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/workflows.py
      - src/lyapgraph/kit/results.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/paths.py
      - src/lyapgraph/kit/render.py
      - src/lyapgraph/report
    params:
      - system
      - node
      - planner.rho
    outs:
      - paper/figures/fig_system.png
      - paper/tables/gaussians.tex
      - paper/tables/ppo.tex
      - paper/tables/lyapunov.tex
      - data/notebooks/system.ipynb:
          cache: false

  training:
    foreach:
      tpc: fig_trv.png
      gpc: fig_grv.png
    do:
      cmd: >-
        lyapgraph notebook notebooks/training.py --out data/notebooks/training_${key}.ipynb
        -p scenario=${key} -p figure=${item}
      deps:
        - notebooks/training.py
        - src/lyapgraph/__init__.py
        - src/lyapgraph/core
        - src/lyapgraph/systems
        - src/lyapgraph/node
        - src/lyapgraph/planning/__init__.py
        - src/lyapgraph/planning/planner.py
        - src/lyapgraph/planning/execute.py
        - src/lyapgraph/checks
        - src/lyapgraph/kit/__init__.py
        - src/lyapgraph/kit/workflows.py
        - src/lyapgraph/kit/results.py
        - src/lyapgraph/kit/cli.py
        - src/lyapgraph/kit/paths.py
        - src/lyapgraph/kit/render.py
        - src/lyapgraph/report
        - data/${key}/controller.json
        - data/${key}/nodes
      outs:
        - paper/figures/${item}
        - data/notebooks/training_${key}.ipynb:
            cache: false

  tree:
    foreach:
      tpc: {figure: fig_t.png, snapshots: "[5,15]"}
      tpc_obstacle: {figure: fig_to.png, snapshots: "[5,11]"}
    do:
      cmd: >-
        lyapgraph notebook notebooks/tree.py --out data/notebooks/tree_${key}.ipynb
        -p scenario=${key} -p figure=${item.figure} -p snapshots=${item.snapshots}
      deps:
        - notebooks/tree.py
        - src/lyapgraph/__init__.py
        - src/lyapgraph/core
        - src/lyapgraph/systems
        - src/lyapgraph/node
        - src/lyapgraph/planning/__init__.py
        - src/lyapgraph/planning/planner.py
        - src/lyapgraph/planning/execute.py
        - src/lyapgraph/checks
        - src/lyapgraph/kit/__init__.py
        - src/lyapgraph/kit/workflows.py
        - src/lyapgraph/kit/results.py
        - src/lyapgraph/kit/cli.py
        - src/lyapgraph/kit/paths.py
        - src/lyapgraph/kit/render.py
        - src/lyapgraph/report
        - data/${key}/controller.json
        - data/${key}/trajectories.json
        - data/${key}/nodes
      outs:
        - paper/figures/${item.figure}
        - data/notebooks/tree_${key}.ipynb:
            cache: false

  graph:
    foreach:
      gpc: fig_gf.png
      gpc_obstacle: fig_gof.png
      gpc_verified: fig_gv.png
    do:
      cmd: >-
        lyapgraph notebook notebooks/graph.py --out data/notebooks/graph_${key}.ipynb
        -p scenario=${key} -p figure=${item}
      deps:
        - notebooks/graph.py
        - src/lyapgraph/__init__.py
        - src/lyapgraph/core
        - src/lyapgraph/systems
        - src/lyapgraph/node
        - src/lyapgraph/planning/__init__.py
        - src/lyapgraph/planning/planner.py
        - src/lyapgraph/planning/execute.py
        - src/lyapgraph/checks
        - src/lyapgraph/kit/__init__.py
        - src/lyapgraph/kit/workflows.py
        - src/lyapgraph/kit/results.py
        - src/lyapgraph/kit/cli.py
        - src/lyapgraph/kit/paths.py
        - src/lyapgraph/kit/render.py
        - src/lyapgraph/report
        - data/${key}/controller.json
        - data/${key}/trajectories.json
        - data/${key}/nodes
      outs:
        - paper/figures/${item}
        - data/notebooks/graph_${key}.ipynb:
            cache: false

  funnel:
    cmd: lyapgraph notebook notebooks/funnel.py --out data/notebooks/funnel.ipynb
    deps:
      - notebooks/funnel.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/node
      - src/lyapgraph/planning/__init__.py
      - src/lyapgraph/planning/planner.py
      - src/lyapgraph/planning/execute.py
      - src/lyapgraph/checks
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/workflows.py
      - src/lyapgraph/kit/results.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/paths.py
      - src/lyapgraph/kit/render.py
      - src/lyapgraph/report
      - data/tpc/controller.json
      - data/tpc/trajectories.json
      - data/tpc/nodes
    outs:
      - paper/figures/fig_funnel.png
      - data/notebooks/funnel.ipynb:
          cache: false

  density:
    cmd: lyapgraph notebook notebooks/density.py --out data/notebooks/density.ipynb
    deps:
      - notebooks/density.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/node
      - src/lyapgraph/planning/__init__.py
      - src/lyapgraph/planning/planner.py
      - src/lyapgraph/planning/execute.py
      - src/lyapgraph/checks
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/workflows.py
      - src/lyapgraph/kit/results.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/paths.py
      - src/lyapgraph/kit/render.py
      - src/lyapgraph/report
      - data/tpc/verify.json
      - data/tpc_obstacle/verify.json
      - data/gpc/verify.json
      - data/gpc_obstacle/verify.json
    params:
      - node.roa.eta_ub
      - planner.rho
      - planner.coverage_rim
    outs:
      - paper/figures/fig_density.png
      - paper/tables/density.tex
      - data/notebooks/density.ipynb:
          cache: false

  comparison:
    cmd: lyapgraph notebook notebooks/comparison.py --out data/notebooks/comparison.ipynb
    deps:
      - notebooks/comparison.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/node
      - src/lyapgraph/planning/__init__.py
      - src/lyapgraph/planning/planner.py
      - src/lyapgraph/planning/execute.py
      - src/lyapgraph/checks
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/workflows.py
      - src/lyapgraph/kit/results.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/paths.py
      - src/lyapgraph/kit/render.py
      - src/lyapgraph/report
      - data/tpc/metrics.json
      - data/tpc_obstacle/metrics.json
      - data/gpc/metrics.json
      - data/gpc_obstacle/metrics.json
    outs:
      - paper/tables/comparison.tex
      - paper/tables/spread.tex
      - data/notebooks/comparison.ipynb:
          cache: false

  audit_report:
    cmd: lyapgraph notebook notebooks/audit.py --out data/notebooks/audit.ipynb
    deps:
      - notebooks/audit.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/node
      - src/lyapgraph/planning/__init__.py
      - src/lyapgraph/planning/planner.py
      - src/lyapgraph/planning/execute.py
      - src/lyapgraph/checks
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/workflows.py
      - src/lyapgraph/kit/results.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/paths.py
      - src/lyapgraph/kit/render.py
      - src/lyapgraph/report
      - data/tpc/audit.json
      - data/tpc_obstacle/audit.json
      - data/gpc/audit.json
      - data/gpc_obstacle/audit.json
      - data/tpc_verified/audit.json
      - data/tpc_obstacle_verified/audit.json
      - data/gpc_verified/audit.json
      - data/gpc_obstacle_verified/audit.json
    outs:
      - paper/figures/fig_audit.png
      - paper/tables/audit.tex
      - data/notebooks/audit.ipynb:
          cache: false

  verify_report:
    cmd: lyapgraph notebook notebooks/verify.py --out data/notebooks/verify.ipynb
    deps:
      - notebooks/verify.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/node
      - src/lyapgraph/planning/__init__.py
      - src/lyapgraph/planning/planner.py
      - src/lyapgraph/planning/execute.py
      - src/lyapgraph/checks
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/workflows.py
      - src/lyapgraph/kit/results.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/paths.py
      - src/lyapgraph/kit/render.py
      - src/lyapgraph/report
      - data/tpc/verify.json
      - data/tpc_obstacle/verify.json
      - data/gpc/verify.json
      - data/gpc_obstacle/verify.json
      - data/tpc_verified/verify.json
      - data/tpc_obstacle_verified/verify.json
      - data/gpc_verified/verify.json
      - data/gpc_obstacle_verified/verify.json
      - data/tpc/verify_leaves.npz
      - data/tpc/controller.json
      - data/tpc/nodes
      - data/gpc_verified/controller.json
      - data/gpc_verified/trajectories.json
      - data/gpc_verified/nodes
    outs:
      - paper/figures/fig_verify.png
      - paper/tables/verify.tex
      - data/notebooks/verify.ipynb:
          cache: false

  numbers:
    cmd: lyapgraph notebook notebooks/numbers.py --out data/notebooks/numbers.ipynb
    deps:
      - notebooks/numbers.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/node
      - src/lyapgraph/planning/__init__.py
      - src/lyapgraph/planning/planner.py
      - src/lyapgraph/planning/execute.py
      - src/lyapgraph/checks
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/workflows.py
      - src/lyapgraph/kit/results.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/paths.py
      - src/lyapgraph/kit/render.py
      - src/lyapgraph/report
      - data/tpc/metrics.json
      - data/tpc_obstacle/metrics.json
      - data/gpc/metrics.json
      - data/gpc_obstacle/metrics.json
      - data/tpc_verified/metrics.json
      - data/tpc_obstacle_verified/metrics.json
      - data/gpc_verified/metrics.json
      - data/gpc_obstacle_verified/metrics.json
      - data/tpc/audit.json
      - data/tpc_obstacle/audit.json
      - data/gpc/audit.json
      - data/gpc_obstacle/audit.json
      - data/tpc_verified/audit.json
      - data/tpc_obstacle_verified/audit.json
      - data/gpc_verified/audit.json
      - data/gpc_obstacle_verified/audit.json
      - data/tpc/verify.json
      - data/tpc_obstacle/verify.json
      - data/gpc/verify.json
      - data/gpc_obstacle/verify.json
      - data/tpc_verified/verify.json
      - data/tpc_obstacle_verified/verify.json
      - data/gpc_verified/verify.json
      - data/gpc_obstacle_verified/verify.json
    params:
      - system
      - node
      - planner
      - execution
    outs:
      - paper/tables/numbers.tex
      - data/results.json:
          cache: false
      - data/notebooks/numbers.ipynb:
          cache: false

  report:
    cmd: lyapgraph report paper/report.tex --out paper/build
    deps:
      - paper/report.tex
      - paper/pendulum.tex
      - paper/robot.tex
      - paper/references.bib
      - paper/layout.tex
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core/__init__.py
      - src/lyapgraph/core/fields.py
      - src/lyapgraph/core/store.py
      - src/lyapgraph/kit/__init__.py
      - src/lyapgraph/kit/cli.py
      - src/lyapgraph/kit/render.py
      - paper/figures
      - paper/tables
    outs:
      - paper/build:
          cache: false

plots:
  - PPO episode reward, mean across nodes:
      template: linear
      x: timesteps
      y:
        data/tpc/reward.csv: reward_mean
        data/tpc_obstacle/reward.csv: reward_mean
        data/gpc/reward.csv: reward_mean
        data/gpc_obstacle/reward.csv: reward_mean
  - Lyapunov risk per epoch, mean across nodes:
      template: linear
      x: epoch
      y:
        data/tpc/lyapunov.csv: risk_mean
        data/tpc_obstacle/lyapunov.csv: risk_mean
        data/gpc/lyapunov.csv: risk_mean
        data/gpc_obstacle/lyapunov.csv: risk_mean
