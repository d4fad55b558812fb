"""A screenshot of the viewer on a run folder, from headless Chromium (the README's picture).

    python bench/viewer_shot.py RUN_DIR OUT.png [--step 120] [--episode eval_000014400]

Serves the viewer on 127.0.0.1 (a free port), opens it in Chromium at 1280x800, moves the timeline to
`--step` of the newest episode (or `--episode`), waits for the scene to draw and saves the page.
Needs Debian's chromium (`.ci/run` installs it) and playwright (the test extras).
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=pathlib.Path)
    p.add_argument("out", type=pathlib.Path)
    p.add_argument("--step", type=int, default=0, help="episode step shown (default 0)")
    p.add_argument("--episode", default="", help="rollout name (default: the newest)")
    args = p.parse_args(argv)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print(
            "error: chromium is not installed; on Debian/Ubuntu: sudo apt-get install chromium (as .ci/run does)",
            file=sys.stderr,
        )
        return 2
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("error: playwright is not installed; pip install -e '.[test]' (scripts/setup.sh does)", file=sys.stderr)
        return 2

    from viewer.app import Viewer  # after the checks: it loads viser and MuJoCo

    v = Viewer(args.run_dir, port=0)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=chromium, headless=True, args=["--no-sandbox", "--enable-unsafe-swiftshader"]
            )
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(v.url)
            page.wait_for_selector("canvas", timeout=60_000)
            t = time.time()
            while not v.views and time.time() - t < 30:  # the page's own view (viewer.app.View)
                time.sleep(0.1)
            view = next(iter(v.views.values()))
            if args.episode:
                view.episode.value = args.episode
                view.load_episode()
            step = min(args.step, int(view.slider.max))
            view.slider.value = step
            view.show_step(step)
            time.sleep(4.0)  # the scene, images and charts arrive over the websocket, then draw
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        v.close()
    print(f"wrote {args.out} ({view.episode_name}, step {view.step})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
