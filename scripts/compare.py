#!/usr/bin/python3
"""Paired comparison of the arms of a navlab run over shared platforms.

    /usr/bin/python3 scripts/compare.py RUN [--platform-key KEY] [--last N]
        [--phase-window PHASE=N ...] [--out FILE.md] [--bootstrap B]
        [--seed S] [--permutations M] [--tests M1,M2,...]

Reads RUN/trials.csv and every trial's RUN/<trial>/episodes.csv; prints
Markdown tables (and writes them to --out FILE.md). Needs the standard library
and numpy only. The same input gives byte-identical output.

Design
  Arms      the `variant` values of trials.csv, or the `agent` column when the
            run has no variants; in order of first appearance.
  Platform  the unit of pairing: the sweep key whose name contains
            `platform` (e.g. env.platform_seed, env.platform_polar; values are
            compared as written in trials.csv), or --platform-key KEY (any
            column of trials.csv, `seed` included). Without such a key the
            `seed` column is used (in the mazes the seed draws the platform).
            Several platform-named sweep keys: choose one with --platform-key.
  Strata    any other sweep key that varies within an arm (e.g. env.plugin)
            splits the analysis: each combination is compared on its own.
  Trials    the trials of one arm on one platform (several seeds) are
            averaged first, so each arm has one value per platform. A trial
            without episodes.csv, or with fewer rows than its resolved.toml
            asks for (a run in progress), is incomplete: it is listed and left
            out, never averaged.

Value of a trial, per phase (the `phase` column; `main` if there is none)
  Learning phases: the mean over the trial's last N episodes of the phase
  (--last N, default 100). Phases that do not learn (probe trials): the mean
  over all their episodes. A phase does not learn when a trial's
  resolved.toml has a [[phase]] table with its name and `learn = false`, or,
  without that, when its name is probe*, eval*, or test*.
  --phase-window PHASE=N overrides both (N = 0 or `all`: every episode).
  --tests M1,M2,... tests (and Holm-corrects over) only the measures named,
  declared before the run (e.g. success,latency,target_quadrant_share); an
  entry PHASE:M names a measure of one phase only (probe:platform_crossings).
  The per-arm table still lists every measure.
  Means skip NaN. Measures: success, latency, path_length,
  mean_distance_to_platform, cumulative_search_error, target_quadrant_share,
  opposite_quadrant_share, platform_crossings, annulus_crossings,
  wall_zone_share, corridor_share, initial_heading_error, stuck_share (share
  of episodes with stuck != no) and strategy_<name> (share of episodes of
  each strategy that occurs in the phase). Columns absent from episodes.csv
  are skipped and named.

Statistics, per stratum and phase
  Per arm   mean +- half-width of the 95% Student t interval over platforms
            (mean +- t_{0.975, n-1} sd / sqrt(n)), and n.
  Per pair  (a, b) of arms (a listed first) and per measure, over the
            platforms both arms have (platforms of one arm only are counted
            and left out): mean paired difference a - b; percentile bootstrap
            95% CI of the mean difference (B = --bootstrap resamples of
            platforms, default 10000; numpy default_rng(--seed), so every
            measure with the same n sees the same resamples); Cohen's
            d_z = mean diff / sd of diffs (sd with n - 1; `inf (sd=0)` or
            `-inf (sd=0)` when every difference is the same non-zero value,
            `sd=0, no difference` when all are 0); the two-sided paired
            sign-flip permutation p-value of |sum of diffs| (all 2^n sign
            patterns when n <= 20, the observed one included; else
            --permutations random patterns, default 100000, seeded,
            p = (hits + 1) / (M + 1)); and Holm's correction over all
            pair x measure tests of the phase (in a stratum).
            The smallest p the exact sign-flip test can give is
            2 / 2^n = 1 / 2^(n-1), stated for every pair; with n <= 5
            platforms it cannot reach 0.05 and a warning is printed (Markdown
            and stderr). A second warning says when even that smallest p,
            times the number m of Holm tests, exceeds 0.05: then no Holm-
            corrected difference can be significant (8 platforms allow
            m <= 6; 10 allow m <= 25).
  Unpaired  when two arms share no platform the pair falls back to the
            unpaired permutation test of the difference of means (all
            relabellings when there are at most --permutations, else random
            ones), a bootstrap CI resampling each arm on its own, and Cohen's
            d_s (pooled sd); the table says so.

Output
  A header (arms, platform key, strata, trial counts), the incomplete trials,
  then per stratum and phase: how a trial's value is taken, the platforms per
  arm, the per-arm table (rows: measures; cells: mean +- half-width (n)) and
  the pair table (a, b, measure, n, mean diff, bootstrap CI, effect, p,
  p (Holm), test). Numbers are rounded for reading; `—` means undefined.

Example
    /usr/bin/python3 scripts/compare.py runs/probe --phase-window probe=all \\
        --out runs/probe/compare.md
Tests: /usr/bin/python3 tests/scripts/compare_test.py (ctest -R compare_script).
"""
import argparse
import csv
import itertools
import math
import os
import sys
import tomllib
from collections import OrderedDict

