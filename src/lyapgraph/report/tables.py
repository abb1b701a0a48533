"""The paper's tables as LaTeX, rendered from the parameters and metrics that actually ran."""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

from ..checks.reports import AuditSummary, VerifySummary
from ..core.params import Params


def _tabular(caption: str, label: str, header: list[str], rows: list[list[Any]],
             align: str, size: str = "", width: str = "") -> str:
    """A booktabs table; ``size``: LaTeX before the tabular (e.g. a smaller font); ``width``:
    the table's width (e.g. ``\\linewidth``), set as a tabularx whose ``X`` columns in
    ``align`` share what the others leave, so the table fits the text block by construction
    (long cells wrap; the document loads tabularx). A cell with line breaks ("\\n") is
    stacked, its lines aligned as its column is: what keeps a column of "share (count,
    bound)" cells narrow. An empty row is a little vertical space (booktabs' addlinespace)."""
    import re

    # each column's alignment: its letter, or what its >{...} prefix sets (X and p wrap left)
    cols = ["r" if "raggedleft" in pre else "c" if "centering" in pre else
            col if col in "lcr" else "l"
            for pre, col in re.findall(r"(>\{(?:[^{}]|\{[^{}]*\})*\})?([lcrX]|p\{[^}]*\})",
                                       align)]

    def cell(c: Any, k: int) -> str:
        lines = str(c).split("\n")
        if len(lines) == 1:
            return lines[0]
        a = cols[k] if k < len(cols) else "l"
        # \\relax: a line that opens with "[" is not the break's optional argument
        return f"\\begin{{tabular}}[t]{{@{{}}{a}@{{}}}}" + " \\\\\\relax ".join(lines) + \
            "\\end{tabular}"

    body = "\n".join("\\addlinespace" if not r else
                     " & ".join(cell(c, k) for k, c in enumerate(r)) + r" \\" for r in rows)
    env, arg = ("tabularx", f"{{{width}}}") if width else ("tabular", "")
    return (f"\\begin{{table}}[H]\n\\centering\n{size}\\caption{{{caption}}}\n\\label{{{label}}}\n"
            f"\\begin{{{env}}}{arg}{{@{{}}{align}@{{}}}}\n\\toprule\n{' & '.join(header)} \\\\\n"
            f"\\midrule\n{body}\n\\bottomrule\n\\end{{{env}}}\n\\end{{table}}\n")


def _sci(x: float) -> str:
    """3e-4 -> $3\\times10^{-4}$; plain numbers stay plain."""
    if x == 0 or 1e-2 <= abs(x) < 1e5:
        return f"{x:g}"
    mant, exp = f"{x:.1e}".split("e")
    mant = mant.rstrip("0").rstrip(".")
    times = "" if mant == "1" else mant + r"\times"
    return f"${times}10^{{{int(exp)}}}$"


