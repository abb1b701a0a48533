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
dvc repro studies/dvc.yaml:sweep   # the one study the default notebooks draw from (tiny here)
git add data/sweep studies/dvc.lock  # kept in git, as a user keeps a study's result
git -c user.name=smoke -c user.email=smoke@localhost commit -qm "smoke: the tiny sweep"
dvc repro
echo "smoke: dvc repro took $(( $(date +%s) - start )) s in $work"
missing=0
for f in fig_system fig_trv fig_grv fig_t fig_to fig_gf fig_gof fig_gv fig_audit fig_verify fig_funnel fig_density; do
  [ -s "paper/figures/$f.png" ] || { echo "smoke: missing paper/figures/$f.png"; missing=1; }
done
for t in gaussians ppo lyapunov comparison audit verify numbers density; do
  [ -s "paper/tables/$t.tex" ] || { echo "smoke: missing paper/tables/$t.tex"; missing=1; }
done
[ -s paper/build/STATUS.txt ] || { echo "smoke: the report stage left no status"; missing=1; }
# the report's PDF: built wherever TeX is (CI requires it), its text holds the generated
# numbers and every figure is embedded
if [ -s paper/build/report.pdf ]; then
  python - <<'PY' || missing=1
import re, subprocess, sys
text = " ".join(subprocess.run(["pdftotext", "paper/build/report.pdf", "-"], check=True,
                               capture_output=True, text=True).stdout.split())
macros = dict(re.findall(r"\\newcommand\{\\(\w+)\}\{([^}]*)\}", open("paper/tables/numbers.tex").read()))
want = {k: macros[k].replace("\\%", "%") for k in ("NodesTpc", "NodesGpc", "EdgesProvedGpcVerified",
                                                   "QueriesProvedGpcVerified", "AuditBallTpc")}
lost = [f"{k}={v}" for k, v in want.items() if v not in text]
figures = len(re.findall(r"\\includegraphics", open("paper/report.tex").read()))
listing = subprocess.run(["pdfimages", "-list", "paper/build/report.pdf"], check=True,
                         capture_output=True, text=True).stdout.splitlines()[2:]
images = sum(line.split()[2] == "image" for line in listing)
if lost or images < figures:
    sys.exit(f"smoke: report.pdf misses numbers {lost} or figures ({images} of {figures})")
print(f"smoke: report.pdf holds the generated numbers and all {figures} figures")
PY
  # the pages as a reader sees them: every page rasterised, nothing drawn outside the text
  # block (the report stage already refuses an overfull box in LaTeX's log)
  python scripts/margins.py paper/build/report.pdf --log paper/build/report.log || missing=1
elif [ "${LYAPGRAPH_REQUIRE_PDF:-0}" = 1 ]; then
  echo "smoke: no report.pdf, and this run requires one"; missing=1
fi
# every executed notebook that draws holds its figures inline, not only paper/figures
python - <<'PY' || missing=1
import json, pathlib, sys
def cells(p):
    return json.loads(p.read_text())["cells"]
bare = [p.name for p in sorted(pathlib.Path("data/notebooks").glob("*.ipynb"))
        if any("savefig" in "".join(c["source"]) for c in cells(p))
        and not any("image/png" in o.get("data", {}) for c in cells(p)
                    for o in c.get("outputs", []))]
pageless = [p.name for p in pathlib.Path("data/notebooks").glob("*.ipynb")
            if not p.with_suffix(".html").is_file()]
if bare or pageless:
    sys.exit(f"smoke: executed notebooks without an inline figure: {', '.join(bare)}; "
             f"without an HTML page: {', '.join(pageless)}")
PY
dvc metrics show > /dev/null
dvc plots show --out plots_html > /dev/null
[ -s plots_html/index.html ] || { echo "smoke: dvc plots show made no page"; missing=1; }
second=$(dvc repro 2>&1)
echo "$second" | grep -q "Data and pipelines are up to date" ||
  { echo "smoke: a second dvc repro was not a no-op:"; echo "$second"; missing=1; }
[ $missing -eq 0 ] && echo "smoke: all figures and tables produced; second repro is a no-op"

# the pendulum (systems/): a tiny node trained, certified and proved on its tiny params
lyapgraph build swing_up --params tests/tiny_pendulum.yaml --out pendulum_smoke
lyapgraph verify pendulum_smoke --params tests/tiny_pendulum.yaml
lyapgraph share pendulum_smoke --params tests/tiny_pendulum.yaml
python - <<'PY' || missing=1
import json, sys
v = json.load(open("pendulum_smoke/verify.json"))
m = json.load(open("pendulum_smoke/metrics.json"))
s = v["summary"]
share = json.load(open("pendulum_smoke/share.json"))["goals"][0]
if not (m["nodes"] >= 1 and s["nodes_proved"] >= 1 and m["queries"][0]["reached"]
        and share["proved"]["share"] <= share["covered"]["share"]):
    sys.exit(f"smoke: the tiny pendulum node was not trained, certified and proved: {s}")
