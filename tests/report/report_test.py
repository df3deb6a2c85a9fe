#!/usr/bin/python3
"""Unit tests of navlab_report (framework/python/navlab_report): the
statistics, reading run folders (old, partial, failed), the comparison tables
on synthetic runs, determinism, the introspection figures with a stand-in
navlab, the Markdown renderer and the report folder's ownership rules.

    /usr/bin/python3 tests/report/report_test.py     (ctest -R report_unit)
"""
import csv
import io
import math
import os
import re
import sys
import tempfile
import tomllib
import unittest
from collections import OrderedDict
from contextlib import redirect_stderr, redirect_stdout

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "framework", "python"))
from navlab_report import __main__ as cli  # noqa: E402
from navlab_report import analysis, markdown, stats  # noqa: E402
from navlab_report import centre_scan  # noqa: E402

import numpy as np  # noqa: E402
from scipy import stats as sps  # noqa: E402

FAKE_NAVLAB = os.path.join(HERE, "fake_navlab.py")
HEADER = ["episode", "phase", "steps", "return", "success", "terminated", "truncated",
          "collisions", "path_length", "platform_x", "platform_y", "platform_radius",
          "platform_present", "latency", "mean_distance_to_platform",
          "cumulative_search_error", "target_quadrant_share", "opposite_quadrant_share",
          "platform_crossings", "annulus_crossings", "wall_zone_share", "corridor_share",
          "initial_heading_error", "stuck", "strategy", "loss"]
RESOLVED_ARENA = ('[env]\nplugin = "circular_mwm"\nradius = 5.0\n'
                  '[arena]\nshape = "circle"\ncentre = [0.0, 0.0]\nradius = 5.0\n'
                  'platform = [1.0, 2.0]\nplatform_radius = 0.5\n')


def episodes(n, phase="acquisition", start=0, **values):
    """n episode rows; `values` override the defaults (callables get the index)."""
    rows = []
    for k in range(n):
        row = dict(episode=start + k, phase=phase, steps=100, success=1, latency=100,
                   path_length=50.0, platform_x=1.0, platform_y=2.0, platform_radius=0.5,
                   platform_present=1, mean_distance_to_platform=3.0,
                   cumulative_search_error=10.0, target_quadrant_share=0.25,
                   opposite_quadrant_share=0.25, platform_crossings=1, annulus_crossings=2,
                   wall_zone_share=0.1, corridor_share=0.5, initial_heading_error=0.3,
                   stuck="no", strategy="direct", loss="NaN")
        row["return"] = 1.0
        row.update({key: (v(k) if callable(v) else v) for key, v in values.items()})
        rows.append(row)
    return rows