import numpy as np

MEASURES = [
    "success", "latency", "path_length", "mean_distance_to_platform",
    "cumulative_search_error", "target_quadrant_share", "opposite_quadrant_share",
    "platform_crossings", "annulus_crossings", "wall_zone_share", "corridor_share",
    "initial_heading_error",
]
STRATEGIES = ["direct", "focal", "directed", "chaining", "scanning", "thigmotaxis",
              "random", "perseverance", "unclassified"]
NON_LEARNING_PREFIXES = ("probe", "eval", "test")
EXACT_SIGN_FLIP_MAX_N = 20
ALPHA = 0.05


class InputError(Exception):
    pass


# ---------------------------------------------------------------- statistics

def _betacf(a, b, x):
    """Continued fraction of the regularised incomplete beta (modified Lentz)."""
    tiny, eps = 1e-300, 1e-15
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 10000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < eps:
            break
    return h


def betainc(a, b, x):
    """Regularised incomplete beta I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    lbt = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
           + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(lbt) * _betacf(a, b, x) / a
    return 1.0 - math.exp(lbt) * _betacf(b, a, 1.0 - x) / b


def t_cdf(t, df):
    x = df / (df + t * t)
    tail = 0.5 * betainc(df / 2.0, 0.5, x)
    return 1.0 - tail if t > 0 else tail


def t_quantile(p, df):
    """Quantile of Student's t with df degrees of freedom (bisection)."""
    if not 0.0 < p < 1.0:
        raise ValueError("p must lie in (0, 1)")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)


def mean_of(values):
    """Mean, exactly the value when all values are equal (math.fsum otherwise)."""
    x = [float(v) for v in values]
    if not x:
        return math.nan
    if min(x) == max(x):
        return x[0]
    return math.fsum(x) / len(x)


def sd_of(values):
    """Sample standard deviation (n - 1), exactly 0 when all values are equal."""
    x = [float(v) for v in values]
    if len(x) < 2:
        return math.nan
    if min(x) == max(x):
        return 0.0
    m = math.fsum(x) / len(x)
    return math.sqrt(math.fsum((v - m) ** 2 for v in x) / (len(x) - 1))


def t_interval(values, level=0.95):
    """(mean, half-width of the Student t interval); half-width NaN for n < 2."""
    n = len(values)
    if n == 0:
        return math.nan, math.nan
    mean = mean_of(values)
    if n < 2:
        return mean, math.nan
    sd = sd_of(values)
    return mean, t_quantile(0.5 + level / 2.0, n - 1) * sd / math.sqrt(n)


def _ties_tolerance(values):
    return 1e-9 * max(1.0, float(np.sum(np.abs(values))))


def sign_flip_p(diffs, permutations=100000, seed=0):
    """Two-sided paired sign-flip p-value of sum(diffs) (i.e. of the mean).

    Returns (p, exact). Exact enumeration of all 2^n patterns for
    n <= EXACT_SIGN_FLIP_MAX_N, else Monte Carlo with (hits + 1) / (M + 1).
    """
    d = np.asarray(diffs, dtype=float)
    n = len(d)
    if n == 0:
        return math.nan, True
    observed = abs(float(np.sum(d)))
    tol = _ties_tolerance(d)
    if n <= EXACT_SIGN_FLIP_MAX_N:
        sums = np.zeros(1)
        for v in d:
            sums = np.concatenate((sums + v, sums - v))
        hits = int(np.count_nonzero(np.abs(sums) >= observed - tol))
        return hits / float(len(sums)), True
    rng = np.random.default_rng(seed)
    hits, left = 0, permutations
    while left > 0:
        k = min(left, 10000)
        signs = rng.integers(0, 2, size=(k, n)) * 2 - 1
        hits += int(np.count_nonzero(np.abs(signs @ d) >= observed - tol))
        left -= k
    return (hits + 1) / float(permutations + 1), False


