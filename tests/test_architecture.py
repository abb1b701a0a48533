"""The package's layering, read from the code's own imports: no cycle, and no upward import.

``LAYERS`` is the order of the data flow (README, "Layout"): a module may import only modules
listed before it. The notebooks import only the public results, workflow and plot modules.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "lyapgraph"

LAYERS = [
    "store", "pool", "params", "system", "nets", "envs", "fastppo", "ppo", "batchppo", "lyapunov",
    "node",
    "synth", "planner", "density", "execute", "audit", "verify", "workflows", "artifacts", "plots",
    "tables",
    "render", "bench", "paths", "cli", "__main__",
]
NOTEBOOK_API = {"lyapgraph", "lyapgraph.artifacts", "lyapgraph.workflows", "lyapgraph.plots",
                "lyapgraph.tables", "lyapgraph.paths"}


def package_imports(source: str, module: str) -> set[str]:
    """The lyapgraph modules ``source`` imports (at any depth: lazy imports count too)."""
    out = set()
    for n in ast.walk(ast.parse(source)):
        if isinstance(n, ast.ImportFrom):
            if n.level == 1:          # from .x import y / from . import x
                if n.module:
                    out.add(n.module.split(".")[0])
                else:
                    out |= {a.name for a in n.names}
            elif n.module and n.module.startswith("lyapgraph."):
                out.add(n.module.split(".")[1])
            elif n.module == "lyapgraph":
                out |= {a.name for a in n.names}
        elif isinstance(n, ast.Import):
            out |= {a.name.split(".")[1] for a in n.names if a.name.startswith("lyapgraph.")}
    return out - {module}


def graph() -> dict[str, set[str]]:
    return {p.stem: package_imports(p.read_text(), p.stem) for p in PKG.glob("*.py")
            if p.stem != "__init__"}


def upward(imports: dict[str, set[str]], layers: list[str]) -> list[str]:
    """'a -> b' for every import of a module listed at or after the importer."""
    rank = {m: i for i, m in enumerate(layers)}
    return sorted(f"{m} -> {d}" for m, ds in imports.items() for d in ds
                  if d in rank and rank[d] >= rank[m])


def test_every_module_has_a_layer():
    assert set(graph()) == set(LAYERS), "add new modules to LAYERS (and the README's layout)"


def test_imports_point_only_down_the_flow():
    assert upward(graph(), LAYERS) == []


def test_the_check_catches_a_cycle_and_an_upward_import():
    fake = {"store": {"params"}, "params": {"store"}}      # a cycle is always upward somewhere
    assert upward(fake, LAYERS) == ["store -> params"]
    assert package_imports("from .cli import main\nimport lyapgraph.plots", "x") == {
        "cli", "plots"}
    assert package_imports("def f():\n    from . import system", "x") == {"system"}


@pytest.mark.parametrize("nb", sorted((ROOT / "notebooks").glob("*.py")), ids=lambda p: p.name)
def test_notebooks_use_only_the_public_api(nb):
    used = set()
    for n in ast.walk(ast.parse(nb.read_text())):
        if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("lyapgraph"):
            used.add(n.module)
            if n.module == "lyapgraph":
                used |= {f"lyapgraph.{a.name}" for a in n.names}
        elif isinstance(n, ast.Import):
            used |= {a.name for a in n.names if a.name.startswith("lyapgraph")}
    assert used <= NOTEBOOK_API, used - NOTEBOOK_API
