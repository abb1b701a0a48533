"""One node's PPO policy (Algorithm 1, step 1), its deterministic batched controller, and
the saturation stop every PPO path shares.

Training uses stable-baselines3 PPO with the paper's hyperparameters, all read from
:class:`~lyapgraph.core.params.PPOParams`. :func:`train_policy` trains one node with SB3's
``PPO`` (``update: sb3``) or a subclass of it that the caller chooses (``update: fused``,
:class:`lyapgraph.node.fastppo.FusedPPO`); which update runs is decided in one place,
:func:`lyapgraph.node.synthesis.train_policies`. Two switches of ours are documented with the
params: the vectorized env (``vec_env: numpy``) and the saturation stop (``early_stop``,
:class:`SaturationStop`), which ends training once the *deterministic* policy's episode return
has stopped improving. The per-update mean episode reward (the stochastic policy SB3 trains,
as the paper plots) and the deterministic score are both kept.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Protocol, Sequence

import numpy as np
import torch
from threadpoolctl import threadpool_limits
from torch import nn

from ..core.params import EnvParams, PPOParams
from ..systems import System, sample_shell
from .envs import NodeEnv, NodeVecEnv, reward
from .nets import ACTIVATIONS, linear_layers, make_actor, mlp_forward

if TYPE_CHECKING:   # SB3 is imported lazily: importing the library stays cheap
    from stable_baselines3 import PPO

FUSED_REVISION = 3   # part of a fused node's cache key: bump when lyapgraph.node.fastppo's
                     # update or FusedPPO's rollout round or draw differently


class Controller(Protocol):
    """Anything mapping states (batch, n) to controls (batch, m)."""

    def __call__(self, x: np.ndarray) -> np.ndarray: ...


class PolicyController:
    """Deterministic PPO policy as a batched controller u(x) = u_max * clip(mean(obs(x))), obs
    the system's normalisation.

    Equal to ``PPO.predict(obs, deterministic=True)`` mapped through the env's saturation, but
    runs on a whole batch in one call with no SB3 machinery, and calls the actor's layers as
    functions (the same kernels as ``actor(obs)``, without the per-module call overhead).
    """

    def __init__(self, actor: nn.Sequential, system: System) -> None:
        self.actor = actor.eval()
        self.system = system
        self._layers = linear_layers(actor)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(self.system.normalize(np.asarray(x)), dtype=torch.float32)
        with torch.no_grad():
            a = mlp_forward(obs, self._layers).numpy()
        return self.system.control(a)

    def shifted(self, s: np.ndarray) -> "PolicyController":
        """The controller x -> self(x + s): the same policy aimed at a target moved by -s.

        The shift folds into the first layer's bias (W obs(x + s) + b = W obs(x) + W s / half
        + b, the observation being affine), so the result is
        an actor of the same shape that every consumer (the store, the audit, the verifier)
        reads like any other."""
        actor = copy.deepcopy(self.actor)
        first = next(m for m in actor if isinstance(m, nn.Linear))
        with torch.no_grad():
            W = first.weight.double()
            shift = torch.as_tensor(self.system.normalize_shift(np.asarray(s, dtype=np.float64)))
            first.bias.copy_((first.bias.double() + W @ shift).float())
        return PolicyController(actor, self.system)


def actor_into_model(actor: nn.Sequential, model: "PPO") -> None:
    """Copy a controller's mean network (re-aimed: :func:`lyapgraph.node.synthesis.aim_policy`) into
    the SB3 model's, so the model (``policy.zip``) acts as the node's controller does; the
    inverse of :func:`actor_from_model`."""
    dst = list(model.policy.mlp_extractor.policy_net) + [model.policy.action_net]
    with torch.no_grad():
        for d, s in zip([m for m in dst if isinstance(m, nn.Linear)],
                        [m for m in actor if isinstance(m, nn.Linear)]):
            d.weight.copy_(s.weight)
            d.bias.copy_(s.bias)


def actor_from_model(model: "PPO", arch: Sequence[int], activation: str) -> nn.Sequential:
    """Copy the mean network out of an SB3 PPO model."""
    actor = make_actor(model.observation_space.shape[0], arch, activation,
                       model.action_space.shape[0])
    src = list(model.policy.mlp_extractor.policy_net) + [model.policy.action_net]
    for dst_layer, src_layer in zip(actor, src):
        dst_layer.load_state_dict(src_layer.state_dict())
    return actor


@dataclass(frozen=True, eq=False)
class Start:
    """Where a warm node's PPO starts (``node.init: nearest``): the neighbour node's cache key,
    the point its controller rests at, and its SB3 policy's weights (policy and value nets and
    log std, as ``policy.zip`` holds them), and where its Lyapunov fit starts
    (``warm.lyapunov: nearest``: the neighbour's Lyapunov net's weights, else None)."""

    key: str
    equilibrium: np.ndarray
    weights: dict[str, torch.Tensor] = field(repr=False)
    lyapunov: dict[str, torch.Tensor] | None = field(default=None, repr=False)


def warm_model(model: "PPO", start: Start, target: np.ndarray, system: System) -> None:
    """Load ``start``'s weights into ``model`` (in place), both nets' inputs shifted by
    s = x_eq - target: the policy x -> pi(x + s) rests where the neighbour's rested, moved onto
    ``target`` (as :meth:`PolicyController.shifted` moves it), and the value net is the
    neighbour's value of the same offset from its own target. Its log std is the neighbour's,
    so the first rollouts explore as little as the neighbour had come to. Adam starts fresh."""
    model.policy.load_state_dict(start.weights)
    ext = model.policy.mlp_extractor
    shift = torch.as_tensor(system.normalize_shift(
        np.asarray(start.equilibrium, dtype=np.float64) - np.asarray(target, dtype=np.float64)))
    with torch.no_grad():
        for net in (ext.policy_net, ext.value_net):
            first = next(m for m in net if isinstance(m, nn.Linear))
            first.bias.copy_((first.bias.double() + first.weight.double() @ shift).float())


@dataclass(frozen=True)
class TrainingCurve:
    """What training left to plot. Timesteps are environment steps summed over all envs."""

    timesteps: np.ndarray        # (U,) at the end of each rollout
    episode_reward: np.ndarray   # (U,) mean return of the episodes that ended in that rollout
    eval_timesteps: np.ndarray   # (E,)
    eval_reward: np.ndarray      # (E,) mean return of the deterministic policy, fixed starts
    stopped_early: bool


def rollout_return(policy: Controller, starts: np.ndarray, target: np.ndarray, system: System,
                   env: EnvParams) -> np.ndarray:
    """Undiscounted episode return of ``policy`` from each start, as the env scores it. -> (B,)"""
    x = starts.copy()
    total = np.zeros(len(x))
    for _ in range(env.episode_steps):
        u = policy(x)
        total += reward(x, u, target, env)
        x = system.step(x, u)
    return total


def eval_starts(target: np.ndarray, env: EnvParams, cfg: PPOParams, seed: int) -> np.ndarray:
    """The fixed starts the deterministic policy is scored on, (cfg.eval_starts, n)."""
    return sample_shell(np.random.default_rng(seed), target, 0.0, env.init_radius,
                        cfg.eval_starts, "area", len(target))


def ppo_kwargs(cfg: PPOParams, seed: int) -> dict:
    """SB3 PPO's constructor arguments for these params (the paper's hyperparameters)."""
    return dict(learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
                batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
                gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
                vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm, seed=seed, device="cpu",
                policy_kwargs=dict(net_arch=dict(pi=list(cfg.pi_arch), vf=list(cfg.vf_arch)),
                                   activation_fn=ACTIVATIONS[cfg.activation]), verbose=0)


@dataclass
class SaturationStop:
    """The saturation stop (``node.ppo.early_stop``), one per node and the same on every PPO
    path: the deterministic policy is scored every ``eval_every`` updates, a score that does
    not beat the best by the fraction ``rel_tol`` is stale, and ``patience`` stale scores in a
    row stop training once ``min_timesteps`` steps are done. Keeps the scores it saw."""

    cfg: PPOParams
    timesteps: list[int] = field(default_factory=list)   # when each score was taken
    scores: list[float] = field(default_factory=list)
    best: float = -np.inf
    stale: int = 0
    stopped: bool = False

    def due(self, updates: int) -> bool:
        """Whether the policy after ``updates`` updates is scored."""
        return updates % self.cfg.eval_every == 0

    def observe(self, timesteps: int, score: float) -> bool:
        """Record the score after ``timesteps`` steps; -> whether training stops here."""
        cfg = self.cfg
        self.timesteps.append(timesteps)
        self.scores.append(score)
        gain = score > self.best + cfg.rel_tol * abs(self.best) if np.isfinite(
            self.best) else True
        self.best = max(self.best, score)
        self.stale = 0 if gain else self.stale + 1
        if cfg.early_stop and self.stale >= cfg.patience and timesteps >= cfg.min_timesteps:
            self.stopped = True
        return self.stopped

    def curve(self, timesteps: Sequence[int], episode_reward: Sequence[float]
              ) -> TrainingCurve:
        """The training curve of these rollouts (``timesteps``, mean ``episode_reward``) and
        the scores."""
        return TrainingCurve(timesteps=np.asarray(timesteps),
                             episode_reward=np.asarray(episode_reward),
                             eval_timesteps=np.asarray(self.timesteps),
                             eval_reward=np.asarray(self.scores), stopped_early=self.stopped)


def train_policy(target: Sequence[float], system: System, env: EnvParams, cfg: PPOParams,
                 seed: int, algo: type["PPO"],
                 progress: Callable[[int, float], None] | None = None,
                 start: Start | None = None
                 ) -> tuple["PPO", PolicyController, TrainingCurve]:
    """Train a PPO policy that stabilizes ``target``; deterministic for a given seed.

    ``algo``: SB3's ``PPO`` or a subclass with the same constructor (``FusedPPO``);
    ``progress(timesteps, reward)`` follows every rollout; ``start``: a warm start
    (:func:`warm_model`), else SB3's initial weights. ``cfg.update`` is not read here:
    :func:`lyapgraph.node.synthesis.train_policies` chooses the trainer."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    torch.set_num_threads(cfg.torch_threads)
    tgt = np.asarray(target, dtype=np.float64)
    if cfg.vec_env == "numpy":
        venv = NodeVecEnv(tgt, system, env, cfg.n_envs)
    else:
        venv = DummyVecEnv([lambda: NodeEnv(tgt, system, env) for _ in range(cfg.n_envs)])
    venv = VecMonitor(venv)
    model = algo("MlpPolicy", venv, **ppo_kwargs(cfg, seed))
    if start is not None:
        warm_model(model, start, tgt, system)
    starts = eval_starts(tgt, env, cfg, seed)
    stop = SaturationStop(cfg)

    class _Curve(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t: list[int] = []
            self.r: list[float] = []
            self.ep: list[float] = []
            self.updates = 0

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.ep.append(float(info["episode"]["r"]))
            return not stop.stopped

        def _on_rollout_start(self) -> None:
            # The policy here is the one the last update produced: score it, maybe stop.
            if stop.due(self.updates):
                policy = PolicyController(actor_from_model(model, cfg.pi_arch, cfg.activation),
                                          system)
                stop.observe(self.num_timesteps,
                             float(rollout_return(policy, starts, tgt, system, env).mean()))

        def _on_rollout_end(self) -> None:
            self.updates += 1
            self.t.append(self.num_timesteps)
            self.r.append(float(np.mean(self.ep)) if self.ep else np.nan)
            self.ep = []
            if progress is not None:
                progress(self.num_timesteps, self.r[-1])

    cb = _Curve()
    # numpy's BLAS (the fused rollouts and scoring) gets the same thread budget as torch: its
    # default of one thread per core oversubscribes the machine when nodes train side by side
    with threadpool_limits(limits=cfg.torch_threads, user_api="blas"):
        model.learn(total_timesteps=cfg.total_timesteps, callback=cb)
    venv.close()
    policy = PolicyController(actor_from_model(model, cfg.pi_arch, cfg.activation), system)
    return model, policy, stop.curve(cb.t, cb.r)
