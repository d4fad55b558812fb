"""The viser app: one run directory, its eval rollouts, the planner's modes, images and curves.

    v = Viewer("runs/default", host="127.0.0.1", port=8080)   # starts serving at once

Every browser tab gets its own `View` (its GUI and scene are the client's own, viser's
`client.gui` / `client.scene`): its episode, step, playback and planner toggles are its own, so two
tabs never move each other's timeline. What all views share is read once: the task and its meshes,
the rollout files, the curves. `Viewer.add_view(server.gui, server.scene)` makes a view that no
browser owns (scripts, tests).

Layout of a view:
  scene      the task's geoms posed from the rollout's qpos (sand_spray: the heightmap as a surface
             and the nozzle); per planner mode, a path: the mode's mean action sequence replayed in
             the simulator from the current state (colour per mode, width by its score's bar, the
             chosen mode thickest, on a white halo); optionally the planner's top samples as thin grey
             paths.
  Run        status (errors with missing or corrupt files appear here and in the terminal), the
             episode picker (one per eval), reload, and export of the episode as a .viser recording.
  Timeline   step slider, play/pause, playback speed.
  Planner    one labelled bar per mode in its path's colour (its score's shortfall from the best
             over the modes' range, equal scores equal bars: scene.mode_bars; the chosen mode
             starred), the action.
  Images     the 64x64 observation beside the world model's reconstruction; the decoded imagined
             frames of the chosen mode's plan (what the agent reports: TD-MPC2 has no decoder, so its
             observation stands alone, and the panel says so).
  Curves     eval return and training episode return vs agent steps (two uplot charts), re-read from
             metrics.jsonl every 2 s when it changed: reading the file never blocks train.py.
The viewer only reads files; a broken file is reported and the server keeps running.
"""

from __future__ import annotations

import itertools
import json
import pathlib
import shutil
import socket
import threading
import time
import traceback
from typing import TYPE_CHECKING

import numpy as np
import viser

from elvis_mjx.io.rollout import folder as rollout_folder
from elvis_mjx.io.rollout import read as read_rollout
from viewer import drawing

if TYPE_CHECKING:
    import tasks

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
CURVES = (("eval/return_mean", "eval return", "red"), ("train/episode_return", "train episode return", "blue"))
NONE = "(none)"


