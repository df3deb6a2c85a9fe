#!/usr/bin/env bash
# The long studies of docs/RESULTS.md, in the background, all on one commit,
# resumable.
#
#   scripts/studies.sh start [DIR]    build and install this commit into
#                                     DIR/navlab-<commit>/ (once), with its
#                                     experiments/, then run the studies one
#                                     after the other in the background
#                                     (nice 19, also for its scheduler
#                                     autogroup; --jobs 2, a state save every
#                                     5 minutes), each with --resume once its
#                                     folder holds a run; survives the end of
#                                     the shell; refused while a driver runs
#   scripts/studies.sh status [DIR]   whether the driver runs, navlab status of
#                                     each study
#   scripts/studies.sh stop [DIR]     SIGTERM to the driver and its navlab:
#                                     every trial saves its state and `start`
#                                     continues it
#
# DIR (default runs/studies of the repository; a relative DIR is taken from
# the current folder). Once DIR holds an installed build, every later `start`
# uses that build and its copy of the experiments, whatever the checkout holds
# then: every trial of a study runs the same binary (and a state file is only
# valid for the build that wrote it; the build is -march=native, for this
# machine's CPU). To move the studies to a newer commit, start them in a new
# DIR.
#
# The studies, in order (DIR/<name>/): experiments/paper/paper.toml,
# experiments/compare/protocol_circle.toml and protocol_square.toml. Their
# reports need no particular build (docs/RESULTS.md gives the commands):
# scripts/results.sh <name> DIR/<name> --out DIR/<name>_report.
set -euo pipefail

cmd=${1:-status}
repo=$(CDPATH='' cd -- "$(dirname -- "$0")/.." && pwd)
dir=${2:-$repo/runs/studies}
case "$dir" in /*) ;; *) dir=$PWD/$dir ;; esac
cd "$repo"

studies=(paper:paper/paper.toml
         protocol_circle:compare/protocol_circle.toml
         protocol_square:compare/protocol_square.toml)

# The installed build of DIR (a folder navlab-<commit> with its commit file),
# or nothing.
installed() {
  local d
  for d in "$dir"/navlab-*/; do
    [ -f "${d}commit" ] && { echo "${d%/}"; return 0; }
  done
  return 0
}

# Whether a driver holds DIR's lock.
driver_runs() {
  [ -f "$dir/driver.lock" ] && ! flock -n "$dir/driver.lock" true
}

case "$cmd" in
  start)
    mkdir -p "$dir"
    # The lock, held from here on and handed to the driver (it inherits the
    # open file, and a flock lock lives as long as the file stays open).
    exec 9>>"$dir/driver.lock"
    if ! flock -n 9; then
      echo "studies.sh: a driver already runs on $dir (scripts/studies.sh status $dir)" >&2
      exit 2
    fi
    prefix=$(installed)
    if [ -z "$prefix" ]; then
      if [ -n "$(git status --porcelain)" ]; then
        echo "studies.sh: the checkout has uncommitted or untracked files; a study runs one commit: commit or stash them" >&2
        exit 2
      fi
      commit=$(git rev-parse --short=7 HEAD)
      scripts/dev.sh build navlab_runtime
      prefix=$dir/navlab-$commit
      rm -rf "$prefix.tmp"  # an earlier start's, cut off
      cmake --install build --prefix "$prefix.tmp" >/dev/null
      git archive HEAD experiments | tar -x -C "$prefix.tmp"
      git rev-parse HEAD > "$prefix.tmp/commit"
      mv "$prefix.tmp" "$prefix"
    fi
    echo "studies.sh: build $(cat "$prefix/commit")"
    driver=$(cat <<'EOF'
set -u
echo $$ > "$DIR/driver.pid"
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
    if driver_runs; then echo "driver: running"; else echo "driver: not running"; fi
    for s in "${studies[@]}"; do
      name=${s%%:*}
      [ -d "$dir/$name" ] || { echo "$name: not started"; continue; }
      echo "== $name"
      "$prefix/bin/navlab" status "$dir/$name" || true
    done
    ;;
  stop)
    if ! driver_runs || [ ! -f "$dir/driver.pid" ]; then
      echo "studies.sh: no driver runs on $dir"
      exit 0
    fi
    # the driver leads its own process group (setsid): TERM to the group
    # stops the driver and reaches navlab, which saves and exits 75
    kill -TERM -- "-$(cat "$dir/driver.pid")"
    echo "studies.sh: stopping (navlab saves every running trial's state first)"
    ;;
  *)
    echo "usage: scripts/studies.sh start|status|stop [DIR]" >&2
    exit 2
    ;;
esac
