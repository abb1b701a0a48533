"""The lyapgraph command: bad input fails cleanly; tiny builds run end to end and resume."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from lyapgraph.kit.cli import main

from conftest import TINY


def run(*argv):
    return main([str(a) for a in argv])


def write_params(tmp_path, tiny_dict, edit):
    d = json.loads(json.dumps(tiny_dict))
    edit(d)
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def set_key(path, value):
    def edit(d):
        *head, last = path.split(".")
        for k in head:
            d = d[k]
        d[last] = value
    return edit


def test_systems_lists_every_registered_system_with_its_parameters(capsys):
    import dataclasses

    import linear_system  # noqa: F401  (registers linear3, as a user's module would)
    from lyapgraph.systems import REGISTRY
    assert run("systems") == 0
    out = capsys.readouterr().out
    assert {"paper", "linear3"} <= set(REGISTRY)
    for name, cls in REGISTRY.items():
        block = out.split(f"{name}: ", 1)[1].split("\n\n")[0]
        assert block.startswith(cls.summary)
        assert f"state ({len(cls.state_names)}): {', '.join(cls.state_names)}" in block
        assert f"control ({len(cls.control_names)}): {', '.join(cls.control_names)}" in block
        for f in dataclasses.fields(cls):
            line = [ln for ln in block.splitlines() if ln.split()[:1] == [f.name]]
            assert line and f.metadata["doc"] in line[0], (name, f.name)
    paper = out.split("paper: ", 1)[1]
    assert "control saturation |u_i| <= u_max  (0, 1000]" in paper     # open below
    linear = out.split("linear3: ", 1)[1]
    assert "rotation rate in (x1, x2)  [0, 10]" in linear             # closed below
    assert "gaussians  Gaussian bumps" in paper and "(0, 1000]" not in \
        [ln for ln in paper.splitlines() if "gaussians" in ln][0]      # its own shape


BAD_PARAMS = [
    ("node.ppo.gamma", 1.5, "node.ppo.gamma: must be <= 1, got 1.5"),
    ("node.ppo.n_envs", 0, "node.ppo.n_envs: must be >= 1"),
    ("node.ppo.total_timesteps", 2.5, "node.ppo.total_timesteps: expected an integer"),
    ("node.ppo.vec_env", "gpu", "node.ppo.vec_env: expected one of"),
    ("node.roa.bogus", 1, "node.roa.bogus: unknown key"),
    ("planner.rho", 0.3, "planner.rho: the paper requires eta_ub/2 < rho < eta_lb"),
    ("node.roa.eta_lb", 2.0, "node.roa.eta_lb: must be < eta_ub"),
    ("system.dt", -0.1, "system.dt: must be > 0, got -0.1"),
    ("planner.max_nodes", 0, "planner.max_nodes: must be >= 1"),
    ("node.ppo.vf_arch", [16], "node.ppo.vf_arch: update 'fused' runs both nets as one stack"),
    ("planner.round_stall", 10 ** 6, "planner.round_stall: must be <= stall_samples"),
    ("executor.retries", -1, "executor.retries: must be >= 0"),
    ("planner.plateau_rounds", -1, "planner.plateau_rounds: must be >= 0"),
    ("planner.plateau_rounds", 1.5, "planner.plateau_rounds: expected an integer"),
    ("scenarios.tpc_obstacle.obstacles", [{"center": [2.5, 0], "radius": 0.3,
                                           "clearance": 0.6}],
     "clearance: the paper requires alpha > eta_ub/2 + r_obs"),
    ("scenarios.tpc.queries", [{"goal": [9, 9], "starts": [[0, 0]]}], "outside the box"),
    ("scenarios.tpc_obstacle.queries", [{"goal": [2.5, 0.1], "starts": [[0, 0]]}],
     "inside the obstacle"),
]


@pytest.mark.parametrize("key,value,message", BAD_PARAMS)
def test_bad_params_name_the_key(tmp_path, tiny_dict, capsys, key, value, message):
    p = write_params(tmp_path, tiny_dict, set_key(key, value))
    assert run("node", "--center", 0, 0, "--out", tmp_path / "out", "--params", p) == 2
    err = capsys.readouterr().err
    assert err.startswith("lyapgraph: error: ") and message in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_batched_needs_whole_vector_widths(tmp_path, tiny_dict, capsys):
    def edit(d):
        d["node"]["ppo"].update(update="batched", pi_arch=[12, 8], vf_arch=[12, 8])
    p = write_params(tmp_path, tiny_dict, edit)
    assert run("node", "--center", 0, 0, "--out", tmp_path / "out", "--params", p) == 2
    assert "node.ppo.pi_arch: update 'batched' needs hidden widths that are multiples of 8" \
        in capsys.readouterr().err


def test_missing_and_malformed_params_files(tmp_path, capsys):
    assert run("node", "--center", 0, 0, "--out", tmp_path / "o",
               "--params", tmp_path / "nope.yaml") == 2
    assert "params file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("node: [unclosed\n")
    assert run("node", "--center", 0, 0, "--out", tmp_path / "o", "--params", bad) == 2
    assert "not valid YAML" in capsys.readouterr().err
    bad.write_text("- a list\n")
    assert run("node", "--center", 0, 0, "--out", tmp_path / "o", "--params", bad) == 2
    assert "expected a mapping" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_center_outside_box(tmp_path, capsys):
    assert run("node", "--center", 6, 0, "--out", tmp_path / "o", "--params", TINY) == 2
    assert "outside the box" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    with pytest.raises(SystemExit) as e:
        run("node", "--center", "abc", 0, "--out", tmp_path / "o")
    assert e.value.code == 2


def test_unknown_scenario_and_missing_controller(tmp_path, capsys):
    assert run("build", "nope", "--out", tmp_path / "b", "--params", TINY) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    assert run("query", tmp_path / "none", "--start", 0, 0, "--goal", 1, 1,
               "--params", TINY) == 2
    assert "controller.json: missing" in capsys.readouterr().err


# ------------------------------------------------------------------ end to end, tiny budgets

@pytest.fixture(scope="module")
def built_tree(tmp_path_factory):
    out = tmp_path_factory.mktemp("tree") / "tpc"
    assert run("build", "tpc", "--out", out, "--params", TINY) == 0
    return out


@pytest.fixture(scope="module")
def built_graph(tmp_path_factory):
    out = tmp_path_factory.mktemp("graph") / "gpc"
    assert run("build", "gpc", "--out", out, "--params", TINY) == 0
    return out


def test_tree_build_end_to_end(built_tree, tiny):
    c = json.loads((built_tree / "controller.json").read_text())
    m = json.loads((built_tree / "metrics.json").read_text())
    assert c["kind"] == "tree" and c["nodes"][0]["parent"] is None
    assert all(n["parent"] is not None for n in c["nodes"][1:])
    for n in c["nodes"]:
        assert (built_tree / "nodes" / n["key"] / "node.json").exists()
    assert m["nodes"] == len(c["nodes"]) and m["queries"][0]["reached"]
    assert not m["queries"][0]["collided"]
    from lyapgraph.kit.results import load_controller
    graph = load_controller(built_tree, tiny)
    assert [list(map(float, x)) for x in graph.centers] == [n["center"] for n in c["nodes"]]


def test_graph_build_and_query(built_graph, tiny, capsys, tmp_path):
    m = json.loads((built_graph / "metrics.json").read_text())
    assert m["kind"] == "graph" and m["nodes"] >= 2
    c = json.loads((built_graph / "controller.json").read_text())
    assert {tuple(g["goal"]) for g in c["goals"]} == {(1.0, 1.0), (1.4, 0.7)}
    # a start inside the goal's region needs no training and reaches it
    assert run("query", built_graph, "--start", 1.2, 1.1, "--goal", 1.0, 1.0,
               "--params", TINY, "--json", tmp_path / "q.json") == 0
    q = json.loads((tmp_path / "q.json").read_text())
    assert q["reached"] and q["path"][-1] == c["goals"][0]["node"]
    assert run("query", built_graph, "--start", 4.9, -4.9, "--goal", 1.0, 1.0,
               "--params", TINY) == 2
    assert "outside the covered region" in capsys.readouterr().err
    assert run("query", built_graph, "--start", 7, 0, "--goal", 1.0, 1.0,
               "--params", TINY) == 2
    assert "outside the box" in capsys.readouterr().err


def test_malformed_controller_json(built_tree, tmp_path, capsys):
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(built_tree, bad)
    c = json.loads((bad / "controller.json").read_text())
    c["nodes"][0]["key"] = "does-not-exist"
    (bad / "controller.json").write_text(json.dumps(c))
    assert run("query", bad, "--start", 0.2, 0.3, "--goal", 1, 1, "--params", TINY) == 2
    assert "does-not-exist" in capsys.readouterr().err
    (bad / "controller.json").write_text("{")
    assert run("query", bad, "--start", 0.2, 0.3, "--goal", 1, 1, "--params", TINY) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_killed_build_resumes_to_the_same_controller(built_tree, tmp_path):
    out = tmp_path / "tpc"
    cmd = [sys.executable, "-m", "lyapgraph", "build", "tpc", "--out", str(out),
           "--params", str(TINY)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        done = [p for p in (out / "nodes").glob("*/node.json")] if (out / "nodes").exists() \
            else []
        if done:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the build finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "controller.json").exists()
    finished = {p.parent.name for p in (out / "nodes").glob("*/node.json")}
    mtimes = {k: (out / "nodes" / k / "node.json").stat().st_mtime for k in finished}
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for k, t in mtimes.items():   # finished nodes were reused, not recomputed
        assert (out / "nodes" / k / "node.json").stat().st_mtime == t
    a = json.loads((out / "controller.json").read_text())
    b = json.loads((built_tree / "controller.json").read_text())
    for d in (a, b):   # wall-clock seconds aside
        d.pop("info")
        for r in d["rejected"]:
            r.pop("seconds")
    assert a == b
    assert not [p for p in (out / "nodes").iterdir()        # no leftovers; the cache's marker
                if p.name.startswith(".") and p.name != ".lyapgraph"]


def test_verify_proves_the_fixture_graph_and_keeps_its_proofs(tmp_path, capsys):
    import shutil
    from conftest import ROOT
    d = tmp_path / "gpc"
    shutil.copytree(ROOT / "tests" / "fixtures" / "gpc", d)
    assert run("verify", d, "--params", TINY) == 0
    v = json.loads((d / "verify.json").read_text())
    n = len(json.loads((d / "controller.json").read_text())["nodes"])
    assert v["summary"]["nodes"] == n and v["summary"]["proved_now"] == n
    proved = [n for n in v["nodes"] if n["proved"]]
    assert len(proved) == v["summary"]["nodes_proved"] >= n - 1      # the fixture's tiny nodes
    assert all(0 < n["r_in"] and (n["neural"]["proved"] or n["quadratic"]["proved"])
               for n in proved)
    assert all(n["neural"]["c0"] < n["neural"]["c"] for n in proved if n["neural"]["proved"])
    assert all(n["quadratic"]["g0"] < n["quadratic"]["g"] for n in proved
               if n["quadratic"]["proved"])
    assert all(n["r_in"] == 0 for n in v["nodes"] if not n["proved"])
    assert len(v["edges"]) == v["summary"]["edges"] and len(v["queries"]) == 3
    assert run("verify", d, "--params", TINY) == 0       # the stored proofs are reused
    again = json.loads((d / "verify.json").read_text())
    assert again["summary"]["proved_now"] == 0 and again["nodes"] == v["nodes"]
    (tmp_path / "mine.json").write_text("{}")
    assert run("verify", d, "--out", tmp_path / "mine.json", "--params", TINY) == 2
    assert "refusing to replace" in capsys.readouterr().err
