"""The warm start (``node.init: nearest``): which neighbour a node starts from, what its key
holds, how its PPO starts, and the fallback to a cold node when the warm one is rejected."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from lyapgraph.core.params import ExecutorParams
from lyapgraph.node.batchppo import member_model
from lyapgraph.node.cache import Synthesizer, load_node, node_key, read_start
from lyapgraph.node.ppo import PolicyController, Start, actor_from_model, warm_model
from lyapgraph.node.synthesis import node_seed, synthesize_nodes

# three rounds, as a planner asks for them: the first trains from scratch, the second starts
# both of its nodes from the first, the third from the nearest of the three before it
ROUNDS = [[(1.0, 1.0)], [(2.0, 1.5), (1.0, -0.5)], [(1.5, -1.0)]]


def warm_cfg(tiny, **warm):
    return dataclasses.replace(tiny.node, init="nearest",
                               warm=dataclasses.replace(tiny.node.warm, **warm))


def build(tiny, folder, executor, cfg):
    """The rounds through one Synthesizer -> {key: node.json without its seconds}, and the
    actor weights, in order."""
    s = Synthesizer(tiny.system, cfg, tiny.seed, folder, executor)
    try:
        for r in ROUNDS:
            s(r)
    finally:
        s.close()
    out, weights = {}, []
    for c in [c for r in ROUNDS for c in r]:
        d = json.loads((s.folder(c) / "node.json").read_text())
        d.pop("seconds")
        out[s.key(c)] = d
        weights.append((s.folder(c) / "actor.pt").read_bytes())
    return out, weights


@pytest.fixture(scope="module")
def serial(tiny, tmp_path_factory):
    return build(tiny, tmp_path_factory.mktemp("serial"), ExecutorParams("serial", 1),
                 warm_cfg(tiny))


def test_warm_nodes_start_from_the_nearest_earlier_node(tiny, serial):
    nodes, _ = serial
    rows = list(nodes.values())
    keys = list(nodes)
    assert "warm" not in rows[0]                    # round 1: nothing to start from
    assert rows[0]["accepted"], "the tiny first node must be accepted for this test"
    assert rows[1]["warm"]["start"] == rows[2]["warm"]["start"] == keys[0]
    earlier = [np.asarray(r["center"]) for r in rows[:3] if r["accepted"]]
    nearest = int(np.argmin([np.linalg.norm(c - np.asarray(ROUNDS[2][0])) for c in earlier]))
    assert rows[3]["warm"]["start"] == [k for k, r in zip(keys, rows) if r["accepted"]][nearest]
    # a warm node spends the warm budget at most, and its steps are what its curve says
    for r in rows[1:]:
        if not r["warm"]["fallback"]:
            assert r["warm"]["timesteps"] == r["curve"]["timesteps"][-1]
            assert r["warm"]["timesteps"] <= tiny.node.warm.total_timesteps


def test_the_scratch_node_keeps_its_key_whatever_init_says(tiny, serial):
    nodes, _ = serial
    first = next(iter(nodes))
    c = ROUNDS[0][0]
    seed = node_seed(c, tiny.seed)
    assert first == node_key(c, tiny.system, tiny.node, seed)            # init: scratch
    assert first == node_key(c, tiny.system, warm_cfg(tiny), seed)


def test_the_key_holds_the_start_and_the_warm_params(tiny):
    c, cfg = (1.0, 2.0), warm_cfg(tiny)
    k = node_key(c, tiny.system, cfg, 3, "a" * 16)
    assert k == node_key(c, tiny.system, cfg, 3, "a" * 16)
    assert k != node_key(c, tiny.system, cfg, 3, "b" * 16)
    assert k != node_key(c, tiny.system, cfg, 3)
    assert k != node_key(c, tiny.system, warm_cfg(tiny, min_timesteps=4096), 3, "a" * 16)
    assert k != node_key(c, tiny.system, warm_cfg(tiny, lyapunov="nearest"), 3, "a" * 16)
    # a warm attempt's restarts key only where they differ from a cold node's (the keys of
    # the warm nodes stored before they were a choice)
    same = tiny.node.lyapunov.restarts
    assert k == node_key(c, tiny.system, warm_cfg(tiny, restarts=same), 3, "a" * 16)
    assert k != node_key(c, tiny.system, warm_cfg(tiny, restarts=same + 3), 3, "a" * 16)
    # a scratch node's key ignores the warm params (it does not read them)
    assert node_key(c, tiny.system, cfg, 3) == node_key(
        c, tiny.system, warm_cfg(tiny, total_timesteps=1), 3)


def test_warm_build_equals_on_the_process_pool(tiny, tmp_path, serial):
    assert build(tiny, tmp_path, ExecutorParams("process", 2), warm_cfg(tiny)) == serial


@pytest.mark.slow   # starting Ray and its workers takes minutes on a 2-core machine
def test_warm_build_equals_on_ray(tiny, tmp_path, serial):
    ray = pytest.importorskip("ray")
    try:
        got = build(tiny, tmp_path, ExecutorParams("ray", 2), warm_cfg(tiny))
    finally:
        ray.shutdown()
    assert got == serial


def test_a_resumed_warm_build_reuses_every_node(tiny, tmp_path, serial):
    """A second Synthesizer over the same cache replays the rounds: the same starts, so the
    same keys, and nothing is trained again."""
    cfg = warm_cfg(tiny)
    build(tiny, tmp_path, ExecutorParams("serial", 1), cfg)
    s = Synthesizer(tiny.system, cfg, tiny.seed, tmp_path, ExecutorParams("serial", 1))
    for r in ROUNDS:
        s(r)
    assert s.computed == 0
    assert [s.key(c) for r in ROUNDS for c in r] == list(serial[0])


def test_no_neighbour_within_reach_means_scratch(tiny, tmp_path):
    s = Synthesizer(tiny.system, warm_cfg(tiny, max_distance=0.5), tiny.seed, tmp_path,
                    ExecutorParams("serial", 1))
    s([(1.0, 1.0)])
    (node,) = s([(2.0, 1.5)])                       # 1.1 away
    assert node.warm is None
    assert s.key((2.0, 1.5)) == node_key((2.0, 1.5), tiny.system, tiny.node,
                                         node_seed((2.0, 1.5), tiny.seed))


def test_warm_model_shifts_the_policy_onto_the_new_center(tiny):
    """The warm policy at x equals the neighbour's at x + (x_eq - target), the value net
    likewise, and the log std is the neighbour's."""
    sysm, cfg = tiny.system, tiny.node.ppo
    src = member_model((1.0, 1.0), sysm, tiny.node.env, cfg, 5)
    with torch.no_grad():
        src.policy.log_std.fill_(-1.3)
    eq, target = np.array([1.02, 0.97]), np.array([-0.5, 2.0])
    start = Start("c" * 16, eq, {k: v.clone() for k, v in src.policy.state_dict().items()})
    dst = member_model(target, sysm, tiny.node.env, cfg, 6)
    warm_model(dst, start, target, sysm)
    x = np.random.default_rng(0).uniform(-3, 3, (50, 2))
    a = PolicyController(actor_from_model(src, cfg.pi_arch, cfg.activation), sysm)
    b = PolicyController(actor_from_model(dst, cfg.pi_arch, cfg.activation), sysm)
    np.testing.assert_allclose(b(x), a(x + (eq - target)), atol=1e-5)

    def value(model, x):
        obs = torch.as_tensor(sysm.normalize(x), dtype=torch.float32)
        with torch.no_grad():
            return model.policy.predict_values(obs).numpy()
    np.testing.assert_allclose(value(dst, x), value(src, x + (eq - target)), atol=1e-5)
    assert torch.equal(dst.policy.log_std, src.policy.log_std)


