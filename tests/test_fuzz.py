"""Bad input of every kind: one line ``lyapgraph: error: ...``, exit 2, nothing written, nothing
removed. The params of the tiny profile with each numeric field broken, every stored file of a
fixture controller damaged, output paths that belong to the user or cannot be written, and the
cases that once lost data, hung or changed state."""

import dataclasses
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import typing
from pathlib import Path

import pytest
import torch
import yaml

from lyapgraph.core import params as P
from lyapgraph.systems import REGISTRY
from lyapgraph.core import store
from lyapgraph.kit.cli import main

from conftest import ROOT, TINY

FIX = Path(__file__).parent / "fixtures"
TINY_DICT = yaml.safe_load(TINY.read_text())


def snapshot(root: Path) -> dict[str, str]:
    """Every file under ``root`` with a hash of its bytes: what 'nothing changed' compares."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def fails_cleanly(capsys, argv, root: Path, *needles: str) -> str:
    """Run the CLI; assert exit 2, a single 'lyapgraph: error:' line (naming ``needles``), no
    traceback, and no file under ``root`` written, changed or removed."""
    before = snapshot(root)
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:      # argparse's usage errors
        rc = e.code
    err = capsys.readouterr().err
    # progress bars of work that ran before a late failure are not error lines
    lines = [ln for ln in err.splitlines() if ln.strip() and not re.search(r"\[\d+:\d+", ln)]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("lyapgraph: error: "), err
    assert "Traceback" not in err and "np.float64" not in err and len(lines[0]) < 400
    for n in needles:
        assert n in lines[0], lines[0]
    assert snapshot(root) == before
    return lines[0]


# ------------------------------------------------------------------------- params fields

def numeric_fields():
    """(dotted key, lo, hi, open_lo, is int) of every number in params.yaml, nested fields
    and the lists of layer widths included."""
    sections = {"system": REGISTRY["paper"], "node.env": P.EnvParams, "node.ppo": P.PPOParams,
                "node.lyapunov": P.LyapunovParams, "node.roa": P.RoAParams,
                "node.equilibrium": P.EquilibriumParams, "planner": P.PlannerParams,
                "execution": P.ExecutionParams, "executor": P.ExecutorParams,
                "audit": P.AuditParams, "verify": P.VerifyParams, "sweep": P.SweepParams,
                "baseline": P.BaselineParams}
    out = [("seed", 0, P.MAX_SEED, False, True), ("scenarios.tpc.seed", 0, P.MAX_SEED, False,
                                                   True)]
    for prefix, cls in sections.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if hints[f.name] in (int, float):
                lo, hi, open_lo = P.field_range(cls, f.name)
                assert hi is not None, f"{prefix}.{f.name} has no upper bound"
                out.append((f"{prefix}.{f.name}", lo, hi, open_lo, hints[f.name] is int))
    out += [("node.ppo.pi_arch.0", 1, 4096, False, True),
            ("node.lyapunov.hidden.0", 1, 4096, False, True),
            ("system.gaussians.0.3", 0, 1e3, True, False),
            ("sweep.eta_ub.0", 0, 1e3, True, False), ("sweep.rim.0", 0, 1e3, False, False)]
    return out


FIELDS = numeric_fields()


def edited(key: str, value) -> dict:
    d = json.loads(json.dumps(TINY_DICT))
    *head, last = key.split(".")
    node = d
    for k in head:
        node = node[int(k)] if isinstance(node, list) else node[k]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return d


def bad_values(lo, hi, open_lo, is_int):
    vals = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf"), "string": "x",
            "above": hi * 2 + 1}
    if lo is not None:
        vals["below"] = lo if open_lo else lo - 1
    if is_int:
        vals["fraction"] = (lo or 0) + 1.5
    return vals


CASES = [(key, name, v) for key, lo, hi, op, is_int in FIELDS
         for name, v in bad_values(lo, hi, op, is_int).items()]


@pytest.mark.parametrize("key,name,value", CASES, ids=[f"{k}={n}" for k, n, _ in CASES])
def test_every_numeric_field_refuses_bad_values(tmp_path, capsys, key, name, value):
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump(edited(key, value)))
    shown = key.replace(".0.3", "[0].sigma").replace(".0", "[0]")
    fails_cleanly(capsys, ["build", "tpc", "--params", f, "--out", tmp_path / "out"], tmp_path,
                  shown)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text,needle", [
    (b"seed: 0\n\xff\xfe bad bytes\n", "not a UTF-8 text file"),
    (b"a: &a [1, 1, 1, 1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b]"
     b"\nd: &d [*c, *c, *c, *c, *c, *c]\nseed: [*d, *d, *d, *d, *d, *d]\n", "unknown top-level"),
    (b"seed: 0\nseed: 1\n", "given twice"),
])
def test_malformed_params_files(tmp_path, capsys, text, needle):
    f = tmp_path / "p.yaml"
    f.write_bytes(text)
    fails_cleanly(capsys, ["build", "tpc", "--params", f, "--out", tmp_path / "o"], tmp_path,
                  needle)


@pytest.mark.parametrize("edit,needle", [
    (lambda d: d["scenarios"]["tpc"].__setitem__("obstacles", 5), "tpc.obstacles"),
    (lambda d: d["node"]["lyapunov"].__setitem__("hidden", [[1] * 6] * 6), "hidden[0]"),
    (lambda d: d["node"]["ppo"].__setitem__("pi_arch", [8] * 40), "at most 16"),
    (lambda d: d["scenarios"].__setitem__("../x", d["scenarios"]["tpc"]), "scenario name"),
    (lambda d: d["scenarios"]["tpc"]["queries"][0].__setitem__("goal", [1e9, 0]), "goal[0]"),
])
def test_malformed_params_structure(tmp_path, capsys, edit, needle):
    d = json.loads(json.dumps(TINY_DICT))
    edit(d)
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump(d))
    fails_cleanly(capsys, ["build", "tpc", "--params", f, "--out", tmp_path / "o"], tmp_path,
                  needle)


# ---------------------------------------------------------------------- stored files damaged

@pytest.fixture
def graph_dir(tmp_path):
    shutil.copytree(FIX / "gpc", tmp_path / "gpc")
    return tmp_path / "gpc"


@pytest.fixture
def tree_dir(tmp_path):
    shutil.copytree(FIX / "tpc", tmp_path / "tpc")
    return tmp_path / "tpc"


def first_node(folder: Path) -> Path:
    key = json.loads((folder / "controller.json").read_text())["nodes"][0]["key"]
    return folder / "nodes" / key


STORED = ["controller.json", "node.json", "actor.pt", "lyapunov.pt"]
DAMAGE = ["truncated", "empty", "wrong type"]


def damage(folder: Path, name: str, how: str) -> None:
    path = folder / name if name == "controller.json" else first_node(folder) / name
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[:len(data) // 2])
    elif how == "empty":
        path.write_bytes(b"")
    elif name.endswith(".json"):
        path.write_text("[]")
    else:
        torch.save([torch.zeros(2)], path)     # a tensor list, not a state dict


@pytest.mark.parametrize("name", STORED)
@pytest.mark.parametrize("how", DAMAGE)
def test_damaged_stored_files(graph_dir, tmp_path, capsys, name, how):
    damage(graph_dir, name, how)
    fails_cleanly(capsys, ["query", graph_dir, "--start", 1.3, 1.2, "--goal", 1.0, 1.0,
                           "--params", TINY], tmp_path)
    fails_cleanly(capsys, ["audit", graph_dir, "--out", tmp_path / "a.json", "--params", TINY],
                  tmp_path)


def edit_json(path: Path, fn) -> None:
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


def test_a_parent_cycle_is_refused_not_followed(tree_dir, tmp_path, capsys):
    edit_json(tree_dir / "controller.json", lambda d: d["nodes"][0].__setitem__("parent", 1))
    fails_cleanly(capsys, ["query", tree_dir, "--start", 0.2, 0.3, "--goal", 1, 1,
                           "--params", TINY], tmp_path, "one root")
    edit_json(tree_dir / "controller.json", lambda d: (d["nodes"][0].__setitem__("parent", None),
                                                       d["nodes"][1].__setitem__("parent", 1)))
    fails_cleanly(capsys, ["query", tree_dir, "--start", 0.2, 0.3, "--goal", 1, 1,
                           "--params", TINY], tmp_path, "earlier node")


@pytest.mark.parametrize("edit,needle", [
    (lambda d: d.__setitem__("bound", -5), "bound -5"),
    (lambda d: d["nodes"][0].__setitem__("key", "../../../gpc/nodes/252304acfaaf9bb7"),
     "node cache key"),
    (lambda d: d.__setitem__("nodes", None), "nodes must be"),
    (lambda d: d["goals"][0].__setitem__("node", 7), "goals[0]"),
    (lambda d: d.__setitem__("edges", []), "edges do not match"),
    (lambda d: d["nodes"][1].__setitem__("parent", 0), "no parent"),
])
def test_tampered_controller(graph_dir, tmp_path, capsys, edit, needle):
    edit_json(graph_dir / "controller.json", edit)
    msg = fails_cleanly(capsys, ["query", graph_dir, "--start", 1.3, 1.2, "--goal", 1.0, 1.0,
                                 "--params", TINY], tmp_path, needle)
    assert "--5" not in msg


@pytest.mark.parametrize("top", ["[]", "null", "3"])
def test_controller_json_of_the_wrong_type(graph_dir, tmp_path, capsys, top):
    (graph_dir / "controller.json").write_text(top)
    fails_cleanly(capsys, ["audit", graph_dir, "--params", TINY], tmp_path, "JSON object")


@pytest.mark.parametrize("field,value,needle", [
    ("radius", 1e308, "radius"), ("radius", float("nan"), "radius"),
    ("equilibrium", [0.0, float("inf")], "equilibrium"), ("seed", -3, "seed"),
    ("accepted", "yes", "accepted"), ("lyapunov_loss", [1.0, float("nan")], "lyapunov_loss"),
])
def test_stored_node_values_are_checked(graph_dir, tmp_path, capsys, field, value, needle):
    edit_json(first_node(graph_dir) / "node.json", lambda d: d.__setitem__(field, value))
    fails_cleanly(capsys, ["query", graph_dir, "--start", 1.3, 1.2, "--goal", 1.0, 1.0,
                           "--params", TINY], tmp_path, needle)


def test_nan_weights_and_a_pickle_payload_are_refused(graph_dir, tmp_path, capsys):
    path = first_node(graph_dir) / "actor.pt"
    sd = torch.load(path, weights_only=True)
    sd["0.weight"][0, 0] = float("nan")
    torch.save(sd, path)
    fails_cleanly(capsys, ["query", graph_dir, "--start", 1.3, 1.2, "--goal", 1.0, 1.0,
                           "--params", TINY], tmp_path, "NaN")
    torch.save({"0.weight": Path("x")}, path)      # any object that needs unpickling
    msg = fails_cleanly(capsys, ["query", graph_dir, "--start", 1.3, 1.2, "--goal", 1.0, 1.0,
                                 "--params", TINY], tmp_path, "refused")
    assert "weights_only=False" not in msg


def test_a_controller_built_with_other_params_is_refused(graph_dir, tmp_path, capsys):
    d = json.loads(json.dumps(TINY_DICT))
    d["node"]["lyapunov"]["epochs"] = 21
    f = tmp_path / "other.yaml"
    f.write_text(yaml.safe_dump(d))
    fails_cleanly(capsys, ["query", graph_dir, "--start", 1.3, 1.2, "--goal", 1.0, 1.0,
                           "--params", f], tmp_path, "other node parameters")
    fails_cleanly(capsys, ["audit", graph_dir, "--scenario", "tpc", "--params", TINY], tmp_path,
                  "scenario tpc is a tree")


def test_the_fixtures_match_the_tiny_params(tiny):
    """The committed fixtures load under today's tiny params (node keys, scenario); when a
    change alters what a node computes this fails: rerun scripts/make_fixtures.sh."""
    from lyapgraph.kit.results import load_controller
    for name in ("tpc", "gpc"):
        assert load_controller(FIX / name, tiny).info["scenario"] == name


# --------------------------------------------------------------------------- output paths

def test_outputs_the_user_owns_are_never_replaced(tree_dir, tmp_path, capsys):
    own = tmp_path / "mine"
    own.mkdir()
    (own / "v.txt").write_text("precious")
    (own / "thesis.tex").write_text("\\documentclass{article}")
    (own / "data.json").write_text('{"mine": 1}')
    (own / "nb.ipynb").write_text('{"cells": [], "metadata": {}}')
    cases = [
        ["node", "--center", 1, 1, "--out", own / "v.txt"],
        ["node", "--center", 1, 1, "--out", own],
        ["node", "--center", 1, 1, "--out", tree_dir],              # a built controller
        ["build", "tpc", "--out", own],
        ["build", "tpc", "--out", "."],
        ["report", ROOT / "paper" / "report.tex", "--out", own],
        ["audit", tree_dir, "--out", own / "data.json"],
        ["audit", tree_dir, "--out", own],                          # a folder for a file
        ["query", tree_dir, "--start", 0.2, 0.3, "--goal", 1, 1, "--json", own / "data.json"],
        ["query", tree_dir, "--start", 0.2, 0.3, "--goal", 1, 1, "--json", own],
        ["notebook", ROOT / "notebooks" / "system.py", "--out", own / "nb.ipynb"],
        ["bench", "--center", 0, 0, "--out", own / "v.txt"],
    ]
    for argv in cases:
        extra = [] if argv[0] in ("report", "notebook") else ["--params", TINY]
        fails_cleanly(capsys, argv + extra, tmp_path, "refusing to replace")


@pytest.mark.parametrize("cmd", ["node", "build", "audit", "query"])
def test_unwritable_output_paths_are_refused_before_any_work(tree_dir, tmp_path, capsys, cmd):
    out = Path("/proc/lyapgraph-test/out")
    argv = {"node": ["node", "--center", 1, 1, "--out", out],
            "build": ["build", "tpc", "--out", out],
            "audit": ["audit", tree_dir, "--out", out / "a.json"],
            "query": ["query", tree_dir, "--start", 0.2, 0.3, "--goal", 1, 1, "--json",
                      out / "q.json"]}[cmd]
    fails_cleanly(capsys, argv + ["--params", TINY], tmp_path, "cannot write here")


def test_a_full_file_system_leaves_no_partial_output(tree_dir, tmp_path, capsys, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(store.os, "fsync", full)
    fails_cleanly(capsys, ["audit", tree_dir, "--out", tmp_path / "a.json", "--params", TINY],
                  tmp_path, "No space left")
    assert not any(".tmp." in p.name for p in tmp_path.iterdir())


def test_a_second_build_into_a_locked_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "b"
    out.mkdir()
    fd = os.open(out / ".lyapgraph.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.write(fd, b"4242\n")
        fails_cleanly(capsys, ["build", "tpc", "--out", out, "--params", TINY], tmp_path,
                      "process 4242")
    finally:
        os.close(fd)


def test_json_outputs_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        store.write_json(tmp_path / "x.json", {"a": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "x.json").stat().st_mode & 0o777 == 0o644


# --------------------------------------------------------------- commands and their flags

@pytest.mark.parametrize("argv,needle", [
    (["node", "--center", 1, 1, "--seed", -1], "--seed"),
    (["node", "--center", 1, 1, "--check", -5], "--check"),
    (["node", "--center", "nan", 1], "not finite"),
    (["notebook", "notebooks/system.py", "-p", "start=[1,"], "not valid YAML"),
    (["notebook", "notebooks/system.py", "-p", "noequals"], "NAME=VALUE"),
    (["notebook", "notebooks/nope.py"], "notebook not found"),
    (["query", TINY, "--start", 0, 0, "--goal", 1, 1], "not a controller folder"),
    (["build", "nope"], "unknown scenario"),
])
def test_bad_flags(tmp_path, capsys, argv, needle):
    out = ["--out", tmp_path / "o"] if argv[0] in ("node", "build", "notebook") else []
    extra = [] if argv[0] == "notebook" else ["--params", TINY]
    fails_cleanly(capsys, argv + out + extra, tmp_path, needle)


def test_a_failed_query_changes_nothing(graph_dir, tmp_path, capsys):
    # a new goal far from an uncovered start: refused before its node is trained
    fails_cleanly(capsys, ["query", graph_dir, "--start", -4.9, -4.9, "--goal", 0.5, 0.5,
                           "--params", TINY], tmp_path, "outside the covered region")


def test_a_notebook_page_the_user_owns_beside_out_is_not_replaced(tmp_path):
    """The executed notebook's HTML page is written beside --out: a file of the user's there
    stops the run before any work."""
    from lyapgraph.kit.render import check_notebook_output
    from lyapgraph.core.store import StoreError
    mine = tmp_path / "nb.html"
    mine.write_text("<html>my notes</html>")
    with pytest.raises(StoreError, match="refusing to replace"):
        check_notebook_output(tmp_path / "nb.ipynb")
    assert mine.read_text() == "<html>my notes</html>"


# ------------------------------------------- issue #24: ownership, atomicity, bounded input

def test_folders_and_files_are_ours_only_by_marker(tree_dir, tmp_path, capsys):
    """Names and keys are no evidence: a folder holding only what a report or a build would
    hold, and a JSON file with exactly a verification's keys, are the user's."""
    d = tmp_path / "d"
    d.mkdir()
    for name in ("STATUS.txt", "thesis.pdf", "defense.log"):
        (d / name).write_text("mine")
    run1 = tmp_path / "run1"
    run1.mkdir()
    (run1 / "metrics.json").write_text('{"nodes": 3}')
    g = tmp_path / "g.json"
    g.write_text('{"summary": {}, "nodes": [], "edges": [], "queries": []}')
    cases = [["report", ROOT / "paper" / "report.tex", "--out", d],
             ["build", "tpc", "--out", run1, "--params", TINY],
             ["verify", tree_dir, "--out", g, "--params", TINY],
             ["spread", "--scenarios", "tpc", "--replicates", 1, "--out", g, "--params", TINY],
             ["sweep", "--out", g, "--params", TINY],
             ["baseline", "--budget", 100, "--out", run1, "--params", TINY]]
    for argv in cases:
        fails_cleanly(capsys, argv, tmp_path, "refusing to replace")


def test_verify_checks_its_side_file_before_any_work(tree_dir, tmp_path, capsys):
    np_file = tmp_path / "verify_leaves.npz"
    np_file.write_bytes(b"my array")
    fails_cleanly(capsys, ["verify", tree_dir, "--out", tmp_path / "v.json", "--params", TINY],
                  tmp_path, "verify_leaves.npz", "refusing to replace")


def test_no_output_is_written_over_or_through_a_link(tree_dir, tmp_path, capsys):
    target = tmp_path / "mine.json"
    target.write_text('{"lyapgraph": {"kind": "audit"}}')     # even one that looks ours
    (tmp_path / "link.json").symlink_to(target)
    fails_cleanly(capsys, ["audit", tree_dir, "--out", tmp_path / "link.json",
                           "--params", TINY], tmp_path, "symbolic link")


def test_a_kill_between_the_two_renames_is_undone_at_the_next_start(tmp_path):
    """Where the atomic exchange is not available: the path gone, the old copy under its
    temporary name; the next run puts it back before it replaces it, and leaves nothing."""
    out = tmp_path / "build"
    old = tmp_path / ".build.old.abc123"
    old.mkdir()
    (old / "x").mkdir()
    (old / "x" / "f").write_text("old")
    (tmp_path / ".build.tmp.zzz").mkdir()                   # a killed run's half folder
    store.recover(out)
    assert (out / "f").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["build"]


def test_a_folder_is_replaced_in_one_exchange(tmp_path, monkeypatch):
    out = tmp_path / "r"
    out.mkdir()
    (out / "f").write_text("old")
    seen = []
    real = store._exchange

    def spy(a, b):
        ok = real(a, b)
        seen.append(ok)
        assert (out / "f").read_text() == "new"               # one step: new in place
        return ok
    monkeypatch.setattr(store, "_exchange", spy)
    with store.atomic_dir(out) as tmp:
        (tmp / "f").write_text("new")
    assert seen == [True] and (out / "f").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_leftovers_of_killed_writers_are_cleaned_by_the_next_run(tree_dir, tmp_path):
    (tree_dir / ".controller.json.tmp.x1").write_text("half")
    (tree_dir / "proofs").mkdir()
    (tree_dir / "proofs" / ".0123456789abcdef.json.tmp.y2").write_text("half")
    (tmp_path / ".v.json.tmp.z3").write_text("half")
    assert main(["verify", str(tree_dir), "--out", str(tmp_path / "v.json"),
                 "--params", str(TINY)]) == 0
    assert not list(tree_dir.glob("proofs/.*.tmp.*")) and not list(tmp_path.glob(".v.json*"))
    assert not (tree_dir / ".lyapgraph.lock").exists()


def test_a_query_whose_new_goal_node_is_rejected_changes_nothing(graph_dir, tmp_path, capsys):
    """The goal at the box's corner gets a node whose radius is 0: rejected, and its node
    folder and the folder's lock are gone with the failure."""
    before = snapshot(tmp_path)
    assert main(["query", str(graph_dir), "--start", "4.5", "4.5", "--goal", "4.95", "4.95",
                 "--params", str(TINY)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("new goal [4.95, 4.95]: training")        # its progress
    assert err[-1].startswith("lyapgraph: error: ") and "was rejected" in err[-1]
    assert snapshot(tmp_path) == before and not (graph_dir / ".lyapgraph.lock").exists()
    assert sorted(p.name for p in (graph_dir / "nodes").iterdir()) == sorted(
        p.name for p in (FIX / "gpc" / "nodes").iterdir())


@pytest.mark.parametrize("digits", [400, 5000])
def test_wide_integers_are_refused(tree_dir, tmp_path, capsys, digits):
    wide = "9" * digits
    p = tmp_path / "p.yaml"
    p.write_text(TINY.read_text().replace("seed: 0", f"seed: {wide}", 1))
    fails_cleanly(capsys, ["audit", tree_dir, "--params", p], tmp_path, f"{digits} digits")
    c = tree_dir / "controller.json"
    c.write_text(c.read_text().replace('"format": 1', f'"format": {wide}', 1))
    fails_cleanly(capsys, ["audit", tree_dir, "--params", TINY], tmp_path, "digits")


def test_deep_nesting_is_refused_in_every_format(tree_dir, tmp_path, capsys):
    p = tmp_path / "p.yaml"
    p.write_text("seed: " + "[" * 100_000)
    fails_cleanly(capsys, ["audit", tree_dir, "--params", p], tmp_path, "nested")
    c = tree_dir / "controller.json"
    d = json.loads(c.read_text())
    d["info"]["deep"] = "@"
    c.write_text(json.dumps(d).replace('"@"', "[" * 100_000 + "]" * 100_000))
    fails_cleanly(capsys, ["audit", tree_dir, "--params", TINY], tmp_path, "nested")


def test_params_that_are_not_a_regular_file_are_refused(tree_dir, tmp_path, capsys):
    fails_cleanly(capsys, ["audit", tree_dir, "--params", "/dev/zero"], tmp_path,
                  "not a regular file")


def test_a_controller_of_a_million_copies_is_refused_at_once(tree_dir, tmp_path, capsys):
    import time
    c = tree_dir / "controller.json"
    d = json.loads(c.read_text())
    d["nodes"] = [dict(d["nodes"][0], id=i) for i in range(20_000)]
    c.write_text(json.dumps(d))
    t0 = time.perf_counter()
    fails_cleanly(capsys, ["query", tree_dir, "--start", 0.2, 0.3, "--goal", 1, 1,
                           "--params", TINY], tmp_path, "repeats nodes[0]")
    assert time.perf_counter() - t0 < 10


@pytest.mark.parametrize("bad", ['[1, 2]', '{"nodes": "many", "queries": []}',
                                 '{"nodes": 3, "queries": [{"path_nodes": "x"}]}'])
def test_malformed_metrics_are_refused_by_spread_and_baseline(tmp_path, capsys, bad):
    data = tmp_path / "data"
    (data / "tpc").mkdir(parents=True)
    (data / "tpc" / "metrics.json").write_text(bad)
    fails_cleanly(capsys, ["spread", "--scenarios", "tpc", "--replicates", 0, "--data", data,
                           "--out", tmp_path / "s.json", "--params", TINY], tmp_path,
                  "metrics.json")
    if bad.startswith("["):
        fails_cleanly(capsys, ["baseline", "--budget-from", data / "tpc" / "metrics.json",
                               "--out", tmp_path / "b", "--params", TINY], tmp_path,
                      "metrics.json")


def test_messages_quote_plain_numbers_and_stay_short(tree_dir, tmp_path, capsys):
    msg = fails_cleanly(capsys, ["query", tree_dir, "--start", 5, 5, "--goal", 1, 1,
                                 "--params", TINY], tmp_path, "[5, 5]")
    assert "np." not in msg
    long = tmp_path / ("x" * 4000) / "a.json"
    msg = fails_cleanly(capsys, ["audit", tree_dir, "--out", long, "--params", TINY],
                        tmp_path, " ... ")
    assert len(msg) < 400


def test_ctrl_c_ends_every_command_with_130_and_one_line(tree_dir, capsys, monkeypatch):
    from lyapgraph.kit import workflows

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(workflows, "audit", interrupted)
    assert main(["audit", str(tree_dir), "--params", str(TINY)]) == 130
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("lyapgraph")]
    assert err == ["lyapgraph: interrupted; nothing was written"]


def test_a_build_folder_as_dvc_pull_brings_it_is_ours(tree_dir, tmp_path, capsys):
    """A fresh clone's `dvc pull` brings the tracked outputs (the marked node cache, the
    marked proofs, the verification's boxes) but not the folder's own marker: every entry
    carrying a marker makes it ours; one file of the user's beside them does not."""
    from lyapgraph.kit.results import check_build_folder
    from lyapgraph.core.store import StoreError
    assert main(["verify", str(tree_dir), "--params", str(TINY)]) == 0
    for name in (".lyapgraph", "controller.json", "trajectories.json", "metrics.json"):
        (tree_dir / name).unlink()
    (tree_dir / "nodes" / ".lyapgraph").write_text('{"kind": "node cache"}')
    check_build_folder(tree_dir)                     # nodes/, proofs/, the .npz, the JSONs
    (tree_dir / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="refusing to replace"):
        check_build_folder(tree_dir)
