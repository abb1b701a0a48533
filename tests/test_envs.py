import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check
from stable_baselines3.common.env_checker import check_env as sb3_check
from stable_baselines3.common.vec_env import DummyVecEnv

from lyapgraph.node.envs import NodeEnv, NodeVecEnv


def test_env_passes_checkers(tiny):
    env = NodeEnv([1.0, -2.0], tiny.system, tiny.node.env)
    gym_check(env, skip_render_check=True)
    sb3_check(NodeEnv([1.0, -2.0], tiny.system, tiny.node.env), warn=True)


@pytest.mark.parametrize("seed", [0, 7])
def test_vec_env_equals_dummy_vec_env(tiny, seed):
    target, n = [2.0, 3.0], 4
    ref = DummyVecEnv([lambda: NodeEnv(target, tiny.system, tiny.node.env) for _ in range(n)])
    vec = NodeVecEnv(target, tiny.system, tiny.node.env, n)
    ref.seed(seed)
    vec.seed(seed)
    np.testing.assert_array_equal(ref.reset(), vec.reset())
    rng = np.random.default_rng(seed)
    resets = 0
    for _ in range(int(2.5 * tiny.node.env.episode_steps)):   # crosses two auto-resets
        a = rng.uniform(-1.5, 1.5, (n, 2)).astype(np.float32)
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = vec.step(a)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-6)
        np.testing.assert_allclose(r1, r2, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(d1, d2)
        for a_info, b_info in zip(i1, i2):
            assert a_info["TimeLimit.truncated"] == b_info["TimeLimit.truncated"]
            if "terminal_observation" in a_info:
                resets += 1
                np.testing.assert_allclose(a_info["terminal_observation"],
                                           b_info["terminal_observation"], atol=1e-6)
    assert resets == 2 * n


def test_reward_is_the_papers(tiny):
    env = NodeEnv([0.0, 0.0], tiny.system, tiny.node.env)
    env.reset(seed=0)
    env.x = np.array([1.0, 2.0])
    _, r, *_ = env.step(np.array([1.0, -0.5], dtype=np.float32))   # u = (0.5, -0.25)
    assert np.isclose(r, -0.01 * 5.0 - 0.01 * (0.25 + 0.0625))
