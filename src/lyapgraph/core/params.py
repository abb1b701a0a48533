"""Typed, validated parameters.

Every number the library uses lives in one of these frozen dataclasses. They are built once from
a plain mapping (the parsed ``params.yaml``) by :func:`load_params`, which checks every key and
range and raises :class:`ParamsError` naming the offending key. The library itself never reads
YAML; the stage entry points in :mod:`lyapgraph.kit.cli` do.
"""

from __future__ import annotations

import dataclasses

import math
import re
import typing
from dataclasses import dataclass
from typing import Any, Mapping

from ..systems import System, build_system
from .fields import MAX_SEED, ParamsError, build, check_number, digest, field_range, key_name
from .fields import option as _f
from .fields import point, show

__all__ = ["MAX_SEED", "ParamsError", "Params", "digest", "field_range", "load_params", "show"]


@dataclass(frozen=True)
class EnvParams:
    """The 'stabilize x*' task used to train each node's PPO policy."""

    episode_steps: int = _f("steps per training episode (not in the paper)", 1, 10**6)
    init_radius: float = _f("initial states uniform in a disc of this radius around x*", 0.0,
                            1e3, open_lo=True)
    state_weight: float = _f("reward weight on e^T e, e = x - x* in raw units (paper 0.01)", 0.0,
                             1e3)
    control_weight: float = _f("reward weight on u^T u (paper 0.01)", 0.0, 1e3)


@dataclass(frozen=True)
class PPOParams:
    """PPO hyperparameters (paper, Table of PPO hyperparameters) and our speed switches."""

    total_timesteps: int = _f("training budget per node (paper 1e6)", 1, 10**9)
    n_envs: int = _f("parallel environments (paper 8)", 1, 1024)
    n_steps: int = _f("rollout steps per env per update (SB3 default 2048)", 2, 10**6)
    batch_size: int = _f("minibatch size (paper 256)", 2, 10**6)
    n_epochs: int = _f("epochs per update (paper 10)", 1, 1000)
    learning_rate: float = _f("Adam learning rate (paper 3e-4)", 0.0, 1.0, open_lo=True)
    gamma: float = _f("discount factor (paper 0.99)", 0.0, 1.0)
    gae_lambda: float = _f("GAE lambda (SB3 default 0.95)", 0.0, 1.0)
    clip_range: float = _f("PPO clip epsilon (paper 0.2)", 0.0, 1.0, open_lo=True)
    vf_coef: float = _f("value loss coefficient (paper 0.5)", 0.0, 1e3)
    ent_coef: float = _f("entropy coefficient (SB3 default 0)", 0.0, 1e3)
    max_grad_norm: float = _f("gradient clipping (SB3 default 0.5)", 0.0, 1e6, open_lo=True)
    pi_arch: tuple[int, ...] = _f("policy hidden layers (paper 128-64)")
    vf_arch: tuple[int, ...] = _f("value hidden layers (paper 128-64)")
    activation: str = _f("hidden activation (paper LeakyReLU)",
                         choices=("leaky_relu", "relu", "tanh"))
    vec_env: str = _f("'numpy': one vectorized step for all envs (ours); 'dummy': SB3 "
                      "DummyVecEnv over gymnasium envs (the reference)",
                      choices=("numpy", "dummy"))
    update: str = _f("'batched': many nodes' PPO as one stack in one process "
                     "(lyapgraph.node.batchppo); 'fused': one node's update written out by hand "
                     "(float32 rounding differs; lyapgraph.node.fastppo.FusedPPO); 'sb3': SB3's own "
                     "PPO.train (the paper's path)", choices=("batched", "fused", "sb3"))
    stack: int = _f("'batched': at most this many nodes train together in one process (not "
                    "in the cache key: a node's result does not depend on its stack)", 1, 4096)
    torch_threads: int = _f("torch intra-op threads while training (the matrices are small: "
                            "one thread per process suits them)", 1, 256)
    early_stop: bool = _f("stop once the deterministic policy's reward has saturated "
                          "(ours; the paper trains the full budget)")
    eval_starts: int = _f("starts used to score the deterministic policy", 1, 10**5)
    eval_every: int = _f("score the deterministic policy every this many updates", 1, 10**6)
    patience: int = _f("saturation: this many scores in a row without relative gain", 1, 10**6)
    rel_tol: float = _f("saturation: a score within this fraction of the best is no gain", 0.0, 1.0)
    min_timesteps: int = _f("never stop before this many steps", 0, 10**9)


