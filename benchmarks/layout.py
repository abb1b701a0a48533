"""Lines per subpackage and the longest functions of src/lyapgraph (the architecture record).

    python benchmarks/layout.py [SRC] [--json OUT]

SRC defaults to this checkout's src/lyapgraph; a flat layout (before subpackages) counts each
module as its own group. Function length is the span of its def (decorators excluded) in lines.
"""

from __future__ import annotations

import argparse
import ast
import json
from pathlib import Path


def measure(src: Path) -> dict:
    groups: dict[str, int] = {}
    funcs = []
    for path in sorted(src.rglob("*.py")):
        rel = path.relative_to(src)
        group = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        text = path.read_text()
        groups[group] = groups.get(group, 0) + len(text.splitlines())
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                funcs.append({"function": f"{rel.with_suffix('')}:{node.name}".replace("/", "."),
                              "lines": node.end_lineno - node.lineno + 1})
    funcs.sort(key=lambda f: -f["lines"])
    return {"lines": dict(sorted(groups.items())), "total": sum(groups.values()),
            "longest": funcs[:10], "over_60": sum(f["lines"] > 60 for f in funcs)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("src", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[1] / "src" / "lyapgraph")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    m = measure(args.src)
    for g, n in m["lines"].items():
        print(f"{g:24s} {n:6d}")
    print(f"{'total':24s} {m['total']:6d}")
    for f in m["longest"]:
        print(f"{f['lines']:5d}  {f['function']}")
    print(f"functions over 60 lines: {m['over_60']}")
    if args.json:
        args.json.write_text(json.dumps(m, indent=1) + "\n")


if __name__ == "__main__":
    main()
