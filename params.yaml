# lyapgraph parameters: every number the pipeline uses. Validated on load (src/lyapgraph/core/params.py
# documents each field and its range). "paper" marks the paper's value; the rest are ours
# (the paper leaves them open) and README.md/DESIGN notes give the reasoning.
seed: 0

system:
  name: paper           # the registered system (`lyapgraph systems` lists them)
  gaussians:            # (a_i, mu_i1, mu_i2, sigma_i), paper Table of Gaussian parameters
    - [-0.1, -1.4, 2.5, 1.8]
    - [0.2, 1.3, 2.2, 1.5]
    - [0.3, -3.4, -2.5, 2.0]
  u_max: 0.5            # paper
  bound: 5.0            # paper: R_bound = [-5, 5]^2
  dt: 0.01              # ours: with 600-step episodes this gives the paper's -15 -> -5 curves

node:
  init: nearest         # ours: from the nearest accepted node of earlier rounds, x8 fewer PPO
                        # steps at equal quality (README, "Warm start"); 'scratch' = paper (SB3's
                        # initial weights, make paper-strict)
  warm:                 # read with init: nearest
    max_distance: 4.6   # 2 eta_ub: a farther neighbour is no start (scratch)
    total_timesteps: 98304  # a warm node's budget (6 rollouts); a rejected one retrains cold
    min_timesteps: 32768    # the saturation stop's floor for a warm node (2 rollouts)
    lyapunov: scratch   # the fit's start: fresh weights ('nearest': the start node's net)
    restarts: 2         # ours: a warm attempt's extra fits before it falls back (as lyapunov)
  env:
    episode_steps: 600  # ours (6 s of system time)
    init_radius: 2.3    # ours: >= eta_ub, so the policy is trained where it will be certified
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
    epochs: 50          # paper
    n_samples: 1000     # paper
    sampling: radius    # ours: uniform in distance; by area leaves the equilibrium's
                        # neighbourhood almost empty and V < 0 there (README, "Lyapunov fit")
    sample_radius: 2.5  # ours: covers the whole radius search (eta_ub) and a margin
    margin: 0.1         # ours: rules out V = 0 (0 = paper's plain risk)
    exclude_radius: 0.05  # ours: V and dV vanish at the equilibrium
    restarts: 2         # ours: a rejected node gets up to 2 fresh Lyapunov fits (0 = paper)
    refit: fresh        # ours: a restart fits anew ('counterexamples': the failed net, trained
                        # on the radius search's violations; README, "Warm start")
    refit_epochs: 10    # read with counterexamples
    counterexamples: 200  # at most this many violating states a refit adds
    ce_copies: 4        # jittered copies of each, std ce_jitter
    ce_jitter: 0.02
    derivative: autograd  # ours: exact gradient ('finite_difference' = paper, h = fd_step)
    fd_step: 0.001      # paper
  roa:
    eta_ub: 2.3         # ours: from the density sweep (README, "Radius and density")
    eta_lb: 1.5         # ours: between rho and eta_ub
    d_eta: 0.05         # ours
    n_check: 1000       # paper
    n_level: 64
  equilibrium:
    settle_steps: 3000
    tol: 0.001
    aim_tol: 0.002      # ours: a node rests within this of its center (below switch_tol)
    aim_iterations: 6   # ours: re-aims of the trained policy (0 = paper: rest where PPO left it)
    aim: shift          # ours: s += offset, exact where the drift is flat (the field's max |f| is 0.11)

planner:
  rho: 1.3              # ours, inside the paper's eta_ub/2 < rho < eta_lb (the density sweep)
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
  switch_tol: 0.01      # paper
  max_steps_per_node: 5000

executor:
  kind: process
  workers: 2
  address: ""           # 'ray' only: a cluster to join ('auto', host:port); empty = local
  retries: 3            # 'ray' only: reruns of a pack whose worker died

audit:
  rollouts: 200
  steps: 2500
  tol: 0.02
  random_starts: 40
  seed: 11
  torch_threads: 1     # one per process: the audit's tasks run on the executor's workers