@dataclass(frozen=True)
class LyapunovParams:
    """Lyapunov network and its fit (paper, Table of Lyapunov hyperparameters)."""

    hidden: tuple[int, ...] = _f("hidden layers (paper 100-100; ReLU, ReLU, GELU output)")
    learning_rate: float = _f("Adam learning rate (paper 1e-2)", 0.0, 1.0, open_lo=True)
    batch_size: int = _f("minibatch size (paper 32)", 1, 10**6)
    epochs: int = _f("training epochs (paper 50)", 1, 10**5)
    n_samples: int = _f("training states, uniform in a disc around the equilibrium (paper 1e3)",
                        1, 10**7)
    sampling: str = _f("training states uniform by 'area' in the disc, or uniform in 'radius' "
                       "(denser near the equilibrium, where V must rise from 0)",
                       choices=("area", "radius"))
    sample_radius: float = _f("radius of that disc; at least eta_ub so the check is in-sample",
                              0.0, 1e3, open_lo=True)
    margin: float = _f("risk margin m: relu(m|e|^2 - V) + relu(dV + m|e|^2); 0 is the plain "
                       "risk of the paper, >0 rules out the trivial V = 0", 0.0, 1e3)
    exclude_radius: float = _f("ball around the equilibrium left out of fit and checks, where "
                               "V and dV both vanish", 0.0, 1e3)
    restarts: int = _f("extra fits (new seed) when a fit certifies eta <= eta_lb (ours; paper 0)",
                       0, 100)
    refit: str = _f("what a restart fits: 'fresh', new states and initial weights, or "
                    "'counterexamples', the net it failed with, trained on its states and the "
                    "radius search's violations (ours)", choices=("fresh", "counterexamples"))
    refit_epochs: int = _f("epochs of a counterexample refit (read with refit: counterexamples)",
                           1, 10**5)
    counterexamples: int = _f("at most this many violating states a refit adds (read with refit: "
                              "counterexamples)", 1, 10**6)
    ce_copies: int = _f("jittered copies of each counterexample added beside it", 0, 100)
    ce_jitter: float = _f("standard deviation of a copy's offset from its counterexample",
                          0.0, 1e3)
    derivative: str = _f("Lie derivative: exact 'autograd' gradient or the paper's "
                         "'finite_difference'", choices=("autograd", "finite_difference"))
    fd_step: float = _f("finite-difference step h (paper 1e-3)", 0.0, 1.0, open_lo=True)


REFIT_KEYS = ("refit", "refit_epochs", "counterexamples", "ce_copies", "ce_jitter")
"""The keys of :class:`LyapunovParams` a restart reads only with ``refit: counterexamples``."""


@dataclass(frozen=True)
class RoAParams:
    """Radius search (Algorithm 1) and region choice."""

    eta_ub: float = _f("upper bound of the radius search", 0.0, 1e3, open_lo=True)
    eta_lb: float = _f("a node with eta <= eta_lb is rejected", 0.0, 1e3)
    d_eta: float = _f("annulus width of the radius search", 0.0, 1e3, open_lo=True)
    n_check: int = _f("states checked per annulus (paper 1e3)", 1, 10**7)
    n_level: int = _f("boundary/grid samples for the sublevel-set computation", 8, 4096)


@dataclass(frozen=True)
class EquilibriumParams:
    """Finding the closed-loop rest point of a trained policy."""

    settle_steps: int = _f("simulation steps from x* to rest", 1, 10**7)
    tol: float = _f("largest closed-loop speed accepted as 'at rest'", 0.0, 1e3, open_lo=True)
    aim_tol: float = _f("re-aim the policy until its rest point is this close to x_k", 0.0, 1.0,
                        open_lo=True)
    aim_iterations: int = _f("most re-aims of one policy (0: rest where PPO left it, as the "
                             "paper)", 0, 100)
    aim: str = _f("how a re-aim moves the input shift: 'shift' by the rest point's offset "
                  "(exact where the drift is flat), 'secant' by Broyden's quasi-Newton step on "
                  "the map from shift to rest point (where the drift is steep, as gravity is)",
                  choices=("shift", "secant"))


