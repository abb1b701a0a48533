"""Many nodes' PPO in one process: ``node.ppo.update: batched``.

One node's PPO update is too small to keep a core busy (matrices 2-128-64-2, minibatches of
256): with ``fused`` most of a node's time is per-call overhead, not arithmetic. This trainer
runs K node policies as *members* of one stack, so every layer of every member's policy and
value net is one batched matmul, forward and backward, and every elementwise step is one call
over all members:

- weights, gradients and Adam's moments are tensors with a leading member axis (member k's
  policy and value nets are rows 2k and 2k + 1), stepped by PyTorch's fused Adam kernel;
- the rollout steps all members' environments (K x n_envs plants) in one call of
  :func:`lyapgraph.systems.step`;
- the deterministic score of the saturation stop is one batched rollout of all members.

Each member is PPO as ``fused`` computes it (SB3's data, minibatches, clipped surrogate, value
MSE, entropy bonus, per-member global norm clip and Adam; SB3's initial weights for its seed),
with its own targets, environments and generators: its action noise and minibatch order come
from its own numpy generator (not torch's global one), so it is another draw of the same
method with its own cache key (:data:`BATCHED_REVISION`).

A member's result does not depend on which or how many other members share its stack: nothing
mixes members (every reduction is within a member, and a member that stops early is removed
from the stack without touching the rest). A test trains a member alone and inside stacks of
other members and compares the weights bit for bit. So the stack size is the executor's choice
(how many nodes a process trains at once) and is left out of the cache key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch
from gymnasium.utils import seeding
from threadpoolctl import threadpool_limits

from .envs import NodeVecEnv, reset_state, reward
from ..systems import System
from ..core.params import EnvParams, PPOParams
from .ppo import TrainingCurve, eval_starts, ppo_kwargs

BATCHED_REVISION = 1   # part of a batched node's cache key: bump when this module's arithmetic
                       # or draws change

LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
NOISE_STREAM = 0x6261   # a member's own generator: SeedSequence(seed, spawn_key=(NOISE_STREAM,))
ALIGN = 16      # floats: every tensor holds a multiple of this per member (see Stack)

SLOPE = 0.01    # nn.LeakyReLU's default negative slope, which SB3's MlpPolicy uses
_BACKWARD = {   # d activation from its output a (its sign is the input's for these three)
    "leaky_relu": lambda g, a: torch.ops.aten.leaky_relu_backward(g, a, SLOPE, True),
    "relu": lambda g, a: torch.ops.aten.threshold_backward(g, a, 0.0),
    "tanh": lambda g, a: torch.ops.aten.tanh_backward(g, a),
}
_FORWARD_ = {   # in place
    "leaky_relu": lambda h: torch.nn.functional.leaky_relu_(h, SLOPE),
    "relu": torch.relu_, "tanh": torch.tanh_}


def member_model(target: Sequence[float], system: System, env: EnvParams, cfg: PPOParams,
                 seed: int):
    """The SB3 PPO model a member starts from (SB3's initial weights for ``seed``) and whose
    policy receives the trained weights (so ``policy.zip`` is plain SB3)."""
    from stable_baselines3 import PPO
    venv = NodeVecEnv(np.asarray(target, dtype=np.float64), system, env, cfg.n_envs)
    return PPO("MlpPolicy", venv, **ppo_kwargs(cfg, seed))


def _linears(model) -> tuple[list, list]:
    """The policy's and the value net's Linear layers, heads last."""
    from torch import nn
    ext, pol = model.policy.mlp_extractor, model.policy
    pi = [m for m in ext.policy_net if isinstance(m, nn.Linear)] + [pol.action_net]
    vf = [m for m in ext.value_net if isinstance(m, nn.Linear)] + [pol.value_net]
    return pi, vf


@dataclass
class Member:
    """One node's training: its task, generators and what training leaves to plot."""

    target: np.ndarray
    seed: int
    model: object
    env_rngs: list[np.random.Generator]
    rng: np.random.Generator            # action noise and minibatch order
    starts: np.ndarray                  # the deterministic score's fixed starts
    t: list[int] = field(default_factory=list)
    r: list[float] = field(default_factory=list)
    et: list[int] = field(default_factory=list)
    er: list[float] = field(default_factory=list)
    best: float = -np.inf
    stale: int = 0
    stopped: bool = False
    rollouts: int = 0                   # rollouts this member was trained on

    def curve(self) -> TrainingCurve:
        return TrainingCurve(np.asarray(self.t), np.asarray(self.r), np.asarray(self.et),
                             np.asarray(self.er), self.stopped)


class Stack:
    """The active members' networks and Adam state, with a leading member axis.

    Layer l is a (2K, in, out) weight and a (2K, 1, out) bias: rows 2k and 2k + 1 are member
    k's policy and value net. The heads are padded with zero columns to ALIGN / 2 outputs (the
    value head has one, the policy head two), and log_std to (K, ALIGN): the padding's
    gradient is exactly zero, so Adam leaves it at zero.

    The padding keeps every member's block of every tensor a whole number of SIMD vectors.
    PyTorch's elementwise kernels (Adam's among them) run full vectors with one instruction
    sequence and a ragged tail with another, which may round differently; with whole blocks
    no tensor has a tail and a member's elements take the same path whatever the stack's size.
    """

    def __init__(self, models: Sequence, cfg: PPOParams) -> None:
        self.act = cfg.activation
        self.W: list[torch.Tensor] = []
        self.b: list[torch.Tensor] = []
        pis, vfs = zip(*(_linears(m) for m in models))
        width = max(pis[0][-1].out_features, ALIGN // 2)
        for layer in range(len(pis[0])):
            n_in = pis[0][layer].in_features
            n_out = pis[0][layer].out_features if layer < len(pis[0]) - 1 else width
            W = torch.zeros(2 * len(models), n_in, n_out)
            b = torch.zeros(2 * len(models), 1, n_out)
            with torch.no_grad():
                for k, (pi, vf) in enumerate(zip(pis, vfs)):
                    for j, m in enumerate((pi[layer], vf[layer])):
                        W[2 * k + j, :, :m.out_features] = m.weight.t()
                        b[2 * k + j, 0, :m.out_features] = m.bias
            self.W.append(W)
            self.b.append(b)
        self.d = models[0].policy.log_std.numel()
        self.log_std = torch.zeros(len(models), ALIGN)      # [:, :d] in use
        with torch.no_grad():
            for k, m in enumerate(models):
                self.log_std[k, :self.d] = m.policy.log_std
        self.params = [self.log_std] + [t for pair in zip(self.W, self.b) for t in pair]
        self.grads = [torch.zeros_like(p) for p in self.params]
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        self.step = torch.zeros(())     # Adam's step count, the same for every tensor
        self.steps = [self.step] * len(self.params)

    @property
    def K(self) -> int:
        return self.log_std.shape[0]

    def keep(self, idx: Sequence[int]) -> None:
        """Keep only members ``idx`` (in that order)."""
        i = torch.as_tensor(list(idx), dtype=torch.long)
        rows = torch.stack([2 * i, 2 * i + 1], 1).reshape(-1)

        def pick(t: torch.Tensor, k: int) -> torch.Tensor:
            return (t[i] if k == 0 else t[rows]).contiguous()
        for lst in (self.params, self.grads, self.m, self.v):
            lst[:] = [pick(t, k) for k, t in enumerate(lst)]
        self.log_std = self.params[0]
        self.W, self.b = self.params[1::2], self.params[2::2]

    def forward(self, x: torch.Tensor) -> tuple[list, torch.Tensor]:
        """x: (K, B, 2) -> every layer's input and the output (2K, B, w). (A matmul, then the
        bias and the activation in place: on small matrices this runs about twice as fast
        as ``baddbmm`` and a fresh activation.)"""
        K, B = x.shape[0], x.shape[1]
        h = x[:, None].expand(K, 2, B, x.shape[2]).reshape(2 * K, B, x.shape[2])
        inputs = []
        last = len(self.W) - 1
        for layer, (W, b) in enumerate(zip(self.W, self.b)):
            inputs.append(h)
            h = torch.bmm(h, W)
            h += b
            if layer < last:
                _FORWARD_[self.act](h)
        return inputs, h

    def mean_value(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Observations (K, n, 2) float32 -> action means (K, n, 2) and values (K, n)."""
        with torch.no_grad():
            out = self.forward(torch.from_numpy(x))[1].view(self.K, 2, x.shape[1], -1)
        return out[:, 0, :, :self.d].numpy(), out[:, 1, :, 0].numpy()

    def means(self, x: np.ndarray) -> np.ndarray:
        """The policy nets only: observations (K, n, 2) -> action means (K, n, 2)."""
        h = torch.from_numpy(x)
        last = len(self.W) - 1
        with torch.no_grad():
            for layer, (W, b) in enumerate(zip(self.W, self.b)):
                h = torch.bmm(h, W[0::2])
                h += b[0::2]
                if layer < last:
                    _FORWARD_[self.act](h)
        return h[..., :self.d].numpy()

    def write_back(self, k: int, model) -> None:
        """Copy member k's nets into its SB3 policy."""
        pi, vf = _linears(model)
        with torch.no_grad():
            model.policy.log_std.copy_(self.log_std[k, :self.d])
            for layer, (W, b) in enumerate(zip(self.W, self.b)):
                for j, m in enumerate((pi[layer], vf[layer])):
                    m.weight.copy_(W[2 * k + j, :, :m.out_features].t())
                    m.bias.copy_(b[2 * k + j, 0, :m.out_features])


def gradient(stack: Stack, obs: torch.Tensor, act: torch.Tensor, adv: torch.Tensor,
             ret: torch.Tensor, old_lp: torch.Tensor, clip_range: float, vf_coef: float,
             ent_coef: float) -> None:
    """Fill ``stack.grads`` with every member's PPO loss gradient on its minibatch.

    obs, act: (K, B, 2); adv (normalized), ret, old_lp: (K, B). The loss per member is SB3's:
    -mean(min(ratio A, clip(ratio) A)) + vf_coef mean((V - R)^2) - ent_coef entropy."""
    K, B = adv.shape
    d = act.shape[2]
    with torch.no_grad():
        inputs, out = stack.forward(obs)
        out = out.view(K, 2, B, -1)
        mean, value = out[:, 0, :, :d], out[:, 1, :, 0]
        log_std = stack.log_std                          # (K, ALIGN), zeros past d
        inv_std = torch.exp(-log_std)[:, None, :d]
        z = (act - mean) * inv_std
        zz = z * z
        const = (log_std.sum(1) + d * LOG_SQRT_2PI)[:, None]
        ratio = torch.exp(-0.5 * zz.sum(2) - old_lp - const)
        surr1 = adv * ratio
        surr2 = adv * ratio.clamp(1 - clip_range, 1 + clip_range)
        gl = torch.where(surr1 <= surr2, surr1, 0.0) * (-1.0 / B)      # d loss / d log-prob
        gls, gW_b = stack.grads[0], stack.grads[1:]
        gls[:, :d] = torch.sum(gl[..., None] * (zz - 1), 1) - ent_coef
        g = torch.zeros_like(out)
        g[:, 0, :, :d] = gl[..., None] * z * inv_std
        g[:, 1, :, 0] = (value - ret) * (2 * vf_coef / B)
        g = g.view(2 * K, B, -1)
        for layer in range(len(stack.W) - 1, -1, -1):
            x = inputs[layer]
            if layer < len(stack.W) - 1:            # its output is the next layer's input
                g = _BACKWARD[stack.act](g, inputs[layer + 1])
            torch.bmm(x.transpose(1, 2), g, out=gW_b[2 * layer])
            torch.sum(g, 1, keepdim=True, out=gW_b[2 * layer + 1])
            if layer:
                g = torch.bmm(g, stack.W[layer].transpose(1, 2))


def clip_and_step(stack: Stack, max_grad_norm: float, lr: float, betas: tuple[float, float],
                  eps: float) -> None:
    """Each member's global gradient-norm clip (SB3's clip_grad_norm_), then Adam."""
    K = stack.K
    # member k's rows are consecutive in every tensor
    sq = torch.stack([torch.linalg.vector_norm(g.view(K, -1), dim=1) for g in stack.grads], 1)
    coef = (max_grad_norm / (torch.linalg.vector_norm(sq, dim=1) + 1e-6)).clamp(max=1.0)
    c = coef[:, None]
    for g in stack.grads:
        g.view(K, -1).mul_(c)
    stack.step += 1
    torch._fused_adam_(stack.params, stack.grads, stack.m, stack.v, [], stack.steps, lr=lr,
                       beta1=betas[0], beta2=betas[1], weight_decay=0.0, eps=eps,
                       amsgrad=False, maximize=False)


def score(stack: Stack, members: Sequence[Member], system: System, env: EnvParams
          ) -> np.ndarray:
    """Every member's deterministic return from its fixed starts (as
    :func:`lyapgraph.node.ppo.rollout_return` scores it), averaged -> (K,)."""
    x = np.stack([m.starts for m in members])                       # (K, n, 2)
    targets = np.stack([m.target for m in members])[:, None]
    K, n = x.shape[:2]
    total = np.zeros((K, n))
    for _ in range(env.episode_steps):
        a = stack.means(system.normalize(x).astype(np.float32))
        u = system.control(a.reshape(-1, 2))
        total += reward(x.reshape(-1, 2), u, np.repeat(targets, n, 1).reshape(-1, 2),
                        env).reshape(K, n)
        x = system.step(x.reshape(-1, 2), u).reshape(K, n, 2)
    return total.mean(1)


def _reset(member: Member, i: int, env: EnvParams) -> np.ndarray:
    return reset_state(member.env_rngs[i], member.target, env)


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
    members = []
    for tgt, seed in zip(targets, seeds):
        tgt = np.asarray(tgt, dtype=np.float64)
        model = member_model(tgt, system, env, cfg, seed)
        ss = np.random.SeedSequence(seed, spawn_key=(NOISE_STREAM,))
        seed = int(seed)
        members.append(Member(tgt, seed, model,
                              [seeding.np_random(seed + i)[0] for i in range(n)],
                              np.random.Generator(np.random.PCG64(ss)),
                              eval_starts(tgt, env, cfg, seed)))
    models = [m.model for m in members]
    optim = models[0].policy.optimizer.defaults
    betas, eps = tuple(optim["betas"]), float(optim["eps"])
    stack = Stack(models, cfg)
    active = list(members)
    x = np.stack([[_reset(m, i, env) for i in range(n)] for m in members])   # (K, n, 2)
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
        if updates % cfg.eval_every == 0:       # the saturation stop, at each rollout's start
            scores = score(stack, active, system, env)
            for m, s in zip(active, scores.tolist()):
                m.et.append(timesteps)
                m.er.append(s)
                gain = s > m.best + cfg.rel_tol * abs(m.best) if np.isfinite(m.best) else True
                m.best = max(m.best, s)
                m.stale = 0 if gain else m.stale + 1
                m.stopped = (cfg.early_stop and m.stale >= cfg.patience
                             and timesteps >= cfg.min_timesteps)
            if any(m.stopped for m in active):
                retire([k for k, m in enumerate(active) if not m.stopped])
                if not active:
                    break
        K = len(active)
        targets_k = np.repeat(np.stack([m.target for m in active]), n, 0)
        noise = np.stack([m.rng.standard_normal((T, n, 2), dtype=np.float32) for m in active],
                         1)                                           # (T, K, n, 2)
        std = np.exp(stack.log_std.numpy())[:, None, :stack.d]
        lp_const = (stack.log_std.numpy().sum(1) + stack.d * LOG_SQRT_2PI).astype(np.float32)
        obs_b = np.empty((T, K, n, 2), np.float32)
        act_b = np.empty((T, K, n, 2), np.float32)
        rew_b = np.empty((T, K, n), np.float32)
        start_b = np.empty((T, K, n), np.float32)
        val_b = np.empty((T, K, n), np.float32)
        episodes: list[list[float]] = [[] for _ in range(K)]
        for step in range(T):
            obs = system.normalize(x).astype(np.float32)
            mean, values = stack.mean_value(obs)
            actions = mean + noise[step] * std
            u = system.control(actions.reshape(-1, 2))
            r = reward(x.reshape(-1, 2), u, targets_k, env).astype(np.float32).reshape(K, n)
            x = system.step(x.reshape(-1, 2), u).reshape(K, n, 2)
            ep_ret += r
            t_env += 1
            done = t_env >= env.episode_steps
            if done:     # every env's episode ends here: bootstrap the timeout, then reset
                term = system.normalize(x).astype(np.float32)
                r = r + cfg.gamma * stack.mean_value(term)[1]
                for k, m in enumerate(active):
                    episodes[k].append(float(ep_ret[k].mean()))
                    x[k] = [_reset(m, i, env) for i in range(n)]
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
        # (T, K, n, c) -> (K, n * T, c) in SB3's env-major flattening
        table = np.concatenate([obs_b, act_b, adv[..., None], ret[..., None],
                                logp[..., None]], -1)
        table = torch.from_numpy(np.ascontiguousarray(
            table.transpose(1, 2, 0, 3).reshape(K, n * T, 7)))
        _update(stack, active, table, cfg, betas, eps)
    if active:
        retire([])
    return ([m.model for m in members], [m.curve() for m in members],
            [m.rollouts for m in members])


def _update(stack: Stack, active: Sequence[Member], table: torch.Tensor, cfg: PPOParams,
            betas: tuple[float, float], eps: float) -> None:
    """n_epochs of minibatch steps on every member's rollout, each member's minibatches in its
    own order."""
    K, N, _ = table.shape
    B = cfg.batch_size
    rows = torch.arange(K)[:, None]
    for _ in range(cfg.n_epochs):
        order = torch.from_numpy(np.stack([m.rng.permutation(N) for m in active]))
        T = table[rows, order]
        obs, act, adv, ret, old_lp = T[..., 0:2], T[..., 2:4], T[..., 4], T[..., 5], T[..., 6]
        for lo in range(0, N, B):
            # contiguous slices: a reduction over a strided row may add in another order,
            # which would make a member's rounding depend on the stack's size
            a, o, c, r, lp = (t[:, lo:lo + B].contiguous() for t in (adv, obs, act, ret,
                                                                        old_lp))
            if a.shape[1] > 1:
                a = (a - a.mean(1, keepdim=True)) / (a.std(1, keepdim=True) + 1e-8)
            gradient(stack, o, c, a, r, lp, cfg.clip_range, cfg.vf_coef, cfg.ent_coef)
            clip_and_step(stack, cfg.max_grad_norm, cfg.learning_rate, betas, eps)