def unpaired_permutation_p(a, b, permutations=100000, seed=0):
    """Two-sided permutation p-value of mean(a) - mean(b); (p, exact)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    na, nb = len(a), len(b)
    if na == 0 or nb == 0:
        return math.nan, True
    pooled = np.concatenate((a, b))
    total, n = float(np.sum(pooled)), na + nb
    tol = _ties_tolerance(pooled) / min(na, nb)

    def stat(sa):
        return np.abs(sa / na - (total - sa) / nb)

    observed = float(stat(float(np.sum(a))))

    if math.comb(n, na) <= permutations:
        idx = np.array(list(itertools.combinations(range(n), na)), dtype=np.int64)
        s = stat(pooled[idx].sum(axis=1))
        return int(np.count_nonzero(s >= observed - tol)) / float(len(idx)), True
    rng = np.random.default_rng(seed)
    hits, left = 0, permutations
    while left > 0:
        k = min(left, 10000)
        perm = np.argsort(rng.random((k, n)), axis=1)[:, :na]
        hits += int(np.count_nonzero(stat(pooled[perm].sum(axis=1)) >= observed - tol))
        left -= k
    return (hits + 1) / float(permutations + 1), False


def bootstrap_ci(diffs, b=10000, seed=0, level=0.95):
    """Percentile bootstrap CI of the mean of `diffs` (resampling its entries)."""
    d = np.asarray(diffs, dtype=float)
    if len(d) == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(b, len(d)))].mean(axis=1)
    lo, hi = np.percentile(means, [50.0 * (1 - level), 50.0 * (1 + level)])
    return float(lo), float(hi)


def bootstrap_ci_unpaired(a, b, resamples=10000, seed=0, level=0.95):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) == 0 or len(b) == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    ma = a[rng.integers(0, len(a), size=(resamples, len(a)))].mean(axis=1)
    mb = b[rng.integers(0, len(b), size=(resamples, len(b)))].mean(axis=1)
    lo, hi = np.percentile(ma - mb, [50.0 * (1 - level), 50.0 * (1 + level)])
    return float(lo), float(hi)


def cohen_dz(diffs):
    """(d_z, note): mean / sd of the paired differences."""
    d = np.asarray(diffs, dtype=float)
    if len(d) < 2:
        return math.nan, "n<2"
    mean, sd = mean_of(d), sd_of(d)
    if sd <= 1e-12 * max(1.0, float(np.max(np.abs(d)))):
        if abs(mean) <= 1e-12 * max(1.0, float(np.max(np.abs(d)))):
            return math.nan, "sd=0, no difference"
        return math.copysign(math.inf, mean), "sd=0"
    return mean / sd, ""


def cohen_ds(a, b):
    """(d_s, note): difference of means / pooled sd."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    na, nb = len(a), len(b)
    if na < 2 or nb < 2:
        return math.nan, "n<2"
    mean = mean_of(a) - mean_of(b)
    pooled = math.sqrt(((na - 1) * sd_of(a) ** 2 + (nb - 1) * sd_of(b) ** 2)
                       / (na + nb - 2))
    if pooled <= 1e-12 * max(1.0, float(np.max(np.abs(np.concatenate((a, b)))))):
        if abs(mean) <= 1e-12:
            return math.nan, "sd=0, no difference"
        return math.copysign(math.inf, mean), "sd=0"
    return mean / pooled, ""


def holm(pvalues):
    """Holm-adjusted p-values, in the input order (NaN entries stay NaN, not counted)."""
    idx = [i for i, p in enumerate(pvalues) if not math.isnan(p)]
    order = sorted(idx, key=lambda i: pvalues[i])  # stable: ties keep input order
    m = len(order)
    out = [math.nan] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out


def smallest_sign_flip_p(n):
    return 2.0 / 2.0 ** n if n > 0 else math.nan


def smallest_unpaired_p(na, nb):
    c = math.comb(na + nb, na)
    return (2.0 if na == nb else 1.0) / c


def smallest_reachable_p(shared, na, nb, permutations):
    """The smallest p this tool can report for a pair (paired if shared > 0)."""
    if shared:
        exact = smallest_sign_flip_p(shared)
        if shared > EXACT_SIGN_FLIP_MAX_N:
            return max(exact, 1.0 / (permutations + 1))
        return exact
    exact = smallest_unpaired_p(na, nb)
    if math.comb(na + nb, na) > permutations:
        return max(exact, 1.0 / (permutations + 1))
    return exact


# --------------------------------------------------------------------- input