@dataclass(frozen=True)
class WarmParams:
    """The warm start (``node.init: nearest``): a node's PPO starts from the nearest accepted
    node of the build's earlier rounds, its policy and value net shifted onto the new center
    (lyapgraph.node.synthesis.warm_model), and trains until the saturation stop, its Lyapunov
    fit starting from the start node's net with ``lyapunov: nearest``; a warm node that the
    certificate rejects is trained again from scratch (the fallback)."""

    max_distance: float = _f("a neighbour farther than this from the new center is no start: "
                             "the node trains from scratch", 0.0, 1e6, open_lo=True)
    total_timesteps: int = _f("a warm node's PPO budget (a cold one's: ppo.total_timesteps)",
                              1, 10**9)
    min_timesteps: int = _f("the saturation stop's floor for a warm node (a cold one's: "
                            "ppo.min_timesteps)", 0, 10**9)
    lyapunov: str = _f("where a warm node's Lyapunov fit starts: 'scratch', fresh initial "
                       "weights (as a cold node's), or 'nearest', the start node's Lyapunov net "
                       "(a net of the offset from the rest point, so it moves with the node)",
                       choices=("scratch", "nearest"))
    restarts: int = _f("the extra Lyapunov fits a warm attempt may take before it falls back "
                       "to a cold node (a cold node's: lyapunov.restarts; a fit costs a few "
                       "seconds, the fallback a whole cold training)", 0, 1000)


@dataclass(frozen=True)
class NodeParams:
    """Everything that decides one node (Algorithm 1). Its hash keys the node cache (``init``
    and ``warm`` only for a node that starts from a neighbour: lyapgraph.node.cache.node_key)."""

    init: str = _f("where a node's PPO starts: 'scratch', SB3's initial weights (the paper), or "
                   "'nearest', the nearest accepted node of the build's earlier rounds (ours)",
                   choices=("scratch", "nearest"))
    warm: WarmParams = _f("the warm start's budget and reach (read with init: nearest)")
    env: EnvParams = _f("the training task")
    ppo: PPOParams = _f("PPO")
    lyapunov: LyapunovParams = _f("the Lyapunov net and its fit")
    roa: RoAParams = _f("the radius search")
    equilibrium: EquilibriumParams = _f("the rest point and re-aim")


REGIONS = ("ball", "sublevel", "verified")   # what a planner may trust
TRUSTS = ("ball", "ellipsoid", "cells", "reach")   # what of a proof a verified planner trusts


@dataclass(frozen=True)
class PlannerParams:
    """Tree and graph growth (Algorithms 2 and 3, eq. pcond)."""

    rho: float = _f("minimum distance between node centers (paper: eta_ub/2 < rho < eta_lb)",
                    0.0, 1e3, open_lo=True)
    max_samples: int = _f("K: candidate draws before giving up", 1, 10**8)
    max_nodes: int = _f("hard cap on synthesized nodes per build", 1, 10**5)
    tree_batch: int = _f("trees: candidates synthesized per round (results depend on it, "
                         "never on the workers)", 1, 4096)
    graph_batch: int = _f("graphs: candidates synthesized per round", 1, 4096)
    round_stall: int = _f("a round holding a candidate closes after this many draws in a row "
                          "found none (its region is full)", 1, 10**8)
    coverage_grid: int = _f("coverage test grid points per axis", 2, 501)
    coverage_rim: float = _f("grid points closer than this to an obstacle's edge do not count "
                             "toward coverage (no admissible ball reaches them)", 0.0, 1e3)
    stall_samples: int = _f("graph: stop after this many draws in a row with no valid "
                            "candidate", 1, 10**8)
    edge_weight: str = _f("Dijkstra edge weight", choices=("distance", "hops"))
    bridge_nodes: int = _f("graphs: syntheses at most to join a goal no path from the "
                           "graph's core reaches", 0, 10**4)
    region: str = _f("region the planner trusts: the paper's 'ball', the sampled 'sublevel' "
                     "ball, or the formally 'verified' ball", choices=REGIONS)
    plateau_rounds: int = _f("graph: stop after this many rounds in a row whose admitted "
                             "nodes covered no new grid point (0: never; the paper's rule)",
                             0, 10**6, default=0)


@dataclass(frozen=True)
class ExecutionParams:
    """Closed-loop execution of a node path."""

    switch_tol: float = _f("switch when |x - x_eq| < switch_tol (paper 0.01)", 0.0, 1e3,
                           open_lo=True)
    max_steps_per_node: int = _f("give up a hop after this many steps", 1, 10**7)


