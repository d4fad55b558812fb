"""The viewer over a tiny run's outputs, in a real headless Chromium (Debian's, driven by Playwright).

Set ELVIS_DOCS_SCREENSHOT=PATH to also save the screenshot.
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


def _open(run):
    """A viewer and a view on the server's own GUI and scene (no browser needed)."""
    from viewer.app import Viewer

    app = Viewer(run, port=0)
    return app, app.add_view(app.server.gui, app.server.scene)


@pytest.fixture
def app(cartpole_run):
    from viewer.app import Viewer

    v = Viewer(cartpole_run, port=0)
    yield v
    v.close()


def test_viewer_reports_a_missing_run_and_keeps_serving(tmp_path):
    app, view = _open(tmp_path / "missing")
    try:
        assert "does not exist" in view.status.content
        (tmp_path / "missing").mkdir()
        (tmp_path / "missing" / "config.json").write_text("{not json")
        app.reload()
        assert "unreadable" in view.status.content
    finally:
        app.close()


def test_viewer_scene_modes_and_corrupt_rollout(cartpole_run):
    app, view = _open(cartpole_run)
    try:
        assert len(view.geom_handles) >= 4  # cartpole: floor, rails, cart, pole, ...
        assert sorted(view.mode_handles) == [-1, 0, 1, 2]  # tiny preset: 3 modes, one path each, the halo
        before = {k: np.array(h.position) for k, h in view.geom_handles.items()}
        view.show_step(20)
        after = {k: np.array(h.position) for k, h in view.geom_handles.items()}
        assert any(not np.allclose(before[k], after[k]) for k in before)
        # A corrupt rollout is reported; the previous episode stays usable.
        bad = cartpole_run / "rollouts" / "eval_999999999.npz"
        bad.write_bytes(b"not an npz")
        try:
            app.reload()
            view.episode.value = bad.stem
            view.load_episode()
            assert "not a readable rollout" in view.status.content and view.ro is None
            # One holding Python objects: named as such, with no hint to load it unsafely.
            time.sleep(0.01)  # a new modification time: the file is read again
            np.savez(bad, qpos=np.array([object()], dtype=object))
            view.load_episode()
            assert "holds Python objects" in view.status.content and "unsafe" not in view.status.content
        finally:
            bad.unlink()
        app.reload()
        assert view.ro is not None and view.episode.value != bad.stem
    finally:
        app.close()


def test_an_agent_without_reconstructions_shows_its_observations_alone(cartpole_run, tmp_path):
    """A rollout without "recon" and "imagined" (TD-MPC2 reports none: Agent.report) opens; the
    Images panel shows the observation alone and says why. Its video is the observations alone."""
    from elvis_mjx.io.outputs import write_video

    run = tmp_path / "run"
    shutil.copytree(cartpole_run, run)
    newest = sorted((run / "rollouts").glob("eval_*.npz"))[-1]
    with np.load(newest) as f:
        kept = {k: f[k] for k in f.files if k not in ("recon", "imagined")}
    np.savez_compressed(newest, **kept)
    app, view = _open(run)
    try:
        assert view.ro is not None and "recon" not in view.ro
        view.show_step(3)
        obs = kept["obs"][3]
        assert view.obs_image.image.shape == (3 * obs.shape[0], 3 * obs.shape[1], 3)
        assert "no reconstruction" in view.images_note.content
    finally:
        app.close()
    write_video(tmp_path / "obs.mp4", kept["obs"], None)
    cap = cv2.VideoCapture(str(tmp_path / "obs.mp4"))
    ok, frame = cap.read()
    assert ok and frame.shape[0] == frame.shape[1]  # one image wide, not obs | reconstruction


def test_viewer_opens_on_the_newest_episode_and_its_curves_have_points(cartpole_run, tmp_path):
    from elvis_mjx.io.outputs import read_metrics

    run = tmp_path / "run"
    shutil.copytree(cartpole_run, run)
    newest = sorted((run / "rollouts").glob("eval_*.npz"))[-1]
    shutil.copyfile(newest, run / "rollouts" / "eval_000000001.npz")  # an older episode beside it
    app, view = _open(run)
    try:
        assert len(view.episode.options) >= 2 and view.episode.value == newest.stem
        rows = read_metrics(run / "metrics.jsonl")
        for key, chart in view.curves.items():
            x, y = (np.asarray(a, float) for a in chart.data)
            want = [r["step"] for r in rows if key in r and r.get("train/episodes", 1) > 0]
            assert sorted(set(x)) == want and np.all(np.isfinite(y)), key  # no NaN gap reaches uPlot
            assert chart.scales["x"]["time"] is False  # agent steps, not 1970 clock times
        # A new eval arrives while the newest is shown: the picker follows it.
        shutil.copyfile(newest, run / "rollouts" / "eval_000000300.npz")
        app.reload()
        assert view.episode.value == "eval_000000300"
    finally:
        app.close()


def test_viewer_reports_a_bad_asset_folder_once(cartpole_run, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ELVIS_ASSETS", str(tmp_path / "nonexistent"))
    app, view = _open(cartpole_run)
    try:
        for _ in range(3):
            app.reload()
        assert "cannot build the scene" in view.status.content
    finally:
        app.close()
    printed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("viewer:")]
    assert len(printed) == 1 and "cannot build the scene" in printed[0], printed


