# The reproduction pipeline. `dvc repro` runs it with params.yaml; see README.md for profiles.
# A build stage trains its nodes (PPO), fits their Lyapunov nets and grows the tree or graph in
# one loop: Algorithms 2 and 3 need each node's certified region before they draw the next
# candidate, so "train nodes" and "fit Lyapunov nets" cannot be stages of their own without
# changing the algorithm. Trained nodes live in a persistent, content-addressed cache
# (data/<scenario>/nodes/<hash of center, system and node params>), so a change to one
# scenario retrains only the nodes it must, and an interrupted build resumes.
stages:
  build:
    foreach: [tpc, tpc_obstacle, gpc, gpc_obstacle]
    do:
      cmd: lyapgraph build ${item} --out data/${item}
      deps:
        - src/lyapgraph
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
