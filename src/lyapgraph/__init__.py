"""lyapgraph: trees and graphs of PPO controllers certified by neural Lyapunov functions.

A reference implementation of Ghanbarzadeh and Najafi, "Deep Reinforcement Learning Graphs:
Feedback Motion Planning via Neural Lyapunov Verification". Data flows one way:
system -> envs -> ppo -> lyapunov -> node -> planner -> execute -> audit -> plots.
"""

__version__ = "0.1.0"
