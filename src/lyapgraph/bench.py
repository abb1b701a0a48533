"""Benchmark: the reference node synthesis against the project's own path, in one run.

(a) reference: SB3 PPO with the paper's hyperparameters on the plain gymnasium env in a
    ``DummyVecEnv``, the full 1e6-step budget, one Lyapunov fit the plain PyTorch way
    (autograd's double backward, ``torch.optim.Adam``: :func:`plain_step`, passed into the
    library's fit);
(b) ours: whatever ``params.yaml`` selects (vectorized env, saturation stop, fit restarts).

Both synthesize the same centers with the same seeds. Per stage (PPO, Lyapunov fit, radius
search) the seconds and the ratio b/a are reported next to the quality of each (final episode
reward, deterministic return, eta, and the share of audited rollouts from inside eta that
converge), so speed is never bought with quality unseen.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from .audit import audit_node
from .lyapunov import LyapunovNet, Step, lyapunov_risk
from .node import node_seed, synthesize_node
from .params import (AuditParams, ExecutorParams, LyapunovParams, NodeParams, Params,
                     SystemParams)
from .store import check_output, peek_json


def plain_step(V: LyapunovNet, cfg: LyapunovParams) -> Step:
    """The Lyapunov fit's step as plain PyTorch writes it: ``loss.backward()`` through
    autograd's double backward and ``torch.optim.Adam.step()`` (the reference setup's fit; the
    same fit as the library's up to float32 rounding)."""
    opt = torch.optim.Adam(V.parameters(), lr=cfg.learning_rate)

    def step(x: torch.Tensor, xdot: torch.Tensor) -> float:
        loss = lyapunov_risk(V, x, xdot, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        return loss.item()
    return step


def reference_config(cfg: NodeParams) -> NodeParams:
    """The paper's setup: DummyVecEnv, full budget, no saturation stop, one fit."""
    return dataclasses.replace(
        cfg, ppo=dataclasses.replace(cfg.ppo, vec_env="dummy", update="sb3",
                                                  early_stop=False),
        lyapunov=dataclasses.replace(cfg.lyapunov, restarts=0))


def _quality(node: Any, sys: SystemParams, audit: AuditParams) -> dict[str, float]:
    a = audit_node(node, node.radius, sys, audit, np.random.default_rng(audit.seed))
    return {"final_episode_reward": float(node.curve.episode_reward[-1]),
            "deterministic_return": float(node.curve.eval_reward[-1])
            if len(node.curve.eval_reward) else float("nan"),
            "eta": node.radius, "audit_pass": a.get("ball_pass", float("nan")),
            "timesteps": float(node.curve.timesteps[-1])}


def compare(centers: Sequence[Sequence[float]], sys: SystemParams, cfg: NodeParams,
            base_seed: int, audit: AuditParams) -> list[dict[str, Any]]:
    """Synthesize every center with the reference and with ours; one row per (center, setup)."""
    rows = []
    for c in centers:
        seed = node_seed(c, base_seed)
        for name, conf in (("reference", reference_config(cfg)), ("ours", cfg)):
            t0 = time.perf_counter()
            node, _ = synthesize_node(c, sys, conf, seed,
                                      fit_step=plain_step if name == "reference" else None)
            wall = time.perf_counter() - t0
            s = node.seconds
            rows.append({"center": list(map(float, c)), "setup": name, "wall": wall,
                         "ppo": s["ppo"], "lyapunov": s["lyapunov"],
                         "radius": s["radius"] + s["equilibrium"],
                         **_quality(node, sys, audit)})
    return rows


def ablation(center: Sequence[float], sys: SystemParams, cfg: NodeParams, seed: int,
             timesteps: int) -> list[dict[str, Any]]:
    """PPO alone, a fixed budget, each speed switch on its own: steps per second, and whether
    the trained policy equals the reference's (``fused`` rounds differently and ``vec_env``
    draws its initial states from another stream, so they train a different, equally good
    policy: the deterministic return on the node's fixed starts says how good)."""
    from .ppo import eval_starts, rollout_return, train_policy
    target = np.asarray(center, dtype=np.float64)
    starts = eval_starts(target, cfg.env, cfg.ppo, seed)   # the ones training scores on
    warm = dataclasses.replace(cfg.ppo, early_stop=False,
                               total_timesteps=cfg.ppo.n_steps * cfg.ppo.n_envs)
    train_policy(center, sys, cfg.env, warm, seed)     # imports and first-call costs
    rows = []
    actors: dict[tuple[str, str], Any] = {}
    for update, vec_env in (("sb3", "dummy"), ("fused", "dummy"), ("sb3", "numpy"),
                            ("fused", "numpy")):
        conf = dataclasses.replace(cfg.ppo, update=update, vec_env=vec_env, early_stop=False,
                                   total_timesteps=timesteps)
        t0 = time.perf_counter()
        _, policy, _ = train_policy(center, sys, cfg.env, conf, seed)
        wall = time.perf_counter() - t0
        actors[update, vec_env] = torch.cat([p.detach().reshape(-1)
                                             for p in policy.actor.parameters()])
        same = (bool(torch.equal(actors[update, vec_env], actors["sb3", vec_env]))
                if update != "sb3" else None)
        ret = float(rollout_return(policy, starts, target, sys, cfg.env).mean())
        rows.append({"update": update, "vec_env": vec_env, "seconds": wall,
                     "steps_per_second": timesteps / wall, "same_policy_as_sb3": same,
                     "deterministic_return": ret})
    return rows


def ablation_table(rows: list[dict[str, Any]]) -> str:
    base = rows[0]["seconds"]
    lines = ["| update | vec_env | PPO s | steps/s | speed-up | det. return | policy "
             "bit-identical to update=sb3 |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        same = {True: "yes", False: "no", None: "(reference)"}[r["same_policy_as_sb3"]]
        if r["update"] == "fused":
            same += " (own rounding, by design)"
        lines.append(f"| {r['update']} | {r['vec_env']} | {r['seconds']:.1f} | "
                     f"{r['steps_per_second']:.0f} | x{base / r['seconds']:.2f} | "
                     f"{r['deterministic_return']:.2f} | {same} |")
    return "\n".join(lines)


def workers_speedup(centers: Sequence[Sequence[float]], sys: SystemParams, cfg: NodeParams,
                    base_seed: int, workers: Sequence[int] = (1, 2)
                    ) -> tuple[dict[int, float], bool]:
    """Wall seconds to synthesize ``centers`` with local process pools of each size, and
    whether every pool size gave the same nodes (equilibria, radii, training curves)."""
    from .synth import synthesize_many
    out = {}
    fingerprints = []
    for w in workers:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            nodes = synthesize_many(centers, sys, cfg, base_seed, Path(d),
                                    ExecutorParams("process" if w > 1 else "serial", w))
            out[w] = time.perf_counter() - t0
        fingerprints.append([(n.equilibrium.tolist(), n.radius, n.curve.episode_reward.tolist(),
                              n.lyapunov_loss.tolist()) for n in nodes])
    return out, all(f == fingerprints[0] for f in fingerprints)


def table(rows: list[dict[str, Any]]) -> str:
    """A markdown table: per center, both setups, seconds per stage and ratio, quality."""
    lines = ["| center | setup | PPO s | Lyapunov s | radius s | total s | steps | final "
             "reward | det. return | eta | audit pass |", "|" + "---|" * 11]
    by: dict[tuple[float, ...], dict[str, dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(tuple(r["center"]), {})[r["setup"]] = r
    for c, d in by.items():
        for name in ("reference", "ours"):
            r = d[name]
            lines.append(f"| {list(c)} | {name} | {r['ppo']:.1f} | {r['lyapunov']:.1f} | "
                         f"{r['radius']:.1f} | {r['wall']:.1f} | {r['timesteps']:.0f} | "
                         f"{r['final_episode_reward']:.2f} | {r['deterministic_return']:.2f} | "
                         f"{r['eta']:.2f} | {r['audit_pass']:.3f} |")
        a, b = d["reference"], d["ours"]
        lines.append(f"| {list(c)} | ratio b/a | {b['ppo'] / a['ppo']:.3f} | "
                     f"{b['lyapunov'] / a['lyapunov']:.2f} | {b['radius'] / a['radius']:.2f} | "
                     f"{b['wall'] / a['wall']:.3f} (x{a['wall'] / b['wall']:.1f}) | | | | | |")
    return "\n".join(lines)


BENCH_KEYS = frozenset({"ablation", "rows", "workers_seconds", "workers_same_nodes"})


def check_outputs(folder: Path) -> None:
    """The bench writes bench.json and bench.md into ``folder`` (which may hold other files):
    each absent or one this bench wrote."""
    def ours_json(path: Path) -> bool:
        d = peek_json(path)
        return isinstance(d, dict) and bool(d) and set(d) <= BENCH_KEYS

    check_output(folder, "folder", True, lambda p: True)
    check_output(folder / "bench.json", "benchmark result", False, ours_json)
    check_output(folder / "bench.md", "benchmark table", False,
                 lambda p: not (folder / "bench.json").exists() or ours_json(
                     folder / "bench.json"))


def run(p: Params, centers: Sequence[Sequence[float]], ablation_steps: int, compare_setups: bool,
        workers_nodes: int, echo: Any = None) -> tuple[dict[str, Any], str]:
    """The whole benchmark: the PPO switches at the first center (``ablation_steps`` > 0),
    reference vs ours at every center, and ``workers_nodes`` nodes on 1 and 2 workers.
    -> (JSON-ready results, the markdown text); ``echo(text)`` sees each part as it is done."""
    result: dict[str, Any] = {}
    text = ""
    if ablation_steps:
        ab = ablation(centers[0], p.system, p.node, node_seed(centers[0], p.seed),
                      ablation_steps)
        result["ablation"] = ab
        text += (f"PPO speed switches, {ablation_steps} steps at {list(centers[0])}:\n\n"
                 + ablation_table(ab) + "\n\n")
        if echo:
            echo(text)
    if compare_setups:
        rows = compare(centers, p.system, p.node, p.seed, p.audit)
        text += "Node synthesis, reference (a) vs ours (b):\n\n" + table(rows)
        result["rows"] = rows
    if workers_nodes:
        extra = [(-3.0 + 1.5 * k, -1.0) for k in range(workers_nodes)]
        sp, same = workers_speedup(extra, p.system, p.node, p.seed + 1)
        result["workers_seconds"] = sp
        result["workers_same_nodes"] = same
        text += (f"\n\n{workers_nodes} nodes: 1 worker {sp[1]:.0f} s, 2 workers {sp[2]:.0f} s"
                 f" (speed-up x{sp[1] / sp[2]:.2f}); identical nodes: {same}")
    return result, text.strip()