def parameter_tables(p: Params) -> dict[str, str]:
    """tab:gaussianparams, tab:ppo_hyperparameters, tab:lyapunov_hyperparameters."""
    g = [[i + 1, a, m1, m2, s] for i, (a, m1, m2, s) in enumerate(p.system.gaussians)]
    ppo, ly, roa, env = p.node.ppo, p.node.lyapunov, p.node.roa, p.node.env
    act = {"leaky_relu": "LeakyReLU", "relu": "ReLU", "tanh": "Tanh"}[ppo.activation]
    ppo_rows = [
        ["Policy network architecture", "n - " + " - ".join(map(str, ppo.pi_arch)) + " - m"],
        ["Value network architecture", "n - " + " - ".join(map(str, ppo.vf_arch)) + " - 1"],
        ["Activation function", act], ["Learning rate", _sci(ppo.learning_rate)],
        ["Discount factor ($\\gamma$)", ppo.gamma], ["Number of epochs", ppo.n_epochs],
        ["Batch size", ppo.batch_size], ["Clip parameter ($\\epsilon$)", ppo.clip_range],
        ["Value function coefficient", ppo.vf_coef],
        ["Number of parallel environments", ppo.n_envs],
        ["Train timesteps (budget)", _sci(float(ppo.total_timesteps))],
        ["Stop at saturation (ours)", "yes" if ppo.early_stop else "no (paper)"],
        ["Rollout steps per env (SB3 default)", ppo.n_steps],
        ["Episode length / $dt$ (ours)", f"{env.episode_steps} / {p.system.dt}"],
        ["Initial-state radius (ours)", env.init_radius],
    ]
    ly_rows = [
        ["Network architecture", "n - " + " - ".join(map(str, ly.hidden)) + " - 1"],
        ["Activation functions", " - ".join(["ReLU"] * len(ly.hidden) + ["GELU"])],
        ["Optimizer", "Adam"], ["Learning rate", _sci(ly.learning_rate)],
        ["Batch size", ly.batch_size], ["Epochs", ly.epochs],
        ["Training states", f"{ly.n_samples} (uniform in {ly.sampling}, $r \\le$ "
                            f"{ly.sample_radius})"],
        ["Risk margin $m$ (ours; paper 0)", ly.margin],
        ["Lie derivative", ly.derivative.replace("_", " ")],
        ["$\\eta_{ub}$ / $\\eta_{lb}$ / $\\delta\\eta$ (ours)",
         f"{roa.eta_ub} / {roa.eta_lb} / {roa.d_eta}"],
        ["States checked per annulus", roa.n_check], ["$\\rho$ (ours)", p.planner.rho],
    ]
    return {
        "gaussians.tex": _tabular("Parameters of the potential function $h$", "tab:gaussians",
                                  ["$i$", "$a_i$", "$\\mu_{i1}$", "$\\mu_{i2}$", "$\\sigma_i$"],
                                  g, "rrrrr"),
        "ppo.tex": _tabular("PPO hyperparameters (as run)", "tab:ppo",
                            ["Hyperparameter", "Value"], ppo_rows, "ll"),
        "lyapunov.tex": _tabular("Lyapunov network and region hyperparameters (as run)",
                                 "tab:lyapunov", ["Hyperparameter", "Value"], ly_rows, "ll"),
    }


def comparison_table(metrics: Mapping[str, Mapping[str, Any]],
                     baseline: Mapping[str, Any] | None = None) -> str:
    """tab:comparison: the paper's qualitative rows with our measured numbers beside them.

    ``metrics`` maps scenario name (tpc, tpc_obstacle, gpc, gpc_obstacle) to its metrics.json;
    ``baseline``, the single-policy baseline's metrics (``lyapgraph baseline``), adds its
    column: one PPO policy for the whole box with the tree's PPO steps.
    """
    def m(s: str, key: str, fmt: str = "{}") -> str:
        v = metrics.get(s, {}).get(key)
        return "--" if v is None else fmt.format(v)

    def paths(s: str) -> str:
        q = metrics.get(s, {}).get("queries", [])
        return ", ".join(str(x["path_nodes"]) for x in q) or "--"

    def reached(s: str) -> str:
        q = metrics.get(s, {}).get("queries", [])
        return f"{sum(x['reached'] for x in q)}/{len(q)}" if q else "--"

    def goal_cost(s: str) -> str:
        v = metrics.get(s, {}).get("new_goal_seconds")
        return "--" if v is None else f"1 node ({v:.0f} s)"

    def start_ms(s: str) -> str:
        q = metrics.get(s, {}).get("queries", [])
        return f"{max(x['plan_ms'] for x in q):.1f} ms" if q else "--"

    rows = [
        ["Controller structure", "Tree", "Graph"],
        ["Node controllers", "PPO", "PPO"],
        ["Nodes: paper (no obstacle / obstacle)", "23 / 18", "37 / 37"],
        ["Nodes: ours", f"{m('tpc', 'nodes')} / {m('tpc_obstacle', 'nodes')}",
         f"{m('gpc', 'nodes')} / {m('gpc_obstacle', 'nodes')}"],
        ["Path nodes: paper", "10 / 10", "--"],
        ["Path nodes: ours", f"{paths('tpc')} / {paths('tpc_obstacle')}",
         f"{paths('gpc')} / {paths('gpc_obstacle')}"],
        ["Queries reached (ours)", f"{reached('tpc')} / {reached('tpc_obstacle')}",
         f"{reached('gpc')} / {reached('gpc_obstacle')}"],
        ["Strongly connected (ours)", "--",
         f"{m('gpc', 'strongly_connected')} / {m('gpc_obstacle', 'strongly_connected')}"],
        ["Synthesis time, node-seconds (ours)",
         f"{m('tpc', 'synthesis_seconds', '{:.0f}')} / "
         f"{m('tpc_obstacle', 'synthesis_seconds', '{:.0f}')}",
         f"{m('gpc', 'synthesis_seconds', '{:.0f}')} / "
         f"{m('gpc_obstacle', 'synthesis_seconds', '{:.0f}')}"],
        ["Directionality", "No", "Directed (not always both ways)"],
        ["Obstacle avoidance", "Yes", "Yes"],
        ["Upfront cost", "\\textbf{Low}", "High"],
        ["Initial-goal states", "1 initial to 1 goal", "\\textbf{all initial to 1 goal}"],
        ["Cost of changing goal", "rebuild the tree", f"\\textbf{{{goal_cost('gpc')}}}"],
        ["Cost of changing start", "rebuild the tree",
         f"\\textbf{{none}} (planning {start_ms('gpc')})"],
        ["Pathfinding", "none (parents)", "Dijkstra (networkx)"],
    ]
    rows.insert(7, ["Certified share of the box (ours)",
                    f"{m('tpc', 'coverage', '{:.3f}')} / {m('tpc_obstacle', 'coverage', '{:.3f}')}",
                    f"{m('gpc', 'coverage', '{:.3f}')} / {m('gpc_obstacle', 'coverage', '{:.3f}')}"])
    # every column wraps: the table is the text block's width whatever the numbers' length
    # (a build's six query paths, the baseline's certificate), never past it
    col = "\\raggedright\\arraybackslash"
    if baseline is None:
        return _tabular("Comparison of TPC and GPC: the paper's rows and our measurements",
                        "tab:comparison", ["Attribute", "TPC", "GPC"], rows,
                        f">{{{col}}}X" * 3, width="\\linewidth")
    extra = _baseline_column(baseline)
    rows = [r + [extra.get(r[0], "--")] for r in rows]
    return _tabular("Comparison of TPC, GPC and one PPO policy for the whole box: the paper's "
                    "rows and our measurements (the policy: trained from states over the whole "
                    "box with the PPO steps the tree spent, certified as a node is; its share of "
                    "box starts that converge is simulated)", "tab:comparison",
                    ["Attribute", "TPC", "GPC", "One policy"], rows, f">{{{col}}}X" * 4,
                    size="\\small\n", width="\\linewidth")


