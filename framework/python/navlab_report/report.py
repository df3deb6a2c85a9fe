"""Builds the report: reads the run, computes the tables, draws the figures,
runs `navlab eval` for the introspection figures, writes the page."""
import json
import math
import os
import subprocess
from collections import OrderedDict

import numpy as np
import pandas as pd

from . import analysis, figures, html, rundir, stats
from . import centre_scan as centre_scan_mod
from .analysis import fci, fnum, fp
from .rundir import InputError, slug

MARKER = "navlab_report.toml"
UNITS = {
    "success": "share", "latency": "steps", "path_length": "world units",
    "mean_distance_to_platform": "world units",
    "cumulative_search_error": "world units × samples", "target_quadrant_share": "fraction",
    "opposite_quadrant_share": "fraction", "platform_crossings": "count",
    "annulus_crossings": "count", "wall_zone_share": "fraction", "corridor_share": "fraction",
    "initial_heading_error": "rad", "stuck_share": "share", "return": "reward", "steps": "steps",
}
DEFINITIONS = {
    "success": "1 if the episode ended on the platform (share of episodes when averaged)",
    "latency": "steps until the agent is first inside the platform; the episode's length "
               "when it never is (escape latency)",
    "path_length": "length of the swum path",
    "mean_distance_to_platform": "Gallagher's proximity: mean distance to the platform "
                                 "(its site in a probe) over the path's samples",
    "cumulative_search_error": "summed distance to the platform minus that of the ideal "
                               "straight swim",
    "target_quadrant_share": "share of samples in the quadrant of the acquisition platform "
                             "(0.25 is chance)",
    "opposite_quadrant_share": "share of samples in the opposite quadrant",
    "platform_crossings": "entries into the acquisition platform's disc",
    "annulus_crossings": "entries into the ring through the goal",
    "wall_zone_share": "share of samples in the outer ring, r >= 0.8 R (thigmotaxis)",
    "corridor_share": "share of the path in the ±20° corridor from the start to the goal",
    "initial_heading_error": "angle between the first movement and the goal direction",
    "stuck_share": "share of episodes with `stuck` not `no` (a failed episode ending still)",
    "strategy": "share of episodes of each Garthe search strategy (the `strategy` column)",
    "return": "sum of the episode's rewards",
}
ANCHORS = {"success": "inputs", "stuck_share": "stuck", "strategy": "strategy"}


def measure_anchor(m):
    if m.startswith("strategy_"):
        return "strategy"
    if m in ("return", "steps"):
        return None
    return ANCHORS.get(m, m)


def mlink(m):
    """A measure name linked to its definition in measures.html."""
    a = measure_anchor(m)
    return f"[`{m}`](measures.html#{a})" if a else f"`{m}`"


class Writer:
    """Files of the report folder: each written to a temporary name and
    renamed. The folder's marker, navlab_report.toml (the format `navlab
    report` and `navlab run --overwrite` read), lists them: a folder without
    it that holds files is refused, and a rerun removes only files an earlier
    report listed."""

    def __init__(self, out_dir, run_dir):
        self.dir = out_dir
        self.run_dir = run_dir
        self.written = []
        self.old = []
        marker = os.path.join(out_dir, MARKER)
        if os.path.isdir(out_dir):
            if os.path.exists(marker):
                data, err = rundir.read_toml(marker)
                files = (data or {}).get("files")
                if err or not isinstance(files, list):
                    raise InputError(f"{marker}: not a report marker ({err or 'no files list'})"
                                     ": move the folder away or choose another with --out")
                self.old = [str(f) for f in files]
            elif os.listdir(out_dir):
                raise InputError(f"{out_dir} exists and was not written by navlab report (no "
                                 f"{MARKER}): choose another folder with --out")
        elif os.path.exists(out_dir):
            raise InputError(f"{out_dir} exists and is not a folder: choose another with --out")
        os.makedirs(out_dir, exist_ok=True)
        # claim the folder first, so that a report stopped half-way can be rerun
        self._marker(self.old)

    def _marker(self, names):
        names = sorted(set(names) | {MARKER})
        text = ("# Written by navlab report: the report of the run folder below, made of "
                "these\n# files. navlab report and navlab run --overwrite replace or delete "
                "only them.\n" f"run = {json.dumps(self.run_dir)}\n"
                "files = [" + ", ".join(json.dumps(n) for n in names) + "]\n")
        path = os.path.join(self.dir, MARKER)
        tmp = os.path.join(self.dir, f".{MARKER}.tmp")
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)

    def text(self, name, text):
        path = os.path.join(self.dir, name)
        tmp = os.path.join(self.dir, f".{name}.tmp")
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)
        self.written.append(name)

    def csv(self, name, df):
        self.text(name, df.to_csv(index=False, lineterminator="\n"))
        return name

    def folder(self, rel):
        """Lists every file under the sub-folder rel (written by navlab eval)."""
        for base, _, files in os.walk(os.path.join(self.dir, rel)):
            for f in sorted(files):
                self.written.append(os.path.relpath(os.path.join(base, f), self.dir)
                                    .replace(os.sep, "/"))

    def finish(self):
        """Removes the files an earlier report listed that this one did not
        write (and folders left empty), then writes the marker."""
        keep = set(self.written) | {MARKER}
        root = os.path.realpath(self.dir)
        for name in self.old:
            path = os.path.realpath(os.path.join(self.dir, name))
            if name in keep or os.path.commonpath([root, path]) != root or path == root:
                continue
            if os.path.isfile(path):
                os.remove(path)
                parent = os.path.dirname(path)
                while parent != root and not os.listdir(parent):
                    os.rmdir(parent)
                    parent = os.path.dirname(parent)
        self._marker(self.written)


# ------------------------------------------------------------- learning curves

CURVE_MEASURES = ("success", "latency", "return")


def phase_segments(df):
    """[(phase, first row, end row)] of one trial's episodes (in order)."""
    out, phases = [], df["phase"].tolist()
    start = 0
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            out.append((phases[start], start, i))
            start = i
    return out


def smoothed(df, m, s):
    """The measure's EMA, restarted at every phase."""
    v = df[m].to_numpy(dtype=float)
    out = np.empty(len(v))
    for _, a, b in phase_segments(df):
        out[a:b] = stats.ema(v[a:b], s)
    return out


