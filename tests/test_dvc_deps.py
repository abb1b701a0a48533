"""DVC reruns a stage only when one of its deps changed, so a stage's deps must cover every
module its command imports. This recomputes, from the source, the transitive imports of each
stage's command (the ``lyapgraph`` subcommand, and for a notebook stage the notebook's own
imports) and checks that the stage's ``src/`` deps hold every one of those files.

The closure is static and errs on the side of more: every import in a module counts, at its
top or inside a function, whether or not a given run reaches it; only ``kit/cli.py`` is read
per command (its module level, ``main``, ``parser``, the command's function and the helpers
these name), since each command imports what it uses inside its own function.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import ROOT

SRC = ROOT / "src"
PIPELINES = (ROOT / "dvc.yaml", ROOT / "systems" / "dvc.yaml")


def file_of(module: str) -> Path | None:
    """The source file of a lyapgraph module or package, or None if there is none."""
    p = SRC.joinpath(*module.split("."))
    if (p / "__init__.py").is_file():
        return p / "__init__.py"
    return p.with_suffix(".py") if p.with_suffix(".py").is_file() else None


def _package(path: Path) -> str:
    """The package a file's relative imports start from (its folder; '' outside src/)."""
    if SRC not in path.parents:
        return ""
    return ".".join(path.relative_to(SRC).parts[:-1])


def imports(path: Path, nodes: list[ast.AST] | None = None) -> set[str]:
    """The lyapgraph modules named by every import in ``path`` (or in ``nodes`` of it), at
    module level or inside functions; ``from a import b`` names a and, where b is a module,
    a.b."""
    tree = ast.parse(path.read_text())
    pkg = _package(path).split(".")
    out: set[str] = set()
    for n in (x for t in (nodes if nodes is not None else [tree]) for x in ast.walk(t)):
        if isinstance(n, ast.Import):
            out |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:
                base = ".".join(pkg[:len(pkg) - n.level + 1] + ([n.module] if n.module else []))
            out.add(base)
            out |= {f"{base}.{a.name}" for a in n.names}
    return {m for m in out if m.split(".")[0] == "lyapgraph" and file_of(m)}


def closure(modules: set[str], done: set[str] = frozenset()) -> set[str]:
    """``modules``, the packages above them (importing a.b runs a/__init__.py) and everything
    they import, transitively; ``done``: modules already accounted for."""
    seen, todo = set(done), list(modules)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        parts = m.split(".")
        todo += [".".join(parts[:k]) for k in range(1, len(parts))]
        todo += imports(file_of(m))
    return seen


def command_closure(cmd: str) -> set[str]:
    """The modules ``lyapgraph <cmd>`` can import: kit/cli.py's module level, ``main``,
    ``parser``, ``cmd_<cmd>`` and the functions of kit/cli.py these name (other commands'
    functions only as parser's dispatch targets, never run), and their closure."""
    path = file_of("lyapgraph.kit.cli")
    tree = ast.parse(path.read_text())
    funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert f"cmd_{cmd}" in funcs, f"kit/cli.py has no cmd_{cmd}"
    top = [n for n in tree.body if not isinstance(n, ast.FunctionDef)]
    todo = ["main", "parser", f"cmd_{cmd}"] + [x.id for n in top for x in ast.walk(n)
                                                if isinstance(x, ast.Name) and x.id in funcs]
    run: set[str] = set()
    while todo:
        f = todo.pop()
        if f in run or (f.startswith("cmd_") and f != f"cmd_{cmd}"):
            continue
        run.add(f)
        todo += [x.id for x in ast.walk(funcs[f]) if isinstance(x, ast.Name) and x.id in funcs]
    used = imports(path, top + [funcs[f] for f in run]) | {"lyapgraph.kit"}
    return closure(used, {"lyapgraph.kit.cli"}) | {"lyapgraph.kit.cli"}


