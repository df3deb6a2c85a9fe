"""Reading a navlab run folder: trials.csv, every trial's status, resolved
configuration, episodes and trajectories.

Nothing here fails on an old or unfinished folder: what is missing is
collected in `Run.notes` and `Trial.reason` for the page to say.
"""
import csv
import math
import os
import tomllib
from collections import OrderedDict

import numpy as np
import pandas as pd

from . import stats

# The measures of episodes.csv the report compares, in the order of
# docs/measures.md (path_length, success: the runner's columns).
MEASURES = [
    "success", "latency", "path_length", "mean_distance_to_platform",
    "cumulative_search_error", "target_quadrant_share", "opposite_quadrant_share",
    "platform_crossings", "annulus_crossings", "wall_zone_share", "corridor_share",
    "initial_heading_error",
]
STRATEGIES = ["direct", "focal", "directed", "chaining", "scanning", "thigmotaxis",
              "random", "perseverance", "unclassified"]
NON_LEARNING_PREFIXES = ("probe", "eval", "test")
TEXT_COLUMNS = ("phase", "stuck", "strategy")
NAN_STRINGS = ["nan", "NaN", "-nan", "NAN", ""]


class InputError(Exception):
    """A run folder the report cannot read at all (exit code 2)."""


def read_toml(path):
    """(dict or None, error or None)."""
    if not os.path.exists(path):
        return None, None
    try:
        with open(path, "rb") as f:
            return tomllib.load(f), None
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError) as e:
        return None, f"{os.path.basename(path)} unreadable ({e})"


