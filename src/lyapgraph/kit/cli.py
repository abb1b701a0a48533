"""The ``lyapgraph`` command: thin entry points that read params.yaml, call the library, write.

    lyapgraph systems                                the registered systems and their parameters
    lyapgraph node --center X.. --out DIR            one certified node (Algorithm 1)
    lyapgraph build SCENARIO --out DIR               TPC / GPC of a scenario in params.yaml
    lyapgraph query DIR --start X.. --goal X..       plan, simulate, print (graph: new goals ok)
    lyapgraph audit DIR                              the soundness audit by simulation
    lyapgraph verify DIR                             the formal verification (branch and bound)
    lyapgraph share DIR                              the box share a build brings to a goal
    lyapgraph sweep --out FILE                       node counts against rho, eta_ub, the rim
    lyapgraph spread --scenarios S.. --replicates K --out FILE   a scenario's seed spread
    lyapgraph baseline --budget-from METRICS --out DIR           one policy for the whole box
    lyapgraph notebook NB --out OUT.ipynb            execute a notebook (papermill)
    lyapgraph report TEX --out DIR                   the LaTeX report (latexmk)
    lyapgraph bench                                  the reference setup vs ours

A state (X..) is one number per coordinate of the params' system. Every command but
``systems``, ``notebook`` and ``report`` takes ``--params FILE`` (default ``params.yaml``). Bad
input ends with one line ``lyapgraph: error: ...`` and exit status 2, and leaves no
half-written output.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..core.fields import MAX_SEED, show

# Each command imports what it uses inside it, so that a command loads (and a DVC stage
# depends on) only its own part of the library (tests/test_dvc_deps.py reads these imports).


class UsageError(ValueError):
    pass


def _progress_bar(total: int | None, desc: str, unit: str, **kw: Any) -> Any:
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True, **kw)


def _range(meta: Any) -> str:
    """A field's allowed values as `lyapgraph systems` shows them: [lo, hi], (lo, hi] or the
    choices; '' where the field checks its own shape."""
    if meta.get("choices"):
        return "one of " + ", ".join(meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return ""
    left = "(" if meta.get("open_lo") or lo is None else "["
    return (f"{left}{'-inf' if lo is None else show(lo)}, "
            f"{'inf)' if hi is None else show(hi) + ']'}")


def systems_text(registry: Any) -> str:
    """Every registered system: its name and summary, its state and control coordinates,
    the two a figure draws, and each parameter with its allowed range and its doc."""
    out: list[str] = []
    for name in sorted(registry):
        cls = registry[name]
        if out:
            out.append("")
        fields = dataclasses.fields(cls)
        i, j = cls.plane
        out += [f"{name}: {cls.summary}",
                f"  state ({len(cls.state_names)}): {', '.join(cls.state_names)}",
                f"  control ({len(cls.control_names)}): {', '.join(cls.control_names)}",
                f"  drawn: {cls.state_names[i]}, {cls.state_names[j]}"
                + (f"; wraps: {', '.join(cls.state_names[k] for k in cls.wraps)}"
                   if cls.wraps else ""),
                "  parameters (params.yaml: system: {name: " + name + ", ...}):"]
        width = max((len(f.name) for f in fields), default=0)
        for f in fields:
            rng = _range(f.metadata)
            out.append(f"    {f.name:<{width}}  {f.metadata.get('doc', '')}"
                       + (f"  {rng}" if rng else ""))
    return "\n".join(out)


def cmd_systems(a: argparse.Namespace) -> int:
    from ..systems import REGISTRY, load_plugins
    load_plugins()
    print(systems_text(REGISTRY))
    return 0


def cmd_node(a: argparse.Namespace) -> int:
    from ..checks.audit import audit_node
    from ..core.params import check_point_free
    from ..core.store import check_output
    from ..node.cache import is_node_folder, save_node
    from ..node.synthesis import node_seed, synthesize_node
    from .results import read_params
    p = read_params(a.params)
    center = tuple(a.center)
    check_point_free(center, p.system, (), "--center")
    check_output(Path(a.out), "node folder", True, is_node_folder)
    bar = _progress_bar(p.node.ppo.total_timesteps, "ppo", "step", unit_scale=True,
                        mininterval=2.0)

    def progress(t: int, r: float) -> None:
        bar.update(t - bar.n)
        bar.set_postfix(reward=f"{r:.2f}")

    seed = a.seed if a.seed is not None else node_seed(center, p.seed)
    node, model = synthesize_node(center, p.system, p.node, seed, progress)
    bar.close()
    save_node(node, model, Path(a.out))
    if a.check:
        cfg = dataclasses.replace(p.audit, rollouts=a.check)
        res = audit_node(node, node.radius, p.system, cfg, np.random.default_rng(cfg.seed))
        print(f"check: {res.get('ball_pass', 0.0):.3f} of {a.check} uniform starts inside eta "
              f"converge to within {cfg.tol} of the equilibrium without leaving the ball; "
              f"sublevel set: {res.get('sublevel_pass', float('nan')):.3f}")
    print(f"node {list(center)}: equilibrium {np.round(node.equilibrium, 4).tolist()} "
          f"(offset {node.offset:.4f}), eta {node.radius:.3f}, sublevel ball "
          f"{node.sublevel_radius:.3f}, accepted {node.accepted}, final reward "
          f"{node.curve.episode_reward[-1]:.2f}, {node.synthesis_seconds:.0f} s -> {a.out}")
    return 0


def cmd_build(a: argparse.Namespace) -> int:
    from ..core.store import clean_stale, locked, write_marker
    from .results import check_build_folder, read_params, save_build
    from .workflows import BUILD_PROOFS, build, replicate, scenario_of
    p = read_params(a.params)
    scenario_of(p, a.scenario)
    p = replicate(p, a.scenario, a.replicate)
    out = Path(a.out)
    check_build_folder(out)
    with locked(out, "a build"):
        clean_stale(out)                    # what a killed run of it left half-written
        clean_stale(out / BUILD_PROOFS)
        write_marker(out, "build")
        bar = _progress_bar(None, f"build {a.scenario}", "node", mininterval=1.0)
        shown: dict[str, Any] = {}      # the postfix: the last round's counts, the proofs

        def show(**kw: Any) -> None:
            shown.update(kw)
            bar.set_postfix(shown)
        try:
            b = build(p, a.scenario, out / "nodes", on_node=lambda n: bar.update(1),
                      on_round=lambda g: show(accepted=len(g.nodes), rejected=len(g.rejected)),
                      proof_dir=out / BUILD_PROOFS,
                      on_proof=lambda what, done, total: show(**{what: f"{done}/{total}"}))
        finally:
            bar.close()
        save_build(b, out)
    m = b.metrics
    print(f"{b.scenario}: {m['nodes']} nodes ({m['rejected']} rejected, "
          f"{b.graph.info['computed_nodes']} trained now), coverage {m['coverage']:.3f}, "
          f"{m['build_seconds']:.0f} s")
    for q in m["queries"]:
        print(f"  {q['start']} -> {q['goal']}: {q['path_nodes']} nodes, reached "
              f"{q['reached']}, collided {q['collided']}, goal error {q['goal_error']:.3f}")
    return 0


def cmd_query(a: argparse.Namespace) -> int:
    from ..core.store import locked, marked, write_json
    from .results import (check_query_file, load_controller, load_runs, query_dict, read_params,
                          save_query_metrics)
    from .workflows import BUILD_PROOFS, check_query, query
    p = read_params(a.params)
    folder = Path(a.dir)
    if a.json:
        check_query_file(Path(a.json))
    graph = load_controller(folder, p)
    adds = check_query(graph, p, a.start, a.goal)
    if adds and (folder / "trajectories.json").exists():
        load_runs(folder)     # the metrics rewritten after a new goal need them: check first
    # a new goal writes its node and the controller: under the folder's lock, and a query
    # that fails takes back every node folder and proof it wrote
    with locked(folder, "a build or a query") if adds else contextlib.nullcontext(), \
            _undo_new_entries([folder / "nodes", folder / BUILD_PROOFS]):
        r, added = query(graph, p, a.start, a.goal, folder / "nodes",
                         on_new_goal=lambda g: print(f"new goal {show(list(g))}: training "
                                                     f"its node", file=sys.stderr))
        if added:   # only a query that succeeded keeps its new goal node in the controller
            save_query_metrics(graph, folder)
    print(f"path {list(r.path)} ({len(r.path)} nodes), reached {r.reached}, collided "
          f"{r.trajectory.collided}, goal error {r.trajectory.goal_error:.4f}, plan "
          f"{1e3 * r.plan_seconds:.1f} ms, simulate {1e3 * r.simulate_seconds:.0f} ms")
    if a.json:
        write_json(Path(a.json), marked(query_dict(r), "query"))
    return 0


@contextlib.contextmanager
def _undo_new_entries(folders: Sequence[Path]) -> Any:
    """On an error, remove what the block added to ``folders`` (entries that were not there
    before it, and the folders themselves when it made them), so that a failed command
    changes nothing; on success keep all."""
    import shutil
    before = {f: (set(e.name for e in f.iterdir()) if f.is_dir() else None) for f in folders}
    try:
        yield
    except BaseException:
        for f, names in before.items():
            if names is None:
                shutil.rmtree(f, ignore_errors=True)
            elif f.is_dir():
                for e in f.iterdir():
                    if e.name not in names:
                        shutil.rmtree(e, ignore_errors=True) if e.is_dir() else e.unlink()
        raise


def _checked_controller(a: argparse.Namespace, default_out: str, check_out: Any
                        ) -> tuple[Any, Path, Any, str]:
    """What audit and verify start with, all before any work: params, the output path
    (checked), the controller (checked against the params and ``--scenario``) and the
    scenario's name."""
    from .results import load_controller, read_params
    from .workflows import scenario_of
    p = read_params(a.params)
    folder = Path(a.dir)
    out = Path(a.out) if a.out else folder / default_out
    if a.scenario:
        scenario_of(p, a.scenario)
    check_out(out)
    graph = load_controller(folder, p, a.scenario)
    return p, out, graph, a.scenario or graph.info.get("scenario")