def commands(cmd: str) -> list[list[str]]:
    """A stage's command line as its commands (split at ``&&``), each without a leading
    ``env NAME=VALUE ...``."""
    out = []
    for part in cmd.split("&&"):
        words = part.split()
        if words and words[0] == "env":
            words = words[1:]
            while words and "=" in words[0]:
                words = words[1:]
        out.append(words)
    return out


def stage_closure(cmd: str) -> set[Path]:
    """The source files a stage's command runs: ``lyapgraph SUB ...`` and, for ``lyapgraph
    notebook NB``, the notebook's imports (the kernel runs them); ``python SCRIPT``: the
    script's imports."""
    mods: set[str] = set()
    for words in commands(cmd):
        if words[0] == "python":
            mods |= closure(imports(ROOT / words[1]))
            continue
        assert words[0] == "lyapgraph", cmd
        mods |= command_closure(words[1])
        if words[1] == "notebook":
            mods |= closure(imports(ROOT / words[2]))
    return {file_of(m) for m in mods if file_of(m) is not None}


def stages(pipeline: Path) -> dict[str, tuple[str, list[str]]]:
    """name -> (command, deps) of every stage, the deps as paths from the repository's root
    (a stage's paths are its wdir's); a foreach stage's by its first item."""
    out = {}
    for name, st in yaml.safe_load(pipeline.read_text())["stages"].items():
        body = st.get("do", st)
        wdir = (pipeline.parent / body.get("wdir", ".")).resolve()
        items = st.get("foreach")
        item = (next(iter(items)) if isinstance(items, dict) else items[0]) if items else None
        cmd = " ".join(body["cmd"].split())
        if item is not None:
            cmd = cmd.replace("${item}", str(item)).replace("${key}", str(item))
        deps = [d if isinstance(d, str) else next(iter(d)) for d in body.get("deps", [])]
        out[name] = (cmd, [(wdir / d).relative_to(ROOT).as_posix() for d in deps])
    return out


def covered(path: Path, deps: list[str]) -> bool:
    rel = path.relative_to(ROOT).as_posix()
    return any(rel == d.rstrip("/") or rel.startswith(d.rstrip("/") + "/") for d in deps)


@pytest.mark.parametrize("pipeline", PIPELINES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_stage_depends_on_every_module_its_command_imports(pipeline):
    for name, (cmd, deps) in stages(pipeline).items():
        if not all(w[0] in ("lyapgraph", "python") for w in commands(cmd)):
            continue
        missing = sorted(f.relative_to(ROOT).as_posix() for f in stage_closure(cmd)
                         if not covered(f, deps))
        assert not missing, f"{pipeline.name}: stage {name} ({cmd}) lacks deps {missing}"
        for d in deps:     # no stale source path (a module moved away): DVC would fail on it
            assert not d.startswith("src/") or (ROOT / d).exists(), f"{name}: {d} is missing"


def test_a_figure_change_does_not_rerun_the_builds_audits_or_proofs():
    st = stages(ROOT / "dvc.yaml")
    for name in ("build", "build_verified", "audit", "verify"):
        cmd, deps = st[name]
        assert not covered(SRC / "lyapgraph" / "report" / "plots.py", deps), name
        assert not covered(SRC / "lyapgraph" / "kit" / "render.py", deps), name
    # and the figures' stages do depend on the figure code
    for name in ("system", "tree", "graph", "funnel", "audit_report", "verify_report"):
        assert covered(SRC / "lyapgraph" / "report" / "plots.py", st[name][1]), name


def test_the_closure_holds_what_a_command_really_imports():
    """The static closure against a real run's sys.modules (a command that runs in a blink)."""
    code = ("import json, sys; from lyapgraph.kit.cli import main; main(['systems']); "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('lyapgraph'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True)
    loaded = set(json.loads(r.stdout.strip().splitlines()[-1]))
    assert loaded <= command_closure("systems"), loaded - command_closure("systems")
    assert "lyapgraph.node.ppo" not in loaded      # a listing trains nothing