def _baseline_column(b: Mapping[str, Any]) -> dict[str, str]:
    """tab:comparison's column of the single-policy baseline, by row label."""
    q = b.get("queries", [])
    return {
        "Controller structure": "One policy", "Node controllers": "PPO",
        "Nodes: ours": "1",
        "Queries reached (ours)": f"{sum(x['reached'] for x in q)}/{len(q)} (to {b['goal']})",
        "Certified share of the box (ours)":
            f"{b['certified_share']:.3g} ($\\eta$ {b['eta']:.2f}"
            + (f"; proved $r_{{in}}$ {b['r_in']:.2f})" if "r_in" in b else ")"),
        "Synthesis time, node-seconds (ours)": f"{b['synthesis_seconds']:.0f}",
        "Upfront cost": f"{b['timesteps']:.2g} PPO steps (the tree's)",
        "Initial-goal states": f"{100 * b['converged_share']:.0f}\\% of the box to 1 goal",
    }


SPREAD_ROWS = (("nodes", "Nodes", "{:.1f}", "{:.0f}"), ("path_nodes", "Path nodes", "{:.1f}", "{:.1f}"),
               ("edges", "Edges", "{:.0f}", "{:.0f}"), ("coverage", "Coverage", "{:.3f}", "{:.3f}"),
               ("rejected", "Rejected nodes", "{:.1f}", "{:.0f}"),
               ("reward_start", "Reward, first rollout", "{:.1f}", "{:.1f}"),
               ("reward_end", "Reward, last rollout", "{:.1f}", "{:.1f}"),
               ("goal_error_max", "Largest goal error", "{:.5f}", "{:.5f}"))
"""(metric, row label, format of the mean, format of the range) of the spread table"""


