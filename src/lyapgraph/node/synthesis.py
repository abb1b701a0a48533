"""A certified node controller: Algorithm 1 ("NodeController").

:func:`synthesize_nodes` trains the PPO policies for centers x_k (:func:`train_policies`, the
one place that reads ``node.ppo.update`` and picks the trainer: SB3's PPO, FusedPPO, or the
batched stack), then for each finds the closed-loop equilibrium x_eq the policy really settles
at (a PPO policy rests near x_k, not on it; :func:`aim_policy` re-aims it onto x_k), fits the
Lyapunov net around x_eq, searches the certified radius eta around x_eq, and computes the
sublevel-set region (:func:`certify_node`). The node's ball is centred on x_eq: that is the
point the controller attracts to and the point the execution switches at. Node folders on disk
(the node cache) are :mod:`lyapgraph.node.cache`'s.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ..core.params import EnvParams, EquilibriumParams, NodeParams, PPOParams
from ..systems import System
from .lyapunov import (LyapunovNet, StepFactory, certify_radius, fit_lyapunov, lyapunov_check,
                       sublevel_region)
from .ppo import PolicyController, TrainingCurve, actor_from_model, actor_into_model, train_policy

REVISION = 3   # the computation, part of every cache key (lyapgraph.node.cache.node_key): bump
               # when a node's arithmetic changes


@dataclass(frozen=True, eq=False)
class Node:
    """One certified local controller. Positions are (n,) arrays in raw state units."""

    center: np.ndarray          # x_k, the point PPO was trained to stabilize
    equilibrium: np.ndarray     # where the deterministic closed loop comes to rest
    radius: float               # eta: the paper's certified ball around the equilibrium
    level: float                # c of the sublevel set {V < c} inside that ball
    sublevel_radius: float      # the largest ball inside {V < c}
    accepted: bool              # eta > eta_lb
    seed: int
    rest_speed: float           # |x'| at the equilibrium
    curve: TrainingCurve
    lyapunov_loss: np.ndarray   # (epochs,)
    seconds: dict[str, float]   # wall seconds of each phase when it was computed
    controller: PolicyController = field(repr=False)
    lyapunov: LyapunovNet = field(repr=False)
    lyapunov_fits: int = 1      # fits tried (1 + restarts used)
    aim_shift: np.ndarray | None = None
                                # s of the re-aimed controller u(x) = pi(x + s) (aim_policy);
                                # None: not re-aimed, zeros

    def __post_init__(self) -> None:
        if self.aim_shift is None:
            object.__setattr__(self, "aim_shift", np.zeros(len(self.center)))

    def region_radius(self, region: str) -> float:
        """Radius of the ball the planner uses: 'ball' (paper) or 'sublevel' (sound)."""
        return self.radius if region == "ball" else self.sublevel_radius

    @property
    def synthesis_seconds(self) -> float:
        """Wall seconds the whole synthesis took when it was computed."""
        return float(sum(self.seconds.values()))

    @property
    def offset(self) -> float:
        """|x_eq - x_k|: how far the policy rests from the point it was trained for."""
        return float(np.linalg.norm(self.equilibrium - self.center))


def node_seed(center: Sequence[float], base_seed: int) -> int:
    """A seed fixed by the center and the base seed, so the same node is the same everywhere."""
    key = ":".join([str(base_seed)] + [repr(float(c)) for c in center]).encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "little")


def closed_loop_velocity(policy: Callable[[np.ndarray], np.ndarray], system: System
                         ) -> Callable[[np.ndarray], np.ndarray]:
    """x -> (x_next - x) / dt under ``policy``: the velocity as seen from simulator transitions."""
    return lambda x: (system.step(x, policy(x)) - x) / system.dt


def find_equilibrium(policy: Callable[[np.ndarray], np.ndarray], start: np.ndarray,
                     system: System, steps: int) -> tuple[np.ndarray, float]:
    """Simulate from ``start`` for ``steps`` steps; return the rest point and its speed."""
    x = np.asarray(start, dtype=np.float64)[None].copy()
    for _ in range(steps):
        x = system.step(x, policy(x))
    speed = float(np.linalg.norm(closed_loop_velocity(policy, system)(x)))
    return x[0], speed


def aim_policy(policy: PolicyController, target: np.ndarray, system: System,
               cfg: EquilibriumParams) -> tuple[PolicyController, np.ndarray, float, np.ndarray]:
    """Re-aim a trained policy so that it rests at ``target``: the controller pi(x + s), with
    s moved by the rest point's offset until |x_eq - target| <= ``cfg.aim_tol``.

    A PPO policy rests a few hundredths from the point it was trained for (its reward only
    pays for being close). Shifting its input by s moves the rest point by about -s, because
    the drift changes little over such a distance, so a few fixed-point steps
    s <- s + (x_eq - target) bring it onto the target; no training is repeated. The step
    stops early when the policy does not come to rest, and the closest aim is kept.
    -> the controller, its rest point and speed, and s."""
    shift = np.zeros(len(target))
    eq, speed = find_equilibrium(policy, target, system, cfg.settle_steps)
    best = (float(np.linalg.norm(eq - target)), policy, eq, speed, shift)
    for _ in range(cfg.aim_iterations):
        if best[0] <= cfg.aim_tol or speed > cfg.tol:
            break
        shift = shift + (eq - target)
        aimed = policy.shifted(shift)
        eq, speed = find_equilibrium(aimed, target, system, cfg.settle_steps)
        err = float(np.linalg.norm(eq - target))
        if speed <= cfg.tol and err < best[0]:
            best = (err, aimed, eq, speed, shift)
    return best[1], best[2], best[3], best[4]


@dataclass(frozen=True, eq=False)
class Trained:
    """A trained PPO policy: the SB3 model (``policy.zip``), its deterministic controller, its
    training curve and the wall seconds of its training."""

    model: Any
    policy: PolicyController
    curve: TrainingCurve
    seconds: float


def pack_size(cfg: PPOParams) -> int:
    """How many nodes train together: ``stack`` for the batched trainer, else one."""
    return cfg.stack if cfg.update == "batched" else 1


def train_policies(centers: Sequence[Sequence[float]], seeds: Sequence[int], system: System,
                   env: EnvParams, cfg: PPOParams,
                   progress: Callable[[int, int], None] | None = None,
                   on_rollout: Callable[[int, list[float]], None] | None = None
                   ) -> list[Trained]:
    """Algorithm 1, step 1, for several centers, by ``cfg.update`` (the one place it is read):
    'batched' trains them in stacks of up to ``cfg.stack`` (:mod:`lyapgraph.node.batchppo`;
    each policy equals its training alone, and its seconds are its share of its stack's wall
    time: the stack's seconds times its share of the member-rollouts trained); 'fused'
    (:class:`lyapgraph.node.fastppo.FusedPPO`) and 'sb3' (SB3's ``PPO``) train one after
    another (:func:`lyapgraph.node.ppo.train_policy`). ``progress(done, total)`` counts
    policies trained; ``on_rollout(timesteps, rewards)`` follows every rollout (the mean
    episode reward of each policy still training)."""
    out: list[Trained] = []
    total = len(centers)
    if cfg.update == "batched":
        from .batchppo import train_policies as train_stack
        for lo in range(0, total, cfg.stack):
            done = len(out)
            t0 = time.perf_counter()
            models, curves, rollouts = train_stack(
                centers[lo:lo + cfg.stack], seeds[lo:lo + cfg.stack], system, env, cfg,
                None if progress is None else lambda k, n: progress(done + k, total),
                on_rollout)
            wall = time.perf_counter() - t0
            share = max(sum(rollouts), 1)
            out += [Trained(m, PolicyController(actor_from_model(m, cfg.pi_arch, cfg.activation),
                                                system), c, wall * r / share)
                    for m, c, r in zip(models, curves, rollouts)]
        return out
    if cfg.update == "fused":
        from .fastppo import FusedPPO as algo
    else:
        from stable_baselines3 import PPO as algo
    for c, s in zip(centers, seeds):
        t0 = time.perf_counter()
        model, policy, curve = train_policy(
            np.asarray(c, dtype=np.float64), system, env, cfg, s, algo,
            None if on_rollout is None else lambda t, r: on_rollout(t, [r]))
        out.append(Trained(model, policy, curve, time.perf_counter() - t0))
        if progress is not None:
            progress(len(out), total)
    return out


def synthesize_node(center: Sequence[float], system: System, cfg: NodeParams, seed: int,
                    progress: Callable[[int, float], None] | None = None,
                    fit_step: StepFactory | None = None) -> tuple[Node, Any]:
    """Algorithm 1 for one center. Returns the Node and the SB3 model (for saving).
    ``progress(timesteps, reward)`` follows PPO; ``fit_step`` replaces the Lyapunov fit's
    optimizer step (:func:`lyapgraph.node.lyapunov.fit_lyapunov`)."""
    ((node, model),) = synthesize_nodes(
        [center], system, cfg, [seed], fit_step=fit_step,
        on_rollout=None if progress is None else lambda t, r: progress(t, r[0]))
    return node, model


def synthesize_nodes(centers: Sequence[Sequence[float]], system: System, cfg: NodeParams,
                     seeds: Sequence[int], progress: Callable[[int, int], None] | None = None,
                     fit_step: StepFactory | None = None,
                     on_rollout: Callable[[int, list[float]], None] | None = None
                     ) -> list[tuple[Node, Any]]:
    """Algorithm 1 for several centers: each pack of :func:`pack_size` policies is trained
    (:func:`train_policies`) and then certified (:func:`certify_node`), and its models receive
    the certified controllers. ``progress(done, total)`` counts policies trained;
    ``on_rollout(timesteps, rewards)`` follows the rollouts; ``fit_step``: as for
    :func:`synthesize_node`. -> (node, SB3 model) per center."""
    out: list[tuple[Node, Any]] = []
    size = pack_size(cfg.ppo)
    for lo in range(0, len(centers), size):
        part = slice(lo, lo + size)
        done = len(out)
        trained = train_policies(
            centers[part], seeds[part], system, cfg.env, cfg.ppo,
            None if progress is None else lambda k, n: progress(done + k, len(centers)),
            on_rollout)
        for c, s, t in zip(centers[part], seeds[part], trained):
            node = certify_node(np.asarray(c, dtype=np.float64), t.policy, t.curve, system,
                                cfg, s, t.seconds, fit_step)
            actor_into_model(node.controller.actor, t.model)
            out.append((node, t.model))
    return out


def certify_node(c: np.ndarray, policy: PolicyController, curve: TrainingCurve,
                 system: System, cfg: NodeParams, seed: int, ppo_seconds: float,
                 fit_step: StepFactory | None = None) -> Node:
    """Algorithm 1 after PPO: the equilibrium, the Lyapunov fit (with restarts), the radius
    search and the sublevel set of a trained policy."""
    secs: dict[str, float] = {"ppo": ppo_seconds}
    t0 = time.perf_counter()
    policy, eq, speed, shift = aim_policy(policy, c, system, cfg.equilibrium)
    secs["equilibrium"] = time.perf_counter() - t0

    lc = cfg.lyapunov
    vel = closed_loop_velocity(policy, system)
    secs["lyapunov"] = secs["radius"] = 0.0
    best: tuple[float, Any, Any, Any] | None = None
    for attempt in range(1 + lc.restarts):
        # A fit is one draw of the training set and the initial weights; a fit that fails near
        # the equilibrium says nothing about the policy, so a rejected node gets fresh draws.
        s = seed + attempt
        t0 = time.perf_counter()
        rng = np.random.default_rng(s)
        xs = system.sample_ball(rng, eq, lc.exclude_radius, lc.sample_radius, lc.n_samples,
                                lc.sampling)
        V_k, losses_k = fit_lyapunov(xs, vel(xs), eq, lc, s, fit_step)
        secs["lyapunov"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        values_k = lyapunov_check(V_k, vel, lc.derivative, lc.fd_step)
        eta_k = certify_radius(values_k, eq, cfg.roa, lc.exclude_radius, rng)
        secs["radius"] += time.perf_counter() - t0
        if best is None or eta_k > best[0]:
            best = (eta_k, V_k, losses_k, values_k)
        if eta_k > cfg.roa.eta_lb or speed > cfg.equilibrium.tol:
            break
    assert best is not None
    eta, V, losses, values = best
    t0 = time.perf_counter()
    if speed > cfg.equilibrium.tol:
        eta = 0.0   # the policy does not come to rest: nothing to certify around
    sub = sublevel_region(lambda x: values(x)[0], eq, eta, cfg.roa.n_level, lc.exclude_radius)
    secs["radius"] += time.perf_counter() - t0
    return Node(center=c, equilibrium=eq, radius=eta, level=sub.level,
                sublevel_radius=sub.radius, accepted=eta > cfg.roa.eta_lb, seed=seed,
                rest_speed=speed, curve=curve, lyapunov_loss=losses, seconds=secs,
                controller=policy, lyapunov=V, lyapunov_fits=attempt + 1, aim_shift=shift)
