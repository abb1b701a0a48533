"""Node synthesis on the smoke budget: determinism, the folder round trip, the controller."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from lyapgraph import system
from lyapgraph.node import node_seed, synthesize_node
from lyapgraph.ppo import PolicyController, actor_from_model
from lyapgraph.synth import load_node, node_key, save_node
from lyapgraph.store import StoreError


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
    v = (system.step(x, node.controller(x), tiny.system) - x) / tiny.system.dt
    assert np.linalg.norm(v) == pytest.approx(node.rest_speed, abs=1e-9)


def test_controller_equals_sb3_predict(tiny, synthesized):
    node, model = synthesized
    x = np.random.default_rng(0).uniform(-5, 5, (64, 2))
    a, _ = model.predict(system.normalize(x, tiny.system).astype(np.float32),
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
