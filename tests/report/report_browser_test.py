#!/usr/bin/python3
"""Renders the report of report_e2e (WORK/run/report/index.html) in headless
Chromium: every image must load and the page must raise no error (its
inline script writes both into #report-check, read from the dumped DOM), and
a screenshot must show a rendered page. Fails when Chromium is missing.

    /usr/bin/python3 tests/report/report_browser_test.py --work build/report_e2e
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile


def fail(msg):
    print(f"report_browser: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", required=True)
    ap.add_argument("--chromium", default=None)
    args = ap.parse_args()
    chromium = args.chromium or shutil.which("chromium") or shutil.which("chromium-browser")
    if not chromium or not os.path.exists(chromium):
        fail("chromium not found (apt-get install chromium; scripts/dev.sh test installs it)")
    page = os.path.abspath(os.path.join(args.work, "run", "report", "index.html"))
    if not os.path.exists(page):
        fail(f"{page} not found: report_e2e writes it")
    with open(page, encoding="utf-8") as f:
        images = len(re.findall(r"<img ", f.read()))
    with tempfile.TemporaryDirectory() as profile:
        base = [chromium, "--headless", "--no-sandbox", "--disable-gpu",
                "--no-first-run", f"--user-data-dir={profile}", "--virtual-time-budget=10000"]
        r = subprocess.run(base + ["--dump-dom", "file://" + page], capture_output=True,
                           text=True, timeout=300)
        if r.returncode != 0:
            fail(f"chromium --dump-dom exited {r.returncode}: {r.stderr[-2000:]}")
        m = re.search(r'<pre id="report-check">([^<]*)</pre>', r.stdout)
        if not m:
            fail("no #report-check in the dumped DOM")
        check = m.group(1)
        print(f"report_browser: {check}")
        m2 = re.fullmatch(r"images loaded: (\d+) of (\d+); errors: (\d+)", check)
        if not m2:
            fail(f"the page reports a problem: {check}")
        ok, total, errors = map(int, m2.groups())
        if total != images or ok != total or total == 0 or errors:
            fail(f"{ok} of {total} images loaded ({images} on the page), {errors} errors")
        shot = os.path.join(profile, "shot.png")
        r = subprocess.run(base + ["--hide-scrollbars", "--window-size=1280,2000",
                                   f"--screenshot={shot}", "file://" + page],
                           capture_output=True, text=True, timeout=300)
        if r.returncode != 0 or not os.path.exists(shot):
            fail(f"chromium --screenshot exited {r.returncode}: {r.stderr[-2000:]}")
        import matplotlib.image
        pixels = matplotlib.image.imread(shot)
        if pixels.shape[0] < 100 or pixels.std() < 0.01:
            fail(f"the screenshot is blank ({pixels.shape}, sd {pixels.std():.4f})")
        keep = os.path.join(args.work, "report_screenshot.png")
        shutil.copyfile(shot, keep)
    print(f"report_browser: OK: {total} images, screenshot {keep}")


if __name__ == "__main__":
    main()
