"""The batched trainer's stack size: where one core's time goes, and what a stack buys.

    python benchmarks/stack.py update [--sizes 1 2 3 4 6 8 16] [--compile] [--bf16] [--json FILE]
    python benchmarks/stack.py nodes  [--build data/tpc] [--n 8] [--sizes 2 4 8] [--strict]
                                      [--json FILE]

``update``: one PPO minibatch step (the hand-written gradient, the clip and Adam) of a stack
of K members with the default networks and minibatch, timed alone on one thread: ms per call
and per member, beside the machine's single-thread float32 GEMM rate (torch.mm on square
matrices) and the step's arithmetic (2 x 3 x 2 multiply-adds per weight and sample, both
nets), which give the floor a perfectly efficient step would reach. Beside it, the step's own
eight matmuls alone (the same bmm calls on the same shapes: three forward, three weight
gradients, two input gradients): what the step costs if everything else in it (activations,
bias sums, the loss, the clip, Adam, Python) were free. ``--compile`` times the gradient
compiled by TorchInductor (its compile seconds too); ``--bf16`` times the eight matmuls in
bfloat16 (on a CPU with AMX tiles, the one hardware path faster than float32 here, but with
an 8-bit mantissa: a different method's arithmetic, which is why it is measured, not used).

``nodes``: the PPO training of the first ``n`` nodes of a stored build (their centers and
seeds, default params, saturation stop; ``--strict``: the paper's full budget instead), on
one core: ``update: fused`` one node after
another, and ``update: batched`` in stacks of each size, in the same run; wall seconds and
PPO steps per second.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import time
from pathlib import Path

import numpy as np
import torch

from lyapgraph.node import batchppo
from lyapgraph.kit import paths
from lyapgraph.kit.results import read_params
from lyapgraph.node import fastppo
from lyapgraph.node.synthesis import train_policies


def gemm_rate(n: int, reps: int) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    t0 = time.perf_counter()
    for _ in range(reps):
        torch.mm(a, b)
    return 2 * n ** 3 * reps / (time.perf_counter() - t0) / 1e9


def step_matmuls(S: fastppo.Stack, obs: torch.Tensor, dtype=torch.float32):
    """The step's matmuls alone, on its shapes: a function of no arguments to time."""
    K = obs.shape[0]
    W = [w.to(dtype) for w in S.W]
    x = obs.to(dtype)[:, None].expand(K, 2, *obs.shape[1:]).reshape(2 * K, *obs.shape[1:])
    with torch.no_grad():
        hs = [x]
        for w in W:
            hs.append(torch.bmm(hs[-1], w))

    def run() -> None:
        with torch.no_grad():
            h = x
            for w in W:                                   # forward
                h = torch.bmm(h, w)
            g = hs[-1]
            for layer in range(len(W) - 1, -1, -1):       # backward
                torch.bmm(hs[layer].transpose(1, 2), g)
                if layer:
                    g = torch.bmm(g, W[layer].transpose(1, 2))
    return run