def spread_table(spread: Mapping[str, Any]) -> str:
    """tab:spread: each scenario's metrics over its seeds (mean and range), beside the paper's
    numbers where it reports them; ``spread`` is ``lyapgraph spread``'s output."""
    names = list(spread["scenarios"])
    rows: list[list[Any]] = []
    for key, label, fm, fr in SPREAD_ROWS:
        cells = []
        for n in names:
            v = spread["scenarios"][n].get(key)
            # the mean, and the range stacked below it: four scenarios of "mean [min, max]"
            # side by side run past the text block
            cells.append("--" if v is None else
                         f"{fm.format(v['mean'])}\n{{\\footnotesize "
                         f"[{fr.format(v['min'])}, {fr.format(v['max'])}]}}")
        rows.append([label] + cells)
        if key in ("nodes", "path_nodes"):
            pk = "nodes" if key == "nodes" else "path"
            rows.append([f"{label}: paper"] + [str(PAPER.get(n, {}).get(pk, "--"))
                                                 for n in names])
        rows.append([])
    rows.pop()
    k = 1 + spread["replicates"]
    return _tabular(f"Every scenario over {k} seeds (the default build and {k - 1} replicates "
                    "with other draw and node seeds): mean [min, max], beside the paper's "
                    "counts; rewards are the mean over a build's nodes of the episode reward "
                    "in its first and last rollout", "tab:spread",
                    ["Metric"] + ["\\multicolumn{1}{r}{" + n.replace("_", "\\_") + "}"
                                  for n in names], rows,
                    "l" + ">{\\raggedleft\\arraybackslash}X" * len(names),
                    size="\\small\n", width="\\linewidth")


def density_table(fit: Sequence[Mapping[str, Any]], chosen: tuple[float, float, float],
                  top: int = 6) -> str:
    """The density sweep's settings closest to the paper's four counts (mean over the draw
    seeds; a check mark where the paper's count lies within the seeds' range), and the
    defaults' row wherever it ranks."""
    names = list(PAPER)
    rows = []
    picked = list(fit[:top])
    mine = [f for f in fit if (f["eta_ub"], f["rho"], f["rim"]) == tuple(chosen)]
    if mine and mine[0] not in picked:
        picked.append(mine[0])
    for f in picked:
        tag = " (default)" if (f["eta_ub"], f["rho"], f["rim"]) == tuple(chosen) else ""
        rows.append([f"{f['eta_ub']:g} / {f['rho']:g} / {f['rim']:g}{tag}"]
                    + [f"{f['nodes'][n]:.1f}" + (r" $\checkmark$" if f["inside_by"][n] else "")
                       for n in names] + [f"{100 * f['gap']:.0f}\\%"])
    return _tabular("The density sweep's settings closest to the paper's node counts "
                    f"(paper: {', '.join(str(PAPER[n]['nodes']) for n in names)}): mean nodes "
                    "over the draw seeds, $\\checkmark$ where the paper's count lies within "
                    "the seeds' range, and the mean relative gap to the paper",
                    "tab:density", ["$\\eta_{ub}$ / $\\rho$ / rim"]
                    + [n.replace("_", "\\_") for n in names] + ["gap"], rows,
                    "l" + "r" * (len(names) + 1))


def _scenario(name: str) -> str:
    """A scenario's name as a table's first cell: a verified variant's suffix on a line of
    its own, so the column stays as narrow as the paper's names."""
    base, verified = (name[:-len("_verified")], True) if name.endswith("_verified") else \
        (name, False)
    return base.replace("_", "\\_") + ("\n(verified)" if verified else "")


def audit_table(summaries: Mapping[str, AuditSummary]) -> str:
    """The audit of each scenario: rollout shares per region, edges, queries, collisions."""
    def pct(v: float | None) -> str:
        return "--" if v is None else f"{100 * v:.1f}\\%"

    def bound(lo: float | None) -> str:
        return "" if lo is None else f", $\\geq${100 * lo:.2f}\\%"

    rows = []
    for s, a in summaries.items():
        # the share, and below it the nodes where all pass and the bound (stacked: side by
        # side the two columns run past the text block)
        rows.append([_scenario(s), a.nodes,
                     f"{pct(a.ball_pass)}\n({a.ball_nodes_all_pass}{bound(a.ball_pass_lower95)})",
                     f"{pct(a.sublevel_pass)}\n({a.sublevel_nodes_all_pass}"
                     f"{bound(a.sublevel_pass_lower95)})",
                     f"{a.edges_verified}/{a.edges}" if a.edges else "--",
                     f"{a.queries_reached}/{a.queries}",
                     f"{a.random_reached}/{a.random_starts}", a.collisions])
    return _tabular("Soundness audit by closed-loop simulation: share of converging rollouts "
                    "(nodes where all pass, one-sided 95\\% lower confidence bound of the "
                    "share), edges verified, executions reached, collisions",
                    "tab:audit", ["Scenario", "Nodes", "Ball", "Sublevel", "Edges", "Queries",
                                  "Random", "Collisions"], rows, "lrrrrrrr")


