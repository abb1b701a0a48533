# Smoke parameters: the paper's pipeline end to end on tiny budgets (tests, CI, `make smoke`).
# Same structure as params.yaml; only budgets, radii and the scenarios shrink. Results are
# meaningless as control; they exercise every stage in seconds per node.
seed: 0
system:
  name: paper           # the registered system (`lyapgraph systems` lists them)
  gaussians:
  - [-0.1, -1.4, 2.5, 1.8]
  - [0.2, 1.3, 2.2, 1.5]
  - [0.3, -3.4, -2.5, 2.0]
  u_max: 0.5
  bound: 5.0
  dt: 0.01
node:
  init: scratch
  warm: {max_distance: 3.0, total_timesteps: 8192, min_timesteps: 2048, lyapunov: scratch, restarts: 2}
  env: {episode_steps: 200, init_radius: 1.0, state_weight: 0.01, control_weight: 0.01}
  ppo:
    total_timesteps: 32768
    n_envs: 8
    n_steps: 256
    batch_size: 256
    n_epochs: 10
    learning_rate: 0.003
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    vf_coef: 0.5
    ent_coef: 0.0
    max_grad_norm: 0.5
    pi_arch: [128, 64]
    vf_arch: [128, 64]
    activation: leaky_relu
    vec_env: numpy
    update: fused
    stack: 4
    torch_threads: 1
    early_stop: false
    eval_starts: 16
    eval_every: 1
    patience: 3
    rel_tol: 0.01
    min_timesteps: 0
  lyapunov:
    hidden: [100, 100]
    learning_rate: 0.01
    batch_size: 32
    epochs: 20
    n_samples: 300
    sampling: radius
    sample_radius: 1.0
    margin: 0.1
    exclude_radius: 0.05
    restarts: 2
    refit: fresh
    refit_epochs: 10
    counterexamples: 200
    ce_copies: 4
    ce_jitter: 0.02
    derivative: autograd
    fd_step: 0.001
  roa: {eta_ub: 1.0, eta_lb: 0.6, d_eta: 0.05, n_check: 300, n_level: 32}
  equilibrium: {settle_steps: 1000, tol: 0.001, aim_tol: 0.002, aim_iterations: 6, aim: shift}
planner: {rho: 0.55, max_samples: 3000, max_nodes: 6, tree_batch: 2, graph_batch: 2, round_stall: 500, coverage_grid: 21, coverage_rim: 0.0,
  stall_samples: 500, edge_weight: distance, bridge_nodes: 4, region: ball,
  plateau_rounds: 0}
execution: {switch_tol: 0.01, max_steps_per_node: 5000}
executor: {kind: serial, workers: 1, address: "", retries: 3}
audit: {rollouts: 32, steps: 800, tol: 0.05, random_starts: 4, seed: 11, torch_threads: 1}
verify: {min_width: 0.004, max_boxes: 100000, terminal_radius: 0.05, terminal_tries: 3,
  region_factor: 1.5, delta: 0.0, robustness_steps: 3, step_boxes: 4000, workers: 1, trust: ball, cell_width: 0.05, reach_boxes: 0}
sweep: {eta_ub: [1.0, 2.0], rho_step: 0.3, rim: [0.0, 0.25], seeds: 2, workers: 1}
baseline: {goal: [1.0, 1.0], init_radius: 2.0, episode_steps: 300, eta_ub: 2.0,
  early_stop: false, max_steps: 3000}
scenarios:
  tpc:
    kind: tree
    seed: 1
    obstacles: []
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [0.2, 0.3]
  tpc_obstacle:
    kind: tree
    seed: 2
    obstacles:
    - center: [2.5, 0.0]
      radius: 0.3
      clearance: 0.9
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [0.2, 0.3]
  gpc:
    kind: graph
    seed: 3
    obstacles: []
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [1.3, 1.2]
      - [0.6, 0.9]
    - goal: [1.4, 0.7]
      starts:
      - [1.2, 1.2]
  gpc_obstacle:
    kind: graph
    seed: 4
    obstacles:
    - center: [2.5, 0.0]
      radius: 0.3
      clearance: 0.9
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [1.3, 1.2]
  gpc_verified:
    kind: graph
    seed: 3
    region: verified
    obstacles: []
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [1.3, 1.2]
      - [0.6, 0.9]
    - goal: [1.4, 0.7]
      starts:
      - [1.2, 1.2]
  tpc_verified:
    kind: tree
    seed: 1
    region: verified
    obstacles: []
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [0.2, 0.3]
  tpc_obstacle_verified:
    kind: tree
    seed: 2
    region: verified
    obstacles:
    - center: [2.5, 0.0]
      radius: 0.3
      clearance: 0.9
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [0.2, 0.3]
  gpc_obstacle_verified:
    kind: graph
    seed: 4
    region: verified
    obstacles:
    - center: [2.5, 0.0]
      radius: 0.3
      clearance: 0.9
    queries:
    - goal: [1.0, 1.0]
      starts:
      - [1.3, 1.2]