@dataclass(frozen=True)
class ExecutorParams:
    """Where node syntheses run."""

    kind: str = _f("'serial', local 'process' pool, or 'ray'", choices=("serial", "process",
                                                                         "ray"))
    workers: int = _f("parallel workers (processes; with Ray, the packs a round is split into "
                      "at least)", 1, 1024)
    address: str = _f("'ray': the cluster to join ('auto', host:port or ray://host:port); "
                      "empty: a private local instance of `workers` CPUs", default="")
    retries: int = _f("'ray': times a pack is rerun when its worker dies", 0, 100, default=3)


@dataclass(frozen=True)
class AuditParams:
    """Soundness audit by closed-loop simulation (lyapgraph audit)."""

    rollouts: int = _f("rollouts per node and region", 1, 10**6)
    steps: int = _f("simulation steps per rollout", 1, 10**7)
    tol: float = _f("a rollout converged if it ends this close to the equilibrium", 0.0, 1e3,
                    open_lo=True)
    random_starts: int = _f("random (start, goal) executions in the covered region", 0, 10**6)
    seed: int = _f("audit sampling seed", 0, MAX_SEED)
    torch_threads: int = _f("torch threads per audit process (1: two threads stall on a "
                            "shared core)", 1, 256)


@dataclass(frozen=True)
class VerifyParams:
    """The formal verifier (lyapgraph verify): branch and bound over boxes."""

    min_width: float = _f("smallest box the branch and bound splits to", 1e-6, 1.0)
    max_boxes: int = _f("boxes examined per node before giving up", 1, 10 ** 8)
    terminal_radius: float = _f("half-width of the first terminal box [x_eq +- r0] tried",
                                0.0, 1e3, open_lo=True)
    terminal_tries: int = _f("terminal boxes tried, each twice the last", 1, 10)
    region_factor: float = _f("the proof's region: [x_eq +- factor * eta]^2 within the box",
                              0.0, 1e3, open_lo=True)
    delta: float = _f("disturbance bound: the closed loop F + w, |w_i| <= delta", 0.0, 1e3)
    robustness_steps: int = _f("bisection steps for the disturbance each node tolerates "
                               "(0: not measured)", 0, 60)
    step_boxes: int = _f("boxes split per band to tighten its proved step bound (0: the "
                         "branch and bound's own leaves)", 0, 10 ** 8)
    workers: int = _f("processes that prove nodes side by side", 1, 1024)
    trust: str = _f("what of a node's proof the verified planner, the edge and query proofs "
                    "and the proved share trust: 'ball', the ball inscribed in the proved set "
                    "about the node's rest point; 'ellipsoid', that ball and the quadratic "
                    "certificate's proved ellipsoid; 'cells', those and the cells of the box "
                    "the node's basin proof proves; 'reach', the ball and the ellipsoid for "
                    "the proofs, and for the verified planner the sampled ball, as far as each "
                    "hop into it is proved by reach (reach_boxes > 0)", choices=TRUSTS)
    cell_width: float = _f("side of the cells the basin proof grids the box into (read with "
                           "trust: cells)", 0.0, 1e3, open_lo=True)
    reach_boxes: int = _f("boxes a hop's reach proof may run (0: no reach proofs; edges and "
                          "starts proved by containment alone)", 0,
                          10 ** 8, default=0)

    def key_fields(self) -> dict:
        """What names these settings in a node proof's key: every field, the cells' width only
        where the cells are proved (trust: cells), so a width no proof reads keys nothing;
        never the reach proofs' budget (a node's proof does not read it)."""
        d = dataclasses.asdict(self)
        if self.trust != "cells":
            d.pop("cell_width")
        d.pop("reach_boxes")
        return d


@dataclass(frozen=True)
class SweepParams:
    """The radius and density sweep (lyapgraph sweep, :mod:`lyapgraph.planning.sweep`): the planner
    run with every node at its cap over a grid of choices, for the report's density figure."""

    eta_ub: tuple[float, ...] = _f("caps eta_ub swept", 0.0, 1e3, open_lo=True)
    rho_step: float = _f("rho swept over (eta_ub / 2, eta_ub) at this spacing", 0.01, 10.0)
    rim: tuple[float, ...] = _f("coverage rims swept (graphs with obstacles)", 0.0, 1e3)
    seeds: int = _f("draw seeds per setting (1 to seeds)", 1, 1000)
    workers: int = _f("processes that run the builds side by side", 1, 1024)


