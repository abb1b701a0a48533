"""The ``lyapgraph`` command: thin entry points that read params.yaml, call the library, write.

    lyapgraph node --center X Y --out DIR            one certified node (Algorithm 1)
    lyapgraph build SCENARIO --out DIR               TPC / GPC of a scenario in params.yaml
    lyapgraph query DIR --start X Y --goal X Y       plan, simulate, print (graph: new goals ok)

Every command takes ``--params FILE`` (default ``params.yaml``). Bad input ends with one line
``lyapgraph: error: ...`` and exit status 2, and leaves no half-written output.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .params import ParamsError, Params, check_point_free, load_params
from .planner import PlanError
from .store import StoreError


class UsageError(ValueError):
    pass


def read_params(path: str | Path) -> Params:
    """Parse and validate a params file (the only place YAML is read)."""
    import yaml
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ParamsError(f"{p}: params file not found") from None
    except OSError as err:
        raise ParamsError(f"{p}: cannot read ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ParamsError(f"{p}: not valid YAML ({str(err).splitlines()[0]})") from None
    try:
        return load_params(data)
    except ParamsError as err:
        raise ParamsError(f"{p}: {err}") from None


def _progress_bar(total: int, desc: str) -> Any:
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="step", unit_scale=True, mininterval=2.0,
                file=sys.stderr, dynamic_ncols=True)


def cmd_node(a: argparse.Namespace) -> int:
    from .node import node_seed, save_node, synthesize_node
    from .planner import synthesis_seconds
    p = read_params(a.params)
    center = (a.center[0], a.center[1])
    check_point_free(center, p.system.bound, (), "--center")
    out = Path(a.out)
    bar = _progress_bar(p.node.ppo.total_timesteps, "ppo")

    def progress(t: int, r: float) -> None:
        bar.update(t - bar.n)
        bar.set_postfix(reward=f"{r:.2f}")

    seed = a.seed if a.seed is not None else node_seed(center, p.seed)
    node, model = synthesize_node(center, p.system, p.node, seed, progress)
    bar.close()
    save_node(node, model, out)
    if a.check:
        import dataclasses

        from .audit import audit_node
        cfg = dataclasses.replace(p.audit, rollouts=a.check)
        res = audit_node(node, node.radius, p.system, cfg, np.random.default_rng(cfg.seed))
        print(f"check: {res.get('ball_pass', 0.0):.3f} of {a.check} uniform starts inside eta "
              f"converge to within {cfg.tol} of the equilibrium without leaving the ball; "
              f"sublevel set: {res.get('sublevel_pass', float('nan')):.3f}")
    print(f"node {list(center)}: equilibrium {np.round(node.equilibrium, 4).tolist()} "
          f"(offset {node.offset:.4f}), eta {node.radius:.3f}, sublevel ball "
          f"{node.sublevel_radius:.3f}, accepted {node.accepted}, final reward "
          f"{node.curve.episode_reward[-1]:.2f}, {synthesis_seconds(node):.0f} s -> {out}")
    return 0


def cmd_build(a: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .artifacts import save_controller
    from .experiments import curves_csv, metrics_of, run_queries
    from .planner import grow
    from .store import write_json, write_text
    from .synth import Synthesizer
    p = read_params(a.params)
    if a.scenario not in p.scenarios:
        raise UsageError(f"unknown scenario {a.scenario!r} (params has: "
                         f"{', '.join(p.scenarios)})")
    sc = p.scenarios[a.scenario]
    out = Path(a.out)
    bar = tqdm(desc=f"build {sc.name}", unit="node", file=sys.stderr, mininterval=1.0)
    synth = Synthesizer(p.system, p.node, p.seed, out / "nodes", p.executor,
                        on_done=lambda n: bar.update(1))

    def on_round(c: Any) -> None:
        bar.set_postfix(accepted=len(c.nodes), rejected=len(c.rejected))

    t0 = time.perf_counter()
    try:
        ctrl = grow(sc, p.system.bound, p.planner.region, p.planner, synth,
                    np.random.default_rng(sc.seed), synth.key, on_round)
    finally:
        synth.close()
        bar.close()
    ctrl.info["build_seconds"] = time.perf_counter() - t0
    ctrl.info["computed_nodes"] = synth.computed
    ctrl.info["scenario"] = sc.name
    runs = run_queries(ctrl, p.system, p.execution, p.planner.edge_weight,
                       [(s, q.goal) for q in sc.queries for s in q.starts])
    save_controller(ctrl, out)
    write_json(out / "trajectories.json", runs)
    m = metrics_of(ctrl, runs)
    reward_csv, risk_csv = curves_csv(ctrl)
    write_text(out / "reward.csv", reward_csv)
    write_text(out / "lyapunov.csv", risk_csv)
    write_json(out / "metrics.json", m)
    print(f"{sc.name}: {m['nodes']} nodes ({m['rejected']} rejected, {synth.computed} trained "
          f"now), coverage {m['coverage']:.3f}, {m['build_seconds']:.0f} s")
    for q in m["queries"]:
        print(f"  {q['start']} -> {q['goal']}: {q['path_nodes']} nodes, reached "
              f"{q['reached']}, collided {q['collided']}, goal error {q['goal_error']:.3f}")
    return 0


def cmd_query(a: argparse.Namespace) -> int:
    from .artifacts import load_controller, save_controller
    from .experiments import run_queries
    from .planner import add_goal
    from .store import write_json
    from .synth import Synthesizer
    p = read_params(a.params)
    folder = Path(a.dir)
    ctrl = load_controller(folder, p.system, p.node)
    start, goal = tuple(a.start), tuple(a.goal)
    check_point_free(start, ctrl.bound, ctrl.obstacles, "--start")
    check_point_free(goal, ctrl.bound, ctrl.obstacles, "--goal")
    if goal not in ctrl.goals:
        if ctrl.kind == "tree":
            raise UsageError(f"a tree serves only its goal {list(next(iter(ctrl.goals)))}; "
                             f"build a new tree for {list(goal)}")
        synth = Synthesizer(p.system, p.node, p.seed, folder / "nodes", p.executor)
        print(f"new goal {list(goal)}: training its node", file=sys.stderr)
        add_goal(ctrl, goal, synth, synth.key)
        save_controller(ctrl, folder)
    (r,) = run_queries(ctrl, p.system, p.execution, p.planner.edge_weight, [(start, goal)])
    if "error" in r:
        raise PlanError(r["error"])
    print(f"path {r['path']} ({len(r['path'])} nodes), reached {r['reached']}, collided "
          f"{r['collided']}, goal error {r['goal_error']:.4f}, plan {1e3 * r['plan_seconds']:.1f}"
          f" ms, simulate {1e3 * r['simulate_seconds']:.0f} ms")
    if a.json:
        write_json(Path(a.json), r)
    return 0


def cmd_audit(a: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .artifacts import load_controller
    from .audit import audit
    from .store import write_json
    p = read_params(a.params)
    folder = Path(a.dir)
    ctrl = load_controller(folder, p.system, p.node)
    name = a.scenario or ctrl.info.get("scenario")
    if name not in p.scenarios:
        raise UsageError(f"scenario {name!r} not in params (use --scenario)")
    bar = tqdm(desc=f"audit {name}", unit="task", file=sys.stderr, mininterval=1.0)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    workers = 1 if p.executor.kind == "serial" else p.executor.workers
    t0 = time.perf_counter()
    result = audit(ctrl, p.scenarios[name], p.system, p.execution, p.audit,
                   p.planner.edge_weight, progress=progress, workers=workers)
    bar.close()
    result["summary"]["seconds"] = time.perf_counter() - t0
    result["summary"]["workers"] = workers
    out = Path(a.out) if a.out else folder / "audit.json"
    write_json(out, result)
    sm = result["summary"]
    sub = float("nan") if sm["sublevel_pass"] is None else sm["sublevel_pass"]
    print(f"{name}: ball pass {sm['ball_pass']:.3f} ({sm['ball_nodes_all_pass']}/{sm['nodes']} "
          f"nodes all pass), sublevel pass {sub:.3f} "
          f"({sm['sublevel_nodes_all_pass']}/{sm['nodes']}), edges verified "
          f"{sm['edges_verified']}/{sm['edges']}, queries reached {sm['queries_reached']}/"
          f"{sm['queries']}, random {sm['random_reached']}/{sm['random_starts']}, collisions "
          f"{sm['collisions']} -> {out}")
    return 0


def cmd_bench(a: argparse.Namespace) -> int:
    from . import bench
    from .node import node_seed
    from .store import write_json, write_text
    p = read_params(a.params)
    if len(a.center) % 2:
        raise UsageError("--center takes pairs X1 X2 [X1 X2 ...]")
    if a.ablation_steps < 0 or a.workers_nodes < 0:
        raise UsageError("--ablation-steps and --workers-nodes must be >= 0")
    centers = [tuple(a.center[i:i + 2]) for i in range(0, len(a.center), 2)]
    for i, c in enumerate(centers):
        check_point_free(c, p.system.bound, (), f"--center[{i}]")
    result: dict[str, Any] = {}
    text = ""
    if a.ablation_steps:
        ab = bench.ablation(centers[0], p.system, p.node, node_seed(centers[0], p.seed),
                            a.ablation_steps)
        result["ablation"] = ab
        text += (f"PPO speed switches, {a.ablation_steps} steps at {list(centers[0])}:\n\n"
                 + bench.ablation_table(ab) + "\n\n")
        print(text, flush=True)
    if a.compare:
        rows = bench.compare(centers, p.system, p.node, p.seed, p.audit)
        text += "Node synthesis, reference (a) vs ours (b):\n\n" + bench.table(rows)
        result["rows"] = rows
    if a.workers_nodes:
        extra = [(-3.0 + 1.5 * k, -1.0) for k in range(a.workers_nodes)]
        sp, same = bench.workers_speedup(extra, p.system, p.node, p.seed + 1)
        result["workers_seconds"] = sp
        result["workers_same_nodes"] = same
        text += (f"\n\n{a.workers_nodes} nodes: 1 worker {sp[1]:.0f} s, 2 workers {sp[2]:.0f} s"
                 f" (speed-up x{sp[1] / sp[2]:.2f}); identical nodes: {same}")
    text = text.strip()
    print(text)
    out = Path(a.out)
    write_json(out / "bench.json", result)
    write_text(out / "bench.md", text + "\n")
    return 0


def cmd_notebook(a: argparse.Namespace) -> int:
    """Execute a jupytext notebook with papermill (a DVC stage entry point)."""
    import os

    import jupytext
    import papermill

    from . import paths
    src = Path(a.notebook)
    if not src.is_file():
        raise UsageError(f"{src}: notebook not found")
    params: dict[str, Any] = {}
    for kv in a.param or []:
        if "=" not in kv:
            raise UsageError(f"-p {kv!r}: expected NAME=VALUE (VALUE in YAML)")
        import yaml
        k, v = kv.split("=", 1)
        params[k] = yaml.safe_load(v)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.ipynb")
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        papermill.execute_notebook(jupytext.read(src), str(tmp), parameters=params,
                                   kernel_name="python3", language="python",
                                   cwd=str(paths.root()), progress_bar=False)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    print(f"{src} -> {out}")
    return 0


def cmd_report(a: argparse.Namespace) -> int:
    """Build the LaTeX report with latexmk when it is installed; say so clearly when not."""
    import shutil
    import subprocess

    from .store import atomic_dir
    tex = Path(a.tex)
    if not tex.is_file():
        raise UsageError(f"{tex}: report source not found")
    out = Path(a.out)
    latexmk = shutil.which("latexmk")
    with atomic_dir(out) as tmp:
        if latexmk is None:
            msg = ("latexmk not found: the PDF was not built. Every figure and table is in "
                   "paper/figures and paper/tables; install latexmk and a TeX distribution "
                   "(e.g. apt-get install latexmk texlive-latex-extra) and rerun `dvc repro`.\n")
            (tmp / "STATUS.txt").write_text(msg)
            print(f"lyapgraph report: {msg.strip()}", file=sys.stderr)
            return 0
        r = subprocess.run([latexmk, "-pdf", "-interaction=nonstopmode", "-halt-on-error",
                            f"-outdir={tmp.resolve()}", tex.name], cwd=tex.parent,
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise UsageError(f"latexmk failed on {tex} (log: {tmp}/report.log)\n"
                             + r.stdout[-2000:])
        (tmp / "STATUS.txt").write_text("built with latexmk\n")
    print(f"{tex} -> {out / tex.with_suffix('.pdf').name}")
    return 0


def _point(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {s!r}") from None
    if not np.isfinite(v):
        raise argparse.ArgumentTypeError(f"not finite: {s!r}")
    return v


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lyapgraph", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--params", default="params.yaml", help="params file (params.yaml)")

    n = sub.add_parser("node", parents=[common], help="synthesize one certified node")
    n.add_argument("--center", nargs=2, type=_point, required=True, metavar=("X1", "X2"))
    n.add_argument("--out", required=True, help="node folder to write")
    n.add_argument("--seed", type=int, default=None, help="override the node seed")
    n.add_argument("--check", type=int, default=0, metavar="N",
                   help="then simulate N uniform starts inside eta (audit.* settings)")
    n.set_defaults(func=cmd_node)

    b = sub.add_parser("build", parents=[common], help="build a scenario's TPC or GPC")
    b.add_argument("scenario", help="tpc | tpc_obstacle | gpc | gpc_obstacle | ...")
    b.add_argument("--out", required=True, help="controller folder (resumable)")
    b.set_defaults(func=cmd_build)

    q = sub.add_parser("query", parents=[common], help="plan and simulate on a controller")
    q.add_argument("dir", help="controller folder written by build")
    q.add_argument("--start", nargs=2, type=_point, required=True, metavar=("X1", "X2"))
    q.add_argument("--goal", nargs=2, type=_point, required=True, metavar=("X1", "X2"))
    q.add_argument("--json", default=None, help="also write the run here")
    q.set_defaults(func=cmd_query)

    be = sub.add_parser("bench", parents=[common],
                        help="reference SB3 setup vs ours, per stage, with quality")
    be.add_argument("--center", nargs="+", type=_point, default=[4.0, 4.0, 0.0, 0.0],
                    metavar="X", help="centers as X1 X2 [X1 X2 ...] (default 4 4 0 0)")
    be.add_argument("--ablation-steps", type=int, default=49152,
                    help="PPO steps for the per-switch timing (0: skip)")
    be.add_argument("--no-compare", dest="compare", action="store_false",
                    help="skip the reference-vs-ours synthesis (the long part)")
    be.add_argument("--workers-nodes", type=int, default=0,
                    help="also time this many nodes with 1 and with 2 workers")
    be.add_argument("--out", default="benchmarks", help="folder for bench.json / bench.md")
    be.set_defaults(func=cmd_bench)

    au = sub.add_parser("audit", parents=[common], help="soundness audit by simulation")
    au.add_argument("dir", help="controller folder written by build")
    au.add_argument("--scenario", default=None, help="scenario (default: the one built)")
    au.add_argument("--out", default=None, help="audit JSON (default DIR/audit.json)")
    au.set_defaults(func=cmd_audit)

    rp = sub.add_parser("report", help="build the LaTeX report (needs latexmk)")
    rp.add_argument("tex", help="paper/report.tex")
    rp.add_argument("--out", required=True, help="output folder (paper/build)")
    rp.set_defaults(func=cmd_report)

    nb = sub.add_parser("notebook", help="execute a jupytext notebook with papermill")
    nb.add_argument("notebook", help="notebooks/NAME.py")
    nb.add_argument("--out", required=True, help="executed .ipynb to write")
    nb.add_argument("-p", "--param", action="append", metavar="NAME=VALUE",
                    help="notebook parameter (VALUE parsed as YAML); repeatable")
    nb.set_defaults(func=cmd_notebook)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParamsError, StoreError, PlanError, UsageError) as err:
        print(f"lyapgraph: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lyapgraph: interrupted; finished nodes are kept, rerun to resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
