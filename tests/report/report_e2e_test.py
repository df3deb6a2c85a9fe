#!/usr/bin/python3
"""End-to-end test of navlab_report: runs tests/report/tiny.toml with the navlab
under test, writes the report, and checks that every figure the page shows
exists as PNG and SVG, that every table's CSV parses, that every link to
measures.html has its anchor, and that a second report is byte-identical.

    /usr/bin/python3 tests/report/report_e2e_test.py --navlab build/bin/navlab \\
        --work build/report_e2e     (ctest -R report_e2e)

Leaves WORK/run/ (the run and WORK/run/report/) for report_browser.
"""
import argparse
import csv
import os
import re
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
EXPECTED = ["curves_episode", "curves_step", "phase_acquisition", "phase_probe",
            "strategies", "gallery", "occupancy_probe"]


def fail(msg):
    print(f"report_e2e: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def run(cmd, env=None):
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        fail(f"{' '.join(cmd)} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    return r


def snapshot(folder):
    out = {}
    for base, _, files in os.walk(folder):
        for name in files:
            path = os.path.join(base, name)
            with open(path, "rb") as f:
                out[os.path.relpath(path, folder)] = f.read()
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--navlab", required=True)
    ap.add_argument("--work", required=True)
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    rundir = os.path.join(args.work, "run")
    # the report of an earlier test run (by its marker), so that --overwrite,
    # which leaves folders it does not know alone, can replace the run
    earlier = os.path.join(rundir, "report")
    if os.path.exists(os.path.join(earlier, "navlab_report.toml")):
        shutil.rmtree(earlier)
    # (--no-report: the report is made below, with the package itself)
    run([args.navlab, "run", os.path.join(HERE, "tiny.toml"), "--out", rundir, "--overwrite",
         "--jobs", "2", "--no-report"])
    out = os.path.join(rundir, "report")
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "framework", "python"))
    cmd = [sys.executable, "-m", "navlab_report", rundir, "--out", out, "--navlab", args.navlab]
    start = time.monotonic()
    r = run(cmd, env)
    print(f"report_e2e: the report took {time.monotonic() - start:.1f} s: {r.stdout.strip()}")

    with open(os.path.join(out, "index.html"), encoding="utf-8") as f:
        page = f.read()
    # figures: every <img> is a PNG with an SVG beside it
    imgs = re.findall(r'<img src="([^"]+)"', page)
    names = [os.path.splitext(i)[0] for i in imgs]
    for e in EXPECTED:
        if e not in names:
            fail(f"figure {e} not on the page (figures: {', '.join(names)})")
    for name in names:
        with open(os.path.join(out, name + ".png"), "rb") as f:
            if f.read(8) != b"\x89PNG\r\n\x1a\n":
                fail(f"{name}.png is not a PNG")
        root = ET.parse(os.path.join(out, name + ".svg")).getroot()
        if not root.tag.endswith("svg"):
            fail(f"{name}.svg is not an SVG")
        if f'href="{name}.svg"' not in page:
            fail(f"{name}.svg is not linked")
    # introspection: a figure, or the note that this navlab lacks the flag
    for agent, flag, prefix in (("dtqn", "--attention", "attention_"),
                                ("drqn", "--hidden", "hidden_")):
        if not any(n.startswith(prefix) for n in names) and \
                f"does not know <code>{flag}</code>" not in page:
            fail(f"neither a {prefix}* figure nor a note about {flag} for {agent}")
    # tables: every table has its CSV, and every CSV parses
    tables = page.count("<table>")
    csvs = re.findall(r'<p class="csv">data: <a href="([^"]+)"', page)
    if tables != len(csvs) or not tables:
        fail(f"{tables} tables but {len(csvs)} CSV links")
    for name in sorted(set(csvs)):
        with open(os.path.join(out, name), newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
        if len(rows) < 2:
            fail(f"{name}: no data rows")
        if any(len(r) != len(rows[0]) for r in rows):
            fail(f"{name}: rows of unequal length")
    import pandas as pd
    stats = pd.read_csv(os.path.join(out, "stats.csv"))
    want = {"a", "b", "measure", "n", "mean_diff", "ci_low", "ci_high", "effect", "p",
            "p_holm", "p_rank", "family", "smallest_p"}
    if not want <= set(stats.columns):
        fail(f"stats.csv lacks {want - set(stats.columns)}")
    if not ((stats["a"] == "dtqn") & (stats["b"] == "drqn")).any():
        fail("stats.csv has no dtqn vs drqn row")
    # three platforms: the smallest sign-flip p is 0.25, and the page says so
    if not (stats["smallest_p"] == 0.25).all() or 'class="warning"' not in page:
        fail("the design's smallest p (0.25) or the warning box is missing")
    summ = pd.read_csv(os.path.join(out, "summary.csv"))
    if list(summ["group"]) != ["dtqn", "drqn"] or list(summ["complete"]) != [3, 3]:
        fail(f"summary.csv: {summ.to_dict('records')}")
    # links into measures.html resolve
    with open(os.path.join(out, "measures.html"), encoding="utf-8") as f:
        ids = set(re.findall(r'id="([^"]+)"', f.read()))
    for anchor in set(re.findall(r'href="measures\.html#([^"]+)"', page)):
        if anchor not in ids:
            fail(f"measures.html has no anchor #{anchor}")
    with open(os.path.join(out, "summary.md"), encoding="utf-8") as f:
        if "| group |" not in f.read():
            fail("summary.md has no summary table")
    # determinism: the same run gives the same bytes
    first = snapshot(out)
    run(cmd, env)
    second = snapshot(out)
    if first != second:
        diff = sorted(k for k in set(first) | set(second) if first.get(k) != second.get(k))
        fail("a second report differs in " + ", ".join(diff))
    print(f"report_e2e: OK: {len(names)} figures, {len(set(csvs))} tables, "
          f"{len(first)} files")


if __name__ == "__main__":
    main()
