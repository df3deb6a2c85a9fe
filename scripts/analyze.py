#!/usr/bin/python3
"""Summaries and figures of a navlab output folder, for docs/RESULTS.md.

    /usr/bin/python3 scripts/analyze.py RUN_DIR [RUN_DIR...] [--out DIR]
                         [--smoothing 0.99] [--milestones 100,500,1000,...]
                         [--eval NAME] [--final 100]

Reads RUN_DIR/trials.csv and every trial's episodes.csv (and, where
`navlab eval` wrote one, the trial's eval/episodes.csv and eval/trace.csv).
Trials that differ only by seed form a group; several RUN_DIRs are analysed
together (e.g. runs/paper_L5 runs/paper_L45), their groups side by side.
Writes into --out (default RUN_DIR/analysis of the first RUN_DIR):

  curves.csv         group, episode, return/steps: mean and std over seeds of
                     the exponential moving average of each seed's curve
  curves.md          the same at the milestone episodes, as a markdown table
  learning_curves.png  (if matplotlib is installed) return and steps per
                     episode, mean +- std over seeds
  eval.csv, eval.md  (eval_<name>.* with --eval NAME) the evaluation per trial and per group (mean +- std
                     over seeds): success rate, mean steps of successful
                     episodes, mean steps, share of stuck episodes
  final.md           per group, the mean steps and return of the last --final
                     training episodes of each seed (mean +- std over seeds), and
                     for every pair of groups the difference of the means with an
                     exact two-sided permutation test over the seeds (all
                     relabellings when there are at most 20,000, else 20,000
                     random ones, seeded) and Welch's t statistic

Smoothing: ema_t = s * ema_{t-1} + (1 - s) * x_t, debiased by 1 - s^t as
TensorBoard's smoothing slider does (the paper's curves are TensorBoard's).

*stuck* and *turning*: the `stuck` column of the evaluation's episodes.csv
(docs/measures.md: a failed episode whose last 50 poses stay within one step
and either hold the heading or spin; `turning` in place, or pressing against
the `wall`); stuck = not `no`, turning = `turning`. Evaluations written before
that column existed fall back to the older rule on trace.csv: a failed
episode whose last 100 positions lie within 1.0 pool unit of their mean
(stuck), with at least 10 left/right turn reversals (turning).

Needs only the standard library; matplotlib for the figure.
"""
import argparse
import csv
import math
import os
import statistics
import sys
from collections import OrderedDict, defaultdict

STUCK_WINDOW = 100
STUCK_RADIUS = 1.0
OSCILLATION_REVERSALS = 10
ACTION_RIGHT, ACTION_LEFT = 1, 2  # the mazes' action ids (0 stay, 3 forward)


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def ema(values, s):
    out, m = [], 0.0
    for t, x in enumerate(values, 1):
        m = s * m + (1.0 - s) * x
        out.append(m / (1.0 - s ** t) if s > 0 else x)
    return out


def mean_std(xs):
    if not xs:
        return float("nan"), float("nan")
    if len(xs) == 1:
        return xs[0], 0.0
    return statistics.fmean(xs), statistics.stdev(xs)


def group_trials(run_dirs):
    """group name -> trials (dicts of trials.csv with "_run_dir" added)."""
    groups = OrderedDict()
    for run_dir in run_dirs:
        name = os.path.basename(os.path.normpath(run_dir))
        for t in read_csv(os.path.join(run_dir, "trials.csv")):
            t["_run_dir"] = run_dir
            key = t["trial"].rsplit("/seed_", 1)[0] if "/seed_" in t["trial"] else "(all)"
            if key == "(all)" and len(run_dirs) > 1:
                key = name
            groups.setdefault(key, []).append(t)
    return groups


def trial_dir(t):
    return os.path.join(t["_run_dir"], t["trial"])


