# lyapgraph parameters for the inertial robot (systems/dvc.yaml, `make systems`): a point mass
# pushed by a bounded force through the paper's terrain, p' = v, v' = grad h(p) - c v + sat(u).
# Same structure as params.yaml, validated the same way. "paper" marks the paper's value (its
# terrain, force bound, obstacle, starts and goals, algorithmic settings); the rest are ours,
# explained in README.md, "The inertial robot".
seed: 0

system:
  name: robot           # 4 states (p1, p2, v1, v2), 2 forces
  gaussians:            # paper: the terrain's Gaussian bumps (a_i, mu_i1, mu_i2, sigma_i)
    - [-0.1, -1.4, 2.5, 1.8]
    - [0.2, 1.3, 2.2, 1.5]
    - [0.3, -3.4, -2.5, 2.0]
  damping: 0.5          # ours: c; the top speed under full force is (0.5 + 0.11) / 0.5 = 1.2
  u_max: 0.5            # paper
  bound: 5.0            # paper: positions in [-5, 5]^2
  speed_bound: 2.0      # ours: velocities in [-2, 2]^2, above the top speed 1.2 the force reaches
  dt: 0.05              # ours: explicit Euler
  rest_margin: 0.05     # ours: a rest point keeps 5% of the force free (every position is one)

node:
  init: nearest         # ours: from the nearest accepted node of earlier rounds (README, "Warm start")
  warm:                 # read with init: nearest
    max_distance: 4.0   # 2 eta_ub: a farther neighbour is no start (scratch)
    total_timesteps: 98304  # a warm node's budget (6 rollouts); a rejected one retrains cold
    min_timesteps: 32768    # the saturation stop's floor for a warm node (2 rollouts)
    lyapunov: scratch   # the fit's start: fresh weights ('nearest': the start node's net)
    restarts: 11        # ours: 12 fits before a warm attempt falls back (benchmarks/README.md)
  env:
    episode_steps: 200  # ours (10 s of system time at dt 0.05: crossing a ball takes ~4 s)
    init_radius: 2.0    # ours: = eta_ub, so the policy is trained where it will be certified
    state_weight: 0.01  # paper
    control_weight: 0.01  # paper
  ppo:
    total_timesteps: 1000000  # paper
    n_envs: 8           # paper
    n_steps: 2048       # SB3 default (paper silent)
    batch_size: 256     # paper
    n_epochs: 10        # paper
    learning_rate: 0.0003  # paper
    gamma: 0.99         # paper
    gae_lambda: 0.95    # SB3 default
    clip_range: 0.2     # paper
    vf_coef: 0.5        # paper
    ent_coef: 0.0       # SB3 default
    max_grad_norm: 0.5  # SB3 default
    pi_arch: [128, 64]  # paper
    vf_arch: [128, 64]  # paper
    activation: leaky_relu  # paper
    vec_env: numpy      # ours: all 8 envs in one numpy step ('dummy' = SB3 reference)
    update: batched     # ours: many nodes' PPO as one stack per process ('fused' = one node's
                        # update written out, 'sb3' = SB3's own)
    stack: 8            # ours: 'batched' trains at most this many nodes at once in a process
    torch_threads: 1    # ours: one thread per process (tiny matrices; benchmarks/README.md)
    early_stop: true    # ours: stop once the deterministic return saturates (false = paper)
    eval_starts: 64
    eval_every: 1
    patience: 2         # ours: two scores in a row within rel_tol of the best -> stop
    rel_tol: 0.03
    min_timesteps: 150000
  lyapunov:
    hidden: [100, 100]  # paper (ReLU, ReLU, GELU output)
    learning_rate: 0.01 # paper
    batch_size: 32      # paper
    epochs: 30          # ours: 3000 states a fit (below)
    n_samples: 3000     # ours: 1000 leave the first annulus about the equilibrium thin
    sampling: radius    # ours: uniform in distance; by area leaves the equilibrium's
                        # neighbourhood almost empty and V < 0 there (README, "Lyapunov fit")
    sample_radius: 2.3  # ours: covers the whole radius search (eta_ub) and a margin
    margin: 0.1         # ours: rules out V = 0 (0 = paper's plain risk)
    exclude_radius: 0.2   # ours: V and dV vanish at the equilibrium
    restarts: 5         # ours: a fit takes ~2 s against PPO's ~15 s
    refit: counterexamples  # ours: a restart trains the failed net on the radius search's
                        # violations; the robot's fits fail near the excluded ball ('fresh':
                        # fit anew; benchmarks/README.md, "Why warm nodes fall back")
    refit_epochs: 10    # read with counterexamples
    counterexamples: 200  # at most this many violating states a refit adds
    ce_copies: 4        # jittered copies of each, std ce_jitter
    ce_jitter: 0.02
    derivative: autograd  # ours: exact gradient ('finite_difference' = paper, h = fd_step)
    fd_step: 0.001      # paper
  roa:
    eta_ub: 2.0         # ours: a ball holds speeds up to 2, the speed box's edge
    eta_lb: 1.3         # ours: between rho and eta_ub
    d_eta: 0.05         # ours
    n_check: 1000       # paper
    n_level: 64
  equilibrium:
    settle_steps: 3000
    tol: 0.001
    aim_tol: 0.01       # ours: a node rests within this of its center (below switch_tol)
    aim_iterations: 6   # ours: re-aims of the trained policy (0 = paper: rest where PPO left it)
    aim: shift          # ours: s += offset, exact where the drift is flat (as the paper's system)

