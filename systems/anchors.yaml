# The best published single certificates on the systems of systems/dvc.yaml, as we measured
# them from their public releases (not figures printed in the papers): the share of the box
# inside the verified sublevel set, and the share from which the released controller's
# simulation converges (a start converges when it stays in the box and ends within 1e-2 of
# the origin after 600 steps; an 801 x 801 grid over the box). The report sets our graphs
# and our own single node beside them.
pendulum:
  source: "Yang, Dai et al., Lyapunov-stable Neural Control for State and Output Feedback (ICML 2024), released checkpoints"
  rows:
    - {u_max: 0.75, proved: 0.351, simulated: 0.974}
    - {u_max: 6.0, proved: 0.439, simulated: 0.860}