def test_viewer_exports_an_episode_without_touching_the_views(cartpole_run):
    app, view = _open(cartpole_run)
    try:
        view.show_step(5)
        poses = {k: np.array(h.position) for k, h in view.geom_handles.items()}
        path = app.export(view.episode_name)
        assert path.exists() and path.stat().st_size > 1000
        assert view.step == 5 and all(np.allclose(poses[k], h.position) for k, h in view.geom_handles.items())
    finally:
        app.close()


def test_equal_mode_scores_give_equal_bars():
    from viewer.drawing import mode_bars

    # The three modes: 0.2328 each in their labels, apart by float noise (1e-5).
    noisy = mode_bars(np.array([0.23281, 0.232805, 0.2328], np.float32))
    assert noisy[0] == 100.0 and noisy.min() > 99.8, noisy  # was 100, ~50 and 0
    np.testing.assert_array_equal(mode_bars(np.full(3, 0.2328, np.float32)), [100.0, 100.0, 100.0])
    np.testing.assert_array_equal(mode_bars(np.zeros(2)), [100.0, 100.0])
    # A range wider than 5% of the largest |score|: the best full, the worst empty, between in proportion.
    np.testing.assert_allclose(mode_bars([1.0, 0.5, 0.75]), [100.0, 0.0, 50.0])
    # A narrower one spans 5% of it: 0.2 short of the best in a span of 0.5 is 60% of a bar.
    np.testing.assert_allclose(mode_bars([10.0, 9.8]), [100.0, 60.0])
    np.testing.assert_allclose(mode_bars([-9.8, -10.0]), [100.0, 60.0])
    # The planner's -inf for a non-finite plan: an empty bar, the others as without it.
    np.testing.assert_allclose(mode_bars([1.0, -np.inf, 0.0]), [100.0, 0.0, 0.0])
    np.testing.assert_array_equal(mode_bars([-np.inf, np.nan]), [0.0, 0.0])


def test_the_planner_panel_draws_equal_scores_as_equal_bars(cartpole_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(cartpole_run, run)
    newest = sorted((run / "rollouts").glob("eval_*.npz"))[-1]
    with np.load(newest) as f:
        kept = {k: f[k] for k in f.files}
    kept["mode_scores"][3] = [0.23281, 0.232805, 0.2328]  # the tiny preset's 3 modes
    kept["best_mode"][3] = 0
    np.savez_compressed(newest, **kept)
    app, view = _open(run)
    try:
        view.show_step(3)
        values = [bar.value for bar in view.bars[:3]]
        assert values[0] == 100.0 and min(values) > 99.8, values
        widths = [view.mode_handles[i].thickness for i in (1, 2)]  # mode 0 is the chosen (best) one
        assert widths[0] == pytest.approx(widths[1], rel=1e-3), widths
    finally:
        app.close()


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it)")
def test_viewer_in_headless_chromium_with_two_tabs_of_their_own(app, tmp_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--enable-unsafe-swiftshader"]
        )
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(app.url)
        _wait(lambda: len(app.views) == 1, what="the first tab's view")
        page.wait_for_selector("canvas", timeout=30_000)
        other = browser.new_page(viewport={"width": 1280, "height": 800})
        other.goto(app.url)
        _wait(lambda: len(app.views) == 2, what="the second tab's view")
        first, second = list(app.views.values())
        # Each tab has its own geom and mode nodes (client-scoped), on its own newest episode (a view
        # joins app.views as its tab connects and loads the episode right after: wait for it).
        newest = sorted((app.run_dir / "rollouts").glob("eval_*.npz"))[-1].stem
        _wait(lambda: first.episode_name == second.episode_name == newest, what="both tabs' newest episode")
        assert len(first.geom_handles) >= 4 and len([k for k in first.mode_handles if k >= 0]) == 3
        # Move the first tab's timeline from its page: focus the step slider, press End.
        before = {k: np.array(h.position) for k, h in first.geom_handles.items()}
        step0 = first.step
        slider = page.get_by_role("slider").first
        slider.focus()
        slider.press("End")
        _wait(lambda: first.step != step0, what="the slider to move the first tab's timeline")
        # show_step sets the step first, then poses the geoms: wait for the poses, not the step.
        moved = lambda: any(not np.allclose(before[k], np.array(h.position)) for k, h in first.geom_handles.items())
        _wait(moved, what="the geoms to take the new step's poses")
        assert second.step == step0 and int(second.slider.value) == step0  # the other tab stays put
        time.sleep(1.5)  # let the client draw the new poses
        shot = tmp_path / "viewer.png"
        page.screenshot(path=str(shot))
        # The newest episode is the one the page shows, and the returns chart has drawn its lines:
        # the red (eval) and blue (train) strokes are on uPlot's canvas.
        assert page.get_by_text(newest).count() >= 1 or newest in page.content()
        charts = []
        for i in range(2):  # eval (red), then training (blue): each chart's canvas holds its points
            canvas = page.locator(".uplot canvas").nth(i)
            canvas.scroll_into_view_if_needed()
            charts.append(tmp_path / f"chart{i}.png")
            canvas.screenshot(path=str(charts[-1]))
        other.close()
        _wait(lambda: len(app.views) == 1, what="the closed tab's view to go")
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