planner:
  rho: 1.2              # ours, inside the paper's eta_ub/2 < rho < eta_lb
  max_samples: 20000    # K
  max_nodes: 80
  tree_batch: 4         # ours: candidates per round (benchmarks/README.md, "Scale")
  graph_batch: 4
  round_stall: 500      # a round closes after this many fruitless draws in a row
  coverage_grid: 101
  coverage_rim: 0.25    # ours: the 0.25 about an obstacle no admissible ball reaches does not count
  stall_samples: 5000
  plateau_rounds: 0     # ours: stop after this many rounds adding no coverage (0 = paper: never)
  edge_weight: distance
  bridge_nodes: 8       # ours: a goal the core does not reach, or a start whose nodes miss its goal (docs/design.md)
  region: ball          # paper ('sublevel': the sampled sublevel ball; 'verified': proved balls)

execution:
  switch_tol: 0.1       # ours: the funnels' terminal sets must hold 4-D boxes the verifier resolves
  max_steps_per_node: 5000

executor:
  kind: process
  workers: 2
  address: ""           # 'ray' only: a cluster to join ('auto', host:port); empty = local
  retries: 3            # 'ray' only: reruns of a pack whose worker died

audit:
  rollouts: 200
  steps: 2500
  tol: 0.1
  random_starts: 40
  seed: 11
  torch_threads: 1     # one per process: the audit's tasks run on the executor's workers

verify:                # ours: the formal verifier (the paper checks samples only)
  min_width: 0.005     # smallest box the branch and bound splits to
  max_boxes: 450000    # per node; when spent, the level drops below the boxes still open (benchmarks/README.md, "Proofs in n dimensions")
  terminal_radius: 0.1  # first terminal box [x_eq +- 0.1]^4, then twice that
  terminal_tries: 2
  region_factor: 0.2   # the proof's region [x_eq +- 0.2 eta]^4 = [x_eq +- 4 switch_tol]^4: in 4-D the budget proves the quadratic funnel there, not farther
  delta: 0.0           # no disturbance
  robustness_steps: 0  # not measured in 4-D (each step is a 4-D band proof)
  step_boxes: 4000     # boxes split per band to tighten the proved step bound of a hop
  workers: 2
  trust: ball          # what the edge, query and share proofs trust of a proved set: its inscribed ball (ellipsoid: the proved ellipse too)
  cell_width: 0.03     # read with trust: cells (the side of the basin proof's cells)
  reach_boxes: 40000   # ours: the boxes a hop's reach proof may split (a neighbour's switching
                       # ball or a start carried into a node's funnel; README, "The inertial robot")

sweep:                 # ours: node counts against rho, eta_ub and the coverage rim (lyapgraph sweep)
  eta_ub: [2.0, 2.3, 2.6, 2.9]
  rho_step: 0.1         # rho over (eta_ub / 2, eta_ub)
  rim: [0.0, 0.25, 0.5]
  seeds: 6
  workers: 2

baseline:              # ours: one PPO policy to the goal over the whole box, beside the graph
  goal: [4, 4, 0, 0]
  init_radius: 13.1     # the far corner [-5, -5, +-2, +-2] is 13.04 from the goal
  episode_steps: 600    # 30 s: crossing the box at the top speed 1.2 takes ~12 s
  eta_ub: 13.1
  early_stop: false     # the graph's whole PPO budget is spent
  max_steps: 20000

share:                 # ours: the box's share a graph brings to a goal (lyapgraph share)
  proved_samples: 20000   # Hoeffding: +-0.0096 at 95%
  simulated_samples: 2000 # +-0.030 at 95%
  seed: 5
  confidence: 0.95

scenarios:
  # States are (p1, p2, v1, v2); the paper's starts and goals at rest, and in the graphs two
  # starts moving (at 1 and 1.5 in a speed box of 2).
  tpc:
    kind: tree
    seed: 1
    obstacles: []
    queries: [{goal: [4, 4, 0, 0], starts: [[-4, -4, 0, 0]]}]
  tpc_obstacle:
    kind: tree
    seed: 2
    obstacles: [{center: [2, 0], radius: 1.0, clearance: 2.5}]
    queries: [{goal: [4, 4, 0, 0], starts: [[-4, -4, 0, 0]]}]
  gpc:
    kind: graph
    seed: 3
    obstacles: []
    queries:
      - {goal: [4, 4, 0, 0], starts: [[-4, -4, 0, 0], [-3.5, 2.25, 0, 0], [4.5, -3, 0, 0], [-4, -4, 1, 0]]}
      - {goal: [-0.75, -1, 0, 0], starts: [[3.75, 4, 0, 0], [3, -3.75, 0, 0], [-4, -3.5, 0, 0], [3, -3.75, 0, 1.5]]}
  gpc_obstacle:
    kind: graph
    seed: 4
    obstacles: [{center: [2, 0], radius: 1.0, clearance: 2.5}]
    queries:
      - {goal: [4, 4, 0, 0], starts: [[-4, -4, 0, 0], [-3.5, 2.25, 0, 0], [4.5, -3, 0, 0], [-4, -4, 1, 0]]}
      - {goal: [-0.75, -1, 0, 0], starts: [[3.75, 4, 0, 0], [3, -3.75, 0, 0], [-4, -3.5, 0, 0], [3, -3.75, 0, 1.5]]}
