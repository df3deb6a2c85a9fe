#!/usr/bin/python3
"""Tests of scripts/analyze.py on small synthetic output folders (stdlib only)."""
import csv
import os
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "..", "scripts", "analyze.py")
sys.path.insert(0, os.path.dirname(SCRIPT))
import analyze  # noqa: E402


def write_run(root, name, group, steps_per_seed, episodes=20):
    run = os.path.join(root, name)
    rows = []
    for seed, steps in enumerate(steps_per_seed):
        trial = f"{group}/seed_{seed}"
        os.makedirs(os.path.join(run, trial))
        with open(os.path.join(run, trial, "episodes.csv"), "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["episode", "steps", "return", "success"])
            for e in range(episodes):
                w.writerow([e, steps, -0.01 * steps, 1])
        rows.append([trial, "", seed])
    with open(os.path.join(run, "trials.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", "variant", "seed"])
        w.writerows(rows)
    return run


class PermutationTest(unittest.TestCase):
    def test_exact_p_value_of_separated_groups(self):
        # 3 vs 3 fully separated: 2 of the 20 relabellings are as extreme
        self.assertAlmostEqual(analyze.permutation_test([1, 2, 3], [4, 5, 6]), 0.1)

    def test_identical_groups_give_p_one(self):
        self.assertAlmostEqual(analyze.permutation_test([2, 2, 2], [2, 2, 2]), 1.0)

    def test_welch_t_sign_and_size(self):
        t = analyze.welch_t([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
        self.assertAlmostEqual(t, -3.0 / ((1.0 / 3 + 1.0 / 3) ** 0.5))


class StuckRule(unittest.TestCase):
    def trace(self, positions, actions):
        return [dict(episode=0, x=x, y=y, action=a) for (x, y), a in zip(positions, actions)]

    def test_turning_in_place_alternating_is_oscillating(self):
        rows = self.trace([(1.0, 1.0)] * 120, [1, 2] * 60)
        self.assertEqual(analyze.stuck_flags(rows)[0], (True, True))

    def test_swimming_is_not_stuck(self):
        rows = self.trace([(0.1 * i, 0.0) for i in range(120)], [3] * 120)
        self.assertEqual(analyze.stuck_flags(rows)[0], (False, False))


class CommandLine(unittest.TestCase):
    def test_two_run_folders_side_by_side(self):
        with tempfile.TemporaryDirectory() as root:
            a = write_run(root, "short", "agent.context_length=5", [100, 110, 120])
            b = write_run(root, "long", "agent.context_length=45", [40, 50, 60])
            out = os.path.join(root, "out")
            subprocess.run([sys.executable, SCRIPT, a, b, "--out", out, "--final", "10"],
                           check=True, capture_output=True)
            final = open(os.path.join(out, "final.md")).read()
            self.assertIn("| agent.context_length=5 | 3 | 110.0 ± 10.0 |", final)
            self.assertIn("| agent.context_length=45 | 3 | 50.0 ± 10.0 |", final)
            self.assertIn("| agent.context_length=5 | agent.context_length=45 | +60.0 | 0.100 |", final)
            with open(os.path.join(out, "curves.csv")) as f:
                groups = {r["group"] for r in csv.DictReader(f)}
            self.assertEqual(groups, {"agent.context_length=5", "agent.context_length=45"})

    def test_missing_folder_is_a_clear_error(self):
        r = subprocess.run([sys.executable, SCRIPT, "/nonexistent/run"], capture_output=True,
                           text=True)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("trials.csv not found", r.stderr)


if __name__ == "__main__":
    unittest.main()
