#!/usr/bin/env bash
# The long studies of docs/RESULTS.md, in the background, all on one commit,
# resumable.
#
#   scripts/studies.sh start [DIR]    build and install this commit into
#                                     DIR/navlab-<commit>/ (once), copy its
#                                     experiments/, then run the studies one
#                                     after the other in the background
#                                     (nice 19, also for its scheduler
#                                     autogroup; --jobs 2, a state save every
#                                     5 minutes), each with --resume when its
#                                     folder exists; survives the end of the
#                                     shell; a second start while it runs is
#                                     refused
#   scripts/studies.sh status [DIR]   which driver runs, navlab status of each
#                                     study
#   scripts/studies.sh stop [DIR]     SIGTERM: every trial saves its state,
#                                     `start` continues it
#
# DIR defaults to runs/studies. Once DIR holds an installed build, every later
# `start` uses that build and its copy of the experiments, whatever the
# checkout holds now: every trial of a study runs the same binary (and a state
# file is only valid for the build that wrote it). To move the studies to a
# newer commit, start them in a new DIR.
#
# The studies, in order (DIR/<name>/): experiments/paper/paper.toml,
# experiments/compare/protocol_circle.toml and protocol_square.toml. The
# report of each: NAVLAB=DIR/navlab-<commit>/bin/navlab scripts/results.sh
# <name> DIR/<name>.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD

studies=(paper:paper/paper.toml
         protocol_circle:compare/protocol_circle.toml
         protocol_square:compare/protocol_square.toml)

cmd=${1:-status}
dir=${2:-runs/studies}
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)

# The installed build of DIR, or nothing.
installed() { ls -d "$dir"/navlab-*/ 2>/dev/null | head -n 1 | sed 's#/$##'; }

case "$cmd" in
  start)
    prefix=$(installed)
    if [ -z "$prefix" ]; then
      if [ -n "$(git status --porcelain --untracked-files=no)" ]; then
        echo "studies.sh: the checkout has uncommitted changes; a study runs one commit: commit or stash them" >&2
        exit 2
      fi
      commit=$(git rev-parse --short=7 HEAD)
      scripts/dev.sh build navlab_runtime
      prefix=$dir/navlab-$commit
      cmake --install build --prefix "$prefix.tmp" >/dev/null
      cp -r experiments "$prefix.tmp/experiments"
      git rev-parse HEAD > "$prefix.tmp/commit"
      mv "$prefix.tmp" "$prefix"
    fi
    echo "studies.sh: build $(cat "$prefix/commit")"
    # The driver: one at a time (flock on DIR/driver.lock, held until it ends).
    exec 9>"$dir/driver.lock"
    if ! flock -n 9; then
      echo "studies.sh: a driver already runs on $dir (scripts/studies.sh status $dir)" >&2
      exit 2
    fi
    flock -u 9
    exec 9>&-
    driver=$(cat <<'EOF'
set -u
exec 9>"$DIR/driver.lock"
flock -n 9 || exit 2
# setsid made a new session, and with it a scheduler autogroup of its own,
# which competes with the user's builds as an equal whatever nice says;
# the autogroup's nice is what yields to them.
echo 19 > /proc/self/autogroup 2>/dev/null || true
for s in $STUDIES; do
  name=${s%%:*} file=$PREFIX/experiments/${s#*:}
  resume=()
  [ -e "$DIR/$name/.navlab/run.toml" ] && resume=(--resume)
  echo "$(date -u +%FT%TZ) $name: start ${resume[*]}"
  "$PREFIX/bin/navlab" run "$file" --out "$DIR/$name" "${resume[@]}" --jobs 2 --state-every 5m
  rc=$?
  echo "$(date -u +%FT%TZ) $name: exit $rc"
  # 75: stopped by a signal, resumable; stop the driver too.
  [ $rc -eq 75 ] && exit 75
done
EOF
)
    DIR=$dir PREFIX=$prefix STUDIES="${studies[*]}" \
      setsid nohup nice -n 19 bash -c "$driver" >> "$dir/studies.log" 2>&1 < /dev/null &
    echo "studies.sh: started (pid $!); log: $dir/studies.log"
    ;;
  status)
    prefix=$(installed)
    [ -n "$prefix" ] || { echo "studies.sh: no studies in $dir (scripts/studies.sh start)"; exit 0; }
    echo "build: $(cat "$prefix/commit")"
    if flock -n "$dir/driver.lock" true 2>/dev/null; then echo "driver: not running"; else echo "driver: running"; fi
    for s in "${studies[@]}"; do
      name=${s%%:*}
      [ -d "$dir/$name" ] || { echo "$name: not started"; continue; }
      echo "== $name"
      "$prefix/bin/navlab" status "$dir/$name" || true
    done
    ;;
  stop)
    pkill -TERM -f "$dir/navlab-.*/bin/navlab run" || echo "studies.sh: nothing runs on $dir"
    ;;
  *)
    echo "usage: scripts/studies.sh start|status|stop [DIR]" >&2
    exit 2
    ;;
esac
