"""A state of three coordinates and a control of one: the env, the three PPO paths, a whole
node synthesis, the node cache, the planner and execution run on a stand-in linear system
x' = A x + B sat(u) defined here (not registered), and the batched trainer is deterministic
for its seeds and independent of its stack there too."""

import dataclasses

import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from lyapgraph.core.params import Query, Scenario
from lyapgraph.node import batchppo
from lyapgraph.node.cache import load_node, node_key, save_node
from lyapgraph.node.envs import NodeEnv, NodeVecEnv
from lyapgraph.node.synthesis import synthesize_nodes, train_policies
from lyapgraph.planning.execute import simulate
from lyapgraph.planning.planner import grow, plan
from lyapgraph.planning.sweep import CappedNode
from linear_system import LinearPlant

A = np.array([[-1.0, 1.0, 0.0], [0.0, -1.0, 1.0], [0.0, 0.0, -1.0]])
B = np.array([[0.0], [0.0], [1.0]])


def Chain() -> LinearPlant:
    """x' = A x + B sat(u): three stable first-order lags in a chain driven by one input.
    A constant u holds x = (u, u, u) still, so the rest set is that segment of the diagonal."""
    return LinearPlant(A=tuple(map(tuple, A)), B=tuple(map(tuple, B)), u_max=1.0, bound=2.0,
                       dt=0.05)


SYS = Chain()


def nd_params(tiny, update, **ppo):
    base = dict(update=update, total_timesteps=3 * 2 * 64, n_envs=2, n_steps=64,
                batch_size=64, n_epochs=2, pi_arch=(16, 8), vf_arch=(16, 8), stack=3,
                early_stop=True, patience=1, rel_tol=0.5, min_timesteps=0, eval_starts=4)
    return dataclasses.replace(
        tiny.node, ppo=dataclasses.replace(tiny.node.ppo, **{**base, **ppo}),
        lyapunov=dataclasses.replace(tiny.node.lyapunov, epochs=3, n_samples=96),
        roa=dataclasses.replace(tiny.node.roa, n_check=64, d_eta=0.25),
        equilibrium=dataclasses.replace(tiny.node.equilibrium, settle_steps=200,
                                        aim_iterations=2))


def test_system_protocol_sizes():
    assert (SYS.state_dim, SYS.control_dim) == (3, 1)
    x = np.array([[0.3, 0.3, 0.3], [0.3, 0.0, 0.3]])
    u = SYS.rest_control(x)
    np.testing.assert_allclose(SYS.dynamics(x[:1], u[:1]), 0.0, atol=1e-12)
    assert np.isnan(u[1, 0]) and SYS.coverage_grid(5).shape == (5, 3)