@contextlib.contextmanager
def _task_bar(desc: str, unit: str) -> Any:
    """A progress bar fed by ``progress(done, total)`` callbacks."""
    bar = _progress_bar(None, desc, unit, mininterval=1.0)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        yield progress
    finally:
        bar.close()


def cmd_audit(a: argparse.Namespace) -> int:
    from ..core.store import recover
    from .results import check_audit_file, save_audit
    from .workflows import audit_build
    p, out, graph, name = _checked_controller(a, "audit.json", check_audit_file)
    recover(out)                             # a killed run's temporaries of the file
    with _task_bar(f"audit {name}", "task") as progress:
        result = audit_build(graph, p, name, progress)
    save_audit(result, out)
    sm = result.summary
    sub = float("nan") if sm["sublevel_pass"] is None else sm["sublevel_pass"]
    print(f"{name}: ball pass {sm['ball_pass']:.3f} ({sm['ball_nodes_all_pass']}/{sm['nodes']} "
          f"nodes all pass), sublevel pass {sub:.3f} "
          f"({sm['sublevel_nodes_all_pass']}/{sm['nodes']}), edges verified "
          f"{sm['edges_verified']}/{sm['edges']}, queries reached {sm['queries_reached']}/"
          f"{sm['queries']}, random {sm['random_reached']}/{sm['random_starts']}, collisions "
          f"{sm['collisions']}"
          + (f", ellipse pass {sm['ellipsoid_pass']:.3f} ({sm['ellipsoid_nodes_all_pass']}/"
             f"{sm['nodes']})" if "ellipsoid_pass" in sm else "")
          + (f", cells pass {sm['cells_passed']}/{sm['cells_rollouts']}"
             if "cells_pass" in sm else "") + f" -> {out}")
    return 0


