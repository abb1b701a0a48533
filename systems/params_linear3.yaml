# lyapgraph parameters for the 3-D test system (tests/linear_system.py, registered from outside
# the package: `LYAPGRAPH_SYSTEMS=linear_system` with tests/ on the path), built in
# systems/dvc.yaml only for the verifier's scaling study beside the 2-D and 4-D systems:
# x' = A x + B sat(u), a lightly damped rotation in (x1, x2) and a decay in x3, one input,
# rest points on a line through the origin. Same structure as params.yaml.
seed: 0

system:
  name: linear3
  rate: 1.0
  damping: 0.5
  decay: 1.0
  u_max: 1.0
  bound: 2.0            # the box [-2, 2]^3
  dt: 0.02
  rest_margin: 0.1

node:
  init: nearest         # ours: from the nearest accepted node of earlier rounds (README, "Warm start")
  warm:                 # read with init: nearest
    max_distance: 1.2   # 2 eta_ub: a farther neighbour is no start (scratch)
    total_timesteps: 98304  # a warm node's budget (6 rollouts); a rejected one retrains cold
    min_timesteps: 32768    # the saturation stop's floor for a warm node (2 rollouts)
    lyapunov: scratch   # the fit's start: fresh weights ('nearest': the start node's net)
    restarts: 5         # ours: a warm attempt's extra fits before it falls back (as lyapunov)
  env:
    episode_steps: 300  # ours (6 s of system time at dt 0.02)
    init_radius: 0.6    # ours: = eta_ub, so the policy is trained where it will be certified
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
    sample_radius: 0.7  # ours: covers the whole radius search (eta_ub) and a margin
    margin: 0.1         # ours: rules out V = 0 (0 = paper's plain risk)
    exclude_radius: 0.05  # ours: V and dV vanish at the equilibrium
    restarts: 5         # ours: a fit takes ~2 s against PPO's ~15 s
    refit: fresh        # ours: a restart fits anew ('counterexamples': the failed net, trained
                        # on the radius search's violations; README, "Warm start")
    refit_epochs: 10    # read with counterexamples
    counterexamples: 200  # at most this many violating states a refit adds
    ce_copies: 4        # jittered copies of each, std ce_jitter
    ce_jitter: 0.02
    derivative: autograd  # ours: exact gradient ('finite_difference' = paper, h = fd_step)
    fd_step: 0.001      # paper
  roa:
    eta_ub: 0.6         # ours: the rest segment is 2.4 long
    eta_lb: 0.42        # ours: between rho and eta_ub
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
  rho: 0.36             # ours, inside the paper's eta_ub/2 < rho < eta_lb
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
  switch_tol: 0.1       # ours: the funnels' terminal sets must hold 3-D boxes the verifier resolves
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
  max_boxes: 200000    # per node; when spent, the level drops below the boxes still open
  terminal_radius: 0.05 # first terminal box [x_eq +- 0.05]^3, then twice that
  terminal_tries: 2
  region_factor: 1.5   # the proof's region [x_eq +- 1.5 eta]^3 within the box
  delta: 0.0           # no disturbance
  robustness_steps: 6  # bisection of the disturbance each quadratic funnel tolerates
  step_boxes: 4000     # boxes split per band to tighten the proved step bound of a hop
  workers: 2
  trust: ball          # what the edge, query and share proofs trust of a proved set: its inscribed ball (ellipsoid: the proved ellipse too)
  cell_width: 0.03     # read with trust: cells (the side of the basin proof's cells)
  reach_boxes: 0        # ours: no reach proofs (edges and starts by containment alone)

sweep:                 # ours: node counts against rho, eta_ub and the coverage rim (lyapgraph sweep)
  eta_ub: [2.0, 2.3, 2.6, 2.9]
  rho_step: 0.1         # rho over (eta_ub / 2, eta_ub)
  rim: [0.0, 0.25, 0.5]
  seeds: 6
  workers: 2

baseline:              # ours: one PPO policy to the goal over the whole box, beside the graph
  goal: [0, 0, 0]
  init_radius: 3.5      # the box's corners are 3.46 from the origin
  episode_steps: 600    # 12 s
  eta_ub: 3.5
  early_stop: false     # the graph's whole PPO budget is spent
  max_steps: 20000

share:                 # ours: the box's share a graph brings to a goal (lyapgraph share)
  proved_samples: 20000   # Hoeffding: +-0.0096 at 95%
  simulated_samples: 2000 # +-0.030 at 95%
  seed: 5
  confidence: 0.95

scenarios:
  line:                 # the tree along the rest line, from x*(u* = 0.8) to the origin
    kind: tree
    seed: 1
    obstacles: []
    queries: [{goal: [0, 0, 0], starts: [[0.64, 0.32, 0.8]]}]
