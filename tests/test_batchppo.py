"""The batched trainer: its hand-written gradient equals autograd's on SB3's loss for every
member, a member's training is bit for bit the same alone or inside any stack (members that
stop early leave it), and the result is a plain SB3 policy."""

import dataclasses

import numpy as np
import pytest
import torch

from lyapgraph.node import batchppo, fastppo
from lyapgraph.node.cache import packs
from test_fastppo import autograd_loss


def tiny_ppo(tiny, **kw):
    base = dict(update="batched", total_timesteps=6 * 2048, n_steps=256, n_epochs=2,
                early_stop=True, patience=2, rel_tol=0.02, min_timesteps=0, eval_starts=8)
    return dataclasses.replace(tiny.node.ppo, **{**base, **kw})


def member_grads(stack, k, model):
    """Member k's gradient in ``model.policy.parameters()`` order."""
    pi, vf = fastppo.linears(model)
    by_param = {id(model.policy.log_std): stack.grads[0][k, :stack.d]}
    for layer in range(len(stack.W)):
        gW, gb = stack.grads[1 + 2 * layer], stack.grads[2 + 2 * layer]
        for j, m in enumerate((pi[layer], vf[layer])):
            by_param[id(m.weight)] = gW[2 * k + j, :, :m.out_features].t()
            by_param[id(m.bias)] = gb[2 * k + j, 0, :m.out_features]
    return [by_param[id(p)] for p in model.policy.parameters()]


@pytest.mark.parametrize("activation", ["leaky_relu", "relu", "tanh"])
@pytest.mark.parametrize("clip_range", [0.2, 0.02])   # 0.02: most ratios are clipped
def test_batched_gradient_equals_autograd(tiny, activation, clip_range):
    cfg = tiny_ppo(tiny, activation=activation, pi_arch=(16, 8), vf_arch=(16, 8),
                   ent_coef=0.01)
    g = torch.Generator().manual_seed(3)
    models = [batchppo.member_model((0.5 * k, -0.5), tiny.system, tiny.node.env, cfg, 5 + k)
              for k in range(3)]
    for m in models:                      # away from the initial weights (log_std = 0 etc.)
        with torch.no_grad():
            for p in m.policy.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=g))
    stack = fastppo.Stack(models)
    K, B = len(models), 64
    mb = torch.cat([torch.rand(K, B, 2, generator=g) * 2 - 1, torch.randn(K, B, 2, generator=g),
                    torch.randn(K, B, 1, generator=g), torch.randn(K, B, 1, generator=g),
                    torch.randn(K, B, 1, generator=g) - 1.5], dim=2)
    adv = mb[..., 4]
    adv_n = (adv - adv.mean(1, keepdim=True)) / (adv.std(1, keepdim=True) + 1e-8)
    fastppo.gradient(stack, mb[..., 0:2].contiguous(), mb[..., 2:4].contiguous(), adv_n,
                      mb[..., 5].contiguous(), mb[..., 6].contiguous(), clip_range,
                      cfg.vf_coef, cfg.ent_coef)
    for k, model in enumerate(models):
        model.ent_coef = cfg.ent_coef
        ref = autograd_loss(model, mb[k], clip_range)
        expected = torch.autograd.grad(ref, list(model.policy.parameters()))
        got = member_grads(stack, k, model)
        assert max(float(e.abs().max()) for e in expected) > 1e-2
        for a, b in zip(got, expected):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    # the heads' and log_std's padding has no gradient, so Adam never moves it off zero
    assert not stack.grads[0][:, stack.d:].any()
    assert not stack.grads[-2][1::2, :, 1:].any() and not stack.grads[-2][0::2, :, 2:].any()


def flat(model):
    return torch.cat([p.detach().reshape(-1) for p in model.policy.parameters()])


def test_member_is_the_same_alone_and_in_any_stack(tiny):
    torch.set_num_threads(1)
    cfg = tiny_ppo(tiny)
    env, sys = tiny.node.env, tiny.system
    A = ((2.0, 0.0), 13)       # trains 4 rollouts; the others stop after 2
    others = [((-1.0, 1.5), 12), ((0.5, -0.5), 11), ((0.0, -2.0), 14)]
    alone = batchppo.train_policies([A[0]], [A[1]], sys, env, cfg)
    members = [others[0], A, others[1], others[2]]
    stacked = batchppo.train_policies([m[0] for m in members], [m[1] for m in members],
                                      sys, env, cfg)
    start = flat(batchppo.member_model(A[0], sys, env, cfg, A[1]))
    assert (flat(alone[0][0]) - start).abs().max() > 1e-3       # training moved the policy
    torch.testing.assert_close(flat(stacked[0][1]), flat(alone[0][0]), atol=0, rtol=0)
    a, b = alone[1][0], stacked[1][1]
    for f in ("timesteps", "episode_reward", "eval_timesteps", "eval_reward"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.stopped_early == b.stopped_early
    # the stack shrank under A: the others stopped while A trained on
    assert stacked[2] == [len(c.timesteps) for c in stacked[1]]
    assert max(stacked[2][k] for k in (0, 2, 3)) < stacked[2][1]


def test_batched_policy_saves_as_plain_ppo(tiny, tmp_path):
    from stable_baselines3 import PPO
    cfg = tiny_ppo(tiny, total_timesteps=2048, early_stop=False)
    (model,), _, _ = batchppo.train_policies([(0.5, -0.5)], [3], tiny.system, tiny.node.env,
                                             cfg)
    model.save(tmp_path / "p.zip")
    back = PPO.load(tmp_path / "p.zip", device="cpu")
    torch.testing.assert_close(flat(back), flat(model), atol=0, rtol=0)


@pytest.mark.parametrize("n, workers, stack, sizes", [
    (0, 2, 8, []), (1, 2, 8, [1]), (5, 2, 8, [2, 3]), (16, 2, 8, [8, 8]), (17, 2, 8, [6, 5, 6]),
    (3, 8, 8, [1, 1, 1]), (7, 1, 3, [2, 3, 2])])
def test_packs_fill_the_workers_within_the_stack(n, workers, stack, sizes):
    got = packs(list(range(n)), workers, stack)
    assert [len(p) for p in got] == sizes
    assert [x for p in got for x in p] == list(range(n))
