"""LeanPPO's update equals SB3's PPO.train from the same state (two paths, one result)."""

import numpy as np
import pytest
import torch

from lyapgraph.envs import NodeVecEnv
from lyapgraph.fastppo import LeanPPO, flat_state
from lyapgraph.ppo import ACTIVATIONS


def make(cls, tiny, max_grad_norm):
    from stable_baselines3.common.vec_env import VecMonitor
    env = VecMonitor(NodeVecEnv(np.array([0.5, -0.5]), tiny.system, tiny.node.env, 2))
    return cls("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=3, learning_rate=3e-4,
               max_grad_norm=max_grad_norm, seed=5, device="cpu", verbose=0,
               policy_kwargs=dict(net_arch=dict(pi=[16, 8], vf=[16, 8]),
                                  activation_fn=ACTIVATIONS["leaky_relu"]))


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


def test_lean_model_saves_and_loads_as_plain_ppo(tiny, tmp_path):
    from stable_baselines3 import PPO
    model = make(LeanPPO, tiny, 0.5)
    model.learn(64 * 2)
    model.save(tmp_path / "p.zip")
    back = PPO.load(tmp_path / "p.zip", device="cpu")
    torch.testing.assert_close(flat_state(back), flat_state(model), atol=0, rtol=0)