def free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Viewer:
    """The server and what every view shares: the run's task, meshes, rollouts and curves."""

    def __init__(self, run_dir: str | pathlib.Path, host: str = "127.0.0.1", port: int = 8080, seed_index: int = 0):
        self.run_dir = pathlib.Path(run_dir)
        self.seed_index = seed_index  # which run of a multi-seed run (--seeds) the episodes are of
        self.rollout_dir = self.run_dir / "rollouts"
        self.port = port or free_port(host)
        self.url = f"http://{host}:{self.port}"
        self.server = viser.ViserServer(host=host, port=self.port, verbose=False)
        self.lock = threading.RLock()
        self.task: tasks.Task | None = None
        self.task_name: str | None = None
        self.kin: drawing.Kinematics | None = None
        self.geoms: list[drawing.GeomMesh] = []
        self.episodes: tuple[str, ...] = (NONE,)
        self.error: str | None = None  # what stops the run from being shown (missing or unreadable files)
        self.curve_data: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.views: dict[int, View] = {}  # by viser client id; views no browser owns by -1, -2, ...
        self._own_keys = itertools.count(-1, -1)
        self._rollouts: dict[str, tuple[float, dict | str]] = {}  # name -> (mtime, rollout or error)
        self._stop = threading.Event()
        self._metrics_mtime = 0.0
        self._last_report: str | None = None
        self.reload()
        self.refresh_curves()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._threads = [
            threading.Thread(target=self._play_loop, daemon=True),
            threading.Thread(target=self._poll_loop, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _connect(self, client):
        self.add_view(client.gui, client.scene, client.client_id)

    def _disconnect(self, client) -> None:
        self.views.pop(client.client_id, None)

    def add_view(self, gui, scene, key: int | None = None) -> View:
        """A view on these GUI and scene APIs: a client's own (key: its id), or the server's, which
        every tab shows too (for scripts and tests)."""
        with self.lock:
            view = View(self, gui, scene)
            self.views[next(self._own_keys) if key is None else key] = view
            view.sync()
            return view

    def report(self, message: str):
        """An error, printed once per distinct message (polling retries it) to the terminal."""
        if message != self._last_report:
            print(f"viewer: {message}", flush=True)
            self._last_report = message

    # ------------------------------------------------------------------ loading (shared)
    def reload(self):
        """(Re)reads config.json and the list of rollouts; errors go to the pages and the terminal."""
        with self.lock:
            self.error = None
            cfg_path = self.run_dir / "config.json"
            if not self.run_dir.is_dir():
                self.error = f"run directory {self.run_dir} does not exist"
            else:
                try:
                    cfg = json.loads(cfg_path.read_text())
                    task_name = cfg["task"]
                except (OSError, ValueError, KeyError) as err:
                    self.error = f"{cfg_path} is missing or unreadable ({type(err).__name__}: {err})"
                else:
                    try:
                        self.rollout_dir = rollout_folder(self.run_dir, self.seed_index, cfg.get("seeds", 1))
                    except ValueError as err:
                        self.error = str(err)
                if self.error is None:
                    if self.task is None or self.task_name != task_name:
                        try:
                            self._build_task(task_name, cfg)
                        except Exception as err:  # noqa: BLE001 - report anything, keep serving
                            self.task, self.task_name = None, None
                            self.error = f"cannot build the scene for {task_name!r}: {err}"
            files = sorted(self.rollout_dir.glob("eval_*.npz")) if self.error is None else []
            self.episodes = tuple(p.stem for p in files) or (NONE,)
            if self.error:
                self.report(self.error)
            for view in list(self.views.values()):
                view.sync()

    def _build_task(self, task_name: str, cfg: dict):
        import tasks

        task = tasks.make(task_name, action_repeat=cfg.get("env", {}).get("action_repeat", 2))
        self.task, self.task_name = task, task_name
        # A task on a MuJoCo model is posed by its kinematics; one without (sand_spray) is drawn from
        # what its rollout extras carry (a heightmap and the nozzle's position).
        model = getattr(task, "mj_model", None)
        if model is None:
            self.kin, self.geoms = None, []
            centre = np.zeros(3)
        else:
            self.kin = drawing.Kinematics(model, task.action_repeat * task.n_sub_steps)
            self.geoms = drawing.geom_meshes(model)
            centre = self.kin.poses(model.qpos0)[0].mean(0)
        # Look at the tracked body from the front-left, as the DMC cameras roughly do.
        self.server.initial_camera.look_at = np.asarray(centre, np.float64)
        self.server.initial_camera.position = np.asarray(centre + np.array([0.6, -2.5, 1.2]), np.float64)

    def rollout(self, name: str) -> dict | str:
        """The episode's rollout (read once, again when its file changes), or why it cannot be read."""
        path = self.rollout_dir / f"{name}.npz"
        try:
            mtime = path.stat().st_mtime
        except OSError as err:
            return f"rollout {path} is not a readable rollout file ({type(err).__name__})"
        cached = self._rollouts.get(name)
        if cached and cached[0] == mtime:
            return cached[1]
        out: dict | str
        try:
            out = read_rollout(path)
            for key in ("qpos", "obs"):
                if key not in out:
                    raise KeyError(f"no '{key}' array")
        except Exception as err:  # noqa: BLE001 - a half-written or foreign file
            why = str(err).splitlines()[0] if str(err) else type(err).__name__
            if "pickle" in why.lower():  # numpy's text suggests loading it unsafely: never
                why = "it holds Python objects, which a rollout never does"
            out = f"rollout {path} is not a readable rollout file ({why})"
        self._rollouts[name] = (mtime, out)
        return out

    def path(self, ro, t, actions) -> np.ndarray:
        """A mode's action sequence replayed from step t's state, as points [H + 1, 3]."""
        if self.kin is not None:
            return self.kin.replay(ro["qpos"][t], ro["qvel"][t], actions)
        xy = drawing.spray_replay(self.task, ro["qpos"][t], ro["qvel"][t], actions)
        return np.concatenate([xy, np.full((xy.shape[0], 1), 0.3)], 1)

    # ------------------------------------------------------------------ curves, playback (shared)
    def refresh_curves(self):
        path = self.run_dir / "metrics.jsonl"
        try:
            mtime = path.stat().st_mtime
        except OSError:
            return
        if mtime == self._metrics_mtime:
            return
        self._metrics_mtime = mtime
        from elvis_mjx.io.outputs import read_metrics

        rows = read_metrics(path)
        for key, _, _ in CURVES:
            # Training returns only from chunks in which an episode ended.
            pts = sorted({r["step"]: r[key] for r in rows if key in r and r.get("train/episodes", 1) > 0}.items())
            if pts:
                x, y = np.asarray(pts, float).T
                if x.size == 1:  # uPlot needs two points for a range: draw the one twice
                    x, y = np.repeat(x, 2), np.repeat(y, 2)
                self.curve_data[key] = (x, y)
        for view in list(self.views.values()):
            view.draw_curves()

    def _poll_loop(self):
        while not self._stop.wait(2.0):
            try:
                self.refresh_curves()
                files = {p.stem for p in self.rollout_dir.glob("eval_*.npz")}
                if files - set(self.episodes):
                    self.reload()
            except Exception as err:  # noqa: BLE001
                self.report(f"polling failed: {err}")

    def _play_loop(self):
        while not self._stop.is_set():
            time.sleep(0.05)
            for view in list(self.views.values()):
                view.tick(time.monotonic())

    # ------------------------------------------------------------------ export
    def export(self, name: str) -> pathlib.Path | None:
        """Writes episode `name` as RUN_DIR/exports/NAME.viser plus viser's single-file client.

        Open it offline with: cd RUN_DIR/exports && python -m http.server, then
        http://localhost:8000/viewer.html?playbackPath=NAME.viser
        """
        with self.lock:
            ro = self.rollout(name)
            if not isinstance(ro, dict):
                self.report(f"nothing to export: {ro}")
                return None
            out = self.run_dir / "exports"
            out.mkdir(exist_ok=True)
            # The recording is of the server's own scene, drawn by a view with no GUI; every tab's
            # own nodes of the same names shadow it, so no open page changes while it records.
            drawer = View(self, None, self.server.scene)
            drawer.episode_name, drawer.ro = name, ro
            ser = self.server.get_scene_serializer()
            for t in range(ro["qpos"].shape[0]):
                drawer.show_step(t)
                ser.insert_sleep(0.1)
            drawer.remove()
            path = out / f"{name}.viser"
            path.write_bytes(ser.serialize())
            client = pathlib.Path(viser.__file__).parent / "client" / "build" / "index.html"
            if client.exists():
                shutil.copyfile(client, out / "viewer.html")
            print(f"viewer: exported {path}", flush=True)
            return path

    def close(self):
        self._stop.set()
        self.server.stop()


class View:
    """One page's GUI and scene over the shared run (`gui` None: the scene alone, for export)."""

    def __init__(self, app: Viewer, gui, scene):
        self.app, self.gui, self.scene = app, gui, scene
        self.episode_name = NONE
        self.ro: dict | None = None
        self.step = 0
        self.geom_handles: dict[int, object] = {}
        self.mode_handles: dict[int, object] = {}
        self.sample_handles: list = []
        self.nozzle = None
        self._task = None  # the task whose geoms this scene holds
        self._next_tick = 0.0
        if gui is not None:
            self._build_gui()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self):
        gui = self.gui
        with gui.add_folder("Run"):
            self.status = gui.add_markdown(f"**run** `{self.app.run_dir}`")
            self.episode = gui.add_dropdown("Episode", options=(NONE,), initial_value=NONE)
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
            self.obs_image = gui.add_image(np.zeros((64, 128, 3), np.uint8), label="observation | reconstruction")
            self.imag_image = gui.add_image(np.zeros((64, 64, 3), np.uint8), label="imagined (chosen mode)")
            self.images_note = gui.add_markdown("")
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
                for key, label, colour in CURVES
            }
        self.episode.on_update(lambda _: self.load_episode())
        self.reload_button.on_click(lambda _: self.app.reload())
        self.export_button.on_click(lambda _: self._export())
        self.slider.on_update(lambda _: self.show_step(int(self.slider.value)))
        self.show_modes.on_update(lambda _: self.show_step(self.step))
        self.show_samples.on_update(lambda _: self.show_step(self.step))
        self.draw_curves()

    def sync(self):
        """Follows the shared run: its status, the episode list and the task's geoms."""
        app = self.app
        with app.lock:
            if self._task is not app.task:
                self._build_scene()
            names = app.episodes
            if app.error:
                self.status.content = f"**run** `{app.run_dir}`\n\n**error:** {app.error}"
            else:
                n = sum(name != NONE for name in names)
                self.status.content = f"**run** `{app.run_dir}` · task `{app.task_name}` · {n} eval rollouts"
            # Stay on the episode picked, unless it was the newest (or none): then follow the newest.
            # (Setting options resets the dropdown's value, so the choice is read first.)
            shown, old = self.episode.value, tuple(self.episode.options)
            follow = shown not in names or shown == old[-1]
            self.episode.options = names
            self.episode.value = names[-1] if follow else shown
            self.load_episode()

    def _build_scene(self):
        app = self.app
        for h in self.geom_handles.values():
            h.remove()
        self.geom_handles, self.nozzle = {}, None
        self._task = app.task
        if app.task is None:
            return
        for gm in app.geoms:
            self.geom_handles[gm.geom] = self.scene.add_mesh_simple(
                f"/geoms/{gm.name}", gm.vertices, gm.faces, color=gm.rgb, opacity=gm.opacity if gm.opacity < 1 else None
            )
        if app.kin is None:
            c = app.task.config
            self.nozzle = self.scene.add_icosphere("/geoms/nozzle", radius=0.03, color=(40, 40, 40))
            self.geom_handles[-1] = self.nozzle
            self.geom_handles[-3] = self.scene.add_grid(
                "/panel_outline", width=c.panel_size, height=c.panel_size, cell_size=0.125
            )

    def load_episode(self):
        with self.app.lock:
            self.episode_name = name = self.episode.value
            self.ro = None
            if name == NONE:
                return
            ro = self.app.rollout(name)
            if isinstance(ro, str):
                self.status.content = f"**run** `{self.app.run_dir}`\n\n**error:** {ro}"
                return self.app.report(ro)
            self.ro = ro
            n = ro["qpos"].shape[0]
            self.slider.max = max(n - 1, 1)
            self.slider.value = min(int(self.slider.value), n - 1)
            self.show_step(int(self.slider.value))

    def _export(self):
        path = self.app.export(self.episode_name)
        if path is not None:
            self.status.content = f"exported `{path}` (open exports/viewer.html?playbackPath={path.name} over http)"

    def tick(self, now: float):
        """Playback: one step forward at the view's own speed, while its Play box is ticked."""
        if self.gui is None or not self.playing.value or self.ro is None or now < self._next_tick:
            return
        self._next_tick = now + 1.0 / max(float(self.speed.value), 1.0)
        self.slider.value = (int(self.slider.value) + 1) % self.ro["qpos"].shape[0]

    def remove(self):
        for h in [*self.geom_handles.values(), *self.mode_handles.values(), *self.sample_handles]:
            h.remove()
        self.geom_handles, self.mode_handles, self.sample_handles = {}, {}, []

    # ------------------------------------------------------------------ drawing
    def show_step(self, t: int):
        with self.app.lock:
            ro = self.ro
            if ro is None:
                return
            t = int(np.clip(t, 0, ro["qpos"].shape[0] - 1))
            self.step = t
            if self._task is not self.app.task:
                self._build_scene()
            try:
                self._draw_bodies(ro, t)
                self._draw_modes(ro, t)
                if self.gui is not None:
                    self._draw_images(ro, t)
            except Exception as err:  # noqa: BLE001
                self.app.report(f"cannot draw step {t}: {err}\n{traceback.format_exc(limit=2)}")

    def _draw_bodies(self, ro, t):
        app = self.app
        if app.kin is not None:
            pos, quat = app.kin.poses(ro["qpos"][t])
            for gm in app.geoms:
                h = self.geom_handles[gm.geom]
                h.position, h.wxyz = pos[gm.geom], quat[gm.geom]
        elif "height" in ro and app.task is not None:
            c = app.task.config
            verts, faces = drawing.heightmap_mesh(ro["height"][t], c.panel_size, z_scale=5.0)
            self.geom_handles[-2] = self.scene.add_mesh_simple(
                "/geoms/heightmap", verts, faces, color=(194, 160, 110), flat_shading=False
            )
            self.nozzle.position = (float(ro["qpos"][t][0]), float(ro["qpos"][t][1]), 0.3)

    def _draw_modes(self, ro, t):
        for h in list(self.mode_handles.values()) + self.sample_handles:
            h.remove()
        self.mode_handles, self.sample_handles = {}, []
        with_gui = self.gui is not None
        if "mean" not in ro:
            if with_gui:
                self.plan_text.content = "no planner in this run (actor only)"
                for b in self.bars + self.bar_labels:
                    b.visible = False
            return
        means, scores, best = ro["mean"][t], ro["mode_scores"][t], int(ro["best_mode"][t])
        m = means.shape[0]
        bars = drawing.mode_bars(scores)  # equal scores: equal bars and paths
        show_modes = self.show_modes.value if with_gui else True
        for i in range(m if show_modes else 0):
            # Lifted above the tracked body (one step per mode) so the paths are not hidden inside it.
            pts = self.app.path(ro, t, means[i]) + np.array([0.0, 0.0, 0.25 + 0.08 * i])
            chosen = i == best
            colour = MODE_COLOURS[i % len(MODE_COLOURS)]
            width = 10.0 if chosen else 3.0 + 4.0 * bars[i] / 100.0
            if chosen:  # a white halo under the chosen mode's own colour, as its bar is marked
                self.mode_handles[-1] = self.scene.add_spline_catmull_rom(
                    "/modes/chosen_halo", pts, color=(255, 255, 255), thickness=width + 6.0, thickness_units="screen"
                )
            self.mode_handles[i] = self.scene.add_spline_catmull_rom(
                f"/modes/mode_{i}", pts, color=colour, thickness=width, thickness_units="screen"
            )
        if with_gui and self.show_samples.value and "top_samples" in ro:
            lift = np.array([0.0, 0.0, 0.25 + 0.08 * best])  # at the chosen mode's height
            for j, seq in enumerate(ro["top_samples"][t]):
                pts = self.app.path(ro, t, seq) + lift
                self.sample_handles.append(
                    self.scene.add_spline_catmull_rom(
                        f"/samples/s{j}", pts, color=(200, 200, 200), thickness=2.0, thickness_units="screen"
                    )
                )
        if not with_gui:
            return
        for i, (label, bar) in enumerate(zip(self.bar_labels, self.bars, strict=True)):
            label.visible = bar.visible = i < m
            if i < m:
                bar.value = float(bars[i])
                label.content = f"{'**★ ' if i == best else ''}mode {i}: {scores[i]:.4g}{'**' if i == best else ''}"
        span = "bars: shortfall from the best over the modes' range, at least 5% of the best"
        lines = [f"step {t}: chosen mode **{best}** (★; {span})"]
        lines.append(f"action {np.array2string(ro['action'][t], precision=2)}")
        self.plan_text.content = "  \n".join(lines)

    def _draw_images(self, ro, t):
        pair = np.concatenate([ro["obs"][t], ro["recon"][t]], 1) if "recon" in ro else ro["obs"][t]
        self.obs_image.image = np.repeat(np.repeat(pair, 3, 0), 3, 1)
        self.images_note.content = (
            "" if "recon" in ro else "This agent reports no reconstruction: the observation alone."
        )
        if "imagined" in ro:
            frames = ro["imagined"][t][:8]
            self.imag_image.image = np.concatenate(list(frames), 1)

    def draw_curves(self):
        for key, chart in self.curves.items():
            if key in self.app.curve_data:
                chart.data = self.app.curve_data[key]