def learning_curves(run, options):
    """(episode curves, step curves, episode table, step table, milestones, phases)."""
    ep_curves, st_curves, ep_rows, st_rows = [], [], [], []
    milestones = []
    phases = []
    measures = [m for m in CURVE_MEASURES if m in run.columns_seen]
    for gi, g in enumerate(run.groups):
        trials = [t for t in run.complete if t.group == g]
        if not trials:
            continue
        dfs = [t.episodes.sort_values("episode", kind="stable").reset_index(drop=True)
               for t in trials]
        n = min(len(d) for d in dfs)
        dfs = [d.iloc[:n] for d in dfs]
        x = dfs[0]["episode"].to_numpy(dtype=float)
        if not phases:
            phases = [(p, x[a], x[b - 1] + 1, run.learns(p)[0])
                      for p, a, b in phase_segments(dfs[0])]
        series, step_series = {}, {}
        if "steps" in run.columns_seen:
            cum = [np.cumsum(d["steps"].to_numpy(dtype=float)) for d in dfs]
            top = min(c[-1] for c in cum)
            grid = np.linspace(0, top, 300)
        else:
            cum, grid = None, None
        for m in measures:
            mat = np.vstack([smoothed(d, m, options.smoothing) for d in dfs])
            series[m] = figures.mean_ci(mat)[:2]
            if cum is not None:
                smat = np.full((len(dfs), len(grid)), np.nan)
                for k, (c, row) in enumerate(zip(cum, mat)):
                    idx = np.searchsorted(c, grid, side="right") - 1
                    ok = idx >= 0
                    smat[k, ok] = row[idx[ok]]
                step_series[m] = figures.mean_ci(smat)[:2]
        ep_curves.append((g, gi, x, series))
        for k in range(n):
            r = OrderedDict(group=g, episode=int(x[k]), phase=dfs[0]["phase"].iloc[k],
                            trials=len(dfs))
            for m in measures:
                r[f"{m}_mean"], r[f"{m}_ci"] = series[m][0][k], series[m][1][k]
            ep_rows.append(r)
        if cum is not None:
            st_curves.append((g, gi, grid, step_series))
            for k in range(len(grid)):
                r = OrderedDict(group=g, env_step=float(grid[k]), trials=len(dfs))
                for m in measures:
                    r[f"{m}_mean"], r[f"{m}_ci"] = step_series[m][0][k], step_series[m][1][k]
                st_rows.append(r)
        if options.milestones:
            marks = [e for e in options.milestones if e <= n]
        else:
            marks = sorted({e for e in (100, 250, 500, 1000, 1500, 2000, 2500, 3000, 5000,
                                        10000) if e <= n} | {n})
        for e in marks:
            r = OrderedDict(group=g, trials=len(dfs), episodes=e, episode=int(x[e - 1]),
                            phase=dfs[0]["phase"].iloc[e - 1])
            for m in measures:
                r[f"{m}_mean"], r[f"{m}_ci"] = series[m][0][e - 1], series[m][1][e - 1]
            milestones.append(r)
    return (ep_curves, st_curves, pd.DataFrame(ep_rows), pd.DataFrame(st_rows),
            pd.DataFrame(milestones), phases, measures)


# ------------------------------------------------------------- strategies

def strategy_blocks(run, blocks_per_phase=10):
    out, rows = OrderedDict(), []
    seen = set()
    for g in run.groups:
        trials = [t for t in run.complete if t.group == g]
        if not trials:
            continue
        bl = []
        for p in run.phase_order:
            parts = [rundir.phase_rows(t.episodes, p) for t in trials]
            parts = [r for r in parts if len(r)]
            if not parts:
                continue
            n = max(len(r) for r in parts)
            k = blocks_per_phase if run.learns(p)[0] and n >= blocks_per_phase else 1
            for b in range(k):
                lo, hi = (b * n) // k, ((b + 1) * n) // k
                strat = []
                for r in parts:
                    strat += [s for s in r["strategy"].iloc[lo:hi].tolist()
                              if s and s.lower() != "nan"]
                shares = {}
                for s in strat:
                    shares[s] = shares.get(s, 0) + 1
                shares = {s: c / len(strat) for s, c in shares.items()} if strat else {}
                seen.update(shares)
                first = parts[0]["episode"].iloc[min(lo, len(parts[0]) - 1)]
                last = parts[0]["episode"].iloc[min(hi, len(parts[0])) - 1]
                label = f"{int(first)}–{int(last)}" if k > 1 else p
                bl.append((p, label, shares))
                rows.append(OrderedDict(group=g, phase=p, block=b, first_episode=int(first),
                                        last_episode=int(last), episodes=len(strat),
                                        **{f"share_{s}": shares.get(s, 0.0)
                                           for s in rundir.STRATEGIES}))
        out[g] = bl
    strategies = [s for s in rundir.STRATEGIES if s in seen]
    strategies += sorted(s for s in seen if s not in rundir.STRATEGIES)
    return out, strategies, pd.DataFrame(rows)


# ------------------------------------------------------------- the paper's strategy

def centre_scan(run, options):
    """Shares of the paper's centre-scan-cue strategy (centre_scan.py) per
    group: over blocks of each learning phase (trajectories.csv) and in each
    evaluation (trace.csv). Returns (curves, evals, DataFrame, notes)."""
    curves, evals, rows, notes = OrderedDict(), OrderedDict(), [], []
    missing_columns = []
    eval_names = analysis.find_evaluations(run, options.eval)
    for g in run.groups:
        trials = [t for t in run.complete if t.group == g]
        per_block = OrderedDict()
        per_eval = OrderedDict()
        for t in trials:
            env = (t.resolved or {}).get("env", {})
            arena = centre_scan_mod.Arena.from_env(env, str(env.get("plugin", "")))
            if arena is None:
                continue
            path = os.path.join(t.dir, "trajectories.csv")
            if os.path.exists(path):
                paths = centre_scan_mod.read_paths(path)
                if paths is None:
                    missing_columns.append(t.name)
                else:
                    labels = centre_scan_mod.label_paths(arena, paths, t.episodes)
                    for p in run.learning_phases():
                        eps = rundir.phase_rows(t.episodes, p)["episode"].tolist()
                        n = len(eps)
                        if not n:
                            continue
                        k = 10 if n >= 10 else 1
                        for b in range(k):
                            lo, hi = (b * n) // k, ((b + 1) * n) // k
                            ids = eps[lo:hi]
                            key = (p, b, int(ids[0]), int(ids[-1]))
                            per_block.setdefault(key, []).extend(
                                labels[e] for e in ids if e in labels)
            for ev in eval_names:
                d = os.path.join(t.dir, ev)
                if not (os.path.exists(os.path.join(d, "trace.csv")) and
                        os.path.exists(os.path.join(d, "episodes.csv"))):
                    continue
                paths = centre_scan_mod.read_paths(os.path.join(d, "trace.csv"))
                if paths is None:
                    continue
                labels = centre_scan_mod.label_paths(
                    arena, paths, rundir.read_episodes(os.path.join(d, "episodes.csv")))
                per_eval.setdefault(ev, []).extend(labels.values())
        if per_block:
            curves[g] = [(key, centre_scan_mod.shares(ls), len(ls))
                         for key, ls in per_block.items() if ls]
            for (p, b, first, last), sh, n in curves[g]:
                rows.append(OrderedDict(group=g, source="training", phase=p, block=b,
                                        first_episode=first, last_episode=last,
                                        episodes=n, **{f"share_{k}": v
                                                       for k, v in sh.items()}))
        if per_eval:
            evals[g] = OrderedDict((ev, (centre_scan_mod.shares(ls), len(ls)))
                                   for ev, ls in per_eval.items() if ls)
            for ev, (sh, n) in evals[g].items():
                rows.append(OrderedDict(group=g, source=ev, phase="", block="",
                                        first_episode="", last_episode="", episodes=n,
                                        **{f"share_{k}": v for k, v in sh.items()}))
    if missing_columns:
        notes.append("trajectories.csv without the heading and action columns (an older "
                     "navlab), not labelled: " + ", ".join(f"`{t}`" for t in missing_columns))
    return curves, evals, pd.DataFrame(rows), notes