def timed(f, n: int = 100) -> float:
    """The best of three mean times of ``n`` calls of ``f``, after a warm-up."""
    for _ in range(20):
        f()
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def update(p, sizes: list[int], compile_: bool = False, bf16: bool = False) -> dict:
    torch.set_num_threads(1)
    cfg = p.node.ppo
    B = cfg.batch_size
    widths = [2, *cfg.pi_arch, 2]
    macs = sum(i * o for i, o in zip(widths[:-1], widths[1:]))
    flop = 2 * 3 * 2 * macs * B          # 2 nets, forward + 2 backward matmuls, 2 FLOP a MAC
    rows = []
    for K in sizes:
        models = [batchppo.member_model((0.5 * k - 2, 0.3 * k - 1), p.system, p.node.env, cfg,
                                        100 + k) for k in range(K)]
        S = fastppo.Stack(models)
        g = torch.Generator().manual_seed(0)
        obs = torch.rand(K, B, 2, generator=g) * 2 - 1
        act = torch.randn(K, B, 2, generator=g) * 0.5
        adv, ret = torch.randn(K, B, generator=g), torch.randn(K, B, generator=g)
        lp = torch.full((K, B), -2.0)

        def step(grad=fastppo.gradient) -> None:
            grad(S, obs, act, adv, ret, lp, cfg.clip_range, cfg.vf_coef, cfg.ent_coef)
            fastppo.clip_and_step(S, cfg.max_grad_norm, 0.0, (0.9, 0.999), 1e-5)
        t = timed(step)
        mm = timed(step_matmuls(S, obs))
        row = {"stack": K, "ms_per_call": 1e3 * t, "ms_per_member": 1e3 * t / K,
               "gflops": K * flop / t / 1e9, "matmul_ms_per_member": 1e3 * mm / K,
               "matmul_share": mm / t}
        if bf16:
            row["bf16_matmul_ms_per_member"] = 1e3 * timed(step_matmuls(S, obs, torch.bfloat16)) / K
        if compile_:
            grad = torch.compile(fastppo.gradient, dynamic=False)
            t0 = time.perf_counter()
            step(grad)
            row["compile_s"] = time.perf_counter() - t0
            row["compiled_ms_per_member"] = 1e3 * timed(lambda: step(grad)) / K
        rows.append(row)
        print(json.dumps(rows[-1]), flush=True)
    peak = {n: gemm_rate(n, 50 if n <= 512 else 5) for n in (256, 512, 1024, 2048)}
    return {"rows": rows, "gemm_gflops": peak, "flop_per_member_step": flop}


def nodes(p, build: Path, n: int, sizes: list[int], strict: bool = False) -> dict:
    metas = [json.loads(Path(f).read_text())
             for f in sorted(glob.glob(str(build / "nodes" / "*" / "node.json")))[:n]]
    centers, seeds = [m["center"] for m in metas], [m["seed"] for m in metas]
    cfg = dataclasses.replace(p.node.ppo, early_stop=False) if strict else p.node.ppo
    out: dict = {"centers": centers, "strict": strict, "batched": {}}
    for K in sizes:
        t0, steps = time.perf_counter(), 0
        for i in range(0, len(centers), K):
            _, curves, _ = batchppo.train_policies(centers[i:i + K], seeds[i:i + K], p.system,
                                                   p.node.env, dataclasses.replace(
                                                       cfg, update="batched", stack=K))
            steps += sum(int(c.timesteps[-1]) for c in curves)
        wall = time.perf_counter() - t0
        out["batched"][K] = {"wall_s": wall, "steps_per_s": steps / wall}
        print(K, out["batched"][K], flush=True)
    t0, steps = time.perf_counter(), 0
    for c, s in zip(centers, seeds):
        (trained,) = train_policies([c], [s], p.system, p.node.env,
                                    dataclasses.replace(cfg, update="fused"))
        curve = trained.curve
        steps += int(curve.timesteps[-1])
    wall = time.perf_counter() - t0
    out["fused"] = {"wall_s": wall, "steps_per_s": steps / wall}
    out["ratio_fused_over_batched"] = {K: wall / v["wall_s"] for K, v in out["batched"].items()}
    print("fused", out["fused"], out["ratio_fused_over_batched"], flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("update", "nodes"))
    ap.add_argument("--params", default=str(paths.root() / "params.yaml"))
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--build", default=str(paths.data("tpc")))
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--strict", action="store_true", help="nodes: the paper's 1e6 steps")
    ap.add_argument("--compile", action="store_true", help="update: TorchInductor's gradient too")
    ap.add_argument("--bf16", action="store_true", help="update: the matmuls in bfloat16 too")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    p = read_params(a.params)
    if a.what == "update":
        res = update(p, a.sizes or [1, 2, 3, 4, 6, 8, 16], a.compile, a.bf16)
    else:
        res = nodes(p, Path(a.build), a.n, a.sizes or [2, 4, 8], a.strict)
    res = {"what": a.what, "date": time.strftime("%Y-%m-%d"), **res}
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