@dataclass(frozen=True)
class BaselineParams:
    """The single-policy baseline (lyapgraph baseline): one PPO policy for one goal, trained
    over the whole box with the PPO steps a tree spent, certified as a node is."""

    goal: tuple[float, ...] = _f("the goal the one policy stabilizes (a state)",
                                 parse=lambda key, v: _state(key, v, None))
    init_radius: float = _f("initial states uniform in a disc of this radius about the goal "
                            "(the box's far corner: the whole box)", 0.0, 1e3, open_lo=True)
    episode_steps: int = _f("steps per training episode (crossing the box takes ~25 s)", 1,
                            10**7)
    eta_ub: float = _f("cap of the radius search", 0.0, 1e3, open_lo=True)
    early_stop: bool = _f("stop at saturation (false: spend the whole budget)")
    max_steps: int = _f("simulation steps a query may take", 1, 10**8)


@dataclass(frozen=True)
class ShareParams:
    """The share of the box a graph brings to a goal (lyapgraph share): uniform states, the
    proved ones counted through the verifier's balls and proved paths, the simulated ones by
    running the switching controller."""

    proved_samples: int = _f("uniform states tested against the proved region", 1, 10**8)
    simulated_samples: int = _f("uniform states simulated (<= proved_samples: the first ones)",
                                1, 10**8)
    seed: int = _f("the states' draw", 0, MAX_SEED)
    confidence: float = _f("two-sided confidence of the shares' Hoeffding bounds", 0.5, 0.9999)


@dataclass(frozen=True)
class Obstacle:
    """A disc in the system's drawn plane (a cylinder in its state space)."""

    center: tuple[float, float]
    radius: float
    clearance: float


@dataclass(frozen=True)
class Query:
    goal: tuple[float, ...]
    starts: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Scenario:
    """One of the paper's experiments: a tree (one start, one goal) or a graph (queries)."""

    name: str
    kind: str
    seed: int
    obstacles: tuple[Obstacle, ...]
    queries: tuple[Query, ...]
    region: str | None = None      # overrides planner.region for this scenario


@dataclass(frozen=True)
class Params:
    seed: int
    system: System
    node: NodeParams
    planner: PlannerParams
    execution: ExecutionParams
    executor: ExecutorParams
    audit: AuditParams
    verify: VerifyParams
    scenarios: Mapping[str, Scenario]
    sweep: SweepParams | None = None    # the density sweep (lyapgraph sweep)
    baseline: BaselineParams | None = None   # the single-policy baseline (lyapgraph baseline)
    share: ShareParams | None = None    # the box's proved and simulated shares (lyapgraph share)


def _state(key: str, value: Any, dim: int | None) -> tuple[float, ...]:
    """A state: ``dim`` numbers (any count from 1 to 64 while the system is not known)."""
    if dim is None:
        if not isinstance(value, list) or not 1 <= len(value) <= 64:
            raise ParamsError(f"{key}: expected a point (a list of numbers), got {show(value)}")
        dim = len(value)
    return point(key, value, dim)


