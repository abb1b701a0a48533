"""Write the README's results block from the committed snapshot docs/results.json.

    python scripts/readme.py [--check]

The block sits between the README's `<!-- results: ... -->` markers; `--check` only
compares, and exits 1 when the README's block is not the snapshot's."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from lyapgraph.report.tables import readme_block

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"<!-- results: generated .*?<!-- results: end -->", re.S)


def rendered(readme: str, snapshot: dict) -> str:
    block = readme_block(snapshot["scenarios"], snapshot["date"], snapshot.get("timings", []))
    if not BLOCK.search(readme):
        raise SystemExit("README.md: no results block (<!-- results: generated ... end -->)")
    return BLOCK.sub(lambda _: block, readme)


def main() -> int:
    readme = (ROOT / "README.md").read_text()
    snapshot = json.loads((ROOT / "docs" / "results.json").read_text())
    new = rendered(readme, snapshot)
    if "--check" in sys.argv[1:]:
        if new != readme:
            print("README.md: the results block differs from docs/results.json (make readme)")
            return 1
        return 0
    (ROOT / "README.md").write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
