"""The comparison of arms per stratum and phase (the design and the tests),
the summary per group and the evaluation tables, from a `rundir.Run`."""
import itertools
import math
import os
from collections import OrderedDict, defaultdict

import pandas as pd

from . import rundir, stats
from .rundir import MEASURES, STRATEGIES, InputError


def parse_windows(items):
    """--phase-window PHASE=N items -> {phase: N} (0 = every episode)."""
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


def known_measures():
    return set(MEASURES) | {"stuck_share"} | {"strategy_" + s for s in STRATEGIES}


class PhaseAnalysis:
    """One stratum x phase: the value of every trial, the value of every arm
    on every platform (seeds averaged), the per-arm intervals and the pair tests."""

    def __init__(self, run, trials, stratum, phase, windows, options):
        self.run, self.stratum, self.phase = run, stratum, phase
        self.learn, why = run.learns(phase)
        self.kind = ("learns" if self.learn else "does not learn ("
                     + ("resolved.toml" if why != "name" else "by its name") + ")")
        if phase in windows:
            self.window = windows[phase]
            self.how = (f"its last {self.window} episodes" if self.window else "all its episodes")
            self.how += " of the phase (--phase-window)"
        elif self.learn:
            self.window = options.last
            self.how = f"its last {self.window} episodes of the phase (--last)"
        else:
            self.window = 0
            self.how = "all its episodes of the phase"
        self.notes, self.warnings = [], []
        per_trial = []
        for t in trials:
            rows = rundir.phase_rows(t.episodes, phase)
            if len(rows):
                per_trial.append((t, rows))
        seen = set()
        for _, rows in per_trial:
            if "strategy" in rows.columns:
                seen.update(rows["strategy"].tolist())
        strategies = [s for s in STRATEGIES if s in seen]
        strategies += sorted(s for s in seen if s and s not in STRATEGIES and s.lower() != "nan")
        measures = [m for m in MEASURES if m in run.columns_seen]
        names = list(measures)
        has_stuck = "stuck" in run.columns_seen
        if has_stuck:
            names.append("stuck_share")
        names += ["strategy_" + s for s in strategies]
        self.names = names

        # trial values, then arm -> platform -> measure -> [trial values]
        self.trial_values = []
        acc = OrderedDict((a, OrderedDict()) for a in run.arms)
        for t, rows in per_trial:
            vals = rundir.trial_values(rows, self.window, measures, strategies, has_stuck)
            self.trial_values.append((t, vals))
            plat = acc[t.arm].setdefault(t.platform, {})
            for m in names:
                plat.setdefault(m, []).append(vals.get(m, math.nan))
        self.arms = [a for a in run.arms if acc[a]]
        self.absent = [a for a in run.arms if not acc[a] and
                       any(t.arm == a and t.stratum == stratum for t in run.trials)]
        self.trials_per_platform = {a: {p: len(next(iter(ms.values()), []))
                                        for p, ms in acc[a].items()} for a in self.arms}
        # arm -> measure -> platform -> value (mean over seeds; NaN trials skipped)
        self.value = {a: {m: OrderedDict() for m in names} for a in self.arms}
        for a in self.arms:
            for plat, ms in acc[a].items():
                for m in names:
                    v = stats.nanmean(ms[m])
                    if not math.isnan(v):
                        self.value[a][m][plat] = v
        self.plats = {a: list(acc[a].keys()) for a in self.arms}
        self.ntrials = {a: sum(1 for t, _ in per_trial if t.arm == a) for a in self.arms}
        if self.window:
            short = [t.name for t, rows in per_trial if len(rows) < self.window]
            if short:
                self.notes.append(
                    f"{len(short)} trial(s) have fewer than {self.window} episodes in this "
                    "phase (all of theirs are used): " + ", ".join(f"`{s}`" for s in short[:5])
                    + (", ..." if len(short) > 5 else "") + ".")
        self.per_arm = {}
        for a in self.arms:
            for m in names:
                v = list(self.value[a][m].values())
                self.per_arm[(a, m)] = (*stats.t_interval(v), len(v))
        # pooled run folders: the same over each folder's blocks (the mazes
        # apart), run name -> (arm, measure) -> (mean, half-width, n)
        self.per_arm_run = OrderedDict()
        if run.pooled:
            block_run = {t.platform: t.run_name for t, _ in per_trial}
            for r in OrderedDict.fromkeys(t.run_name for t, _ in per_trial):
                self.per_arm_run[r] = {}
                for a in self.arms:
                    for m in names:
                        v = [x for b, x in self.value[a][m].items() if block_run[b] == r]
                        self.per_arm_run[r][(a, m)] = (*stats.t_interval(v), len(v))
        self._pairs(options)

    @property
    def label(self):
        s = self.run.stratum_label(self.stratum)
        return f"phase {self.phase}" + (f", {s}" if s else "")

    def _pairs(self, options):
        arms, value, plats = self.arms, self.value, self.plats
        tested = [m for m in self.names if not options.tests or m in options.tests
                  or f"{self.phase}:{m}" in options.tests]
        self.tests, self.pair_info = [], []
        if len(arms) < 2:
            self.m_tests, self.holm_floor = 0, math.nan
            return
        for i, a in enumerate(arms):
            for b in arms[i + 1:]:
                shared = [p for p in plats[a] if p in set(plats[b])]
                self.pair_info.append((a, b, shared))
                for m in tested:
                    va, vb = value[a][m], value[b][m]
                    rec = dict(a=a, b=b, measure=m, paired=bool(shared))
                    if shared:
                        common = [p for p in shared if p in va and p in vb]
                        d = [va[p] - vb[p] for p in common]
                        rec["n"] = str(len(d))
                        rec["diff"] = stats.mean_of(d)
                        rec["ci"] = stats.bootstrap_ci(d, options.bootstrap, options.seed)
                        rec["es"], rec["es_note"] = stats.cohen_dz(d)
                        rec["es_kind"] = "d_z"
                        rec["p"], exact = stats.sign_flip_p(d, options.permutations, options.seed)
                        rec["test"] = ("sign-flip, exact" if exact
                                       else f"sign-flip, MC {options.permutations}")
                        rec["p_rank"] = stats.wilcoxon_p(d)
                        rec["rank_test"] = "Wilcoxon signed-rank"
                        rec["smallest_p"] = stats.smallest_reachable_p(
                            len(d), 0, 0, options.permutations) if d else math.nan
                    else:
                        xa, xb = list(va.values()), list(vb.values())
                        rec["n"] = f"{len(xa)}+{len(xb)}"
                        rec["diff"] = stats.mean_of(xa) - stats.mean_of(xb)
                        rec["ci"] = stats.bootstrap_ci_unpaired(xa, xb, options.bootstrap,
                                                                options.seed)
                        rec["es"], rec["es_note"] = stats.cohen_ds(xa, xb)
                        rec["es_kind"] = "d_s"
                        rec["p"], exact = stats.unpaired_permutation_p(
                            xa, xb, options.permutations, options.seed)
                        rec["test"] = ("UNPAIRED permutation, exact" if exact
                                       else f"UNPAIRED permutation, MC {options.permutations}")
                        rec["p_rank"] = stats.mann_whitney_p(xa, xb)
                        rec["rank_test"] = "Mann-Whitney U"
                        rec["smallest_p"] = (stats.smallest_reachable_p(
                            0, len(xa), len(xb), options.permutations)
                            if xa and xb else math.nan)
                    self.tests.append(rec)
        adjusted = stats.holm([t["p"] for t in self.tests])
        for rec, ph in zip(self.tests, adjusted):
            rec["p_holm"] = ph
        self.m_tests = sum(1 for t in self.tests if not math.isnan(t["p"]))
        self.family = (f"the {self.m_tests} pair × measure tests of {self.label}")

        # what the design can reach (per platform, or per block RUN/PLATFORM
        # of pooled runs)
        unit = self.run.unit
        self.design = []  # (text, warning or None)
        pair_warnings = []
        for a, b, shared in self.pair_info:
            if shared:
                n = len(shared)
                pmin = stats.smallest_sign_flip_p(n)
                line = (f"`{a}` vs `{b}`: paired over {n} shared {unit}s; the exact "
                        f"two-sided sign-flip test can reach p = 2/2^{n} = {fp(pmin)} at best")
                if n > stats.EXACT_SIGN_FLIP_MAX_N:
                    line += (f" (n > {stats.EXACT_SIGN_FLIP_MAX_N}: Monte Carlo with "
                             f"{options.permutations} patterns, p >= 1/{options.permutations + 1})")
                line += "."
                only = [p for p in plats[a] + plats[b] if p not in shared]
                if only:
                    line += (f" {unit.capitalize()}s of one arm only, left out of the "
                             f"pair: {len(only)}.")
                warn = None
                if pmin > stats.ALPHA:
                    warn = (f"`{a}` vs `{b}` ({self.label}): with {n} {unit}s the smallest "
                            f"possible p is {fp(pmin)} > {stats.ALPHA}: no difference can be "
                            "significant.")
            else:
                na, nb = len(plats[a]), len(plats[b])
                pmin = stats.smallest_unpaired_p(na, nb)
                line = (f"`{a}` vs `{b}`: NO SHARED {unit.upper()}: unpaired permutation "
                        f"test over {na} + {nb} {unit}s (difference of means, Cohen's d_s "
                        f"with pooled sd); smallest possible p = {fp(pmin)}.")
                warn = None
                if pmin > stats.ALPHA:
                    warn = (f"`{a}` vs `{b}` ({self.label}): the smallest possible p is "
                            f"{fp(pmin)} > {stats.ALPHA}: no difference can be significant.")
            self.design.append((line, warn))
            if warn:
                pair_warnings.append(warn)
        reachable = [stats.smallest_reachable_p(len(sh), len(plats[a]), len(plats[b]),
                                                options.permutations)
                     for a, b, sh in self.pair_info]
        self.smallest_p = min(reachable) if reachable else math.nan
        self.holm_floor = min(1.0, self.m_tests * self.smallest_p) if self.m_tests else math.nan
        self.holm_line = (f"Holm over the {self.m_tests} pair × measure tests of this phase: "
                          f"the smallest adjusted p the design can give is {self.m_tests} × "
                          f"{fp(self.smallest_p)} = {fp(self.holm_floor)}.")
        self.holm_warning = None
        if self.m_tests and self.holm_floor > stats.ALPHA:
            self.holm_warning = (f"{self.label}: the design's smallest possible p is "
                                 f"{fp(self.smallest_p)}; after Holm's correction over "
                                 f"{self.m_tests} tests no difference can reach p < "
                                 f"{stats.ALPHA} (smallest adjusted p {fp(self.holm_floor)}).")
        # One line per phase on the terminal when the correction already says
        # it (the page lists every pair's limit); else each pair's.
        self.warnings += [self.holm_warning] if self.holm_warning else pair_warnings