def cmd_share(a: argparse.Namespace) -> int:
    from ..core.params import check_point_free
    from ..core.store import read_json_object, recover
    from .results import check_share_file, save_shares, verify_report
    from .workflows import box_shares, scenario_of
    p, out, graph, name = _checked_controller(a, "share.json", check_share_file)
    if p.share is None:
        raise UsageError(f"{a.params}: share: missing (lyapgraph share reads share.*)")
    vpath = Path(a.verify) if a.verify else Path(a.dir) / "verify.json"
    verify = read_json_object(vpath)
    verify_report(verify, str(vpath))        # validated before its rows are read
    if len(verify["nodes"]) != len(graph.nodes):
        raise UsageError(f"{vpath}: proves {len(verify['nodes'])} nodes, the controller in "
                         f"{a.dir} has {len(graph.nodes)}: not its verification")
    goals = ([tuple(q.goal) for q in scenario_of(p, name).queries] if not a.goal
             else [tuple(a.goal)])
    goals = list(dict.fromkeys(tuple(float(v) for v in g) for g in goals))
    for g in goals:
        check_point_free(g, p.system, graph.obstacles, "--goal")
        if g not in graph.goals:
            raise UsageError(f"--goal {list(g)}: the controller has no node for this goal "
                             f"(its goals: {[list(k) for k in graph.goals]})")
    recover(out)
    rows = []
    first_hops: dict = {}            # a state's first hop is run once for all the goals
    for g in goals:
        with _task_bar(f"share {name} -> {list(g)}", "state") as progress:
            rows.append(box_shares(graph, verify, g, p, p.share.proved_samples,
                                   p.share.simulated_samples, p.share.seed,
                                   p.share.confidence, progress, first_hops))
    save_shares({"scenario": name, "goals": rows}, out)
    for r in rows:
        print(f"{name} -> {r['goal']}: proved {100 * r['proved']['share']:.1f}% "
              f"(>= {100 * r['proved']['lower']:.1f}%), simulated "
              f"{100 * r['simulated']['share']:.1f}%, covered {100 * r['covered']['share']:.1f}%"
              f" of the box; proved but not reached in simulation: "
              f"{r['proved_not_reached']} -> {out}")
    return 0


