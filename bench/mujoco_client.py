#!/usr/bin/env python3
"""The MuJoCo demo's loop rate with one headless Chromium tab on the page (timing only).

    python bench/mujoco_client.py                          # no compared arm
    python bench/mujoco_client.py --compare conventional

Starts the demo in the MuJoCo world (render vision, light scene), opens the page in Debian's
Chromium (the browser test's launch recipe), waits for it to register as a client, then
prints the control loop's rate, work per tick and pace every 5 s, four times.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]


def main() -> int:
    from playwright.sync_api import sync_playwright
    from test_browser import CHROMIUM, LAUNCH_ARGS

    from avs_viz.config import RunConfig
    from avs_viz.viz.app import DemoApp

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--compare", default=None, help="a mode for the compared arm (default: none)")
    args = ap.parse_args()
    run = RunConfig().with_(vision="render", world="mujoco")
    with contextlib.redirect_stdout(io.StringIO()):
        app = DemoApp(run, host="127.0.0.1", port=0, light=True, compare=args.compare).start()
    try:
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                tempfile.mkdtemp(), executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS
            )
            page = ctx.pages[0] if ctx.pages else ctx.new_page()
            page.goto(f"http://127.0.0.1:{app.port}")
            page.wait_for_selector("canvas", timeout=60_000)
            t0 = time.time()
            while app.stats().get("clients", 0) < 1 and time.time() - t0 < 30:
                time.sleep(0.5)
            for _ in range(4):
                time.sleep(5)
                st = app.stats()
                print(
                    f"clients {st.get('clients')} loop {st['rate_hz']:.1f} Hz, {st['mean_tick_ms']:.1f} ms a tick, "
                    f"pace {st.get('pace', 0.0):.2f}x real time",
                    flush=True,
                )
            ctx.close()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
