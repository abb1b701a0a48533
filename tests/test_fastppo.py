"""The test oracle LeanPPO's update equals SB3's PPO.train from the same state, bit for bit;
FusedPPO's hand-written gradient equals autograd's on SB3's own loss, and its training tracks
LeanPPO's."""

import numpy as np
import pytest
import torch

from lyapgraph.node.envs import NodeVecEnv
from lyapgraph.node import fastppo
from lyapgraph.node.fastppo import FusedPPO
from lyapgraph.node.nets import ACTIVATIONS, linear_layers, mlp_forward, numpy_layers, numpy_mlp
from oracles.leanppo import LeanPPO, flat_state


def make(cls, tiny, max_grad_norm, activation="leaky_relu", n_steps=64, n_envs=2,
         batch_size=32, **kw):
    from stable_baselines3.common.vec_env import VecMonitor
    env = VecMonitor(NodeVecEnv(np.array([0.5, -0.5]), tiny.system, tiny.node.env, n_envs))
    return cls("MlpPolicy", env, n_steps=n_steps, batch_size=batch_size, n_epochs=3,
               learning_rate=3e-4, max_grad_norm=max_grad_norm, seed=5, device="cpu", verbose=0,
               **kw,
               policy_kwargs=dict(net_arch=dict(pi=[16, 8], vf=[16, 8]),
                                  activation_fn=ACTIVATIONS[activation]))


@pytest.mark.parametrize("max_grad_norm", [0.5, 0.01])   # 0.01: the clip is active
def test_lean_update_equals_sb3(tiny, max_grad_norm):
    from stable_baselines3 import PPO
    torch.set_num_threads(1)
    start, end = [], []
    for cls in (PPO, LeanPPO):
        model = make(cls, tiny, max_grad_norm)
        start.append(flat_state(model))
        model.set_random_seed(5)
        model.learn(3 * 64 * 2)          # three collect + update rounds
        end.append(flat_state(model))
    torch.testing.assert_close(start[1], start[0], atol=0, rtol=0)
    assert (end[0] - start[0]).abs().max() > 1e-3      # the updates did move the policy
    torch.testing.assert_close(end[1], end[0], atol=0, rtol=0)   # bit for bit


@pytest.mark.parametrize("cls", [LeanPPO, FusedPPO])
def test_model_saves_and_loads_as_plain_ppo(tiny, tmp_path, cls):
    from stable_baselines3 import PPO
    model = make(cls, tiny, 0.5)
    model.learn(64 * 2)
    model.save(tmp_path / "p.zip")
    back = PPO.load(tmp_path / "p.zip", device="cpu")
    torch.testing.assert_close(flat_state(back), flat_state(model), atol=0, rtol=0)


def autograd_loss(model, mb, clip_range):
    """The minibatch loss as SB3's PPO.train writes it, on the policy's own parameters."""
    obs, act, adv, ret, old_lp = (mb[:, 0:2], mb[:, 2:4], mb[:, 4], mb[:, 5], mb[:, 6])
    values, log_prob, entropy = model.policy.evaluate_actions(obs.contiguous(), act.contiguous())
    values = values.flatten()
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    ratio = torch.exp(log_prob - old_lp)
    pl = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)).mean()
    vl = torch.nn.functional.mse_loss(ret, values)
    return pl + model.ent_coef * (-entropy.mean()) + model.vf_coef * vl


@pytest.mark.parametrize("activation", ["leaky_relu", "relu", "tanh"])
@pytest.mark.parametrize("clip_range", [0.2, 0.02])   # 0.02: most ratios are clipped
def test_fused_gradient_equals_autograd(tiny, activation, clip_range):
    """FusedPPO's update is the stack's of one member: its gradient, read back per policy
    parameter, is autograd's on SB3's loss, and the losses it logs are SB3's."""
    model = make(FusedPPO, tiny, 0.5, activation)
    model.ent_coef = 0.01                              # the entropy term has a gradient too
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g))
    model._load_policy()
    B = 64
    mb = torch.cat([torch.rand(B, 2, generator=g) * 2 - 1, torch.randn(B, 2, generator=g),
                    torch.randn(B, 1, generator=g), torch.randn(B, 1, generator=g),
                    torch.randn(B, 1, generator=g) - 1.5], dim=1)
    adv = mb[:, 4]
    sums = fastppo.gradient(model._stack, mb[None, :, 0:2].contiguous(),
                            mb[None, :, 2:4].contiguous(),
                            ((adv - adv.mean()) / (adv.std() + 1e-8))[None],
                            mb[None, :, 5].contiguous(), mb[None, :, 6].contiguous(),
                            clip_range, model.vf_coef, model.ent_coef, sums=True)[0].tolist()
    ref = autograd_loss(model, mb, clip_range)
    expected = torch.cat([e.reshape(-1) for e in
                          torch.autograd.grad(ref, list(model.policy.parameters()))])
    entropy_loss = -(sums[2] + 1 + np.log(2 * np.pi))
    loss = -sums[0] / B + model.ent_coef * entropy_loss + model.vf_coef * sums[1] / B
    torch.testing.assert_close(torch.tensor(loss, dtype=torch.float32), ref.detach(),
                               rtol=1e-6, atol=1e-6)
    assert expected.abs().max() > 1e-2
    got = torch.cat([g.reshape(-1) for g in model.policy_gradient()])
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
    # the heads' and log_std's padding has no gradient, so Adam never moves it off zero
    grads = model._stack.grads
    assert not grads[0][:, 2:].any()
    assert not grads[-2][1, :, 1:].any() and not grads[-1][1, 0, 1:].any()
    assert not grads[-2][0, :, 2:].any() and not grads[-1][0, 0, 2:].any()


