#!/usr/bin/env bash
# After `cmake --install`, the installed host finds the installed plugins with
# no environment variable, and runs an experiment from outside the tree.
set -euo pipefail
build=$1
source=$2
prefix=$(mktemp -d)
trap 'rm -rf "$prefix"' EXIT
cmake --install "$build" --prefix "$prefix" >/dev/null
unset NAVLAB_PLUGIN_PATH
cd "$prefix"
out=$("$prefix/bin/navlab" plugins)
for name in circular_mwm square_mwm sightlines_raw sightlines_normalized random oracle dtqn drqn; do
  grep -q "^$name " <<<"$out" || { echo "installed navlab misses $name:"; echo "$out"; exit 1; }
done
"$prefix/bin/navlab" run "$source/experiments/quickstart.toml" \
  --set phase.0.episodes=2 --set phase.1.episodes=1 --out "$prefix/run" >/dev/null
test -s "$prefix/run/dtqn/seed_2/episodes.csv"
test -s "$prefix/run/dtqn/seed_2/model.safetensors"
"$prefix/bin/navlab" eval "$prefix/run/dtqn/seed_2" --episodes 2 >/dev/null
test -s "$prefix/run/dtqn/seed_2/eval/trace.csv"
echo "install test passed"
