"""lyapgraph: trees and graphs of PPO controllers certified by neural Lyapunov functions.

A reference implementation of Ghanbarzadeh and Najafi, "Deep Reinforcement Learning Graphs:
Feedback Motion Planning via Neural Lyapunov Verification". The code is split by stage of the
work, and data flows one way: a module imports only modules listed before it in
:data:`LAYERS` (checked by tests/test_architecture.py; the README's layout table is made from
it by scripts/readme.py).
"""

__version__ = "0.1.0"

PACKAGES: tuple[tuple[str, str], ...] = (
    ("core", "options and their checks, files we own, the process pool"),
    ("systems", "the System protocol and the registered systems"),
    ("node", "one node (Algorithm 1): envs, nets, PPO, the Lyapunov fit, the node cache"),
    ("planning", "trees and graphs (Algorithms 2 and 3), execution, the node-count sweep"),
    ("checks", "the audit by simulation and the formal verifier"),
    ("report", "figures and tables"),
    ("kit", "workflows, results on disk, rendering, the benchmark, the command line"),
)
"""The subpackages in layer order, with what each holds."""

LAYERS: tuple[str, ...] = (
    "core.store", "core.pool", "core.fields",
    "systems.base", "systems.paper", "systems.pendulum", "systems.robot", "systems",
    "core.params",
    "node.nets", "node.envs", "node.fastppo", "node.ppo", "node.batchppo", "node.lyapunov",
    "node.synthesis", "node.cache",
    "planning.planner", "planning.sweep", "planning.execute",
    "checks.audit", "checks.verify.rounding", "checks.verify.activations",
    "checks.verify.bounds", "checks.verify.certificates", "checks.verify.bnb",
    "checks.verify.cells",
    "checks.verify.reach",
    "checks.verify.proofs", "checks.verify", "checks.reports",
    "report.plots", "report.tables",
    "kit.workflows", "kit.results", "kit.render", "kit.bench", "kit.paths", "kit.cli", "__main__",
)
"""Every module, in the order of the data flow: each may import only those before it. The
options (``core.params``) sit above the systems, whose parameters they validate."""