def cmd_sweep(a: argparse.Namespace) -> int:
    from ..core.store import check_output, json_of_kind, marked, write_json
    from ..planning.sweep import paper_fit, summarize, sweep
    from ..report.tables import PAPER
    from .results import read_params
    p = read_params(a.params)
    names = a.scenarios or [s for s in p.scenarios if s in PAPER]
    scenarios = [p.scenarios[s] for s in names if s in p.scenarios]
    if len(scenarios) != len(names):
        raise UsageError(f"unknown scenario among {names} (params has {list(p.scenarios)})")
    out = Path(a.out)
    check_output(out, "sweep result", False, json_of_kind("sweep"))
    with _task_bar("density sweep", "build") as progress:
        rows = sweep(scenarios, p.system, p.planner, p.sweep, progress)
    summary = summarize(rows)
    fit = paper_fit(summary, {s: PAPER[s]["nodes"] for s in names if s in PAPER})
    write_json(out, marked({"settings": {"eta_ub": list(p.sweep.eta_ub),
                                         "rho_step": p.sweep.rho_step,
                                         "rim": list(p.sweep.rim), "seeds": p.sweep.seeds},
                            "rows": rows, "summary": summary, "paper_fit": fit}, "sweep"))
    inside = [f for f in fit if f["inside"]]
    print(f"{len(rows)} builds; {len(inside)} settings hold every paper count inside the "
          f"seeds' range" + (f", closest: eta_ub {inside[0]['eta_ub']}, rho "
                             f"{inside[0]['rho']}, rim {inside[0]['rim']}" if inside else "")
          + f" -> {out}")
    return 0


