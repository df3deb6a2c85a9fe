#!/usr/bin/python3
"""Tests of scripts/compare.py on synthetic navlab output folders (stdlib + numpy)."""
import csv
import math
import os
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "..", "scripts", "compare.py")
sys.path.insert(0, os.path.dirname(SCRIPT))
import compare  # noqa: E402

HEADER = ["episode", "phase", "steps", "return", "success", "terminated", "truncated",
          "collisions", "path_length", "platform_x", "platform_y", "platform_radius",
          "platform_present", "latency", "mean_distance_to_platform",
          "cumulative_search_error", "target_quadrant_share", "opposite_quadrant_share",
          "platform_crossings", "annulus_crossings", "wall_zone_share", "corridor_share",
          "initial_heading_error", "stuck", "strategy", "loss"]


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


def write_run(root, trials, sweep=("env.platform_seed",), name="run"):
    """trials: dicts arm, platform (a value or a tuple matching `sweep`), seed, rows
    (None: no episodes.csv), optional resolved (text of resolved.toml)."""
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
                        "circular_mwm", t.get("agent", "dtqn"), tid + "/episodes.csv"])
            d = os.path.join(run, tid)
            os.makedirs(d)
            if "resolved" in t:
                with open(os.path.join(d, "resolved.toml"), "w") as g:
                    g.write(t["resolved"])
            if t["rows"] is not None:
                with open(os.path.join(d, "episodes.csv"), "w", newline="") as g:
                    ew = csv.DictWriter(g, fieldnames=HEADER, lineterminator="\n")
                    ew.writeheader()
                    ew.writerows(t["rows"])
    return run


