"""The viewer over a tiny run's outputs, in a real headless Chromium (Debian's, driven by Playwright).

Set ELVIS_DOCS_SCREENSHOT=PATH to also save the screenshot (the README's picture comes from here).
"""

from __future__ import annotations

import os
import shutil
import time

import cv2
import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _wait(cond, timeout=30.0, what="condition"):
    t = time.time()
    while time.time() - t < timeout:
        if cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def viewer(cartpole_run):
    from viewer.app import Viewer

    v = Viewer(cartpole_run, port=0)
    yield v
    v.close()


def test_viewer_reports_a_missing_run_and_keeps_serving(tmp_path):
    from viewer.app import Viewer

    v = Viewer(tmp_path / "missing", port=0)
    try:
        assert "does not exist" in v.status.content
        (tmp_path / "missing").mkdir()
        (tmp_path / "missing" / "config.json").write_text("{not json")
        v.reload()
        assert "unreadable" in v.status.content
    finally:
        v.close()


def test_viewer_scene_modes_and_corrupt_rollout(viewer, cartpole_run, tmp_path):
    assert len(viewer.geom_handles) >= 4  # cartpole: floor, rails, cart, pole, ...
    assert sorted(viewer.mode_handles) == [-1, 0, 1, 2]  # tiny preset: 3 modes, one path each, the halo
    before = {k: np.array(h.position) for k, h in viewer.geom_handles.items()}
    viewer.show_step(20)
    after = {k: np.array(h.position) for k, h in viewer.geom_handles.items()}
    assert any(not np.allclose(before[k], after[k]) for k in before)
    # A corrupt rollout is reported; the previous episode stays usable.
    bad = cartpole_run / "rollouts" / "eval_999999999.npz"
    bad.write_bytes(b"not an npz")
    try:
        viewer.reload()
        viewer.episode.value = bad.stem
        viewer._load_episode()
        assert "not a readable rollout" in viewer.status.content and viewer.rollout is None
        # One holding Python objects: named as such, with no hint to load it unsafely.
        np.savez(bad, qpos=np.array([object()], dtype=object))
        viewer._load_episode()
        assert "holds Python objects" in viewer.status.content and "unsafe" not in viewer.status.content
    finally:
        bad.unlink()
    viewer.reload()
    assert viewer.rollout is not None and viewer.episode.value != bad.stem


def test_viewer_opens_on_the_newest_episode_and_its_curves_have_points(cartpole_run, tmp_path):
    from elvis_mjx.outputs import read_metrics
    from viewer.app import Viewer

    run = tmp_path / "run"
    shutil.copytree(cartpole_run, run)
    newest = sorted((run / "rollouts").glob("eval_*.npz"))[-1]
    shutil.copyfile(newest, run / "rollouts" / "eval_000000001.npz")  # an older episode beside it
    v = Viewer(run, port=0)
    try:
        assert len(v.episode.options) >= 2 and v.episode.value == newest.stem
        v.refresh_curves()
        rows = read_metrics(run / "metrics.jsonl")
        for key, chart in v.curves.items():
            x, y = (np.asarray(a, float) for a in chart.data)
            want = [r["step"] for r in rows if key in r and r.get("train/episodes", 1) > 0]
            assert sorted(set(x)) == want and np.all(np.isfinite(y)), key  # no NaN gap reaches uPlot
            assert chart.scales["x"]["time"] is False  # agent steps, not 1970 clock times
        # A new eval arrives while the newest is shown: the picker follows it.
        shutil.copyfile(newest, run / "rollouts" / "eval_000000300.npz")
        v.reload()
        assert v.episode.value == "eval_000000300"
    finally:
        v.close()


def test_viewer_reports_a_bad_asset_folder_once(cartpole_run, tmp_path, monkeypatch, capsys):
    from viewer.app import Viewer

    monkeypatch.setenv("ELVIS_ASSETS", str(tmp_path / "nonexistent"))
    v = Viewer(cartpole_run, port=0)
    try:
        for _ in range(3):
            v.reload()
    finally:
        v.close()
    printed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("viewer:")]
    assert len(printed) == 1 and "cannot build the scene" in printed[0], printed


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it)")
def test_viewer_in_headless_chromium(viewer, tmp_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--enable-unsafe-swiftshader"]
        )
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(viewer.url)
        _wait(lambda: len(viewer.server.get_clients()) > 0, what="the browser's websocket")
        page.wait_for_selector("canvas", timeout=30_000)
        # Geom and mode nodes exist in the scene the client received.
        assert any(name.startswith("/geoms/") for name in viewer.server.scene._handle_from_node_name)
        assert sum(name.startswith("/modes/mode_") for name in viewer.server.scene._handle_from_node_name) == 3
        # Move the timeline from the page: focus the step slider, press End.
        before = {k: np.array(h.position) for k, h in viewer.geom_handles.items()}
        step0 = viewer.step
        slider = page.get_by_role("slider").first
        slider.focus()
        slider.press("End")
        _wait(lambda: viewer.step != step0, what="the slider to move the timeline")
        # show_step sets the step first, then poses the geoms: wait for the poses, not the step.
        moved = lambda: any(not np.allclose(before[k], np.array(h.position)) for k, h in viewer.geom_handles.items())
        _wait(moved, what="the geoms to take the new step's poses")
        time.sleep(1.5)  # let the client draw the new poses
        shot = tmp_path / "viewer.png"
        page.screenshot(path=str(shot))
        # The newest episode is the one the page shows, and the returns chart has drawn its lines:
        # the red (eval) and blue (train) strokes are on uPlot's canvas.
        newest = sorted((viewer.run_dir / "rollouts").glob("eval_*.npz"))[-1].stem
        assert page.get_by_text(newest).count() >= 1 or newest in page.content()
        charts = []
        for i in range(2):  # eval (red), then training (blue): each chart's canvas holds its points
            canvas = page.locator(".uplot canvas").nth(i)
            canvas.scroll_into_view_if_needed()
            charts.append(tmp_path / f"chart{i}.png")
            canvas.screenshot(path=str(charts[-1]))
        browser.close()
    for path, channel in zip(charts, (2, 0), strict=True):  # BGR: red is channel 2, blue 0
        px = cv2.imread(str(path)).astype(int)
        others = [c for c in range(3) if c != channel]
        drawn = (px[..., channel] > 150) & (px[..., others[0]] < 100) & (px[..., others[1]] < 100)
        assert drawn.sum() > 20, (path.name, drawn.sum())
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (800, 1280)
    # Not blank: many distinct colours and real contrast.
    assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    if os.environ.get("ELVIS_DOCS_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["ELVIS_DOCS_SCREENSHOT"])