def verify_table(summaries: Mapping[str, VerifySummary]) -> str:
    """The formal verification of each scenario: nodes proved (the quadratic funnel to the
    switching ball; the paper's V alone; linked), the paper's sampled claim checked as a
    proof, radii, edges, queries, tolerated disturbance and seconds a node."""
    rows = []
    for s, v in summaries.items():
        rows.append([
            _scenario(s), f"{v.nodes_proved}/{v.nodes}",
            f"{v.nodes_neural_proved} / {v.nodes_linked}",
            f"{v.claims_proved} / {v.claims_refuted} / {v.claims_undecided}",
            f"{v.r_in_median:.2f} ({v.eta_median:.1f})",
            f"{v.edges_proved}/{v.edges}", f"{v.queries_proved}/{v.queries}",
            _sci(v.delta_proved_median),
            f"{v.node_seconds_median:.1f} / {v.node_seconds_max:.1f}"])
    return _tabular("Formal verification (branch and bound): nodes proved to reach the "
                    "switching ball; proved by the paper's V alone / linked to it; the paper's "
                    "sampled ball proved / refuted / undecided; median proved radius (sampled "
                    "eta); edges and queries proved; median disturbance tolerated; CPU seconds "
                    "a node, median / max",
                    "tab:verify", ["Scenario", "Nodes", "$V$ / linked", "Ball claim",
                                   "$r_{in}$ ($\\eta$)", "Edges", "Queries", "$\\delta$",
                                   "s/node"], rows, "lrrrrrrrr",
                    size="\\footnotesize\\setlength{\\tabcolsep}{3pt}\n")


# ------------------------------------------------------------------ numbers that write themselves

PAPER = {"tpc": {"nodes": 23, "path": 10}, "tpc_obstacle": {"nodes": 18, "path": 10},
         "gpc": {"nodes": 37}, "gpc_obstacle": {"nodes": 37}}
"""The counts the paper reports (its text and figure captions)."""


def results_snapshot(metrics: Mapping[str, Mapping[str, Any]],
                     audits: Mapping[str, AuditSummary],
                     verifies: Mapping[str, VerifySummary],
                     rewards: Mapping[str, Sequence[float]] | None = None) -> dict[str, Any]:
    """What the report's text and the README's results block quote, per scenario: the build's
    counts, the audit's and the verifier's summaries (each whole, as its file holds it), and
    the mean episode reward across nodes at the start and the end of training (``rewards``:
    first and last value of the reward curve) (a plain dict, written as results.json)."""
    keep = ("nodes", "nodes_before_goals", "rejected", "synthesized", "coverage",
            "stopped_by", "build_seconds", "edges", "strongly_connected", "synthesis_seconds",
            "node_seconds_mean", "cold_nodes", "warm_nodes", "warm_fallbacks",
            "ppo_timesteps_mean_cold", "ppo_timesteps_mean_warm")
    out: dict[str, Any] = {}
    for s, m in metrics.items():
        out[s] = {"build": {k: m.get(k) for k in keep},
                  "queries": [{"path_nodes": q["path_nodes"], "reached": q["reached"],
                               "collided": q["collided"], "goal_error": q["goal_error"],
                               "goal_rest_error": q.get("goal_rest_error")}
                              for q in m.get("queries", [])],
                  "audit": dict(audits[s].stored) if s in audits else {},
                  "verify": dict(verifies[s].stored) if s in verifies else {},
                  "paper": PAPER.get(s, {})}
        if rewards and s in rewards:
            out[s]["reward"] = [float(v) for v in rewards[s]]
    return out


def _macro(scenario: str, name: str) -> str:
    return name + "".join(w.capitalize() for w in scenario.split("_"))


def numbers_tex(results: Mapping[str, Mapping[str, Any]], p: Params) -> str:
    """paper/tables/numbers.tex: every number the report's text quotes, as LaTeX macros
    (\\NodesTpc, \\QueriesProvedGpcVerified, \\EtaUb, ...), from the results snapshot and
    the params that ran."""
    lines = ["% generated by the numbers stage (lyapgraph.report.tables.numbers_tex): do not "
             "edit"]

    def put(name: str, value: Any) -> None:
        lines.append(f"\\newcommand{{\\{name}}}{{{value}}}")

    for s, r in results.items():
        _result_macros(put, s, r)
    _params_macros(put, p)
    return "\n".join(lines) + "\n"


