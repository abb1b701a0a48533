"""The hand-written PPO update both faster paths share, and the one-node path built on it.

SB3's ``PPO.train`` (``node.ppo.update: sb3``, the paper's path) spends most of a node's time
on framework overhead: the matrices are small (n-128-64-m, minibatches of 256). This module
computes the same update with that overhead taken out, for a :class:`Stack` of K members (one
node's policy and value net each):

- every layer of every member's two MLPs is one batched matmul, forward and backward
  (:meth:`Stack.forward`), and the backward pass is explicit matrix algebra (:func:`gradient`);
- each member's global norm clip and Adam (PyTorch's fused kernel, called directly) are one
  call over all members (:func:`clip_and_step`);
- :func:`update` runs the epochs and minibatches of one rollout, per member in its own order,
  with SB3's per-minibatch advantage normalisation, under one :class:`UpdateRule`.

Two trainers use it: :class:`FusedPPO` (``update: fused``) is SB3's PPO with its update the
stack of one member and its rollout a float32 numpy forward; :mod:`lyapgraph.node.batchppo`
(``update: batched``) trains many nodes in one stack. Each computes what ``stable_baselines3.PPO``
computes (the same data, minibatches, clipped surrogate, value MSE, entropy bonus, global norm
clip and Adam) up to float32 rounding, not bit for bit: the gradient is checked against
autograd, FusedPPO's rollout against SB3's ``collect_rollouts`` and its training against a
bit-for-bit copy of SB3's update (``tests/oracles/leanppo.py``). A node trained either way is
another draw of the same method, with its own cache key (``ppo.FUSED_REVISION``,
``batchppo.BATCHED_REVISION``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import BaseBuffer, RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from .nets import activation_fn, numpy_activation, numpy_mlp

LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
ALIGN = 16      # floats: every tensor of a Stack holds a multiple of this per member
SLOPE = 0.01    # nn.LeakyReLU's default negative slope, which SB3's MlpPolicy uses
BUFFER_FIELDS = ("observations", "actions", "advantages", "returns", "log_probs")
# what FusedPPO.collect_rollouts gathers per step, in FusedPPO._rollout_arrays' order
ROLLOUT_FIELDS = ("observations", "actions", "rewards", "episode_starts", "values")

_NAMES = {nn.LeakyReLU: "leaky_relu", nn.ReLU: "relu", nn.Tanh: "tanh"}
_BACKWARD = {   # d activation from its output a (its sign is the input's for these three)
    "leaky_relu": lambda g, a: torch.ops.aten.leaky_relu_backward(g, a, SLOPE, True),
    "relu": lambda g, a: torch.ops.aten.threshold_backward(g, a, 0.0),
    "tanh": lambda g, a: torch.ops.aten.tanh_backward(g, a),
}
_FORWARD_ = {   # in place
    "leaky_relu": lambda h: torch.nn.functional.leaky_relu_(h, SLOPE),
    "relu": torch.relu_, "tanh": torch.tanh_}


def columns(obs_dim: int, act_dim: int) -> tuple[tuple[int, int], ...]:
    """The columns of :data:`BUFFER_FIELDS` in the update's table: [obs | action | advantage
    | return | old log-prob], (start, stop) each."""
    a, b = obs_dim, obs_dim + act_dim
    return ((0, a), (a, b), (b, b + 1), (b + 1, b + 2), (b + 2, b + 3))


def rollout_table(model: PPO) -> torch.Tensor:
    """The rollout as one (N, n + m + 3) table (:func:`columns`), in RolloutBuffer.get's
    flattening: one gather per minibatch, not five."""
    buf = model.rollout_buffer
    return torch.cat([torch.as_tensor(BaseBuffer.swap_and_flatten(getattr(buf, k))
                                      ).reshape(buf.buffer_size * buf.n_envs, -1)
                      for k in BUFFER_FIELDS], dim=1).float()


def log_update(model: PPO, pg: float, vf: float, ent: float, loss: float, clip_range: float
               ) -> None:
    """SB3's per-update log records (clip fraction and approx. KL, diagnostics only, are not
    computed: nothing uses target_kl)."""
    rb = model.rollout_buffer
    model.logger.record("train/entropy_loss", ent)
    model.logger.record("train/policy_gradient_loss", pg)
    model.logger.record("train/value_loss", vf)
    model.logger.record("train/loss", loss)
    model.logger.record("train/explained_variance",
                        explained_variance(rb.values.flatten(), rb.returns.flatten()))
    model.logger.record("train/std", float(torch.exp(model.policy.log_std.detach()).mean()))
    model.logger.record("train/n_updates", model._n_updates, exclude="tensorboard")
    model.logger.record("train/clip_range", clip_range)


def linears(model: PPO) -> tuple[list[nn.Linear], list[nn.Linear]]:
    """An SB3 PPO model's policy and value-net Linear layers, heads last."""
    ext, pol = model.policy.mlp_extractor, model.policy
    pi = [m for m in ext.policy_net if isinstance(m, nn.Linear)] + [pol.action_net]
    vf = [m for m in ext.value_net if isinstance(m, nn.Linear)] + [pol.value_net]
    return pi, vf


