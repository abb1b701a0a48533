"""Many nodes' PPO in one process: ``node.ppo.update: batched``.

One node's PPO update is too small to keep a core busy (matrices n-128-64-m, minibatches of
256): one node at a time, most of its time is per-call overhead, not arithmetic. This trainer
runs K node policies as *members* of one :class:`~lyapgraph.node.fastppo.Stack`, so every
layer of every member's policy and value net is one batched matmul, forward and backward, and
every elementwise step is one call over all members:

- the update is :func:`lyapgraph.node.fastppo.update` (the gradient, norm clip and Adam that
  ``update: fused`` runs with one member);
- the rollout steps all members' environments (K x n_envs plants) in one call of the system's
  :meth:`~lyapgraph.systems.System.step`, each episode starting at
  :func:`lyapgraph.node.envs.reset_state`;
- the saturation stop (:class:`lyapgraph.node.ppo.SaturationStop`) scores all members in one
  batched deterministic rollout.

Each member is PPO as SB3 computes it (SB3's data, minibatches, clipped surrogate, value MSE,
entropy bonus, per-member global norm clip and Adam; SB3's initial weights for its seed), with
its own targets, environments and generators: its action noise and minibatch order come from
its own numpy generator (not torch's global one), so it is another draw of the same method
with its own cache key (:data:`BATCHED_REVISION`).

A member's result does not depend on which or how many other members share its stack: nothing
mixes members (every reduction is within a member, and a member that stops early is removed
from the stack without touching the rest). A test trains a member alone and inside stacks of
other members and compares the weights bit for bit. So the stack size is the executor's choice
(how many nodes a process trains at once) and is left out of the cache key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch
from gymnasium.utils import seeding
from threadpoolctl import threadpool_limits

from ..core.params import EnvParams, PPOParams
from ..systems import System
from .envs import NodeVecEnv, reset_state, reward
from .fastppo import LOG_SQRT_2PI, Stack, UpdateRule, columns, update
from .ppo import SaturationStop, Start, TrainingCurve, eval_starts, ppo_kwargs, warm_model

BATCHED_REVISION = 1   # part of a batched node's cache key: bump when this module's arithmetic
                       # or draws change

NOISE_STREAM = 0x6261   # a member's own generator: SeedSequence(seed, spawn_key=(NOISE_STREAM,))


def member_model(target: Sequence[float], system: System, env: EnvParams, cfg: PPOParams,
                 seed: int):
    """The SB3 PPO model a member starts from (SB3's initial weights for ``seed``) and whose
    policy receives the trained weights (so ``policy.zip`` is plain SB3)."""
    from stable_baselines3 import PPO
    venv = NodeVecEnv(np.asarray(target, dtype=np.float64), system, env, cfg.n_envs)
    return PPO("MlpPolicy", venv, **ppo_kwargs(cfg, seed))


@dataclass
class Member:
    """One node's training: its task, generators and what training leaves to plot."""

    target: np.ndarray
    seed: int
    model: object
    env_rngs: list[np.random.Generator]
    rng: np.random.Generator            # action noise and minibatch order
    starts: np.ndarray                  # the deterministic score's fixed starts
    stop: SaturationStop
    t: list[int] = field(default_factory=list)
    r: list[float] = field(default_factory=list)
    rollouts: int = 0                   # rollouts this member was trained on

    def curve(self) -> TrainingCurve:
        return self.stop.curve(self.t, self.r)


def score(stack: Stack, members: Sequence[Member], system: System, env: EnvParams
          ) -> np.ndarray:
    """Every member's deterministic return from its fixed starts (as
    :func:`lyapgraph.node.ppo.rollout_return` scores it), averaged -> (K,)."""
    n_x, m_u = system.state_dim, system.control_dim
    x = np.stack([m.starts for m in members])                       # (K, S, n)
    targets = np.stack([m.target for m in members])[:, None]
    K, S = x.shape[:2]
    total = np.zeros((K, S))
    for _ in range(env.episode_steps):
        a = stack.means(system.normalize(x).astype(np.float32))
        u = system.control(a.reshape(-1, m_u))
        total += reward(x.reshape(-1, n_x), u, np.repeat(targets, S, 1).reshape(-1, n_x),
                        env).reshape(K, S)
        x = system.step(x.reshape(-1, n_x), u).reshape(K, S, n_x)
    return total.mean(1)


def train_policies(targets: Sequence[Sequence[float]], seeds: Sequence[int],
                   system: System, env: EnvParams, cfg: PPOParams,
                   progress: Callable[[int, int], None] | None = None,
                   on_rollout: Callable[[int, list[float]], None] | None = None,
                   starts: Sequence[Start | None] | None = None
                   ) -> tuple[list, list[TrainingCurve], list[int]]:
    """Train one PPO policy per target, all in one stack; deterministic for the seeds, and a
    member's result independent of the others. -> (SB3 models holding the trained policies,
    training curves, rollouts each member was trained on). ``progress(done, total)``
    counts members finished; ``on_rollout(timesteps, rewards)`` follows every rollout (the
    mean episode reward of each member still training); ``starts``: each member's warm start
    (:func:`lyapgraph.node.ppo.warm_model`) or None (SB3's initial weights)."""
    if not len(targets):
        return [], [], []
    torch.set_num_threads(cfg.torch_threads)
    with threadpool_limits(limits=cfg.torch_threads, user_api="blas"):
        return _train(targets, seeds, system, env, cfg, progress, on_rollout,
                      starts or [None] * len(targets))


def _train(targets, seeds, system, env, cfg, progress, on_rollout, starts):
    """:func:`train_policies`' loop: until the step budget is spent or every member has
    stopped, the saturation stop where it is due, one rollout of the stack, its advantages,
    the bookkeeping, and the update."""
    n, T = cfg.n_envs, cfg.n_steps
    members = [new_member(tgt, seed, system, env, cfg, start)
               for tgt, seed, start in zip(targets, seeds, starts)]
    models = [m.model for m in members]
    rule = UpdateRule.of(models[0])         # the same params, so the same rule, for every member
    cols = columns(system.state_dim, system.control_dim)
    stack = Stack(models)
    active = list(members)
    plants = Plants.reset(members, env, n)
    timesteps, updates = 0, 0
    while timesteps < cfg.total_timesteps and active:
        if active[0].stop.due(updates):     # the saturation stop, at each rollout's start
            active = saturation_stop(stack, active, plants, timesteps, system, env,
                                     len(members), progress)
            if not active:
                break
        rollout = collect(stack, active, plants, system, env, cfg)
        timesteps += T * n
        adv, ret = advantages(rollout, plants.starts, cfg.gamma, cfg.gae_lambda)
        updates += 1
        record(active, timesteps, rollout.episodes, on_rollout)
        # each member's minibatches in its own order
        update(stack, update_table(rollout, adv, ret, cols[-1][1]), cols,
               lambda: torch.from_numpy(np.stack([m.rng.permutation(n * T) for m in active])),
               rule)
    if active:
        retire(stack, active, plants, [], len(members), progress)
    return ([m.model for m in members], [m.curve() for m in members],
            [m.rollouts for m in members])


def new_member(target: Sequence[float], seed: int, system: System, env: EnvParams,
               cfg: PPOParams, start: Start | None = None) -> Member:
    """A member before training: its SB3 model (SB3's initial weights for ``seed``, or
    ``start``'s shifted onto the target), one environment generator per env (seeded
    ``seed + i``, as SB3 seeds a VecEnv), its own noise and minibatch generator
    (:data:`NOISE_STREAM`) and the saturation stop's fixed starts."""
    tgt = np.asarray(target, dtype=np.float64)
    model = member_model(tgt, system, env, cfg, seed)
    if start is not None:
        warm_model(model, start, tgt, system)
    ss = np.random.SeedSequence(seed, spawn_key=(NOISE_STREAM,))
    seed = int(seed)
    return Member(tgt, seed, model, [seeding.np_random(seed + i)[0] for i in range(cfg.n_envs)],
                  np.random.Generator(np.random.PCG64(ss)), eval_starts(tgt, env, cfg, seed),
                  SaturationStop(cfg))


@dataclass
class Plants:
    """The active members' environments between steps. Every episode has ``episode_steps``
    steps and all start together, so one step counter serves every env."""

    x: np.ndarray           # (K, n_envs, n) states
    starts: np.ndarray      # (K, n_envs) float32: 1 where the next step starts an episode
    ep_ret: np.ndarray      # (K, n_envs) float32: the running episodes' returns
    t_env: int = 0          # steps into the running episodes

    @classmethod
    def reset(cls, members: Sequence[Member], env: EnvParams, n: int) -> "Plants":
        """Every member's n envs at their first episode's start."""
        x = np.stack([[reset_state(m.env_rngs[i], m.target, env) for i in range(n)]
                      for m in members])
        return cls(x, np.ones((len(members), n), dtype=np.float32),
                   np.zeros((len(members), n), dtype=np.float32))

    def keep(self, idx: list[int]) -> None:
        """Keep only members ``idx`` (in that order), as :meth:`Stack.keep` does."""
        self.x, self.starts, self.ep_ret = self.x[idx], self.starts[idx], self.ep_ret[idx]


def retire(stack: Stack, active: list[Member], plants: Plants, keep: list[int], total: int,
           progress: Callable[[int, int], None] | None) -> list[Member]:
    """Write the active members not in ``keep`` back into their SB3 policies and drop them
    from the stack and the plants (the others are untouched, so a member's result does not
    depend on when its neighbours stop); -> the members kept. ``progress(done, total)``
    follows each member written back."""
    finished = total - len(active)
    for k in range(len(active)):
        if k not in keep:
            stack.write_back(k, active[k].model)
            finished += 1
            if progress is not None:
                progress(finished, total)
    stack.keep(keep)
    plants.keep(keep)
    return [active[k] for k in keep]


def saturation_stop(stack: Stack, active: list[Member], plants: Plants, timesteps: int,
                    system: System, env: EnvParams, total: int,
                    progress: Callable[[int, int], None] | None) -> list[Member]:
    """Score every active member's current policy (:func:`score`), let its
    :class:`~lyapgraph.node.ppo.SaturationStop` observe the score, and retire the members
    whose stop fired; -> the members still training."""
    for m, s in zip(active, score(stack, active, system, env).tolist()):
        m.stop.observe(timesteps, s)
    if any(m.stop.stopped for m in active):
        return retire(stack, active, plants, [k for k, m in enumerate(active)
                                              if not m.stop.stopped], total, progress)
    return active


@dataclass
class Rollout:
    """One rollout of the active members' envs, laid out (T, K, n_envs, ...) as SB3's
    RolloutBuffer is (T, n_envs, ...)."""

    obs: np.ndarray             # (T, K, n_envs, n) normalized observations, float32
    act: np.ndarray             # (T, K, n_envs, m) the Gaussian actions (before saturation)
    rew: np.ndarray             # (T, K, n_envs) rewards, timeouts bootstrapped with V(s_T)
    start: np.ndarray           # (T, K, n_envs) 1 where the step starts an episode
    val: np.ndarray             # (T, K, n_envs) the value net's V(s_t)
    logp: np.ndarray            # (T, K, n_envs) log-probabilities of the actions
    last_values: np.ndarray     # (K, n_envs) V of the state after the last step
    episodes: list[list[float]]     # each member's mean return of every episode that ended


def collect(stack: Stack, active: list[Member], plants: Plants, system: System,
            env: EnvParams, cfg: PPOParams) -> Rollout:
    """``cfg.n_steps`` steps of every active member's envs with its Gaussian policy, the
    plants advanced in place. A member's action noise for the whole rollout is drawn first,
    from its own generator, so its draws do not depend on the stack."""
    n, T = cfg.n_envs, cfg.n_steps
    n_x, m_u = system.state_dim, system.control_dim
    K = len(active)
    targets_k = np.repeat(np.stack([m.target for m in active]), n, 0)
    noise = np.stack([m.rng.standard_normal((T, n, m_u), dtype=np.float32)
                      for m in active], 1)                        # (T, K, n_envs, m)
    std = np.exp(stack.log_std.numpy())[:, None, :stack.d]
    lp_const = (stack.log_std.numpy().sum(1) + stack.d * LOG_SQRT_2PI).astype(np.float32)
    obs_b, act_b = np.empty((T, K, n, n_x), np.float32), np.empty((T, K, n, m_u), np.float32)
    rew_b, start_b, val_b = (np.empty((T, K, n), np.float32) for _ in range(3))
    episodes: list[list[float]] = [[] for _ in range(K)]
    for step in range(T):
        obs = system.normalize(plants.x).astype(np.float32)
        mean, values = stack.mean_value(obs)
        actions = mean + noise[step] * std
        u = system.control(actions.reshape(-1, m_u))
        r = reward(plants.x.reshape(-1, n_x), u, targets_k, env).astype(np.float32).reshape(K, n)
        plants.x = system.step(plants.x.reshape(-1, n_x), u).reshape(K, n, n_x)
        plants.ep_ret += r
        plants.t_env += 1
        done = plants.t_env >= env.episode_steps
        if done:     # every env's episode ends here
            r = end_episodes(stack, active, plants, r, episodes, system, env, cfg.gamma)
        obs_b[step], act_b[step], rew_b[step] = obs, actions, r
        start_b[step], val_b[step] = plants.starts, values
        plants.starts = np.full((K, n), float(done), np.float32)
    last_values = stack.mean_value(system.normalize(plants.x).astype(np.float32))[1]
    # log N(a; mean, std) = -|noise|^2 / 2 - sum(log std) - d log sqrt(2 pi)
    logp = -0.5 * (noise * noise).sum(-1) - lp_const[None, :, None]
    return Rollout(obs_b, act_b, rew_b, start_b, val_b, logp, last_values, episodes)


def end_episodes(stack: Stack, active: list[Member], plants: Plants, r: np.ndarray,
                 episodes: list[list[float]], system: System, env: EnvParams, gamma: float
                 ) -> np.ndarray:
    """At a timeout (every env's at once): record each member's mean episode return, reset
    every env (from its own generator) and the running returns; -> the step's rewards (K,
    n_envs) with SB3's timeout bootstrap ``r + gamma V(s_T)`` added."""
    term = system.normalize(plants.x).astype(np.float32)
    r = r + gamma * stack.mean_value(term)[1]
    for k, m in enumerate(active):
        episodes[k].append(float(plants.ep_ret[k].mean()))
        plants.x[k] = [reset_state(m.env_rngs[i], m.target, env) for i in range(len(m.env_rngs))]
    plants.ep_ret[:] = 0
    plants.t_env = 0
    return r


def advantages(ro: Rollout, last_starts: np.ndarray, gamma: float, gae_lambda: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """GAE as SB3's ``RolloutBuffer.compute_returns_and_advantage`` computes it, in float32;
    ``last_starts`` (K, n_envs): whether the step after the rollout starts an episode. ->
    advantages and returns (T, K, n_envs)."""
    T = ro.rew.shape[0]
    adv = np.empty(ro.rew.shape, np.float32)
    gae = np.zeros(ro.rew.shape[1:], np.float32)
    for step in range(T - 1, -1, -1):
        if step == T - 1:
            nonterminal, nxt = 1.0 - last_starts, ro.last_values
        else:
            nonterminal, nxt = 1.0 - ro.start[step + 1], ro.val[step + 1]
        delta = ro.rew[step] + gamma * nxt * nonterminal - ro.val[step]
        gae = delta + gamma * gae_lambda * nonterminal * gae
        adv[step] = gae
    return adv, adv + ro.val


def record(active: list[Member], timesteps: int, episodes: list[list[float]],
           on_rollout: Callable[[int, list[float]], None] | None) -> None:
    """Each active member's training-curve point after a rollout (its mean episode reward;
    NaN where no episode ended), its rollout count, and ``on_rollout``."""
    for k, m in enumerate(active):
        m.t.append(timesteps)
        m.r.append(float(np.mean(episodes[k])) if episodes[k] else float("nan"))
        m.rollouts += 1
    if on_rollout is not None:
        on_rollout(timesteps, [m.r[-1] for m in active])


def update_table(ro: Rollout, adv: np.ndarray, ret: np.ndarray, width: int) -> torch.Tensor:
    """The rollout as :func:`~lyapgraph.node.fastppo.update`'s (K, n_envs * T, width) table
    (:func:`~lyapgraph.node.fastppo.columns`), each member's rows in SB3's env-major
    flattening."""
    T, K, n = adv.shape
    table = np.concatenate([ro.obs, ro.act, adv[..., None], ret[..., None],
                            ro.logp[..., None]], -1)
    return torch.from_numpy(np.ascontiguousarray(
        table.transpose(1, 2, 0, 3).reshape(K, n * T, width)))