def _result_macros(put: Callable[[str, Any], None], s: str, r: Mapping[str, Any]) -> None:
    """numbers.tex's macros of one scenario's results: build, queries, audit, proofs."""
    b, q, a, v = r["build"], r["queries"], r["audit"], r["verify"]
    put(_macro(s, "Nodes"), b["nodes"])
    put(_macro(s, "Rejected"), b["rejected"])
    put(_macro(s, "Coverage"), f"{100 * b['coverage']:.1f}\\%")
    put(_macro(s, "PathNodes"), ", ".join(str(x["path_nodes"]) for x in q) or "--")
    put(_macro(s, "Reached"), f"{sum(x['reached'] for x in q)}/{len(q)}")
    put(_macro(s, "Collisions"), sum(x["collided"] for x in q))
    if q:
        put(_macro(s, "GoalErrorMax"), f"{max(x['goal_error'] for x in q):.5f}")
        rest = [x["goal_rest_error"] for x in q if x.get("goal_rest_error") is not None]
        if rest:
            put(_macro(s, "GoalRestMax"), f"{max(rest):.4f}")
    if b.get("synthesis_seconds") is not None:
        put(_macro(s, "SynthesisSeconds"), f"{b['synthesis_seconds']:.0f}")
    # builds from before the warm start hold no counts: every node of them was cold
    put(_macro(s, "WarmNodes"), b.get("warm_nodes") or 0)
    put(_macro(s, "ColdNodes"), b.get("cold_nodes", b["nodes"]))
    put(_macro(s, "WarmFallbacks"), b.get("warm_fallbacks") or 0)
    for k, name in (("ppo_timesteps_mean_warm", "StepsWarm"),
                    ("ppo_timesteps_mean_cold", "StepsCold")):
        put(_macro(s, name), "--" if b.get(k) is None else f"{b[k]:,.0f}".replace(",", "{,}"))
    if a:
        put(_macro(s, "AuditBall"), f"{100 * a['ball_pass']:.1f}\\%")
        put(_macro(s, "AuditSublevel"), f"{100 * a['sublevel_pass']:.1f}\\%")
        if a.get("ball_pass_lower95") is not None:
            put(_macro(s, "AuditBallLower"), f"{100 * a['ball_pass_lower95']:.2f}\\%")
            put(_macro(s, "AuditBallRollouts"), f"{a['ball_passed']}/{a['ball_rollouts']}")
        put(_macro(s, "RandomReached"), f"{a['random_reached']}/{a['random_starts']}")
    if v:
        put(_macro(s, "NodesProved"), f"{v['nodes_proved']}/{v['nodes']}")
        put(_macro(s, "NeuralProved"), v["nodes_neural_proved"])
        put(_macro(s, "EdgesProved"), f"{v['edges_proved']}/{v['edges']}")
        put(_macro(s, "QueriesProved"), f"{v['queries_proved']}/{v['queries']}")
        put(_macro(s, "RadiusProved"), f"{v['r_in_median']:.2f}")
        put(_macro(s, "RadiusNeural"), f"{v['r_in_neural_median']:.2f}")
        put(_macro(s, "ClaimsProved"), v["claims_proved"])
        put(_macro(s, "DeltaProved"), _sci(v["delta_proved_median"]))
        put(_macro(s, "ProofSeconds"), f"{v['node_seconds_median']:.1f}")
        if v.get("steps_max") is not None:
            put(_macro(s, "StepsMax"), v["steps_max"])
            put(_macro(s, "NodesCertified"), v.get("nodes_certified", v["nodes_proved"]))
            put(_macro(s, "GoalHopsProved"),
                f"{v.get('goal_hops_proved', 0)}/{v.get('goal_hops', 0)}")
    if r.get("reward"):
        put(_macro(s, "RewardStart"), f"${r['reward'][0]:.1f}$")
        put(_macro(s, "RewardEnd"), f"${r['reward'][-1]:.1f}$")
    for k, val in r["paper"].items():
        put(_macro(s, "Paper" + k.capitalize()), val)