def test_a_rejected_warm_node_falls_back_to_the_cold_node(tiny, tmp_path, serial):
    """A start that destabilises (the neighbour's policy with its sign flipped) and a warm
    budget of one rollout: the certificate rejects the warm node, and the node is the cold
    node of the same center and seed, byte for byte, with the fallback recorded."""
    cfg = warm_cfg(tiny, total_timesteps=1, min_timesteps=0)
    nodes, _ = serial
    first = next(iter(nodes))
    folder = tmp_path / "src"
    s = Synthesizer(tiny.system, cfg, tiny.seed, folder, ExecutorParams("serial", 1))
    (nb,) = s([ROUNDS[0][0]])
    start = read_start(folder / first, nb)
    flipped = {k: (-v if k.startswith(("action_net", "mlp_extractor.policy_net.0")) else v)
               for k, v in start.weights.items()}
    bad = Start(start.key, start.equilibrium, flipped)
    c, seed = ROUNDS[1][0], node_seed(ROUNDS[1][0], tiny.seed)
    ((warm, _),) = synthesize_nodes([c], tiny.system, cfg, [seed], starts=[bad])
    ((cold, _),) = synthesize_nodes([c], tiny.system, tiny.node, [seed])
    assert warm.warm is not None and warm.warm.fallback and warm.warm.start == first
    assert warm.warm.timesteps > 0
    assert warm.ppo_timesteps == warm.warm.timesteps + int(cold.curve.timesteps[-1])
    assert warm.radius == cold.radius and warm.accepted == cold.accepted
    for p, q in zip(warm.controller.actor.state_dict().values(),
                    cold.controller.actor.state_dict().values()):
        assert torch.equal(p, q)
    # the record survives the store
    from lyapgraph.node.cache import save_node
    save_node(warm, None, tmp_path / "saved")
    assert load_node(tmp_path / "saved", tiny.system, cfg).warm == warm.warm


