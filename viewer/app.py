"""The viser app: one run directory, its eval rollouts, the planner's modes, images and curves.

    v = Viewer("runs/default", host="127.0.0.1", port=8080)   # starts serving at once

Layout of the page:
  scene      the task's geoms posed from the rollout's qpos (sand_spray: the heightmap as a surface
             and the nozzle); per planner mode, a path: the mode's mean action sequence replayed in
             the simulator from the current state (colour per mode, width by score rank, the chosen
             mode thickest, on a white halo); optionally the planner's top samples as thin grey paths.
  Run        status (errors with missing or corrupt files appear here and in the terminal), the
             episode picker (one per eval), reload, and export of the episode as a .viser recording.
  Timeline   step slider, play/pause, playback speed.
  Planner    one labelled bar per mode in its path's colour (score, normalised over the modes; the
             chosen mode starred), the action.
  Images     the 64x64 observation beside the world model's reconstruction; the decoded imagined
             frames of the chosen mode's plan.
  Curves     eval return and training episode return vs agent steps (two uplot charts), re-read from
             metrics.jsonl every 2 s when it changed: reading the file never blocks train.py.
The viewer only reads files; a broken file is reported and the server keeps running.
"""

from __future__ import annotations

import json
import pathlib
import shutil
import socket
import threading
import time
import traceback

import numpy as np
import viser

from elvis_mjx.rollout import read as read_rollout
from viewer import scene as S

MODE_COLOURS = [
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (250, 190, 212),
]


