# Studies beside the reproduction, which the default `dvc repro` does not run (`make studies`,
# i.e. `dvc repro studies/dvc.yaml`; paths are the repository's, wdir: ..):
# - the seed spread: the paper's four scenarios built again with other seeds (replicate k:
#   the planner's draw seed + 1000 k, the nodes' base seed + k), beside the default build
#   (replicate 0, the main pipeline's). Adding a replicate to the matrix (and to the
#   summary's --replicates and deps) builds only the new one;
# - the single-policy baseline: one PPO policy for the goal [4, 4] over the whole box, with
#   the PPO steps the default tpc build spent, certified and proved as a node is;
# - the radius and density sweep: the planner with every node at its cap (node counts against
#   rho, eta_ub and the coverage rim, over draw seeds), minutes, no training.
# Their results are kept in git (cache: false), so the default pipeline's notebooks draw them
# (tab:spread, the baseline column, fig_density) without a dependency that would pull these
# stages into the default `dvc repro`; `make studies` runs them and then redraws those notebooks.
stages:
  build:
    matrix:
      scenario: [tpc, tpc_obstacle, gpc, gpc_obstacle]
      replicate: [1, 2]
    wdir: ..
    cmd: >-
      lyapgraph build ${item.scenario} --replicate ${item.replicate}
      --out data/spread/${item.scenario}-${item.replicate}
    deps:
      - src/lyapgraph
    params:
      - seed
      - system
      - node
      - planner
      - execution
      - scenarios.${item.scenario}
    outs:
      - data/spread/${item.scenario}-${item.replicate}/nodes:
          persist: true
      - data/spread/${item.scenario}-${item.replicate}/controller.json
      - data/spread/${item.scenario}-${item.replicate}/trajectories.json
    metrics:
      - data/spread/${item.scenario}-${item.replicate}/metrics.json:
          cache: false

  summary:
    wdir: ..
    cmd: >-
      lyapgraph spread --scenarios tpc tpc_obstacle gpc gpc_obstacle --replicates 2
      --out data/spread/summary.json
    deps:
      - data/tpc/metrics.json
      - data/tpc_obstacle/metrics.json
      - data/gpc/metrics.json
      - data/gpc_obstacle/metrics.json
      - data/spread/tpc-1/metrics.json
      - data/spread/tpc-2/metrics.json
      - data/spread/tpc_obstacle-1/metrics.json
      - data/spread/tpc_obstacle-2/metrics.json
      - data/spread/gpc-1/metrics.json
      - data/spread/gpc-2/metrics.json
      - data/spread/gpc_obstacle-1/metrics.json
      - data/spread/gpc_obstacle-2/metrics.json
    metrics:
      - data/spread/summary.json:
          cache: false

  baseline:
    wdir: ..
    cmd: lyapgraph baseline --budget-from data/tpc/metrics.json --out data/baseline
    deps:
      - src/lyapgraph
      - data/tpc/metrics.json
    params:
      - seed
      - system
      - node
      - execution
      - audit.seed
      - verify
      - baseline
      - scenarios
    outs:
      - data/baseline/nodes:
          persist: true
    metrics:
      - data/baseline/metrics.json:
          cache: false

  sweep:
    wdir: ..
    cmd: lyapgraph sweep --out data/sweep/density.json
    deps:
      - src/lyapgraph
    params:
      - system.bound
      - planner
      - sweep
      - scenarios.tpc
      - scenarios.tpc_obstacle
      - scenarios.gpc
      - scenarios.gpc_obstacle
    outs:
      - data/sweep/density.json:
          cache: false