def test_a_warm_attempt_takes_its_own_restarts_before_it_falls_back(tiny, tmp_path, serial,
                                                                     monkeypatch):
    """With no fit able to pass (eta_lb = eta_ub), the warm attempt fits 1 + warm.restarts
    times and its cold fallback 1 + lyapunov.restarts times."""
    from lyapgraph.node import synthesis
    calls = []
    real = synthesis.certify_node

    def spy(*args, **kw):
        node = real(*args, **kw)
        calls.append((args[-1] if len(args) > 9 else kw.get("restarts"), node.lyapunov_fits))
        return node
    monkeypatch.setattr(synthesis, "certify_node", spy)
    cfg = warm_cfg(tiny, restarts=4)
    cfg = dataclasses.replace(
        cfg, lyapunov=dataclasses.replace(cfg.lyapunov, restarts=1),
        roa=dataclasses.replace(cfg.roa, eta_lb=cfg.roa.eta_ub))
    nodes, _ = serial
    first = next(iter(nodes))
    folder = tmp_path / "src"
    s = Synthesizer(tiny.system, tiny.node, tiny.seed, folder, ExecutorParams("serial", 1))
    (nb,) = s([ROUNDS[0][0]])
    start = read_start(folder / first, nb)
    c = ROUNDS[1][0]
    calls.clear()
    ((node, _),) = synthesize_nodes([c], tiny.system, cfg, [node_seed(c, tiny.seed)],
                                    starts=[start])
    assert node.warm is not None and node.warm.fallback and not node.accepted
    assert calls == [(4, 5), (None, 2)]
    # the store holds a kept warm node to the warm attempt's count, any other to the cold one
    from lyapgraph.core.store import StoreError
    from lyapgraph.node.cache import save_node
    kept = dataclasses.replace(node, warm=dataclasses.replace(node.warm, fallback=False),
                               lyapunov_fits=5)
    save_node(kept, None, tmp_path / "kept")
    assert load_node(tmp_path / "kept", tiny.system, cfg).lyapunov_fits == 5
    with pytest.raises(StoreError, match="lyapunov_fits must be 1 to 2"):
        load_node(tmp_path / "kept", tiny.system, dataclasses.replace(
            cfg, warm=dataclasses.replace(cfg.warm, restarts=1)))
    save_node(dataclasses.replace(node, lyapunov_fits=5), None, tmp_path / "fallback")
    with pytest.raises(StoreError, match="lyapunov_fits must be 1 to 2"):
        load_node(tmp_path / "fallback", tiny.system, cfg)