def _scenario(name: str, data: Any, system: System) -> Scenario:
    key = f"scenarios.{name}"
    if not isinstance(data, Mapping):
        raise ParamsError(f"{key}: expected a mapping")
    allowed = {"kind", "seed", "obstacles", "queries"}
    unknown = sorted(set(data) - allowed - {"region"})
    if unknown:
        raise ParamsError(f"{key}.{key_name(unknown[0])}: unknown key (allowed: "
                          f"{', '.join(sorted(allowed | {'region'}))})")
    region = data.get("region")
    if region is not None and region not in REGIONS:
        raise ParamsError(f"{key}.region: expected one of {', '.join(REGIONS)}, got "
                          f"{show(region)}")
    for k in allowed:
        if k not in data:
            raise ParamsError(f"{key}.{k}: missing")
    kind = data["kind"]
    if kind not in ("tree", "graph"):
        raise ParamsError(f"{key}.kind: expected 'tree' or 'graph', got {show(kind)}")
    seed = check_number(f"{key}.seed", data["seed"], int, {"lo": 0, "hi": MAX_SEED})
    if not isinstance(data["obstacles"] or [], list):
        raise ParamsError(f"{key}.obstacles: expected a list of {{center, radius, clearance}}")
    obstacles = []
    for i, ob in enumerate(data["obstacles"] or []):
        ok = f"{key}.obstacles[{i}]"
        if not isinstance(ob, Mapping) or set(ob) != {"center", "radius", "clearance"}:
            raise ParamsError(f"{ok}: expected keys center, radius, clearance")
        obstacles.append(Obstacle(
            point(f"{ok}.center", ob["center"], 2),
            check_number(f"{ok}.radius", ob["radius"], float,
                          {"lo": 0, "open_lo": True, "hi": 1e3}),
            check_number(f"{ok}.clearance", ob["clearance"], float, {"lo": 0, "hi": 1e3})))
    queries = []
    if not isinstance(data["queries"], list) or not data["queries"]:
        raise ParamsError(f"{key}.queries: expected a non-empty list of {{goal, starts}}")
    for i, q in enumerate(data["queries"]):
        qk = f"{key}.queries[{i}]"
        if not isinstance(q, Mapping) or set(q) != {"goal", "starts"}:
            raise ParamsError(f"{qk}: expected keys goal, starts")
        if not isinstance(q["starts"], list) or not q["starts"]:
            raise ParamsError(f"{qk}.starts: expected a non-empty list of points")
        goal = _state(f"{qk}.goal", q["goal"], system.state_dim)
        starts = tuple(_state(f"{qk}.starts[{j}]", s, system.state_dim)
                       for j, s in enumerate(q["starts"]))
        for pk, p in [(f"{qk}.goal", goal)] + [(f"{qk}.starts[{j}]", s)
                                               for j, s in enumerate(starts)]:
            check_point_free(p, system, obstacles, pk)
        queries.append(Query(goal, starts))
    if kind == "tree" and (len(queries) != 1 or len(queries[0].starts) != 1):
        raise ParamsError(f"{key}.queries: a tree has exactly one goal and one start")
    return Scenario(name, kind, seed, tuple(obstacles), tuple(queries), region)


def region_of(p: Params, scenario: Scenario) -> str:
    """The region a scenario's planner trusts: its own, else planner.region."""
    return scenario.region or p.planner.region


def check_point_free(p: typing.Sequence[float], system: System,
                     obstacles: typing.Sequence[Obstacle], key: str) -> None:
    """Raise ParamsError unless the state ``p`` has the system's dimension, lies in its box
    and outside every obstacle (discs in the system's drawn plane)."""
    if len(p) != system.state_dim:
        raise ParamsError(f"{key}: expected a state of {system.state_dim} coordinates, got "
                          f"{show(list(p))}")
    if not system.in_box([list(p)])[0]:
        lo, hi = system.lo, system.hi
        if len(set(lo)) == 1 and len(set(hi)) == 1 and lo[0] == -hi[0]:
            box = f"[-{show(hi[0])}, {show(hi[0])}]^{system.state_dim}"
        else:
            box = f"from {show(list(lo))} to {show(list(hi))}"
        raise ParamsError(f"{key}: {show(list(p))} is outside the box {box}")
    x = system.project(list(p))
    for ob in obstacles:
        if math.dist(x, ob.center) <= ob.radius:
            raise ParamsError(f"{key}: {show(list(p))} is inside the obstacle at "
                              f"{show(list(ob.center))}")