def _params_macros(put: Callable[[str, Any], None], p: Params) -> None:
    """numbers.tex's macros of the params that ran: the scenarios' points and obstacles,
    the radii, tolerances and budgets the text quotes."""
    def pt(x: Sequence[float]) -> str:
        return "$[" + ",".join(f"{v:g}" for v in x) + "]$"

    for s, sc in p.scenarios.items():
        for k, q in enumerate(sc.queries):
            tag = "" if k == 0 else "B"
            put(_macro(s, "Goal" + tag), pt(q.goal))
            put(_macro(s, "Starts" + tag), ", ".join(pt(x) for x in q.starts))
        for ob in sc.obstacles[:1]:
            put(_macro(s, "ObstacleCenter"), pt(ob.center))
            put(_macro(s, "ObstacleRadius"), f"{ob.radius:g}")
            put(_macro(s, "ObstacleClearance"), f"{ob.clearance:g}")
    put("PaperRewardStart", "$-15$")       # the paper's training curves (its figures)
    put("PaperRewardEnd", "$-5$")
    roa = p.node.roa
    put("EtaUb", f"{roa.eta_ub:g}")
    put("EtaLb", f"{roa.eta_lb:g}")
    put("Rho", f"{p.planner.rho:g}")
    put("CoverageRim", f"{p.planner.coverage_rim:g}")
    put("AimTol", f"{p.node.equilibrium.aim_tol:g}")
    put("SwitchTol", f"{p.execution.switch_tol:g}")
    put("MaxStepsPerNode", p.execution.max_steps_per_node)
    put("Umax", f"{float(max(p.system.u_bound)):g}")
    put("Bound", f"{p.system.scale:g}")
    put("Dt", f"{p.system.dt:g}")
    put("ExcludeRadius", f"{p.node.lyapunov.exclude_radius:g}")
    put("StallSamples", p.planner.stall_samples)
    put("TotalTimesteps", _sci(float(p.node.ppo.total_timesteps)))
    put("NodeInit", p.node.init)
    put("WarmBudget", f"{p.node.warm.total_timesteps:,}".replace(",", "{,}"))
    put("WarmMinSteps", f"{p.node.warm.min_timesteps:,}".replace(",", "{,}"))
    put("WarmReach", f"{p.node.warm.max_distance:g}")