def run_compare(run, *args):
    r = subprocess.run([sys.executable, SCRIPT, run, "--bootstrap", "2000", *args],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise AssertionError(f"compare.py failed ({r.returncode}): {r.stderr}")
    return r


def cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def pair_row(text, a, b, measure, phase=None):
    """The cells of the pair table row (a, b, measure) [in the section of `phase`]."""
    section = text
    if phase is not None:
        section = text.split(f"Phase `{phase}`", 1)[1].split("Phase `", 1)[0]
    for line in section.splitlines():
        if line.startswith("| `") and cells(line)[:3] == [f"`{a}`", f"`{b}`", measure]:
            return dict(zip(["a", "b", "measure", "n", "diff", "ci", "effect", "p", "holm",
                             "test"], cells(line)))
    raise AssertionError(f"no row {a} {b} {measure} in\n{text}")


def arm_cell(text, measure, arm_index, phase=None):
    section = text
    if phase is not None:
        section = text.split(f"Phase `{phase}`", 1)[1].split("Phase `", 1)[0]
    section = section.split("Per arm", 1)[1].split("Pairs", 1)[0]
    for line in section.splitlines():
        if line.startswith("| ") and cells(line)[0] == measure:
            return cells(line)[1 + arm_index]
    raise AssertionError(f"no per-arm row {measure}")


def arm_cell_row_names(text):
    section = text.split("Per arm", 1)[1].split("Pairs", 1)[0]
    return [cells(line)[0] for line in section.splitlines() if line.startswith("| ")]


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
        p, exact = compare.sign_flip_p([4, 3, 2, -1])
        self.assertTrue(exact)
        self.assertEqual(p, 4 / 16)
        # |±1 ±2 ±3 ±4| >= 2 except for sum 0 ({1,4}, {2,3} negated): 14 of 16.
        self.assertEqual(compare.sign_flip_p([1, 2, 3, -4])[0], 14 / 16)

    def test_sign_flip_constant_and_zero(self):
        self.assertEqual(compare.sign_flip_p([0.1] * 8)[0], 2 / 256)
        self.assertEqual(compare.sign_flip_p([0.0] * 8)[0], 1.0)
        self.assertEqual(compare.smallest_sign_flip_p(8), 2 / 256)
        self.assertEqual(compare.smallest_sign_flip_p(5), 1 / 16)

    def test_sign_flip_monte_carlo_above_twenty(self):
        p, exact = compare.sign_flip_p([1.0] * 21, permutations=1000, seed=3)
        self.assertFalse(exact)
        self.assertEqual(p, 1 / 1001)  # only all + / all − reach 21: 2/2^21 chance per draw
        self.assertEqual(p, compare.sign_flip_p([1.0] * 21, permutations=1000, seed=3)[0])

    def test_holm_hand_computed(self):
        # sorted 0.01, 0.03, 0.04, 0.2 -> 4*0.01, 3*0.03, max(0.09, 2*0.04), max(.., 0.2)
        adj = compare.holm([0.01, 0.04, 0.03, 0.2])
        for got, want in zip(adj, [0.04, 0.09, 0.09, 0.2]):
            self.assertAlmostEqual(got, want, places=12)
        self.assertEqual(compare.holm([0.5, 0.6]), [1.0, 1.0])
        adj = compare.holm([0.02, math.nan, 0.01])  # NaN is not a test
        self.assertTrue(math.isnan(adj[1]))
        self.assertAlmostEqual(adj[0], 0.02)
        self.assertAlmostEqual(adj[2], 0.02)

    def test_t_quantiles(self):
        for df, want in [(1, 12.706205), (4, 2.776445), (7, 2.364624), (30, 2.042272)]:
            self.assertAlmostEqual(compare.t_quantile(0.975, df), want, places=5)
        mean, half = compare.t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
        self.assertAlmostEqual(mean, 3.0)
        self.assertAlmostEqual(half, 2.776445 * math.sqrt(2.5) / math.sqrt(5), places=5)

    def test_unpaired_permutation(self):
        self.assertAlmostEqual(compare.unpaired_permutation_p([1, 2, 3], [4, 5, 6])[0], 0.1)
        self.assertEqual(compare.unpaired_permutation_p([2, 2], [2, 2])[0], 1.0)
        self.assertAlmostEqual(compare.smallest_unpaired_p(3, 3), 0.1)

    def test_effect_sizes(self):
        d, note = compare.cohen_dz([2.0, 2.0, 2.0])
        self.assertEqual((d, note), (math.inf, "sd=0"))
        d, note = compare.cohen_dz([0.0, 0.0])
        self.assertTrue(math.isnan(d))
        self.assertIn("no difference", note)
        self.assertAlmostEqual(compare.cohen_dz([1.0, 2.0, 3.0])[0], 2.0)

    def test_bootstrap(self):
        self.assertEqual(compare.bootstrap_ci([0.5] * 6, 500, 1), (0.5, 0.5))
        lo, hi = compare.bootstrap_ci([1.0, 2.0, 3.0, 4.0, 10.0], 2000, 1)
        self.assertLess(lo, 4.0)
        self.assertGreater(hi, 4.0)
        self.assertEqual((lo, hi), compare.bootstrap_ci([1.0, 2.0, 3.0, 4.0, 10.0], 2000, 1))


class CommandLine(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.root = self.tmp.name

    def tearDown(self):
        self.tmp.cleanup()

    def test_constant_advantage_on_eight_platforms(self):
        # A is 10 steps faster than B on every platform; platforms differ.
        run = write_run(self.root, two_arms(range(8), lambda p, s: 50 + 7 * p,
                                            lambda p, s: 60 + 7 * p))
        r = run_compare(run)
        row = pair_row(r.stdout, "A", "B", "latency")
        self.assertEqual(row["n"], "8")
        self.assertEqual(row["diff"], "-10.000")
        self.assertEqual(row["ci"], "[-10.000, -10.000]")  # excludes 0
        self.assertEqual(row["effect"], "-inf (sd=0)")
        self.assertEqual(row["p"], "0.0078125")  # 2 / 2^8
        self.assertEqual(row["test"], "sign-flip, exact")
        self.assertIn("p = 2/2^8 = 0.0078125 at best", r.stdout)
        self.assertNotIn("no difference can be significant", r.stdout)
        # ... but not after Holm over the 14 measures: 14 * 2/256 = 0.109375.
        self.assertIn("smallest adjusted p the design can give is 14 × 0.0078125 = 0.109375",
                      r.stdout)
        self.assertIn("WARNING: phase acquisition: after Holm's correction over 14 tests",
                      r.stdout)
        # Holm over every pair x measure test of the phase: latency is the only
        # one that differs; all others are ties with p = 1.
        self.assertEqual(float(row["holm"]), min(1.0, 2 / 256 * self._tests(r.stdout)))
        self.assertEqual(pair_row(r.stdout, "A", "B", "success")["p"], "1")
        # Per arm: mean over platforms 50 + 7 * 3.5 = 74.5, t interval with 7 df.
        sd = math.sqrt(sum((7 * p - 24.5) ** 2 for p in range(8)) / 7)
        half = compare.t_quantile(0.975, 7) * sd / math.sqrt(8)
        self.assertEqual(arm_cell(r.stdout, "latency", 0), f"74.500 ± {half:.3f} (8)")

    def _tests(self, text):
        return int(text.split("Holm over the ", 1)[1].split(" ", 1)[0])

    def test_identical_arms_give_p_one(self):
        run = write_run(self.root, two_arms(range(6), lambda p, s: 40 + p + s,
                                            lambda p, s: 40 + p + s))
        r = run_compare(run)
        for m in ("latency", "success", "stuck_share", "strategy_direct"):
            row = pair_row(r.stdout, "A", "B", m)
            self.assertEqual(row["p"], "1")
            self.assertEqual(row["holm"], "1")
            self.assertEqual(row["diff"], "0")
            self.assertEqual(row["effect"], "sd=0, no difference")

    def test_five_platforms_warn(self):
        run = write_run(self.root, two_arms(range(5), lambda p, s: 50, lambda p, s: 60))
        r = run_compare(run)
        self.assertIn("WARNING: `A` vs `B` (phase acquisition): with 5 platforms the "
                      "smallest possible p is 0.0625 > 0.05", r.stdout)
        self.assertIn("WARNING", r.stderr)
        self.assertEqual(pair_row(r.stdout, "A", "B", "latency")["p"], "0.0625")
        run6 = write_run(self.root, two_arms(range(6), lambda p, s: 50, lambda p, s: 60),
                         name="six")
        self.assertNotIn("no difference can be significant", run_compare(run6).stdout)

    def test_sign_flip_hand_computed_end_to_end(self):
        # Differences A - B on four platforms: 4, 3, 2, -1 -> p = 4/16.
        diffs = [4, 3, 2, -1]
        run = write_run(self.root, two_arms(range(4), lambda p, s: 20 + diffs[p],
                                            lambda p, s: 20, seeds=(0,)))
        r = run_compare(run)
        row = pair_row(r.stdout, "A", "B", "latency")
        self.assertEqual(row["p"], "0.25")
        self.assertEqual(row["diff"], "2.000")
        self.assertEqual(row["effect"], f"{2 / math.sqrt(14 / 3):.4f}")
        self.assertIn("WARNING", r.stdout)

    def test_holm_column_over_the_tests_of_a_phase(self):
        # latency: A - B = 4, 3, 2, -1, 5, 6, 7, 8 (p = 4/256); path_length:
        # + 1 everywhere (p = 2/256); the other 12 measures tie (p = 1).
        diffs, trials = holm_example()
        r = run_compare(write_run(self.root, trials))
        lat = pair_row(r.stdout, "A", "B", "latency")
        path = pair_row(r.stdout, "A", "B", "path_length")
        self.assertEqual(float(lat["p"]), compare.sign_flip_p(diffs)[0])
        # |d| = 1..8, sum 36, observed 34: |36 - 2S| >= 34 for a negated
        # subset sum S in {0, 1, 35, 36}: {}, {1}, all but {1}, all.
        self.assertEqual(float(lat["p"]), 4 / 256)
        self.assertEqual(float(path["p"]), 2 / 256)
        # Holm over 14 tests: 14 * 2/256 first, then max(that, 13 * 4/256), then 1.
        self.assertEqual(float(path["holm"]), 14 * 2 / 256)
        self.assertEqual(float(lat["holm"]), 13 * 4 / 256)
        self.assertEqual(pair_row(r.stdout, "A", "B", "success")["holm"], "1")

    def test_tests_restricts_the_tests_and_holm(self):
        # the same data as above with two pre-registered measures: Holm over 2
        _, trials = holm_example()
        r = run_compare(write_run(self.root, trials), "--tests", "latency,path_length")
        self.assertEqual(float(pair_row(r.stdout, "A", "B", "path_length")["holm"]), 2 * 2 / 256)
        self.assertEqual(float(pair_row(r.stdout, "A", "B", "latency")["holm"]), 4 / 256)
        with self.assertRaises(AssertionError):
            pair_row(r.stdout, "A", "B", "success")
        self.assertIn("success", arm_cell_row_names(r.stdout))
        # PHASE:M names one phase's measure: another phase tests nothing
        r = run_compare(write_run(self.root, trials, name="run2"),
                        "--tests", "acquisition:latency,probe:path_length")
        self.assertEqual(float(pair_row(r.stdout, "A", "B", "latency")["holm"]), 4 / 256)
        with self.assertRaises(AssertionError):
            pair_row(r.stdout, "A", "B", "path_length")
        bad = subprocess.run([sys.executable, SCRIPT, self.root, "--tests", "latncy"],
                             capture_output=True, text=True)
        self.assertEqual(bad.returncode, 2)
        self.assertIn("latncy", bad.stderr)

    def test_incomplete_trials_are_reported_and_left_out(self):
        trials = two_arms(range(6), lambda p, s: 30, lambda p, s: 40)
        # A, platform 0, seed 1: no episodes.csv (it would pull the mean to 1000).
        trials[1 * 2] = dict(arm="A", platform=0, seed=1, rows=None)
        assert trials[2]["arm"] == "A" and trials[2]["seed"] == 1
        # B, platform 5, seed 0: in progress (20 of 50 episodes written).
        idx = [i for i, t in enumerate(trials)
               if t["arm"] == "B" and t["platform"] == 5 and t["seed"] == 0][0]
        trials[idx]["rows"] = episodes(20, latency=1000)
        trials[idx]["resolved"] = '[experiment]\nname = "x"\nepisodes = 50\n'
        # A complete trial with resolved.toml is kept.
        trials[0]["resolved"] = '[experiment]\nname = "x"\nepisodes = 20\n'
        run = write_run(self.root, trials)
        r = run_compare(run)
        self.assertIn("## Incomplete trials (left out)", r.stdout)
        self.assertIn("| `A/env.platform_seed=0/seed_1` | `A` | 0 | 1 | no episodes.csv |",
                      r.stdout)
        self.assertIn("| `B/env.platform_seed=5/seed_0` | `B` | 5 | 0 | 20 of 50 episodes",
                      r.stdout)
        self.assertIn("24 in trials.csv, 22 complete, 2 incomplete", r.stdout)
        self.assertIn("incomplete trial left out: A/env.platform_seed=0/seed_1", r.stderr)
        self.assertEqual(arm_cell(r.stdout, "latency", 0), "30.000 ± 0 (6)")
        self.assertEqual(arm_cell(r.stdout, "latency", 1), "40.000 ± 0 (6)")
        self.assertEqual(pair_row(r.stdout, "A", "B", "latency")["diff"], "-10.000")

    def test_platform_without_any_complete_trial_is_not_paired(self):
        trials = two_arms(range(7), lambda p, s: 30, lambda p, s: 40)
        for t in trials:
            if t["arm"] == "A" and t["platform"] == 6:
                t["rows"] = None
        r = run_compare(write_run(self.root, trials))
        self.assertEqual(pair_row(r.stdout, "A", "B", "latency")["n"], "6")
        self.assertIn("Platforms of one arm only, left out of the pair: 1.", r.stdout)

    def test_unpaired_fallback(self):
        trials = []
        for p, v in zip(range(3), [1, 2, 3]):
            trials.append(dict(arm="A", platform=p, seed=0, rows=episodes(5, latency=v)))
        for p, v in zip(range(3, 6), [4, 5, 6]):
            trials.append(dict(arm="B", platform=p, seed=0, rows=episodes(5, latency=v)))
        r = run_compare(write_run(self.root, trials))
        self.assertIn("NO SHARED PLATFORM: unpaired permutation test over 3 + 3", r.stdout)
        row = pair_row(r.stdout, "A", "B", "latency")
        self.assertEqual(row["test"], "UNPAIRED permutation, exact")
        self.assertEqual(row["n"], "3+3")
        self.assertEqual(row["diff"], "-3.000")
        self.assertEqual(float(row["p"]), 0.1)  # 2 of the 20 relabellings
        self.assertEqual(row["effect"], "-3.000")  # d_s: -3 / pooled sd 1
        self.assertIn("WARNING", r.stdout)  # smallest possible p = 0.1

    def test_seeds_are_averaged_and_windows_follow_the_phase(self):
        trials = []
        for p in range(6):
            for s in (0, 1):
                # acquisition: 50 early episodes at 1000 steps, then 100 at
                # 10 + 20 s; probe: 10 episodes at 5 + s.
                rows = (episodes(150, latency=lambda k, s=s: 1000 if k < 50 else 10 + 20 * s)
                        + episodes(10, phase="probe", start=150, latency=5 + s,
                                   success=0, strategy=lambda k: "focal" if k < 3 else
                                   "perseverance", stuck=lambda k: "wall" if k == 0 else "no"))
                trials.append(dict(arm="A", platform=p, seed=s, rows=rows))
                trials.append(dict(arm="B", platform=p, seed=s,
                                   rows=episodes(150, latency=7) + episodes(
                                       10, phase="probe", start=150, latency=5, success=0)))
        run = write_run(self.root, trials)
        r = run_compare(run)
        self.assertIn("The phase learns: the value of a trial is the mean over its last 100 "
                      "episodes of the phase (--last)", r.stdout)
        self.assertIn("The phase does not learn (by its name): the value of a trial is the "
                      "mean over all its episodes of the phase", r.stdout)
        self.assertEqual(arm_cell(r.stdout, "latency", 0, "acquisition"), "20.000 ± 0 (6)")
        self.assertEqual(arm_cell(r.stdout, "latency", 0, "probe"), "5.500 ± 0 (6)")
        self.assertEqual(arm_cell(r.stdout, "stuck_share", 0, "probe"), "0.1000 ± 0 (6)")
        self.assertEqual(arm_cell(r.stdout, "strategy_focal", 0, "probe"), "0.3000 ± 0 (6)")
        self.assertEqual(arm_cell(r.stdout, "strategy_direct", 1, "probe"), "1.000 ± 0 (6)")
        self.assertEqual(pair_row(r.stdout, "A", "B", "strategy_perseverance", "probe")["p"],
                         f"{2 / 64:.6g}")
        # Strategies that never occur in a phase are not tests.
        self.assertNotIn("strategy_chaining", r.stdout)
        # --phase-window: all acquisition episodes, the last 5 of the probe.
        r = run_compare(run, "--phase-window", "acquisition=all", "--phase-window", "probe=5")
        self.assertEqual(arm_cell(r.stdout, "latency", 0, "acquisition"),
                         f"{(50 * 1000 + 100 * 20) / 150:.3f} ± 0 (6)")
        self.assertEqual(arm_cell(r.stdout, "strategy_focal", 0, "probe"), "0 ± 0 (6)")
        r = run_compare(run, "--last", "150")
        self.assertEqual(arm_cell(r.stdout, "latency", 0, "acquisition"),
                         f"{(50 * 1000 + 100 * 20) / 150:.3f} ± 0 (6)")
        self.assertNotIn("fewer than", r.stdout)
        r = run_compare(run, "--last", "200")
        self.assertIn("24 trial(s) have fewer than 200 episodes in this phase", r.stdout)
        r = run_compare(run, "--phase-window", "prob=all")
        self.assertIn("WARNING: --phase-window prob=...: no episode has phase `prob`", r.stderr)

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
        r = run_compare(write_run(self.root, trials), "--last", "5")
        self.assertIn("does not learn (resolved.toml): the value of a trial is the mean over "
                      "all its episodes", r.stdout)
        self.assertEqual(arm_cell(r.stdout, "latency", 0, "rest"), "104.500 ± 0 (6)")

    def test_nan_values_are_skipped(self):
        trials = two_arms(range(6), lambda p, s: 30, lambda p, s: 40,
                          initial_heading_error=lambda k: "NaN" if k % 2 else 0.5)
        r = run_compare(write_run(self.root, trials))
        self.assertEqual(arm_cell(r.stdout, "initial_heading_error", 0), "0.5000 ± 0 (6)")

    def test_platform_key_choice_and_strata(self):
        sweep = ("env.plugin", "env.platform_polar")
        trials = []
        for maze, off in (("circular_mwm", 0), ("square_mwm", 100)):
            for k, polar in enumerate(["[0.3927,2]", "[1.1781,2]", "[1.9635,2]",
                                       "[2.7489,2]", "[3.5343,2]", "[4.3197,2]"]):
                for arm, v in (("A", 10 + off + k), ("B", 12 + off + k)):
                    trials.append(dict(arm=arm, platform=(maze, polar), seed=0,
                                       rows=episodes(5, latency=v)))
        r = run_compare(write_run(self.root, trials, sweep=sweep))
        self.assertIn("Unit of pairing: the platform, `env.platform_polar`", r.stdout)
        self.assertIn("## env.plugin=circular_mwm", r.stdout)
        self.assertIn("## env.plugin=square_mwm", r.stdout)
        self.assertEqual(r.stdout.count("| `A` | `B` | latency | 6 | -2.000 |"), 2)

    def test_seed_is_the_platform_without_a_platform_key(self):
        trials = []
        for s in range(6):
            trials.append(dict(arm="A", platform=0.5, seed=s, rows=episodes(5, latency=10)))
            trials.append(dict(arm="B", platform=0.5, seed=s, rows=episodes(5, latency=11)))
        r = run_compare(write_run(self.root, trials, sweep=("agent.context_length",)))
        self.assertIn("the `seed` column is the platform", r.stdout)
        self.assertEqual(pair_row(r.stdout, "A", "B", "latency")["n"], "6")

    def test_several_platform_keys_need_a_choice(self):
        trials = [dict(arm="A", platform=(0.5, 1), seed=0, rows=episodes(3)),
                  dict(arm="B", platform=(0.5, 1), seed=0, rows=episodes(3))]
        run = write_run(self.root, trials, sweep=("env.platform_radius", "env.platform_seed"))
        r = subprocess.run([sys.executable, SCRIPT, run], capture_output=True, text=True)
        self.assertEqual(r.returncode, 2)
        self.assertIn("--platform-key", r.stderr)
        r = run_compare(run, "--platform-key", "env.platform_seed")
        self.assertIn("Unit of pairing: the platform, `env.platform_seed`", r.stdout)

    def test_agents_are_the_arms_without_variants(self):
        trials = []
        for p in range(6):
            for agent, v in (("dtqn", 10), ("drqn", 20)):
                trials.append(dict(arm=agent, variant=False, agent=agent, platform=(p, agent),
                                   seed=0, rows=episodes(4, latency=v)))
        r = run_compare(write_run(self.root, trials,
                                  sweep=("env.platform_seed", "agent.plugin")))
        self.assertIn("Arms (agent (the run has no variants)): `dtqn`, `drqn`", r.stdout)
        self.assertNotIn("Compared separately", r.stdout)
        self.assertEqual(pair_row(r.stdout, "dtqn", "drqn", "latency")["diff"], "-10.000")

    def test_output_is_deterministic(self):
        trials = two_arms(range(7), lambda p, s: 50 + 3 * p + 5 * s,
                          lambda p, s: 52 + p * p % 5 + s)
        run = write_run(self.root, trials)
        out = os.path.join(self.root, "a.md")
        a = run_compare(run, "--out", out)
        b = run_compare(run)
        self.assertEqual(a.stdout, b.stdout)
        with open(out, newline="") as f:
            self.assertEqual(f.read(), a.stdout)
        self.assertNotEqual(run_compare(run, "--seed", "1").stdout, a.stdout)

    def test_missing_folder_is_a_clear_error(self):
        r = subprocess.run([sys.executable, SCRIPT, os.path.join(self.root, "none")],
                           capture_output=True, text=True)
        self.assertEqual(r.returncode, 2)
        self.assertIn("trials.csv not found", r.stderr)


if __name__ == "__main__":
    unittest.main()