def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def to_float(text):
    if text is None:
        return math.nan
    t = text.strip().lower()
    if t in ("", "nan", "-nan"):
        return math.nan
    if t in ("true", "yes"):
        return 1.0
    if t in ("false", "no"):
        return 0.0
    try:
        return float(t)
    except ValueError:
        return math.nan


def nanmean(values):
    return mean_of([x for x in values if not math.isnan(x)])


def read_resolved(trial_dir):
    path = os.path.join(trial_dir, "resolved.toml")
    if not os.path.exists(path):
        return None
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError):
        return None


def trial_status(trial_dir):
    """The trial's status.toml (navlab run writes one per trial), or None for
    runs made before it existed."""
    path = os.path.join(trial_dir, "status.toml")
    if not os.path.exists(path):
        return None
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError):
        return {"state": "unreadable status.toml"}


def expected_episodes(resolved):
    """Episodes a complete trial has, from resolved.toml, or None if unknown."""
    if not resolved:
        return None
    phases = resolved.get("phase")
    if isinstance(phases, list) and phases:
        counts = [p.get("episodes") for p in phases if isinstance(p, dict)]
        if len(counts) == len(phases) and all(isinstance(c, int) for c in counts):
            return sum(counts)
        return None
    n = resolved.get("experiment", {}).get("episodes")
    return n if isinstance(n, int) else None


def non_learning_phases(resolved):
    out = set()
    phases = (resolved or {}).get("phase")
    if isinstance(phases, list):
        for p in phases:
            if isinstance(p, dict) and p.get("learn") is False and isinstance(p.get("name"), str):
                out.add(p["name"])
    return out


class Run:
    """trials.csv with its episodes, grouped by arm, stratum and platform."""

    def __init__(self, run_dir, platform_key=None):
        self.run_dir = run_dir
        trials_csv = os.path.join(run_dir, "trials.csv")
        if not os.path.exists(trials_csv):
            raise InputError(f"{trials_csv} not found: is this a navlab output folder?")
        with open(trials_csv, newline="") as f:
            reader = csv.DictReader(f)
            columns = list(reader.fieldnames or [])
            self.trials = list(reader)
        for c in ("trial", "variant", "seed", "path"):
            if c not in columns:
                raise InputError(f"{trials_csv}: no `{c}` column (columns: {', '.join(columns)})")
        fixed = {"trial", "variant", "seed", "env", "agent", "path"}
        self.sweep_keys = [c for c in columns if c not in fixed]
        self.notes = []

        if any(t["variant"] for t in self.trials):
            self.arm_column = "variant"
        else:
            if "agent" not in columns:
                raise InputError(f"{trials_csv}: no variants and no `agent` column")
            self.arm_column = "agent"

        if platform_key:
            if platform_key not in columns:
                raise InputError(f"--platform-key {platform_key}: not a column of trials.csv "
                                 f"(columns: {', '.join(columns)})")
            self.platform_key = platform_key
        else:
            candidates = [k for k in self.sweep_keys if "platform" in k]
            if len(candidates) > 1:
                raise InputError("several sweep keys name a platform (" + ", ".join(candidates)
                                 + "): choose the unit of pairing with --platform-key")
            if candidates:
                self.platform_key = candidates[0]
            else:
                self.platform_key = "seed"
                self.notes.append("No sweep key names a platform: the `seed` column is the "
                                  "platform (in the mazes the seed draws the platform).")

        self.arms = list(OrderedDict.fromkeys(t[self.arm_column] for t in self.trials))
        # Sweep keys other than the platform that vary within an arm split the
        # analysis; those fixed by the arm (agent.plugin when arms are agents) do not.
        self.strata_keys = []
        for k in self.sweep_keys:
            if k == self.platform_key:
                continue
            per_arm = {}
            for t in self.trials:
                per_arm.setdefault(t[self.arm_column], set()).add(t[k])
            if any(len(v) > 1 for v in per_arm.values()):
                self.strata_keys.append(k)

        self.incomplete = []  # (trial row, reason)
        self.complete = []    # (trial row, episode rows)
        self.non_learning = set()
        self.columns_seen = set()
        for t in self.trials:
            tdir = os.path.join(run_dir, t["trial"])
            path = os.path.join(run_dir, t["path"])
            status = trial_status(tdir)
            if status is not None and status.get("state") != "complete":
                done = status.get("episodes_done")
                total = status.get("episodes")
                at = f" at episode {done} of {total}" if done is not None and total else ""
                self.incomplete.append((t, f"{status.get('state')}{at} (status.toml)"))
                continue
            if not os.path.exists(path):
                self.incomplete.append((t, "no episodes.csv"))
                continue
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                rows = list(reader)
                self.columns_seen.update(reader.fieldnames or [])
            resolved = read_resolved(tdir)
            want = expected_episodes(resolved)
            if want is not None and len(rows) < want:
                self.incomplete.append((t, f"{len(rows)} of {want} episodes (in progress?)"))
                continue
            if not rows:
                self.incomplete.append((t, "episodes.csv has no episodes"))
                continue
            self.non_learning |= non_learning_phases(resolved)
            self.complete.append((t, rows))

    def stratum(self, t):
        return tuple((k, t[k]) for k in self.strata_keys)