def free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Viewer:
    def __init__(self, run_dir: str | pathlib.Path, host: str = "127.0.0.1", port: int = 8080):
        self.run_dir = pathlib.Path(run_dir)
        self.port = port or free_port(host)
        self.url = f"http://{host}:{self.port}"
        self.server = viser.ViserServer(host=host, port=self.port, verbose=False)
        self.lock = threading.RLock()
        self.task = None
        self.kin: S.Kinematics | None = None
        self.geoms: list[S.GeomMesh] = []
        self.geom_handles: dict[int, object] = {}
        self.mode_handles: dict[int, object] = {}
        self.sample_handles: list = []
        self.rollout: dict | None = None
        self.step = 0
        self._stop = threading.Event()
        self._metrics_mtime = 0.0
        self._last_report = None
        self._build_gui()
        self.reload()
        self._threads = [
            threading.Thread(target=self._play_loop, daemon=True),
            threading.Thread(target=self._poll_loop, daemon=True),
        ]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self):
        gui = self.server.gui
        with gui.add_folder("Run"):
            self.status = gui.add_markdown(f"**run** `{self.run_dir}`")
            self.episode = gui.add_dropdown("Episode", options=("(none)",), initial_value="(none)")
            self.reload_button = gui.add_button("Reload run")
            self.export_button = gui.add_button("Export episode (.viser)")
        with gui.add_folder("Timeline"):
            self.slider = gui.add_slider("Step", min=0, max=1, step=1, initial_value=0)
            self.playing = gui.add_checkbox("Play", initial_value=False)
            self.speed = gui.add_slider("Steps / s", min=1, max=60, step=1, initial_value=10)
        with gui.add_folder("Planner"):
            self.show_modes = gui.add_checkbox("Show modes", initial_value=True)
            self.show_samples = gui.add_checkbox("Show top samples", initial_value=False)
            self.plan_text = gui.add_markdown("")
            # One labelled bar per mode, in the mode's path colour.
            self.bar_labels, self.bars = [], []
            for c in MODE_COLOURS:
                self.bar_labels.append(gui.add_markdown("", visible=False))
                self.bars.append(gui.add_progress_bar(0.0, visible=False, color=c))
        with gui.add_folder("Images"):
            blank = np.zeros((64, 128, 3), np.uint8)
            self.obs_image = gui.add_image(blank, label="observation | reconstruction")
            self.imag_image = gui.add_image(np.zeros((64, 64, 3), np.uint8), label="imagined (chosen mode)")
        with gui.add_folder("Curves"):
            # One chart per series, each over its own steps: eval and training rows come at different
            # steps, and a shared x axis would need gaps, which reach uPlot as NaN and blank the chart.
            self.curves = {
                key: gui.add_uplot(
                    data=(np.zeros(2), np.zeros(2)),
                    series=(
                        {"label": "agent steps"},
                        {"label": label, "stroke": colour, "width": 2, "points": {"show": True, "fill": colour}},
                    ),
                    scales={"x": {"time": False}},  # agent steps, not a clock
                    title=label,
                    aspect=2.0,
                )
                for key, label, colour in (
                    ("eval/return_mean", "eval return", "red"),
                    ("train/episode_return", "train episode return", "blue"),
                )
            }

        self.episode.on_update(lambda _: self._load_episode())
        self.reload_button.on_click(lambda _: self.reload())
        self.export_button.on_click(lambda _: self.export())
        self.slider.on_update(lambda _: self.show_step(int(self.slider.value)))
        self.show_modes.on_update(lambda _: self.show_step(self.step))
        self.show_samples.on_update(lambda _: self.show_step(self.step))

    def _report(self, message: str):
        """An error, in the page and (once per distinct message: polling retries) in the terminal."""
        if message != self._last_report:
            print(f"viewer: {message}", flush=True)
            self._last_report = message
        self.status.content = f"**run** `{self.run_dir}`\n\n**error:** {message}"

    # ------------------------------------------------------------------ loading
    def reload(self):
        """(Re)reads config.json and the list of rollouts; errors go to the page and terminal."""
        with self.lock:
            cfg_path = self.run_dir / "config.json"
            if not self.run_dir.is_dir():
                return self._report(f"run directory {self.run_dir} does not exist")
            try:
                cfg = json.loads(cfg_path.read_text())
                task_name = cfg["task"]
            except (OSError, ValueError, KeyError) as err:
                return self._report(f"{cfg_path} is missing or unreadable ({type(err).__name__}: {err})")
            if self.task is None or self.task.task_name != task_name:
                try:
                    self._build_scene(task_name, cfg)
                except Exception as err:  # noqa: BLE001 - report anything, keep serving
                    return self._report(f"cannot build the scene for {task_name!r}: {err}")
            files = sorted((self.run_dir / "rollouts").glob("eval_*.npz"))
            names = tuple(p.stem for p in files) or ("(none)",)
            # Stay on the episode picked, unless it was the newest (or none): then follow the newest.
            # (Setting options resets the dropdown's value, so the choice is read first.)
            shown, old = self.episode.value, tuple(self.episode.options)
            follow = shown not in names or shown == old[-1]
            self.episode.options = names
            self.episode.value = names[-1] if follow else shown
            self.status.content = f"**run** `{self.run_dir}` · task `{task_name}` · {len(files)} eval rollouts"
            self._load_episode()

    def _build_scene(self, task_name: str, cfg: dict):
        import tasks

        self.task = tasks.make(task_name, action_repeat=cfg.get("env", {}).get("action_repeat", 2))
        # A task on a MuJoCo model is posed by its kinematics; one without (sand_spray) is drawn from
        # what its rollout extras carry (a heightmap and the nozzle's position).
        model = getattr(self.task, "mj_model", None)
        if model is None:
            self.kin, self.geoms = None, []
        else:
            self.kin = S.Kinematics(model, self.task.action_repeat * self.task.n_sub_steps)
            self.geoms = S.geom_meshes(model)
        # Look at the tracked body from the front-left, as the DMC cameras roughly do.
        centre = np.zeros(3) if model is None else self.kin.poses(model.qpos0)[0].mean(0)
        self.server.initial_camera.look_at = tuple(centre)
        self.server.initial_camera.position = tuple(centre + np.array([0.6, -2.5, 1.2]))
        for h in self.geom_handles.values():
            h.remove()
        self.geom_handles = {}
        for gm in self.geoms:
            self.geom_handles[gm.geom] = self.server.scene.add_mesh_simple(
                f"/geoms/{gm.name}",
                gm.vertices,
                gm.faces,
                color=gm.rgb,
                opacity=gm.opacity if gm.opacity < 1 else None,
            )
        if model is None:
            c = self.task.config
            self.nozzle = self.server.scene.add_icosphere("/geoms/nozzle", radius=0.03, color=(40, 40, 40))
            self.geom_handles[-1] = self.nozzle
            self.server.scene.add_grid("/panel_outline", width=c.panel_size, height=c.panel_size, cell_size=0.125)

    def _load_episode(self):
        with self.lock:
            name = self.episode.value
            path = self.run_dir / "rollouts" / f"{name}.npz"
            if name == "(none)":
                self.rollout = None
                return
            try:
                ro = read_rollout(path)
                for key in ("qpos", "obs", "recon"):
                    if key not in ro:
                        raise KeyError(f"no '{key}' array")
            except Exception as err:  # noqa: BLE001 - a half-written or foreign file
                self.rollout = None
                why = str(err).splitlines()[0] if str(err) else type(err).__name__
                if "pickle" in why.lower():  # numpy's text suggests loading it unsafely: never
                    why = "it holds Python objects, which a rollout never does"
                return self._report(f"rollout {path} is not a readable rollout file ({why})")
            self.rollout = ro
            n = ro["qpos"].shape[0]
            self.slider.max = max(n - 1, 1)
            self.slider.value = min(int(self.slider.value), n - 1)
            self.show_step(int(self.slider.value))

    # ------------------------------------------------------------------ drawing
    def show_step(self, t: int):
        with self.lock:
            ro = self.rollout
            if ro is None:
                return
            t = int(np.clip(t, 0, ro["qpos"].shape[0] - 1))
            self.step = t
            try:
                self._draw_bodies(ro, t)
                self._draw_modes(ro, t)
                self._draw_images(ro, t)
            except Exception as err:  # noqa: BLE001
                self._report(f"cannot draw step {t}: {err}\n{traceback.format_exc(limit=2)}")

    def _draw_bodies(self, ro, t):
        if self.kin is not None:
            pos, quat = self.kin.poses(ro["qpos"][t])
            for gm in self.geoms:
                h = self.geom_handles[gm.geom]
                h.position, h.wxyz = pos[gm.geom], quat[gm.geom]
        elif "height" in ro:
            c = self.task.config
            verts, faces = S.heightmap_mesh(ro["height"][t], c.panel_size, z_scale=5.0)
            self.geom_handles[-2] = self.server.scene.add_mesh_simple(
                "/geoms/heightmap", verts, faces, color=(194, 160, 110), flat_shading=False
            )
            self.nozzle.position = (float(ro["qpos"][t][0]), float(ro["qpos"][t][1]), 0.3)

    def _path(self, ro, t, actions) -> np.ndarray:
        if self.kin is not None:
            return self.kin.replay(ro["qpos"][t], ro["qvel"][t], actions)
        xy = S.spray_replay(self.task, ro["qpos"][t], ro["qvel"][t], actions)
        return np.concatenate([xy, np.full((xy.shape[0], 1), 0.3)], 1)

    def _draw_modes(self, ro, t):
        for h in list(self.mode_handles.values()) + self.sample_handles:
            h.remove()
        self.mode_handles, self.sample_handles = {}, []
        if "mean" not in ro:
            self.plan_text.content = "no planner in this run (actor only)"
            for b in self.bars + self.bar_labels:
                b.visible = False
            return
        means, scores, best = ro["mean"][t], ro["mode_scores"][t], int(ro["best_mode"][t])
        m = means.shape[0]
        rank = np.argsort(np.argsort(-scores))  # 0 = best score
        lo, hi = float(scores.min()), float(scores.max())
        for i in range(m):
            if not self.show_modes.value:
                break
            # Lifted above the tracked body (one step per mode) so the paths are not hidden inside it.
            pts = self._path(ro, t, means[i]) + np.array([0.0, 0.0, 0.25 + 0.08 * i])
            chosen = i == best
            colour = MODE_COLOURS[i % len(MODE_COLOURS)]
            width = 10.0 if chosen else 3.0 + 4.0 * (1 - rank[i] / max(m - 1, 1))
            if chosen:  # a white halo under the chosen mode's own colour, as its bar is marked
                self.mode_handles[-1] = self.server.scene.add_spline_catmull_rom(
                    "/modes/chosen_halo", pts, color=(255, 255, 255), thickness=width + 6.0, thickness_units="screen"
                )
            self.mode_handles[i] = self.server.scene.add_spline_catmull_rom(
                f"/modes/mode_{i}", pts, color=colour, thickness=width, thickness_units="screen"
            )
        if self.show_samples.value and "top_samples" in ro:
            lift = np.array([0.0, 0.0, 0.25 + 0.08 * int(ro["best_mode"][t])])  # at the chosen mode's height
            for j, seq in enumerate(ro["top_samples"][t]):
                pts = self._path(ro, t, seq) + lift
                self.sample_handles.append(
                    self.server.scene.add_spline_catmull_rom(
                        f"/samples/s{j}", pts, color=(200, 200, 200), thickness=2.0, thickness_units="screen"
                    )
                )
        for i, (label, bar) in enumerate(zip(self.bar_labels, self.bars, strict=True)):
            label.visible = bar.visible = i < m
            if i < m:
                bar.value = 100.0 * (scores[i] - lo) / (hi - lo) if hi > lo else 100.0
                label.content = f"{'**★ ' if i == best else ''}mode {i}: {scores[i]:.4g}{'**' if i == best else ''}"
        lines = [f"step {t}: chosen mode **{best}** (★; bars: score relative to the modes' range)"]
        lines.append(f"action {np.array2string(ro['action'][t], precision=2)}")
        self.plan_text.content = "  \n".join(lines)

    def _draw_images(self, ro, t):
        pair = np.concatenate([ro["obs"][t], ro["recon"][t]], 1)
        self.obs_image.image = np.repeat(np.repeat(pair, 3, 0), 3, 1)
        if "imagined" in ro:
            frames = ro["imagined"][t][:8]
            self.imag_image.image = np.concatenate(list(frames), 1)

    # ------------------------------------------------------------------ curves, playback
    def refresh_curves(self):
        path = self.run_dir / "metrics.jsonl"
        try:
            mtime = path.stat().st_mtime
        except OSError:
            return
        if mtime == self._metrics_mtime:
            return
        self._metrics_mtime = mtime
        from elvis_mjx.outputs import read_metrics

        rows = read_metrics(path)
        for key, chart in self.curves.items():
            # Training returns only from chunks in which an episode ended.
            pts = sorted({r["step"]: r[key] for r in rows if key in r and r.get("train/episodes", 1) > 0}.items())
            if pts:
                x, y = np.asarray(pts, float).T
                if x.size == 1:  # uPlot needs two points for a range: draw the one twice
                    x, y = np.repeat(x, 2), np.repeat(y, 2)
                chart.data = (x, y)

    def _poll_loop(self):
        while not self._stop.wait(2.0):
            try:
                self.refresh_curves()
                known = set(self.episode.options)
                files = {p.stem for p in (self.run_dir / "rollouts").glob("eval_*.npz")}
                if files - known:
                    self.reload()
            except Exception as err:  # noqa: BLE001
                self._report(f"polling failed: {err}")

    def _play_loop(self):
        while not self._stop.is_set():
            time.sleep(1.0 / max(float(self.speed.value), 1.0))
            if self.playing.value and self.rollout is not None:
                n = self.rollout["qpos"].shape[0]
                self.slider.value = (int(self.slider.value) + 1) % n

    # ------------------------------------------------------------------ export
    def export(self) -> pathlib.Path | None:
        """Writes the episode as RUN_DIR/exports/NAME.viser plus viser's single-file client.

        Open it offline with: cd RUN_DIR/exports && python -m http.server, then
        http://localhost:8000/viewer.html?playbackPath=NAME.viser
        """
        with self.lock:
            if self.rollout is None:
                self._report("nothing to export: no episode loaded")
                return None
            out = self.run_dir / "exports"
            out.mkdir(exist_ok=True)
            ser = self.server.get_scene_serializer()
            n = self.rollout["qpos"].shape[0]
            for t in range(n):
                self.show_step(t)
                ser.insert_sleep(0.1)
            path = out / f"{self.episode.value}.viser"
            path.write_bytes(ser.serialize())
            client = pathlib.Path(viser.__file__).parent / "client" / "build" / "index.html"
            if client.exists():
                shutil.copyfile(client, out / "viewer.html")
            self.status.content = f"exported `{path}` (open exports/viewer.html?playbackPath={path.name} over http)"
            print(f"viewer: exported {path}", flush=True)
            return path

    def close(self):
        self._stop.set()
        self.server.stop()
