"""A faster PPO for the same algorithm: SB3's PPO with a hand-written update and rollout.

``node.ppo.update: fused`` (the default) trains with :class:`FusedPPO`; ``update: sb3`` runs
SB3's own ``PPO`` (the paper's path). A reader of the algorithm can skip this module: it
computes what ``stable_baselines3.PPO`` computes (the same data, minibatches, clipped
surrogate, value MSE, entropy bonus, global norm clip and Adam), with the framework overhead
taken out:

- the policy and value nets run as one stack of batched matmuls;
- the gradient is written out by hand instead of autograd's graph of small nodes;
- Adam is PyTorch's fused kernel, called directly;
- rollouts are collected with a float32 numpy forward and no per-step tensor round trip.

It equals SB3 up to float32 rounding, not bit for bit: its gradient is checked against
autograd, its rollout against SB3's ``collect_rollouts``, and its training against a
bit-for-bit copy of SB3's update (``tests/oracles/leanppo.py``). So a node trained this way is
another draw of the same method, with its own cache key (``ppo.FUSED_REVISION``).

After each update the stack is copied back into the policy, so ``predict``, ``save`` and
``load`` are plain SB3 (``PPO.load`` gives a plain PPO; Adam's moments are not saved, as
nothing here resumes training from a file).
"""

from __future__ import annotations

import math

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
BUFFER_FIELDS = ("observations", "actions", "advantages", "returns", "log_probs")
COLUMNS = ((0, 2), (2, 4), (4, 5), (5, 6), (6, 7))   # their columns in the update's table


def rollout_table(model: PPO) -> torch.Tensor:
    """The rollout as one (n, 7) table [obs 2 | action 2 | advantage | return | old
    log-prob], in RolloutBuffer.get's flattening: one gather per minibatch, not five."""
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


_ACT_BACKWARD = {   # d activation, from the pre-activation h and the output a
    nn.LeakyReLU: lambda g, h, a, m: torch.ops.aten.leaky_relu_backward(
        g, h, m.negative_slope, False),
    nn.ReLU: lambda g, h, a, m: torch.ops.aten.threshold_backward(g, a, 0.0),
    nn.Tanh: lambda g, h, a, m: torch.ops.aten.tanh_backward(g, a),
}


