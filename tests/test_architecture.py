"""The package's layering, read from the code's own imports: no cycle, and no upward import.

``lyapgraph.LAYERS`` is the order of the data flow: a module may import only modules listed
before it. The notebooks import only the public results, workflow and plot modules, and no
module outside ``lyapgraph.systems`` names a concrete system.
"""

import ast
from pathlib import Path

import pytest

import lyapgraph

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "lyapgraph"
LAYERS = list(lyapgraph.LAYERS)
NOTEBOOK_API = {"lyapgraph", "lyapgraph.kit.results", "lyapgraph.kit.workflows",
                "lyapgraph.report.plots", "lyapgraph.report.tables", "lyapgraph.kit.paths"}


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The dotted module (relative to lyapgraph) that ``from <level dots><name>`` names."""
    base = module.split(".") if module else []
    if not is_package:
        base = base[:-1]
    base = base[:len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([name] if name else []))


def known(target: str) -> str | None:
    """The listed module ``target`` is, or lies in (a name imported from a module)."""
    while target:
        if target in LAYERS:
            return target
        target = target.rsplit(".", 1)[0] if "." in target else ""
    return None


def package_imports(source: str, module: str, is_package: bool = False) -> set[str]:
    """The listed modules ``source`` imports (at any depth: lazy imports count too)."""
    out = set()
    for n in ast.walk(ast.parse(source)):
        targets: list[str] = []
        if isinstance(n, ast.ImportFrom):
            if n.level:
                base = resolve(module, is_package, n.level, n.module)
            elif n.module and (n.module == "lyapgraph" or n.module.startswith("lyapgraph.")):
                base = n.module[len("lyapgraph."):] if n.module != "lyapgraph" else ""
            else:
                continue
            targets = [f"{base}.{a.name}" if base else a.name for a in n.names] + [base]
        elif isinstance(n, ast.Import):
            targets = [a.name[len("lyapgraph."):] for a in n.names
                       if a.name.startswith("lyapgraph.")]
        for t in targets:
            k = known(t)
            if k is not None:
                out.add(k)
    return out - {module}


def graph() -> dict[str, set[str]]:
    out = {}
    for p in PKG.rglob("*.py"):
        name = module_name(p)
        if name and (p.name != "__init__.py" or name in LAYERS):   # a package's docstring only
            out[name] = package_imports(p.read_text(), name, p.name == "__init__.py")
    return out


def upward(imports: dict[str, set[str]], layers: list[str]) -> list[str]:
    """'a -> b' for every import of a module listed at or after the importer."""
    rank = {m: i for i, m in enumerate(layers)}
    return sorted(f"{m} -> {d}" for m, ds in imports.items() for d in ds
                  if d in rank and rank[d] >= rank[m])


def test_every_module_has_a_layer():
    assert set(graph()) == set(LAYERS), "add new modules to lyapgraph.LAYERS"
    for p in PKG.rglob("__init__.py"):      # a package not listed holds nothing but its doc
        if module_name(p) not in LAYERS and p.parent != PKG:
            body = ast.parse(p.read_text()).body
            assert len(body) == 1 and isinstance(body[0], ast.Expr), p


def test_every_subpackage_is_described_in_order():
    order = [m.split(".")[0] for m in LAYERS if "." in m]
    first = list(dict.fromkeys(order))
    assert first == [name for name, _ in lyapgraph.PACKAGES]
    assert {p.name for p in PKG.iterdir() if (p / "__init__.py").exists()} == set(first)


def test_imports_point_only_down_the_flow():
    assert upward(graph(), LAYERS) == []


def test_the_check_catches_a_cycle_and_an_upward_import():
    fake = {"core.store": {"core.params"}, "core.params": {"core.store"}}
    assert upward(fake, LAYERS) == ["core.store -> core.params"]
    assert package_imports("from ..kit.cli import main\nimport lyapgraph.report.plots",
                           "node.ppo") == {"kit.cli", "report.plots"}
    assert package_imports("def f():\n    from .. import systems", "node.ppo") == {"systems"}
    assert package_imports("from .base import System", "systems", True) == {"systems.base"}
    assert package_imports("from .envs import reward", "node.ppo") == {"node.envs"}


def test_no_module_outside_systems_names_a_concrete_system():
    concrete = {m for m in LAYERS if m.startswith("systems.") and m != "systems.base"}
    for p in PKG.rglob("*.py"):
        name = module_name(p)
        if name.startswith("systems"):
            continue
        assert not package_imports(p.read_text(), name, p.name == "__init__.py") & concrete, name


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
