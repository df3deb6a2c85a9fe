#!/usr/bin/env bash
# Regenerates what docs/RESULTS.md shows of one run folder: `navlab report`
# on it, then the report's tables (summary.md, summary.csv, stats.csv) and
# its main figures (PNG) copied into docs/results/NAME/.
#
#   scripts/results.sh NAME RUN_DIR [navlab report options]
#
# e.g. scripts/results.sh quickstart runs/quickstart
#      scripts/results.sh protocol_pooled runs/protocol_circle \
#        --out runs/protocol_pooled runs/protocol_square --pool-runs
# The options go to navlab report as they are (more run folders among them).
# The whole report (every figure as PNG and SVG, every table as CSV) is left
# in RUN_DIR/report/, or in the folder of --out DIR (the last one given, as
# navlab report reads it). Only the files listed below are written into
# docs/results/NAME/; nothing else there is touched.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { echo "usage: scripts/results.sh NAME RUN_DIR [navlab report options]" >&2; exit 2; }
name=$1 run=$2
shift 2
navlab=${NAVLAB:-build/bin/navlab}
"$navlab" report "$run" "$@"
# where navlab report wrote: its --out DIR or --out=DIR, the last one winning
report=$run/report
take_out=0
for a in "$@"; do
  if [ "$take_out" = 1 ]; then
    report=$a take_out=0
  elif [ "$a" = --out ]; then
    take_out=1
  elif [[ $a == --out=* ]]; then
    report=${a#--out=}
  fi
done
dest=docs/results/$name
mkdir -p "$dest"
copied=()
for f in summary.md summary.csv stats.csv curves_episode.png curves_step.png strategies.png \
         gallery.png centre_scan.png "$report"/phase_*.png "$report"/occupancy_*.png \
         "$report"/attention_*.png "$report"/hidden_*.png; do
  f=$(basename "$f")
  [ -f "$report/$f" ] || continue
  if [ "$f" = summary.md ]; then
    # The report's links point into its own folder (measures.html); from
    # docs/results/NAME/ the definitions are docs/measures.md.
    sed 's#(measures\.html#(../../measures.md#g' "$report/$f" > "$dest/$f.tmp"
  else
    cp "$report/$f" "$dest/$f.tmp"
  fi
  mv "$dest/$f.tmp" "$dest/$f"
  copied+=("$f")
done
echo "results.sh: ${#copied[@]} file(s) of $report in $dest: ${copied[*]}"
