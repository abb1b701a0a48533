"""lyapgraph: trees and graphs of PPO controllers certified by neural Lyapunov functions.

A reference implementation of Ghanbarzadeh and Najafi, "Deep Reinforcement Learning Graphs:
Feedback Motion Planning via Neural Lyapunov Verification". Data flows one way, and modules
import only down this flow (tests/test_architecture.py):
params -> system -> nets -> envs -> (fastppo) -> ppo -> lyapunov -> node (Algorithm 1)
-> synth (the node cache) -> planner (Algorithms 2 and 3) -> execute -> audit -> workflows
-> artifacts (files) -> plots / tables -> cli.
"""

__version__ = "0.1.0"