def readme_block(results: Mapping[str, Mapping[str, Any]], date: str,
                 timings: Sequence[Mapping[str, Any]] = ()) -> str:
    """The README's results table (markdown) from a results snapshot, and the measured wall
    times (``timings``: records of benchmarks/repro.json: what, command, date, seconds)."""
    rows = ["| scenario | nodes (paper) | path nodes (paper) | queries reached | largest goal "
            "error | collisions | synthesis (node-s) | nodes warm / cold (fallbacks) | audit: "
            "ball / sublevel | random starts reached | proved: nodes / edges / queries |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s, r in results.items():
        b, q, a, v, pp = r["build"], r["queries"], r["audit"], r["verify"], r["paper"]
        nodes = f"{b['nodes']}" + (f" ({pp['nodes']})" if "nodes" in pp else "")
        path = ", ".join(str(x["path_nodes"]) for x in q) + (
            f" ({pp['path']})" if "path" in pp else "")
        audit = (f"{100 * a['ball_pass']:.1f}% / {100 * a['sublevel_pass']:.1f}%" if a
                 else "--")
        rand = f"{a['random_reached']}/{a['random_starts']}" if a else "--"
        proved = (f"{v['nodes_proved']}/{v['nodes']} / {v['edges_proved']}/{v['edges']} / "
                  f"{v['queries_proved']}/{v['queries']}" if v else "--")
        wall = (f"{b['synthesis_seconds']:.0f}" if b.get("synthesis_seconds") is not None
                else "--")
        err = f"{max(x['goal_error'] for x in q):.5f}" if q else "--"
        warm = (f"{b['warm_nodes']} / {b['cold_nodes']} ({b['warm_fallbacks']})"
                if b.get("warm_nodes") is not None else "--")
        rows.append(f"| {s} | {nodes} | {path} | {sum(x['reached'] for x in q)}/{len(q)} | "
                    f"{err} | {sum(x['collided'] for x in q)} | {wall} | {warm} | {audit} | "
                    f"{rand} | {proved} |")
    if timings:
        rows += ["", "| measured | wall | command | date |", "|---|---|---|---|"]
        for t in timings:
            m, sec = divmod(int(round(t["seconds"])), 60)
            rows.append(f"| {t['what']} | {m} min {sec} s | `{t['command']}` | {t['date']} |")
    return (f"<!-- results: generated by `make readme` from docs/results.json ({date}); do not "
            f"edit -->\n" + "\n".join(rows) + "\n<!-- results: end -->")


def share_table(rows: Sequence[Mapping[str, Any]], anchors: Sequence[Mapping[str, Any]],
                caption: str, label: str) -> str:
    """The box's shares a controller brings to its goal: one row per build (``rows``:
    name, torque limit, nodes, and the share.json entries proved / simulated / covered),
    then the single certificates beside them (``anchors``: name, torque limit, proved and
    simulated shares, a source); percentages with the proved share's lower bound."""
    def pct(v: Any) -> str:
        return "--" if v is None else f"{100 * float(v):.1f}\\%"
    body = []
    for r in rows:
        body.append([r["name"], f"{r['u_max']:g}", str(r["nodes"]),
                     f"{pct(r['proved']['share'])}\n($\\geq$ {pct(r['proved']['lower'])})",
                     pct(r["simulated"]["share"]), pct(r["covered"]["share"])])
    for a in anchors:
        body.append([a["name"], f"{a['u_max']:g}", str(a.get("nodes", 1)),
                     pct(a.get("proved")), pct(a.get("simulated")), "--"])
    return _tabular(caption, label, ["controller", "$u_{max}$", "nodes", "proved",
                                     "simulated", "covered"], body, "lrrrrr")


def dimension_table(rows: Sequence[Mapping[str, Any]], caption: str, label: str) -> str:
    """A system's scenarios beside the paper's 2-D ones: per scenario (``rows``: name, the
    paper's 2-D count as the paper prints it and as our 2-D build has it, this system's
    nodes and path nodes, queries reached, collisions, the audit's ball share, nodes
    proved, and where a row has them, edges and queries proved in the same cell: nodes,
    edges, queries, as ``edges_proved``, ``edges`` and ``queries_proved`` give them; the
    caption says so)."""
    def opt(v: Any) -> str:
        return "--" if v is None else str(v)

    def proved(r: Mapping[str, Any]) -> str:
        out = f"{r['nodes_proved']}/{r['nodes']}"
        if "edges_proved" in r:
            out += f", {r['edges_proved']}/{r['edges']}, {r['queries_proved']}/{r['queries']}"
        return out
    body = [[_scenario(r["name"]), opt(r.get("paper_nodes")), opt(r.get("nodes_2d")),
             str(r["nodes"]), ", ".join(str(k) for k in r["path_nodes"]) or "--",
             f"{r['reached']}/{r['queries']}", str(r["collisions"]),
             f"{100 * r['ball_pass']:.1f}\\%", proved(r)]
            for r in rows]
    return _tabular(caption, label, ["scenario", "2-D (paper)", "2-D (ours)", "nodes",
                                     "path nodes", "reached", "collisions", "audit (ball)",
                                     "proved"], body, "lrrrXrrrr", size="\\footnotesize",
                    width="\\linewidth")


def scaling_table(controlled: Sequence[Mapping[str, Any]], nodes: Sequence[Mapping[str, Any]],
                  caption: str, label: str) -> str:
    """The verifier against the state's dimension: one octave of a linear funnel's quadratic
    certificate (``controlled``: system, dim, boxes, seconds, P's condition number; one row
    per system and bound), then the pipelines' trained nodes (``nodes``: dim, nodes proved, boxes and
    seconds per node, proved radius and volume shares, as medians)."""
    body: list[list[Any]] = []
    seen = set()
    for r in controlled:
        which = (r["system"], r.get("bound", "interval"))
        if which in seen:
            continue
        seen.add(which)
        body.append([f"{r['system']}: one octave, {which[1]}", str(r["dim"]),
                     f"{r['boxes']:,}", f"{r['seconds']:.2f}", f"{r['P_condition']:.1f}",
                     "--", "--"])
    body.append([])
    for r in nodes:
        body.append([f"{r['name']}: trained nodes", str(r["dim"]),
                     f"{r['boxes_median']:,.0f}", f"{r['seconds_median']:.1f}",
                     f"{r['nodes_proved']}/{r['nodes']}",
                     f"{100 * r['radius_share_median']:.0f}\\%",
                     f"{100 * r['volume_share_median']:.1f}\\%"])
    return _tabular(caption, label, ["certificate", "$n$", "boxes", "CPU s",
                                     "cond $P$ / proved", "radius", "volume"], body,
                    "lrrrrrr", size="\\small")