def cmd_baseline(a: argparse.Namespace) -> int:
    from ..core.store import (check_output, folder_of_kind, locked, read_json_object, write_json,
                              write_marker)
    from .results import read_params
    from .workflows import baseline
    p = read_params(a.params)
    if a.budget is not None:
        budget = a.budget
    else:
        spent = read_json_object(Path(a.budget_from)).get("ppo_timesteps_total")
        if isinstance(spent, bool) or not isinstance(spent, int) or not 0 < spent <= 10 ** 12:
            raise UsageError(f"{a.budget_from}: no ppo_timesteps_total (a build's metrics)")
        budget = spent
    goal = tuple(p.baseline.goal)
    # every start the paper's scenarios without obstacles send to this goal
    starts = sorted({tuple(s) for sc in p.scenarios.values() if not sc.obstacles
                     for q in sc.queries if tuple(q.goal) == goal for s in q.starts})
    out = Path(a.out)
    check_output(out, "baseline folder", True, folder_of_kind("baseline"))
    with locked(out, "a baseline"):
        write_marker(out, "baseline")
        with _task_bar("baseline", "node") as progress:
            progress(0, 1)
            node, m = baseline(p, budget, out / "nodes", starts)
            progress(1, 1)
        write_json(out / "metrics.json", m)
    print(f"baseline {list(goal)}: {m['timesteps']} PPO steps (budget {budget}), eta "
          f"{m['eta']:.2f}, certified share of the box {m['certified_share']:.3f}"
          + (f", proved {m['proved_share']:.3f}" if "proved_share" in m else "")
          + f"; {m['converged_share']:.3f} of {m['box_starts']} box starts converge; queries "
          f"reached {sum(q['reached'] for q in m['queries'])}/{len(m['queries'])} -> {out}")
    return 0


def cmd_spread(a: argparse.Namespace) -> int:
    from ..core.store import check_output, json_of_kind, marked, write_json
    from .results import load_build_metrics, read_params
    from .workflows import spread
    p = read_params(a.params)
    check_output(Path(a.out), "spread result", False, json_of_kind("spread"))
    out: dict[str, Any] = {"replicates": a.replicates, "scenarios": {}}
    for s in a.scenarios:
        if s not in p.scenarios:
            raise UsageError(f"unknown scenario {s!r} (params has {list(p.scenarios)})")
        files = [Path(a.data) / s / "metrics.json"] + [
            Path(a.data) / "spread" / f"{s}-{k}" / "metrics.json"
            for k in range(1, a.replicates + 1)]
        out["scenarios"][s] = spread([load_build_metrics(f) for f in files])
        n = out["scenarios"][s]["nodes"]
        print(f"{s}: nodes {n['mean']:.1f} ({n['min']:.0f}-{n['max']:.0f}) over "
              f"{len(files)} seeds")
    write_json(Path(a.out), marked(out, "spread"))
    return 0


def cmd_verify(a: argparse.Namespace) -> int:
    from ..core.store import clean_stale, locked, recover
    from .results import check_leaves_file, check_verify_file, save_leaves, save_verify
    from .workflows import BUILD_PROOFS, proof_leaves, verify_build
    leaves = (Path(a.out).parent if a.out else Path(a.dir)) / "verify_leaves.npz"
    p, out, graph, name = _checked_controller(
        a, "verify.json", lambda o: (check_verify_file(o), check_leaves_file(leaves)))
    with _task_bar(f"verify {name}", "node") as progress, \
            locked(Path(a.dir), "a build or a verification"):      # it writes DIR/proofs
        clean_stale(Path(a.dir) / "proofs")  # what a killed run left half-written
        recover(out)
        recover(leaves)
        result = verify_build(graph, p, name, Path(a.dir) / "proofs", progress,
                              reuse=[Path(a.dir) / BUILD_PROOFS])
        # the boxes of one node's proofs, for the figure: the first query's first node
        first = next((q["path"][0] for q in result.queries if q["path"]), 0)
        save_leaves(proof_leaves(graph, p, first), leaves)
    save_verify(result, out)
    sm = result.summary
    print(f"{name}: nodes proved {sm['nodes_proved']}/{sm['nodes']} (inscribed radius median "
          f"{sm['r_in_median']:.3f}, sampled eta median {sm['eta_median']:.2f}; the paper's V "
          f"alone {sm['nodes_neural_proved']}), edges {sm['edges_proved']}/{sm['edges']}, "
          f"queries {sm['queries_proved']}/{sm['queries']}, {sm['node_seconds_median']:.1f} s "
          f"a node (median, one core) -> {out}")
    if "edges_reach_tried" in sm:
        print(f"{name}: edges proved by reach {sm['edges_reach_proved']}/"
              f"{sm['edges_reach_tried']} ({sm['reach_boxes']} boxes, "
              f"{sm['reach_seconds']:.0f} s of one core)")
    return 0


