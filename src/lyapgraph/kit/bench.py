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
import math
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from ..checks.audit import audit_node
from ..core.params import MAX_SEED, AuditParams, ExecutorParams, LyapunovParams, NodeParams, Params
from ..core.store import check_output, json_of_kind
from ..node.lyapunov import LyapunovNet, Step, lyapunov_risk
from ..node.ppo import Start
from ..node.synthesis import node_seed, synthesize_node, synthesize_nodes, train_policies
from ..systems import System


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


def _quality(node: Any, system: System, audit: AuditParams) -> dict[str, float]:
    a = audit_node(node, node.radius, system, audit, np.random.default_rng(audit.seed))
    return {"final_episode_reward": float(node.curve.episode_reward[-1]),
            "deterministic_return": float(node.curve.eval_reward[-1])
            if len(node.curve.eval_reward) else float("nan"),
            "eta": node.radius, "audit_pass": a.get("ball_pass", float("nan")),
            "timesteps": float(node.ppo_timesteps)}


def compare(centers: Sequence[Sequence[float]], system: System, cfg: NodeParams,
            base_seed: int, audit: AuditParams) -> list[dict[str, Any]]:
    """Synthesize every center with the reference and with ours; one row per (center, setup)."""
    rows = []
    for c in centers:
        seed = node_seed(c, base_seed)
        for name, conf in (("reference", reference_config(cfg)), ("ours", cfg)):
            t0 = time.perf_counter()
            node, _ = synthesize_node(c, system, conf, seed,
                                      fit_step=plain_step if name == "reference" else None)
            wall = time.perf_counter() - t0
            s = node.seconds
            rows.append({"center": list(map(float, c)), "setup": name, "wall": wall,
                         "ppo": s["ppo"], "lyapunov": s["lyapunov"],
                         "radius": s["radius"] + s["equilibrium"],
                         **_quality(node, system, audit)})
    return rows


def ablation(center: Sequence[float], system: System, cfg: NodeParams, seed: int,
             timesteps: int) -> list[dict[str, Any]]:
    """PPO alone, a fixed budget, each speed switch on its own: steps per second, and whether
    the trained policy equals the reference's (``fused`` rounds differently and ``vec_env``
    draws its initial states from another stream, so they train a different, equally good
    policy: the deterministic return on the node's fixed starts says how good). The batched
    row trains this center and ``stack - 1`` others in one stack, the same budget each."""
    from ..node.ppo import eval_starts, rollout_return
    target = np.asarray(center, dtype=np.float64)
    starts = eval_starts(target, cfg.env, cfg.ppo, seed)   # the ones training scores on

    def train(targets: list, update: str, vec_env: str, steps: int) -> tuple[Any, float]:
        conf = dataclasses.replace(cfg.ppo, update=update, vec_env=vec_env, early_stop=False,
                                   total_timesteps=steps, stack=len(targets))
        seeds = [seed] + [(seed + 1 + k) % (MAX_SEED + 1) for k in range(len(targets) - 1)]
        t0 = time.perf_counter()
        trained = train_policies(targets, seeds, system, cfg.env, conf)
        return trained[0].policy, time.perf_counter() - t0

    train([target], "fused", "numpy", cfg.ppo.n_steps * cfg.ppo.n_envs)   # first-call costs
    rows = []
    actors: dict[tuple[str, str], Any] = {}
    for update, vec_env in (("sb3", "dummy"), ("fused", "dummy"), ("sb3", "numpy"),
                            ("fused", "numpy")):
        policy, wall = train([target], update, vec_env, timesteps)
        actors[update, vec_env] = torch.cat([p.detach().reshape(-1)
                                             for p in policy.actor.parameters()])
        same = (bool(torch.equal(actors[update, vec_env], actors["sb3", vec_env]))
                if update != "sb3" else None)
        ret = float(rollout_return(policy, starts, target, system, cfg.env).mean())
        rows.append({"update": update, "vec_env": vec_env, "seconds": wall,
                     "steps_per_second": timesteps / wall, "same_policy_as_sb3": same,
                     "deterministic_return": ret})
    K = cfg.ppo.stack
    policy, wall = train([target] + stack_centers(K, system)[1:], "batched", "numpy", timesteps)
    rows.append({"update": f"batched x{K}", "vec_env": "numpy", "seconds": wall / K,
                 "steps_per_second": K * timesteps / wall, "same_policy_as_sb3": False,
                 "deterministic_return": float(rollout_return(policy, starts, target, system,
                                                              cfg.env).mean())})
    return rows


