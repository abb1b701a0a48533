"""One node's PPO policy (Algorithm 1, step 1) and its deterministic batched controller.

Training uses stable-baselines3 PPO with the paper's hyperparameters, all read from
:class:`~lyapgraph.core.params.PPOParams`. Three switches are ours and documented there: the
vectorized env (``vec_env: numpy``), the PPO update (``update: sb3``, SB3's own; ``fused``, the
same update written out in :mod:`lyapgraph.node.fastppo`) and a saturation stop (``early_stop``)
that ends training once the *deterministic* policy's episode return has stopped improving.
The per-update mean episode reward (the stochastic policy SB3 trains, as the paper plots) and
the deterministic score are both kept.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Protocol, Sequence

import numpy as np
import torch
from threadpoolctl import threadpool_limits
from torch import nn

from .envs import NodeEnv, NodeVecEnv, reward
from .nets import ACTIVATIONS, linear_layers, make_actor, mlp_forward, numpy_layers, numpy_mlp
from ..systems import System, sample_shell
from ..core.params import EnvParams, PPOParams

if TYPE_CHECKING:   # SB3 is imported lazily: importing the library stays cheap
    from stable_baselines3 import PPO

FUSED_REVISION = 2   # part of a fused node's cache key: bump when lyapgraph.node.fastppo rounds
                     # differently (2: its rollout forward in numpy)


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


def train_policy(target: Sequence[float], system: System, env: EnvParams, cfg: PPOParams,
                 seed: int, progress: Callable[[int, float], None] | None = None
                 ) -> tuple["PPO", PolicyController, TrainingCurve]:
    """Train a PPO policy that stabilizes ``target``; deterministic for a given seed.
    ``update: batched`` trains through :func:`lyapgraph.node.batchppo.train_policies` (called by
    :func:`lyapgraph.node.synthesis.synthesize_nodes`), not here."""
    if cfg.update == "batched":
        raise ValueError("update 'batched' trains with lyapgraph.node.batchppo.train_policies")
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    torch.set_num_threads(cfg.torch_threads)
    tgt = np.asarray(target, dtype=np.float64)
    if cfg.vec_env == "numpy":
        venv = NodeVecEnv(tgt, system, env, cfg.n_envs)
    else:
        venv = DummyVecEnv([lambda: NodeEnv(tgt, system, env) for _ in range(cfg.n_envs)])
    venv = VecMonitor(venv)
    algo: type[PPO] = PPO
    if cfg.update == "fused":
        from .fastppo import FusedPPO
        algo = FusedPPO
    model = algo("MlpPolicy", venv, **ppo_kwargs(cfg, seed))
    starts = eval_starts(tgt, env, cfg, seed)
    pol = model.policy
    # 'fused' scores its policy with a numpy forward (its own rounding already) on views of the
    # policy's parameters, which follow every update; the others copy the actor out each time
    mean_net = numpy_layers(linear_layers(pol.mlp_extractor.policy_net)
                            + [(pol.action_net.weight, pol.action_net.bias, None)])

    def scorer() -> Controller:
        """The deterministic policy as it is now."""
        if cfg.update == "fused":
            return lambda x: system.control(
                numpy_mlp(system.normalize(x).astype(np.float32), mean_net))
        return PolicyController(actor_from_model(model, cfg.pi_arch, cfg.activation), system)

    class _Curve(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t: list[int] = []
            self.r: list[float] = []
            self.et: list[int] = []
            self.er: list[float] = []
            self.ep: list[float] = []
            self.updates = 0
            self.best = -np.inf
            self.stale = 0
            self.stop = False

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.ep.append(float(info["episode"]["r"]))
            return not self.stop

        def _on_rollout_start(self) -> None:
            # The policy here is the one the last update produced: score it, maybe stop.
            if self.updates % cfg.eval_every:
                return
            score = float(rollout_return(scorer(), starts, tgt, system, env).mean())
            self.et.append(self.num_timesteps)
            self.er.append(score)
            gain = score > self.best + cfg.rel_tol * abs(self.best) if np.isfinite(
                self.best) else True
            self.best = max(self.best, score)
            self.stale = 0 if gain else self.stale + 1
            if (cfg.early_stop and self.stale >= cfg.patience
                    and self.num_timesteps >= cfg.min_timesteps):
                self.stop = True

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
    curve = TrainingCurve(np.asarray(cb.t), np.asarray(cb.r), np.asarray(cb.et),
                          np.asarray(cb.er), cb.stop)
    return model, policy, curve
