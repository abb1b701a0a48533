"""Node syntheses give the same nodes whatever executor or number of workers runs them."""

import json

import pytest

from lyapgraph.core.params import ExecutorParams
from lyapgraph.node.cache import Synthesizer

CENTERS = [(1.0, 1.0), (-2.0, 0.5)]


def synthesize(tiny, folder, executor):
    s = Synthesizer(tiny.system, tiny.node, tiny.seed, folder, executor)
    try:
        s(CENTERS)
    finally:
        s.close()
    out = {}
    for c in CENTERS:
        d = json.loads((s.folder(c) / "node.json").read_text())
        d.pop("seconds")
        out[s.key(c)] = d
    return out


@pytest.fixture(scope="module")
def serial(tiny, tmp_path_factory):
    return synthesize(tiny, tmp_path_factory.mktemp("serial"), ExecutorParams("serial", 1))


def test_process_pool_equals_serial(tiny, tmp_path, serial):
    assert synthesize(tiny, tmp_path / "pool", ExecutorParams("process", 2)) == serial


@pytest.mark.slow   # starting Ray and its workers takes minutes on a 2-core machine
def test_ray_equals_serial(tiny, tmp_path, serial):
    ray = pytest.importorskip("ray")
    a = serial
    try:
        b = synthesize(tiny, tmp_path / "ray", ExecutorParams("ray", 2))
    finally:
        ray.shutdown()
    assert a == b


def test_batched_pool_equals_serial(tiny, tmp_path):
    """Three batched nodes: one stack of three in the serial run, packs of one and two on
    two workers; the same nodes, so the stack is the executor's choice alone."""
    import dataclasses
    cfg = dataclasses.replace(tiny.node, ppo=dataclasses.replace(
        tiny.node.ppo, update="batched", stack=4, total_timesteps=4 * 2048))
    centers = CENTERS + [(0.5, -1.5)]
    runs = []
    for name, ex in (("serial", ExecutorParams("serial", 1)),
                     ("pool", ExecutorParams("process", 2))):
        s = Synthesizer(tiny.system, cfg, tiny.seed, tmp_path / name, ex)
        try:
            s(centers)
        finally:
            s.close()
        runs.append([{**json.loads((s.folder(c) / "node.json").read_text()), "seconds": None}
                     for c in centers]
                    + [(s.folder(c) / "actor.pt").read_bytes() for c in centers])
    assert runs[0] == runs[1]


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_run_ordered_hands_over_each_result_as_it_comes(workers):
    """``each(k, r)`` sees every result once, in task order, before the list is returned (a
    verification stores each proof there, so an interrupted run keeps what it finished)."""
    from lyapgraph.core.pool import run_ordered
    seen = []
    out = run_ordered(_square, list(range(7)), workers, each=lambda k, r: seen.append((k, r)))
    assert out == [k * k for k in range(7)] and seen == list(enumerate(out))


def _pid(_: int) -> int:
    import os
    return os.getpid()


def _fail(x: int) -> int:
    if x == 3:
        raise ValueError("a planted failure")
    return x


def test_run_ordered_keeps_its_pool_for_the_next_call_and_drops_a_failed_one():
    """Two calls with two workers run on the same spawned processes (a stage's proofs and
    hops, a share's goals: no second spawn); a task that fails shuts its pool down, and the
    next call gets fresh workers that work."""
    from lyapgraph.core.pool import run_ordered
    first = set(run_ordered(_pid, list(range(8)), 2))
    second = set(run_ordered(_pid, list(range(8)), 2))
    assert len(first | second) <= 2                  # the same two processes both times
    with pytest.raises(ValueError, match="planted"):
        run_ordered(_fail, list(range(8)), 2)
    third = set(run_ordered(_pid, list(range(8)), 2))
    assert not third & (first | second)
    assert run_ordered(_square, [1, 2, 3], 2) == [1, 4, 9]