def activation_of(model: PPO) -> nn.Module | None:
    """The hidden activation module both of a model's MLPs use (None: no hidden layer);
    ValueError where the nets cannot share one stack."""
    ext = model.policy.mlp_extractor
    pi, vf = linears(model)
    acts = [m for m in list(ext.policy_net) + list(ext.value_net)
            if not isinstance(m, nn.Linear)]
    if ([m.weight.shape for m in pi[:-1]] != [m.weight.shape for m in vf[:-1]]
            or len({type(m) for m in acts}) > 1):
        raise ValueError("a PPO stack runs the policy and value nets together: they need the "
                         "same hidden layers and activation (node.ppo.pi_arch == vf_arch)")
    if acts and (type(acts[0]) not in _NAMES or getattr(acts[0], "negative_slope", SLOPE)
                 != SLOPE):
        raise ValueError(f"a PPO stack has no backward for {acts[0]!r}")
    return acts[0] if acts else None


class Stack:
    """K members' networks and Adam state, with a leading member axis.

    Layer l is a (2K, in, out) weight and a (2K, 1, out) bias: rows 2k and 2k + 1 are member
    k's policy and value net. The heads are padded with zero columns to ALIGN / 2 outputs (the
    value head has one, the policy head m), and log_std to (K, ALIGN): the padding's gradient
    is exactly zero, so Adam leaves it at zero.

    The padding keeps every member's block of every tensor a whole number of SIMD vectors.
    PyTorch's elementwise kernels (Adam's among them) run full vectors with one instruction
    sequence and a ragged tail with another, which may round differently; with whole blocks
    no tensor has a tail and a member's elements take the same path whatever the stack's size.
    """

    def __init__(self, models: Sequence[PPO]) -> None:
        act = activation_of(models[0])
        self.act = _NAMES[type(act)] if act is not None else None
        pi, _ = linears(models[0])
        self.d = models[0].policy.log_std.numel()
        width = max(self.d, ALIGN // 2)
        K = len(models)
        self.W = [torch.zeros(2 * K, m.in_features, m.out_features if k < len(pi) - 1
                              else width) for k, m in enumerate(pi)]
        self.b = [torch.zeros(2 * K, 1, W.shape[2]) for W in self.W]
        self.log_std = torch.zeros(K, ALIGN)      # [:, :d] in use
        for k, model in enumerate(models):
            self.read(k, model)
        self.params = [self.log_std] + [t for pair in zip(self.W, self.b) for t in pair]
        self.grads = [torch.zeros_like(p) for p in self.params]
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        self.step = torch.zeros(())     # Adam's step count, the same for every tensor
        self.steps = [self.step] * len(self.params)

    @property
    def K(self) -> int:
        return self.log_std.shape[0]

    def read(self, k: int, model: PPO) -> None:
        """Copy an SB3 policy's nets into member k (in place: views of the stack follow)."""
        pi, vf = linears(model)
        with torch.no_grad():
            self.log_std[k, :self.d] = model.policy.log_std
            for layer, (W, b) in enumerate(zip(self.W, self.b)):
                for j, m in enumerate((pi[layer], vf[layer])):
                    W[2 * k + j, :, :m.out_features] = m.weight.t()
                    b[2 * k + j, 0, :m.out_features] = m.bias

    def write_back(self, k: int, model: PPO) -> None:
        """Copy member k's nets into its SB3 policy (the inverse of :meth:`read`)."""
        pi, vf = linears(model)
        with torch.no_grad():
            model.policy.log_std.copy_(self.log_std[k, :self.d])
            for layer, (W, b) in enumerate(zip(self.W, self.b)):
                for j, m in enumerate((pi[layer], vf[layer])):
                    m.weight.copy_(W[2 * k + j, :, :m.out_features].t())
                    m.bias.copy_(b[2 * k + j, 0, :m.out_features])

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
        """x: (K, B, n) -> every layer's input and the output (2K, B, w). (A matmul, then the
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
        """Observations (K, B, n) float32 -> action means (K, B, m) and values (K, B)."""
        with torch.no_grad():
            out = self.forward(torch.from_numpy(x))[1].view(self.K, 2, x.shape[1], -1)
        return out[:, 0, :, :self.d].numpy(), out[:, 1, :, 0].numpy()

    def means(self, x: np.ndarray) -> np.ndarray:
        """The policy nets only: observations (K, B, n) -> action means (K, B, m)."""
        h = torch.from_numpy(x)
        last = len(self.W) - 1
        with torch.no_grad():
            for layer, (W, b) in enumerate(zip(self.W, self.b)):
                h = torch.bmm(h, W[0::2])
                h += b[0::2]
                if layer < last:
                    _FORWARD_[self.act](h)
        return h[..., :self.d].numpy()


def gradient(stack: Stack, obs: torch.Tensor, act: torch.Tensor, adv: torch.Tensor,
             ret: torch.Tensor, old_lp: torch.Tensor, clip_range: float, vf_coef: float,
             ent_coef: float, sums: bool = False) -> torch.Tensor | None:
    """Fill ``stack.grads`` with every member's PPO loss gradient on its minibatch.

    obs: (K, B, n), act: (K, B, m); adv (normalized), ret, old_lp: (K, B). The loss per member
    is SB3's: -mean(min(ratio A, clip(ratio) A)) + vf_coef mean((V - R)^2) - ent_coef entropy.
    ``sums``: also return (K, 3) [sum of min(surrogates), sum of squared value errors, sum of
    log_std], from which a caller forms SB3's three logged losses."""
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
        err = value - ret
        g[:, 0, :, :d] = gl[..., None] * z * inv_std
        g[:, 1, :, 0] = err * (2 * vf_coef / B)
        g = g.view(2 * K, B, -1)
        for layer in range(len(stack.W) - 1, -1, -1):
            x = inputs[layer]
            if layer < len(stack.W) - 1:            # its output is the next layer's input
                g = _BACKWARD[stack.act](g, inputs[layer + 1])
            torch.bmm(x.transpose(1, 2), g, out=gW_b[2 * layer])
            torch.sum(g, 1, keepdim=True, out=gW_b[2 * layer + 1])
            if layer:
                g = torch.bmm(g, stack.W[layer].transpose(1, 2))
        if not sums:
            return None
        return torch.stack([torch.minimum(surr1, surr2).sum(1), (err * err).sum(1),
                            log_std.sum(1)], 1)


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


@dataclass(frozen=True)
class UpdateRule:
    """The constants of one PPO update (SB3's names), read from an SB3 model."""

    batch_size: int
    n_epochs: int
    clip_range: float
    vf_coef: float
    ent_coef: float
    max_grad_norm: float
    learning_rate: float
    betas: tuple[float, float]
    eps: float
    normalize_advantage: bool

    @classmethod
    def of(cls, model: PPO) -> "UpdateRule":
        """The rule ``model.train()`` would follow now (its current learning rate and clip)."""
        opt = model.policy.optimizer
        d = opt.defaults
        if d.get("weight_decay") or d.get("amsgrad") or d.get("maximize"):
            raise ValueError("the PPO stack covers plain Adam")
        return cls(model.batch_size, model.n_epochs,
                   float(model.clip_range(model._current_progress_remaining)),  # type: ignore
                   model.vf_coef, model.ent_coef, model.max_grad_norm,
                   opt.param_groups[0]["lr"], tuple(d["betas"]), float(d["eps"]),
                   model.normalize_advantage)


def update(stack: Stack, table: torch.Tensor, cols: Sequence[tuple[int, int]],
           orders: Callable[[], torch.Tensor], rule: UpdateRule, sums: bool = False
           ) -> list[tuple[torch.Tensor, int]]:
    """``rule.n_epochs`` of minibatch steps on every member's rollout.

    table: (K, N, c) with :func:`columns` ``cols``; ``orders()``: (K, N) each member's order
    for one epoch (drawn once per epoch). The advantages are normalized per minibatch of more
    than one (SB3's rule). -> with ``sums``, each minibatch's (K, 3) sums (:func:`gradient`)
    and size."""
    K, N, _ = table.shape
    B = rule.batch_size
    rows = torch.arange(K)[:, None]
    (o0, o1), (a0, a1), (i_adv, _), (i_ret, _), (i_lp, _) = cols
    out = []
    for _ in range(rule.n_epochs):
        T = table[rows, orders()]
        obs, act, adv, ret, old_lp = (T[..., o0:o1], T[..., a0:a1], T[..., i_adv],
                                      T[..., i_ret], T[..., i_lp])
        for lo in range(0, N, B):
            # contiguous slices: a reduction over a strided row may add in another order,
            # which would make a member's rounding depend on the stack's size
            a, o, c, r, lp = (t[:, lo:lo + B].contiguous() for t in (adv, obs, act, ret,
                                                                        old_lp))
            if rule.normalize_advantage and a.shape[1] > 1:
                a = (a - a.mean(1, keepdim=True)) / (a.std(1, keepdim=True) + 1e-8)
            s = gradient(stack, o, c, a, r, lp, rule.clip_range, rule.vf_coef, rule.ent_coef,
                         sums)
            clip_and_step(stack, rule.max_grad_norm, rule.learning_rate, rule.betas, rule.eps)
            if s is not None:
                out.append((s, a.shape[1]))
    return out


class FusedPPO(PPO):
    """SB3's PPO with its update the :class:`Stack` of one member (``node.ppo.update: fused``).

    The same algorithm, data and minibatches as ``PPO.train`` (the minibatch order is
    ``RolloutBuffer.get``'s draw from numpy's global generator, which SB3 seeds), computed by
    :func:`update`; rollouts are collected by :meth:`collect_rollouts` with the same stack in
    numpy. After each update the stack is copied back into the policy, so ``predict``,
    ``save`` and ``load`` are plain SB3 (``PPO.load`` gives a plain PPO; Adam's moments are
    not saved, as nothing here resumes training from a file).
    """

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.use_sde or self.clip_range_vf is not None or self.target_kl is not None:
            raise ValueError("FusedPPO covers PPO without gSDE, value clipping or target_kl")
        UpdateRule.of(self)                 # refuses what the stack does not cover
        self._stack = Stack([self])
        act = activation_of(self)
        np_act = numpy_activation(activation_fn(act)) if act is not None else None
        last = len(self._stack.W) - 1
        # the stack as numpy views, for the rollout's per-step forward
        self._numpy_stack = [(W.numpy(), b.numpy(), np_act if k < last else None)
                             for k, (W, b) in enumerate(zip(self._stack.W, self._stack.b))]

    def _load_policy(self) -> None:
        self._stack.read(0, self)

    def _sync_policy(self) -> None:
        self._stack.write_back(0, self)

    def policy_gradient(self) -> list[torch.Tensor]:
        """The last minibatch's gradient, one tensor per ``policy.parameters()`` entry (after
        :meth:`train`: as the norm clip left it)."""
        s = self._stack
        pi, vf = linears(self)
        grads = {id(self.policy.log_std): s.grads[0][0, :s.d]}
        for layer in range(len(s.W)):
            gW, gb = s.grads[1 + 2 * layer], s.grads[2 + 2 * layer]
            for j, m in enumerate((pi[layer], vf[layer])):
                grads[id(m.weight)] = gW[j, :, :m.out_features].t()
                grads[id(m.bias)] = gb[j, 0, :m.out_features]
        return [grads[id(p)] for p in self.policy.parameters()]

    def train(self) -> None:
        self.policy.set_training_mode(True)
        self._load_policy()     # the policy is the truth (it may have been loaded or edited)
        self._update_learning_rate(self.policy.optimizer)   # SB3's schedule, logged as SB3 does
        rule = UpdateRule.of(self)
        table = rollout_table(self)
        n = len(table)
        cols = columns(self.observation_space.shape[0], self._stack.d)
        parts = update(self._stack, table[None], cols,
                       lambda: torch.from_numpy(np.random.permutation(n))[None], rule, True)
        self._n_updates += self.n_epochs
        self._sync_policy()
        # SB3's per-minibatch losses: policy -mean(min surrogate), value MSE, entropy loss
        # -(sum log_std + d (1 + log 2 pi) / 2) for a d-dimensional diagonal Gaussian
        S = torch.cat([s for s, _ in parts]).double().numpy()
        sizes = np.asarray([b for _, b in parts], dtype=np.float64)
        ent = -(S[:, 2] + self._stack.d * (1 + math.log(2 * math.pi)) / 2)
        losses = np.stack([-S[:, 0] / sizes, S[:, 1] / sizes, ent], 1)
        pg, vf, ent = losses.mean(0).tolist()
        last = losses[-1]
        loss = float(last[0] + self.ent_coef * last[2] + self.vf_coef * last[1])
        log_update(self, pg, vf, ent, loss, rule.clip_range)

    # ------------------------------------------------------------------------ the rollout
    def collect_rollouts(self, env: VecEnv, callback: BaseCallback,
                         rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """``OnPolicyAlgorithm.collect_rollouts`` with the per-step forward in numpy.

        Step for step SB3's: the same noise from torch's generator, clipped actions,
        ``env.step``, the callback's ``on_step``, the episode-info buffer, the timeout bootstrap
        ``r += gamma V(s_T)`` and GAE. Both MLPs run as one float32 numpy chain on views of the
        stack (loaded from the policy after ``on_rollout_start``), and the buffer is written
        once at the end (:meth:`_fill_buffer`). A callback sees ``values`` as a numpy array and
        no ``obs_tensor``; an edit to the policy inside ``on_step`` takes effect at the next
        rollout."""
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        self._load_policy()     # the policy is the truth (a callback may just have edited it)
        stack = self._numpy_stack
        d = self._stack.d
        log_std = self.policy.log_std.detach().numpy()
        std = np.exp(log_std)
        lp_const = np.float32(log_std.sum() + d * LOG_SQRT_2PI)
        low, high = self.action_space.low, self.action_space.high
        n_envs = env.num_envs
        bufs = self._rollout_arrays(n_rollout_steps, n_envs)
        obs = self._last_obs
        new_obs, dones = obs, self._last_episode_starts
        for n_steps in range(n_rollout_steps):
            x = np.asarray(obs, dtype=np.float32).reshape(n_envs, -1)
            out = numpy_mlp(x, stack)       # (2, n_envs, w): [0, :, :d] mean, [1, :, 0] value
            mean, values = out[0, :, :d], out[1, :, 0]
            noise = torch.empty(mean.shape).normal_().numpy()   # Normal.rsample's draw
            actions = mean + noise * std
            clipped_actions = np.minimum(np.maximum(actions, low), high)   # = np.clip
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += n_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            self._bootstrap_timeouts(rewards, dones, infos)
            for buf, v in zip(bufs, (x, actions, rewards, self._last_episode_starts, values,
                                     noise)):
                buf[n_steps] = v
            obs = self._last_obs = new_obs
            self._last_episode_starts = dones
        self._fill_buffer(rollout_buffer, bufs, lp_const, new_obs, dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _rollout_arrays(self, n_rollout_steps: int, n_envs: int) -> tuple[np.ndarray, ...]:
        """Empty float32 (n_rollout_steps, n_envs, ...) arrays for one rollout's
        :data:`ROLLOUT_FIELDS`, then its Gaussian noise (its log-probabilities' source)."""
        shape = (n_rollout_steps, n_envs)
        obs, act = self.observation_space.shape, self.action_space.shape
        return tuple(np.empty(shape + s, dtype=np.float32) for s in (obs, act, (), (), (), act))

    def _bootstrap_timeouts(self, rewards: np.ndarray, dones: np.ndarray, infos: list[dict]
                            ) -> None:
        """SB3's timeout bootstrap, in place: an env whose episode was truncated (not ended by
        the task) gets ``gamma V(terminal state)`` added to its reward."""
        for idx in np.flatnonzero(dones):
            info = infos[idx]
            if info.get("terminal_observation") is not None and info.get(
                    "TimeLimit.truncated", False):
                term = np.asarray(info["terminal_observation"], dtype=np.float32)
                rewards[idx] += self.gamma * numpy_mlp(term.reshape(1, -1),
                                                       self._numpy_stack)[1, 0, 0]

    def _fill_buffer(self, rb: RolloutBuffer, bufs: tuple[np.ndarray, ...],
                     lp_const: np.float32, last_obs: np.ndarray, dones: np.ndarray) -> None:
        """Write a rollout's arrays (:meth:`_rollout_arrays`) into SB3's buffer, with the
        actions' log-probabilities, and compute its returns and advantages (SB3's
        ``compute_returns_and_advantage``, bootstrapped with V(``last_obs``))."""
        for k, buf in zip(ROLLOUT_FIELDS, bufs):
            getattr(rb, k)[:] = buf
        noise = bufs[-1]
        n_steps, n_envs = noise.shape[:2]
        # log N(a; mean, std) = -|noise|^2 / 2 - sum(log std) - d log sqrt(2 pi), the rollout
        rb.log_probs[:] = -0.5 * (noise * noise).sum(-1) - lp_const
        rb.pos, rb.full = n_steps, True
        last = numpy_mlp(np.asarray(last_obs, dtype=np.float32).reshape(n_envs, -1),
                         self._numpy_stack)
        rb.compute_returns_and_advantage(last_values=torch.from_numpy(last[1, :, :1]),
                                         dones=dones)

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["_stack", "_numpy_stack"]