def phase_of(row):
    return row.get("phase") or "main"


def learns(phase, run):
    if phase in run.non_learning:
        return False, "[[phase]] learn = false"
    if phase.lower().startswith(NON_LEARNING_PREFIXES):
        return False, "name"
    return True, ""


def trial_values(rows, window, measures, strategies, stuck_share):
    """measure -> value of one trial in one phase (rows: that phase, in order)."""
    if window:
        rows = rows[-window:]
    out = {}
    for m in measures:
        out[m] = nanmean([to_float(r.get(m)) for r in rows])
    if stuck_share:
        stuck = [(r.get("stuck") or "").strip() for r in rows]
        known = [s for s in stuck if s and s.lower() != "nan"]
        out["stuck_share"] = (sum(1 for s in known if s != "no") / len(known)
                              if known else math.nan)
    if strategies:
        strat = [(r.get("strategy") or "").strip() for r in rows]
        strat = [s for s in strat if s and s.lower() != "nan"]
        for s in strategies:
            out["strategy_" + s] = (sum(1 for x in strat if x == s) / len(strat)
                                    if strat else math.nan)
    return out


# -------------------------------------------------------------------- output

def fnum(x):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0:
        return "0"
    a = abs(x)
    if a >= 1000:
        s = f"{x:.1f}"
    elif a >= 1:
        s = f"{x:.3f}"
    elif a >= 0.001:
        s = f"{x:.4f}"
    else:
        s = f"{x:.3e}"
    return "0" if float(s) == 0 else s


def fp(p):
    if p is None or math.isnan(p):
        return "—"
    return f"{p:.6g}"


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |",
             "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def parse_windows(items):
    out = {}
    for item in items or []:
        if "=" not in item:
            raise InputError(f"--phase-window {item}: expected PHASE=N")
        name, n = item.rsplit("=", 1)
        if n.strip().lower() == "all":
            out[name] = 0
            continue
        try:
            out[name] = int(n)
        except ValueError:
            raise InputError(f"--phase-window {item}: N must be an integer or `all`") from None
        if out[name] < 0:
            raise InputError(f"--phase-window {item}: N must be >= 0")
    return out


def analyse(args):
    run = Run(args.run, args.platform_key)
    windows = parse_windows(args.phase_window)
    out = []
    warnings = []
    name = os.path.basename(os.path.normpath(args.run))
    out.append(f"# Comparison of the arms of `{name}`")
    out.append("")
    arm_desc = "variant" if run.arm_column == "variant" else "agent (the run has no variants)"
    out.append(f"- Arms ({arm_desc}): " + ", ".join(f"`{a}`" for a in run.arms))
    out.append(f"- Unit of pairing: the platform, `{run.platform_key}`; the trials of one arm "
               "on one platform (seeds) are averaged first.")
    if run.strata_keys:
        out.append("- Compared separately for each value of: "
                   + ", ".join(f"`{k}`" for k in run.strata_keys))
    out.append(f"- Trials: {len(run.trials)} in trials.csv, {len(run.complete)} complete, "
               f"{len(run.incomplete)} incomplete (left out).")
    for n in run.notes:
        out.append(f"- {n}")
    present = [m for m in MEASURES if m in run.columns_seen]
    missing = [m for m in MEASURES + ["stuck", "strategy"] if m not in run.columns_seen]
    if missing:
        out.append("- Not in episodes.csv (skipped): " + ", ".join(f"`{m}`" for m in missing))
    out.append(f"- Seeds: bootstrap and Monte Carlo seed {args.seed}, B = {args.bootstrap}.")
    out.append("")

    if run.incomplete:
        out.append("## Incomplete trials (left out)")
        out.append("")
        rows = [[f"`{t['trial']}`", f"`{t[run.arm_column]}`", t[run.platform_key], t["seed"],
                 reason] for t, reason in run.incomplete]
        out += table(["trial", "arm", "platform", "seed", "reason"], rows)
        out.append("")
        for t, reason in run.incomplete:
            warnings.append(f"incomplete trial left out: {t['trial']} ({reason})")

    all_phases = {phase_of(r) for _, rows in run.complete for r in rows}
    for p in windows:
        if p not in all_phases:
            msg = (f"WARNING: --phase-window {p}=...: no episode has phase `{p}` (phases: "
                   + ", ".join(sorted(all_phases)) + ")")
            out.append(f"- **{msg}**")
            out.append("")
            warnings.append(msg)
    strata = list(OrderedDict.fromkeys(run.stratum(t) for t, _ in run.complete))
    if not strata:
        out.append("No complete trial: nothing to compare.")
    for stratum in strata:
        trials = [(t, rows) for t, rows in run.complete if run.stratum(t) == stratum]
        prefix = "##"
        if run.strata_keys:
            label = ", ".join(f"{k}={v}" for k, v in stratum)
            out.append(f"## {label}")
            out.append("")
            prefix = "###"
        phases = []
        for _, rows in trials:
            for r in rows:
                p = phase_of(r)
                if p not in phases:
                    phases.append(p)
        for phase in phases:
            analyse_phase(run, trials, phase, windows, present, args, out, warnings,
                          prefix, stratum)
    return "\n".join(out).rstrip("\n") + "\n", warnings


