#!/usr/bin/env bash
# Rebuild the test fixtures (tests/fixtures/{tpc,gpc}) on the smoke parameters: a tiny tree and
# a tiny graph with their audits, node folders without SB3's policy.zip. Run it when a change
# alters what a node computes (its cache key); tests/test_fixtures.py says when that is due.
# The figure baselines follow the fixtures: regenerate them afterwards with
#   pytest tests/test_plots.py --mpl-generate-path=tests/baseline
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d -t lyapgraph-fixtures.XXXXXX)
trap 'rm -rf "$work"' EXIT
params="$root/tests/tiny_params.yaml"
for s in tpc gpc; do
  lyapgraph build "$s" --params "$params" --out "$work/$s"
  lyapgraph audit "$work/$s" --params "$params"
  rm -rf "$root/tests/fixtures/$s"
  mkdir -p "$root/tests/fixtures/$s/nodes"
  cp "$work/$s"/{.lyapgraph,controller.json,trajectories.json,metrics.json,audit.json} "$root/tests/fixtures/$s/"
  for n in "$work/$s"/nodes/*/; do
    k=$(basename "$n")
    grep -q "\"$k\"" "$work/$s/controller.json" || continue   # only the nodes the controller uses
    mkdir -p "$root/tests/fixtures/$s/nodes/$k"
    cp "$n"/{.lyapgraph,node.json,actor.pt,lyapunov.pt} "$root/tests/fixtures/$s/nodes/$k/"
  done
done
echo "fixtures rebuilt in $root/tests/fixtures"
