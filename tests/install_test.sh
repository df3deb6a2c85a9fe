#!/usr/bin/env bash
# After `cmake --install`, the installed host finds the installed plugins and
# the report package with no environment variable, and runs an experiment
# from outside the tree.
set -euo pipefail
build=$1
source=$2
prefix=$(mktemp -d)
trap 'rm -rf "$prefix"' EXIT
cmake --install "$build" --prefix "$prefix" >/dev/null
unset NAVLAB_PLUGIN_PATH NAVLAB_NO_REPORT NAVLAB_PYTHON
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
# the report package is installed (a copy, not the build tree's link)
test -s "$prefix/share/navlab/python/navlab_report/__main__.py"
test ! -L "$prefix/share/navlab/python/navlab_report"
test -s "$prefix/share/navlab/docs/measures.md"
if /usr/bin/python3 -c 'import matplotlib, numpy, scipy, pandas' 2>/dev/null; then
  # navlab run made it; navlab report makes it again elsewhere (the fast
  # way: options pass on to the package)
  test -s "$prefix/run/report/index.html"
  "$prefix/bin/navlab" report "$prefix/run" --out "$prefix/report" --no-figures --no-eval \
    >/dev/null
  test -s "$prefix/report/index.html"
  grep -q "measures.html#" "$prefix/report/index.html"
else
  # without the Python packages: exit code 2 and the hint
  rc=0
  "$prefix/bin/navlab" report "$prefix/run" 2>"$prefix/report.err" || rc=$?
  [ "$rc" = 2 ] && grep -q "apt-get install python3-matplotlib" "$prefix/report.err" ||
    { echo "navlab report without matplotlib & co: exit $rc"; cat "$prefix/report.err"; exit 1; }
fi
echo "install test passed"