@pytest.mark.parametrize("seed", [0, 7])
def test_vec_env_equals_dummy_vec_env_with_a_narrow_control(tiny, seed):
    target, n = [0.5, 0.5, 0.5], 3
    env = dataclasses.replace(tiny.node.env, episode_steps=40)
    ref = DummyVecEnv([lambda: NodeEnv(target, SYS, env) for _ in range(n)])
    vec = NodeVecEnv(target, SYS, env, n)
    assert vec.observation_space.shape == (3,) and vec.action_space.shape == (1,)
    ref.seed(seed)
    vec.seed(seed)
    np.testing.assert_array_equal(ref.reset(), vec.reset())
    rng = np.random.default_rng(seed)
    resets = 0
    for _ in range(100):                       # crosses two auto-resets
        a = rng.uniform(-1.5, 1.5, (n, 1)).astype(np.float32)
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = vec.step(a)
        assert o2.shape == (n, 3)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-6)
        np.testing.assert_allclose(r1, r2, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(d1, d2)
        resets += sum("terminal_observation" in i for i in i1)
    assert resets == 2 * n


def flat(model):
    return torch.cat([p.detach().reshape(-1) for p in model.policy.parameters()])


@pytest.mark.parametrize("update", ["sb3", "fused", "batched"])
def test_every_ppo_path_trains_a_narrow_control(tiny, update):
    torch.set_num_threads(1)
    cfg = nd_params(tiny, update, early_stop=False)
    targets = [(0.5, 0.5, 0.5), (-0.3, -0.3, -0.3)]
    start = [flat(batchppo.member_model(t, SYS, cfg.env, cfg.ppo, s))
             for t, s in zip(targets, (3, 4))]
    trained = train_policies(targets, [3, 4], SYS, cfg.env, cfg.ppo)
    for t, s0 in zip(trained, start):
        assert t.model.action_space.shape == (1,)
        assert (flat(t.model) - s0).abs().max() > 1e-4      # training moved the policy
        assert len(t.curve.timesteps) == 3 and len(t.curve.eval_reward) == 3
        u = t.policy(np.zeros((5, 3)))
        assert u.shape == (5, 1) and np.all(np.abs(u) <= SYS.u_max)


def test_batched_is_deterministic_and_a_member_is_the_same_in_any_stack(tiny):
    torch.set_num_threads(1)
    cfg = nd_params(tiny, "batched", total_timesteps=5 * 2 * 64).ppo
    A_ = ((0.5, 0.5, 0.5), 13)
    others = [((-0.3, -0.3, -0.3), 12), ((0.9, 0.9, 0.9), 11)]
    alone = batchppo.train_policies([A_[0]], [A_[1]], SYS, tiny.node.env, cfg)
    again = batchppo.train_policies([A_[0]], [A_[1]], SYS, tiny.node.env, cfg)
    members = [others[0], A_, others[1]]
    stacked = batchppo.train_policies([m[0] for m in members], [m[1] for m in members], SYS,
                                      tiny.node.env, cfg)
    torch.testing.assert_close(flat(again[0][0]), flat(alone[0][0]), atol=0, rtol=0)
    torch.testing.assert_close(flat(stacked[0][1]), flat(alone[0][0]), atol=0, rtol=0)
    for f in ("timesteps", "episode_reward", "eval_timesteps", "eval_reward"):
        np.testing.assert_array_equal(getattr(alone[1][0], f), getattr(stacked[1][1], f))
    # the saturation stop ended some members before the budget (patience 1, rel_tol 0.5)
    assert min(stacked[2]) < 5 and stacked[2] == [len(c.timesteps) for c in stacked[1]]


def test_a_node_synthesizes_is_cached_and_executes_in_three_dimensions(tiny, tmp_path):
    torch.set_num_threads(1)
    cfg = nd_params(tiny, "batched")
    center = (0.4, 0.4, 0.4)
    ((node, model),) = synthesize_nodes([center], SYS, cfg, [21])
    assert node.equilibrium.shape == node.aim_shift.shape == (3,)
    assert node.lyapunov(torch.zeros(4, 3)).shape == (4,)
    save_node(node, model, tmp_path / "n")
    back = load_node(tmp_path / "n", SYS, cfg)
    np.testing.assert_array_equal(back.equilibrium, node.equilibrium)
    np.testing.assert_array_equal(back.aim_shift, node.aim_shift)
    x = np.random.default_rng(0).uniform(-1, 1, (8, 3))
    np.testing.assert_array_equal(back.controller(x), node.controller(x))
    assert node_key(center, SYS, cfg, 21) != node_key((0.4, 0.4, 0.5), SYS, cfg, 21)
    start = node.equilibrium + np.array([0.05, -0.05, 0.02])
    traj = simulate([0], [node], start, node.equilibrium, SYS, tiny.execution)
    assert traj.x.shape[1] == 3 and traj.u.shape == (len(traj.x), 1)


def test_the_planner_covers_a_line_of_rest_points(tiny):
    """A graph over the rest segment (capped stand-in nodes): its coverage grid lies on the
    diagonal, the candidates are drawn there, and a query along it plans."""
    planner = dataclasses.replace(tiny.planner, rho=0.6, max_nodes=40, coverage_grid=9,
                                  round_stall=50, stall_samples=500)
    sc = Scenario(name="line", kind="graph", seed=0, obstacles=(),
                  queries=(Query(goal=(0.8, 0.8, 0.8), starts=((-0.8, -0.8, -0.8),)),))
    synth = lambda cs: [CappedNode.at(c, 1.0) for c in cs]   # noqa: E731
    g = grow(sc, SYS, "ball", planner, synth, np.random.default_rng(3))
    assert g.info["coverage"] == 1.0 and g.equilibria.shape[1] == 3
    assert np.allclose(g.centers, g.centers[:, :1])           # every center on the diagonal
    path = plan(g, (-0.8, -0.8, -0.8), (0.8, 0.8, 0.8))
    assert path[-1] == g.goals[(0.8, 0.8, 0.8)] and len(path) >= 3
