"""A PNG of a report page as headless Chromium draws it (docs/report.png is the demo's report):

    drs-smoother demo --out demo_out && python scripts/screenshot_report.py demo_out/report.html docs/report.png
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("page", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--size", default="1280,2600", help="window WIDTH,HEIGHT in pixels (default 1280,2600)")
    args = ap.parse_args()
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        sys.exit("screenshot_report: chromium not found (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([exe, *FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=15000",
                        f"--window-size={args.size}", f"--screenshot={args.png.resolve()}",
                        args.page.resolve().as_uri()], check=True, capture_output=True, timeout=120)
    print(f"{args.page} -> {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