def load_params(data: Any) -> Params:
    """Build and validate :class:`Params` from the parsed params.yaml mapping."""
    if not isinstance(data, Mapping):
        raise ParamsError("params: expected a mapping at the top level")
    top = {"seed", "system", "node", "planner", "execution", "executor", "audit", "verify",
           "sweep", "baseline", "scenarios"}
    unknown = sorted(set(data) - top - {"share"})
    if unknown:
        raise ParamsError(f"{key_name(unknown[0])}: unknown top-level key (allowed: "
                          f"{', '.join(sorted(top | {'share'}))})")
    for k in sorted(top):
        if k not in data:
            raise ParamsError(f"{k}: missing")
    seed = check_number("seed", data["seed"], int, {"lo": 0, "hi": MAX_SEED})
    system = build_system(data["system"], "system")
    node = build(NodeParams, data["node"], "node")
    planner = build(PlannerParams, data["planner"], "planner")
    execution = build(ExecutionParams, data["execution"], "execution")
    executor = build(ExecutorParams, data["executor"], "executor")
    audit = build(AuditParams, data["audit"], "audit")
    verify = build(VerifyParams, data["verify"], "verify")
    sweep = build(SweepParams, data["sweep"], "sweep")
    baseline = build(BaselineParams, data["baseline"], "baseline")
    check_point_free(baseline.goal, system, (), "baseline.goal")
    if not isinstance(data["scenarios"], Mapping) or not data["scenarios"]:
        raise ParamsError("scenarios: expected a mapping of scenario name to scenario")
    if len(data["scenarios"]) > 256:
        raise ParamsError("scenarios: at most 256 scenarios")
    for name in data["scenarios"]:
        if not (isinstance(name, str) and re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name)):
            raise ParamsError(f"scenarios: a scenario name is 1-64 letters, digits, _ or -; "
                              f"got {show(name)}")
    scenarios = {name: _scenario(name, s, system) for name, s in data["scenarios"].items()}
    share = build(ShareParams, data["share"], "share") if "share" in data else None
    if share is not None and share.simulated_samples > share.proved_samples:
        raise ParamsError(f"share.simulated_samples: must be <= share.proved_samples "
                          f"({share.proved_samples}), got {share.simulated_samples}")
    params = Params(seed, system, node, planner, execution, executor, audit, verify, scenarios,
                    sweep, baseline, share)
    _check_paper_constraints(params)
    return params


def _check_paper_constraints(p: Params) -> None:
    """The inequalities the paper states between parameters (eq. pcond and its text)."""
    roa, lyap, ppo = p.node.roa, p.node.lyapunov, p.node.ppo
    if not roa.eta_lb < roa.eta_ub:
        raise ParamsError(f"node.roa.eta_lb: must be < eta_ub ({roa.eta_ub}), got {roa.eta_lb}")
    if not roa.eta_ub / 2 < p.planner.rho < roa.eta_lb:
        raise ParamsError(f"planner.rho: the paper requires eta_ub/2 < rho < eta_lb, i.e. "
                          f"{roa.eta_ub / 2} < rho < {roa.eta_lb}; got {p.planner.rho}")
    if lyap.sample_radius < roa.eta_ub:
        raise ParamsError(f"node.lyapunov.sample_radius: must be >= node.roa.eta_ub "
                          f"({roa.eta_ub}) so every checked state is in the training disc")
    if lyap.exclude_radius >= roa.eta_lb:
        raise ParamsError("node.lyapunov.exclude_radius: must be < node.roa.eta_lb")
    if ppo.update == "batched" and any(w % 8 for w in ppo.pi_arch):
        raise ParamsError(f"node.ppo.pi_arch: update 'batched' needs hidden widths that are "
                          f"multiples of 8 (each member's block of a tensor then fills whole "
                          f"SIMD vectors, which keeps a member independent of its stack); got "
                          f"{list(ppo.pi_arch)}")
    eqp = p.node.equilibrium
    if eqp.aim_iterations and not eqp.aim_tol < p.execution.switch_tol:
        raise ParamsError(f"node.equilibrium.aim_tol: must be < execution.switch_tol "
                          f"({p.execution.switch_tol}) so an aimed goal node rests inside the "
                          f"goal's switching ball; got {eqp.aim_tol}")
    if p.planner.round_stall > p.planner.stall_samples:
        raise ParamsError(f"planner.round_stall: must be <= stall_samples "
                          f"({p.planner.stall_samples}), or a full round would stop the graph")
    if ppo.batch_size > ppo.n_steps * ppo.n_envs:
        raise ParamsError(f"node.ppo.batch_size: must be <= n_steps * n_envs "
                          f"({ppo.n_steps * ppo.n_envs})")
    if ppo.update in ("fused", "batched") and ppo.pi_arch != ppo.vf_arch:
        raise ParamsError(f"node.ppo.vf_arch: update '{ppo.update}' runs both nets as one stack "
                          f"and needs vf_arch == pi_arch ({list(ppo.pi_arch)}); use update "
                          f"'sb3' for different widths")
    for s in p.scenarios.values():
        for i, ob in enumerate(s.obstacles):
            need = roa.eta_ub / 2 + ob.radius
            if not ob.clearance > need:
                raise ParamsError(f"scenarios.{s.name}.obstacles[{i}].clearance: the paper "
                                  f"requires alpha > eta_ub/2 + r_obs = {need}; got "
                                  f"{ob.clearance}")


