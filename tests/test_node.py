"""Node synthesis on the smoke budget: determinism, the folder round trip, the controller."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from lyapgraph.node.synthesis import node_seed, synthesize_node
from lyapgraph.node.ppo import PolicyController, actor_from_model
from lyapgraph.node.cache import load_node, node_key, save_node
from lyapgraph.core.store import StoreError


@pytest.fixture(scope="module")
def synthesized(tiny):
    return synthesize_node([1.0, 1.0], tiny.system, tiny.node, seed=5)


def test_node_is_deterministic_for_a_seed(tiny, synthesized):
    node, _ = synthesized
    again, _ = synthesize_node([1.0, 1.0], tiny.system, tiny.node, seed=5)
    np.testing.assert_array_equal(node.equilibrium, again.equilibrium)
    assert node.radius == again.radius
    np.testing.assert_array_equal(node.curve.episode_reward, again.curve.episode_reward)
    np.testing.assert_array_equal(node.lyapunov_loss, again.lyapunov_loss)


def test_node_fields_are_consistent(tiny, synthesized):
    node, model = synthesized
    assert 0.0 <= node.radius <= tiny.node.roa.eta_ub
    assert node.sublevel_radius <= node.radius + 1e-12
    assert node.accepted == (node.radius > tiny.node.roa.eta_lb)
    assert len(node.lyapunov_loss) == tiny.node.lyapunov.epochs
    assert node.curve.timesteps[-1] == tiny.node.ppo.total_timesteps
    # the equilibrium is a rest point of the closed loop
    x = node.equilibrium[None]
    v = (tiny.system.step(x, node.controller(x)) - x) / tiny.system.dt
    assert np.linalg.norm(v) == pytest.approx(node.rest_speed, abs=1e-9)


def test_controller_equals_sb3_predict(tiny, synthesized):
    node, model = synthesized
    x = np.random.default_rng(0).uniform(-5, 5, (64, 2))
    a, _ = model.predict(tiny.system.normalize(x).astype(np.float32),
                         deterministic=True)
    np.testing.assert_allclose(node.controller(x), tiny.system.u_max * np.clip(a, -1, 1),
                               atol=1e-6)


def test_folder_round_trip(tmp_path, tiny, synthesized):
    node, model = synthesized
    save_node(node, model, tmp_path / "n")
    back = load_node(tmp_path / "n", tiny.system, tiny.node)
    x = np.random.default_rng(1).uniform(-3, 3, (32, 2))
    np.testing.assert_array_equal(back.controller(x), node.controller(x))
    xt = torch.as_tensor(x, dtype=torch.float32)
    torch.testing.assert_close(back.lyapunov(xt), node.lyapunov(xt))
    assert back.radius == node.radius and back.seed == node.seed
    # the SB3 zip loads with PPO.load and acts the same
    loaded = PPO.load(tmp_path / "n" / "policy.zip", device="cpu")
    ctrl = PolicyController(actor_from_model(loaded, tiny.node.ppo.pi_arch,
                                             tiny.node.ppo.activation), tiny.system)
    np.testing.assert_allclose(ctrl(x), node.controller(x), atol=1e-7)
    # the state dicts are plain tensors
    torch.load(tmp_path / "n" / "actor.pt", weights_only=True)
    torch.load(tmp_path / "n" / "lyapunov.pt", weights_only=True)


@pytest.mark.parametrize("damage", ["json", "actor", "missing"])
def test_malformed_node_folder_is_a_clear_error(tmp_path, tiny, synthesized, damage):
    node, model = synthesized
    save_node(node, None, tmp_path / "n")
    if damage == "json":
        (tmp_path / "n" / "node.json").write_text("{not json")
    elif damage == "actor":
        (tmp_path / "n" / "actor.pt").write_bytes(b"garbage")
    else:
        (tmp_path / "n" / "lyapunov.pt").unlink()
    with pytest.raises(StoreError, match=str(tmp_path / "n")):
        load_node(tmp_path / "n", tiny.system, tiny.node)


def test_node_key_and_seed_depend_on_inputs(tiny):
    assert node_seed([1.0, 2.0], 0) == node_seed([1.0, 2.0], 0) != node_seed([1.0, 2.0], 1)
    k = node_key([1.0, 2.0], tiny.system, tiny.node, 3)
    assert k == node_key([1.0, 2.0], tiny.system, tiny.node, 3)
    assert k != node_key([1.0, 2.0000001], tiny.system, tiny.node, 3)
    assert k != node_key([1.0, 2.0], tiny.system, tiny.node, 4)


def test_node_key_keys_the_fused_update_apart(tiny):
    import dataclasses

    def key(update):
        cfg = dataclasses.replace(tiny.node, ppo=dataclasses.replace(tiny.node.ppo, update=update))
        return node_key([1.0, 2.0], tiny.system, cfg, 3)
    # sb3's update is the one the key always meant; fused rounds differently and keys its own
    assert key("fused") != key("sb3")
    k = key("sb3")
    cfg = dataclasses.replace(tiny.node, ppo=dataclasses.replace(tiny.node.ppo, n_epochs=7))
    assert node_key([1.0, 2.0], tiny.system, cfg, 3) != k


class _Payload:
    """Unpickling this runs code: it is what weights_only=True must refuse."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        import pathlib
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def test_a_model_file_that_would_run_code_is_refused(tmp_path, tiny, synthesized):
    node, _ = synthesized
    save_node(node, None, tmp_path / "n")
    marker = tmp_path / "pwned"
    torch.save({"0.weight": _Payload(marker)}, tmp_path / "n" / "actor.pt")
    with pytest.raises(StoreError, match="refused"):
        load_node(tmp_path / "n", tiny.system, tiny.node)
    assert not marker.exists()


