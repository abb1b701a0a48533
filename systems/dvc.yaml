# The systems beyond the paper's, each proved by the verifier (`make systems`, i.e.
# `dvc repro systems/dvc.yaml`; paths are the repository's, wdir: ..). The default `dvc repro`
# stays the paper's. Each system has its own params file beside this one:
# - the torque-limited pendulum (systems/params.yaml at u_max = 0.75, the benchmark's hard
#   case, and systems/params_u6.yaml at u_max = 6): the swing-up tree from hanging to upright,
#   the graph over the rest line with six starts (both hanging states, two fast ones, two box
#   corners) to upright and to a held tilt, the graph with a forbidden disc in the phase plane;
#   their audits, proofs and the shares of the box
#   the graphs bring home (proved and simulated), and one policy for the whole box beside
#   them (the single certificate).
# Outputs land in data/systems/<system>/<scenario>; the small results (metrics, audits,
# proofs' summaries, shares, figures, tables) are kept in git (cache: false), so the report
# draws them without pulling this pipeline into the default `dvc repro`.
stages:
  build:
    foreach:
      pendulum-swing_up: {name: swing_up, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph: {name: rest_graph, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle: {name: rest_graph_obstacle, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph: {name: rest_graph, params: systems/params_u6.yaml, out: data/systems/pendulum_u6}
      robot-tpc: {name: tpc, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-tpc_obstacle: {name: tpc_obstacle, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc: {name: gpc, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc_obstacle: {name: gpc_obstacle, params: systems/params_robot.yaml, out: data/systems/robot}
    do:
      wdir: ..
      cmd: >-
        lyapgraph build ${item.name} --params ${item.params}
        --out ${item.out}/${item.name}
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
        - ${item.params}:
            - seed
            - system
            - node
            - planner
            - execution
            - verify
            - scenarios.${item.name}
      outs:
        - ${item.out}/${item.name}/nodes:
            persist: true
        - ${item.out}/${item.name}/controller.json:
            cache: false
        - ${item.out}/${item.name}/trajectories.json:
            cache: false
      metrics:
        - ${item.out}/${item.name}/metrics.json:
            cache: false

  build_verified:       # a build that trusts only proved balls: its nodes are proved as it grows
    foreach:
      pendulum-swing_up_verified: {name: swing_up_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_verified: {name: rest_graph_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle_verified: {name: rest_graph_obstacle_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph_verified: {name: rest_graph_verified, params: systems/params_u6_verified.yaml, out: data/systems/pendulum_u6}
      robot-gpc_verified: {name: gpc_verified, params: systems/params_robot_verified.yaml, out: data/systems/robot}
    do:
      wdir: ..
      cmd: >-
        lyapgraph build ${item.name} --params ${item.params}
        --out ${item.out}/${item.name}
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
        - ${item.params}:
            - seed
            - system
            - node
            - planner
            - execution
            - verify
            - scenarios.${item.name}
      outs:
        - ${item.out}/${item.name}/nodes:
            persist: true
        - ${item.out}/${item.name}/build_proofs:
            persist: true
        - ${item.out}/${item.name}/controller.json:
            cache: false
        - ${item.out}/${item.name}/trajectories.json:
            cache: false
      metrics:
        - ${item.out}/${item.name}/metrics.json:
            cache: false

  audit:
    foreach:
      pendulum-swing_up: {name: swing_up, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph: {name: rest_graph, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle: {name: rest_graph_obstacle, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph: {name: rest_graph, params: systems/params_u6.yaml, out: data/systems/pendulum_u6}
      pendulum-swing_up_verified: {name: swing_up_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_verified: {name: rest_graph_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle_verified: {name: rest_graph_obstacle_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph_verified: {name: rest_graph_verified, params: systems/params_u6_verified.yaml, out: data/systems/pendulum_u6}
      robot-tpc: {name: tpc, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-tpc_obstacle: {name: tpc_obstacle, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc: {name: gpc, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc_obstacle: {name: gpc_obstacle, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc_verified: {name: gpc_verified, params: systems/params_robot_verified.yaml, out: data/systems/robot}
    do:
      wdir: ..
      cmd: >-
        lyapgraph audit ${item.out}/${item.name} --params ${item.params}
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
        - ${item.out}/${item.name}/controller.json
        - ${item.out}/${item.name}/nodes
      params:
        - ${item.params}:
            - audit
            - execution
            - planner.edge_weight
      metrics:
        - ${item.out}/${item.name}/audit.json:
            cache: false

  verify:
    foreach:
      pendulum-swing_up: {name: swing_up, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph: {name: rest_graph, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle: {name: rest_graph_obstacle, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph: {name: rest_graph, params: systems/params_u6.yaml, out: data/systems/pendulum_u6}
      pendulum-swing_up_verified: {name: swing_up_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_verified: {name: rest_graph_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle_verified: {name: rest_graph_obstacle_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph_verified: {name: rest_graph_verified, params: systems/params_u6_verified.yaml, out: data/systems/pendulum_u6}
      robot-tpc: {name: tpc, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-tpc_obstacle: {name: tpc_obstacle, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc: {name: gpc, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc_obstacle: {name: gpc_obstacle, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc_verified: {name: gpc_verified, params: systems/params_robot_verified.yaml, out: data/systems/robot}
    do:
      wdir: ..
      cmd: >-
        lyapgraph verify ${item.out}/${item.name} --params ${item.params}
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
        - ${item.out}/${item.name}/controller.json
        - ${item.out}/${item.name}/nodes
      params:
        - ${item.params}:
            - verify
            - system
            - node.lyapunov.exclude_radius
            - execution.switch_tol
            - execution.max_steps_per_node
            - planner.edge_weight
      outs:
        - ${item.out}/${item.name}/proofs:
            persist: true
        - ${item.out}/${item.name}/verify_leaves.npz:
            cache: false
      metrics:
        - ${item.out}/${item.name}/verify.json:
            cache: false

  share:
    foreach:
      pendulum-swing_up: {name: swing_up, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph: {name: rest_graph, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle: {name: rest_graph_obstacle, params: systems/params.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph: {name: rest_graph, params: systems/params_u6.yaml, out: data/systems/pendulum_u6}
      pendulum-swing_up_verified: {name: swing_up_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_verified: {name: rest_graph_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum-rest_graph_obstacle_verified: {name: rest_graph_obstacle_verified, params: systems/params_verified.yaml, out: data/systems/pendulum}
      pendulum_u6-rest_graph_verified: {name: rest_graph_verified, params: systems/params_u6_verified.yaml, out: data/systems/pendulum_u6}
      robot-gpc: {name: gpc, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc_obstacle: {name: gpc_obstacle, params: systems/params_robot.yaml, out: data/systems/robot}
      robot-gpc_verified: {name: gpc_verified, params: systems/params_robot_verified.yaml, out: data/systems/robot}
    do:
      wdir: ..
      cmd: >-
        lyapgraph share ${item.out}/${item.name} --params ${item.params}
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
        - ${item.out}/${item.name}/controller.json
        - ${item.out}/${item.name}/nodes
        - ${item.out}/${item.name}/verify.json
      params:
        - ${item.params}:
            - share
            - execution
            - planner.edge_weight
            - verify.trust
            - verify.reach_boxes
            - verify.min_width
      metrics:
        - ${item.out}/${item.name}/share.json:
            cache: false

  baseline:
    foreach:
      pendulum: {params: systems/params.yaml, out: data/systems/pendulum, budget: rest_graph}
      pendulum_u6: {params: systems/params_u6.yaml, out: data/systems/pendulum_u6, budget: rest_graph}
      robot: {params: systems/params_robot.yaml, out: data/systems/robot, budget: gpc}
    do:
      wdir: ..
      cmd: >-
        lyapgraph baseline --params ${item.params}
        --budget-from ${item.out}/${item.budget}/metrics.json --out ${item.out}/baseline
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
        - ${item.out}/${item.budget}/metrics.json
      params:
        - ${item.params}:
            - seed
            - system
            - node
            - execution
            - audit.seed
            - verify
            - baseline
            - scenarios
      outs:
        - ${item.out}/baseline/nodes:
            persist: true
      metrics:
        - ${item.out}/baseline/metrics.json:
            cache: false

  # ---- the 3-D test system (tests/linear_system.py, registered from outside the package),
  # built and proved only for the verifier's scaling study beside the 2-D and 4-D systems
  linear3:
    wdir: ..
    cmd: >-
      env PYTHONPATH=tests LYAPGRAPH_SYSTEMS=linear_system
      lyapgraph build line --params systems/params_linear3.yaml --out data/systems/linear3/line &&
      env PYTHONPATH=tests LYAPGRAPH_SYSTEMS=linear_system
      lyapgraph verify data/systems/linear3/line --params systems/params_linear3.yaml
    deps:
      - tests/linear_system.py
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
      - systems/params_linear3.yaml:
          - seed
          - system
          - node
          - planner
          - execution
          - verify
          - scenarios.line
    outs:
      - data/systems/linear3/line/nodes:
          persist: true
      - data/systems/linear3/line/proofs:
          persist: true
      - data/systems/linear3/line/controller.json:
          cache: false
      - data/systems/linear3/line/trajectories.json:
          cache: false
      - data/systems/linear3/line/verify_leaves.npz:
          cache: false
    metrics:
      - data/systems/linear3/line/metrics.json:
          cache: false
      - data/systems/linear3/line/verify.json:
          cache: false

  # ---- the verifier against the state's dimension (benchmarks/scaling.py): one octave of a
  # linear funnel's proof in 2, 3 and 4 dimensions, and the trained nodes of each pipeline
  # (the paper's from its committed results snapshot, docs/results.json)
  scaling:
    wdir: ..
    cmd: >-
      python benchmarks/scaling.py --out data/systems/scaling/scaling.json
      --node paper:2:docs/results.json:tpc
      --node pendulum:2:data/systems/pendulum/rest_graph/verify.json
      --node linear3:3:data/systems/linear3/line/verify.json
      --node robot:4:data/systems/robot/tpc/verify.json
    deps:
      - benchmarks/scaling.py
      - tests/linear_system.py
      - src/lyapgraph/__init__.py
      - src/lyapgraph/core
      - src/lyapgraph/systems
      - src/lyapgraph/checks
      - docs/results.json
      - data/systems/pendulum/rest_graph/verify.json
      - data/systems/linear3/line/verify.json
      - data/systems/robot/tpc/verify.json
    outs:
      - data/systems/scaling/scaling.json:
          cache: false

  # ---- the figures and the tables of the report's pendulum section: the notebook only loads
  # the outputs above and writes paper/systems, kept in git; the report includes them, and
  # `make systems` rebuilds it (paper/systems is not among the report stage's deps, so the
  # default `dvc repro` never pulls this pipeline in)
  pendulum:
    wdir: ..
    cmd: lyapgraph notebook notebooks/pendulum.py --out data/notebooks/pendulum.ipynb
    deps:
      - notebooks/pendulum.py
      - systems/anchors.yaml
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
      - data/systems/pendulum/swing_up/nodes
      - data/systems/pendulum/swing_up/verify.json
      - data/systems/pendulum/swing_up/controller.json
      - data/systems/pendulum/swing_up/trajectories.json
      - data/systems/pendulum/swing_up/share.json
      - data/systems/pendulum/rest_graph/nodes
      - data/systems/pendulum/rest_graph/verify.json
      - data/systems/pendulum/rest_graph/controller.json
      - data/systems/pendulum/rest_graph/trajectories.json
      - data/systems/pendulum/rest_graph/share.json
      - data/systems/pendulum/rest_graph/audit.json
      - data/systems/pendulum/rest_graph_obstacle/share.json
      - data/systems/pendulum/rest_graph_obstacle/verify.json
      - data/systems/pendulum_u6/rest_graph/share.json
      - data/systems/pendulum_u6/rest_graph/verify.json
      - data/systems/pendulum/baseline/metrics.json
      - data/systems/pendulum_u6/baseline/metrics.json
      - data/systems/pendulum/swing_up/metrics.json
      - data/systems/pendulum/rest_graph/metrics.json
      - data/systems/pendulum/rest_graph_obstacle/metrics.json
      - data/systems/pendulum_u6/rest_graph/metrics.json
      - data/systems/pendulum_u6/rest_graph_verified/nodes
      - data/systems/pendulum_u6/rest_graph_verified/verify.json
      - data/systems/pendulum_u6/rest_graph_verified/controller.json
      - data/systems/pendulum_u6/rest_graph_verified/trajectories.json
      - data/systems/pendulum_u6/rest_graph_verified/share.json
      - data/systems/pendulum_u6/rest_graph_verified/metrics.json
      - data/systems/pendulum/swing_up_verified/nodes
      - data/systems/pendulum/swing_up_verified/verify.json
      - data/systems/pendulum/swing_up_verified/controller.json
      - data/systems/pendulum/swing_up_verified/trajectories.json
      - data/systems/pendulum/swing_up_verified/share.json
      - data/systems/pendulum/swing_up_verified/metrics.json
      - data/systems/pendulum/rest_graph_verified/nodes
      - data/systems/pendulum/rest_graph_verified/verify.json
      - data/systems/pendulum/rest_graph_verified/controller.json
      - data/systems/pendulum/rest_graph_verified/trajectories.json
      - data/systems/pendulum/rest_graph_verified/share.json
      - data/systems/pendulum/rest_graph_verified/metrics.json
      - data/systems/pendulum/rest_graph_obstacle_verified/nodes
      - data/systems/pendulum/rest_graph_obstacle_verified/verify.json
      - data/systems/pendulum/rest_graph_obstacle_verified/controller.json
      - data/systems/pendulum/rest_graph_obstacle_verified/trajectories.json
      - data/systems/pendulum/rest_graph_obstacle_verified/share.json
      - data/systems/pendulum/rest_graph_obstacle_verified/metrics.json
      - systems/params_u6.yaml
      - systems/params_u6_verified.yaml
      - systems/params_verified.yaml
    params:
      - systems/params.yaml:
          - system
          - scenarios
          - verify
    outs:
      - paper/systems/fig_pendulum.png:
          cache: false
      - paper/systems/fig_pendulum_cells.png:
          cache: false
      - paper/systems/fig_pendulum_time.png:
          cache: false
      - paper/systems/fig_pendulum_graph.png:
          cache: false
      - paper/systems/fig_pendulum_verified.png:
          cache: false
      - paper/systems/pendulum.tex:
          cache: false
      - paper/systems/pendulum_numbers.tex:
          cache: false
      - data/notebooks/pendulum.ipynb:
          cache: false

  # the figures and the tables of the report's robot section (as the pendulum's)
  robot:
    wdir: ..
    cmd: lyapgraph notebook notebooks/robot.py --out data/notebooks/robot.ipynb
    deps:
      - notebooks/robot.py
      - docs/results.json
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
      - data/systems/scaling/scaling.json
      - data/systems/robot/baseline/metrics.json
      - data/systems/robot/gpc/share.json
      - data/systems/robot/tpc/nodes
      - data/systems/robot/tpc/controller.json
      - data/systems/robot/tpc/trajectories.json
      - data/systems/robot/tpc/metrics.json
      - data/systems/robot/tpc/verify.json
      - data/systems/robot/tpc/audit.json
      - data/systems/robot/tpc_obstacle/nodes
      - data/systems/robot/tpc_obstacle/controller.json
      - data/systems/robot/tpc_obstacle/trajectories.json
      - data/systems/robot/tpc_obstacle/metrics.json
      - data/systems/robot/tpc_obstacle/verify.json
      - data/systems/robot/tpc_obstacle/audit.json
      - data/systems/robot/gpc/nodes
      - data/systems/robot/gpc/controller.json
      - data/systems/robot/gpc/trajectories.json
      - data/systems/robot/gpc/metrics.json
      - data/systems/robot/gpc/verify.json
      - data/systems/robot/gpc/audit.json
      - data/systems/robot/gpc_obstacle/nodes
      - data/systems/robot/gpc_obstacle/controller.json
      - data/systems/robot/gpc_obstacle/trajectories.json
      - data/systems/robot/gpc_obstacle/metrics.json
      - data/systems/robot/gpc_obstacle/verify.json
      - data/systems/robot/gpc_obstacle/audit.json
      - data/systems/robot/gpc_verified/nodes
      - data/systems/robot/gpc_verified/controller.json
      - data/systems/robot/gpc_verified/trajectories.json
      - data/systems/robot/gpc_verified/metrics.json
      - data/systems/robot/gpc_verified/verify.json
      - data/systems/robot/gpc_verified/audit.json
      - data/systems/robot/gpc_verified/share.json
    params:
      - systems/params_robot.yaml:
          - system
          - scenarios
          - verify.reach_boxes
      - systems/params_robot_verified.yaml:
          - verify.trust
          - scenarios
    outs:
      - paper/systems/fig_robot.png:
          cache: false
      - paper/systems/fig_robot_verified.png:
          cache: false
      - paper/systems/fig_robot_time.png:
          cache: false
      - paper/systems/fig_robot_scaling.png:
          cache: false
      - paper/systems/robot.tex:
          cache: false
      - paper/systems/robot_scaling.tex:
          cache: false
      - paper/systems/robot_numbers.tex:
          cache: false
      - data/notebooks/robot.ipynb:
          cache: false
