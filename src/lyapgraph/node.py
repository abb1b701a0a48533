"""A certified node controller: Algorithm 1 ("NodeController") and its folder on disk.

``synthesize_node`` trains the PPO policy for a center x_k, finds the closed-loop equilibrium
x_eq the policy really settles at (a PPO policy rests near x_k, not on it), fits the Lyapunov net
around x_eq, searches the certified radius eta around x_eq, and computes the sublevel-set region.
The node's ball is centred on x_eq: that is the point the controller attracts to and the point
the execution switches at.

A node folder holds ``policy.zip`` (SB3, ``PPO.load``-able; a pickle-bearing format, so
:func:`load_node` does not read it), ``actor.pt`` and ``lyapunov.pt`` (plain state dicts, read
with ``weights_only=True``), and ``node.json`` (every number and curve).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from . import system
from .lyapunov import LyapunovNet, certify_radius, fit_lyapunov, lyapunov_check, sublevel_region
from .params import NodeParams, SystemParams, digest
from .ppo import FUSED_REVISION, PolicyController, TrainingCurve, make_actor, train_policy
from .store import StoreError, atomic_dir, read_json, write_json

FORMAT = 1     # the folder's layout (node.json's fields)
REVISION = 2   # the computation, part of every cache key; 2: the Lyapunov fit's gradient
               # written out and fused Adam (rounds unlike 1's autograd + Adam)


@dataclass(frozen=True, eq=False)
class Node:
    """One certified local controller. Positions are (2,) arrays in raw state units."""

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
    seconds: dict[str, float]
    controller: PolicyController = field(repr=False)
    lyapunov: LyapunovNet = field(repr=False)

    def region_radius(self, region: str) -> float:
        """Radius of the ball the planner uses: 'ball' (paper) or 'sublevel' (sound)."""
        return self.radius if region == "ball" else self.sublevel_radius

    @property
    def offset(self) -> float:
        """|x_eq - x_k|: how far the policy rests from the point it was trained for."""
        return float(np.linalg.norm(self.equilibrium - self.center))


def node_seed(center: Sequence[float], base_seed: int) -> int:
    """A seed fixed by the center and the base seed, so the same node is the same everywhere."""
    key = f"{base_seed}:{float(center[0])!r}:{float(center[1])!r}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "little")


def node_key(center: Sequence[float], sys: SystemParams, cfg: NodeParams, seed: int) -> str:
    """The cache key: everything that decides the node.

    ``ppo.update`` 'lean' and 'sb3' give the same node bit for bit (tests/test_fastppo.py), so
    a node trained either way serves both and the key leaves them out; 'fused' rounds
    differently and keys its own nodes, with its revision (``ppo.FUSED_REVISION``)."""
    ppo = {k: v for k, v in dataclasses.asdict(cfg.ppo).items()
           if k != "update" or v not in ("lean", "sb3")}
    if cfg.ppo.update == "fused":
        ppo["update"] = f"fused/{FUSED_REVISION}"
    return digest([float(center[0]), float(center[1])], sys,
                  {**dataclasses.asdict(cfg), "ppo": ppo}, seed, FORMAT, REVISION)


def closed_loop_velocity(ctrl: Callable[[np.ndarray], np.ndarray], sys: SystemParams
                         ) -> Callable[[np.ndarray], np.ndarray]:
    """x -> (x_next - x) / dt under ``ctrl``: the velocity as seen from simulator transitions."""
    return lambda x: (system.step(x, ctrl(x), sys) - x) / sys.dt


def find_equilibrium(ctrl: Callable[[np.ndarray], np.ndarray], start: np.ndarray,
                     sys: SystemParams, steps: int) -> tuple[np.ndarray, float]:
    """Simulate from ``start`` for ``steps`` steps; return the rest point and its speed."""
    x = np.asarray(start, dtype=np.float64)[None].copy()
    for _ in range(steps):
        x = system.step(x, ctrl(x), sys)
    speed = float(np.linalg.norm(closed_loop_velocity(ctrl, sys)(x)))
    return x[0], speed


def synthesize_node(center: Sequence[float], sys: SystemParams, cfg: NodeParams, seed: int,
                    progress: Callable[[int, float], None] | None = None,
                    plain_fit: bool = False) -> tuple[Node, Any]:
    """Algorithm 1 for one center. Returns the Node and the SB3 model (for saving).
    ``plain_fit``: the Lyapunov fit the plain PyTorch way (the benchmark's reference)."""
    c = np.asarray(center, dtype=np.float64)
    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    model, ctrl, curve = train_policy(c, sys, cfg.env, cfg.ppo, seed, progress)
    secs["ppo"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    eq, speed = find_equilibrium(ctrl, c, sys, cfg.equilibrium.settle_steps)
    secs["equilibrium"] = time.perf_counter() - t0

    lc = cfg.lyapunov
    vel = closed_loop_velocity(ctrl, sys)
    secs["lyapunov"] = secs["radius"] = 0.0
    best: tuple[float, Any, Any, Any] | None = None
    for attempt in range(1 + lc.restarts):
        # A fit is one draw of the training set and the initial weights; a fit that fails near
        # the equilibrium says nothing about the policy, so a rejected node gets fresh draws.
        s = seed + attempt
        t0 = time.perf_counter()
        rng = np.random.default_rng(s)
        xs = system.sample_disc(rng, eq, lc.exclude_radius, lc.sample_radius, lc.n_samples,
                                lc.sampling)
        V_k, losses_k = fit_lyapunov(xs, vel(xs), eq, lc, s, plain=plain_fit)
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
    secs["lyapunov_fits"] = attempt + 1
    node = Node(c, eq, eta, sub.level, sub.radius, eta > cfg.roa.eta_lb, seed, speed, curve,
                losses, secs, ctrl, V)
    return node, model


def save_node(node: Node, model: Any, folder: Path) -> None:
    """Write the node folder atomically (it appears complete or not at all)."""
    with atomic_dir(Path(folder)) as tmp:
        if model is not None:
            model.save(tmp / "policy.zip")
        torch.save(node.controller.actor.state_dict(), tmp / "actor.pt")
        torch.save(node.lyapunov.state_dict(), tmp / "lyapunov.pt")
        write_json(tmp / "node.json", {
            "format": FORMAT, "revision": REVISION, "center": node.center,
            "equilibrium": node.equilibrium,
            "radius": node.radius, "level": node.level, "sublevel_radius": node.sublevel_radius,
            "accepted": node.accepted, "seed": node.seed, "rest_speed": node.rest_speed,
            "seconds": node.seconds, "lyapunov_loss": node.lyapunov_loss,
            "curve": {"timesteps": node.curve.timesteps,
                      "episode_reward": node.curve.episode_reward,
                      "eval_timesteps": node.curve.eval_timesteps,
                      "eval_reward": node.curve.eval_reward,
                      "stopped_early": node.curve.stopped_early}})


def load_node(folder: Path, sys: SystemParams, cfg: NodeParams) -> Node:
    """Load a node folder written by :func:`save_node`; StoreError if it is malformed."""
    folder = Path(folder)
    meta = read_json(folder / "node.json")
    try:
        if meta.get("format") != FORMAT:
            raise StoreError(f"{folder}/node.json: format {meta.get('format')!r}, "
                             f"expected {FORMAT}")
        actor = make_actor(cfg.ppo.pi_arch, cfg.ppo.activation)
        actor.load_state_dict(torch.load(folder / "actor.pt", weights_only=True))
        eq = np.asarray(meta["equilibrium"], dtype=np.float64)
        V = LyapunovNet(cfg.lyapunov.hidden, eq)
        V.load_state_dict(torch.load(folder / "lyapunov.pt", weights_only=True))
        cv = meta["curve"]
        curve = TrainingCurve(*(np.asarray(cv[k], dtype=np.float64) for k in
                                ("timesteps", "episode_reward", "eval_timesteps",
                                 "eval_reward")), bool(cv["stopped_early"]))
        return Node(np.asarray(meta["center"], dtype=np.float64), eq, float(meta["radius"]),
                    float(meta["level"]), float(meta["sublevel_radius"]),
                    bool(meta["accepted"]), int(meta["seed"]), float(meta["rest_speed"]),
                    curve, np.asarray(meta["lyapunov_loss"], dtype=np.float64),
                    {k: float(v) for k, v in meta["seconds"].items()},
                    PolicyController(actor.eval(), sys), V.eval())
    except StoreError:
        raise
    except (KeyError, TypeError, ValueError, RuntimeError, OSError, EOFError) as err:
        raise StoreError(f"{folder}: malformed node folder ({type(err).__name__}: {err})"
                         ) from None
    except Exception as err:  # torch's unpickler raises its own types on foreign content
        raise StoreError(f"{folder}: malformed node folder ({type(err).__name__}: {err})"
                         ) from None