# ------------------------------------------------------------- trajectories

def platform_of(row):
    try:
        return (float(row["platform_x"]), float(row["platform_y"]))
    except (KeyError, TypeError, ValueError):
        return None


def reference_platform(t):
    """Q: the platform of the trial's first episode (the acquisition platform)."""
    df = t.episodes.sort_values("episode", kind="stable")
    q = platform_of(df.iloc[0])
    if q is None or any(math.isnan(v) for v in q):
        a = (t.resolved or {}).get("arena", {})
        if isinstance(a, dict) and isinstance(a.get("platform"), list):
            return tuple(float(v) for v in a["platform"][:2])
        return None
    return q


def platform_radius(t, row=None):
    """The episode's platform radius, else the arena's, else 0.5."""
    if row is not None and "platform_radius" in row:
        r = float(row["platform_radius"])
        if not math.isnan(r):
            return r
    a = (t.resolved or {}).get("arena", {})
    if isinstance(a, dict) and isinstance(a.get("platform_radius"), (int, float)):
        return float(a["platform_radius"])
    return 0.5


def gallery(run, options, notes):
    """One row per group (and arena, when pooled run folders hold two mazes):
    the first complete trial's recorded paths."""
    rows, table = [], []
    for gi, g in enumerate(run.groups):
        with_paths = [t for t in run.complete if t.group == g and t.trajectories() is not None]
        for label, sub in arenas_of(with_paths) if with_paths else []:
            name = f"{g}, {label}" if label else g
            panels, listed = gallery_row(run, options, notes, gi, name, sub[0])
            if panels:
                rows.append((name, panels))
            table += listed
    return rows, pd.DataFrame(table)


