# Tiny budgets: every stage end to end in seconds (tests and CI smoke).
seed: 0
system:
  gaussians:
  - [-0.1, -1.4, 2.5, 1.8]
  - [0.2, 1.3, 2.2, 1.5]
  - [0.3, -3.4, -2.5, 2.0]
  u_max: 0.5
  bound: 5.0
  dt: 0.01
node:
  env: {episode_steps: 100, init_radius: 2.0, state_weight: 0.01, control_weight: 0.01}
  ppo:
    total_timesteps: 1024
    n_envs: 8
    n_steps: 64
    batch_size: 64
    n_epochs: 2
    learning_rate: 0.0003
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
    torch_threads: 1
    early_stop: true
    eval_starts: 8
    eval_every: 1
    patience: 3
    rel_tol: 0.01
    min_timesteps: 0
  lyapunov:
    hidden: [100, 100]
    learning_rate: 0.01
    batch_size: 32
    epochs: 2
    n_samples: 128
    sampling: radius
    sample_radius: 2.2
    margin: 0.1
    exclude_radius: 0.05
    derivative: autograd
    fd_step: 0.001
  roa: {eta_ub: 2.0, eta_lb: 1.2, d_eta: 0.05, n_check: 100, region: ball, n_level: 16}
  equilibrium: {settle_steps: 500, tol: 1.0}
planner: {rho: 1.1, max_samples: 2000, max_nodes: 12, batch: 2, coverage_grid: 21,
  stall_samples: 300, edge_weight: distance}
execution: {switch_tol: 0.01, max_steps_per_node: 800}
executor: {kind: serial, workers: 1}
scenarios:
  tpc:
    kind: tree
    seed: 1
    obstacles: []
    queries:
    - goal: [4, 4]
      starts:
      - [-4, -4]
  tpc_obstacle:
    kind: tree
    seed: 2
    obstacles:
    - center: [2, 0]
      radius: 1.0
      clearance: 2.5
    queries:
    - goal: [4, 4]
      starts:
      - [-4, -4]
  gpc:
    kind: graph
    seed: 3
    obstacles: []
    queries:
    - goal: [4, 4]
      starts:
      - [-4, -4]
      - [-3.5, 2.25]
      - [4.5, -3]
    - goal: [-0.75, -1]
      starts:
      - [3.75, 4]
      - [3, -3.75]
      - [-4, -3.5]
  gpc_obstacle:
    kind: graph
    seed: 4
    obstacles:
    - center: [2, 0]
      radius: 1.0
      clearance: 2.5
    queries:
    - goal: [4, 4]
      starts:
      - [-4, -4]
      - [-3.5, 2.25]
      - [4.5, -3]
    - goal: [-0.75, -1]
      starts:
      - [3.75, 4]
      - [3, -3.75]
      - [-4, -3.5]