def permutation_test(a, b, max_exact=20000, samples=20000, seed=1):
    """Two-sided p-value of mean(a) - mean(b) under relabelling of the seeds."""
    import itertools
    import random
    pooled, na = a + b, len(a)
    observed = abs(statistics.fmean(a) - statistics.fmean(b))
    total = sum(pooled)

    def diff(idx):
        sa = sum(pooled[i] for i in idx)
        return abs(sa / na - (total - sa) / (len(pooled) - na))

    if math.comb(len(pooled), na) <= max_exact:
        combos = list(itertools.combinations(range(len(pooled)), na))
        hits = sum(1 for c in combos if diff(c) >= observed - 1e-12)
        return hits / len(combos)
    rng = random.Random(seed)
    hits = sum(1 for _ in range(samples)
               if diff(rng.sample(range(len(pooled)), na)) >= observed - 1e-12)
    return (hits + 1) / (samples + 1)


def welch_t(a, b):
    if len(a) < 2 or len(b) < 2:
        return float("nan")
    va, vb = statistics.variance(a) / len(a), statistics.variance(b) / len(b)
    if va + vb == 0:
        return float("nan")
    return (statistics.fmean(a) - statistics.fmean(b)) / math.sqrt(va + vb)


_warned = set()  # incomplete trials already named


def seed_episodes(trials):
    """The episodes.csv rows of each complete trial (one list per seed).

    A trial without episodes.csv (not started, or stopped: navlab run writes
    episodes.partial.csv until a trial completes) is named on stderr and left
    out, never averaged in."""
    for t in trials:
        path = os.path.join(trial_dir(t), "episodes.csv")
        if os.path.exists(path):
            yield read_csv(path)
        elif t["trial"] not in _warned:
            _warned.add(t["trial"])
            print(f"analyze.py: trial {t['trial']} is not complete (no episodes.csv; "
                  "navlab status RUN_DIR tells its state): left out", file=sys.stderr)


def final_performance(groups, last):
    """group -> (per-seed mean steps, per-seed mean return) over the last episodes."""
    out = OrderedDict()
    for g, trials in groups.items():
        steps, rets = [], []
        for rows in seed_episodes(trials):
            rows = rows[-last:]
            steps.append(statistics.fmean(float(r["steps"]) for r in rows))
            rets.append(statistics.fmean(float(r["return"]) for r in rows))
        if steps:
            out[g] = (steps, rets)
    return out


def learning_curves(groups, s):
    curves = OrderedDict()
    for g, trials in groups.items():
        per_seed_ret, per_seed_steps = [], []
        for rows in seed_episodes(trials):
            per_seed_ret.append(ema([float(r["return"]) for r in rows], s))
            per_seed_steps.append(ema([float(r["steps"]) for r in rows], s))
        if not per_seed_ret:
            continue
        n = min(len(c) for c in per_seed_ret)
        stats = []
        for k in range(n):
            rm, rs = mean_std([c[k] for c in per_seed_ret])
            sm, ss = mean_std([c[k] for c in per_seed_steps])
            stats.append((k, rm, rs, sm, ss))
        curves[g] = (len(per_seed_ret), stats)
    return curves


def stuck_flags(trace_rows):
    """episode -> (stuck, oscillating), from one trial's eval trace."""
    by_ep = defaultdict(list)
    for r in trace_rows:
        by_ep[int(r["episode"])].append(r)
    out = {}
    for ep, rows in by_ep.items():
        tail = rows[-STUCK_WINDOW:]
        xs = [float(r["x"]) for r in tail]
        ys = [float(r["y"]) for r in tail]
        cx, cy = statistics.fmean(xs), statistics.fmean(ys)
        radius = max(math.hypot(x - cx, y - cy) for x, y in zip(xs, ys))
        turns = [int(r["action"]) for r in tail if int(r["action"]) in (ACTION_LEFT, ACTION_RIGHT)]
        reversals = sum(1 for a, b in zip(turns, turns[1:]) if a != b)
        stuck = len(rows) >= STUCK_WINDOW and radius <= STUCK_RADIUS
        out[ep] = (stuck, stuck and reversals >= OSCILLATION_REVERSALS)
    return out


