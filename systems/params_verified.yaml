# lyapgraph parameters for the pendulum at u_max = 0.75 built from proved sets only (systems/dvc.yaml):
# systems/params.yaml with every scenario's planner trusting what the verifier proves of each
# node as it is synthesized (region: verified; verify.trust: cells, so the proved cells of each
# node's basin, beside its proved ellipse and ball: README.md, "The pendulum").
seed: 0

system:
  name: pendulum        # the benchmark's torque-limited pendulum (Yang, Dai et al. 2024)
  mass: 0.15            # benchmark
  length: 0.5           # benchmark
  damping: 0.1          # benchmark: beta
  gravity: 9.81         # benchmark
  u_max: 0.75           # benchmark's hard case (m g l = 0.736)
  theta_bound: 12.0     # benchmark: [-12, 12]^2, theta unwrapped
  omega_bound: 12.0
  omega_unit: 5.0       # ours: the state is (theta, omega / 5), near sqrt(g / l) = 4.43: a round phase portrait for ball funnels
  dt: 0.05              # benchmark: explicit Euler
  rest_margin: 0.05     # ours: a rest point keeps 5% of the torque free

node:
  init: nearest         # ours: from the nearest accepted node of earlier rounds (README, "Warm start")
  warm:                 # read with init: nearest
    max_distance: 6.0   # 2 eta_ub: a farther neighbour is no start (scratch)
    total_timesteps: 98304  # a warm node's budget (6 rollouts); a rejected one retrains cold
    min_timesteps: 32768    # the saturation stop's floor for a warm node (2 rollouts)
    lyapunov: scratch   # the fit's start: fresh weights ('nearest': the start node's net)
    restarts: 5         # ours: a warm attempt's extra fits before it falls back (as lyapunov)
  env:
    episode_steps: 200  # ours (10 s of system time at dt 0.05)
    init_radius: 2.5    # ours: the policy is trained where most of its certificate lies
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
    sample_radius: 3.3  # ours: covers the whole radius search (eta_ub) and a margin
    margin: 0.1         # ours: rules out V = 0 (0 = paper's plain risk)
    exclude_radius: 0.3   # ours: V and dV vanish at the equilibrium; below 0.3 the fit's first annuli fail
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
    eta_ub: 3.0         # ours: a node's ball may hold a box corner [+-12, -+2.4]
    eta_lb: 1.6         # ours: between rho and eta_ub
    d_eta: 0.05         # ours
    n_check: 1000       # paper
    n_level: 64
  equilibrium:
    settle_steps: 3000
    tol: 0.001
    aim_tol: 0.01       # ours: a node rests within this of its center (below switch_tol)
    aim_iterations: 6   # ours: re-aims of the trained policy (0 = paper: rest where PPO left it)
    aim: secant         # ours: gravity moves the rest point by x2-3 the shift; a secant step follows it

planner:
  rho: 1.55              # ours, inside the paper's eta_ub/2 < rho < eta_lb
  max_samples: 20000    # K
  max_nodes: 80
  tree_batch: 4         # ours: candidates per round (benchmarks/README.md, "Scale")
  graph_batch: 4
  round_stall: 500      # a round closes after this many fruitless draws in a row
  coverage_grid: 101
  coverage_rim: 0.25    # ours: the 0.25 about an obstacle no admissible ball reaches does not count
  stall_samples: 5000
  plateau_rounds: 1     # ours: stop once a round's nodes cover no new rest point (one node's proved
                        # cells hold nearly all of them; README, "The pendulum"); 0 = paper
  edge_weight: distance
  bridge_nodes: 8       # ours: a goal the core does not reach, or a start whose nodes miss its goal (docs/design.md)
  region: ball          # paper ('sublevel': the sampled sublevel ball; 'verified': proved balls)

execution:
  switch_tol: 0.1       # ours: the box is 24 wide; the funnels' terminal sets must hold boxes the verifier resolves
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
  min_width: 0.002     # smallest box the branch and bound splits to
  max_boxes: 6000      # per node; when spent, the level drops below the boxes still open
  terminal_radius: 0.15  # first terminal box [x_eq +- 0.15]^2, then twice that (the fit leaves out 0.3)
  terminal_tries: 2
  region_factor: 1.5   # the proof's region [x_eq +- 1.5 eta]^2 within the box
  delta: 0.0           # no disturbance
  robustness_steps: 6  # bisection of the disturbance each quadratic funnel tolerates
  step_boxes: 4000     # boxes split per band to tighten the proved step bound of a hop
  workers: 2
  trust: cells         # the edge, query and share proofs trust the proved cells beside the ellipse and the ball inscribed in it
  cell_width: 0.03     # the basin proof's cells: 800 x 160 over the box (README, "The pendulum")
  reach_boxes: 0        # ours: no reach proofs (edges and starts by containment alone)

sweep:                 # ours: node counts against rho, eta_ub and the coverage rim (lyapgraph sweep)
  eta_ub: [2.0, 2.3, 2.6, 2.9]
  rho_step: 0.1         # rho over (eta_ub / 2, eta_ub)
  rim: [0.0, 0.25, 0.5]
  seeds: 6
  workers: 2

baseline:              # ours: one PPO policy for upright over the whole box, beside the graph
  goal: [0, 0]
  init_radius: 12.3     # the box's corners [+-12, +-2.4] are 12.24 from upright
  episode_steps: 400    # 20 s
  eta_ub: 12.3
  early_stop: false     # the graph's whole PPO budget is spent
  max_steps: 20000

share:                 # ours: the box's share a graph brings to a goal (lyapgraph share)
  proved_samples: 20000   # Hoeffding: +-0.0096 at 95%
  simulated_samples: 20000 # +-0.0096 at 95%: the graph's simulated share against the anchor's 97.4%
  seed: 5
  confidence: 0.95

scenarios:
  # the three scenarios of systems/params.yaml (same seeds, obstacle and queries), each from
  # proved sets only
  swing_up_verified:    # the tree: hanging to upright
    kind: tree
    seed: 1
    region: verified
    obstacles: []
    queries: [{goal: [0, 0], starts: [[3.141593, 0]]}]
  rest_graph_verified:  # the graph over the rest line: upright and a held tilt from six starts
    kind: graph
    seed: 3
    region: verified
    obstacles: []
    queries:
      - {goal: [0, 0], starts: [[3.141593, 0], [-3.141593, 0], [0, 1.6], [3.141593, -1.8], [12, -2.4], [-12, 2.4]]}
      - {goal: [0.5, 0], starts: [[3.141593, 0], [-3.141593, 0], [0, 1.6], [3.141593, -1.8], [12, -2.4], [-12, 2.4]]}
  rest_graph_obstacle_verified:  # the forbidden disc of rest_graph_obstacle
    kind: graph
    seed: 4
    region: verified
    obstacles: [{center: [1.2, 1.9], radius: 0.35, clearance: 1.9}]
    queries:
      - {goal: [0, 0], starts: [[3.141593, 0], [-3.141593, 0], [0, 1.6], [3.141593, -1.8], [12, -2.4], [-12, 2.4]]}
      - {goal: [0.5, 0], starts: [[3.141593, 0], [-3.141593, 0], [0, 1.6], [3.141593, -1.8], [12, -2.4], [-12, 2.4]]}
