"""navlab report RUN_DIR [RUN_DIR...] [options]

Writes DIR/index.html (default RUN_DIR/report/), a self-contained page with
the run's learning curves, per-phase measures, search strategies,
trajectories, attention maps / hidden states, the paired statistics of every
pair of arms, and the summary per group; every figure as PNG and SVG, every
table as CSV, DIR/summary.md (the tables in Markdown) and DIR/measures.html
(docs/measures.md). Several RUN_DIRs are reported side by side (arms named
RUN: ARM), or pooled with --pool-runs (the arms of one name are one arm,
paired over the blocks RUN/PLATFORM). The same input gives byte-identical
files. Reference: docs/report.md.
"""
import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
# docs/measures.md in the source tree (framework/python/navlab_report), or
# installed beside the package (share/navlab/python/navlab_report ->
# share/navlab/docs/measures.md)
MEASURES_CANDIDATES = [os.path.normpath(os.path.join(HERE, *up, "docs", "measures.md"))
                       for up in (("..", "..", ".."), ("..", ".."))]
DEFAULT_MEASURES = next((p for p in MEASURES_CANDIDATES if os.path.exists(p)),
                        MEASURES_CANDIDATES[0])


def parse(argv):
    ap = argparse.ArgumentParser(prog="navlab report", allow_abbrev=False, description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", metavar="RUN_DIR", help="navlab output folder(s)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="report folder (default RUN_DIR/report)")
    ap.add_argument("--navlab", default=None, metavar="PATH",
                    help="the navlab binary for `navlab eval` (attention maps, hidden states)")
    ap.add_argument("--last", type=int, default=100, metavar="N",
                    help="episodes at the end of a learning phase a trial's value averages "
                    "(default 100)")
    ap.add_argument("--tests", default=None, metavar="M1,M2,...",
                    help="test (and Holm-correct over) only these measures, e.g. "
                    "success,latency,probe:target_quadrant_share (PHASE:M: in that phase "
                    "only); the per-arm tables keep all")
    ap.add_argument("--phase-window", action="append", default=[], metavar="PHASE=N",
                    help="a trial's value in PHASE: its last N episodes (0 or `all`: every "
                    "episode)")
    ap.add_argument("--platform-key", default=None, metavar="KEY",
                    help="column of trials.csv that identifies the platform")
    ap.add_argument("--pool-runs", action="store_true",
                    help="with several RUN_DIRs: the arms of one name in them are one arm, and "
                    "the unit of pairing is the block RUN/PLATFORM (run folder and platform), "
                    "so that two arms are paired over the blocks they share")
    ap.add_argument("--arm-key", default=None, metavar="KEY",
                    help="a sweep key whose values are compared as arms (ARM, KEY=VALUE), "
                    "paired over the platforms, e.g. agent.context_length")
    ap.add_argument("--episodes", default=None, metavar="E1,E2,...",
                    help="episodes of the trajectory gallery (default: first, middle, last "
                    "recorded of each learning phase, first of each other phase)")
    ap.add_argument("--no-eval", action="store_true",
                    help="skip the figures that need `navlab eval` (attention, hidden states)")
    ap.add_argument("--no-figures", action="store_true",
                    help="tables, statistics and the page only: draw no figure (fast)")
    ap.add_argument("--eval", default=None, metavar="NAME[,NAME...]",
                    help="evaluation folders inside the trials to tabulate (default: every "
                    "folder with eval.toml and episodes.csv)")
    ap.add_argument("--milestones", default=None, metavar="E1,E2,...",
                    help="episode counts of the curve table (default 100, 250, 500, 1000, "
                    "..., and the last)")
    ap.add_argument("--smoothing", type=float, default=0.99, metavar="S",
                    help="EMA smoothing of the learning curves, in [0, 1) (default 0.99)")
    ap.add_argument("--bootstrap", type=int, default=10000, metavar="B",
                    help="bootstrap resamples of platforms (default 10000)")
    ap.add_argument("--permutations", type=int, default=100000, metavar="M",
                    help="random sign patterns / relabellings when exact enumeration is too "
                    "large (default 100000)")
    ap.add_argument("--seed", type=int, default=0, metavar="S",
                    help="seed of the bootstrap and Monte Carlo draws (default 0)")
    ap.add_argument("--measures", dest="measures_md", default=DEFAULT_MEASURES,
                    metavar="FILE.md", help="docs/measures.md, copied as measures.html")
    ap.add_argument("--quiet", action="store_true", help="print only warnings and errors")
    args = ap.parse_intermixed_args(argv)
    if args.last < 1:
        ap.error("--last must be >= 1")
    if not 0.0 <= args.smoothing < 1.0:
        ap.error("--smoothing must lie in [0, 1)")
    if args.bootstrap < 1 or args.permutations < 1:
        ap.error("--bootstrap and --permutations must be >= 1")
    from .analysis import known_measures
    if args.tests is not None:
        args.tests = [m.strip() for m in args.tests.split(",") if m.strip()]
        known = known_measures()
        unknown = [m for m in args.tests if m.rsplit(":", 1)[-1] not in known]
        if unknown or not args.tests:
            ap.error("--tests: unknown measure(s) " + ", ".join(unknown)
                     + "; known: " + ", ".join(sorted(known)))
    if args.episodes is not None:
        try:
            args.episodes = [int(e) for e in args.episodes.split(",") if e.strip()]
        except ValueError:
            ap.error(f"--episodes {args.episodes}: expected episode numbers, e.g. 0,250,499")
    if args.milestones is not None:
        try:
            args.milestones = sorted({int(e) for e in args.milestones.split(",") if e.strip()})
        except ValueError:
            ap.error(f"--milestones {args.milestones}: expected episode counts, e.g. 100,200")
        if any(e < 1 for e in args.milestones):
            ap.error("--milestones: counts must be >= 1")
    if args.eval is not None:
        args.eval = [e.strip() for e in args.eval.split(",") if e.strip()]
    return args


def main(argv=None):
    args = parse(argv)
    from . import report
    from .rundir import InputError
    start = time.monotonic()
    try:
        out, warnings, written = report.build(args)
    except InputError as e:
        print(f"navlab report: {e}", file=sys.stderr)
        return 2
    for w in dict.fromkeys(warnings):
        print(f"navlab report: WARNING: {w}", file=sys.stderr)
    if not args.quiet:
        print(f"navlab report: wrote {os.path.join(out, 'index.html')} ({len(written)} files, "
              f"{time.monotonic() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