def analyse(run, options):
    """Every stratum x phase, in the order of the run; (analyses, warnings)."""
    windows = parse_windows(options.phase_window)
    warnings = []
    all_phases = set(run.phase_order)
    for p in windows:
        if p not in all_phases:
            warnings.append(f"--phase-window {p}=...: no episode has phase `{p}` (phases: "
                            + ", ".join(sorted(all_phases)) + ")")
    out = []
    strata = list(OrderedDict.fromkeys(t.stratum for t in run.complete))
    for stratum in strata:
        trials = [t for t in run.complete if t.stratum == stratum]
        phases = []
        for t in trials:
            for p in t.episodes["phase"].unique():
                if p not in phases:
                    phases.append(p)
        phases.sort(key=lambda p: run.phase_order.index(p))
        for phase in phases:
            a = PhaseAnalysis(run, trials, stratum, phase, windows, options)
            warnings += a.warnings
            out.append(a)
    return out, warnings


# ------------------------------------------------------------- group summary

def summary(run, last):
    """One row per group: trials, success and latency over the last `last`
    episodes of the last learning phase (mean ± 95% t CI over trials), and the
    target-quadrant share of every phase that does not learn. Pooled run
    folders: column `run`, the group over all of them ("all"), then over each
    one's trials (the mazes apart)."""
    learning = run.learning_phases()
    probes = run.probe_phases()
    rows = []
    # (label of the `run` column, the one run folder whose trials count)
    parts = [("all", None)] + [(i["name"], i["name"]) for i in run.infos] if run.pooled \
        else [(None, None)]
    for g, (label, only) in itertools.product(run.groups, parts):
        trials = [t for t in run.trials if t.group == g and only in (None, t.run_name)]
        if only is not None and not trials:
            continue
        done = [t for t in trials if t.complete]
        row = OrderedDict(group=g)
        if label is not None:
            row["run"] = label
        row.update(trials=len(trials), complete=len(done))
        lphase = None
        for p in reversed(learning):
            if any((t.episodes["phase"] == p).any() for t in done):
                lphase = p
                break
        row["learning_phase"] = lphase or ""
        for m in ("success", "latency"):
            vals = []
            if lphase and m in run.columns_seen:
                for t in done:
                    r = rundir.phase_rows(t.episodes, lphase)
                    if len(r):
                        v = stats.nanmean(r[m].iloc[-last:].to_numpy(dtype=float).tolist())
                        if not math.isnan(v):
                            vals.append(v)
            mean, half = stats.t_interval(vals)
            row[f"{m}_mean"], row[f"{m}_ci"], row[f"{m}_n"] = mean, half, len(vals)
        for p in probes:
            vals = []
            if "target_quadrant_share" in run.columns_seen:
                for t in done:
                    r = rundir.phase_rows(t.episodes, p)
                    if len(r):
                        v = stats.nanmean(r["target_quadrant_share"].to_numpy(dtype=float)
                                          .tolist())
                        if not math.isnan(v):
                            vals.append(v)
            mean, half = stats.t_interval(vals)
            row[f"target_quadrant_share_{p}_mean"] = mean
            row[f"target_quadrant_share_{p}_ci"] = half
            row[f"target_quadrant_share_{p}_n"] = len(vals)
        rows.append(row)
    return pd.DataFrame(rows), learning, probes