def gallery_row(run, options, notes, gi, g, trial):
    """(panels, table rows) of the gallery's row `g`: one trial's paths."""
    table = []
    tr = trial.trajectories()
    eps = trial.episodes.set_index("episode", drop=False)
    recorded = sorted(set(int(e) for e in tr["episode"].unique()))
    chosen = []
    if options.episodes:
        chosen = [e for e in options.episodes if e in set(recorded)]
        absent = [e for e in options.episodes if e not in set(recorded)]
        if absent:
            notes.append(f"`{trial.name}`: episodes " + ", ".join(map(str, absent))
                         + " are not recorded in trajectories.csv.")
    else:
        for p in run.phase_order:
            rec = [e for e in recorded if e in eps.index and eps.loc[e, "phase"] == p]
            if not rec:
                continue
            pick = [rec[0], rec[len(rec) // 2], rec[-1]] if run.learns(p)[0] else [rec[0]]
            chosen += list(OrderedDict.fromkeys(pick))
    q = reference_platform(trial)
    panels = []
    groups = {e: df for e, df in tr.groupby("episode", sort=True)}
    for e in chosen:
        path = groups[e].sort_values("step", kind="stable")
        row = eps.loc[e] if e in eps.index else None
        p = platform_of(row) if row is not None else None
        present = bool(row["platform_present"]) if row is not None and \
            "platform_present" in row and not math.isnan(float(row["platform_present"])) \
            else True
        old = q if (q is not None and p is not None and
                    math.hypot(p[0] - q[0], p[1] - q[1]) > 1e-6) else None
        phase = row["phase"] if row is not None else "?"
        if row is None:
            what = ""
        elif not present:
            what = f"probe, {int(row['steps'])} steps"
        elif "success" in row and row["success"] > 0:
            what = f"found in {int(row['steps'])} steps"
        else:
            what = f"not found, {int(row['steps'])} steps"
        panels.append(dict(arena=trial.arena(), path=(path["x"].to_numpy(),
                                                      path["y"].to_numpy()),
                           platform=p, radius=platform_radius(trial, row), present=present,
                           old=old, colour=gi, title=f"episode {e} ({phase})\n{what}"))
        table.append(OrderedDict(group=g, trial=trial.name, episode=e, phase=phase,
                                 steps=int(row["steps"]) if row is not None else "",
                                 success=int(row["success"]) if row is not None and
                                 "success" in row else "", samples=len(path)))
    return panels, table


def arenas_of(trials):
    """[(label, trials)]: the trials split by their arena (pooled run folders
    of two mazes); label "" when they share one, else the env plugin."""
    by_arena = OrderedDict()
    for t in trials:
        by_arena.setdefault(json.dumps(t.arena(), sort_keys=True), []).append(t)
    if len(by_arena) == 1:
        return [("", trials)]
    labels = [(a.get("plugin") or a.get("shape") or "arena") if a else "no arena"
              for a in (sub[0].arena() for sub in by_arena.values())]
    if len(set(labels)) < len(labels):
        labels = [f"arena {k + 1}" for k in range(len(labels))]
    return list(zip(labels, by_arena.values()))


def occupancy(run, phase, bins=24):
    panels, table = [], []
    for g in run.groups:
        trials = [t for t in run.complete if t.group == g and t.trajectories() is not None]
        trials = [t for t in trials if t.arena() is not None]
        for label, sub in arenas_of(trials):
            occupancy_panel(g, label, sub, phase, bins, panels, table)
    return panels, pd.DataFrame(table)


def occupancy_panel(g, label, trials, phase, bins, panels, table):
    """Appends the occupancy of one group's trials in one arena."""
    arena = trials[0].arena()
    c, R = arena["centre"], arena["radius"]
    refs = [reference_platform(t) for t in trials]
    rotated = any(r is None or refs[0] is None or
                  math.hypot(r[0] - refs[0][0], r[1] - refs[0][1]) > 1e-6 for r in refs)
    xs, ys = [], []
    probe_site = None
    for t, q in zip(trials, refs):
        rows = rundir.phase_rows(t.episodes, phase)
        tr = t.trajectories()
        sel = tr[tr["episode"].isin(set(rows["episode"].tolist()))]
        if not len(sel):
            continue
        x, y = sel["x"].to_numpy() - c[0], sel["y"].to_numpy() - c[1]
        site = platform_of(rows.iloc[0])
        if rotated and q is not None:
            ang = math.pi / 2 - math.atan2(q[1] - c[1], q[0] - c[0])
            ca, sa = math.cos(ang), math.sin(ang)
            x, y = ca * x - sa * y, sa * x + ca * y
            if site is not None and probe_site is None:
                sx, sy = site[0] - c[0], site[1] - c[1]
                probe_site = (c[0] + ca * sx - sa * sy, c[1] + sa * sx + ca * sy)
        elif site is not None and probe_site is None:
            probe_site = site
        xs.append(x + c[0])
        ys.append(y + c[1])
    if not xs:
        return
    x, y = np.concatenate(xs), np.concatenate(ys)
    edges = np.linspace(-R, R, bins + 1)
    hist, _, _ = np.histogram2d(x - c[0], y - c[1], bins=[edges, edges])
    hist = hist / max(1, len(x))
    if arena["shape"] == "circle":
        mid = (edges[:-1] + edges[1:]) / 2
        mx, my = np.meshgrid(mid, mid, indexing="ij")
        hist[np.hypot(mx, my) > R * (1 + 1.0 / bins)] = np.nan
    q = refs[0]
    if rotated and q is not None:
        q = (c[0], c[1] + math.hypot(q[0] - c[0], q[1] - c[1]))
    if probe_site is not None and q is not None and \
            math.hypot(probe_site[0] - q[0], probe_site[1] - q[1]) < 1e-6:
        probe_site = None
    panels.append(dict(group=f"{g} ({label})" if label else g, arena=arena, hist=hist,
                       extent=(c[0] - R, c[0] + R, c[1] - R, c[1] + R), ref=q,
                       probe=probe_site, radius=platform_radius(trials[0]), n=len(x),
                       rotated=rotated))
    table.append(OrderedDict(group=g, arena=arena["plugin"], phase=phase, trials=len(xs),
                             samples=len(x), rotated=int(rotated)))


# ------------------------------------------------------------- introspection

class Skip:
    """Stands in for the figures module under --no-figures: draws nothing."""

    def __getattr__(self, name):
        return lambda *args, **kwargs: None


def run_eval(navlab, trial, flag, out):
    """Runs navlab eval with the flag; (ok, message)."""
    cmd = [navlab, "eval", trial.dir, "--episodes", "3", flag, "--output", out, "--overwrite"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, f"`navlab eval` could not run ({e})"
    if r.returncode != 0:
        err = (r.stderr or r.stdout).strip().splitlines()
        if r.returncode == 2 and "unknown" in (r.stderr or "").lower():
            return False, f"this navlab does not know `{flag}` (exit 2)"
        return False, (f"`navlab eval {flag}` failed (exit {r.returncode}): "
                       + (err[0] if err else ""))
    return True, ""


def eval_platform(out):
    path = os.path.join(out, "episodes.csv")
    if not os.path.exists(path):
        return None
    eps = rundir.read_episodes(path)
    if not len(eps) or "platform_x" not in eps.columns:
        return None
    row = eps.iloc[0]
    return (float(row["platform_x"]), float(row["platform_y"]),
            float(row.get("platform_radius", 0.5)))


def read_trace(out):
    path = os.path.join(out, "trace.csv")
    if not os.path.exists(path):
        return None
    return pd.read_csv(path, usecols=["episode", "step", "x", "y"])


def attention_maps(df):
    """The longest episode of attention.csv (the first of equals):
    ({(layer, head): [step, lag]}, episode)."""
    lengths = df.groupby("episode", sort=True)["step"].max()
    ep = int(lengths.idxmax())
    d = df[df["episode"] == ep]
    steps = int(d["step"].max()) + 1
    lags = int(d["lag"].max()) + 1
    maps = {}
    for (layer, head), sub in d.groupby(["layer", "head"], sort=True):
        m = np.full((steps, lags), np.nan)
        m[sub["step"].to_numpy(dtype=int), sub["lag"].to_numpy(dtype=int)] = \
            sub["weight"].to_numpy(dtype=float)
        maps[(int(layer), int(head))] = m
    return maps, ep


ATTENTION_TARGETS = (("current", "this step"), ("episode", "earlier in this episode"),
                     ("previous_last", "the previous episode's last step"),
                     ("earlier_episodes", "other steps of earlier episodes"))


def attention_targets(df):
    """Where each layer's and head's attention goes, from attention.csv: for
    every step the weight summed over the keys of each kind (ATTENTION_TARGETS;
    key_step < 0: an observation from before the episode, in a context kept
    across episodes), averaged over the steps of every episode. One row per
    layer and head."""
    kinds = [k for k, _ in ATTENTION_TARGETS]
    d = df.assign(kind=np.select([df["lag"] == 0, df["key_step"] >= 0, df["key_step"] == -1],
                                 ["current", "episode", "previous_last"], "earlier_episodes"))

    def per_step(frame, by):
        """Per step (and `by`), the weight summed over each kind of key."""
        return (frame.groupby(by + ["episode", "step", "kind"])["weight"].sum()
                .unstack("kind", fill_value=0.0).reindex(columns=kinds, fill_value=0.0))

    heads = per_step(d, ["layer", "head"])
    out = heads.groupby(["layer", "head"]).mean()
    out["steps"] = heads.groupby(["layer", "head"]).size()
    out = out.reset_index()
    # the baseline: equal weights on every key of the window
    first = d[(d["layer"] == d["layer"].min()) & (d["head"] == d["head"].min())]
    uniform = per_step(first.assign(weight=1.0), [])
    uniform = uniform.div(uniform.sum(axis=1), axis=0)
    row = {"layer": "uniform", "head": "uniform", "steps": len(uniform)}
    row.update({k: float(uniform[k].mean()) for k in kinds})
    return pd.concat([out, pd.DataFrame([row])], ignore_index=True)


def hidden_pca(df):
    cols = [c for c in df.columns if c.startswith("h") and c[1:].isdigit()]
    cols.sort(key=lambda c: int(c[1:]))
    h = df[cols].to_numpy(dtype=float)
    h = h - h.mean(axis=0)
    _, s, vt = np.linalg.svd(h, full_matrices=False)
    # fix the sign of each component (SVD's is arbitrary): largest loading positive
    for k in range(min(2, vt.shape[0])):
        if vt[k, np.argmax(np.abs(vt[k]))] < 0:
            vt[k] = -vt[k]
    proj = h @ vt[:2].T
    if proj.shape[1] < 2:
        proj = np.hstack([proj, np.zeros((len(proj), 2 - proj.shape[1]))])
    var = s ** 2
    explained = (var / var.sum()) if var.sum() > 0 else np.zeros_like(var)
    explained = np.concatenate([explained, np.zeros(2)])[:2]
    return proj, explained, len(cols)


def introspection(run, options, w, doc, written):
    """Attention maps of a dtqn trial and hidden-state PCA of a drqn trial per group."""
    F = figures if not options.no_figures else Skip()
    doc.h(2, "Inside the agents", "inside", md=False)
    todo = []
    for g in run.groups:
        t = next((t for t in run.complete if t.group == g and t.agent in ("dtqn", "drqn")),
                 None)
        if t is not None:
            todo.append((g, t))
    if not todo:
        doc.p("No group has a `dtqn` or `drqn` trial: no attention maps or hidden states.",
              md=False)
        return
    if options.no_figures:
        doc.note("Skipped (`--no-figures`).")
        return
    if options.no_eval:
        doc.note("Skipped (`--no-eval`): attention maps of `dtqn` and hidden states of `drqn` "
                 "need `navlab eval`.")
        return
    if not options.navlab:
        doc.note("Skipped: no navlab binary given (`--navlab PATH`; `navlab report` passes "
                 "its own).")
        return
    doc.p("For the first complete `dtqn` or `drqn` trial of each group, `navlab eval TRIAL "
          "--episodes 3 --attention` (or `--hidden`) runs three greedy episodes from the "
          "trial's final state into `eval/<group>/`.", md=False)
    for g, t in todo:
        out_rel = os.path.join("eval", slug(g))
        out = os.path.join(w.dir, out_rel)
        os.makedirs(os.path.join(w.dir, "eval"), exist_ok=True)
        flag = "--attention" if t.agent == "dtqn" else "--hidden"
        ok, msg = run_eval(options.navlab, t, flag, out)
        if os.path.isdir(out):
            w.folder(out_rel)
        doc.h(3, f"`{g}`: {'attention' if t.agent == 'dtqn' else 'hidden states'} "
              f"(`{t.name}`)", f"inside-{slug(g)}", md=False)
        if not ok:
            doc.note(f"Figure skipped: {msg}.")
            continue
        trace = read_trace(out)
        plat = eval_platform(out)
        name = f"{'attention' if t.agent == 'dtqn' else 'hidden'}_{slug(g)}"
        if t.agent == "dtqn":
            path = os.path.join(out, "attention.csv")
            if not os.path.exists(path):
                doc.note(f"Figure skipped: `{out_rel}/attention.csv` was not written.")
                continue
            att = pd.read_csv(path)
            maps, ep = attention_maps(att)
            tp = None
            if trace is not None:
                tt = trace[trace["episode"] == ep].sort_values("step", kind="stable")
                tp = (tt["x"].to_numpy(), tt["y"].to_numpy())
            fig = F.attention_figure(maps, tp, t.arena(), plat,
                                           f"{g}: attention of evaluation episode {ep}")
            F.save(fig, w.dir, name, written)
            doc.figure(name, f"Attention of `{t.name}` in evaluation episode {ep}: per layer "
                       "and head, the acting query's softmax weights (colour) over the keys "
                       "of its window, by step (rows) and lag = step − key step (columns); "
                       "right: the episode's path (the longest of the three). Data: "
                       f"`{out_rel}/attention.csv`.")
            targets = attention_targets(att)
            csv_name = w.csv(f"attention_targets_{slug(g)}.csv", targets)
            doc.p(f"`{g}` (`{t.name}`, {targets['steps'].iloc[0]} steps of "
                  f"{att['episode'].nunique()} evaluation episodes): where each head's "
                  "attention goes, the weight on each kind of key summed per step and "
                  "averaged over the steps (a row sums to 1); last row: equal weights on "
                  "every key of the window, the baseline.")
            doc.table(["layer", "head"] + [f"{label}" for _, label in ATTENTION_TARGETS],
                      [[str(r["layer"]), str(r["head"])]
                       + [f"{r[k]:.3f}" for k, _ in ATTENTION_TARGETS]
                       for _, r in targets.iterrows()], csv_name)
        else:
            path = os.path.join(out, "hidden.csv")
            if not os.path.exists(path):
                doc.note(f"Figure skipped: `{out_rel}/hidden.csv` was not written.")
                continue
            hd = pd.read_csv(path)
            proj, explained, width = hidden_pca(hd)
            dist = np.full(len(hd), np.nan)
            if trace is not None and plat is not None:
                m = hd[["episode", "step"]].merge(trace, on=["episode", "step"], how="left")
                dist = np.hypot(m["x"].to_numpy() - plat[0], m["y"].to_numpy() - plat[1])
            fig = F.hidden_figure(proj, hd["episode"].to_numpy(), hd["step"].to_numpy(),
                                        dist, explained,
                                        f"{g}: hidden states of {hd['episode'].nunique()} "
                                        "evaluation episodes")
            F.save(fig, w.dir, name, written)
            doc.figure(name, f"The {width} hidden units of `{t.name}` over its evaluation "
                       "episodes, projected on their first two principal components (lines "
                       "join consecutive steps); colour: step (left), distance to the platform "
                       f"(right). Data: `{out_rel}/hidden.csv`.")
    try:
        os.rmdir(os.path.join(w.dir, "eval"))  # only when empty: no eval ran
    except OSError:
        pass


# ------------------------------------------------------------- the page

def ci_cell(mean, half, n):
    return "—" if not n else f"{fnum(mean)} ± {fnum(half)} ({n})"


def build(options):
    run = rundir.Run(options.runs, options.platform_key, options.pool_runs, options.arm_key)
    u = run.unit  # what a value per arm is drawn from: a platform, or a block
    out_dir = options.out or os.path.join(options.runs[0], "report")
    w = Writer(out_dir, options.runs[0])
    written = w.written
    doc = html.Document(figures=not options.no_figures)
    F = figures if not options.no_figures else Skip()
    warnings = []
    name = " + ".join(i["name"] for i in run.infos)
    analyses, warnings_stats = analysis.analyse(run, options)
    warnings += warnings_stats

    doc.h(1, f"Report: `{name}`", "top")
    descr = [i["experiment"].get("description") for i in run.infos
             if i["experiment"].get("description")]
    if descr:
        doc.p(" / ".join(descr))

    # ---- run identity
    doc.h(2, "The run", "run")
    arm_desc = ("variant" if run.arm_column == "variant" else
                "agent (the run has no variants)" if run.arm_column == "agent" else "one arm")
    if run.arm_key:
        arm_desc += f" × the values of `{run.arm_key}` (`--arm-key`)"
    items = [f"Arms ({arm_desc}): " + ", ".join(f"`{a}`" for a in run.arms)]
    if run.pooled:
        blocks, done = run.blocks(), run.blocks(complete=True)
        items.insert(0, "Run folders pooled (`--pool-runs`): " + ", ".join(
            f"`{r}`" for r in blocks) + "; the arms of one name in them are one arm.")
        items.append(f"Unit of pairing: the block `RUN/PLATFORM`, the run folder and its "
                     f"platform, `{run.platform_key}` ({sum(blocks.values())} blocks: "
                     + ", ".join(f"{n} of `{r}`" for r, n in blocks.items())
                     + ("" if done == blocks else
                        "; with a complete trial: " + ", ".join(
                            f"{n} of `{r}`" for r, n in done.items()))
                     + "); two arms are paired over the blocks they share, so that what tells "
                     "the run folders apart is the same on both sides of each difference; the "
                     "trials of one arm in one block (seeds) are averaged first.")
        for k, per_run in run.run_differences:
            items.append(f"`{k}` differs between the pooled run folders (held fixed within "
                         "each block, not a stratum): " + "; ".join(
                             (", ".join(f"`{v}`" if v else "—" for v in vals) + f" in `{r}`"
                              if vals != [None] else f"no such column in `{r}`")
                             for r, vals in per_run) + ".")
    else:
        items.append(f"Unit of pairing: the platform, `{run.platform_key}`; the trials of one "
                     "arm on one platform (seeds) are averaged first.")
    items.append("Groups (arm × every sweep key but the platform's): "
                 + ", ".join(f"`{g}`" for g in run.groups))
    if run.strata_keys:
        items.append("Compared separately for each value of: "
                     + ", ".join(f"`{k}`" for k in run.strata_keys))
    items.append(f"Trials: {len(run.trials)} in trials.csv, {len(run.complete)} complete, "
                 f"{len(run.incomplete)} not complete (listed below, left out).")
    items.append("Phases: " + ", ".join(
        f"`{p}` ({'learns' if run.learns(p)[0] else 'does not learn'})"
        for p in run.phase_order))
    items += run.notes
    items.append(f"Resampling: bootstrap and Monte Carlo seed {options.seed}, "
                 f"B = {options.bootstrap}; --last {options.last}; EMA smoothing "
                 f"{options.smoothing}.")
    doc.ul(items)
    vers = run.versions()
    if vers:
        df = pd.DataFrame(vers, columns=["run", "key", "value"])
        doc.table(["run", "key", "value"], [[f"`{a}`", f"`{b}`", f"`{c}`"] for a, b, c in vers],
                  w.csv("run.csv", df))
    warn_index = len(doc.blocks)  # the warning box goes here, when known

    # ---- summary
    doc.h(2, "Summary per group", "summary")
    summ, learning, probes = analysis.summary(run, options.last)
    if len(summ):
        w.csv("summary.csv", summ)
        pooled_rows = "run" in summ.columns
        header = ["group"] + (["run folder"] if pooled_rows else []) + ["trials (complete)"]
        lp = [p for p in summ["learning_phase"].unique() if p]
        lp_text = f"`{lp[0]}`" if len(lp) == 1 else "the last learning phase"
        header += [f"{mlink('success')} ({lp_text}, last {options.last})",
                   f"{mlink('latency')} ({lp_text}, last {options.last})"]
        header += [f"{mlink('target_quadrant_share')} (`{p}`)" for p in probes]
        rows = []
        for _, r in summ.iterrows():
            row = [f"`{r['group']}`"]
            if pooled_rows:
                row.append("all" if r["run"] == "all" else f"`{r['run']}`")
            row.append(f"{r['trials']} ({r['complete']})")
            row += [ci_cell(r[f"{m}_mean"], r[f"{m}_ci"], r[f"{m}_n"])
                    for m in ("success", "latency")]
            row += [ci_cell(r[f"target_quadrant_share_{p}_mean"],
                            r[f"target_quadrant_share_{p}_ci"],
                            r[f"target_quadrant_share_{p}_n"]) for p in probes]
            rows.append(row)
        doc.p("Per group, the mean over its complete trials of each trial's value ± the "
              "half-width of the 95% Student t interval over trials (n = trials): success and "
              f"latency over the last {options.last} episodes of "
              + (lp_text if lp else "the last learning phase (none)")
              + "; the target-quadrant share over all episodes of each phase that does not "
              "learn (0.25 is chance)."
              + (" Pooled run folders: each group over all of them (all), then over each "
                 "folder's trials alone, since what tells the folders apart (a maze) can "
                 "move every value." if pooled_rows else ""))
        doc.table(header, rows, "summary.csv")

    # ---- incomplete trials
    doc.h(2, "Trials", "trials")
    tdf = pd.DataFrame([OrderedDict(trial=t.id, run=t.run_name, group=t.group, arm=t.arm,
                                    platform=t.platform, seed=t.seed, state=t.state,
                                    complete=int(t.complete), reason=t.reason,
                                    episodes=len(t.episodes) if t.complete else "",
                                    partial_rows=t.partial_rows if t.partial_rows is not None
                                    else "")
                        for t in run.trials])
    w.csv("trials.csv", tdf)
    if run.incomplete:
        doc.warning([f"{len(run.incomplete)} trial(s) not complete: flagged below and left "
                     "out of every table and figure, never averaged."])
        doc.table(["trial", "group", u, "seed", "state", "what is missing"],
                  [[f"`{t.name}`", f"`{t.group}`", t.platform, t.seed, t.state, t.reason]
                   for t in run.incomplete], "trials.csv")
        for t in run.incomplete:
            warnings.append(f"incomplete trial left out: {t.name} ({t.reason})")
    else:
        doc.p(f"All {len(run.trials)} trials are complete (`trials.csv` lists them with their "
              "state).")
    problems = [(t, p) for t in run.trials for p in t.problems]
    if problems:
        doc.ul([f"`{t.name}`: {p}" for t, p in problems])

    # ---- learning curves
    doc.h(2, "Learning curves", "curves")
    if run.complete and "phase" in run.columns_seen:
        (ep_curves, st_curves, ep_df, st_df, miles, phases,
         cmeasures) = learning_curves(run, options)
        if ep_curves and cmeasures:
            w.csv("curves_episode.csv", ep_df)
            F.save(F.curves_figure(
                ep_curves, phases, "episode",
                f"{name}: EMA {options.smoothing} per trial, mean ± 95% CI over trials"),
                w.dir, "curves_episode", written)
            doc.figure("curves_episode",
                       "Per episode: " + ", ".join(mlink(m) for m in cmeasures)
                       + f". Each trial's curve is smoothed with TensorBoard's debiased EMA "
                       f"(s = {options.smoothing}, restarted at every phase); line: mean over "
                       "the group's trials; band: 95% Student t interval over trials. Grey: "
                       "phases that do not learn. Data: `curves_episode.csv`.")
            if st_curves:
                w.csv("curves_step.csv", st_df)
                F.save(F.curves_figure(
                    st_curves, [], "environment steps (cumulative)",
                    f"{name}: against environment steps"), w.dir, "curves_step", written)
                doc.figure("curves_step",
                           "The same curves against each trial's cumulative environment steps "
                           "(every phase; under an episode budget a better agent sees fewer "
                           "steps): the smoothed value of the last episode finished by that "
                           "step, on a grid of 300 points up to the group's shortest trial. "
                           "Data: `curves_step.csv`.")
            w.csv("curves_milestones.csv", miles)
            doc.p("The smoothed curves after the milestone numbers of episodes (mean ± 95% CI "
                  "over trials; `episode`: the id of the last one, from 0):")
            doc.table(["group", "trials", "episodes", "episode", "phase"]
                      + [mlink(m) for m in cmeasures],
                      [[f"`{r['group']}`", r["trials"], r["episodes"], r["episode"],
                        f"`{r['phase']}`"]
                       + [fci(r[f"{m}_mean"], r[f"{m}_ci"]) for m in cmeasures]
                       for _, r in miles.iterrows()], "curves_milestones.csv")
    else:
        doc.p("No complete trial: no curves.")

    # ---- per-phase measures
    doc.h(2, "Measures per phase", "phases")
    doc.p("Each trial's value of a measure in a phase is its mean over the phase's episodes "
          f"(the last {options.last} of a phase that learns, all of one that does not; "
          f"--phase-window changes it); the trials of an arm on one {u} are averaged, "
          f"so each arm has one value per {u}: the points. Black: mean ± 95% Student t "
          f"interval over {u}s. Definitions and units: [measures](measures.html).")
    pv_rows, pm_rows = [], []
    for a in analyses:
        for t, vals in a.trial_values:
            for m, v in vals.items():
                pv_rows.append(OrderedDict(stratum=run.stratum_label(a.stratum), phase=a.phase,
                                           arm=t.arm, group=t.group, platform=t.platform,
                                           seed=t.seed, trial=t.name, measure=m, value=v))
        for arm in a.arms:
            for m in a.names:
                parts = [("all" if run.pooled else None, a.per_arm[(arm, m)])]
                parts += [(r, per[(arm, m)]) for r, per in a.per_arm_run.items()]
                for r, (mean, half, n) in parts:
                    row = OrderedDict(stratum=run.stratum_label(a.stratum), phase=a.phase,
                                      arm=arm)
                    if r is not None:
                        row["run"] = r
                    row.update(measure=m, platforms=n, mean=mean, ci_half_width=half)
                    pm_rows.append(row)
    if pv_rows:
        w.csv("trial_values.csv", pd.DataFrame(pv_rows))
        w.csv("phase_measures.csv", pd.DataFrame(pm_rows))
    for phase in run.phase_order:
        here = [a for a in analyses if a.phase == phase]
        if not here:
            continue
        groups, values = [], {}
        measures = []
        for a in here:
            for arm in a.arms:
                g = arm + "".join(f", {k}={v}" for k, v in a.stratum)
                groups.append(g)
                for m in a.names:
                    if not m.startswith("strategy_"):
                        values[(g, m)] = list(a.value[arm][m].values())
                        if m not in measures:
                            measures.append(m)
        fname = f"phase_{slug(phase)}"
        doc.h(3, f"Phase `{phase}`", f"phase-{slug(phase)}")
        first = here[0]
        doc.p(f"The phase {first.kind}: the value of a trial is the mean over {first.how}; "
              "NaN skipped.")
        for a in here:
            for n in a.notes:
                doc.p(n)
        if measures:
            F.save(F.phase_figure(groups, measures, values,
                                              f"{name}: phase {phase}", UNITS),
                         w.dir, fname, written)
            doc.figure(fname, f"Phase `{phase}`: one point per {u} (seeds averaged), "
                       f"mean ± 95% t interval over {u}s, per group. "
                       + ", ".join(mlink(m) for m in measures) + ".")
        for a in here:
            if run.strata_keys:
                doc.p(f"**{run.stratum_label(a.stratum)}**")
            doc.p(f"{u.capitalize()}s per arm: " + "; ".join(
                f"`{arm}` {len(a.plats[arm])} ({a.ntrials[arm]} trials)" for arm in a.arms)
                + ".")
            if a.absent:
                doc.p("Arms without a complete trial in this phase: "
                      + ", ".join(f"`{x}`" for x in a.absent) + ".")
            table = []
            for m in a.names:
                unit = UNITS.get(m, "share" if m.startswith("strategy_") else "")
                table.append([mlink(m), unit] + [ci_cell(*a.per_arm[(arm, m)])
                                                 for arm in a.arms])
                for r, per in a.per_arm_run.items():  # pooled: each folder's blocks
                    table.append([f"↳ in `{r}`", unit] + [ci_cell(*per[(arm, m)])
                                                          for arm in a.arms])
            doc.table(["measure", "unit"] + [f"`{arm}`" for arm in a.arms], table,
                      "phase_measures.csv")

    # ---- strategies
    doc.h(2, "Search strategies", "strategies")
    if "strategy" in run.columns_seen and run.complete:
        blocks, strategies, sdf = strategy_blocks(run)
        if strategies:
            w.csv("strategies.csv", sdf)
            F.save(F.strategy_figure(list(blocks), blocks, strategies,
                                                 "share of episodes per block, pooled over "
                                                 "the group's trials"),
                         w.dir, "strategies", written)
            doc.figure("strategies", "Composition of the " + mlink("strategy") + " column "
                       "(Garthe's classes): each phase that learns in 10 blocks of a tenth of "
                       "its episodes (labels: episode range), each other phase in one block; "
                       "shares of the episodes of all the group's trials. Data: "
                       "`strategies.csv`.")
    else:
        doc.p("episodes.csv has no `strategy` column (an older navlab): no strategy figure.")

    # ---- trajectories
    doc.h(2, "Trajectories", "trajectories")
    notes = []
    grows, gdf = gallery(run, options, notes)
    if grows:
        w.csv("gallery.csv", gdf)
        F.save(F.gallery_figure(grows, "recorded episodes"), w.dir, "gallery",
                     written)
        doc.figure("gallery", "Paths of the first complete trial with trajectories of each "
                   "group (rows; pooled run folders of several mazes: each group in each "
                   "maze): " + ("the episodes of `--episodes`" if options.episodes else
                                       "the first, middle and last recorded episode of each "
                                       "phase that learns, the first of each other phase")
                   + ". Orange: the landmark arc or poster; blue disc: the platform (dashed: "
                   "absent, its site in a probe); dotted: the acquisition platform after a "
                   "reversal; green dot: start; red cross: end. Data: `gallery.csv`.")
    else:
        doc.p("No complete trial has a trajectories.csv (`trajectory_every` in the "
              "experiment file records them): no gallery.")
    doc.ul(notes)
    for phase in run.probe_phases():
        panels, odf = occupancy(run, phase)
        if not panels:
            continue
        fname = f"occupancy_{slug(phase)}"
        w.csv(f"{fname}.csv", odf)
        F.save(F.occupancy_figure(panels, f"occupancy in phase {phase}"), w.dir,
                     fname, written)
        rot = any(p["rotated"] for p in panels)
        doc.figure(fname, f"Occupancy in phase `{phase}`: share of all recorded samples of "
                   "the group's trials per bin"
                   + ("; where a group's trials have different platforms, each trial's path "
                      "is rotated about the pool centre so that its acquisition platform "
                      "(dotted) lies straight up (the landmark is then not drawn)" if rot
                      else "") + "; dashed: the probe's platform site when it differs. "
                   f"Data: `{fname}.csv`.")

    # ---- the paper's strategy
    doc.h(2, "The paper's strategy: centre, scan, cue", "centre-scan-cue")
    ccurves, cevals, cdf, cnotes = centre_scan(run, options)
    if ccurves or cevals:
        w.csv("centre_scan.csv", cdf)
        F.save(F.centre_scan_figure(ccurves, cevals, centre_scan_mod.PARTS),
               w.dir, "centre_scan", written)
        doc.figure("centre_scan", "The strategy Eggen & Strümke describe (swim straight "
                   "towards the centre, turn until the landmark is in view, swim to the "
                   "platform), labelled in every recorded path by the rules of "
                   "[measures](measures.html#centre-scan-cue). Left: share of the recorded "
                   "training episodes (`trajectories.csv`) that follow it, per tenth of each "
                   "phase that learns, pooled over the group's trials. Right: share of each "
                   "part (and of the whole) in the last such block and in each evaluation "
                   "(`trace.csv` of `navlab eval`). Data: `centre_scan.csv`.")
        last = OrderedDict()
        for g, cur in ccurves.items():
            last[g] = cur[-1]
        trows = []
        for g in run.groups:
            if g in last:
                (p, b, first, lst), sh, n = last[g]
                trows.append([f"`{g}`", f"training, episodes {first}–{lst}", n]
                             + [fnum(sh[k]) for k in ("all",) + centre_scan_mod.PARTS])
            for ev, (sh, n) in cevals.get(g, {}).items():
                trows.append([f"`{g}`", f"`{ev}`", n]
                             + [fnum(sh[k]) for k in ("all",) + centre_scan_mod.PARTS])
        doc.table(["group", "episodes from", "paths", "centre-scan-cue", "centre", "scan",
                   "cue", "goal"], trows, "centre_scan.csv")
    else:
        doc.p("No complete trial of a water maze has recorded paths (`trajectory_every`) or "
              "an evaluation's trace.csv: the strategy is not labelled.")
    doc.ul(cnotes)

    # ---- introspection
    introspection(run, options, w, doc, written)

    # ---- statistics
    doc.h(2, "Statistics", "statistics")
    units = (f"{u}s (`RUN/PLATFORM`, the run folders pooled)" if run.pooled else f"{u}s")
    doc.p("Per stratum and phase, for every pair of arms (a listed first) and measure: the mean "
          f"paired difference a − b over the {units} both arms have; its percentile bootstrap "
          f"95% CI ({options.bootstrap} resamples of {u}s); Cohen's d_z = mean / sd of the "
          "differences; the two-sided exact sign-flip p of the mean difference (all 2^n sign "
          "patterns); Holm's correction over the family of all pair × measure tests of the "
          "phase (in a stratum); and the Wilcoxon signed-rank p beside it (not corrected). "
          f"Arms that share no {u} are compared unpaired: permutation test of the "
          "difference of means, bootstrap resampling each arm, Cohen's d_s, Mann-Whitney U. "
          "Definitions: docs/report.md.")
    st_rows = []
    for a in analyses:
        doc.h(3, f"{a.label[0].upper() + a.label[1:]}", f"stats-{slug(a.label)}")
        if len(a.arms) < 2:
            doc.p("One arm only: no comparison.")
            continue
        doc.ul([line for line, _ in a.design] + [a.holm_line])
        box = [wn for _, wn in a.design if wn] + ([a.holm_warning] if a.holm_warning else [])
        doc.warning(box)
        rows = []
        for rec in a.tests:
            rows.append([f"`{rec['a']}`", f"`{rec['b']}`", mlink(rec["measure"]), rec["n"],
                         fnum(rec["diff"]), f"[{fnum(rec['ci'][0])}, {fnum(rec['ci'][1])}]",
                         analysis.effect_text(rec), fp(rec["p"]), fp(rec["p_holm"]),
                         fp(rec["p_rank"]), rec["test"]])
            st_rows.append(OrderedDict(
                stratum=run.stratum_label(a.stratum), phase=a.phase, a=rec["a"], b=rec["b"],
                measure=rec["measure"], design="paired" if rec["paired"] else "unpaired",
                n=rec["n"], mean_diff=rec["diff"], ci_low=rec["ci"][0], ci_high=rec["ci"][1],
                effect=rec["es"], effect_kind=rec["es_kind"], effect_note=rec["es_note"],
                p=rec["p"], test=rec["test"], p_holm=rec["p_holm"], family=a.family,
                family_size=a.m_tests, p_rank=rec["p_rank"], rank_test=rec["rank_test"],
                smallest_p=rec["smallest_p"], holm_floor=a.holm_floor))
        if rows:
            doc.table(["a", "b", "measure", "n", "mean diff", "bootstrap 95% CI", "effect",
                       "p", "p (Holm)", "p (rank test)", "test"], rows, "stats.csv")
        else:
            doc.p("No measure is tested in this phase (`--tests`).")
    if st_rows:
        w.csv("stats.csv", pd.DataFrame(st_rows))

    # ---- evaluations
    evals = analysis.find_evaluations(run, options.eval)
    if evals:
        doc.h(2, "Evaluations (navlab eval)", "evaluations")
        for ev in evals:
            per_trial, per_group = analysis.evaluation(run, ev)
            if not len(per_trial):
                doc.p(f"No trial has `{ev}/episodes.csv`.")
                continue
            base = f"eval_{slug(ev)}"
            w.csv(f"{base}_trials.csv", per_trial)
            w.csv(f"{base}_groups.csv", per_group)
            doc.h(3, f"`{ev}`", f"eval-{slug(ev)}")
            doc.p(f"The greedy episodes of each trial's `{ev}/` folder: success rate, mean "
                  "steps of successful episodes, mean steps, share of stuck and of turning "
                  "episodes (`stuck` column; for evaluations without it, the older trace rule: "
                  "a failed episode whose last 100 positions lie within 1.0 of their mean, "
                  "turning with 10 left/right reversals); mean ± 95% t CI over trials.")
            keys = ["success_rate", "mean_steps_success", "mean_steps", "stuck_share",
                    "turning_share"]
            doc.table(["group", "trials"] + keys,
                      [[f"`{r['group']}`", r["trials"]]
                       + [fci(r[f"{k}_mean"], r[f"{k}_ci"]) for k in keys]
                       for _, r in per_group.iterrows()], f"{base}_groups.csv")

    # ---- definitions
    doc.h(2, "Definitions", "definitions")
    plotted = [m for m in rundir.MEASURES if m in run.columns_seen] + ["stuck_share",
                                                                        "strategy", "return"]
    ddf = pd.DataFrame([OrderedDict(measure=m, unit=UNITS.get(m, "share"),
                                    definition=DEFINITIONS.get(m, ""),
                                    reference=f"measures.html#{measure_anchor(m)}"
                                    if measure_anchor(m) else "")
                        for m in plotted])
    w.csv("definitions.csv", ddf)
    doc.table(["measure", "unit", "definition"],
              [[mlink(r["measure"]), r["unit"], r["definition"]] for _, r in ddf.iterrows()],
              "definitions.csv")
    doc.p("Full definitions, zones and references: [measures.html](measures.html) (a copy of "
          "docs/measures.md). The statistics: docs/report.md.")

    measures_md = options.measures_md
    if measures_md and os.path.exists(measures_md):
        with open(measures_md, encoding="utf-8") as f:
            page, ids = html.measures_page(f.read(), "Water-maze measures")
        w.text("measures.html", page)
    else:
        warnings.append(f"{measures_md} not found: measures.html has no definitions (pass "
                        "--measures docs/measures.md)")
        w.text("measures.html", "<!DOCTYPE html><html><head><meta charset=\"utf-8\">"
               "<title>measures</title></head><body><p>docs/measures.md was not found ("
               + html.esc(measures_md or "") + "): the definitions are in navlab's "
               "docs/measures.md.</p></body></html>\n")
    # ---- warnings box at the top
    if warnings:
        doc.blocks.insert(warn_index, ("warn", [w_ for w_ in OrderedDict.fromkeys(warnings)],
                                       True))

    w.text("summary.md", doc.render_md())
    w.text("index.html", doc.render_html(f"Report: {name}"))
    w.finish()
    return out_dir, warnings, list(written)