class FusedPPO(PPO):
    """SB3's PPO with its update and rollout written out (``node.ppo.update: fused``).

    The same algorithm, data and minibatches as ``PPO.train``: the clipped surrogate, the
    value MSE, the entropy bonus, the global norm clip and Adam, but
    - both MLPs are one stack (:meth:`_stack_layout`), so each layer of both is one batched
      matmul, forward and backward;
    - the backward pass is explicit matrix algebra, and the loss's elementwise part runs on
      numpy views of the same memory;
    - the advantages are normalized per minibatch (SB3's rule) for a whole epoch at once;
    - Adam is PyTorch's fused CPU kernel, called directly;
    - rollouts are collected by :meth:`collect_rollouts`, with the same stack in numpy.
    """

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.use_sde or self.clip_range_vf is not None or self.target_kl is not None:
            raise ValueError("FusedPPO covers PPO without gSDE, value clipping or target_kl")
        d = self.policy.optimizer.defaults
        if d.get("weight_decay") or d.get("amsgrad") or d.get("maximize"):
            raise ValueError("FusedPPO covers plain Adam")
        self._betas, self._eps = tuple(d["betas"]), float(d["eps"])
        self._stack_layout()
        # Adam's state for the stacked vector, stepped by torch's fused CPU kernel directly
        # (without Optimizer.step's hooks and bookkeeping around it).
        self._m, self._v = torch.zeros_like(self._stack), torch.zeros_like(self._stack)
        self._t = torch.zeros(())

    def _stack_layout(self) -> None:
        """Both MLPs as one stack of two: layer k is a (2, in, out) weight and a (2, 1, out)
        bias, [0] the policy's and [1] the value net's, so a minibatch runs both nets in one
        batched matmul per layer. The value head (one output) is padded to the action's width
        with a zero column whose gradient is exactly zero (Adam leaves it at zero). Weights,
        gradients and Adam's moments live in flat vectors in this layout; ``_pairs`` maps each
        policy parameter to its view, for copying the policy in and out."""
        ext, pol = self.policy.mlp_extractor, self.policy
        pi = [m for m in ext.policy_net if isinstance(m, nn.Linear)] + [pol.action_net]
        vf = [m for m in ext.value_net if isinstance(m, nn.Linear)] + [pol.value_net]
        acts = [m for m in list(ext.policy_net) + list(ext.value_net)
                if not isinstance(m, nn.Linear)]
        if ([m.weight.shape for m in pi[:-1]] != [m.weight.shape for m in vf[:-1]]
                or len({type(m) for m in acts}) > 1):
            raise ValueError("FusedPPO stacks the policy and value nets: they need the same "
                             "hidden layers and activation (node.ppo.pi_arch == vf_arch)")
        if acts and type(acts[0]) not in _ACT_BACKWARD:
            raise ValueError(f"FusedPPO: no backward for {type(acts[0]).__name__}")
        self._act = acts[0] if acts else None
        self._act_fn = activation_fn(self._act) if acts else None
        width = max(pi[-1].out_features, vf[-1].out_features)
        shapes = [(2, m.in_features, m.out_features if k < len(pi) - 1 else width)
                  for k, m in enumerate(pi)]
        self._act_dim = pol.log_std.numel()
        sizes = [self._act_dim] + [n for i, o in ((s[1], s[2]) for s in shapes)
                                   for n in (2 * i * o, 2 * o)]
        self._stack = torch.zeros(sum(sizes))
        self._grad = torch.zeros_like(self._stack)

        def views(flat: torch.Tensor) -> tuple[torch.Tensor, list[tuple]]:
            parts = torch.split(flat, sizes)
            return parts[0], [(parts[1 + 2 * k].view(s), parts[2 + 2 * k].view(2, 1, s[2]))
                              for k, s in enumerate(shapes)]

        self._log_std, self._layers_s = views(self._stack)
        self._g_log_std, self._glayers = views(self._grad)
        self._pairs = [(pol.log_std, self._log_std, self._g_log_std)]
        for k, ((W, b), (gW, gb)) in enumerate(zip(self._layers_s, self._glayers)):
            for j, m in enumerate((pi[k], vf[k])):
                out = m.out_features
                self._pairs += [(m.weight, W[j, :, :out].t(), gW[j, :, :out].t()),
                                (m.bias, b[j, 0, :out], gb[j, 0, :out])]
        self._gbuf: dict[int, torch.Tensor] = {}
        # the same stack as numpy views, for the rollout's per-step forward
        np_act = numpy_activation(self._act_fn) if self._act_fn is not None else None
        self._numpy_stack = [(W.numpy(), b.numpy(), np_act if k < len(shapes) - 1 else None)
                             for k, (W, b) in enumerate(self._layers_s)]
        self._load_policy()

    def _load_policy(self) -> None:
        with torch.no_grad():
            for p, v, _ in self._pairs:
                v.copy_(p)

    def _sync_policy(self) -> None:
        with torch.no_grad():
            for p, v, _ in self._pairs:
                p.copy_(v)

    def policy_gradient(self) -> list[torch.Tensor]:
        """The last minibatch's gradient, one tensor per ``policy.parameters()`` entry (after
        :meth:`train`: as the norm clip left it)."""
        grads = {id(p): g for p, _, g in self._pairs}
        return [grads[id(p)] for p in self.policy.parameters()]

    def _gradient(self, obs: torch.Tensor, act: torch.Tensor, adv: torch.Tensor,
                  ret: torch.Tensor, old_lp: torch.Tensor, clip_range: float
                  ) -> tuple[float, float, float]:
        """Fill the flat gradient for one minibatch (``adv`` already normalized as SB3 does per
        minibatch). -> [sum of min(surrogates), sum of squared value errors, sum of log_std],
        from which :meth:`train` forms SB3's three logged losses."""
        B = len(obs)
        layers, glayers, fn = self._layers_s, self._glayers, self._act_fn
        with torch.no_grad():
            # forward: both nets at once, (2, B, width) per layer
            x = obs.expand(2, B, obs.shape[1])
            cache = []
            for k, (W, b) in enumerate(layers):
                h = torch.baddbmm(b, x, W)
                cache.append((x, h))
                x = fn(h) if k < len(layers) - 1 and fn is not None else h
            # the loss's elementwise part on (B,) and (B, 2) arrays: numpy views of the same
            # memory, as these small elementwise ops cost less in numpy than a torch dispatch
            mean, value = x[0].numpy(), x[1, :, 0].numpy()
            act_, adv_, ret_, old_lp_ = act.numpy(), adv.numpy(), ret.numpy(), old_lp.numpy()
            log_std = self._log_std.numpy()
            ls = log_std.sum()
            inv_std = np.exp(-log_std)
            z = (act_ - mean) * inv_std                     # standardized action (B, 2)
            zz = z * z
            # ratio = exp(log_prob - old_log_prob), log_prob = -|z|^2 / 2 - sum(log_std) - c
            ratio = np.exp(-0.5 * zz.sum(1) - old_lp_ - (ls + self._act_dim * LOG_SQRT_2PI))
            surr1 = adv_ * ratio
            surr2 = adv_ * np.clip(ratio, 1 - clip_range, 1 + clip_range)
            # min(surr1, surr2) takes surr1's gradient where surr1 <= surr2; elsewhere the
            # ratio is clipped and the gradient is zero. Loss = -mean(min) + ...
            gl = (np.where(surr1 <= surr2, surr1, 0) * (-1.0 / B))[:, None]
            err = value - ret_
            # d log_prob / d mean = z / std;  d log_prob / d log_std = z^2 - 1;  entropy: +1
            self._g_log_std.numpy()[:] = (gl * (zz - 1)).sum(0) - self.ent_coef
            # d loss / d (mean | value): the value row's padding column stays zero
            g = self._gbuf.get(B)
            if g is None:
                g = self._gbuf[B] = torch.zeros(2, B, layers[-1][0].shape[2])
            gn = g.numpy()
            gn[0, :, :mean.shape[1]] = gl * z * inv_std
            gn[1, :, 0] = err * (2 * self.vf_coef / B)
            sums = (float(np.minimum(surr1, surr2).sum()), float(err @ err), float(ls))
            # backward through the stack
            for k in range(len(layers) - 1, -1, -1):
                xk, h = cache[k]
                if k < len(layers) - 1 and self._act is not None:   # its output: next input
                    g = _ACT_BACKWARD[type(self._act)](g, h, cache[k + 1][0], self._act)
                gW, gb = glayers[k]
                torch.bmm(xk.transpose(1, 2), g, out=gW)
                torch.sum(g, 1, keepdim=True, out=gb)
                if k:
                    g = torch.bmm(g, layers[k][0].transpose(1, 2))
        return sums

    def _clip_grad(self) -> None:
        g = self._grad
        total = float(torch.linalg.vector_norm(g))   # one norm over all parameters: same value
        coef = self.max_grad_norm / (total + 1e-6)
        if coef < 1.0:
            g.mul_(coef)

    def _adam(self, lr: float) -> None:
        self._t += 1
        torch._fused_adam_([self._stack], [self._grad], [self._m], [self._v], [],
                           [self._t], lr=lr, beta1=self._betas[0], beta2=self._betas[1],
                           weight_decay=0.0, eps=self._eps, amsgrad=False, maximize=False)

    def _minibatches(self, table: torch.Tensor) -> list[tuple[torch.Tensor, ...]]:
        """One epoch's minibatches as (obs, action, normalized advantage, return, old log-prob),
        in the order of ``RolloutBuffer.get``'s permutation: one gather per epoch, and the
        advantages normalized per minibatch (SB3's rule) for all minibatches at once."""
        order = torch.from_numpy(np.random.permutation(len(table)))
        cols = [table[order, a:b].contiguous() for a, b in COLUMNS]
        obs, act, adv, ret, old_lp = (c.squeeze(1) if c.shape[1] == 1 else c for c in cols)
        B = self.batch_size
        advs = list(adv.split(B))
        if self.normalize_advantage:
            full = len(adv) // B * B       # SB3 leaves a minibatch of one as it is
            if full and B > 1:
                A = adv[:full].view(-1, B)
                A = (A - A.mean(1, keepdim=True)) / (A.std(1, keepdim=True) + 1e-8)
                advs[:full // B] = A.unbind(0)
            if len(adv) - full > 1:
                last = advs[-1]
                advs[-1] = (last - last.mean()) / (last.std() + 1e-8)
        return list(zip(obs.split(B), act.split(B), advs, ret.split(B), old_lp.split(B)))

    def train(self) -> None:
        self.policy.set_training_mode(True)
        self._load_policy()     # the policy is the truth (it may have been loaded or edited)
        self._update_learning_rate(self.policy.optimizer)   # SB3's schedule, logged as SB3 does
        lr = self.policy.optimizer.param_groups[0]["lr"]
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        table = rollout_table(self)
        sums, sizes = [], []
        for _ in range(self.n_epochs):
            for mb in self._minibatches(table):
                sums.append(self._gradient(*mb, clip_range))
                sizes.append(len(mb[0]))
                self._clip_grad()
                self._adam(lr)
            self._n_updates += 1
        self._sync_policy()
        # SB3's per-minibatch losses: policy -mean(min surrogate), value MSE, entropy loss
        # -(sum log_std + d (1 + log 2 pi) / 2) for a d-dimensional diagonal Gaussian
        S = np.asarray(sums, dtype=np.float64)
        n = np.asarray(sizes, dtype=np.float64)
        ent = -(S[:, 2] + self._act_dim * (1 + math.log(2 * math.pi)) / 2)
        parts = np.stack([-S[:, 0] / n, S[:, 1] / n, ent], 1)
        pg, vf, ent = parts.mean(0).tolist()
        p_last = parts[-1]
        loss = float(p_last[0] + self.ent_coef * p_last[2] + self.vf_coef * p_last[1])
        log_update(self, pg, vf, ent, loss, clip_range)

    # ------------------------------------------------------------------------ the rollout
    def collect_rollouts(self, env: VecEnv, callback: BaseCallback,
                         rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """``OnPolicyAlgorithm.collect_rollouts`` with the per-step forward in numpy.

        Step for step SB3's: the same noise from torch's generator, clipped actions,
        ``env.step``, the callback's ``on_step``, the episode-info buffer, the timeout bootstrap
        ``r += gamma V(s_T)`` and GAE. Both MLPs run as one float32 numpy chain on views of the
        stack (loaded from the policy after ``on_rollout_start``), and the buffer is written
        once at the end. A callback sees ``values`` as a numpy array and no ``obs_tensor``; an
        edit to the policy inside ``on_step`` takes effect at the next rollout."""
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        self._load_policy()     # the policy is the truth (a callback may just have edited it)
        stack = self._numpy_stack
        log_std = self.policy.log_std.detach().numpy()
        std = np.exp(log_std)
        lp_const = np.float32(log_std.sum() + self._act_dim * LOG_SQRT_2PI)
        low, high = self.action_space.low, self.action_space.high
        n_envs = env.num_envs
        shape = (n_rollout_steps, n_envs)
        obs_buf = np.empty(shape + self.observation_space.shape, dtype=np.float32)
        act_buf = np.empty(shape + self.action_space.shape, dtype=np.float32)
        rew_buf = np.empty(shape, dtype=np.float32)
        start_buf = np.empty(shape, dtype=np.float32)
        val_buf = np.empty(shape, dtype=np.float32)
        noise_buf = np.empty(shape + self.action_space.shape, dtype=np.float32)
        obs = self._last_obs
        new_obs, dones = obs, self._last_episode_starts
        for n_steps in range(n_rollout_steps):
            x = np.asarray(obs, dtype=np.float32).reshape(n_envs, -1)
            out = numpy_mlp(x, stack)       # (2, n_envs, 2): [0] action mean, [1, :, 0] value
            mean, values = out[0], out[1, :, 0]
            noise = torch.empty(mean.shape).normal_().numpy()   # Normal.rsample's draw
            actions = mean + noise * std
            clipped_actions = np.minimum(np.maximum(actions, low), high)   # = np.clip
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += n_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            for idx in np.flatnonzero(dones):   # timeouts: bootstrap with V(terminal state)
                info = infos[idx]
                if info.get("terminal_observation") is not None and info.get(
                        "TimeLimit.truncated", False):
                    term = np.asarray(info["terminal_observation"], dtype=np.float32)
                    rewards[idx] += self.gamma * numpy_mlp(term.reshape(1, -1), stack)[1, 0, 0]
            obs_buf[n_steps], act_buf[n_steps], rew_buf[n_steps] = x, actions, rewards
            start_buf[n_steps], val_buf[n_steps] = self._last_episode_starts, values
            noise_buf[n_steps] = noise
            obs = self._last_obs = new_obs
            self._last_episode_starts = dones
        rb = rollout_buffer
        rb.observations[:], rb.actions[:], rb.rewards[:] = obs_buf, act_buf, rew_buf
        rb.episode_starts[:], rb.values[:] = start_buf, val_buf
        # log N(a; mean, std) = -|noise|^2 / 2 - sum(log std) - log 2 pi, for the whole rollout
        rb.log_probs[:] = -0.5 * (noise_buf * noise_buf).sum(-1) - lp_const
        rb.pos, rb.full = n_rollout_steps, True
        last = numpy_mlp(np.asarray(new_obs, dtype=np.float32).reshape(n_envs, -1), stack)
        rb.compute_returns_and_advantage(last_values=torch.from_numpy(last[1, :, :1]),
                                         dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["_grad", "_m", "_v", "_t", "_betas",
                                                  "_eps", "_stack", "_log_std", "_layers_s",
                                                  "_g_log_std", "_glayers", "_pairs", "_gbuf",
                                                  "_act", "_act_fn", "_act_dim",
                                                  "_numpy_stack"]