# ------------------------------------------------------------- evaluations

STUCK_WINDOW = 100
STUCK_RADIUS = 1.0
OSCILLATION_REVERSALS = 10
ACTION_RIGHT, ACTION_LEFT = 1, 2  # the mazes' action ids (0 stay, 3 forward)


def stuck_flags(trace_rows):
    """episode -> (stuck, turning) by the rule of evaluations written before
    episodes.csv had a `stuck` column: a failed episode whose last 100
    positions lie within 1.0 of their mean (stuck), with at least 10 left/right
    reversals (turning). trace_rows: dicts with episode, x, y, action."""
    by_ep = defaultdict(list)
    for r in trace_rows:
        by_ep[int(r["episode"])].append(r)
    out = {}
    for ep, rows in by_ep.items():
        tail = rows[-STUCK_WINDOW:]
        xs = [float(r["x"]) for r in tail]
        ys = [float(r["y"]) for r in tail]
        cx, cy = stats.mean_of(xs), stats.mean_of(ys)
        radius = max(math.hypot(x - cx, y - cy) for x, y in zip(xs, ys))
        turns = [int(r["action"]) for r in tail if int(r["action"]) in (ACTION_LEFT, ACTION_RIGHT)]
        reversals = sum(1 for a, b in zip(turns, turns[1:]) if a != b)
        stuck = len(rows) >= STUCK_WINDOW and radius <= STUCK_RADIUS
        out[ep] = (stuck, stuck and reversals >= OSCILLATION_REVERSALS)
    return out


