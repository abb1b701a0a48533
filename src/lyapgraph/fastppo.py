"""SB3's PPO update with the framework overhead taken out: same algorithm, same minibatches.

``PPO.train`` spends nearly all of its time here in per-call overhead, not arithmetic: for
every minibatch of 256 it builds a ``torch.distributions.Normal``, copies six numpy slices into
tensors, and runs Adam and the gradient-norm clip tensor by tensor over the policy's 13
parameters (~2.4 ms per minibatch, 39,000 minibatches per 1e6 steps). :class:`LeanPPO`
overrides ``train`` and the policy's per-step forward and computes the same thing:

- the rollout buffer is flattened into one tensor once per update, and every epoch draws its
  minibatch order with the same ``np.random.permutation`` call as ``RolloutBuffer.get``;
- the diagonal Gaussian's log-probability and entropy are written out with the exact
  expressions of ``torch.distributions.Normal`` (SB3's ``DiagGaussianDistribution``);
- the clipped surrogate, the value MSE, the entropy bonus and their weights are SB3's;
- all parameters live in one flat vector, so Adam (same betas, ``eps=1e-5``, same learning
  rate schedule) and the global gradient-norm clip are a handful of tensor ops per minibatch.
  The norm is taken per parameter and then over those norms, as ``clip_grad_norm_`` does.

- rollouts call a forward without the ``Distribution`` objects that draws the same noise.

After each update the flat vector is copied back into the policy, so ``predict``, ``save`` and
``load`` are plain SB3 (``PPO.load`` gives a plain PPO; Adam's moments are not saved, as
nothing here resumes training from a file). ``tests/test_fastppo.py`` checks three collect +
update rounds against ``PPO.train`` from the same state, bit for bit. Used when
``node.ppo.update: lean``; ``sb3`` runs SB3's own.

:class:`FusedPPO` (``update: fused``, the default) goes one step further and writes the
gradient out by hand (and steps Adam with PyTorch's fused kernel directly): the same update up
to float32 rounding, checked against autograd, at ~1.7x the speed of ``lean``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import BaseBuffer, RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv
from torch import nn
from torch.nn import functional as F

from .ppo import activation_fn, linear_layers, mlp_forward, numpy_layers, numpy_mlp

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
_BUFFER_FIELDS = ("observations", "actions", "advantages", "returns", "log_probs")
_COLUMNS = ((0, 2), (2, 4), (4, 5), (5, 6), (6, 7))   # their columns in the update's table


class LeanPPO(PPO):
    """``stable_baselines3.PPO`` (MlpPolicy, Box actions, no SDE, no value clipping) whose
    ``train`` runs on one flat parameter vector. Everything else is inherited."""

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.use_sde or self.clip_range_vf is not None or self.target_kl is not None:
            raise ValueError("LeanPPO covers PPO without gSDE, value clipping or target_kl")
        named = list(self.policy.named_parameters())
        self._names = [n for n, _ in named]
        self._shapes = [p.shape for _, p in named]
        self._sizes = [p.numel() for _, p in named]
        self._flat = nn.Parameter(torch.cat([p.detach().reshape(-1) for _, p in named]))
        # SB3 builds Adam(eps=1e-5) for PPO; the same optimizer over the flat vector.
        opt = self.policy.optimizer
        self._opt = type(opt)([self._flat], **opt.defaults)
        # Rollouts call policy(obs) once per step; an instance attribute shadows the class's
        # forward (SB3 saves the policy as a state dict, so policy.zip stays plain SB3).
        self._params = dict(self.policy.named_parameters())
        self.policy.forward = self._rollout_forward  # type: ignore[method-assign]

    # -------------------------------------------------------------- the policy as a function
    def _views(self) -> dict[str, torch.Tensor]:
        parts = torch.split(self._flat, self._sizes)
        return {n: v.view(s) for n, v, s in zip(self._names, parts, self._shapes)}

    @staticmethod
    def _mlp(seq: nn.Module, prefix: str, x: torch.Tensor, w: dict[str, torch.Tensor]
             ) -> torch.Tensor:
        for i, layer in enumerate(seq):
            if isinstance(layer, nn.Linear):
                x = F.linear(x, w[f"{prefix}.{i}.weight"], w[f"{prefix}.{i}.bias"])
            else:
                x = layer(x)
        return x

    def _heads(self, x: torch.Tensor, w: dict[str, torch.Tensor]
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Action mean (B, 2), value (B, 1) and the Gaussian's scale (B, 2), as SB3 builds them."""
        ext = self.policy.mlp_extractor
        latent_pi = self._mlp(ext.policy_net, "mlp_extractor.policy_net", x, w)
        latent_vf = self._mlp(ext.value_net, "mlp_extractor.value_net", x, w)
        mean = F.linear(latent_pi, w["action_net.weight"], w["action_net.bias"])
        values = F.linear(latent_vf, w["value_net.weight"], w["value_net.bias"])
        return mean, values, torch.ones_like(mean) * w["log_std"].exp()

    @staticmethod
    def _log_prob(actions: torch.Tensor, mean: torch.Tensor, scale: torch.Tensor,
                  log_scale: torch.Tensor) -> torch.Tensor:
        """Normal.log_prob summed over action dims, (B,): the same expression, same rounding."""
        return (-((actions - mean) ** 2) / (2 * scale ** 2) - log_scale
                - _LOG_SQRT_2PI).sum(dim=1)

    def _evaluate(self, obs: torch.Tensor, actions: torch.Tensor, w: dict[str, torch.Tensor]
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """values (B,), log_prob (B,), entropy (B,): ActorCriticPolicy.evaluate_actions."""
        mean, values, scale = self._heads(obs, w)
        log_scale = scale.log()
        entropy = 0.5 + 0.5 * math.log(2 * math.pi) + log_scale
        return (values.flatten(), self._log_prob(actions, mean, scale, log_scale),
                entropy.sum(dim=1))

    def _rollout_forward(self, obs: torch.Tensor, deterministic: bool = False
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """ActorCriticPolicy.forward: actions (B, 2), values (B, 1), log_prob (B,).

        Draws the exploration noise as Normal.rsample does (``empty(shape).normal_()``), so the
        torch RNG stream, and with it every rollout, is SB3's."""
        mean, values, scale = self._heads(obs.float().flatten(1), self._params)
        if deterministic:
            actions = mean
        else:
            actions = mean + torch.empty(mean.shape, dtype=mean.dtype).normal_() * scale
        log_prob = self._log_prob(actions, mean, scale, scale.log())
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def _clip_grad(self) -> None:
        g = self._flat.grad
        # clip_grad_norm_'s total: the 2-norm of the per-parameter 2-norms (same rounding)
        total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(g.split(self._sizes))))
        g.mul_(torch.clamp(self.max_grad_norm / (total + 1e-6), max=1.0))

    def _sync_policy(self) -> None:
        with torch.no_grad():
            for p, v in zip(self.policy.parameters(), torch.split(self._flat, self._sizes)):
                p.copy_(v.view_as(p))

    def _minibatch_step(self, mb: torch.Tensor, clip_range: float
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """One gradient step on a minibatch of the update's table; -> (loss, its 3 parts)."""
        # contiguous copies: strided inputs take other kernels and round differently
        obs, act, adv, ret, old_lp = (mb[:, a:b].contiguous().squeeze(1) if b - a == 1
                                      else mb[:, a:b].contiguous() for a, b in _COLUMNS)
        values, log_prob, entropy = self._evaluate(obs, act, self._views())
        if self.normalize_advantage and len(adv) > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ratio = torch.exp(log_prob - old_lp)
        policy_loss = -torch.min(adv * ratio, adv * torch.clamp(
            ratio, 1 - clip_range, 1 + clip_range)).mean()
        value_loss = F.mse_loss(ret, values)
        entropy_loss = -torch.mean(entropy)
        loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
        self._opt.zero_grad()
        loss.backward()
        self._clip_grad()
        self._opt.step()
        return loss.detach(), torch.stack([policy_loss, value_loss, entropy_loss]).detach()

    # ------------------------------------------------------------------------- the update
    def train(self) -> None:
        self.policy.set_training_mode(True)
        with torch.no_grad():   # the policy is the truth (it may have been loaded or edited)
            self._flat.copy_(torch.cat([p.reshape(-1) for p in self.policy.parameters()]))
        self._update_learning_rate(self._opt)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        table = self._table()
        n = len(table)
        losses: list[torch.Tensor] = []
        loss = torch.zeros(())
        for _ in range(self.n_epochs):
            order = torch.from_numpy(np.random.permutation(n))   # RolloutBuffer.get's draw
            for start in range(0, n, self.batch_size):
                loss, parts = self._minibatch_step(table[order[start:start + self.batch_size]],
                                                   clip_range)
                losses.append(parts)
            self._n_updates += 1
        self._sync_policy()
        pg, vf, ent = torch.stack(losses).mean(0).tolist()
        self._log_update(pg, vf, ent, float(loss.detach()), clip_range)

    def _table(self) -> torch.Tensor:
        """The rollout as one (n, 7) table [obs 2 | action 2 | advantage | return | old
        log-prob], in RolloutBuffer.get's flattening: one gather per minibatch, not five."""
        buf = self.rollout_buffer
        return torch.cat([torch.as_tensor(BaseBuffer.swap_and_flatten(getattr(buf, k))
                                          ).reshape(buf.buffer_size * buf.n_envs, -1)
                          for k in _BUFFER_FIELDS], dim=1).float()

    def _log_update(self, pg: float, vf: float, ent: float, loss: float, clip_range: float
                    ) -> None:
        rb = self.rollout_buffer
        # SB3's clip fraction and approx. KL are diagnostics only (no target_kl): not computed.
        self.logger.record("train/entropy_loss", ent)
        self.logger.record("train/policy_gradient_loss", pg)
        self.logger.record("train/value_loss", vf)
        self.logger.record("train/loss", loss)
        self.logger.record("train/explained_variance",
                           explained_variance(rb.values.flatten(), rb.returns.flatten()))
        self.logger.record("train/std", float(torch.exp(self.policy.log_std.detach()).mean()))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)

    def _excluded_save_params(self) -> list[str]:
        # The flat copy and its optimizer are rebuilt from the policy on load.
        return super()._excluded_save_params() + ["_flat", "_opt", "_names", "_shapes",
                                                  "_sizes", "_params"]