def test_a_warm_node_failing_the_builds_bar_is_replaced_by_the_cold_node(tiny, tmp_path,
                                                                          serial):
    """A verified build's bar (the proof) refuses every warm node: each is replaced by the
    node trained from scratch at its center, under the scratch key, and counted."""
    seen = []

    def refuse(nodes, keys):
        seen.extend(keys)
        return [False] * len(nodes)
    s = Synthesizer(tiny.system, warm_cfg(tiny), tiny.seed, tmp_path,
                    ExecutorParams("serial", 1), bar=refuse)
    for r in ROUNDS[:2]:
        got = s(r)
    warm_keys = list(serial[0])[1:3]
    assert seen == warm_keys                        # only the warm nodes meet the bar
    assert s.proof_fallbacks == 2
    for c, node in zip(ROUNDS[1], got):
        scratch = node_key(c, tiny.system, tiny.node, node_seed(c, tiny.seed))
        assert node.warm is None and s.key(c) == scratch
        assert (tmp_path / scratch / "node.json").exists()


def test_a_warm_fit_starts_from_the_start_nodes_lyapunov_net(tiny, tmp_path, serial):
    """With ``warm.lyapunov: nearest`` the fit starts from the start node's net: with the
    optimizer's step left out, the warm node's V at x is the start node's V at the same
    offset from its own rest point; with 'scratch' it is not."""
    nodes, _ = serial
    first = next(iter(nodes))
    cfg = warm_cfg(tiny, lyapunov="nearest")
    s = Synthesizer(tiny.system, cfg, tiny.seed, tmp_path, ExecutorParams("serial", 1))
    (nb,) = s([ROUNDS[0][0]])
    c, seed = ROUNDS[1][0], node_seed(ROUNDS[1][0], tiny.seed)

    def still(V, lc):
        return lambda x, xdot: 0.0

    def warm_V(start, cfg):
        ((node, _),) = synthesize_nodes([c], tiny.system, cfg, [seed], fit_step=still,
                                        starts=[start])
        return node
    x = np.random.default_rng(1).uniform(-1, 1, (64, 2))

    def V(net, pts):
        with torch.no_grad():
            return net(torch.as_tensor(pts, dtype=torch.float32)).numpy()
    node = warm_V(read_start(tmp_path / first, nb, lyapunov=True), cfg)
    assert node.warm is not None and not node.warm.fallback
    np.testing.assert_allclose(V(node.lyapunov, node.equilibrium + x),
                               V(nb.lyapunov, nb.equilibrium + x), rtol=1e-5, atol=1e-6)
    scratch = warm_V(read_start(tmp_path / first, nb), warm_cfg(tiny))
    assert not np.allclose(V(scratch.lyapunov, scratch.equilibrium + x),
                           V(nb.lyapunov, nb.equilibrium + x), atol=1e-3)


def test_a_warm_build_fitting_from_its_neighbours_equals_on_the_process_pool(tiny, tmp_path):
    cfg = warm_cfg(tiny, lyapunov="nearest")
    serial = build(tiny, tmp_path / "serial", ExecutorParams("serial", 1), cfg)
    assert build(tiny, tmp_path / "pool", ExecutorParams("process", 2), cfg) == serial
    rows = list(serial[0].values())
    assert all(r["warm"]["start"] for r in rows[1:])
