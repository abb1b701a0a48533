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

from .envs import NodeVecEnv, reset_state, reward
from .fastppo import LOG_SQRT_2PI, Stack, UpdateRule, columns, update
from ..systems import System
from ..core.params import EnvParams, PPOParams
from .ppo import SaturationStop, TrainingCurve, eval_starts, ppo_kwargs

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
                   on_rollout: Callable[[int, list[float]], None] | None = None
                   ) -> tuple[list, list[TrainingCurve], list[int]]:
    """Train one PPO policy per target, all in one stack; deterministic for the seeds, and a
    member's result independent of the others. -> (SB3 models holding the trained policies,
    training curves, rollouts each member was trained on). ``progress(done, total)``
    counts members finished; ``on_rollout(timesteps, rewards)`` follows every rollout (the
    mean episode reward of each member still training)."""
    if not len(targets):
        return [], [], []
    torch.set_num_threads(cfg.torch_threads)
    with threadpool_limits(limits=cfg.torch_threads, user_api="blas"):
        return _train(targets, seeds, system, env, cfg, progress, on_rollout)


def _train(targets, seeds, system, env, cfg, progress, on_rollout):
    n, T = cfg.n_envs, cfg.n_steps
    n_x, m_u = system.state_dim, system.control_dim
    members = []
    for tgt, seed in zip(targets, seeds):
        tgt = np.asarray(tgt, dtype=np.float64)
        model = member_model(tgt, system, env, cfg, seed)
        ss = np.random.SeedSequence(seed, spawn_key=(NOISE_STREAM,))
        seed = int(seed)
        members.append(Member(tgt, seed, model,
                              [seeding.np_random(seed + i)[0] for i in range(n)],
                              np.random.Generator(np.random.PCG64(ss)),
                              eval_starts(tgt, env, cfg, seed), SaturationStop(cfg)))
    models = [m.model for m in members]
    rule = UpdateRule.of(models[0])         # the same params, so the same rule, for every member
    cols = columns(n_x, m_u)
    stack = Stack(models)
    active = list(members)
    x = np.stack([[reset_state(m.env_rngs[i], m.target, env) for i in range(n)]
                  for m in members])                                  # (K, n_envs, n)
    starts = np.ones((len(members), n), dtype=np.float32)
    ep_ret = np.zeros((len(members), n), dtype=np.float32)
    timesteps, updates, finished, t_env = 0, 0, 0, 0

    def retire(keep: list[int]) -> None:
        nonlocal active, x, starts, ep_ret, finished
        for k in range(len(active)):
            if k not in keep:
                stack.write_back(k, active[k].model)
                finished += 1
                if progress is not None:
                    progress(finished, len(members))
        stack.keep(keep)
        active = [active[k] for k in keep]
        x, starts, ep_ret = x[keep], starts[keep], ep_ret[keep]

    while timesteps < cfg.total_timesteps and active:
        if active[0].stop.due(updates):     # the saturation stop, at each rollout's start
            for m, s in zip(active, score(stack, active, system, env).tolist()):
                m.stop.observe(timesteps, s)
            if any(m.stop.stopped for m in active):
                retire([k for k, m in enumerate(active) if not m.stop.stopped])
                if not active:
                    break
        K = len(active)
        targets_k = np.repeat(np.stack([m.target for m in active]), n, 0)
        noise = np.stack([m.rng.standard_normal((T, n, m_u), dtype=np.float32)
                          for m in active], 1)                        # (T, K, n_envs, m)
        std = np.exp(stack.log_std.numpy())[:, None, :stack.d]
        lp_const = (stack.log_std.numpy().sum(1) + stack.d * LOG_SQRT_2PI).astype(np.float32)
        obs_b = np.empty((T, K, n, n_x), np.float32)
        act_b = np.empty((T, K, n, m_u), np.float32)
        rew_b = np.empty((T, K, n), np.float32)
        start_b = np.empty((T, K, n), np.float32)
        val_b = np.empty((T, K, n), np.float32)
        episodes: list[list[float]] = [[] for _ in range(K)]
        for step in range(T):
            obs = system.normalize(x).astype(np.float32)
            mean, values = stack.mean_value(obs)
            actions = mean + noise[step] * std
            u = system.control(actions.reshape(-1, m_u))
            r = reward(x.reshape(-1, n_x), u, targets_k, env).astype(np.float32).reshape(K, n)
            x = system.step(x.reshape(-1, n_x), u).reshape(K, n, n_x)
            ep_ret += r
            t_env += 1
            done = t_env >= env.episode_steps
            if done:     # every env's episode ends here: bootstrap the timeout, then reset
                term = system.normalize(x).astype(np.float32)
                r = r + cfg.gamma * stack.mean_value(term)[1]
                for k, m in enumerate(active):
                    episodes[k].append(float(ep_ret[k].mean()))
                    x[k] = [reset_state(m.env_rngs[i], m.target, env) for i in range(n)]
                ep_ret[:] = 0
                t_env = 0
            obs_b[step], act_b[step], rew_b[step] = obs, actions, r
            start_b[step], val_b[step] = starts, values
            starts = np.full((K, n), float(done), np.float32)
        timesteps += T * n
        last_values = stack.mean_value(system.normalize(x).astype(np.float32))[1]
        adv = np.empty((T, K, n), np.float32)
        gae = np.zeros((K, n), np.float32)
        for step in range(T - 1, -1, -1):       # SB3's compute_returns_and_advantage
            if step == T - 1:
                nonterminal, nxt = 1.0 - starts, last_values
            else:
                nonterminal, nxt = 1.0 - start_b[step + 1], val_b[step + 1]
            delta = rew_b[step] + cfg.gamma * nxt * nonterminal - val_b[step]
            gae = delta + cfg.gamma * cfg.gae_lambda * nonterminal * gae
            adv[step] = gae
        ret = adv + val_b
        logp = -0.5 * (noise * noise).sum(-1) - lp_const[None, :, None]
        updates += 1
        for k, m in enumerate(active):
            m.t.append(timesteps)
            m.r.append(float(np.mean(episodes[k])) if episodes[k] else float("nan"))
            m.rollouts += 1
        if on_rollout is not None:
            on_rollout(timesteps, [m.r[-1] for m in active])
        # (T, K, n_envs, c) -> (K, n_envs * T, c) in SB3's env-major flattening
        table = np.concatenate([obs_b, act_b, adv[..., None], ret[..., None],
                                logp[..., None]], -1)
        table = torch.from_numpy(np.ascontiguousarray(
            table.transpose(1, 2, 0, 3).reshape(K, n * T, cols[-1][1])))
        # each member's minibatches in its own order
        update(stack, table, cols,
               lambda: torch.from_numpy(np.stack([m.rng.permutation(n * T) for m in active])),
               rule)
    if active:
        retire([])
    return ([m.model for m in members], [m.curve() for m in members],
            [m.rollouts for m in members])
