"""Test oracle: SB3's PPO update on one flat parameter vector, bit for bit ``PPO.train``.

:class:`LeanPPO` overrides ``train`` and the policy's per-step forward and computes exactly
what SB3 computes:

- the rollout buffer is flattened into one tensor once per update, and every epoch draws its
  minibatch order with the same ``np.random.permutation`` call as ``RolloutBuffer.get``;
- the diagonal Gaussian's log-probability and entropy are written out with the exact
  expressions of ``torch.distributions.Normal`` (SB3's ``DiagGaussianDistribution``);
- the clipped surrogate, the value MSE, the entropy bonus and their weights are SB3's;
- all parameters live in one flat vector, so Adam (same betas, ``eps=1e-5``, same learning
  rate schedule) and the global gradient-norm clip are a handful of tensor ops per minibatch.
  The norm is taken per parameter and then over those norms, as ``clip_grad_norm_`` does;
- rollouts call a forward without the ``Distribution`` objects that draws the same noise.

It lives with the tests: ``test_fastppo.py`` checks it against ``PPO.train`` bit for bit, and
then uses it as the reference that :class:`lyapgraph.node.fastppo.FusedPPO` must track.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from stable_baselines3 import PPO
from torch import nn
from torch.nn import functional as F

from lyapgraph.node.fastppo import LOG_SQRT_2PI, columns, log_update, rollout_table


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
                - LOG_SQRT_2PI).sum(dim=1)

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
                                      else mb[:, a:b].contiguous() for a, b in columns(
                                          self.observation_space.shape[0],
                                          self.action_space.shape[0]))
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
        table = rollout_table(self)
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
        log_update(self, pg, vf, ent, float(loss.detach()), clip_range)

    def _excluded_save_params(self) -> list[str]:
        # The flat copy and its optimizer are rebuilt from the policy on load.
        return super()._excluded_save_params() + ["_flat", "_opt", "_names", "_shapes",
                                                  "_sizes", "_params"]


def flat_state(model) -> torch.Tensor:
    """All policy parameters of an SB3 model in one vector (for comparisons)."""
    return torch.cat([p.detach().reshape(-1) for p in model.policy.parameters()])