def cmd_bench(a: argparse.Namespace) -> int:
    from ..core.params import check_point_free
    from ..core.store import marked, write_json, write_text
    from . import bench
    from .results import read_params
    p = read_params(a.params)
    n = p.system.state_dim
    if len(a.center) % n:
        raise UsageError(f"--center takes states of {n} coordinates each, one after another")
    centers = [tuple(a.center[i:i + n]) for i in range(0, len(a.center), n)]
    for i, c in enumerate(centers):
        check_point_free(c, p.system, (), f"--center[{i}]")
    bench.check_outputs(Path(a.out))
    result, text = bench.run(p, centers, a.ablation_steps, a.compare, a.workers_nodes,
                             echo=lambda t: print(t, flush=True), stack_nodes=a.stack_nodes)
    print(text)
    out = Path(a.out)
    write_json(out / "bench.json", marked(result, "bench"))
    write_text(out / "bench.md", f"{bench.MD_MARK}\n{text}\n")
    return 0


def cmd_notebook(a: argparse.Namespace) -> int:
    """Execute a jupytext notebook with papermill (a DVC stage entry point)."""
    import yaml

    from ..kit import paths
    from .render import check_notebook_output, execute_notebook
    params: dict[str, Any] = {}
    for kv in a.param or []:
        k, eq, v = kv.partition("=")
        if not eq or not k.isidentifier():
            raise UsageError(f"-p {show(kv)}: expected NAME=VALUE (VALUE in YAML)")
        try:
            params[k] = yaml.safe_load(v)
        except yaml.YAMLError:
            raise UsageError(f"-p {show(kv)}: the value is not valid YAML") from None
    if not Path(a.notebook).is_file():
        raise UsageError(f"{a.notebook}: notebook not found")
    check_notebook_output(Path(a.out))
    execute_notebook(Path(a.notebook), Path(a.out), params, paths.root())
    print(f"{a.notebook} -> {a.out}")
    return 0


def cmd_report(a: argparse.Namespace) -> int:
    """Build the LaTeX report with latexmk when it is installed; say so clearly when not."""
    from .render import NO_LATEXMK, build_report, check_report_folder
    if not Path(a.tex).is_file():
        raise UsageError(f"{a.tex}: report source not found")
    check_report_folder(Path(a.out))
    pdf = build_report(Path(a.tex), Path(a.out))
    if pdf is None:
        print(f"lyapgraph report: {NO_LATEXMK.strip()}", file=sys.stderr)
    else:
        print(f"{a.tex} -> {pdf}")
    return 0


def _count(hi: int) -> Any:
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {s!r}") from None
        if not 0 <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be in [0, {hi}], got {v}")
        return v
    return parse


