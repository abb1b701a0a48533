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

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ..core.params import EnvParams, EquilibriumParams, NodeParams, PPOParams, WarmParams
from ..systems import System
from .lyapunov import (LyapunovNet, StepFactory, certify_radius, counterexamples, fit_lyapunov,
                       lyapunov_check, lyapunov_weights, sublevel_region)
from .ppo import (PolicyController, Start, TrainingCurve, actor_from_model, actor_into_model,
                  train_policy)

REVISION = 3   # the computation, part of every cache key (lyapgraph.node.cache.node_key): bump
               # when a node's arithmetic changes


@dataclass(frozen=True)
class Warm:
    """How a warm-started node came to be (``node.init: nearest``): the cache key of the node
    its PPO started from, the PPO steps the warm attempt spent, and whether the certificate
    rejected that attempt so the node was trained again from scratch (the fallback)."""

    start: str
    timesteps: int
    fallback: bool = False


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
    warm: Warm | None = None    # None: trained from scratch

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
    def warm_started(self) -> bool:
        """Whether the node's policy is a warm start's (not a fallback to a cold one)."""
        return self.warm is not None and not self.warm.fallback

    @property
    def fell_back(self) -> bool:
        """Whether a warm attempt was rejected and the node trained from scratch."""
        return self.warm is not None and self.warm.fallback

    @property
    def ppo_timesteps(self) -> int:
        """PPO steps the node cost: its training's, and a rejected warm attempt's before a
        fallback."""
        steps = int(self.curve.timesteps[-1]) if len(self.curve.timesteps) else 0
        return steps + (self.warm.timesteps if self.fell_back else 0)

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


SECANT_REACH = 4.0    # a secant re-aim moves the shift by at most 4 times the offset a step


def aim_policy(policy: PolicyController, target: np.ndarray, system: System,
               cfg: EquilibriumParams) -> tuple[PolicyController, np.ndarray, float, np.ndarray]:
    """Re-aim a trained policy so that it rests at ``target``: the controller pi(x + s), with
    s moved until |x_eq(s) - target| <= ``cfg.aim_tol``.

    A PPO policy rests a few hundredths from the point it was trained for (its reward only
    pays for being close). Shifting its input by s moves the rest point; no training is
    repeated. ``cfg.aim`` says how s moves:

    - 'shift': s <- s + (x_eq - target). The rest point moves by about -s when the drift
      changes little over such a distance (the paper's field), and this fixed point converges;
    - 'secant': Broyden's quasi-Newton step on g(s) = x_eq(s) - target, s <- s - J^-1 g(s),
      with J = -I at first (so the first step is the 'shift' one) and its rank-one update
      from each step after. Where the drift is steep (gravity's pull on a pendulum), the rest
      point moves by a multiple of the shift and the fixed point overshoots; the secant
      follows the measured slope, at most :data:`SECANT_REACH` times the offset a step.

    The search stops early when the policy does not come to rest, and the closest aim is
    kept. -> the controller, its rest point and speed, and s."""
    n = len(target)
    shift = np.zeros(n)
    eq, speed = find_equilibrium(policy, target, system, cfg.settle_steps)
    g = eq - target
    best = (float(np.linalg.norm(g)), policy, eq, speed, shift)
    J = -np.eye(n)
    for _ in range(cfg.aim_iterations):
        if best[0] <= cfg.aim_tol or speed > cfg.tol:
            break
        if cfg.aim == "shift":
            step = g
        else:
            try:
                step = -np.linalg.solve(J, g)
            except np.linalg.LinAlgError:
                step = g
            # a rest point that hardly follows the shift makes J nearly singular: at most
            # SECANT_REACH times the offset a step, and never past the box's width in all
            limit = SECANT_REACH * float(np.linalg.norm(g))
            if np.linalg.norm(step) > limit:
                step = step * (limit / float(np.linalg.norm(step)))
            if np.linalg.norm(shift + step) > 2 * system.scale:
                break
        shift = shift + step
        aimed = policy.shifted(shift)
        eq, speed = find_equilibrium(aimed, target, system, cfg.settle_steps)
        g_new = eq - target
        dg = g_new - g
        if cfg.aim == "secant" and float(step @ step) > 0:
            J = J + np.outer(dg - J @ step, step) / float(step @ step)
        g = g_new
        err = float(np.linalg.norm(g))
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
                   on_rollout: Callable[[int, list[float]], None] | None = None,
                   starts: Sequence[Start | None] | None = None) -> list[Trained]:
    """Algorithm 1, step 1, for several centers, by ``cfg.update`` (the one place it is read):
    'batched' trains them in stacks of up to ``cfg.stack`` (:mod:`lyapgraph.node.batchppo`;
    each policy equals its training alone, and its seconds are its share of its stack's wall
    time: the stack's seconds times its share of the member-rollouts trained); 'fused'
    (:class:`lyapgraph.node.fastppo.FusedPPO`) and 'sb3' (SB3's ``PPO``) train one after
    another (:func:`lyapgraph.node.ppo.train_policy`). ``progress(done, total)`` counts
    policies trained; ``on_rollout(timesteps, rewards)`` follows every rollout (the mean
    episode reward of each policy still training); ``starts``: each policy's warm start
    (:func:`lyapgraph.node.ppo.warm_model`) or None."""
    out: list[Trained] = []
    total = len(centers)
    starts = list(starts) if starts is not None else [None] * total
    if cfg.update == "batched":
        from .batchppo import train_policies as train_stack
        for lo in range(0, total, cfg.stack):
            done = len(out)
            t0 = time.perf_counter()
            models, curves, rollouts = train_stack(
                centers[lo:lo + cfg.stack], seeds[lo:lo + cfg.stack], system, env, cfg,
                None if progress is None else lambda k, n: progress(done + k, total),
                on_rollout, starts[lo:lo + cfg.stack])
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
    for c, s, start in zip(centers, seeds, starts):
        t0 = time.perf_counter()
        model, policy, curve = train_policy(
            np.asarray(c, dtype=np.float64), system, env, cfg, s, algo,
            None if on_rollout is None else lambda t, r: on_rollout(t, [r]), start)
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