def analyse_phase(run, trials, phase, windows, present, args, out, warnings, prefix, stratum):
    learn, why = learns(phase, run)
    kind = ("learns" if learn else "does not learn ("
            + ("resolved.toml" if why != "name" else "by its name") + ")")
    if phase in windows:
        window = windows[phase]
        how = (f"its last {window} episodes" if window else "all its episodes")
        how += " of the phase (--phase-window)"
    elif learn:
        window = args.last
        how = f"its last {window} episodes of the phase (--last)"
    else:
        window = 0
        how = "all its episodes of the phase"
    per_trial = []
    for t, rows in trials:
        prow = [r for r in rows if phase_of(r) == phase]
        if prow:
            def order(item):
                k, r = item
                e = to_float(r.get("episode"))
                return (e if not math.isnan(e) else math.inf, k)
            prow = [r for _, r in sorted(enumerate(prow), key=order)]
            per_trial.append((t, prow))
    seen_strategies = set()
    for _, prow in per_trial:
        seen_strategies.update((r.get("strategy") or "").strip() for r in prow)
    strategies = [s for s in STRATEGIES if s in seen_strategies]
    strategies += sorted(s for s in seen_strategies
                         if s and s not in STRATEGIES and s.lower() != "nan")
    measures = list(present)
    names = list(measures)
    has_stuck = "stuck" in run.columns_seen
    if has_stuck:
        names.append("stuck_share")
    names += ["strategy_" + s for s in strategies]

    # arm -> platform -> measure -> list of trial values
    acc = OrderedDict((a, OrderedDict()) for a in run.arms)
    for t, prow in per_trial:
        vals = trial_values(prow, window, measures, strategies, has_stuck)
        plat = acc[t[run.arm_column]].setdefault(t[run.platform_key], {})
        for m in names:
            plat.setdefault(m, []).append(vals.get(m, math.nan))
    arms = [a for a in run.arms if acc[a]]
    # arm -> measure -> platform -> value (mean over seeds; NaN trials skipped)
    value = {a: {m: OrderedDict() for m in names} for a in arms}
    for a in arms:
        for plat, ms in acc[a].items():
            for m in names:
                v = nanmean(ms[m])
                if not math.isnan(v):
                    value[a][m][plat] = v

    out.append(f"{prefix} Phase `{phase}`")
    out.append("")
    out.append(f"The phase {kind}: the value of a trial is the mean over {how}; "
               "NaN skipped.")
    out.append("")
    plats = {a: list(acc[a].keys()) for a in arms}
    absent = [a for a in run.arms if a not in arms]
    if absent:
        out.append("Arms without a complete trial in this phase: "
                   + ", ".join(f"`{a}`" for a in absent) + ".")
        out.append("")
    if window:
        short = [t["trial"] for t, prow in per_trial if len(prow) < window]
        if short:
            out.append(f"{len(short)} trial(s) have fewer than {window} episodes in this phase "
                       "(all of theirs are used): " + ", ".join(f"`{t}`" for t in short[:5])
                       + (", ..." if len(short) > 5 else "") + ".")
            out.append("")
    ntrials = {a: sum(1 for t, _ in per_trial if t[run.arm_column] == a) for a in arms}
    out.append("Platforms per arm: " + "; ".join(
        f"`{a}` {len(plats[a])} ({ntrials[a]} trials)" for a in arms) + ".")
    out.append("")

    # ---- per arm
    out.append(f"{prefix}# Per arm: mean ± 95% CI over platforms")
    out.append("")
    out.append("Student t interval: mean ± t(0.975, n−1)·sd/√n over the platform values; "
               "(n) = platforms; ± — when n < 2.")
    out.append("")
    rows = []
    for m in names:
        r = [m]
        for a in arms:
            v = list(value[a][m].values())
            mean, half = t_interval(v)
            r.append(f"{fnum(mean)} ± {fnum(half)} ({len(v)})" if v else "— (0)")
        rows.append(r)
    out += table(["measure"] + [f"`{a}`" for a in arms], rows)
    out.append("")

    if len(arms) < 2:
        out.append("One arm only: no comparison.")
        out.append("")
        return

    # ---- pairs: every measure, or the pre-registered ones (--tests)
    tested = [m for m in names
              if not args.tests or m in args.tests or f"{phase}:{m}" in args.tests]
    tests = []  # dicts
    pair_info = []
    for i, a in enumerate(arms):
        for b in arms[i + 1:]:
            shared = [p for p in plats[a] if p in set(plats[b])]
            pair_info.append((a, b, shared))
            for m in tested:
                va, vb = value[a][m], value[b][m]
                rec = dict(a=a, b=b, measure=m, paired=bool(shared))
                if shared:
                    common = [p for p in shared if p in va and p in vb]
                    d = [va[p] - vb[p] for p in common]
                    rec["n"] = str(len(d))
                    rec["diff"] = mean_of(d)
                    rec["ci"] = bootstrap_ci(d, args.bootstrap, args.seed)
                    rec["es"], rec["es_note"] = cohen_dz(d)
                    rec["p"], exact = sign_flip_p(d, args.permutations, args.seed)
                    rec["test"] = ("sign-flip, exact" if exact
                                   else f"sign-flip, MC {args.permutations}")
                    rec["nmin"] = len(d)
                else:
                    xa, xb = list(va.values()), list(vb.values())
                    rec["n"] = f"{len(xa)}+{len(xb)}"
                    rec["diff"] = mean_of(xa) - mean_of(xb)
                    rec["ci"] = bootstrap_ci_unpaired(xa, xb, args.bootstrap, args.seed)
                    rec["es"], rec["es_note"] = cohen_ds(xa, xb)
                    rec["p"], exact = unpaired_permutation_p(xa, xb, args.permutations,
                                                             args.seed)
                    rec["test"] = ("UNPAIRED permutation, exact" if exact
                                   else f"UNPAIRED permutation, MC {args.permutations}")
                    rec["na"], rec["nb"] = len(xa), len(xb)
                tests.append(rec)
    adjusted = holm([t["p"] for t in tests])
    m_tests = sum(1 for t in tests if not math.isnan(t["p"]))

    out.append(f"{prefix}# Pairs: difference a − b")
    out.append("")
    label = " ".join(f"{k}={v}" for k, v in stratum)
    where = f"phase {phase}" + (f", {label}" if label else "")
    for a, b, shared in pair_info:
        if shared:
            n = len(shared)
            pmin = smallest_sign_flip_p(n)
            line = (f"- `{a}` vs `{b}`: paired over {n} shared platforms; the exact "
                    f"two-sided sign-flip test can reach p = 2/2^{n} = {fp(pmin)} at best")
            if n > EXACT_SIGN_FLIP_MAX_N:
                line += (f" (n > {EXACT_SIGN_FLIP_MAX_N}: Monte Carlo with "
                         f"{args.permutations} patterns, p >= 1/{args.permutations + 1})")
            out.append(line + ".")
            only = [p for p in plats[a] + plats[b] if p not in shared]
            if only:
                out.append(f"  Platforms of one arm only, left out of the pair: {len(only)}.")
            if n <= 5:
                msg = (f"WARNING: `{a}` vs `{b}` ({where}): with {n} platforms the smallest "
                       f"possible p is {fp(pmin)} > {ALPHA}: no difference can be significant.")
                out.append(f"  **{msg}**")
                warnings.append(msg)
        else:
            na, nb = len(plats[a]), len(plats[b])
            pmin = smallest_unpaired_p(na, nb)
            out.append(f"- `{a}` vs `{b}`: NO SHARED PLATFORM: unpaired permutation test over "
                       f"{na} + {nb} platforms (difference of means, Cohen's d_s with pooled "
                       f"sd); smallest possible p = {fp(pmin)}.")
            if pmin > ALPHA:
                msg = (f"WARNING: `{a}` vs `{b}` ({where}): the smallest possible p is "
                       f"{fp(pmin)} > {ALPHA}: no difference can be significant.")
                out.append(f"  **{msg}**")
                warnings.append(msg)
    reachable = [smallest_reachable_p(len(sh), len(plats[a]), len(plats[b]),
                                      args.permutations) for a, b, sh in pair_info]
    holm_min = min(1.0, m_tests * min(reachable)) if m_tests else math.nan
    out.append(f"- Holm over the {m_tests} pair × measure tests of this phase: the smallest "
               f"adjusted p the design can give is {m_tests} × {fp(min(reachable))} = "
               f"{fp(holm_min)}.")
    if m_tests and holm_min > ALPHA:
        msg = (f"WARNING: {where}: after Holm's correction over {m_tests} tests no "
               f"difference can reach p < {ALPHA} (smallest adjusted p {fp(holm_min)}).")
        out.append(f"  **{msg}**")
        warnings.append(msg)
    out.append("")
    out.append(f"Bootstrap: percentile 95% CI of the mean difference, {args.bootstrap} "
               "resamples of platforms. Effect: Cohen's d_z = mean diff / sd of diffs (paired) "
               "or d_s (unpaired). p: two-sided permutation test; Holm over the "
               f"{m_tests} tests of this table.")
    out.append("")
    rows = []
    for rec, ph in zip(tests, adjusted):
        es = fnum(rec["es"])
        if rec["es_note"]:
            es = f"{es} ({rec['es_note']})" if not math.isnan(rec["es"]) else rec["es_note"]
        rows.append([f"`{rec['a']}`", f"`{rec['b']}`", rec["measure"], rec["n"],
                     fnum(rec["diff"]), f"[{fnum(rec['ci'][0])}, {fnum(rec['ci'][1])}]",
                     es, fp(rec["p"]), fp(ph), rec["test"]])
    out += table(["a", "b", "measure", "n", "mean diff", "bootstrap 95% CI", "effect",
                  "p", "p (Holm)", "test"], rows)
    out.append("")