def evaluation(groups, eval_name="eval"):
    per_trial, per_group = [], OrderedDict()
    for g, trials in groups.items():
        metrics = defaultdict(list)
        for t in trials:
            d = os.path.join(trial_dir(t), eval_name)
            if not os.path.exists(os.path.join(d, "episodes.csv")):
                continue
            eps = read_csv(os.path.join(d, "episodes.csv"))
            flags = {}
            if eps and "stuck" in eps[0]:
                flags = {int(r["episode"]): (r["stuck"] != "no", r["stuck"] == "turning")
                         for r in eps}
            elif os.path.exists(os.path.join(d, "trace.csv")):
                flags = stuck_flags(read_csv(os.path.join(d, "trace.csv")))
            n = len(eps)
            succ = [int(r["success"]) for r in eps]
            steps = [int(r["steps"]) for r in eps]
            won = [s for s, w in zip(steps, succ) if w]
            stuck = [flags.get(int(r["episode"]), (False, False)) for r, w in zip(eps, succ) if not w]
            row = dict(group=g, trial=t["trial"], episodes=n,
                       success_rate=sum(succ) / n,
                       mean_steps_success=statistics.fmean(won) if won else float("nan"),
                       mean_steps=statistics.fmean(steps),
                       stuck_share=sum(1 for s, _ in stuck if s) / n,
                       oscillating_share=sum(1 for _, o in stuck if o) / n)
            per_trial.append(row)
            for k in ("success_rate", "mean_steps_success", "mean_steps", "stuck_share",
                      "oscillating_share"):
                if not math.isnan(row[k]):
                    metrics[k].append(row[k])
        if metrics:
            per_group[g] = {k: mean_std(v) for k, v in metrics.items()}
            per_group[g]["seeds"] = (len(metrics["success_rate"]), 0)
    return per_trial, per_group


def write_csv(path, header, rows):
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    os.replace(tmp, path)