def read_header_comment(path, prefix="written by navlab "):
    """The navlab version named in resolved.toml's comment header, or None."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if not line.startswith("#"):
                    break
                i = line.find(prefix)
                if i >= 0:
                    return line[i + len(prefix):].strip().rstrip(".")
    except OSError:
        pass
    return None


def csv_header(path):
    with open(path, newline="") as f:
        return next(csv.reader(f), [])


def read_episodes(path):
    """episodes.csv as a DataFrame: text columns kept as text, the others numeric
    (NaN for nan, empty or unparsable cells; true/yes -> 1, false/no -> 0)."""
    header = csv_header(path)
    df = pd.read_csv(path, dtype={c: str for c in TEXT_COLUMNS if c in header},
                     keep_default_na=False,
                     na_values={c: NAN_STRINGS for c in header if c not in TEXT_COLUMNS})
    for c in df.columns:
        if c in TEXT_COLUMNS:
            df[c] = df[c].fillna("").astype(str).str.strip()
        elif df[c].dtype == object:
            low = df[c].astype(str).str.strip().str.lower()
            df[c] = pd.to_numeric(low.replace({"true": "1", "yes": "1", "false": "0",
                                               "no": "0"}), errors="coerce")
    if "phase" not in df.columns:
        df["phase"] = "main"
    df.loc[df["phase"] == "", "phase"] = "main"
    if "episode" not in df.columns:
        df["episode"] = np.arange(len(df))
    return df


def count_rows(path):
    try:
        with open(path, newline="") as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0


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


def slug(text):
    """A file-name-safe form of a label (deterministic, readable)."""
    out = []
    for ch in str(text):
        if ch.isalnum() or ch in "-_.":
            out.append(ch)
        elif ch in "=":
            out.append("-")
        else:
            out.append("_")
    s = "".join(out).strip("._")
    while "__" in s:
        s = s.replace("__", "_")
    return s or "x"


class Trial:
    """One row of trials.csv with what its folder holds."""

    def __init__(self, run_dir, run_name, row):
        self.run_name = run_name
        self.row = row
        self.id = row["trial"]
        self.name = self.id  # what the page and its tables call it; RUN/ID when pooled
        self.dir = os.path.join(run_dir, self.id)
        path = row.get("path") or os.path.join(self.id, "episodes.csv")
        self.episodes_path = os.path.join(run_dir, path)
        self.arm = ""
        self.platform = ""
        self.stratum = ()
        self.group = ""
        self.seed = row.get("seed", "")
        self.status, status_error = read_toml(os.path.join(self.dir, "status.toml"))
        self.resolved, resolved_error = read_toml(os.path.join(self.dir, "resolved.toml"))
        self.problems = [e for e in (status_error, resolved_error) if e]
        self.state = "unknown"
        self.reason = ""
        self.episodes = None
        self.partial_rows = None
        self._trajectories = None
        self._load()

    @property
    def agent(self):
        a = (self.resolved or {}).get("agent", {})
        return a.get("plugin") or self.row.get("agent", "")

    @property
    def complete(self):
        return self.episodes is not None

    def _load(self):
        partial = os.path.join(os.path.dirname(self.episodes_path), "episodes.partial.csv")
        if os.path.exists(partial):
            self.partial_rows = count_rows(partial)
        if not os.path.isdir(self.dir):
            self.state, self.reason = "not started", "no trial folder"
            return
        if self.status is not None:
            state = str(self.status.get("state", "unknown"))
            if state != "complete":
                done, total = self.status.get("episodes_done"), self.status.get("episodes")
                at = f" at episode {done} of {total}" if done is not None and total else ""
                self.state, self.reason = state, f"{state}{at} (status.toml)"
                return
        elif "status.toml unreadable" in " ".join(self.problems):
            self.state, self.reason = "unknown", "status.toml unreadable"
            return
        if not os.path.exists(self.episodes_path):
            self.state = "partial" if self.partial_rows is not None else "not started"
            self.reason = "no episodes.csv" + (
                f" (episodes.partial.csv has {self.partial_rows} rows: unfinished)"
                if self.partial_rows is not None else "")
            if self.status is not None:
                self.reason += "; status.toml says complete"
            return
        try:
            df = read_episodes(self.episodes_path)
        except (OSError, ValueError, pd.errors.ParserError) as e:
            self.state, self.reason = "unreadable", f"episodes.csv unreadable ({e})"
            return
        want = expected_episodes(self.resolved)
        if want is not None and len(df) < want:
            self.state, self.reason = "partial", f"{len(df)} of {want} episodes (in progress?)"
            return
        if len(df) == 0:
            self.state, self.reason = "empty", "episodes.csv has no episodes"
            return
        self.state = "complete"
        self.episodes = df

    # ---- configuration
    def phase_table(self):
        """name -> [[phase]] table of resolved.toml."""
        out = OrderedDict()
        for p in (self.resolved or {}).get("phase", []) or []:
            if isinstance(p, dict) and isinstance(p.get("name"), str):
                out[p["name"]] = p
        return out

    def arena(self):
        """Geometry for drawing: shape, centre, radius, landmark/poster; or None."""
        r = self.resolved or {}
        env = r.get("env", {}) if isinstance(r.get("env"), dict) else {}
        a = r.get("arena") if isinstance(r.get("arena"), dict) else {}
        plugin = str(env.get("plugin", self.row.get("env", "")))
        shape = a.get("shape") or ("square" if "square" in plugin else
                                   "circle" if "circular" in plugin else None)
        radius = a.get("radius", env.get("radius"))
        if shape not in ("circle", "square") or not isinstance(radius, (int, float)):
            return None
        centre = a.get("centre", [0.0, 0.0])
        out = dict(shape=shape, centre=(float(centre[0]), float(centre[1])),
                   radius=float(radius), plugin=plugin)
        if shape == "circle":
            out["landmark"] = (float(env.get("landmark_start", 0.0)),
                               float(env.get("landmark_fraction", 0.125)))
        else:
            out["poster"] = (str(env.get("poster_wall", "north")),
                             float(env.get("poster_center", 0.5)),
                             float(env.get("poster_width", 1.0 / 6.0)))
        return out

    def trajectories(self):
        """trajectories.csv (episode, step, x, y) as a DataFrame, or None."""
        if self._trajectories is None:
            path = os.path.join(os.path.dirname(self.episodes_path), "trajectories.csv")
            if not self.complete or not os.path.exists(path):
                self._trajectories = False
            else:
                try:
                    self._trajectories = pd.read_csv(path, usecols=["episode", "step", "x", "y"])
                except (OSError, ValueError, pd.errors.ParserError):
                    self._trajectories = False
        return self._trajectories if self._trajectories is not False else None


class Run:
    """One or more run folders: their trials grouped into arms, strata,
    platforms and groups, with the phases and what the folders lack.

    Several folders keep their arms apart (`RUN: ARM`) unless `pool`: then
    the arms of one name are one arm and the unit of pairing is the block
    `RUN/PLATFORM`, so that whatever tells the folders apart (the maze, say)
    is held fixed within each pair of values."""

    def __init__(self, run_dirs, platform_key=None, pool=False, arm_key=None):
        self.dirs = list(run_dirs)
        self.arm_key = arm_key
        if pool and len(self.dirs) < 2:
            raise InputError(
                f"--pool-runs pools the arms of several run folders; one was given "
                f"({', '.join(self.dirs)})\n  hint: name the others too, e.g. navlab report "
                "runs/protocol_circle runs/protocol_square --pool-runs --out "
                "runs/protocol_pooled; or drop --pool-runs")
        if pool:
            real = [os.path.realpath(d) for d in self.dirs]
            twice = [d for d, r in zip(self.dirs, real) if real.count(r) > 1]
            if twice:
                # its blocks would count twice and shrink every p
                raise InputError("--pool-runs: the same run folder is given twice ("
                                 + ", ".join(twice) + ")")
        self.pooled = pool
        self.unit = "block" if pool else "platform"
        self.notes = []
        self.trials = []
        self.infos = []  # per run folder: name, dir, marker (run.toml), experiment
        rows_by_run = []
        columns = []
        for d in self.dirs:
            trials_csv = os.path.join(d, "trials.csv")
            if not os.path.exists(trials_csv):
                raise InputError(f"{trials_csv} not found: is this a navlab output folder?")
            with open(trials_csv, newline="") as f:
                reader = csv.DictReader(f)
                cols = list(reader.fieldnames or [])
                rows = list(reader)
            if "trial" not in cols:
                raise InputError(f"{trials_csv}: no `trial` column (columns: {', '.join(cols)})")
            rows_by_run.append(rows)
            columns += [c for c in cols if c not in columns]
            marker, err = read_toml(os.path.join(d, ".navlab", "run.toml"))
            info = dict(name=os.path.basename(os.path.normpath(d)) or d, dir=d,
                        marker=marker, marker_error=err, columns=cols)
            exp, _ = read_toml(os.path.join(d, "experiment.toml"))
            info["experiment"] = (exp or {}).get("experiment", {}) if exp else {}
            if marker is None:
                self.notes.append(f"`{info['name']}` has no .navlab/run.toml (made by an older "
                                  "navlab): no version or experiment identity recorded.")
            self.infos.append(info)
        names = [i["name"] for i in self.infos]
        if len(set(names)) != len(names):
            names = [f"{n}#{k}" for k, n in enumerate(names)]
            for i, n in zip(self.infos, names):
                i["name"] = n
        fixed = {"trial", "variant", "seed", "env", "agent", "path"}
        self.sweep_keys = [c for c in columns if c not in fixed]
        self.multi = len(self.dirs) > 1
        for info, rows in zip(self.infos, rows_by_run):
            for row in rows:
                for c in columns:
                    row.setdefault(c, "")
                self.trials.append(Trial(info["dir"], info["name"], row))

        # Arms: variants, else agents, else one arm; run name first with several
        # runs unless they are pooled.
        if any(t.row.get("variant") for t in self.trials):
            self.arm_column = "variant"
        elif any(t.row.get("agent") for t in self.trials):
            self.arm_column = "agent"
        else:
            self.arm_column = None
        for t in self.trials:
            arm = t.row.get(self.arm_column, "") if self.arm_column else "all"
            arm = arm or t.agent or "all"
            t.arm = f"{t.run_name}: {arm}" if self.multi and not pool else arm

        # A sweep key whose values are compared as arms (--arm-key), e.g. the
        # context lengths of one agent: ARM, KEY=VALUE.
        if arm_key:
            if arm_key not in self.sweep_keys:
                raise InputError(f"--arm-key {arm_key}: not a sweep key of trials.csv (sweep "
                                 f"keys: {', '.join(self.sweep_keys) or 'none'})\n  hint: "
                                 "e.g. --arm-key agent.context_length")
            for t in self.trials:
                t.arm = f"{t.arm}, {arm_key}={t.row[arm_key]}"

        # The unit of pairing.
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
        if arm_key and arm_key == self.platform_key:
            raise InputError(f"--arm-key {arm_key} is the unit of pairing (the platform): "
                             "arms must share platforms\n  hint: give the platform's key with "
                             "--platform-key")
        # a run folder without that column (reported beside one with it): its
        # seed is the platform, as in the mazes the seed draws it
        for info in self.infos:
            if self.platform_key not in info["columns"]:
                self.notes.append(f"`{info['name']}` has no `{self.platform_key}` column: its "
                                  "`seed` is the platform.")
        own = {i["name"]: self.platform_key in i["columns"] for i in self.infos}
        for t in self.trials:
            t.platform = (t.row.get(self.platform_key, "") if own[t.run_name]
                          else f"seed {t.row.get('seed', '')}")
            if pool:
                t.platform = f"{t.run_name}/{t.platform}"
                t.name = f"{t.run_name}/{t.id}"

        self.arms = list(OrderedDict.fromkeys(t.arm for t in self.trials))
        # Sweep keys other than the platform split the analysis into strata
        # when they vary within an arm of one run folder; those fixed by the
        # arm do not, nor (pooled) those fixed by the run folder: the block
        # holds them.
        self.group_keys = [k for k in self.sweep_keys if k not in (self.platform_key, arm_key)]
        self.strata_keys = []
        for k in self.group_keys:
            per_arm = {}
            for t in self.trials:
                per_arm.setdefault((t.run_name, t.arm), set()).add(t.row[k])
            if any(len(v) > 1 for v in per_arm.values()):
                self.strata_keys.append(k)
        self.run_differences = self._run_differences() if pool else []
        if pool:
            for a in self.arms:
                runs = [i["name"] for i in self.infos
                        if any(t.arm == a and t.run_name == i["name"] for t in self.trials)]
                if len(runs) < len(self.infos):
                    self.notes.append(f"`{a}` is only in " + ", ".join(f"`{r}`" for r in runs)
                                      + ": it is paired with the other arms over those blocks.")
        for t in self.trials:
            t.stratum = tuple((k, t.row[k]) for k in self.strata_keys)
            t.group = t.arm + "".join(f", {k}={v}" for k, v in t.stratum)
        # groups in the order of their arm, then of their stratum's first appearance
        strata = list(OrderedDict.fromkeys(t.stratum for t in self.trials))
        self.groups = list(OrderedDict.fromkeys(
            t.group for t in sorted(self.trials, key=lambda t: (self.arms.index(t.arm),
                                                                strata.index(t.stratum)))))

        self.complete = [t for t in self.trials if t.complete]
        self.incomplete = [t for t in self.trials if not t.complete]
        self.columns_seen = set()
        for t in self.complete:
            self.columns_seen.update(t.episodes.columns)
        self.non_learning = set()
        self.phase_order = []
        for t in self.complete:
            for name, p in t.phase_table().items():
                if p.get("learn") is False or p.get("greedy") is True:
                    self.non_learning.add(name)
            for p in t.episodes["phase"].unique():
                if p not in self.phase_order:
                    self.phase_order.append(p)
        self.has_status = any(t.status is not None for t in self.trials)
        if self.trials and not self.has_status:
            self.notes.append("No trial has a status.toml (made by an older navlab): a trial "
                              "counts as complete when its episodes.csv has every episode its "
                              "resolved.toml asks for.")
        if self.complete and all(t.resolved is None for t in self.complete):
            self.notes.append("No trial has a resolved.toml: phases that learn are told by "
                              "their names, and the pool is not drawn.")
        if self.complete and "phase" not in self.columns_seen_raw():
            self.notes.append("episodes.csv has no `phase` column: every episode is in one "
                              "phase, `main`.")
        missing = [m for m in MEASURES + ["stuck", "strategy"] if m not in self.columns_seen]
        self.missing_columns = missing
        if missing and self.complete:
            self.notes.append("Not in episodes.csv (left out of the tables and figures): "
                              + ", ".join(f"`{m}`" for m in missing) + ".")

    def _run_differences(self):
        """[(key, [(run name, values)])] of the columns (trials.csv's env and
        agent, the sweep keys that are not strata) whose values an arm has
        differ between the pooled run folders."""
        keys = ["env", "agent"] + [k for k in self.group_keys if k not in self.strata_keys]
        columns = {i["name"]: i["columns"] for i in self.infos}
        out = []
        for k in keys:
            per_run = OrderedDict((i["name"], OrderedDict()) for i in self.infos)
            per_arm = {}
            for t in self.trials:
                v = t.row[k] if k in columns[t.run_name] else None
                per_run[t.run_name].setdefault(v, None)
                per_arm.setdefault(t.arm, {}).setdefault(t.run_name, set()).add(v)
            if any(len({frozenset(v) for v in runs.values()}) > 1
                   for runs in per_arm.values()):
                out.append((k, [(r, list(vals)) for r, vals in per_run.items() if vals]))
        return out

    def blocks(self, complete=False):
        """Run name -> the number of its blocks (pooled runs): of the design
        (every trial of trials.csv), or those with a complete trial."""
        out = OrderedDict((i["name"], set()) for i in self.infos)
        for t in self.complete if complete else self.trials:
            out[t.run_name].add(t.platform)
        return OrderedDict((r, len(b)) for r, b in out.items())

    def columns_seen_raw(self):
        seen = set()
        for t in self.complete:
            seen.update(csv_header(t.episodes_path))
        return seen

    def learns(self, phase):
        """(learns, why) of a phase: resolved.toml's learn = false (or greedy =
        true), else its name (probe*, eval*, test* do not learn)."""
        if phase in self.non_learning:
            return False, "resolved.toml"
        if phase.lower().startswith(NON_LEARNING_PREFIXES):
            return False, "name"
        return True, ""

    def learning_phases(self):
        return [p for p in self.phase_order if self.learns(p)[0]]

    def probe_phases(self):
        return [p for p in self.phase_order if not self.learns(p)[0]]

    def stratum_label(self, stratum):
        return ", ".join(f"{k}={v}" for k, v in stratum)

    def versions(self):
        """(run name, key, value) of what the run records about navlab and itself."""
        out = []
        for info in self.infos:
            m = info["marker"] or {}
            for k, v in m.items():
                if k != "trials" and not isinstance(v, (list, dict)):
                    out.append((info["name"], k, str(v)))
            e = info["experiment"] or {}
            for k in ("name", "description"):
                if isinstance(e.get(k), str):
                    out.append((info["name"], f"experiment.{k}", e[k]))
        seen = OrderedDict()
        for t in self.trials:
            v = read_header_comment(os.path.join(t.dir, "resolved.toml"))
            if v:
                seen.setdefault((t.run_name, v), None)
        for run_name, v in seen:
            out.append((run_name, "resolved.toml written by", f"navlab {v}"))
        return out


def phase_rows(df, phase):
    """The rows of one phase, in episode order."""
    sub = df[df["phase"] == phase]
    return sub.sort_values("episode", kind="stable")


def trial_values(rows, window, measures, strategies, stuck_share):
    """measure -> value of one trial in one phase (rows: that phase, in order)."""
    if window:
        rows = rows.iloc[-window:]
    out = {}
    for m in measures:
        out[m] = stats.nanmean(rows[m].to_numpy(dtype=float).tolist())
    if stuck_share:
        stuck = [s for s in rows["stuck"].tolist() if s and s.lower() != "nan"]
        out["stuck_share"] = (sum(1 for s in stuck if s != "no") / len(stuck)
                              if stuck else math.nan)
    if strategies:
        strat = [s for s in rows["strategy"].tolist() if s and s.lower() != "nan"]
        for s in strategies:
            out["strategy_" + s] = (sum(1 for x in strat if x == s) / len(strat)
                                    if strat else math.nan)
    return out
