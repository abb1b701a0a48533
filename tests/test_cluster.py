"""Node syntheses on a real Ray cluster: a head and two worker nodes started with ``ray start``
on loopback (separate processes, as on separate machines), the build joining by address, one
worker process killed mid-build. The nodes equal a serial build's.

Starting the cluster takes tens of seconds, so this test is marked ``cluster`` and runs in the
smoke stage (``scripts/smoke.sh``), on every CI run, rather than in the default unit run."""

from __future__ import annotations

import dataclasses
import json
import os
import secrets
import shutil
import socket
import subprocess
import threading
import time

import pytest

from lyapgraph.core.params import ExecutorParams
from lyapgraph.node.cache import Synthesizer

pytestmark = pytest.mark.cluster

CENTERS = [(1.0, 1.0), (-2.0, 0.5), (0.5, -1.5), (2.0, -2.0)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ray_cli() -> str:
    path = shutil.which("ray")
    if path is None:
        pytest.skip("the ray command is not installed")
    return path


@pytest.fixture
def cluster(tmp_path, monkeypatch):
    """A head (no CPUs: it only schedules) and two one-CPU worker nodes; -> its address."""
    pytest.importorskip("ray")
    ray = ray_cli()
    token = tmp_path / "token"                    # Ray's token authentication, as deployed
    token.write_text(secrets.token_hex(32))
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))
    env = dict(os.environ)
    address = f"127.0.0.1:{free_port()}"
    # a short temp dir: Ray's socket paths must fit in 107 characters
    temp = f"/tmp/lyapgraph-ray-{secrets.token_hex(3)}"

    def run(*args):
        subprocess.run([ray, *args], env=env, check=True, capture_output=True, timeout=120)
    try:
        run("start", "--head", f"--port={address.split(':')[1]}", "--num-cpus=0",
            "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp}")
        for _ in range(2):
            run("start", f"--address={address}", "--num-cpus=1")
        yield address
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)


def nodes(synth: Synthesizer) -> dict:
    out = {}
    for c in CENTERS:
        d = json.loads((synth.folder(c) / "node.json").read_text())
        d.pop("seconds")
        out[synth.key(c)] = d
    return out


def kill_one_pack_job(killed: list, stop: threading.Event) -> None:
    """SIGKILL the first worker process seen running a pack (Ray names it ray::_pack_job)."""
    import psutil
    while not stop.is_set() and not killed:
        for p in psutil.process_iter(["pid", "cmdline"]):
            if any("ray::_pack_job" in part for part in (p.info["cmdline"] or [])):
                time.sleep(1.0)                  # mid-job, not at its start
                try:
                    p.kill()
                    killed.append(p.info["pid"])
                except psutil.NoSuchProcess:
                    continue
                return
        time.sleep(0.2)


def test_cluster_build_survives_a_killed_worker_and_equals_serial(tiny, tmp_path, cluster):
    import ray
    cfg = dataclasses.replace(tiny.node, ppo=dataclasses.replace(
        tiny.node.ppo, update="batched", stack=2))
    serial = Synthesizer(tiny.system, dataclasses.replace(
        cfg, ppo=dataclasses.replace(cfg.ppo, stack=4)), tiny.seed, tmp_path / "serial",
        ExecutorParams("serial", 1, "", 0))
    serial(CENTERS)                                 # one pack of four
    executor = ExecutorParams("ray", 2, cluster, 3)
    remote = Synthesizer(tiny.system, cfg, tiny.seed, tmp_path / "cluster", executor)
    killed: list[int] = []
    stop = threading.Event()
    killer = threading.Thread(target=kill_one_pack_job, args=(killed, stop), daemon=True)
    killer.start()
    try:
        remote(CENTERS)                             # two packs of two, one of them killed
    finally:
        stop.set()
        killer.join(timeout=10)
        ray.shutdown()
    assert killed, "no worker was killed: the test did not exercise Ray's retry"
    assert remote.computed == len(CENTERS)
    assert nodes(remote) == nodes(serial)
    for c in CENTERS:           # the weights too, byte for byte
        for name in ("actor.pt", "lyapunov.pt"):
            a = (serial.folder(c) / name).read_bytes()
            assert (remote.folder(c) / name).read_bytes() == a