verify:                # ours: the formal verifier (the paper checks samples only)
  min_width: 0.002     # smallest box the branch and bound splits to
  max_boxes: 100000    # per node; when spent, the level drops below the boxes still open
  terminal_radius: 0.05  # first terminal box [x_eq +- 0.05]^2, then twice that, ...
  terminal_tries: 3
  region_factor: 1.5   # the proof's region [x_eq +- 1.5 eta]^2 within the box
  delta: 0.0           # no disturbance
  robustness_steps: 6  # bisection of the disturbance each quadratic funnel tolerates
  step_boxes: 4000     # boxes split per band to tighten the proved step bound of a hop
  workers: 2
  trust: ball          # a verified planner, its edge and query proofs trust the proved set's inscribed ball (ellipsoid: the proved ellipse too)
  cell_width: 0.03     # read with trust: cells (the side of the basin proof's cells)
  reach_boxes: 0        # ours: no reach proofs (edges and starts by containment alone)

sweep:                 # ours: node counts against rho, eta_ub and the coverage rim (lyapgraph sweep)
  eta_ub: [2.0, 2.3, 2.6, 2.9]
  rho_step: 0.1         # rho over (eta_ub / 2, eta_ub)
  rim: [0.0, 0.25, 0.5]
  seeds: 6
  workers: 2

baseline:              # ours: one PPO policy for the whole box, beside TPC and GPC (lyapgraph baseline)
  goal: [4, 4]
  init_radius: 12.8     # the far corner [-5, -5] is 12.73 from the goal
  episode_steps: 2500   # 25 s: crossing the box at |u| <= 0.5 takes ~23 s
  eta_ub: 12.8
  early_stop: false     # the tree's whole PPO budget is spent
  max_steps: 20000

scenarios:
  tpc:
    kind: tree
    seed: 1
    obstacles: []
    queries: [{goal: [4, 4], starts: [[-4, -4]]}]
  tpc_obstacle:
    kind: tree
    seed: 2
    obstacles: [{center: [2, 0], radius: 1.0, clearance: 2.5}]
    queries: [{goal: [4, 4], starts: [[-4, -4]]}]
  gpc:
    kind: graph
    seed: 3
    obstacles: []
    queries:
      - {goal: [4, 4], starts: [[-4, -4], [-3.5, 2.25], [4.5, -3]]}
      - {goal: [-0.75, -1], starts: [[3.75, 4], [3, -3.75], [-4, -3.5]]}
  gpc_obstacle:
    kind: graph
    seed: 4
    obstacles: [{center: [2, 0], radius: 1.0, clearance: 2.5}]
    queries:
      - {goal: [4, 4], starts: [[-4, -4], [-3.5, 2.25], [4.5, -3]]}
      - {goal: [-0.75, -1], starts: [[3.75, 4], [3, -3.75], [-4, -3.5]]}
  tpc_verified:         # ours: the paper's tpc, trusting only formally proved balls
    kind: tree
    seed: 1
    region: verified
    obstacles: []
    queries: [{goal: [4, 4], starts: [[-4, -4]]}]
  tpc_obstacle_verified:  # ours: the paper's tpc with its obstacle, proved balls only
    kind: tree
    seed: 2
    region: verified
    obstacles: [{center: [2, 0], radius: 1.0, clearance: 2.5}]
    queries: [{goal: [4, 4], starts: [[-4, -4]]}]
  gpc_obstacle_verified:  # ours: the paper's gpc with its obstacle, proved balls only
    kind: graph
    seed: 4
    region: verified
    obstacles: [{center: [2, 0], radius: 1.0, clearance: 2.5}]
    queries:
      - {goal: [4, 4], starts: [[-4, -4], [-3.5, 2.25], [4.5, -3]]}
      - {goal: [-0.75, -1], starts: [[3.75, 4], [3, -3.75], [-4, -3.5]]}
  gpc_verified:         # ours: the paper's gpc, trusting only formally proved balls
    kind: graph
    seed: 3
    region: verified
    obstacles: []
    queries:
      - {goal: [4, 4], starts: [[-4, -4], [-3.5, 2.25], [4.5, -3]]}
      - {goal: [-0.75, -1], starts: [[3.75, 4], [3, -3.75], [-4, -3.5]]}