_ACT_BACKWARD = {   # d activation, from the pre-activation h and the output a
    nn.LeakyReLU: lambda g, h, a, m: torch.ops.aten.leaky_relu_backward(
        g, h, m.negative_slope, False),
    nn.ReLU: lambda g, h, a, m: torch.ops.aten.threshold_backward(g, a, 0.0),
    nn.Tanh: lambda g, h, a, m: torch.ops.aten.tanh_backward(g, a),
}


class FusedPPO(LeanPPO):
    """The same PPO update with its gradient written out by hand (``node.ppo.update: fused``).

    Same algorithm, data and minibatches as :class:`LeanPPO` (and so as SB3): the clipped
    surrogate, the value MSE, the entropy bonus, the global norm clip and Adam, but the
    backward pass is explicit matrix algebra instead of autograd's graph of ~100 small nodes,
    and Adam is PyTorch's fused CPU kernel, called directly. About 60 tensor ops per minibatch
    instead of ~250; rollouts use the same layer lists for their per-step forward.
    The gradient equals autograd's to float32 rounding (``tests/test_fastppo.py``), not bit for
    bit, so a node trained this way is another draw of the same method and has its own cache
    key; ``lyapgraph bench`` compares its quality with the reference's.
    """

    def _setup_model(self) -> None:
        super()._setup_model()
        self._grad = torch.zeros_like(self._flat)
        # Adam's state for the flat vector, stepped by torch's fused CPU kernel directly
        # (Optimizer.step's hooks and bookkeeping cost ~6x the kernel here).
        d = self.policy.optimizer.defaults
        if d.get("weight_decay") or d.get("amsgrad") or d.get("maximize"):
            raise ValueError("FusedPPO covers plain Adam")
        self._betas, self._eps = tuple(d["betas"]), float(d["eps"])
        self._m, self._v = torch.zeros_like(self._flat), torch.zeros_like(self._flat)
        self._t = torch.zeros(())
        grads = self._grad_views()
        self._pi, self._vf, self._log_std = self._layers(self._views(), grads)
        self._g_log_std = grads["log_std"]
        # the per-step forward reads the policy's own parameters, as LeanPPO's does
        ext, pol = self.policy.mlp_extractor, self.policy
        self._rollout_net = tuple(
            linear_layers(seq) + [(head.weight, head.bias, None)]
            for seq, head in ((ext.policy_net, pol.action_net), (ext.value_net, pol.value_net)))
        self._numpy_net = tuple(numpy_layers(net) for net in self._rollout_net)

    def _layers(self, w: dict[str, torch.Tensor], g: dict[str, torch.Tensor]
                ) -> tuple[list[tuple], list[tuple], torch.Tensor]:
        """Both MLPs as [(W, W.T, b, dW, db, activation module, its function)] per layer (all
        views of the flat vectors, so they stay current), and log_std."""
        ext = self.policy.mlp_extractor

        def net(seq: nn.Module, prefix: str, head: str) -> list[tuple]:
            mods = list(seq)
            names = [(f"{prefix}.{i}", mods[i + 1] if i + 1 < len(mods) else None)
                     for i, m in enumerate(mods) if isinstance(m, nn.Linear)] + [(head, None)]
            for _, act in names:
                if act is not None and type(act) not in _ACT_BACKWARD:
                    raise ValueError(f"FusedPPO: no backward for {type(act).__name__}")
            return [(w[f"{n}.weight"], w[f"{n}.weight"].t(), w[f"{n}.bias"], g[f"{n}.weight"],
                     g[f"{n}.bias"], act, activation_fn(act) if act is not None else None)
                    for n, act in names]

        return (net(ext.policy_net, "mlp_extractor.policy_net", "action_net"),
                net(ext.value_net, "mlp_extractor.value_net", "value_net"), w["log_std"])

    def _grad_views(self) -> dict[str, torch.Tensor]:
        parts = torch.split(self._grad, self._sizes)
        return {n: v.view(s) for n, v, s in zip(self._names, parts, self._shapes)}

    @staticmethod
    def _forward(x: torch.Tensor, net: list[tuple]) -> list[tuple]:
        """[(input, pre-activation, output)] per layer; the last output is the head's."""
        cache = []
        for _, Wt, b, _, _, _, fn in net:
            h = torch.addmm(b, x, Wt)
            a = fn(h) if fn is not None else h
            cache.append((x, h, a))
            x = a
        return cache

    @staticmethod
    def _backward(g: torch.Tensor, net: list[tuple], cache: list[tuple]) -> None:
        """Write d loss / d (W, b) of every layer into the flat gradient, from d loss / d out."""
        for k in range(len(net) - 1, -1, -1):
            W, _, _, gW, gb, act, _ = net[k]
            x, h, a = cache[k]
            if act is not None:
                g = _ACT_BACKWARD[type(act)](g, h, a, act)
            torch.mm(g.t(), x, out=gW)
            torch.sum(g, 0, out=gb)
            if k:
                g = torch.mm(g, W)

    def _gradient(self, obs: torch.Tensor, act: torch.Tensor, adv: torch.Tensor,
                  ret: torch.Tensor, old_lp: torch.Tensor, clip_range: float) -> torch.Tensor:
        """Fill the flat gradient for one minibatch (``adv`` already normalized as SB3 does per
        minibatch). -> [sum of min(surrogates), sum of squared value errors, sum of log_std],
        from which :meth:`train` forms SB3's three logged losses."""
        B = len(obs)
        with torch.no_grad():
            pi, vf = self._forward(obs, self._pi), self._forward(obs, self._vf)
            mean, value = pi[-1][2], vf[-1][2][:, 0]
            log_std = self._log_std
            ls = log_std.sum()
            inv_std = torch.exp(-log_std)
            z = (act - mean) * inv_std                      # standardized action (B, 2)
            zz = z * z
            # ratio = exp(log_prob - old_log_prob), log_prob = -|z|^2 / 2 - sum(log_std) - c
            ratio = torch.exp(zz.sum(1).mul_(-0.5).sub_(old_lp).sub_(ls + 2 * _LOG_SQRT_2PI))
            surr1 = adv * ratio
            surr2 = adv * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)
            # min(surr1, surr2) takes surr1's gradient where surr1 <= surr2; elsewhere the
            # ratio is clipped and the gradient is zero. Loss = -mean(min) + ...
            gl = torch.where(surr1 <= surr2, surr1, 0.0).mul_(-1.0 / B)[:, None]
            err = value - ret
            # d log_prob / d mean = z / std;  d log_prob / d log_std = z^2 - 1;  entropy: +1
            torch.sub((gl * (zz - 1)).sum(0), self.ent_coef, out=self._g_log_std)
            self._backward(gl * z * inv_std, self._pi, pi)
            self._backward((err * (2 * self.vf_coef / B))[:, None], self._vf, vf)
            return torch.stack([torch.minimum(surr1, surr2).sum(), err.dot(err), ls])

    def _clip_grad(self) -> None:
        g = self._grad
        total = torch.linalg.vector_norm(g)   # one norm over all parameters: same value
        g.mul_(torch.clamp(self.max_grad_norm / (total + 1e-6), max=1.0))

    def _adam(self, lr: float) -> None:
        self._t += 1
        torch._fused_adam_([self._flat.data], [self._grad], [self._m], [self._v], [],
                           [self._t], lr=lr, beta1=self._betas[0], beta2=self._betas[1],
                           weight_decay=0.0, eps=self._eps, amsgrad=False, maximize=False)

    def _minibatches(self, table: torch.Tensor) -> list[tuple[torch.Tensor, ...]]:
        """One epoch's minibatches as (obs, action, normalized advantage, return, old log-prob),
        in the order of ``RolloutBuffer.get``'s permutation: one gather per epoch, and the
        advantages normalized per minibatch (SB3's rule) for all minibatches at once."""
        order = torch.from_numpy(np.random.permutation(len(table)))
        cols = [table[order, a:b].contiguous() for a, b in _COLUMNS]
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
        with torch.no_grad():   # the policy is the truth (it may have been loaded or edited)
            self._flat.copy_(torch.cat([p.reshape(-1) for p in self.policy.parameters()]))
        self._update_learning_rate(self._opt)
        lr = self._opt.param_groups[0]["lr"]    # the schedule's value for this update
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        table = self._table()
        sums, sizes = [], []
        for _ in range(self.n_epochs):
            for mb in self._minibatches(table):
                sums.append(self._gradient(*mb, clip_range))
                sizes.append(len(mb[0]))
                self._clip_grad()
                self._adam(lr)
            self._n_updates += 1
        self._sync_policy()
        # SB3's per-minibatch losses: policy -mean(min surrogate), value MSE, entropy
        # -(sum log_std + 1 + log 2 pi) for a diagonal Gaussian
        S = torch.stack(sums).double()
        n = torch.tensor(sizes, dtype=torch.float64)
        parts = torch.stack([-S[:, 0] / n, S[:, 1] / n, -(S[:, 2] + 1 + math.log(2 * math.pi))],
                            1)
        pg, vf, ent = parts.mean(0).tolist()
        p_last = parts[-1]
        loss = float(p_last[0] + self.ent_coef * p_last[2] + self.vf_coef * p_last[1])
        self._log_update(pg, vf, ent, loss, clip_range)

    def _rollout_forward(self, obs: torch.Tensor, deterministic: bool = False
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """ActorCriticPolicy.forward, by the layer lists: same noise draw as LeanPPO's."""
        pi, vf = self._rollout_net
        log_std = self._params["log_std"]
        with torch.no_grad():
            x = obs.float().flatten(1)
            mean, values = mlp_forward(x, pi), mlp_forward(x, vf)
            if deterministic:
                noise = torch.zeros_like(mean)
                actions = mean
            else:
                noise = torch.empty(mean.shape, dtype=mean.dtype).normal_()
                actions = mean + noise * log_std.exp()
            # (actions - mean) / std is the noise itself
            log_prob = -0.5 * (noise * noise).sum(1) - (log_std.sum() + 2 * _LOG_SQRT_2PI)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    # ------------------------------------------------------------------------ the rollout
    def collect_rollouts(self, env: VecEnv, callback: BaseCallback,
                         rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """``OnPolicyAlgorithm.collect_rollouts`` with the per-step forward in numpy.

        Step for step what SB3 does: the same Gaussian noise from torch's generator, actions
        clipped to the action space, ``env.step``, the callback's ``on_step`` (it may stop
        training), SB3's episode-info buffer, the timeout bootstrap ``r += gamma V(s_T)`` and
        GAE. What goes is the per-step tensor round trip (obs to tensor, ``Module.__call__``,
        six small ``addmm`` and the Distribution-free heads at ~10 us of dispatch each, actions
        back to numpy) and ``RolloutBuffer.add``'s copies: the steps are kept in arrays and
        written into the buffer once. The two MLPs run as float32 numpy matmuls on views of the
        policy's own parameters, so they round differently from torch's kernels (the reason
        ``fused`` nodes have their own cache keys); ``tests/test_fastppo.py`` checks the forward
        against the policy's and the collected rollout against SB3's."""
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        pi, vf = self._numpy_net
        log_std = self._params["log_std"].detach().numpy()
        std = np.exp(log_std)
        lp_const = np.float32(log_std.sum() + 2 * _LOG_SQRT_2PI)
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
            mean, values = numpy_mlp(x, pi), numpy_mlp(x, vf)[:, 0]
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
                    rewards[idx] += self.gamma * numpy_mlp(term.reshape(1, -1), vf)[0, 0]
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
        last = numpy_mlp(np.asarray(new_obs, dtype=np.float32).reshape(n_envs, -1), vf)
        rb.compute_returns_and_advantage(last_values=torch.from_numpy(last), dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["_grad", "_m", "_v", "_t", "_betas",
                                                  "_eps", "_pi", "_vf", "_log_std",
                                                  "_rollout_net", "_g_log_std", "_numpy_net"]


def flat_state(model: Any) -> torch.Tensor:
    """All policy parameters of an SB3 model in one vector (for comparisons)."""
    return torch.cat([p.detach().reshape(-1) for p in model.policy.parameters()])