def ablation_table(rows: list[dict[str, Any]]) -> str:
    base = rows[0]["seconds"]
    lines = ["| update | vec_env | PPO s (a node) | steps/s | speed-up | det. return | policy "
             "bit-identical to update=sb3 |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        same = {True: "yes", False: "no", None: "(reference)"}[r["same_policy_as_sb3"]]
        if r["update"] == "fused" or r["update"].startswith("batched"):
            same += " (own rounding, by design)"
        lines.append(f"| {r['update']} | {r['vec_env']} | {r['seconds']:.1f} | "
                     f"{r['steps_per_second']:.0f} | x{base / r['seconds']:.2f} | "
                     f"{r['deterministic_return']:.2f} | {same} |")
    return "\n".join(lines)


def in_plane(system: System, points: Sequence[Sequence[float]]) -> list[tuple[float, ...]]:
    """Points of the system's drawn plane as states: those two coordinates set, the others at
    the box's middle (for the paper's system the points themselves)."""
    if system.state_dim == 2 and tuple(system.plane) == (0, 1):
        return [tuple(float(v) for v in p) for p in points]
    mid = (system.lo + system.hi) / 2
    out = []
    for p in points:
        x = mid.copy()
        x[list(system.plane)] = p
        out.append(tuple(float(v) for v in x))
    return out


def stack_centers(n: int, system: System) -> list[tuple[float, ...]]:
    """n fixed centers spread over the drawn plane (a ring at 0.6 of the box's half-width and
    its center), for the stack bench."""
    bound = system.scale
    ring = [(0.0, 0.0)] + [(round(0.6 * bound * math.cos(2 * math.pi * k / (n - 1)), 3),
                            round(0.6 * bound * math.sin(2 * math.pi * k / (n - 1)), 3))
                           for k in range(n - 1)]
    return in_plane(system, ring[:max(n, 1)])


def _nan_stat(fn: Any, xs: Sequence[float]) -> float:
    x = np.asarray(xs, dtype=np.float64)
    return float(fn(x)) if np.isfinite(x).any() else float("nan")


def stack_compare(centers: Sequence[Sequence[float]], system: System, cfg: NodeParams,
                  base_seed: int, audit: AuditParams) -> list[dict[str, Any]]:
    """Whole node syntheses on one core, ``update: fused`` one node at a time against
    ``update: batched`` with all centers in one stack, and the same stack warm-started
    (``init: nearest``: each center from the batched node of the nearest other center, with
    ``cfg.warm``'s budget), in the same run: wall seconds per node, and the quality of each
    (the mean deterministic return, eta and audit pass over the centers, and the least audit
    pass)."""
    seeds = [node_seed(c, base_seed) for c in centers]
    rows = []
    cold: list = []
    for update in ("fused", "batched", "warm"):
        conf = dataclasses.replace(cfg, ppo=dataclasses.replace(
            cfg.ppo, update="batched" if update == "warm" else update,
            stack=max(len(centers), 1)))
        starts = [nearest_start(centers, i, cold) for i in range(len(centers))] \
            if update == "warm" else None
        t0 = time.perf_counter()
        made = synthesize_nodes(centers, system, conf, seeds, starts=starts)
        wall = time.perf_counter() - t0
        if update == "batched":
            cold = made
        nodes = [n for n, _ in made]
        q = [_quality(n, system, audit) for n in nodes]
        rows.append({"update": update, "nodes": len(nodes), "wall": wall,
                     "wall_per_node": wall / len(nodes),
                     "ppo_per_node": float(np.mean([n.seconds["ppo"] for n in nodes])),
                     "timesteps_mean": float(np.mean([x["timesteps"] for x in q])),
                     "deterministic_return_mean": float(np.mean(
                         [x["deterministic_return"] for x in q])),
                     "eta_mean": float(np.mean([x["eta"] for x in q])),
                     # over the nodes with a ball to audit (an eta of 0 has none)
                     "audit_pass_mean": _nan_stat(np.nanmean, [x["audit_pass"] for x in q]),
                     "audit_pass_min": _nan_stat(np.nanmin, [x["audit_pass"] for x in q]),
                     "accepted": int(sum(n.accepted for n in nodes)),
                     "fallbacks": int(sum(n.fell_back for n in nodes))})
    return rows


def nearest_start(centers: Sequence[Sequence[float]], i: int, made: Sequence[tuple[Any, Any]]
                  ) -> Start:
    """The warm start of center i from the nearest other center's (node, SB3 model)."""
    d = [math.dist(centers[i], c) if j != i else math.inf for j, c in enumerate(centers)]
    j = int(np.argmin(d))
    node, model = made[j]
    return Start(f"{j:016x}", node.equilibrium,
                 {k: v.clone() for k, v in model.policy.state_dict().items()})


def stack_table(rows: list[dict[str, Any]], reference_per_node: float | None) -> str:
    base = rows[0]["wall_per_node"]
    ref = " | x reference" if reference_per_node else ""
    lines = [f"| update | nodes | wall s | s per node | PPO s per node | steps (mean) | det. "
             f"return (mean) | eta (mean) | audit pass (mean / min) | accepted | x fused{ref} |",
             "|" + "---|" * (11 + bool(reference_per_node))]
    names = {"warm": "batched, warm start"}
    for r in rows:
        x_ref = (f" | x{reference_per_node / r['wall_per_node']:.1f}"
                 if reference_per_node else "")
        lines.append(f"| {names.get(r['update'], r['update'])} | {r['nodes']} | "
                     f"{r['wall']:.1f} | "
                     f"{r['wall_per_node']:.2f} | {r['ppo_per_node']:.2f} | "
                     f"{r['timesteps_mean']:.0f} | {r['deterministic_return_mean']:.2f} | "
                     f"{r['eta_mean']:.2f} | {r['audit_pass_mean']:.3f} / "
                     f"{r['audit_pass_min']:.3f} | {r['accepted']} | "
                     f"x{base / r['wall_per_node']:.2f}{x_ref} |")
    return "\n".join(lines)


def workers_speedup(centers: Sequence[Sequence[float]], system: System, cfg: NodeParams,
                    base_seed: int, workers: Sequence[int] = (1, 2)
                    ) -> tuple[dict[int, float], bool]:
    """Wall seconds to synthesize ``centers`` with local process pools of each size, and
    whether every pool size gave the same nodes (equilibria, radii, training curves)."""
    from ..node.cache import synthesize_many
    out = {}
    fingerprints = []
    for w in workers:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            nodes = synthesize_many(centers, system, cfg, base_seed, Path(d),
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


MD_MARK = "<!-- lyapgraph bench: written by lyapgraph bench -->"   # bench.md's first line


def check_outputs(folder: Path) -> None:
    """The bench writes bench.json and bench.md into ``folder`` (which may hold other files):
    each absent or one carrying the bench's marker."""
    def ours_md(path: Path) -> bool:
        try:
            with open(path, encoding="utf-8", errors="replace") as fh:
                return fh.readline().rstrip("\n") == MD_MARK
        except OSError:
            return False

    check_output(folder, "folder", True, lambda p: True)
    check_output(folder / "bench.json", "benchmark result", False, json_of_kind("bench"))
    check_output(folder / "bench.md", "benchmark table", False, ours_md)


def run(p: Params, centers: Sequence[Sequence[float]], ablation_steps: int, compare_setups: bool,
        workers_nodes: int, echo: Any = None, stack_nodes: int = 0
        ) -> tuple[dict[str, Any], str]:
    """The whole benchmark: the PPO switches at the first center (``ablation_steps`` > 0),
    reference vs ours at every center, ``stack_nodes`` nodes fused one at a time against one
    batched stack, and ``workers_nodes`` nodes on 1 and 2 workers.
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
        if echo:
            echo(text)
    if stack_nodes:
        sc = stack_centers(stack_nodes, p.system)
        st = stack_compare(sc, p.system, p.node, p.seed + 2, p.audit)
        result["stack"] = st
        refs = [r["wall"] for r in result.get("rows", []) if r["setup"] == "reference"]
        text += (f"\n\nWhole syntheses on one core, {stack_nodes} nodes, fused one at a time "
                 f"vs one batched stack, cold and warm-started from the nearest other center's "
                 f"batched node (x reference: the reference rows' mean wall per node over "
                 f"ours):\n\n"
                 + stack_table(st, float(np.mean(refs)) if refs else None))
        if echo:
            echo(text)
    if workers_nodes:
        extra = in_plane(p.system, [(-3.0 + 1.5 * k, -1.0) for k in range(workers_nodes)])
        sp, same = workers_speedup(extra, p.system, p.node, p.seed + 1)
        result["workers_seconds"] = sp
        result["workers_same_nodes"] = same
        text += (f"\n\n{workers_nodes} nodes: 1 worker {sp[1]:.0f} s, 2 workers {sp[2]:.0f} s"
                 f" (speed-up x{sp[1] / sp[2]:.2f}); identical nodes: {same}")
    return result, text.strip()