def warm_ppo(cfg: PPOParams, warm: WarmParams) -> PPOParams:
    """The PPO params of a warm node: the warm budget and the warm floor of the stop."""
    return dataclasses.replace(cfg, total_timesteps=warm.total_timesteps,
                               min_timesteps=warm.min_timesteps)


def synthesize_nodes(centers: Sequence[Sequence[float]], system: System, cfg: NodeParams,
                     seeds: Sequence[int], progress: Callable[[int, int], None] | None = None,
                     fit_step: StepFactory | None = None,
                     on_rollout: Callable[[int, list[float]], None] | None = None,
                     starts: Sequence[Start | None] | None = None
                     ) -> list[tuple[Node, Any]]:
    """Algorithm 1 for several centers: each pack of :func:`pack_size` policies is trained
    (:func:`train_policies`) and then certified (:func:`certify_node`), and its models receive
    the certified controllers. ``progress(done, total)`` counts policies trained;
    ``on_rollout(timesteps, rewards)`` follows the rollouts; ``fit_step``: as for
    :func:`synthesize_node`.

    ``starts``: a center's warm start or None. A warm policy trains with ``cfg.warm``'s budget
    (:func:`warm_ppo`) and must pass the bar every node passes, the certificate's acceptance
    (eta > eta_lb); one that does not is trained again from scratch with the cold budget and
    its seed, exactly as a cold node (the fallback, recorded in :attr:`Node.warm`).
    -> (node, SB3 model) per center."""
    out: list[tuple[Node, Any]] = []
    starts = list(starts) if starts is not None else [None] * len(centers)
    size = pack_size(cfg.ppo)
    for lo in range(0, len(centers), size):
        part = list(range(lo, min(lo + size, len(centers))))
        done = len(out)
        tick = None if progress is None else lambda k, n: progress(done + k, len(centers))
        out += _synthesize_pack([centers[i] for i in part], [seeds[i] for i in part],
                                [starts[i] for i in part], system, cfg, tick, fit_step,
                                on_rollout)
    return out


