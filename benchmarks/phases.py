"""Where a node's seconds go: one synthesis with timers around its phases.

    python benchmarks/phases.py X Y [params.yaml]

prints the node's own stage seconds (PPO, equilibrium, Lyapunov, radius) and, inside PPO, the
rollout collection, the update, the scoring and the env step, with call counts. The timers wrap
whatever class defines each method, so the same script runs on older checkouts: benchmarks/
README.md's side-by-side table ran it from a checkout of the previous release and from this
one at the same moment (``PYTHONPATH=src python benchmarks/phases.py 0 0`` in each, two
processes, as a build's two workers).
"""

import collections
import sys
import time

import yaml
from stable_baselines3 import PPO

from lyapgraph.node import envs
from lyapgraph.node import ppo
from lyapgraph.node.synthesis import synthesize_node
from lyapgraph.core.params import load_params

SECONDS: dict[str, float] = collections.defaultdict(float)
CALLS: collections.Counter = collections.Counter()


def timed(owner, name, label):
    inner = getattr(owner, name)

    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            SECONDS[label] += time.perf_counter() - t
            CALLS[label] += 1
    setattr(owner, name, wrapper)


def defining(cls, name):
    """The class in ``cls``'s MRO that defines ``name`` (where a timer must sit)."""
    return next(c for c in cls.__mro__ if name in c.__dict__)


if __name__ == "__main__":
    from lyapgraph.node.fastppo import FusedPPO
    x, y = float(sys.argv[1]), float(sys.argv[2])
    params = load_params(yaml.safe_load(open(sys.argv[3] if len(sys.argv) > 3
                                             else "params.yaml")))
    algo = {"fused": FusedPPO}.get(params.node.ppo.update, PPO)
    timed(defining(algo, "collect_rollouts"), "collect_rollouts", "collect")
    timed(defining(algo, "train"), "train", "update")
    timed(envs.NodeVecEnv, "step_wait", "env step")
    timed(ppo, "rollout_return", "scoring")
    t0 = time.perf_counter()
    node, _ = synthesize_node([x, y], params.system, params.node, 12345)
    print(f"[{x}, {y}]: {time.perf_counter() - t0:.1f} s,",
          {k: round(v, 2) for k, v in node.seconds.items()},
          f"{int(node.curve.timesteps[-1])} steps")
    print("  inside PPO:", {k: (round(v, 2), CALLS[k]) for k, v in SECONDS.items()})