def write_run(root, trials, sweep=("env.platform_seed",), name="run", header=HEADER):
    """trials: dicts arm, platform (a value or a tuple matching `sweep`), seed, rows
    (None: no episodes.csv), optional env (trials.csv's env column), resolved (text
    of resolved.toml), status (text of status.toml), partial (rows of
    episodes.partial.csv), trajectories (rows episode, step, x, y)."""
    run = os.path.join(root, name)
    os.makedirs(run)
    with open(os.path.join(run, "trials.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["trial", "variant", *sweep, "seed", "env", "agent", "path"])
        for t in trials:
            keys = t["platform"] if isinstance(t["platform"], tuple) else (t["platform"],)
            point = ",".join(f"{k}={v}" for k, v in zip(sweep, keys))
            tid = "/".join(p for p in (t["arm"] if t.get("variant", True) else "", point,
                                       f"seed_{t['seed']}") if p)
            w.writerow([tid, t["arm"] if t.get("variant", True) else "", *keys, t["seed"],
                        t.get("env", "circular_mwm"), t.get("agent", "dtqn"),
                        tid + "/episodes.csv"])
            d = os.path.join(run, tid)
            os.makedirs(d)
            for key, fname in (("resolved", "resolved.toml"), ("status", "status.toml")):
                if key in t:
                    with open(os.path.join(d, fname), "w") as g:
                        g.write(t[key])
            for key, fname in (("rows", "episodes.csv"), ("partial", "episodes.partial.csv")):
                if t.get(key) is not None:
                    with open(os.path.join(d, fname), "w", newline="") as g:
                        ew = csv.DictWriter(g, fieldnames=header, lineterminator="\n",
                                            extrasaction="ignore")
                        ew.writeheader()
                        ew.writerows(t[key])
            if t.get("trajectories"):
                with open(os.path.join(d, "trajectories.csv"), "w") as g:
                    g.write("episode,step,x,y,heading,action,reward\n")
                    for e, s, x, y in t["trajectories"]:
                        g.write(f"{e},{s},{x},{y},0,3,0\n")
    return run


def reports(dirs, *args, figures=False, out=None):
    """The report of run folders `dirs`, in this process; (exit code, stderr,
    out dir). `out` defaults to the folder `pooled_report` beside the first."""
    out = out or os.path.join(os.path.dirname(dirs[0]), "pooled_report")
    argv = [dirs[0], "--out", out, *dirs[1:], "--bootstrap", "2000", "--quiet", *args]
    if not figures:
        argv.append("--no-figures")
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as e:
            code = e.code
    return code, err.getvalue(), out


def ok_reports(dirs, *args, figures=False, out=None):
    code, err, out = reports(dirs, *args, figures=figures, out=out)
    if code != 0:
        raise AssertionError(f"report failed ({code}): {err}")
    return out, err


def report(run, *args, figures=False):
    """The report of run folder `run` into RUN_report beside it."""
    return reports([run], *args, figures=figures, out=run + "_report")


def ok_report(run, *args, figures=False):
    return ok_reports([run], *args, figures=figures, out=run + "_report")


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def pair(out, a, b, measure, phase=None):
    rows = [r for r in read_rows(os.path.join(out, "stats.csv"))
            if (r["a"], r["b"], r["measure"]) == (a, b, measure)
            and (phase is None or r["phase"] == phase)]
    if len(rows) != 1:
        raise AssertionError(f"{len(rows)} stats rows for {a} {b} {measure} {phase}")
    return rows[0]


def arm_value(out, arm, measure, phase=None, stratum=None, run="all"):
    """(mean, half-width, n) of an arm; pooled reports: over the blocks of all
    run folders (`run` "all") or of one."""
    rows = [r for r in read_rows(os.path.join(out, "phase_measures.csv"))
            if (r["arm"], r["measure"]) == (arm, measure)
            and (phase is None or r["phase"] == phase)
            and (stratum is None or r["stratum"] == stratum)
            and r.get("run", "all") == run]
    if len(rows) != 1:
        raise AssertionError(f"{len(rows)} rows for {arm} {measure} {phase}")
    r = rows[0]
    return float(r["mean"]), float(r["ci_half_width"] or "nan"), int(r["platforms"])


def text(path, mode="r"):
    with open(path, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
        return f.read()


def summary_md(out):
    return text(os.path.join(out, "summary.md"))


def holm_example():
    """Latency differences A - B of 4, 3, 2, -1, 5, 6, 7, 8 over 8 platforms, and
    path_length + 1 on every one; everything else ties."""
    diffs = [4, 3, 2, -1, 5, 6, 7, 8]
    trials = []
    for p in range(8):
        trials.append(dict(arm="A", platform=p, seed=0,
                           rows=episodes(3, latency=20 + diffs[p], path_length=51.0)))
        trials.append(dict(arm="B", platform=p, seed=0, rows=episodes(3, latency=20)))
    return diffs, trials


def two_arms(platforms, latency_a, latency_b, seeds=(0, 1), n=20, **extra):
    trials = []
    for p in platforms:
        for s in seeds:
            trials.append(dict(arm="A", platform=p, seed=s,
                               rows=episodes(n, latency=latency_a(p, s), **extra)))
            trials.append(dict(arm="B", platform=p, seed=s,
                               rows=episodes(n, latency=latency_b(p, s), **extra)))
    return trials


class Statistics(unittest.TestCase):
    def test_sign_flip_hand_computed_four_platforms(self):
        # |±1 ±2 ±3 ±4| >= |4 + 3 + 2 - 1| = 8 for the patterns whose negated
        # subset sums to 0, 1, 9 or 10: {}, {1}, {2,3,4}, {1,2,3,4}: 4 of 16.
        p, exact = stats.sign_flip_p([4, 3, 2, -1])
        self.assertTrue(exact)
        self.assertEqual(p, 4 / 16)
        # |±1 ±2 ±3 ±4| >= 2 except for sum 0 ({1,4}, {2,3} negated): 14 of 16.
        self.assertEqual(stats.sign_flip_p([1, 2, 3, -4])[0], 14 / 16)
        # two pairs 1, 1: |±1 ±1| >= 2 for ++ and --: 2 of 4
        self.assertEqual(stats.sign_flip_p([1.0, 1.0])[0], 0.5)

    def test_sign_flip_constant_and_zero(self):
        self.assertEqual(stats.sign_flip_p([0.1] * 8)[0], 2 / 256)
        self.assertEqual(stats.sign_flip_p([0.0] * 8)[0], 1.0)

    def test_smallest_reachable_p(self):
        self.assertEqual(stats.smallest_sign_flip_p(8), 2 / 256)
        self.assertEqual(stats.smallest_sign_flip_p(5), 1 / 16)
        self.assertEqual(stats.smallest_reachable_p(12, 0, 0, 100000), 2 / 4096)
        # above 20 pairs the Monte Carlo floor 1 / (M + 1) binds
        self.assertEqual(stats.smallest_reachable_p(30, 0, 0, 999), 1 / 1000)
        self.assertAlmostEqual(stats.smallest_unpaired_p(3, 3), 0.1)
        self.assertAlmostEqual(stats.smallest_reachable_p(0, 3, 3, 100000), 0.1)
        # the smallest p is what the test gives for the most extreme data
        for n in range(1, 9):
            self.assertEqual(stats.sign_flip_p([1.0] * n)[0], stats.smallest_sign_flip_p(n))

    def test_sign_flip_monte_carlo_above_twenty(self):
        p, exact = stats.sign_flip_p([1.0] * 21, permutations=1000, seed=3)
        self.assertFalse(exact)
        self.assertEqual(p, 1 / 1001)  # only all + / all − reach 21: 2/2^21 chance per draw
        self.assertEqual(p, stats.sign_flip_p([1.0] * 21, permutations=1000, seed=3)[0])

    def test_holm_hand_computed(self):
        # sorted 0.01, 0.03, 0.04, 0.2 -> 4*0.01, 3*0.03, max(0.09, 2*0.04), max(.., 0.2)
        adj = stats.holm([0.01, 0.04, 0.03, 0.2])
        for got, want in zip(adj, [0.04, 0.09, 0.09, 0.2]):
            self.assertAlmostEqual(got, want, places=12)
        self.assertEqual(stats.holm([0.5, 0.6]), [1.0, 1.0])
        adj = stats.holm([0.02, math.nan, 0.01])  # NaN is not a test
        self.assertTrue(math.isnan(adj[1]))
        self.assertAlmostEqual(adj[0], 0.02)
        self.assertAlmostEqual(adj[2], 0.02)

    def test_t_quantiles(self):
        for df, want in [(1, 12.706205), (4, 2.776445), (7, 2.364624), (30, 2.042272)]:
            self.assertAlmostEqual(stats.t_quantile(0.975, df), want, places=5)
        mean, half = stats.t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
        self.assertAlmostEqual(mean, 3.0)
        self.assertAlmostEqual(half, 2.776445 * math.sqrt(2.5) / math.sqrt(5), places=5)
        self.assertTrue(math.isnan(stats.t_interval([2.0])[1]))

    def test_unpaired_permutation(self):
        # 3 vs 3 fully separated: 2 of the 20 relabellings are as extreme
        self.assertAlmostEqual(stats.unpaired_permutation_p([1, 2, 3], [4, 5, 6])[0], 0.1)
        self.assertEqual(stats.unpaired_permutation_p([2, 2], [2, 2])[0], 1.0)
        self.assertEqual(stats.unpaired_permutation_p([2, 2, 2], [2, 2, 2])[0], 1.0)

    def test_wilcoxon_matches_scipy(self):
        rng = np.random.default_rng(5)
        for n in (5, 8, 12):
            d = rng.normal(0.5, 1.0, n)
            self.assertEqual(stats.wilcoxon_p(d), sps.wilcoxon(d).pvalue)
        # exact for small n: all 8 positive -> 2 / 2^8, as the sign-flip floor
        self.assertAlmostEqual(stats.wilcoxon_p([1, 2, 3, 4, 5, 6, 7, 8]), 2 / 256)
        self.assertEqual(stats.wilcoxon_p([0.0, 0.0, 0.0]), 1.0)
        self.assertTrue(math.isnan(stats.wilcoxon_p([])))

    def test_effect_sizes(self):
        self.assertEqual(stats.cohen_dz([2.0, 2.0, 2.0]), (math.inf, "sd=0"))
        d, note = stats.cohen_dz([0.0, 0.0])
        self.assertTrue(math.isnan(d))
        self.assertIn("no difference", note)
        self.assertAlmostEqual(stats.cohen_dz([1.0, 2.0, 3.0])[0], 2.0)
        self.assertAlmostEqual(stats.cohen_ds([1, 2, 3], [4, 5, 6])[0], -3.0)

    def test_bootstrap_is_deterministic(self):
        self.assertEqual(stats.bootstrap_ci([0.5] * 6, 500, 1), (0.5, 0.5))
        lo, hi = stats.bootstrap_ci([1.0, 2.0, 3.0, 4.0, 10.0], 2000, 1)
        self.assertLess(lo, 4.0)
        self.assertGreater(hi, 4.0)
        self.assertEqual((lo, hi), stats.bootstrap_ci([1.0, 2.0, 3.0, 4.0, 10.0], 2000, 1))
        self.assertNotEqual((lo, hi), stats.bootstrap_ci([1.0, 2.0, 3.0, 4.0, 10.0], 2000, 2))
        # the same seed and n: every measure sees the same resamples
        a = stats.bootstrap_ci([1.0, 2.0, 3.0, 4.0, 10.0], 2000, 1)
        b = stats.bootstrap_ci([2.0, 4.0, 6.0, 8.0, 20.0], 2000, 1)
        self.assertAlmostEqual(b[0], 2 * a[0])
        self.assertAlmostEqual(b[1], 2 * a[1])
        self.assertEqual(stats.bootstrap_ci_unpaired([1, 2, 3], [4, 5, 6], 1000, 3),
                         stats.bootstrap_ci_unpaired([1, 2, 3], [4, 5, 6], 1000, 3))

    def test_ema_is_tensorboard_debiased(self):
        self.assertEqual(stats.ema([5.0, 5.0, 5.0], 0.9), [5.0, 5.0, 5.0])
        # m1 = 0.5 * 0 + 0.5 * 0 = 0; m2 = 0.5 * 0 + 0.5 * 10 = 5, debiased by 1 - 0.5^2
        self.assertEqual(stats.ema([0.0, 10.0], 0.5), [0.0, 5.0 / 0.75])
        self.assertEqual(stats.ema([1.0, 2.0], 0.0), [1.0, 2.0])
        e = stats.ema([1.0, math.nan, 3.0], 0.5)
        self.assertEqual(e[1], e[0])


def paper_path():
    """The paper's Fig. 1 path in the pool of radius 10: from the north wall
    straight south to (0, 3), then left turns until the landmark arc [0, pi/4)
    is in view (4 turns of 0.2 rad), then one more turn and straight to the
    platform at (5, 1). Rows (x, y, heading, action), row 0 the start pose."""
    x, y, h = 0.0, 9.9, -math.pi / 2
    rows = [(x, y, h, -1)]
    for _ in range(7):
        y -= 1.0
        rows.append((x, y, h, centre_scan.FORWARD))
    for _ in range(4):
        h += 0.2
        rows.append((x, y, h, centre_scan.LEFT))
    px, py = 5.0, 1.0
    h = math.atan2(py - y, px - x)
    rows.append((x, y, h, centre_scan.LEFT))
    while math.hypot(px - x, py - y) > 0.75:
        x += math.cos(h)
        y += math.sin(h)
        rows.append((x, y, h, centre_scan.FORWARD))
    return rows, (px, py, 0.75)


class CentreScanCue(unittest.TestCase):
    """The paper's strategy label (navlab_report/centre_scan.py, docs/measures.md)."""

    circle = centre_scan.Arena("circle", 10.0, 12, 1.0)
    square = centre_scan.Arena("square", 10.0, 12, 1.0)

    def test_the_cue_is_in_view_where_the_geometry_puts_it(self):
        # From the centre the arc [0, pi/4) spans headings 0..0.785; the sight
        # lines reach 0.5 rad either side of the heading.
        self.assertTrue(centre_scan.cue_in_view(self.circle, 0, 0, 0.3))
        self.assertTrue(centre_scan.cue_in_view(self.circle, 0, 0, -0.45))
        self.assertFalse(centre_scan.cue_in_view(self.circle, 0, 0, -0.55))
        self.assertFalse(centre_scan.cue_in_view(self.circle, 0, 0, math.pi))
        self.assertTrue(centre_scan.cue_in_view(self.circle, 0, 0, math.pi / 4 + 0.45))
        self.assertFalse(centre_scan.cue_in_view(self.circle, 0, 0, math.pi / 4 + 0.55))
        # The square's poster: the middle sixth of the north wall, seen from
        # the centre within atan(1/6 * 10 / 10) = 0.165 rad of north.
        self.assertTrue(centre_scan.cue_in_view(self.square, 0, 0, math.pi / 2))
        self.assertTrue(centre_scan.cue_in_view(self.square, 0, 0, math.pi / 2 + 0.6))
        self.assertFalse(centre_scan.cue_in_view(self.square, 0, 0, math.pi / 2 + 0.7))
        self.assertFalse(centre_scan.cue_in_view(self.square, 0, 0, 0.0))
        east = centre_scan.Arena("square", 10.0, 1, 0.0, poster_wall="east",
                                 poster_center=0.25, poster_width=0.1)
        # poster_center 0.25 of the east wall from its north end: around (10, 5)
        self.assertTrue(centre_scan.cue_in_view(east, 0, 0, math.atan2(5, 10)))
        self.assertFalse(centre_scan.cue_in_view(east, 0, 0, math.atan2(-5, 10)))

    def test_the_papers_path_is_labelled_and_each_part_can_fail(self):
        rows, platform = paper_path()
        label = centre_scan.label_episode(self.circle, rows, platform, True)
        self.assertTrue(label.centre_scan_cue, label)
        self.assertEqual(label.scan_start, 7)
        # Not reached: no goal.
        self.assertFalse(centre_scan.label_episode(self.circle, rows, platform, False).goal)
        # The bout stops before the landmark is in view (two turns, then
        # forward): no cue.
        x, y, h = rows[7][0], rows[7][1], rows[7][2] + 0.4
        short = rows[:8] + [(x, y, rows[7][2] + 0.2, centre_scan.LEFT),
                            (x, y, h, centre_scan.LEFT)]
        short += [(x + k * math.cos(h), y + k * math.sin(h), h, centre_scan.FORWARD)
                  for k in range(1, 3)]
        label = centre_scan.label_episode(self.circle, short, platform, False)
        self.assertTrue(label.centre and label.scan)
        self.assertEqual(label.scan_turns, 2)
        self.assertFalse(label.cue)
        # The same bout far from the centre: no centre.
        far = [rows[0]] + rows[1:3] + [(0.0, 7.9, -math.pi / 2 + 0.2 * k, centre_scan.LEFT)
                                      for k in range(1, 5)]
        label = centre_scan.label_episode(self.circle, far, platform, False)
        self.assertTrue(label.scan)
        self.assertFalse(label.centre)
        # A detour to the platform: no goal.
        detour = rows[:12] + [(rows[11][0] + 0.5 * k, rows[11][1] - 3.0, 0.0,
                               centre_scan.FORWARD) for k in range(40)] + rows[12:]
        self.assertFalse(centre_scan.label_episode(self.circle, detour, platform, True).goal)
        # Forward only: no bout at all.
        straight = rows[:8]
        label = centre_scan.label_episode(self.circle, straight, platform, False)
        self.assertEqual(label.scan_start, -1)
        self.assertFalse(label.scan or label.centre_scan_cue)

    def test_shares_count_labelled_paths(self):
        rows, platform = paper_path()
        yes = centre_scan.label_episode(self.circle, rows, platform, True)
        no = centre_scan.label_episode(self.circle, rows, platform, False)
        sh = centre_scan.shares([yes, no, no, yes])
        self.assertEqual(sh["all"], 0.5)
        self.assertEqual(sh["centre"], 1.0)
        self.assertEqual(sh["goal"], 0.5)
        self.assertEqual(centre_scan.shares([]), {})


class OldEvaluationStuckRule(unittest.TestCase):
    def trace(self, positions, actions):
        return [dict(episode=0, x=x, y=y, action=a) for (x, y), a in zip(positions, actions)]

    def test_turning_in_place_alternating_is_turning(self):
        rows = self.trace([(1.0, 1.0)] * 120, [1, 2] * 60)
        self.assertEqual(analysis.stuck_flags(rows)[0], (True, True))

    def test_swimming_is_not_stuck(self):
        rows = self.trace([(0.1 * i, 0.0) for i in range(120)], [3] * 120)
        self.assertEqual(analysis.stuck_flags(rows)[0], (False, False))


class Comparison(unittest.TestCase):
    """The tested behaviour of the former scripts/compare.py, on the report's
    stats.csv, phase_measures.csv and summary.md."""

    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.root = self.tmp.name

    def tearDown(self):
        self.tmp.cleanup()

    def test_constant_advantage_on_eight_platforms(self):
        run = write_run(self.root, two_arms(range(8), lambda p, s: 50 + 7 * p,
                                            lambda p, s: 60 + 7 * p))
        out, _ = ok_report(run)
        row = pair(out, "A", "B", "latency")
        self.assertEqual(row["n"], "8")
        self.assertEqual(float(row["mean_diff"]), -10.0)
        self.assertEqual((float(row["ci_low"]), float(row["ci_high"])), (-10.0, -10.0))
        self.assertEqual((row["effect"], row["effect_note"]), ("-inf", "sd=0"))
        self.assertEqual(float(row["p"]), 2 / 256)
        self.assertEqual(row["test"], "sign-flip, exact")
        self.assertEqual(float(row["smallest_p"]), 2 / 256)
        self.assertAlmostEqual(float(row["p_rank"]), sps.wilcoxon([-10.0] * 8).pvalue)
        md = summary_md(out)
        self.assertIn("p = 2/2^8 = 0.0078125 at best", md)
        self.assertNotIn("no difference can be significant", md)
        # ... but not after Holm over the 14 measures: 14 * 2/256 = 0.109375.
        self.assertIn("smallest adjusted p the design can give is 14 × 0.0078125 = 0.109375", md)
        self.assertRegex(md, r"WARNING: phase acquisition: the design's smallest possible p is \S+; "
                                 r"after Holm's correction over 14 tests")
        self.assertEqual(row["family_size"], "14")
        self.assertEqual(row["family"], "the 14 pair × measure tests of phase acquisition")
        self.assertEqual(float(row["p_holm"]), min(1.0, 2 / 256 * 14))
        self.assertEqual(float(pair(out, "A", "B", "success")["p"]), 1.0)
        # per arm: mean over platforms 50 + 7 * 3.5 = 74.5, t interval with 7 df
        sd = math.sqrt(sum((7 * p - 24.5) ** 2 for p in range(8)) / 7)
        mean, half, n = arm_value(out, "A", "latency")
        self.assertEqual((mean, n), (74.5, 8))
        self.assertAlmostEqual(half, stats.t_quantile(0.975, 7) * sd / math.sqrt(8))
        # the page shows the warning in a visible box
        with open(os.path.join(out, "index.html"), encoding="utf-8") as f:
            page = f.read()
        self.assertRegex(page, r'<div class="warning">.*after Holm')

    def test_identical_arms_give_p_one(self):
        run = write_run(self.root, two_arms(range(6), lambda p, s: 40 + p + s,
                                            lambda p, s: 40 + p + s))
        out, _ = ok_report(run)
        for m in ("latency", "success", "stuck_share", "strategy_direct"):
            row = pair(out, "A", "B", m)
            self.assertEqual((float(row["p"]), float(row["p_holm"])), (1.0, 1.0))
            self.assertEqual(float(row["mean_diff"]), 0.0)
            self.assertEqual(row["effect_note"], "sd=0, no difference")
            self.assertEqual(float(row["p_rank"]), 1.0)

    def test_five_platforms_warn(self):
        run = write_run(self.root, two_arms(range(5), lambda p, s: 50, lambda p, s: 60))
        out, err = ok_report(run)
        self.assertIn("WARNING: `A` vs `B` (phase acquisition): with 5 platforms the smallest "
                      "possible p is 0.0625 > 0.05", summary_md(out))
        self.assertIn("WARNING", err)
        self.assertEqual(float(pair(out, "A", "B", "latency")["p"]), 0.0625)
        run6 = write_run(self.root, two_arms(range(6), lambda p, s: 50, lambda p, s: 60),
                         name="six")
        self.assertNotIn("no difference can be significant", summary_md(ok_report(run6)[0]))

    def test_sign_flip_hand_computed_end_to_end(self):
        diffs = [4, 3, 2, -1]
        run = write_run(self.root, two_arms(range(4), lambda p, s: 20 + diffs[p],
                                            lambda p, s: 20, seeds=(0,)))
        out, _ = ok_report(run)
        row = pair(out, "A", "B", "latency")
        self.assertEqual(float(row["p"]), 0.25)
        self.assertEqual(float(row["mean_diff"]), 2.0)
        self.assertAlmostEqual(float(row["effect"]), 2 / math.sqrt(14 / 3))
        self.assertAlmostEqual(float(row["p_rank"]), sps.wilcoxon(diffs).pvalue)

    def test_holm_over_the_tests_of_a_phase(self):
        # latency: p = 4/256; path_length: + 1 everywhere, p = 2/256; 12 ties (p = 1)
        diffs, trials = holm_example()
        out, _ = ok_report(write_run(self.root, trials))
        lat, path = pair(out, "A", "B", "latency"), pair(out, "A", "B", "path_length")
        self.assertEqual(float(lat["p"]), stats.sign_flip_p(diffs)[0])
        self.assertEqual(float(lat["p"]), 4 / 256)
        self.assertEqual(float(path["p"]), 2 / 256)
        self.assertEqual(float(path["p_holm"]), 14 * 2 / 256)
        self.assertEqual(float(lat["p_holm"]), 13 * 4 / 256)
        self.assertEqual(float(pair(out, "A", "B", "success")["p_holm"]), 1.0)

    def test_tests_restricts_the_tests_and_holm(self):
        _, trials = holm_example()
        out, _ = ok_report(write_run(self.root, trials), "--tests", "latency,path_length")
        self.assertEqual(float(pair(out, "A", "B", "path_length")["p_holm"]), 2 * 2 / 256)
        self.assertEqual(float(pair(out, "A", "B", "latency")["p_holm"]), 4 / 256)
        with self.assertRaises(AssertionError):
            pair(out, "A", "B", "success")
        self.assertEqual(len(read_rows(os.path.join(out, "stats.csv"))), 2)
        arm_value(out, "A", "success")  # the per-arm table keeps every measure
        out, _ = ok_report(write_run(self.root, trials, name="run2"),
                           "--tests", "acquisition:latency,probe:path_length")
        self.assertEqual(float(pair(out, "A", "B", "latency")["p_holm"]), 4 / 256)
        with self.assertRaises(AssertionError):
            pair(out, "A", "B", "path_length")
        code, err, _ = report(write_run(self.root, trials, name="run3"), "--tests", "latncy")
        self.assertEqual(code, 2)
        self.assertIn("latncy", err)

    def test_incomplete_trials_are_flagged_and_left_out(self):
        trials = two_arms(range(6), lambda p, s: 30, lambda p, s: 40)
        # A, platform 0, seed 1: no episodes.csv (it would pull the mean to 1000).
        trials[2] = dict(arm="A", platform=0, seed=1, rows=None)
        # B, platform 5, seed 0: in progress (20 of 50 episodes written).
        idx = [i for i, t in enumerate(trials)
               if t["arm"] == "B" and t["platform"] == 5 and t["seed"] == 0][0]
        trials[idx]["rows"] = episodes(20, latency=1000)
        trials[idx]["resolved"] = '[experiment]\nname = "x"\nepisodes = 50\n'
        # B, platform 4, seed 1: stopped (status.toml partial), its partial rows present
        idx2 = [i for i, t in enumerate(trials)
                if t["arm"] == "B" and t["platform"] == 4 and t["seed"] == 1][0]
        trials[idx2] = dict(arm="B", platform=4, seed=1, rows=None,
                            partial=episodes(7, latency=1000),
                            status='state = "partial"\nepisodes_done = 7\nepisodes = 20\n')
        # A, platform 3, seed 0: failed, though an episodes.csv exists
        idx3 = [i for i, t in enumerate(trials)
                if t["arm"] == "A" and t["platform"] == 3 and t["seed"] == 0][0]
        trials[idx3]["rows"] = episodes(20, latency=1000)
        trials[idx3]["status"] = 'state = "failed"\nepisodes_done = 3\nepisodes = 20\n'
        trials[0]["resolved"] = '[experiment]\nname = "x"\nepisodes = 20\n'
        out, err = ok_report(write_run(self.root, trials))
        states = {r["trial"]: r for r in read_rows(os.path.join(out, "trials.csv"))}
        self.assertEqual(states["A/env.platform_seed=0/seed_1"]["state"], "not started")
        self.assertEqual(states["A/env.platform_seed=0/seed_1"]["reason"], "no episodes.csv")
        self.assertEqual(states["B/env.platform_seed=5/seed_0"]["reason"],
                         "20 of 50 episodes (in progress?)")
        self.assertEqual(states["B/env.platform_seed=4/seed_1"]["state"], "partial")
        self.assertEqual(states["B/env.platform_seed=4/seed_1"]["partial_rows"], "7")
        self.assertEqual(states["A/env.platform_seed=3/seed_0"]["state"], "failed")
        self.assertIn("failed at episode 3 of 20 (status.toml)",
                      states["A/env.platform_seed=3/seed_0"]["reason"])
        self.assertEqual(sum(r["complete"] == "1" for r in states.values()), 20)
        md = summary_md(out)
        self.assertIn("24 in trials.csv, 20 complete, 4 not complete", md)
        self.assertIn("| `A/env.platform_seed=0/seed_1` | `A` | 0 | 1 | not started | "
                      "no episodes.csv |", md)
        self.assertIn("incomplete trial left out: A/env.platform_seed=0/seed_1", err)
        self.assertEqual(arm_value(out, "A", "latency"), (30.0, 0.0, 6))
        self.assertEqual(arm_value(out, "B", "latency"), (40.0, 0.0, 6))
        self.assertEqual(float(pair(out, "A", "B", "latency")["mean_diff"]), -10.0)
        summ = {r["group"]: r for r in read_rows(os.path.join(out, "summary.csv"))}
        self.assertEqual((summ["A"]["trials"], summ["A"]["complete"]), ("12", "10"))
        self.assertEqual(float(summ["B"]["latency_mean"]), 40.0)

    def test_platform_without_any_complete_trial_is_not_paired(self):
        trials = two_arms(range(7), lambda p, s: 30, lambda p, s: 40)
        for t in trials:
            if t["arm"] == "A" and t["platform"] == 6:
                t["rows"] = None
        out, _ = ok_report(write_run(self.root, trials))
        self.assertEqual(pair(out, "A", "B", "latency")["n"], "6")
        self.assertIn("Platforms of one arm only, left out of the pair: 1.", summary_md(out))

    def test_unpaired_fallback(self):
        trials = []
        for p, v in zip(range(3), [1, 2, 3]):
            trials.append(dict(arm="A", platform=p, seed=0, rows=episodes(5, latency=v)))
        for p, v in zip(range(3, 6), [4, 5, 6]):
            trials.append(dict(arm="B", platform=p, seed=0, rows=episodes(5, latency=v)))
        out, _ = ok_report(write_run(self.root, trials))
        self.assertIn("NO SHARED PLATFORM: unpaired permutation test over 3 + 3",
                      summary_md(out))
        row = pair(out, "A", "B", "latency")
        self.assertEqual((row["test"], row["design"], row["n"]),
                         ("UNPAIRED permutation, exact", "unpaired", "3+3"))
        self.assertEqual(float(row["mean_diff"]), -3.0)
        self.assertEqual(float(row["p"]), 0.1)  # 2 of the 20 relabellings
        self.assertEqual(float(row["effect"]), -3.0)  # d_s: -3 / pooled sd 1
        self.assertEqual(row["rank_test"], "Mann-Whitney U")
        self.assertAlmostEqual(float(row["p_rank"]),
                               sps.mannwhitneyu([1, 2, 3], [4, 5, 6]).pvalue)
        self.assertIn("WARNING", summary_md(out))  # smallest possible p = 0.1

    def test_seeds_are_averaged_and_windows_follow_the_phase(self):
        trials = []
        for p in range(6):
            for s in (0, 1):
                rows = (episodes(150, latency=lambda k, s=s: 1000 if k < 50 else 10 + 20 * s)
                        + episodes(10, phase="probe", start=150, latency=5 + s,
                                   success=0, strategy=lambda k: "focal" if k < 3 else
                                   "perseverance", stuck=lambda k: "wall" if k == 0 else "no"))
                trials.append(dict(arm="A", platform=p, seed=s, rows=rows))
                trials.append(dict(arm="B", platform=p, seed=s,
                                   rows=episodes(150, latency=7) + episodes(
                                       10, phase="probe", start=150, latency=5, success=0)))
        run = write_run(self.root, trials)
        out, _ = ok_report(run)
        md = summary_md(out)
        self.assertIn("The phase learns: the value of a trial is the mean over its last 100 "
                      "episodes of the phase (--last)", md)
        self.assertIn("The phase does not learn (by its name): the value of a trial is the "
                      "mean over all its episodes of the phase", md)
        self.assertEqual(arm_value(out, "A", "latency", "acquisition")[:2], (20.0, 0.0))
        self.assertEqual(arm_value(out, "A", "latency", "probe")[:2], (5.5, 0.0))
        self.assertAlmostEqual(arm_value(out, "A", "stuck_share", "probe")[0], 0.1)
        self.assertAlmostEqual(arm_value(out, "A", "strategy_focal", "probe")[0], 0.3)
        self.assertEqual(arm_value(out, "B", "strategy_direct", "probe")[0], 1.0)
        self.assertEqual(float(pair(out, "A", "B", "strategy_perseverance", "probe")["p"]),
                         2 / 64)
        # strategies that never occur in a phase are not tests
        self.assertFalse([r for r in read_rows(os.path.join(out, "stats.csv"))
                          if r["measure"] == "strategy_chaining"])
        # the summary: the last 100 episodes of the last learning phase, the probe's share
        summ = {r["group"]: r for r in read_rows(os.path.join(out, "summary.csv"))}
        self.assertEqual(summ["A"]["learning_phase"], "acquisition")
        self.assertEqual(float(summ["A"]["latency_mean"]), 20.0)
        self.assertEqual(float(summ["A"]["target_quadrant_share_probe_mean"]), 0.25)
        out, _ = ok_report(run, "--phase-window", "acquisition=all", "--phase-window",
                           "probe=5")
        self.assertAlmostEqual(arm_value(out, "A", "latency", "acquisition")[0],
                               (50 * 1000 + 100 * 20) / 150)
        self.assertEqual(arm_value(out, "A", "strategy_focal", "probe")[0], 0.0)
        out, _ = ok_report(run, "--last", "150")
        self.assertAlmostEqual(arm_value(out, "A", "latency", "acquisition")[0],
                               (50 * 1000 + 100 * 20) / 150)
        self.assertNotIn("fewer than", summary_md(out))
        out, _ = ok_report(run, "--last", "200")
        self.assertIn("24 trial(s) have fewer than 200 episodes in this phase", summary_md(out))
        out, err = ok_report(run, "--phase-window", "prob=all")
        self.assertIn("--phase-window prob=...: no episode has phase `prob`", err)

    def test_resolved_toml_phase_without_learning(self):
        resolved = ('[experiment]\nname = "x"\nepisodes = 30\n'
                    '[[phase]]\nname = "acquisition"\nepisodes = 20\n'
                    '[[phase]]\nname = "rest"\nepisodes = 10\nlearn = false\n')
        trials = []
        for p in range(6):
            for arm, v in (("A", 3), ("B", 4)):
                rows = episodes(20, latency=v) + episodes(
                    10, phase="rest", start=20, latency=lambda k: 100 + k)
                trials.append(dict(arm=arm, platform=p, seed=0, rows=rows, resolved=resolved))
        out, _ = ok_report(write_run(self.root, trials), "--last", "5")
        self.assertIn("does not learn (resolved.toml): the value of a trial is the mean over "
                      "all its episodes", summary_md(out))
        self.assertEqual(arm_value(out, "A", "latency", "rest")[0], 104.5)

    def test_nan_values_are_skipped(self):
        trials = two_arms(range(6), lambda p, s: 30, lambda p, s: 40,
                          initial_heading_error=lambda k: "NaN" if k % 2 else 0.5)
        out, _ = ok_report(write_run(self.root, trials))
        self.assertEqual(arm_value(out, "A", "initial_heading_error")[:2], (0.5, 0.0))

    def test_platform_key_choice_and_strata(self):
        sweep = ("env.plugin", "env.platform_polar")
        trials = []
        for maze, off in (("circular_mwm", 0), ("square_mwm", 100)):
            for k, polar in enumerate(["[0.3927,2]", "[1.1781,2]", "[1.9635,2]",
                                       "[2.7489,2]", "[3.5343,2]", "[4.3197,2]"]):
                for arm, v in (("A", 10 + off + k), ("B", 12 + off + k)):
                    trials.append(dict(arm=arm, platform=(maze, polar), seed=0,
                                       rows=episodes(5, latency=v)))
        out, _ = ok_report(write_run(self.root, trials, sweep=sweep))
        md = summary_md(out)
        self.assertIn("Unit of pairing: the platform, `env.platform_polar`", md)
        rows = [r for r in read_rows(os.path.join(out, "stats.csv"))
                if r["measure"] == "latency"]
        self.assertEqual(sorted(r["stratum"] for r in rows),
                         ["env.plugin=circular_mwm", "env.plugin=square_mwm"])
        self.assertTrue(all(float(r["mean_diff"]) == -2.0 and r["n"] == "6" for r in rows))
        groups = [r["group"] for r in read_rows(os.path.join(out, "summary.csv"))]
        self.assertEqual(groups, ["A, env.plugin=circular_mwm", "A, env.plugin=square_mwm",
                                  "B, env.plugin=circular_mwm", "B, env.plugin=square_mwm"])

    def test_seed_is_the_platform_without_a_platform_key(self):
        trials = []
        for s in range(6):
            trials.append(dict(arm="A", platform=0.5, seed=s, rows=episodes(5, latency=10)))
            trials.append(dict(arm="B", platform=0.5, seed=s, rows=episodes(5, latency=11)))
        out, _ = ok_report(write_run(self.root, trials, sweep=("agent.context_length",)))
        self.assertIn("the `seed` column is the platform", summary_md(out))
        self.assertEqual(pair(out, "A", "B", "latency")["n"], "6")

    def test_several_platform_keys_need_a_choice(self):
        trials = [dict(arm="A", platform=(0.5, 1), seed=0, rows=episodes(3)),
                  dict(arm="B", platform=(0.5, 1), seed=0, rows=episodes(3))]
        run = write_run(self.root, trials, sweep=("env.platform_radius", "env.platform_seed"))
        code, err, _ = report(run)
        self.assertEqual(code, 2)
        self.assertIn("--platform-key", err)
        out, _ = ok_report(run, "--platform-key", "env.platform_seed")
        self.assertIn("Unit of pairing: the platform, `env.platform_seed`", summary_md(out))

    def test_abbreviated_options_are_refused(self):
        # the host finds the report folder by the exact `--out`; an
        # abbreviation (`--ou`) would make the package write elsewhere
        trials = [dict(arm="A", platform=0.5, seed=0, rows=episodes(3))]
        run = write_run(self.root, trials)
        code, err, _ = report(run, "--las", "2")
        self.assertEqual(code, 2)
        self.assertIn("--las", err)

    def test_agents_are_the_arms_without_variants(self):
        trials = []
        for p in range(6):
            for agent, v in (("dtqn", 10), ("drqn", 20)):
                trials.append(dict(arm=agent, variant=False, agent=agent, platform=(p, agent),
                                   seed=0, rows=episodes(4, latency=v)))
        out, _ = ok_report(write_run(self.root, trials,
                                     sweep=("env.platform_seed", "agent.plugin")))
        md = summary_md(out)
        self.assertIn("Arms (agent (the run has no variants)): `dtqn`, `drqn`", md)
        self.assertNotIn("Compared separately", md)
        self.assertEqual(float(pair(out, "dtqn", "drqn", "latency")["mean_diff"]), -10.0)

    def test_arm_key_compares_the_values_of_a_sweep_key_paired(self):
        # the paper's design: one agent, context lengths swept, the seed draws
        # the platform
        trials = []
        for seed in range(5):
            for length, v in ((5, 30 + seed), (45, 20)):
                trials.append(dict(arm="dtqn", variant=False, platform=(length,), seed=seed,
                                   rows=episodes(4, latency=v)))
        run = write_run(self.root, trials, sweep=("agent.context_length",))
        out, _ = ok_report(run)
        self.assertIn("Compared separately for each value of: `agent.context_length`",
                      summary_md(out))
        self.assertFalse(os.path.exists(os.path.join(out, "stats.csv")))  # one arm: no pair
        out, _ = ok_report(run, "--arm-key", "agent.context_length")
        md = summary_md(out)
        self.assertIn("`dtqn, agent.context_length=5`, `dtqn, agent.context_length=45`", md)
        self.assertNotIn("Compared separately", md)
        row = pair(out, "dtqn, agent.context_length=5", "dtqn, agent.context_length=45",
                   "latency")
        self.assertEqual(row["n"], "5")
        self.assertAlmostEqual(float(row["mean_diff"]), 12.0)  # mean of 10..14
        self.assertAlmostEqual(float(row["p"]), 2 / 32)
        code, err, _ = report(run, "--arm-key", "agent.lr")
        self.assertEqual(code, 2)
        self.assertIn("not a sweep key", err)

    def test_two_run_folders_side_by_side(self):
        # as the former analyze.py's runs/paper_L5 runs/paper_L45: seeds are the platforms
        a = write_run(self.root, [dict(arm="dtqn", platform=0.5, seed=s,
                                       rows=episodes(20, latency=v))
                                  for s, v in enumerate([100, 110, 120])],
                      sweep=("agent.context_length",), name="short")
        b = write_run(self.root, [dict(arm="dtqn", platform=0.5, seed=s,
                                       rows=episodes(20, latency=v))
                                  for s, v in enumerate([40, 50, 60])],
                      sweep=("agent.context_length",), name="long")
        out = os.path.join(self.root, "both")
        err = io.StringIO()
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            code = cli.main([a, "--out", out, b, "--last", "10", "--no-figures", "--quiet"])
        self.assertEqual(code, 0, err.getvalue())
        summ = {r["group"]: r for r in read_rows(os.path.join(out, "summary.csv"))}
        self.assertEqual(list(summ), ["short: dtqn", "long: dtqn"])
        self.assertEqual(float(summ["short: dtqn"]["latency_mean"]), 110.0)
        self.assertAlmostEqual(float(summ["short: dtqn"]["latency_ci"]),
                               stats.t_quantile(0.975, 2) * 10 / math.sqrt(3))
        row = pair(out, "short: dtqn", "long: dtqn", "latency")
        self.assertEqual((float(row["mean_diff"]), row["n"]), (60.0, "3"))
        self.assertEqual(float(row["p"]), 0.25)  # 2 / 2^3

    def test_a_run_without_the_platform_column_pairs_by_seed(self):
        a = write_run(self.root, [dict(arm="A", platform=p, seed=0, rows=episodes(5, latency=10))
                                  for p in range(3)], name="swept")
        b = write_run(self.root, [dict(arm="A", platform=0.5, seed=s,
                                       rows=episodes(5, latency=20)) for s in range(3)],
                      sweep=("agent.context_length",), name="seeds")
        out = os.path.join(self.root, "both")
        with redirect_stderr(io.StringIO()), redirect_stdout(io.StringIO()):
            self.assertEqual(cli.main([a, b, "--out", out, "--no-figures", "--quiet"]), 0)
        self.assertIn("`seeds` has no `env.platform_seed` column: its `seed` is the platform.",
                      summary_md(out))
        row = pair(out, "swept: A", "seeds: A", "latency")
        self.assertEqual((row["design"], row["n"]), ("unpaired", "3+3"))

    def test_output_is_deterministic(self):
        trials = two_arms(range(7), lambda p, s: 50 + 3 * p + 5 * s,
                          lambda p, s: 52 + p * p % 5 + s)
        run = write_run(self.root, trials)
        out, _ = ok_report(run)
        first = {n: text(os.path.join(out, n), "rb") for n in sorted(os.listdir(out))}
        out2, _ = ok_report(run)
        self.assertEqual(out, out2)
        second = {n: text(os.path.join(out, n), "rb") for n in sorted(os.listdir(out))}
        self.assertEqual(first, second)
        seeded = report(run, "--seed", "1")[2]
        with open(os.path.join(seeded, "stats.csv"), "rb") as f:
            self.assertNotEqual(f.read(), first["stats.csv"])

    def test_missing_folder_is_a_clear_error(self):
        code, err, _ = report(os.path.join(self.root, "none"))
        self.assertEqual(code, 2)
        self.assertIn("trials.csv not found", err)


RESOLVED_SQUARE = ('[env]\nplugin = "square_mwm"\nradius = 5.0\n'
                   '[arena]\nshape = "square"\ncentre = [0.0, 0.0]\nradius = 5.0\n'
                   'platform = [1.0, 2.0]\nplatform_radius = 0.5\n')


class PooledRuns(unittest.TestCase):
    """--pool-runs: the arms of one name in several run folders are one arm,
    paired over the blocks RUN/PLATFORM."""

    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.root = self.tmp.name

    def tearDown(self):
        self.tmp.cleanup()

    def two_mazes(self, platforms=range(3), arms=("A", "B"), **kwargs):
        """Run folders `circle` and `square`: arm A 2 steps faster than B on
        every platform, the square 100 steps slower for both."""
        dirs = []
        for name, env, off in (("circle", "circular_mwm", 0), ("square", "square_mwm", 100)):
            trials = [dict(arm=arm, platform=p, seed=0, env=env,
                           rows=episodes(5, latency=10 + off + p + 2 * k))
                      for p in platforms for k, arm in enumerate(arms)]
            dirs.append(write_run(self.root, trials, name=name, **kwargs))
        return dirs

    def test_arms_are_merged_and_paired_over_the_blocks(self):
        dirs = self.two_mazes()
        out, _ = ok_reports(dirs, "--pool-runs")
        # the summary: each arm over both folders, then over each (the mazes apart)
        summ = read_rows(os.path.join(out, "summary.csv"))
        self.assertEqual([(r["group"], r["run"], r["trials"]) for r in summ],
                         [("A", "all", "6"), ("A", "circle", "3"), ("A", "square", "3"),
                          ("B", "all", "6"), ("B", "circle", "3"), ("B", "square", "3")])
        # latency of A: 10 + p in circle, 110 + p in square (p = 0, 1, 2)
        self.assertEqual([float(r["latency_mean"]) for r in summ if r["group"] == "A"],
                         [61.0, 11.0, 111.0])
        self.assertEqual(arm_value(out, "A", "latency", run="circle")[::2], (11.0, 3))
        self.assertEqual(arm_value(out, "A", "latency", run="square")[::2], (111.0, 3))
        self.assertEqual(arm_value(out, "B", "latency", run="square")[::2], (113.0, 3))
        trials = read_rows(os.path.join(out, "trials.csv"))
        self.assertEqual(sorted({r["arm"] for r in trials}), ["A", "B"])
        self.assertEqual(sorted({r["platform"] for r in trials}),
                         ["circle/0", "circle/1", "circle/2", "square/0", "square/1",
                          "square/2"])
        values = read_rows(os.path.join(out, "trial_values.csv"))
        self.assertIn("square/A/env.platform_seed=1/seed_0",
                      {r["trial"] for r in values if r["platform"] == "square/1"})
        # 2 runs x 3 platforms: 6 blocks, the smallest sign-flip p 2/2^6
        row = pair(out, "A", "B", "latency")
        self.assertEqual((row["design"], row["n"], float(row["mean_diff"])), ("paired", "6", -2.0))
        self.assertEqual(float(row["smallest_p"]), 2 / 64)
        self.assertEqual(float(row["p"]), 2 / 64)
        self.assertEqual(arm_value(out, "A", "latency")[2], 6)
        md = summary_md(out)
        self.assertIn("`A` vs `B`: paired over 6 shared blocks; the exact two-sided sign-flip "
                      "test can reach p = 2/2^6 = 0.03125 at best.", md)
        self.assertIn("smallest adjusted p the design can give is 14 × 0.03125", md)
        self.assertIn("Run folders pooled (`--pool-runs`): `circle`, `square`", md)
        self.assertIn("Unit of pairing: the block `RUN/PLATFORM`, the run folder and its "
                      "platform, `env.platform_seed` (6 blocks: 3 of `circle`, 3 of `square`)",
                      md)
        self.assertIn("`env` differs between the pooled run folders (held fixed within each "
                      "block, not a stratum): `circular_mwm` in `circle`; `square_mwm` in "
                      "`square`.", md)
        self.assertIn("Blocks per arm: `A` 6 (6 trials); `B` 6 (6 trials).", md)
        self.assertNotIn("Compared separately", md)
        # without --pool-runs the runs stay apart: 3 platforms per pair
        out, _ = ok_reports(dirs)
        self.assertEqual(pair(out, "circle: A", "circle: B", "latency")["n"], "3")
        self.assertEqual(pair(out, "circle: A", "square: A", "latency")["n"], "3")
        self.assertNotIn("pooled", summary_md(out))

    def test_paired_difference_by_hand(self):
        # latency of (arm, run, platform, seed); seeds are averaged per block
        lat = {("A", "circle", 0): (30, 34), ("A", "circle", 1): (40, 40),
               ("A", "square", 0): (50, 54), ("A", "square", 1): (62, 64),
               ("B", "circle", 0): (30, 30), ("B", "circle", 1): (36, 38),
               ("B", "square", 0): (53, 53), ("B", "square", 1): (59, 59)}
        dirs = []
        for name in ("circle", "square"):
            dirs.append(write_run(self.root, [
                dict(arm=arm, platform=p, seed=s, rows=episodes(4, latency=lat[(arm, name, p)][s]))
                for arm in ("A", "B") for p in range(2) for s in range(2)], name=name))
        out, _ = ok_reports(dirs, "--pool-runs", "--tests", "latency")
        # blocks circle/0, circle/1, square/0, square/1: A 32, 40, 52, 63; B 30, 37, 53, 59
        d = [2, 3, -1, 4]
        row = pair(out, "A", "B", "latency")
        self.assertEqual((row["n"], float(row["mean_diff"])), ("4", 2.0))
        # sd of 2, 3, -1, 4: sqrt((0 + 1 + 9 + 4) / 3)
        self.assertAlmostEqual(float(row["effect"]), 2 / math.sqrt(14 / 3))
        # |±2 ±3 ±1 ±4| >= 8 when the negated values sum to 0, 1, 9 or 10: 4 of 16
        self.assertEqual(float(row["p"]), 4 / 16)
        self.assertEqual(float(row["p_holm"]), 4 / 16)  # one test
        self.assertAlmostEqual(float(row["p_rank"]), sps.wilcoxon(d).pvalue)
        lo, hi = float(row["ci_low"]), float(row["ci_high"])
        self.assertTrue(-1 <= lo <= 2 <= hi <= 4, (lo, hi))
        self.assertEqual(arm_value(out, "A", "latency")[:1], ((32 + 40 + 52 + 63) / 4,))

    def test_blocks_without_a_complete_trial_are_counted_apart(self):
        dirs = self.two_mazes()
        # the square's platform 2: both arms' trials cut off
        for arm in ("A", "B"):
            t = os.path.join(dirs[1], arm, "env.platform_seed=2", "seed_0")
            with open(os.path.join(t, "status.toml"), "w", encoding="utf-8") as f:
                f.write('state = "partial"\nepisodes_done = 3\nepisodes = 5\n')
        out, _ = ok_reports(dirs, "--pool-runs")
        self.assertIn("(6 blocks: 3 of `circle`, 3 of `square`; with a complete trial: 3 of "
                      "`circle`, 2 of `square`)", summary_md(out))
        self.assertEqual(pair(out, "A", "B", "latency")["n"], "5")

    def test_one_run_folder_is_an_error(self):
        (run,) = self.two_mazes()[:1]
        code, err, _ = reports([run], "--pool-runs")
        self.assertEqual(code, 2)
        self.assertIn("--pool-runs pools the arms of several run folders; one was given", err)
        self.assertIn("hint:", err)
        code, err, _ = reports([run, run], "--pool-runs")
        self.assertEqual(code, 2)
        self.assertIn("the same run folder is given twice", err)

    def test_a_run_without_the_platform_column_has_seed_blocks(self):
        swept = write_run(self.root, [dict(arm=arm, platform=p, seed=0,
                                           rows=episodes(5, latency=10 + 3 * k))
                                      for p in range(3) for k, arm in enumerate("AB")],
                          name="swept")
        seeds = write_run(self.root, [dict(arm=arm, platform=0.5, seed=s,
                                           rows=episodes(5, latency=20 + 3 * k))
                                      for s in range(3) for k, arm in enumerate("AB")],
                          sweep=("agent.context_length",), name="seeds")
        out, _ = ok_reports([swept, seeds], "--pool-runs")
        self.assertIn("`seeds` has no `env.platform_seed` column: its `seed` is the platform.",
                      summary_md(out))
        self.assertEqual(sorted({r["platform"] for r in read_rows(os.path.join(out, "trials.csv"))
                                 if r["run"] == "seeds"}),
                         ["seeds/seed 0", "seeds/seed 1", "seeds/seed 2"])
        row = pair(out, "A", "B", "latency")
        self.assertEqual((row["design"], row["n"], float(row["mean_diff"])), ("paired", "6", -3.0))

    def test_strata_within_a_run_folder_and_arms_of_one_folder(self):
        # context_length: 5 in one run folder, 45 in the other (held by the
        # blocks); env.maze varies within each folder (a stratum); C only in `b`
        sweep = ("env.maze", "env.platform_seed", "agent.context_length")
        dirs = []
        for name, length, arms in (("a", 5, "AB"), ("b", 45, "ABC")):
            dirs.append(write_run(self.root, [
                dict(arm=arm, platform=(maze, p, length), seed=0,
                     rows=episodes(5, latency=10 + p + 2 * k))
                for maze in ("m1", "m2") for p in range(3) for k, arm in enumerate(arms)],
                sweep=sweep, name=name))
        out, _ = ok_reports(dirs, "--pool-runs")
        md = summary_md(out)
        self.assertIn("Compared separately for each value of: `env.maze`", md)
        self.assertIn("`agent.context_length` differs between the pooled run folders (held "
                      "fixed within each block, not a stratum): `5` in `a`; `45` in `b`.", md)
        self.assertIn("`C` is only in `b`: it is paired with the other arms over those blocks.",
                      md)
        for maze in ("m1", "m2"):
            row = [r for r in read_rows(os.path.join(out, "stats.csv"))
                   if (r["a"], r["b"], r["measure"], r["stratum"])
                   == ("A", "B", "latency", f"env.maze={maze}")]
            self.assertEqual([(r["n"], float(r["mean_diff"])) for r in row], [("6", -2.0)])
            row = [r for r in read_rows(os.path.join(out, "stats.csv"))
                   if (r["a"], r["b"], r["measure"], r["stratum"])
                   == ("B", "C", "latency", f"env.maze={maze}")]
            self.assertEqual([(r["n"], float(r["mean_diff"])) for r in row], [("3", -2.0)])
        self.assertIn("Blocks of one arm only, left out of the pair: 3.", md)
        self.assertEqual([(r["group"], r["run"]) for r in
                          read_rows(os.path.join(out, "summary.csv"))],
                         [("A, env.maze=m1", "all"), ("A, env.maze=m1", "a"),
                          ("A, env.maze=m1", "b"), ("A, env.maze=m2", "all"),
                          ("A, env.maze=m2", "a"), ("A, env.maze=m2", "b"),
                          ("B, env.maze=m1", "all"), ("B, env.maze=m1", "a"),
                          ("B, env.maze=m1", "b"), ("B, env.maze=m2", "all"),
                          ("B, env.maze=m2", "a"), ("B, env.maze=m2", "b"),
                          ("C, env.maze=m1", "all"), ("C, env.maze=m1", "b"),
                          ("C, env.maze=m2", "all"), ("C, env.maze=m2", "b")])

    def test_figures_and_an_occupancy_panel_per_arena(self):
        phases = ('[[phase]]\nname = "acquisition"\nepisodes = 6\n'
                  '[[phase]]\nname = "probe"\nepisodes = 2\nlearn = false\n')
        traj = [(e, s, 0.1 * s, 0.2 * s) for e in range(8) for s in range(6)]
        dirs = []
        for name, env, resolved in (("circle", "circular_mwm", RESOLVED_ARENA),
                                    ("square", "square_mwm", RESOLVED_SQUARE)):
            dirs.append(write_run(self.root, [
                dict(arm=arm, platform=p, seed=0, env=env, resolved=resolved + phases,
                     trajectories=traj,
                     rows=episodes(6, latency=10 + p + k)
                     + episodes(2, phase="probe", start=6, platform_present=0))
                for p in range(3) for k, arm in enumerate("AB")], name=name))
        out, _ = ok_reports(dirs, "--pool-runs", "--no-eval", figures=True)
        occ = read_rows(os.path.join(out, "occupancy_probe.csv"))
        self.assertEqual([(r["group"], r["arena"], r["trials"]) for r in occ],
                         [("A", "circular_mwm", "3"), ("A", "square_mwm", "3"),
                          ("B", "circular_mwm", "3"), ("B", "square_mwm", "3")])
        # a gallery row per arm and maze
        self.assertEqual(list(OrderedDict.fromkeys(
            (r["group"], r["trial"]) for r in read_rows(os.path.join(out, "gallery.csv")))),
            [("A, circular_mwm", "circle/A/env.platform_seed=0/seed_0"),
             ("A, square_mwm", "square/A/env.platform_seed=0/seed_0"),
             ("B, circular_mwm", "circle/B/env.platform_seed=0/seed_0"),
             ("B, square_mwm", "square/B/env.platform_seed=0/seed_0")])
        md = summary_md(out)  # each arm's values per maze under the pooled ones
        self.assertIn("| ↳ in `circle` | steps | 11.000 ± 2.484 (3) | 12.000 ± 2.484 (3) |", md)
        for f in ("curves_episode", "phase_acquisition", "phase_probe", "gallery",
                  "occupancy_probe", "strategies"):
            self.assertTrue(os.path.exists(os.path.join(out, f + ".png")), f)
        self.assertEqual(pair(out, "A", "B", "latency", "acquisition")["n"], "6")


class Reading(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.root = self.tmp.name

    def tearDown(self):
        self.tmp.cleanup()

    def test_old_folder_without_status_phases_or_columns(self):
        # an older navlab: no status.toml, no .navlab/run.toml, no phase, stuck,
        # strategy or wall_zone_share columns, no resolved.toml
        old = [c for c in HEADER if c not in ("phase", "stuck", "strategy", "wall_zone_share")]
        trials = two_arms(range(3), lambda p, s: 30 + p, lambda p, s: 40, n=30, seeds=(0,))
        run = write_run(self.root, trials, header=old)
        out, _ = ok_report(run, figures=True, *("--no-eval",))
        md = summary_md(out)
        self.assertIn("No trial has a status.toml (made by an older navlab)", md)
        self.assertIn("has no .navlab/run.toml (made by an older navlab)", md)
        self.assertIn("episodes.csv has no `phase` column", md)
        self.assertIn("Not in episodes.csv (left out of the tables and figures): "
                      "`wall_zone_share`, `stuck`, `strategy`.", md)
        self.assertEqual(arm_value(out, "A", "latency", "main")[0], 31.0)
        self.assertFalse([r for r in read_rows(os.path.join(out, "phase_measures.csv"))
                          if r["measure"] in ("stuck_share", "wall_zone_share")])
        with open(os.path.join(out, "index.html"), encoding="utf-8") as f:
            page = f.read()
        self.assertIn("no strategy figure", page)
        self.assertIn("no gallery", page)
        self.assertTrue(os.path.exists(os.path.join(out, "curves_episode.svg")))

    def test_gallery_and_occupancy_with_a_reversal(self):
        resolved = RESOLVED_ARENA + (
            '[[phase]]\nname = "acquisition"\nepisodes = 20\n'
            '[[phase]]\nname = "probe"\nepisodes = 4\nlearn = false\n'
            '[[phase]]\nname = "reversal"\nepisodes = 10\n')
        trials = []
        for p in range(2):
            for arm in ("A", "B"):
                rows = (episodes(20) + episodes(4, phase="probe", start=20, platform_present=0)
                        + episodes(10, phase="reversal", start=24, platform_x=-1.0,
                                   platform_y=-2.0))
                traj = [(e, s, 0.1 * s * math.cos(e), 0.1 * s * math.sin(e))
                        for e in (0, 10, 19, 20, 21, 22, 23, 24, 33) for s in range(8)]
                trials.append(dict(arm=arm, platform=p, seed=0, rows=rows, resolved=resolved,
                                   trajectories=traj))
        out, _ = ok_report(write_run(self.root, trials), "--no-eval", figures=True)
        g = read_rows(os.path.join(out, "gallery.csv"))
        self.assertEqual([int(r["episode"]) for r in g if r["group"] == "A"],
                         [0, 10, 19, 20, 24, 33])
        self.assertTrue(os.path.exists(os.path.join(out, "occupancy_probe.png")))
        occ = read_rows(os.path.join(out, "occupancy_probe.csv"))
        self.assertEqual([(r["group"], r["samples"], r["rotated"]) for r in occ],
                         [("A", str(2 * 4 * 8), "0"), ("B", str(2 * 4 * 8), "0")])
        out2, _ = ok_report(write_run(self.root, trials, name="run2"), "--no-eval",
                            "--episodes", "0,5,33", figures=True)
        g = read_rows(os.path.join(out2, "gallery.csv"))
        self.assertEqual([int(r["episode"]) for r in g if r["group"] == "A"], [0, 33])
        self.assertIn("episodes 5 are not recorded", text(os.path.join(out2, "index.html")))


class AttentionTargets(unittest.TestCase):
    def test_weights_by_kind_of_key_and_the_uniform_baseline(self):
        import pandas as pd
        from navlab_report import report as R
        rows = []  # episode, step, layer, head, key_step, lag, weight
        for key_step, w in ((-2, 0.2), (-1, 0.3), (0, 0.5)):  # step 0
            rows.append((0, 0, 0, 0, key_step, 0 - key_step, w))
        for key_step, w in ((-1, 0.1), (0, 0.4), (1, 0.5)):  # step 1
            rows.append((0, 1, 0, 0, key_step, 1 - key_step, w))
        df = pd.DataFrame(rows, columns=["episode", "step", "layer", "head", "key_step", "lag",
                                         "weight"])
        out = R.attention_targets(df)
        head = out[out["layer"] == 0].iloc[0]
        # per step (current, episode, previous last, earlier): (.5, 0, .3, .2), (.5, .4, .1, 0)
        for k, v in (("current", 0.5), ("episode", 0.2), ("previous_last", 0.2),
                     ("earlier_episodes", 0.1)):
            self.assertAlmostEqual(head[k], v, msg=k)
        self.assertEqual(head["steps"], 2)
        uniform = out[out["layer"] == "uniform"].iloc[0]
        for k, v in (("current", 1 / 3), ("episode", 1 / 6), ("previous_last", 1 / 3),
                     ("earlier_episodes", 1 / 6)):
            self.assertAlmostEqual(uniform[k], v, msg=k)


class Introspection(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.root = self.tmp.name
        trials = []
        for p in range(2):
            for arm, agent in (("T", "dtqn"), ("G", "drqn"), ("R", "random")):
                trials.append(dict(arm=arm, agent=agent, platform=p, seed=0,
                                   rows=episodes(5), resolved=RESOLVED_ARENA.replace(
                                       "[arena]", f'[agent]\nplugin = "{agent}"\n[arena]')))
        self.run = write_run(self.root, trials)

    def tearDown(self):
        self.tmp.cleanup()

    def test_attention_and_hidden_figures(self):
        out, _ = ok_report(self.run, "--navlab", FAKE_NAVLAB, figures=True)
        for name in ("attention_T", "hidden_G"):
            for ext in ("png", "svg"):
                self.assertGreater(os.path.getsize(os.path.join(out, f"{name}.{ext}")), 1000)
        self.assertFalse(os.path.exists(os.path.join(out, "attention_R.png")))
        self.assertTrue(os.path.exists(os.path.join(out, "eval", "T", "attention.csv")))
        self.assertTrue(os.path.exists(os.path.join(out, "eval", "G", "hidden.csv")))

    def test_a_navlab_without_the_flags_skips_with_a_note(self):
        os.environ["FAKE_NAVLAB"] = "old"
        try:
            out, _ = ok_report(self.run, "--navlab", FAKE_NAVLAB, figures=True)
        finally:
            del os.environ["FAKE_NAVLAB"]
        page = text(os.path.join(out, "index.html"))
        self.assertIn("Figure skipped: this navlab does not know <code>--attention</code>", page)
        self.assertIn("does not know <code>--hidden</code>", page)
        self.assertFalse(os.path.exists(os.path.join(out, "attention_T.png")))
        out2, _ = ok_report(self.run, "--no-eval", figures=True)
        self.assertIn("Skipped (<code>--no-eval</code>)",
                      text(os.path.join(out2, "index.html")))

    def test_attention_maps_and_pca(self):
        import pandas as pd
        from navlab_report import report as rp
        df = pd.DataFrame([dict(episode=0, step=s, layer=0, head=0, key_step=k, lag=s - k,
                                weight=1.0 / (s + 1)) for s in range(3) for k in range(s + 1)])
        maps, ep = rp.attention_maps(df)
        self.assertEqual(ep, 0)
        m = maps[(0, 0)]
        self.assertEqual(m.shape, (3, 3))
        self.assertTrue(np.allclose(np.nansum(m, axis=1), 1.0))
        self.assertTrue(math.isnan(m[0, 1]))  # step 0 has no key one step back
        h = pd.DataFrame(dict(episode=[0] * 4, step=range(4), h0=[0, 1, 2, 3], h1=[0, 2, 4, 6],
                              h2=[1, 1, 1, 1]))
        proj, explained, width = rp.hidden_pca(h)
        self.assertEqual(width, 3)
        self.assertAlmostEqual(explained[0], 1.0)
        self.assertTrue(np.allclose(np.abs(proj[:, 0]), np.abs(proj[:, 0] - 0)))
        self.assertAlmostEqual(abs(proj[3, 0] - proj[0, 0]), math.sqrt(9 + 36))


class MarkdownAndPage(unittest.TestCase):
    def test_renderer_subset(self):
        body, ids = markdown.render(
            "# Title: one\n\nSome `code | x` and **bold** and *it* and [a](b.md#c).\n\n"
            "## Stuck\n\n| column | unit |\n|---|---|\n| `latency` | steps \\| s |\n"
            "| `stuck` | — |\n\n- one\n  more\n- two\n\n1. first\n\n```\na < b\n```\n")
        self.assertIn('<h1 id="title-one">Title: one</h1>', body)
        self.assertIn("<code>code | x</code>", body)
        self.assertIn("<strong>bold</strong>", body)
        self.assertIn("<em>it</em>", body)
        self.assertIn('<a href="b.md#c">a</a>', body)
        self.assertIn('<tr id="latency"><td><code>latency</code></td><td>steps | s</td>', body)
        self.assertIn("<tr><td><code>stuck</code>", body)  # the heading has the id
        self.assertIn("<ul><li>one more</li><li>two</li></ul>", body)
        self.assertIn("<ol><li>first</li></ol>", body)
        self.assertIn("<pre><code>a &lt; b</code></pre>", body)
        self.assertEqual(ids, ["latency", "stuck", "title-one"])

    def test_an_html_anchor_gives_a_row_its_id(self):
        body, ids = markdown.render('| column | unit |\n|---|---|\n'
                                    '| <a id="path_length"></a>`path_length` (x) | units |\n')
        self.assertIn('<tr id="path_length"><td><code>path_length</code> (x)</td>', body)
        self.assertEqual(ids, ["path_length"])

    def test_every_measure_link_has_its_anchor(self):
        with open(os.path.join(ROOT, "docs", "measures.md"), encoding="utf-8") as f:
            text = f.read()
        _, ids = markdown.render(text)
        # on GitHub (docs/results/*/summary.md link to measures.md#MEASURE): a
        # heading's slug or an explicit <a id>
        github = set(re.findall(r'<a id="([\w\-.]+)"></a>', text))
        github |= {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
                   for h in re.findall(r"^#+ (.*)$", text, re.M)}
        from navlab_report import report as rp
        for m in list(analysis.known_measures()) + ["return", "strategy"]:
            a = rp.measure_anchor(m)
            if a is not None:
                self.assertIn(a, ids, m)
                self.assertIn(a, github, m)

    def test_folder_ownership(self):
        with tempfile.TemporaryDirectory() as root:
            run = write_run(root, two_arms(range(2), lambda p, s: 1, lambda p, s: 2))
            foreign = os.path.join(root, "run_report")
            os.makedirs(foreign)
            with open(os.path.join(foreign, "mine.txt"), "w") as f:
                f.write("not the report's")
            code, err, _ = report(run)
            self.assertEqual(code, 2)
            self.assertIn("was not written by navlab report", err)
            os.remove(os.path.join(foreign, "mine.txt"))
            out, _ = ok_report(run)
            # a file of an earlier report that this one does not write is removed;
            # a file the report never wrote is kept
            marker = os.path.join(out, "navlab_report.toml")
            with open(marker, encoding="utf-8") as f:
                listed = f.read()
            with open(marker, "w", encoding="utf-8") as f:
                f.write(listed.replace('files = [', 'files = ["stale.csv", "eval/old/x.csv", '
                                       '"../outside.txt", '))
            os.makedirs(os.path.join(out, "eval", "old"))
            with open(os.path.join(out, "eval", "old", "x.csv"), "w") as f:
                f.write("x")
            with open(os.path.join(root, "outside.txt"), "w") as f:
                f.write("x")
            for name in ("stale.csv", "user.txt"):
                with open(os.path.join(out, name), "w") as f:
                    f.write("x")
            ok_report(run)
            self.assertFalse(os.path.exists(os.path.join(out, "stale.csv")))
            self.assertFalse(os.path.exists(os.path.join(out, "eval")))
            self.assertTrue(os.path.exists(os.path.join(out, "user.txt")))
            self.assertTrue(os.path.exists(os.path.join(root, "outside.txt")))
            with open(marker, "rb") as f:
                data = tomllib.load(f)
            self.assertEqual(data["run"], run)
            self.assertIn("index.html", data["files"])
            self.assertNotIn("stale.csv", data["files"])


if __name__ == "__main__":
    unittest.main()
