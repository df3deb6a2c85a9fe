#!/usr/bin/env bash
# navlab's learning agents against the PyTorch peer, on this machine, in one go.
#
#   scripts/bench_vs_torch.sh [OUT_DIR] [navlab bench options]
#
# Runs `navlab bench --only peak,train,act --json` and then the peer
# (`torch_peer.sh --threads 1 --json`), one after the other, and prints the
# ratio peer median / navlab median for every model, phase and L both timed
# (> 1: navlab is faster), and navlab's GFLOP/s as a share of the core's fp32
# FMA peak that `navlab bench` measured. OUT_DIR (default runs/bench/<date>_<time>) gets
# navlab.json, navlab.txt, torch.json, torch.txt and ratios.txt. Extra
# arguments go to `navlab bench` after the defaults (e.g. --reps 10, or
# --only peak,env,train,act to add the environment benchmarks).
#
# Installs nothing: it needs a built navlab (NAVLAB_BIN, default
# build/bin/navlab) and /usr/bin/python3 with torch and numpy; `scripts/dev.sh
# bench` installs those, builds and runs this. The peer is NAVLAB_TORCH_PEER
# (default ../shared/bench/torch_peer.sh, relative to the repository root).
# These machines drift by up to ~25% between minutes: compare ratios measured
# in one run, on an otherwise idle machine.
set -euo pipefail
cd "$(dirname "$0")/.."

out=runs/bench/$(date +%Y-%m-%d_%H%M%S)
if [ $# -gt 0 ] && [[ "$1" != -* ]]; then
  out=$1
  shift
fi
navlab=${NAVLAB_BIN:-build/bin/navlab}
peer=${NAVLAB_TORCH_PEER:-../shared/bench/torch_peer.sh}
python=/usr/bin/python3

fail() {
  echo "bench_vs_torch.sh: $*" >&2
  exit 2
}
[ -x "$navlab" ] || fail "no navlab at $navlab (build it: scripts/dev.sh build)"
[ -f "$peer" ] || fail "no PyTorch peer at $peer (set NAVLAB_TORCH_PEER)"
[ -x "$python" ] || fail "no $python (apt-get install python3)"
"$python" -c "import torch, numpy" 2>/dev/null ||
  fail "$python cannot import torch and numpy (scripts/dev.sh bench installs python3-torch python3-numpy libtcmalloc-minimal4 libopenblas0-pthread)"

mkdir -p "$out"
echo "== navlab bench ($navlab)" >&2
"$navlab" bench --only peak,train,act --json "$out/navlab.json" "$@" | tee "$out/navlab.txt"
echo "== PyTorch peer ($peer)" >&2
bash "$peer" --threads 1 --json "$out/torch.json" | tee "$out/torch.txt"

revision=$(git describe --always --dirty 2>/dev/null || echo unknown)
"$python" - "$out/navlab.json" "$out/torch.json" "$revision" <<'EOF' | tee "$out/ratios.txt"
import json
import sys

nav = json.load(open(sys.argv[1]))
peer = json.load(open(sys.argv[2]))
revision = sys.argv[3]


def key(r):
    return (r["model"], r["phase"], r["L"])


ours = {key(r): r for r in nav["results"] if r.get("phase") in ("train", "act")}
theirs = {key(r): r for r in peer["records"]}
m, b, e = nav["machine"], nav["build"], peer["env"]
print(f"machine: {m['cpu']}, {m['cpus']} CPUs; one thread each")
print(f"navlab {revision}: {b['build_type']}; {b['compiler']}; {b['flags']}")
print(f"torch {e.get('torch')} (threads {e.get('torch_threads')}, "
      f"OpenBLAS {e.get('openblas_core')}, {', '.join(e.get('cpu_capability') or [])})")
peaks = [r for r in nav["results"] if r.get("phase") == "peak"]
peak = peaks[0]["gflops"] if peaks else None
if peak:
    best = peaks[0]["flops"] / (peaks[0]["min_ms"] * 1e-3) / 1e9
    print(f"fp32 FMA peak of one core (navlab bench --only peak): {peak:.1f} GFLOP/s "
          f"at the median, {best:.1f} at the best repetition")
print()
print(f"{'model':5} {'phase':5} {'B':>3} {'L':>3}  {'navlab ms':>10} {'torch ms':>10}"
      f"  {'ratio':>6} {'min ratio':>9}  {'navlab GF/s':>11} {'torch GF/s':>10}"
      f"  {'of peak':>7}")
models = {"dtqn": 0, "gru": 1}
phases = {"train": 0, "act": 1}
order = sorted(set(ours) | set(theirs),
               key=lambda k: (models.get(k[0], 9), k[0], phases.get(k[1], 9), k[2]))


def gflops(r):
    return r["flops"] / (r["median_ms"] * 1e-3) / 1e9 if r.get("flops") else float("nan")


for k in order:
    n, t = ours.get(k), theirs.get(k)
    b_ = (n or t)["B"]
    if n is None or t is None:
        side = "navlab" if n is None else "torch"
        print(f"{k[0]:5} {k[1]:5} {b_:>3} {k[2]:>3}  (not timed by {side})")
        continue
    note = "" if n.get("flops") == t.get("flops") and n["B"] == t["B"] else "  FLOP counts or B differ"
    print(f"{k[0]:5} {k[1]:5} {b_:>3} {k[2]:>3}  {n['median_ms']:>10.4f} {t['median_ms']:>10.4f}"
          f"  {t['median_ms'] / n['median_ms']:>6.2f} {t['min_ms'] / n['min_ms']:>9.2f}"
          f"  {gflops(n):>11.1f} {gflops(t):>10.1f}"
          f"  {(f'{100 * gflops(n) / peak:.0f}%' if peak else '-'):>7}{note}")
print()
print("ratio = torch median / navlab median (> 1: navlab faster); min ratio from the minima")
print("GFLOP/s at the peer's FLOP count; of peak = navlab GF/s / the fp32 FMA peak above.")
print("Acting passes do less arithmetic than the peer counts (dtqn: ~58%), and bf16 products")
print("do two multiply-adds per fp32 FMA slot: both can pass 100%.")
EOF
echo "bench_vs_torch.sh: results in $out" >&2