def main(argv=None):
    ap = argparse.ArgumentParser(
        usage="%(prog)s RUN [options]", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", metavar="RUN", help="navlab output folder (with trials.csv)")
    ap.add_argument("--platform-key", default=None, metavar="KEY",
                    help="column of trials.csv that identifies the platform")
    ap.add_argument("--last", type=int, default=100, metavar="N",
                    help="episodes at the end of a learning phase (default 100)")
    ap.add_argument("--phase-window", action="append", default=[], metavar="PHASE=N",
                    help="last N episodes of PHASE (0 or `all`: every episode)")
    ap.add_argument("--out", default=None, metavar="FILE.md",
                    help="also write the Markdown to this file")
    ap.add_argument("--bootstrap", type=int, default=10000, metavar="B",
                    help="bootstrap resamples of platforms (default 10000)")
    ap.add_argument("--seed", type=int, default=0, metavar="S",
                    help="seed of the bootstrap and Monte Carlo draws (default 0)")
    ap.add_argument("--tests", default=None, metavar="M1,M2,...",
                    help="test (and Holm-correct over) only these measures, e.g. "
                    "success,latency,probe:target_quadrant_share (PHASE:M: in that "
                    "phase only); the per-arm table keeps all")
    ap.add_argument("--permutations", type=int, default=100000, metavar="M",
                    help="random sign patterns / relabellings when exact enumeration is "
                    "too large (default 100000)")
    args = ap.parse_args(argv)
    if args.last < 1:
        ap.error("--last must be >= 1")
    if args.tests is not None:
        args.tests = [m.strip() for m in args.tests.split(",") if m.strip()]
        known = set(MEASURES) | {"stuck_share"} | {"strategy_" + s for s in STRATEGIES}
        unknown = [m for m in args.tests if m.rsplit(":", 1)[-1] not in known]
        if unknown or not args.tests:
            ap.error("--tests: unknown measure(s) " + ", ".join(unknown)
                     + "; known: " + ", ".join(sorted(known)))
    if args.bootstrap < 1 or args.permutations < 1:
        ap.error("--bootstrap and --permutations must be >= 1")
    try:
        text, warnings = analyse(args)
    except InputError as e:
        print(f"compare.py: {e}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    for w in warnings:
        print(f"compare.py: {w}", file=sys.stderr)
    if args.out:
        with open(args.out, "w", newline="\n") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