print(f"smoke: the tiny pendulum node is proved ({s['nodes_proved']}/{s['nodes']}, "
      f"r_in {s['r_in_median']:.3f})")
PY

# the inertial robot (4-D): a tiny node trained and certified, its query reached, its proof
# attempted in 4-D and its start's first hop tried by reach (benchmarks/README.md measures both)
lyapgraph build line --params tests/tiny_robot.yaml --out robot_smoke
lyapgraph verify robot_smoke --params tests/tiny_robot.yaml
python - <<'PY' || missing=1
import json, sys
v = json.load(open("robot_smoke/verify.json"))
m = json.load(open("robot_smoke/metrics.json"))
row = v["nodes"][0]
if not (m["nodes"] >= 1 and m["queries"][0]["reached"] and len(m["queries"][0]["start"]) == 4
        and row["boxes"] > 0 and row["quadratic"]["stopped_by"]):
    sys.exit(f"smoke: the tiny robot node was not trained, certified and tried: {row}")
hop = v["queries"][0].get("first_hop") or {}    # reach_boxes > 0: the start's run tried
if hop.get("by") not in ("set", "reach") or (hop["proved"] and not hop["steps"] >= 0):
    sys.exit(f"smoke: the tiny robot query's first hop was not tried by reach: {hop}")
print(f"smoke: the tiny 4-D robot node reaches its goal; its proof: "
      f"{'proved' if row['proved'] else row['quadratic']['stopped_by']} ({row['boxes']} boxes); "
      f"its first hop by {hop['by']}: {'proved' if hop['proved'] else hop.get('reason')}")
PY

# JupyterLab in a real (headless) browser: explore.py opens as a notebook and renders
browser=$(command -v chromium || command -v chromium-browser || true)
if [ -n "$browser" ] && command -v jupyter > /dev/null; then
  settings="$(python -c 'import sys; print(sys.prefix)')/share/jupyter/lab/settings"
  mkdir -p "$settings" && cp "$root/scripts/lab_overrides.json" "$settings/overrides.json"
  port=$(python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  root_flag=$([ "$(id -u)" -eq 0 ] && echo --allow-root || true)
  jupyter lab --no-browser $root_flag --port "$port" --ServerApp.ip=127.0.0.1 \
    --IdentityProvider.token=smoke --ServerApp.root_dir="$work" > "$work/jupyter.log" 2>&1 &
  lab_pid=$!
  for _ in $(seq 60); do
    python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$port/api/status?token=smoke', timeout=1)" 2>/dev/null && break
    sleep 0.5
  done
  url="http://127.0.0.1:$port/lab/tree/notebooks/explore.py?token=smoke"
  flags="--headless --no-sandbox --disable-gpu --window-size=1280,900 --virtual-time-budget=25000"
  "$browser" $flags --screenshot="$work/jupyter.png" "$url" > /dev/null 2>&1 || true
  "$browser" $flags --dump-dom "$url" 2> /dev/null | grep -q "Explore: plan and fly" ||
    { echo "smoke: JupyterLab did not render explore.py's title"; missing=1; }
  kill $lab_pid 2> /dev/null || true
  [ -s "$work/jupyter.png" ] && echo "smoke: JupyterLab rendered explore.py ($work/jupyter.png)"
elif [ "${LYAPGRAPH_REQUIRE_BROWSER:-0}" = 1 ]; then
  echo "smoke: no chromium or jupyter, and this run requires the browser check"; missing=1
fi

# a shared cache: push to a temporary local remote, drop the cache and every output, pull, and
# reproduce: the pulled node caches and proofs are reused, so no node is trained again
remote=$(mktemp -d -t lyapgraph-remote.XXXXXX)
dvc remote add --local -d smoke "$remote" > /dev/null
dvc push -q
rm -rf .dvc/cache data paper/figures paper/tables paper/build
git checkout -- data   # what a clone has: the studies' results kept in git
dvc pull -q dvc.yaml   # the reproduction's outputs (studies/ has its own pipeline)
third=$(dvc repro 2>&1)
trained=$(echo "$third" | sed -n 's/.*, \([0-9]*\) trained now).*/\1/p' | awk '{s += $1} END {print s + 0}')
[ "${trained:-0}" -eq 0 ] ||
  { echo "smoke: after dvc pull, dvc repro trained $trained node(s)"; missing=1; }
for f in fig_system fig_verify; do
  [ -s "paper/figures/$f.png" ] || { echo "smoke: no $f.png after the pull"; missing=1; }
done
rm -rf "$remote"
[ $missing -eq 0 ] && echo "smoke: push, pull and repro reused the shared cache (0 nodes trained)"

# a real Ray cluster on loopback (head and two worker nodes, one worker killed mid-build),
# slower to start than the unit tests allow: run here, on every CI run
if python -c "import ray" 2> /dev/null; then
  (cd "$root" && python -m pytest -q -p no:cacheprovider -m cluster tests/test_cluster.py) ||
    { echo "smoke: the loopback Ray cluster test failed"; missing=1; }
else
  echo "smoke: ray is not installed (make setup installs it)"; missing=1
fi
exit $missing