@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size")   # on purpose
@pytest.mark.parametrize("setup", [
    {},
    # 3 envs x 64 steps = 192 = 4 x 47 + 4: a short last minibatch; the clip active; entropy
    {"n_envs": 3, "batch_size": 47, "max_grad_norm": 0.01, "ent_coef": 0.01},
    {"batch_size": 127, "normalize_advantage": False},   # a last minibatch of one
], ids=["paper-like", "ragged-clipped-entropy", "no-normalization"])
def test_fused_training_tracks_lean_and_is_deterministic(tiny, setup):
    torch.set_num_threads(1)
    setup = dict(setup)
    max_grad_norm = setup.pop("max_grad_norm", 0.5)
    n_envs = setup.get("n_envs", 2)
    runs = {}
    for name, cls in (("lean", LeanPPO), ("fused", FusedPPO), ("fused again", FusedPPO)):
        model = make(cls, tiny, max_grad_norm, **setup)
        start = flat_state(model)
        model.set_random_seed(5)
        model.learn(3 * 64 * n_envs)
        runs[name] = flat_state(model)
    assert (runs["lean"] - start).abs().max() > 1e-3
    # the same updates up to float32 rounding: far closer than the distance travelled
    assert (runs["fused"] - runs["lean"]).abs().max() < 1e-4
    torch.testing.assert_close(runs["fused again"], runs["fused"], atol=0, rtol=0)
    W, b = model._stack.W[-1], model._stack.b[-1]   # the heads' padding stayed exactly zero
    assert not W[1, :, 1:].any() and not b[1, 0, 1:].any()
    assert not W[0, :, 2:].any() and not b[0, 0, 2:].any()



@pytest.mark.parametrize("activation", ["leaky_relu", "relu", "tanh"])
def test_numpy_forward_equals_torch(activation):
    torch.manual_seed(0)
    seq = torch.nn.Sequential(torch.nn.Linear(2, 16), ACTIVATIONS[activation](),
                              torch.nn.Linear(16, 8), ACTIVATIONS[activation](),
                              torch.nn.Linear(8, 2))
    x = torch.randn(300, 2) * 3
    layers = linear_layers(seq)
    views = numpy_layers(layers)
    for _ in range(2):       # the views follow in-place updates of the parameters
        out = numpy_mlp(x.numpy(), views)
        assert out.dtype == np.float32
        torch.testing.assert_close(torch.from_numpy(out), mlp_forward(x, layers).detach(),
                                   rtol=1e-5, atol=1e-6)
        with torch.no_grad():
            for p in seq.parameters():
                p.mul_(1.5)


def test_fused_rollout_collects_what_sb3_collects(tiny):
    """Same start, same seed: FusedPPO's numpy collect fills the buffer as SB3's does (one
    timeout bootstrap included: 200-step episodes, 256 steps), up to float32 rounding."""
    from stable_baselines3 import PPO
    bufs = []
    for cls in (PPO, FusedPPO):
        model = make(cls, tiny, 0.5, n_steps=256)
        g = torch.Generator().manual_seed(1)   # a policy away from its init: std != 1
        with torch.no_grad():
            for p in model.policy.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=g))
            model.policy.log_std.copy_(torch.tensor([-0.5, 0.3]))
        model.set_random_seed(5)
        _, callback = model._setup_learn(256 * 2, None)
        assert model.collect_rollouts(model.env, callback, model.rollout_buffer, 256)
        bufs.append(model.rollout_buffer)
        assert model.num_timesteps == 512
    sb3, fused = bufs
    assert fused.full and fused.pos == 256
    for k in ("observations", "actions", "rewards", "episode_starts", "values", "log_probs",
              "advantages", "returns"):
        np.testing.assert_allclose(getattr(fused, k), getattr(sb3, k), rtol=1e-4, atol=1e-5,
                                   err_msg=k)
    assert sb3.episode_starts[200].all() and not sb3.episode_starts[1:200].any()