def _synthesize_pack(centers: list, seeds: list, starts: list, system: System,
                     cfg: NodeParams, progress, fit_step, on_rollout
                     ) -> list[tuple[Node, Any]]:
    """One pack of :func:`synthesize_nodes`: the cold members and the warm ones trained as two
    groups (each member's result is its own, whoever it trains beside), every policy
    certified, and the warm ones the certificate rejects trained again cold."""
    finished = [0]          # policies of the pack trained so far, for ``progress``

    def run(idx: list[int], ppo: PPOParams, warm: bool) -> dict[int, tuple[Node, Any]]:
        if not idx:
            return {}
        before = finished[0]

        def tick(k: int, n: int) -> None:
            finished[0] = before + k
            if progress is not None:
                progress(min(finished[0], len(centers)), len(centers))
        trained = train_policies([centers[i] for i in idx], [seeds[i] for i in idx], system,
                                 cfg.env, ppo, tick, on_rollout,
                                 [starts[i] for i in idx] if warm else None)
        out = {}
        for i, t in zip(idx, trained):
            node = certify_node(np.asarray(centers[i], dtype=np.float64), t.policy, t.curve,
                                system, cfg, seeds[i], t.seconds, fit_step,
                                starts[i].lyapunov if warm else None,
                                cfg.warm.restarts if warm else None)
            actor_into_model(node.controller.actor, t.model)
            out[i] = (node, t.model)
        return out

    every = range(len(centers))
    nodes = run([i for i in every if starts[i] is None], cfg.ppo, False)
    warm = run([i for i in every if starts[i] is not None], warm_ppo(cfg.ppo, cfg.warm), True)
    failed = [i for i in warm if not warm[i][0].accepted]
    cold = run(failed, cfg.ppo, False)
    for i, (node, model) in warm.items():
        spent = node.ppo_timesteps
        if i in cold:
            node, model = cold[i]
            node = dataclasses.replace(node, seconds={
                **node.seconds, "warm_attempt": warm[i][0].synthesis_seconds})
        nodes[i] = (dataclasses.replace(node, warm=Warm(starts[i].key, spent, i in cold)),
                    model)
    return [nodes[i] for i in every]


def certify_node(c: np.ndarray, policy: PolicyController, curve: TrainingCurve,
                 system: System, cfg: NodeParams, seed: int, ppo_seconds: float,
                 fit_step: StepFactory | None = None,
                 init: dict[str, Any] | None = None, restarts: int | None = None) -> Node:
    """Algorithm 1 after PPO: the equilibrium, the Lyapunov fit (with restarts), the radius
    search and the sublevel set of a trained policy. ``init``: the Lyapunov net every fit
    starts from (a warm start's, :attr:`lyapgraph.node.ppo.Start.lyapunov`), else each
    fit's seed draws its own. ``restarts``: the extra fits a rejected fit may take (a warm
    attempt's ``node.warm.restarts``), else ``lyapunov.restarts``."""
    secs: dict[str, float] = {"ppo": ppo_seconds}
    t0 = time.perf_counter()
    policy, eq, speed, shift = aim_policy(policy, c, system, cfg.equilibrium)
    secs["equilibrium"] = time.perf_counter() - t0

    lc = cfg.lyapunov
    vel = closed_loop_velocity(policy, system)
    secs["lyapunov"] = secs["radius"] = 0.0
    best: tuple[float, Any, Any, Any] | None = None
    xs = V_k = values_k = None
    chain = np.zeros(0)          # the risk of every epoch that made V_k (refits continue it)
    for attempt in range(1 + (lc.restarts if restarts is None else restarts)):
        # A fit is one draw of the training set and the initial weights; a fit that fails near
        # the equilibrium says nothing about the policy, so a rejected node gets fresh draws,
        # or (refit: counterexamples) the net it failed with is trained on, with the states
        # at which the radius search finds it wrong added to its training set.
        s = seed + attempt
        t0 = time.perf_counter()
        rng = np.random.default_rng(s)
        if lc.refit == "counterexamples" and V_k is not None:
            xs = np.concatenate([xs, counterexamples(values_k, eq, cfg.roa, lc,
                                                     np.random.default_rng([s, 1]))])
            V_k, losses_k = fit_lyapunov(xs, vel(xs), eq,
                                         dataclasses.replace(lc, epochs=lc.refit_epochs), s,
                                         fit_step, lyapunov_weights(V_k))
            chain = np.concatenate([chain, losses_k])
        else:
            xs = system.sample_ball(rng, eq, lc.exclude_radius, lc.sample_radius,
                                    lc.n_samples, lc.sampling)
            V_k, chain = fit_lyapunov(xs, vel(xs), eq, lc, s, fit_step, init)
        secs["lyapunov"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        values_k = lyapunov_check(V_k, vel, lc.derivative, lc.fd_step)
        eta_k = certify_radius(values_k, eq, cfg.roa, lc.exclude_radius, rng)
        secs["radius"] += time.perf_counter() - t0
        if best is None or eta_k > best[0]:
            best = (eta_k, V_k, chain[-lc.epochs:], values_k)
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
