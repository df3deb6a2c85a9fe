#!/usr/bin/env bash
# navlab's one entry point for set-up, build, run and test.
#
#   scripts/dev.sh run [FILE] [navlab run options]   set up (plus the report's
#                                                    Python packages), build
#                                                    (Release), run FILE (default
#                                                    experiments/quickstart.toml,
#                                                    whose runs/quickstart is
#                                                    replaced on every run); the
#                                                    run ends with a summary and
#                                                    makes <run>/report/index.html
#   scripts/dev.sh test                              set up (plus SLURM, Chromium
#                                                    and the report's packages),
#                                                    build, run the whole test
#                                                    suite (Release, then
#                                                    ASan+UBSan)
#   scripts/dev.sh build [TARGET]                    set up and build only
#                                                    (Release; TARGET default
#                                                    all, navlab_runtime: the
#                                                    host and plugins only)
#   scripts/dev.sh bench [OUT_DIR] [bench options]   set up (plus PyTorch for the
#                                                    peer), build (Release), time
#                                                    the agents against the
#                                                    PyTorch peer:
#                                                    scripts/bench_vs_torch.sh
#   scripts/dev.sh crosscheck [options]              set up (plus PyTorch), build
#                                                    (Release), check navlab's
#                                                    networks against the
#                                                    PyTorch peer's modules:
#                                                    tests/crosscheck/
#                                                    torch_crosscheck.py (needs
#                                                    ../shared/bench)
#   scripts/dev.sh report RUN_DIR [options]          set up (plus matplotlib,
#                                                    pandas, scipy), build, write
#                                                    RUN_DIR/report/index.html:
#                                                    navlab report (framework/
#                                                    python/navlab_report)
#
# Idempotent and fast when nothing changed: packages are installed only when
# missing, the build is incremental. Build trees: build/ (Release) and
# build-asan/ (sanitizers).
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian packages the project needs, and nothing else. libdnnl-dev: oneDNN,
# the fast GEMM backend of the neural networks (navlab/nn/gemm.h).
# python3-numpy: for scripts/safetensors_torch.py and the test that checks
# it against navlab.
# The report's packages (framework/python/navlab_report); chromium only for
# its browser test.
report_packages=(python3-matplotlib python3-pandas python3-scipy)
packages=(g++ cmake ninja-build pkg-config libeigen3-dev libboost-dev
          libtomlplusplus-dev libfmt-dev libgtest-dev libgmock-dev
          libdnnl-dev python3-numpy)

# setup [EXTRA_PACKAGE...]: installs what is missing of `packages` and the
# extras.
setup() {
  local missing=()
  for p in "${packages[@]}" "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" ||
      missing+=("$p")
  done
  if ((${#missing[@]})); then
    echo "dev.sh: installing ${missing[*]}" >&2
    local sudo=()
    [ "$(id -u)" -eq 0 ] || sudo=(sudo)
    "${sudo[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq "${missing[@]}" >/dev/null
  fi
}

# build DIR TARGET [cmake options...]
build() {
  local dir=$1 target=$2
  shift 2
  local werror=OFF
  [ -n "${CI:-}" ] && werror=ON
  if [ ! -f "$dir/build.ninja" ]; then
    cmake -S . -B "$dir" -G Ninja -DNAVLAB_WERROR="$werror" "$@" >/dev/null
  fi
  ninja -C "$dir" "$target"
}

release() { build build "${1:-all}" -DCMAKE_BUILD_TYPE=Release; }

cmd=${1:-run}
[ $# -gt 0 ] && shift
case "$cmd" in
  build)
    setup
    release "$@"
    ;;
  run)
    setup "${report_packages[@]}"
    release navlab_runtime
    if [ $# -gt 0 ] && [[ "$1" != -* ]]; then
      file=$1
      shift
      exec build/bin/navlab run "$file" "$@"
    fi
    # The default experiment is a demo: rerunning it replaces its results
    # (and its report, runs/quickstart/report/index.html, which the run makes).
    exec build/bin/navlab run experiments/quickstart.toml --overwrite "$@"
    ;;
  test)
    # slurm-wlm, munge: the test that runs an experiment as a SLURM job array
    # on a one-node cluster it starts (tests/slurm/run_slurm_test.sh);
    # chromium: the test that opens the report in a browser; only the tests
    # need them. The report's packages: the tests that make reports.
    setup slurm-wlm munge chromium "${report_packages[@]}"
    release
    ctest --test-dir build --output-on-failure -j "$(nproc)"
    # -O1 -g1: line numbers in the reports at a fraction of -O2 -g's build time
    build build-asan all -DCMAKE_BUILD_TYPE=RelWithDebInfo -DNAVLAB_SANITIZE=ON \
      "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG"
    ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
      ctest --test-dir build-asan --output-on-failure -j "$(nproc)"
    ;;
  bench)
    # The PyTorch peer's packages: only this command needs them.
    # libopenblas0-pthread: without it Debian's torch falls back to the
    # reference BLAS, ~10x slower than the peer's documented setting
    setup python3-torch python3-numpy libtcmalloc-minimal4 libopenblas0-pthread
    release navlab_runtime
    exec scripts/bench_vs_torch.sh "$@"
    ;;
  crosscheck)
    # Not a ctest test: it needs the peer, which lives outside the
    # repository, and PyTorch, which only this command and bench install.
    setup python3-torch python3-numpy
    release navlab_runtime
    exec /usr/bin/python3 tests/crosscheck/torch_crosscheck.py --navlab build/bin/navlab "$@"
    ;;
  report)
    setup "${report_packages[@]}"
    release navlab_runtime
    exec build/bin/navlab report "$@"
    ;;
  *)
    echo "usage: scripts/dev.sh run [FILE] [options] | test | build [TARGET] | bench [OUT_DIR] [options] | crosscheck [options] | report RUN_DIR [options]" >&2
    exit 2
    ;;
esac
