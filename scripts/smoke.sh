#!/usr/bin/env bash
# The whole pipeline through `dvc repro` on the smoke parameters (tests/tiny_params.yaml), in a
# scratch copy of the repo, then a check that every figure and table of the paper was produced.
# Usage: scripts/smoke.sh [DIR]   (DIR defaults to a new temporary folder; it is kept)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
work=${1:-$(mktemp -d -t lyapgraph-smoke.XXXXXX)}
mkdir -p "$work"
(cd "$root" && git ls-files -z --cached --others --exclude-standard) |
  (cd "$root" && xargs -0 cp --parents -t "$work" 2>/dev/null || true)
cp "$root/tests/tiny_params.yaml" "$work/params.yaml"
rm -f "$work/dvc.lock"   # the repo's lock records the default profile; smoke starts clean
cd "$work"
git init -q && git add -A && git -c user.name=smoke -c user.email=smoke@localhost commit -qm smoke
export MPLBACKEND=Agg LYAPGRAPH_ROOT="$work"
start=$(date +%s)
dvc repro
echo "smoke: dvc repro took $(( $(date +%s) - start )) s in $work"
missing=0
for f in fig_system fig_trv fig_grv fig_t fig_to fig_gf fig_gof fig_gv fig_audit fig_verify; do
  [ -s "paper/figures/$f.png" ] || { echo "smoke: missing paper/figures/$f.png"; missing=1; }
done
for t in gaussians ppo lyapunov comparison audit verify; do
  [ -s "paper/tables/$t.tex" ] || { echo "smoke: missing paper/tables/$t.tex"; missing=1; }
done
[ -s paper/build/STATUS.txt ] || { echo "smoke: the report stage left no status"; missing=1; }
# every executed notebook holds its figures inline, not only paper/figures
python - <<'PY' || missing=1
import json, pathlib, sys
bare = [p.name for p in sorted(pathlib.Path("data/notebooks").glob("*.ipynb"))
        if not any("image/png" in o.get("data", {}) for c in json.loads(p.read_text())["cells"]
                   for o in c.get("outputs", []))]
if bare:
    sys.exit(f"smoke: executed notebooks without an inline figure: {', '.join(bare)}")
PY
dvc metrics show > /dev/null
dvc plots show --out plots_html > /dev/null
[ -s plots_html/index.html ] || { echo "smoke: dvc plots show made no page"; missing=1; }
second=$(dvc repro 2>&1)
echo "$second" | grep -q "Data and pipelines are up to date" ||
  { echo "smoke: a second dvc repro was not a no-op:"; echo "$second"; missing=1; }
[ $missing -eq 0 ] && echo "smoke: all figures and tables produced; second repro is a no-op"
exit $missing