def write_text(path, text):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    ap.add_argument("--out", default="")
    ap.add_argument("--smoothing", type=float, default=0.99)
    ap.add_argument("--milestones", default="")
    ap.add_argument("--eval", default="eval",
                    help="the evaluation folder inside each trial (navlab eval --output)")
    ap.add_argument("--final", type=int, default=100,
                    help="training episodes at the end of each trial that final.md averages")
    args = ap.parse_args()
    for run_dir in args.run_dirs:
        if not os.path.exists(os.path.join(run_dir, "trials.csv")):
            sys.exit(f"analyze.py: {run_dir}/trials.csv not found: is this a navlab output folder?")
    run_dir = args.run_dirs[0]
    title = " + ".join(os.path.basename(os.path.normpath(d)) for d in args.run_dirs)
    out = args.out or os.path.join(run_dir, "analysis")
    os.makedirs(out, exist_ok=True)
    groups = group_trials(args.run_dirs)

    curves = learning_curves(groups, args.smoothing)
    write_csv(os.path.join(out, "curves.csv"),
              ["group", "seeds", "episode", "return_mean", "return_std", "steps_mean", "steps_std"],
              [[g, n, k, f"{rm:.6g}", f"{rs:.6g}", f"{sm:.6g}", f"{ss:.6g}"]
               for g, (n, st) in curves.items() for k, rm, rs, sm, ss in st])
    longest = max((len(st) for _, st in curves.values()), default=0)
    if args.milestones:
        marks = [int(m) for m in args.milestones.split(",")]
    else:
        marks = sorted({m for m in (100, 250, 500, 1000, 1500, 2000, 2500, 3000) if m <= longest}
                       | ({longest} if longest else set()))
    lines = [f"EMA (smoothing {args.smoothing}) of each seed's curve; mean ± std over seeds.", "",
             "| group | seeds | episode | return | steps |", "| --- | --- | --- | --- | --- |"]
    for g, (n, st) in curves.items():
        for m in marks:
            if m <= len(st):
                _, rm, rs, sm, ss = st[m - 1]
                lines.append(f"| {g} | {n} | {m} | {rm:.3f} ± {rs:.3f} | {sm:.1f} ± {ss:.1f} |")
    write_text(os.path.join(out, "curves.md"), "\n".join(lines) + "\n")

    final = final_performance(groups, args.final)
    if final:
        lines = [f"Mean over the last {args.final} training episodes of each seed; mean ± std over seeds.",
                 "", "| group | seeds | steps | return |", "| --- | --- | --- | --- |"]
        for g, (st, rt) in final.items():
            (sm, ss), (rm, rs) = mean_std(st), mean_std(rt)
            lines.append(f"| {g} | {len(st)} | {sm:.1f} ± {ss:.1f} | {rm:.3f} ± {rs:.3f} |")
        names = list(final)
        if len(names) > 1:
            lines += ["", "Pairwise, on the per-seed mean steps: difference of the means (a - b), "
                      "two-sided permutation p-value over the seeds, Welch's t.", "",
                      "| a | b | steps a - b | p (permutation) | Welch t |", "| --- | --- | --- | --- | --- |"]
            for i, a in enumerate(names):
                for b in names[i + 1:]:
                    sa, sb = final[a][0], final[b][0]
                    lines.append(f"| {a} | {b} | {statistics.fmean(sa) - statistics.fmean(sb):+.1f} | "
                                 f"{permutation_test(sa, sb):.3f} | {welch_t(sa, sb):+.2f} |")
        write_text(os.path.join(out, "final.md"), "\n".join(lines) + "\n")

    per_trial, per_group = evaluation(groups, args.eval)
    if per_trial:
        keys = ["group", "trial", "episodes", "success_rate", "mean_steps_success", "mean_steps",
                "stuck_share", "oscillating_share"]
        suffix = "" if args.eval == "eval" else "_" + args.eval
        write_csv(os.path.join(out, f"eval{suffix}.csv"), keys, [[r[k] for k in keys] for r in per_trial])
        lines = ["| group | seeds | success rate | steps (successful) | steps (all) | stuck | turning |",
                 "| --- | --- | --- | --- | --- | --- | --- |"]
        for g, m in per_group.items():
            f = lambda k, p=2: f"{m[k][0]:.{p}f} ± {m[k][1]:.{p}f}" if k in m else "–"
            lines.append(f"| {g} | {m['seeds'][0]} | {f('success_rate')} | {f('mean_steps_success', 1)} | "
                         f"{f('mean_steps', 1)} | {f('stuck_share')} | {f('oscillating_share')} |")
        write_text(os.path.join(out, f"eval{suffix}.md"), "\n".join(lines) + "\n")

    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("analyze.py: matplotlib not installed (apt-get install python3-matplotlib): no figure",
              file=sys.stderr)
        plt = None
    if plt is not None and curves:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for g, (n, st) in curves.items():
            ks = [k + 1 for k, *_ in st]
            for ax, i, label in ((axes[0], 1, "return"), (axes[1], 3, "steps per episode")):
                m = [row[i] for row in st]
                s = [row[i + 1] for row in st]
                ax.plot(ks, m, label=f"{g} (n={n})")
                ax.fill_between(ks, [a - b for a, b in zip(m, s)], [a + b for a, b in zip(m, s)],
                                alpha=0.2)
                ax.set_xlabel("episode")
                ax.set_ylabel(label)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"{title}: EMA {args.smoothing}, mean ± std over seeds")
        fig.tight_layout()
        tmp = os.path.join(out, "learning_curves.tmp.png")
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, os.path.join(out, "learning_curves.png"))
    print(f"analyze.py: wrote {out}")


if __name__ == "__main__":
    main()