def find_evaluations(run, names=None):
    """Names of the `navlab eval` folders inside the complete trials (folders
    with eval.toml and episodes.csv), or the given names."""
    if names:
        return list(names)
    found = []
    for t in run.complete:
        try:
            entries = sorted(os.listdir(t.dir))
        except OSError:
            continue
        for e in entries:
            d = os.path.join(t.dir, e)
            if (os.path.isdir(d) and os.path.exists(os.path.join(d, "episodes.csv"))
                    and os.path.exists(os.path.join(d, "eval.toml")) and e not in found):
                found.append(e)
    return found


def evaluation(run, name):
    """(per-trial DataFrame, per-group DataFrame) of one evaluation folder name."""
    per_trial = []
    for t in run.complete:
        d = os.path.join(t.dir, name)
        path = os.path.join(d, "episodes.csv")
        if not os.path.exists(path):
            continue
        eps = rundir.read_episodes(path)
        if not len(eps):
            continue
        if "stuck" in eps.columns:
            flags = {int(e): (s != "no", s == "turning")
                     for e, s in zip(eps["episode"], eps["stuck"])}
        elif os.path.exists(os.path.join(d, "trace.csv")):
            tr = pd.read_csv(os.path.join(d, "trace.csv"), usecols=["episode", "x", "y", "action"])
            flags = stuck_flags(tr.to_dict("records"))
        else:
            flags = {}
        succ = eps["success"].to_numpy(dtype=float)
        steps = eps["steps"].to_numpy(dtype=float)
        failed = [flags.get(int(e), (False, False))
                  for e, w in zip(eps["episode"], succ) if not w]
        n = len(eps)
        per_trial.append(OrderedDict(
            group=t.group, trial=t.name, episodes=n,
            success_rate=stats.mean_of(succ),
            mean_steps_success=stats.mean_of(steps[succ > 0]) if (succ > 0).any() else math.nan,
            mean_steps=stats.mean_of(steps),
            stuck_share=sum(1 for s, _ in failed if s) / n,
            turning_share=sum(1 for _, o in failed if o) / n))
    trials = pd.DataFrame(per_trial)
    groups = []
    keys = ["success_rate", "mean_steps_success", "mean_steps", "stuck_share", "turning_share"]
    for g in run.groups:
        sub = [r for r in per_trial if r["group"] == g]
        if not sub:
            continue
        row = OrderedDict(group=g, trials=len(sub))
        for k in keys:
            mean, half = stats.t_interval([r[k] for r in sub if not math.isnan(r[k])])
            row[f"{k}_mean"], row[f"{k}_ci"] = mean, half
        groups.append(row)
    return trials, pd.DataFrame(groups)


# ------------------------------------------------------------- formatting

def fnum(x):
    """A number for reading: 3-4 significant decimals; — for NaN."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    x = float(x)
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
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "—"
    return f"{p:.6g}"


def fci(mean, half, n=None):
    s = f"{fnum(mean)} ± {fnum(half)}"
    return s + (f" ({n})" if n is not None else "")


def effect_text(rec):
    es = fnum(rec["es"])
    if rec["es_note"]:
        es = f"{es} ({rec['es_note']})" if not math.isnan(rec["es"]) else rec["es_note"]
    return es
