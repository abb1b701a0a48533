# Smoke parameters for the pendulum (scripts/smoke.sh, tests): systems/params.yaml's system on
# tiny_params.yaml's budgets, radii for its box, and one tree whose start lies in the goal
# node's ball: a tiny node trained, certified and proved in seconds.
seed: 0
system: {name: pendulum, mass: 0.15, length: 0.5, damping: 0.1, gravity: 9.81, u_max: 0.75, theta_bound: 12.0,
  omega_bound: 12.0, omega_unit: 4.0, dt: 0.05, rest_margin: 0.05}
node:
  init: scratch
  warm: {max_distance: 3.0, total_timesteps: 8192, min_timesteps: 2048, lyapunov: scratch, restarts: 5}
  env: {episode_steps: 100, init_radius: 1.0, state_weight: 0.01, control_weight: 0.01}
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
    n_samples: 3000
    sampling: radius
    sample_radius: 1.1
    margin: 0.1
    exclude_radius: 0.1
    restarts: 5
    refit: fresh
    refit_epochs: 10
    counterexamples: 200
    ce_copies: 4
    ce_jitter: 0.02
    derivative: autograd
    fd_step: 0.001
  roa: {eta_ub: 1.0, eta_lb: 0.6, d_eta: 0.05, n_check: 300, n_level: 32}
  equilibrium: {settle_steps: 1000, tol: 0.001, aim_tol: 0.01, aim_iterations: 6, aim: secant}
planner: {rho: 0.55, max_samples: 3000, max_nodes: 6, tree_batch: 2, graph_batch: 2, round_stall: 500,
  coverage_grid: 21, coverage_rim: 0.0, stall_samples: 500, edge_weight: distance, bridge_nodes: 4, region: ball,
  plateau_rounds: 0}
execution: {switch_tol: 0.1, max_steps_per_node: 5000}
executor: {kind: serial, workers: 1, address: '', retries: 3}
audit: {rollouts: 32, steps: 800, tol: 0.1, random_starts: 4, seed: 11, torch_threads: 1}
verify: {min_width: 0.002, max_boxes: 6000, terminal_radius: 0.1, terminal_tries: 2, region_factor: 1.5,
  delta: 0.0, robustness_steps: 3, step_boxes: 4000, workers: 1, trust: ellipsoid, cell_width: 0.05, reach_boxes: 0}
sweep:
  eta_ub: [1.0, 2.0]
  rho_step: 0.3
  rim: [0.0, 0.25]
  seeds: 2
  workers: 1
baseline:
  goal: [0.0, 0.0]
  init_radius: 2.0
  episode_steps: 300
  eta_ub: 2.0
  early_stop: false
  max_steps: 3000
share: {proved_samples: 20000, simulated_samples: 200, seed: 5, confidence: 0.95}
scenarios:
  swing_up:
    kind: tree
    seed: 1
    obstacles: []
    queries:
    - goal: [0.0, 0.0]
      starts:
      - [0.3, 0.0]