# ---- the re-aim (node.equilibrium.aim_*): a goal node rests where it was asked

def _linear_policy(sys, gain, at):
    """mu(x / bound) = -gain (x - at) / u_max as one Linear layer: a policy-shaped controller
    whose rest point sits off ``at`` by the drift (u must cancel f there)."""
    lin = torch.nn.Linear(2, 2)
    with torch.no_grad():
        lin.weight.copy_(torch.eye(2) * (-gain * sys.bound / sys.u_max))
        lin.bias.copy_(torch.as_tensor(gain * np.asarray(at) / sys.u_max, dtype=torch.float32))
    return PolicyController(torch.nn.Sequential(lin), sys)


def test_shifted_controller_is_the_input_shift(tiny):
    torch.manual_seed(0)
    from lyapgraph.node.nets import make_actor
    pc = PolicyController(make_actor(2, [16, 8], "leaky_relu", 2), tiny.system)
    s = np.array([0.031, -0.047])
    x = np.random.default_rng(0).uniform(-5, 5, (200, 2))
    np.testing.assert_allclose(pc.shifted(s)(x), pc(x + s), atol=1e-5)
    assert not np.allclose(pc.shifted(s)(x), pc(x), atol=1e-4)      # the shift is visible


def test_aim_policy_brings_the_rest_point_onto_the_target(tiny):
    from lyapgraph.node.synthesis import aim_policy, find_equilibrium
    import dataclasses
    sys = tiny.system
    target = np.array([-2.0, 1.5])
    pc = _linear_policy(sys, 0.8, target)
    cfg = dataclasses.replace(tiny.node.equilibrium, settle_steps=4000, aim_tol=1e-4,
                              aim_iterations=8)
    eq0, _ = find_equilibrium(pc, target, sys, cfg.settle_steps)
    assert np.linalg.norm(eq0 - target) > 0.02            # the drift moves the rest point
    aimed, eq, speed, shift = aim_policy(pc, target, sys, cfg)
    assert np.linalg.norm(eq - target) <= cfg.aim_tol
    again, _ = find_equilibrium(aimed, np.zeros(2), sys, 20000)   # from elsewhere: the same
    np.testing.assert_allclose(again, eq, atol=1e-5)
    ratio = np.linalg.norm(shift) / np.linalg.norm(eq0 - target)
    assert 0.5 < ratio < 2.0                                       # about the first offset
    off = dataclasses.replace(cfg, aim_iterations=0)              # the paper: no re-aim
    _, eq_off, _, s_off = aim_policy(pc, target, sys, off)
    np.testing.assert_array_equal(eq_off, eq0)
    np.testing.assert_array_equal(s_off, np.zeros(2))


def test_synthesized_node_rests_within_aim_tol(tiny, synthesized):
    node, model = synthesized
    if node.rest_speed <= tiny.node.equilibrium.tol:
        assert node.offset <= tiny.node.equilibrium.aim_tol
    # policy.zip acts as the re-aimed controller
    obs = np.random.default_rng(1).uniform(-1, 1, (50, 2)).astype(np.float32)
    a, _ = model.predict(obs, deterministic=True)
    mu = node.controller.actor(torch.as_tensor(obs)).detach().numpy()
    np.testing.assert_allclose(np.clip(a, -1, 1), np.clip(mu, -1, 1), atol=1e-6)