def _point(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {s!r}") from None
    if not np.isfinite(v):
        raise argparse.ArgumentTypeError(f"not finite: {s!r}")
    return v


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error on one line like every other error (exit status 2)."""

    def error(self, message: str) -> Any:
        self.exit(2, f"lyapgraph: error: {self.prog}: {one_line(Exception(message))}\n")


def parser() -> argparse.ArgumentParser:
    """The `lyapgraph` command: its subcommands, in three groups."""
    ap = _Parser(prog="lyapgraph", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    common = _Parser(add_help=False)
    common.add_argument("--params", default="params.yaml", help="params file (params.yaml)")

    _work_commands(sub, common)
    _check_commands(sub, common)
    _render_commands(sub)
    return ap


def _work_commands(sub: Any, common: argparse.ArgumentParser) -> None:
    """systems, node, build, query, bench: the commands that synthesize and plan."""
    sy = sub.add_parser("systems", help="list the registered systems and their parameters")
    sy.set_defaults(func=cmd_systems)

    n = sub.add_parser("node", parents=[common], help="synthesize one certified node")
    n.add_argument("--center", nargs="+", type=_point, required=True, metavar="X",
                   help="the node's centre, one number per state coordinate")
    n.add_argument("--out", required=True, help="node folder to write")
    n.add_argument("--seed", type=_count(MAX_SEED), default=None,
                   help="override the node seed (0 to 2^32 - 1)")
    n.add_argument("--check", type=_count(10 ** 6), default=0, metavar="N",
                   help="then simulate N uniform starts inside eta (audit.* settings)")
    n.set_defaults(func=cmd_node)

    b = sub.add_parser("build", parents=[common], help="build a scenario's TPC or GPC")
    b.add_argument("--replicate", type=_count(1000), default=0, metavar="K",
                   help="replicate K of the scenario: other draw and node seeds (0: as in "
                        "the params)")
    b.add_argument("scenario", help="tpc | tpc_obstacle | gpc | gpc_obstacle | ...")
    b.add_argument("--out", required=True, help="controller folder (resumable)")
    b.set_defaults(func=cmd_build)

    q = sub.add_parser("query", parents=[common], help="plan and simulate on a controller")
    q.add_argument("dir", help="controller folder written by build")
    q.add_argument("--start", nargs="+", type=_point, required=True, metavar="X",
                   help="the start state, one number per coordinate")
    q.add_argument("--goal", nargs="+", type=_point, required=True, metavar="X",
                   help="the goal state, one number per coordinate")
    q.add_argument("--json", default=None, help="also write the run here")
    q.set_defaults(func=cmd_query)

    be = sub.add_parser("bench", parents=[common],
                        help="reference SB3 setup vs ours, per stage, with quality")
    be.add_argument("--center", nargs="+", type=_point, default=[4.0, 4.0, 0.0, 0.0],
                    metavar="X", help="centers as X1 X2 [X1 X2 ...] (default 4 4 0 0)")
    be.add_argument("--ablation-steps", type=_count(10 ** 9), default=49152,
                    help="PPO steps for the per-switch timing (0: skip)")
    be.add_argument("--no-compare", dest="compare", action="store_false",
                    help="skip the reference-vs-ours synthesis (the long part)")
    be.add_argument("--workers-nodes", type=_count(64), default=0,
                    help="also time this many nodes with 1 and with 2 workers")
    be.add_argument("--stack-nodes", type=_count(256), default=0,
                    help="also time this many whole syntheses, fused one at a time against "
                         "one batched stack, on one core")
    be.add_argument("--out", default="benchmarks", help="folder for bench.json / bench.md")
    be.set_defaults(func=cmd_bench)


def _check_commands(sub: Any, common: argparse.ArgumentParser) -> None:
    """audit, baseline, spread, sweep, verify: the checks and studies of built controllers."""
    au = sub.add_parser("audit", parents=[common], help="soundness audit by simulation")
    au.add_argument("dir", help="controller folder written by build")
    au.add_argument("--scenario", default=None, help="scenario (default: the one built)")
    au.add_argument("--out", default=None, help="audit JSON (default DIR/audit.json)")
    au.set_defaults(func=cmd_audit)

    sh = sub.add_parser("share", parents=[common],
                        help="the box's share a verified graph brings to a goal: proved and "
                             "simulated")
    sh.add_argument("dir", help="controller folder written by build (with verify.json)")
    sh.add_argument("--scenario", default=None, help="scenario (default: the one built)")
    sh.add_argument("--verify", default=None, help="verification JSON (default DIR/verify.json)")
    sh.add_argument("--goal", nargs="+", type=_point, default=None, metavar="X",
                    help="one goal (default: every goal of the scenario's queries)")
    sh.add_argument("--out", default=None, help="shares JSON (default DIR/share.json)")
    sh.set_defaults(func=cmd_share)

    bl = sub.add_parser("baseline", parents=[common],
                        help="one PPO policy over the whole box, certified like a node")
    src = bl.add_mutually_exclusive_group(required=True)
    src.add_argument("--budget-from", metavar="METRICS",
                     help="a build's metrics.json: its PPO steps are the budget")
    src.add_argument("--budget", type=_count(10 ** 9), help="PPO steps")
    bl.add_argument("--out", required=True, help="folder (nodes/ and metrics.json)")
    bl.set_defaults(func=cmd_baseline)

    sp = sub.add_parser("spread", parents=[common],
                        help="summarize a scenario's builds over its replicates (seeds)")
    sp.add_argument("--scenarios", nargs="+", required=True)
    sp.add_argument("--replicates", type=_count(1000), required=True,
                    help="replicates 1..K beside the default build")
    sp.add_argument("--data", default="data", help="folder of the builds (data)")
    sp.add_argument("--out", required=True, help="JSON file to write")
    sp.set_defaults(func=cmd_spread)

    sw = sub.add_parser("sweep", parents=[common],
                        help="node counts against rho, eta_ub and the coverage rim (geometry)")
    sw.add_argument("--scenarios", nargs="+", default=None,
                    help="scenarios (default: those the paper reports)")
    sw.add_argument("--out", required=True, help="JSON file to write")
    sw.set_defaults(func=cmd_sweep)

    ve = sub.add_parser("verify", parents=[common],
                        help="prove every node's funnel, edge and query (branch and bound)")
    ve.add_argument("dir", help="controller folder written by build")
    ve.add_argument("--scenario", default=None, help="scenario (default: the one built)")
    ve.add_argument("--out", default=None, help="verification JSON (default DIR/verify.json)")
    ve.set_defaults(func=cmd_verify)


def _render_commands(sub: Any) -> None:
    """report, notebook: the figures, tables and PDF."""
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


def one_line(err: Exception, limit: int = 300) -> str:
    """An error message on one line of at most ``limit`` characters (LaTeX logs and such keep
    their detail in the file they name)."""
    text = " | ".join(line.strip() for line in str(err).splitlines() if line.strip())
    if len(text) <= limit:
        return text
    # the middle goes (a long path's), so the reason at the end stays readable
    half = (limit - 5) // 2
    return text[:half] + " ... " + text[-half:]


def _warning_line(message: Warning | str, category: type, filename: str, lineno: int,
                  line: str | None = None) -> str:
    """lyapgraph's warnings as one line each on stderr (a refused stored proof, ...)."""
    return f"lyapgraph: warning: {one_line(Exception(str(message)), 400)}\n"


INTERRUPTED = {
    "build": "finished nodes and proofs are kept, rerun to resume",
    "query": "nothing was written (a new goal's node is taken back)",
    "node": "nothing was written", "baseline": "finished nodes are kept, rerun to resume",
    "verify": "finished proofs are kept, rerun to resume",
    "sweep": "nothing was written", "spread": "nothing was written",
    "bench": "nothing was written",
}
"""What an interrupted command leaves, as its one line says (others: nothing)."""


USER_ERRORS = (("lyapgraph.core.fields", "ParamsError"), ("lyapgraph.core.store", "StoreError"),
               ("lyapgraph.planning.planner", "PlanError"),
               ("lyapgraph.kit.workflows", "WorkflowError"),
               ("lyapgraph.kit.render", "RenderError"))
"""The errors that mean bad input (one line, exit status 2), by the module that defines each."""


def _user_errors() -> tuple[type[BaseException], ...]:
    """:data:`USER_ERRORS` of the modules loaded: a command imports only what it uses, and
    an error can come only from a module it loaded."""
    return (UsageError,) + tuple(getattr(sys.modules[m], name) for m, name in USER_ERRORS
                                 if m in sys.modules)


def main(argv: Sequence[str] | None = None) -> int:
    import warnings

    from ..core.store import ProofWarning
    args = parser().parse_args(argv)
    warnings.formatwarning = _warning_line
    warnings.simplefilter("always", ProofWarning)
    try:
        return int(args.func(args) or 0)
    except _user_errors() as err:     # evaluated as the error arrives: what has loaded
        print(f"lyapgraph: error: {one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:    # a write that failed mid-way: full or vanished file system
        where = f"{err.filename}: " if err.filename else ""
        print(f"lyapgraph: error: {one_line(Exception(f'{where}{err.strerror or err}'))}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lyapgraph: interrupted; {INTERRUPTED.get(args.cmd, 'nothing was written')}",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
