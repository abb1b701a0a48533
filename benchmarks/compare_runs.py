"""Compare the outputs of two runs of the pipeline, file by file.

    python benchmarks/compare_runs.py OLD_CHECKOUT NEW_CHECKOUT

Every file under data/, paper/figures and paper/tables of OLD is compared with NEW's: byte
for byte first; JSON files and executed notebooks' outputs again with their timing fields
dropped; npz files by their arrays. Prints the counts and every file that still differs.
"""
import json
import re
import sys
from pathlib import Path

import numpy as np

A, B = Path(sys.argv[1]), Path(sys.argv[2])
# the keys of what a run measures of its own time
TIMING = re.compile(r"seconds|_ms$|plan_ms|wall|elapsed|duration|date|timestamp|start_time|"
                    r"end_time|^workers$|_s$|per_s|cpu")
def strip(o):
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items() if not TIMING.search(str(k))}
    if isinstance(o, list):
        return [strip(v) for v in o]
    return o
def nb_view(p):
    nb = json.loads(p.read_text())
    return [(c.get("cell_type"), c.get("source"), strip(c.get("outputs", []))) for c in nb["cells"]]
def same(a, b):
    if a.suffix == ".json":
        return strip(json.loads(a.read_text())) == strip(json.loads(b.read_text()))
    if a.suffix == ".ipynb":
        return nb_view(a) == nb_view(b)
    if a.suffix == ".npz":
        x, y = np.load(a, allow_pickle=False), np.load(b, allow_pickle=False)
        return sorted(x.files) == sorted(y.files) and all(np.array_equal(x[k], y[k]) for k in x.files)
    return a.read_bytes() == b.read_bytes()
files = sorted(p.relative_to(A) for d in ("data", "paper/figures", "paper/tables") for p in (A / d).rglob("*") if p.is_file())
newfiles = sorted(p.relative_to(B) for d in ("data", "paper/figures", "paper/tables") for p in (B / d).rglob("*") if p.is_file())
ident, exact, diff, missing = 0, 0, [], []
for f in files:
    b = B / f
    if not b.exists():
        missing.append(str(f)); continue
    if (A / f).read_bytes() == b.read_bytes():
        exact += 1; ident += 1
    elif same(A / f, b):
        ident += 1
    else:
        diff.append(str(f))
extra = sorted(set(map(str, newfiles)) - set(map(str, files)))
print(f"files before {len(files)}, after {len(newfiles)}: identical {ident} ({exact} byte for byte, {ident - exact} up to timings), differ {len(diff)}, missing {len(missing)}, new {len(extra)}")
for name, fs in (("differ", diff), ("missing", missing), ("new", extra)):
    for f in fs[:80]:
        print(name, f)
