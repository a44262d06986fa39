"""A viewer in the browser for headless machines: the live rollout served with viser.

Training and evaluation run on machines without a screen; this serves the robot (Unitree's
meshes, :mod:`rgmt.robot.visual`) and the reference ghost to any browser that can reach the port,
with play / pause / step / restart, the playback speed, a clip and 10-s segment selector, the ghost
switch and the policy's per-step tracking error (a number and a plot)::

    python recipes/play.py --checkpoint pretrained/g1_walk_lafan1/policy.pt --motions walks/ --web
    # then open http://127.0.0.1:8080 (from another machine: ssh -L 8080:127.0.0.1:8080 HOST)

It binds to 127.0.0.1 unless ``host`` says otherwise: the page has no authentication. The env is
stepped on the thread that calls :meth:`WebViewer.run`; the page's controls only queue requests
for :class:`~rgmt.viz.playback.PlayController`. Needs ``pip install 'rgmt[viz]'`` (viser).
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from rgmt.robot.visual import VisualPose, visual_model
from rgmt.viz.playback import PlayController

__all__ = ["WebViewer", "GHOST_RGB", "GHOST_OPACITY"]

GHOST_RGB = (64, 153, 255)
GHOST_OPACITY = 0.35
_SPEEDS = (0.1, 3.0)


def _mesh_geoms(model: mujoco.MjModel) -> list[int]:
    """The robot's drawn meshes (every mesh geom on a moving body)."""
    return [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.geom_bodyid[g] > 0]


def _geom_mesh(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
    m = int(model.geom_dataid[g])
    va, vn = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
    fa, fn = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
    return model.mesh_vert[va : va + vn].astype(np.float32), model.mesh_face[fa : fa + fn].astype(np.uint32)


def _rgb(model: mujoco.MjModel, g: int) -> tuple[int, int, int]:
    mat = int(model.geom_matid[g])
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return tuple(int(round(255 * c)) for c in rgba[:3])


def _xquat(xmat: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(xmat, dtype=np.float64))
    return q


class WebViewer:
    """Serves :class:`PlayController`'s rollout to a browser (viser).

    Args:
        controller: the playback (one robot).
        host: the address to bind; ``127.0.0.1`` keeps the page on this machine.
        port: the port; when it is taken viser takes the next free one (:attr:`url` says which).
        follow: move the browser's camera with the robot.
    """

    def __init__(self, controller: PlayController, host: str = "127.0.0.1", port: int = 8080, follow: bool = True):
        try:
            import viser
        except ImportError as err:  # pragma: no cover - depends on the install
            raise ImportError("the web viewer needs viser: pip install 'rgmt[viz]'") from err
        self.controller = controller
        self.model = visual_model()
        self._robot_pose, self._ghost_pose = VisualPose(self.model), VisualPose(self.model)
        self.server = viser.ViserServer(host=host, port=int(port), verbose=False)
        self.host, self.port = host, int(self.server.get_port())
        self.speed = 1.0
        self.ticks = 0
        self._follow_at: np.ndarray | None = None
        scene = self.server.scene
        scene.set_up_direction("+z")
        scene.add_box("/floor/ground", color=(58, 64, 72), dimensions=(60.0, 60.0, 0.02), position=(0.0, 0.0, -0.0105),
                      cast_shadow=False)
        scene.add_grid("/floor/grid", width=60.0, height=60.0, cell_size=0.5, section_size=2.0, plane="xy",
                       cell_color=(95, 102, 112), section_color=(125, 132, 142), position=(0.0, 0.0, 0.001))
        self.geoms = _mesh_geoms(self.model)
        self.robot, self.ghost = {}, {}
        for g in self.geoms:
            v, f = _geom_mesh(self.model, g)
            body = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, int(self.model.geom_bodyid[g]))
            name = f"{body}_{g}"
            self.robot[g] = scene.add_mesh_simple(f"/robot/{name}", v, f, color=_rgb(self.model, g))
            self.ghost[g] = scene.add_mesh_simple(f"/ghost/{name}", v, f, color=GHOST_RGB, opacity=GHOST_OPACITY,
                                                  cast_shadow=False, receive_shadow=False)
        self._build_gui(follow)
        self.server.on_client_connect(self._on_connect)
        self.sync()
        at = self._robot_pose.data.qpos[:3]
        self.server.initial_camera.position = tuple(at + self._CAMERA_OFFSET)
        self.server.initial_camera.look_at = tuple(at + np.array([0.0, 0.0, -0.15]))

    # ------------------------------------------------------------------ page
    def _build_gui(self, follow: bool) -> None:
        gui, c = self.server.gui, self.controller
        gui.add_markdown("**rgmt** · G1 tracking")
        with gui.add_folder("Playback"):
            self.play_button = gui.add_button("Pause")
            row = gui.add_button_group("Control", ("Step", "Restart"))
            self.speed_slider = gui.add_slider("Speed", min=_SPEEDS[0], max=_SPEEDS[1], step=0.1, initial_value=1.0)
            self.ghost_box = gui.add_checkbox("Reference ghost", initial_value=c.ghost)
            self.follow_box = gui.add_checkbox("Camera follows", initial_value=follow)
        with gui.add_folder("Motion"):
            self.clip_menu = gui.add_dropdown("Clip", tuple(c.library.clip_names), initial_value=c.clip_name)
            self.segment_menu = gui.add_dropdown("Segment", self._segment_labels(c.clip))
        with gui.add_folder("Tracking"):
            self.status_text = gui.add_text("Frame", initial_value=c.status(), disabled=True)
            self.error_number = gui.add_number("Error (mm)", initial_value=0.0, disabled=True)
            self.error_plot = gui.add_uplot(
                data=(np.zeros(1), np.zeros(1)), series=({"label": "step"}, {"label": "error mm", "stroke": "#e8663d"}),
                scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
                title="root-relative body error per step (mm)", aspect=1.6)

        @self.play_button.on_click
        def _(_):
            c.request("pause")

        @row.on_click
        def _(event):
            c.request("step" if event.target.value == "Step" else "restart")

        @self.speed_slider.on_update
        def _(_):
            self.speed = float(self.speed_slider.value)

        @self.ghost_box.on_update
        def _(_):
            if bool(self.ghost_box.value) != c.ghost:
                c.request("ghost")

        @self.clip_menu.on_update
        def _(_):
            clip = c.library.clip_names.index(self.clip_menu.value)
            labels = self._segment_labels(clip)
            self.segment_menu.options = labels
            self.segment_menu.value = labels[0]
            c.request("seek", clip, 0)

        @self.segment_menu.on_update
        def _(_):
            clip = c.library.clip_names.index(self.clip_menu.value)
            labels = self._segment_labels(clip)
            if self.segment_menu.value in labels:
                start = c.segment_starts(clip)[labels.index(self.segment_menu.value)]
                if (clip, start) != (c.clip, c.start_frame):
                    c.request("seek", clip, start)

    def _segment_labels(self, clip: int) -> tuple[str, ...]:
        fps = float(self.controller.library.fps)
        return tuple(f"{i + 1}: from {s / fps:.0f} s" for i, s in enumerate(self.controller.segment_starts(clip)))

    _CAMERA_OFFSET = np.array([2.2, -2.2, 0.5])  # a three-quarter view of the robot, 3.1 m away

    def _on_connect(self, client) -> None:
        at = self._robot_pose.data.qpos[:3].copy()
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = tuple(at + self._CAMERA_OFFSET)
            client.camera.look_at = tuple(at + np.array([0.0, 0.0, -0.15]))

    # ------------------------------------------------------------------ frames
    def sync(self) -> None:
        """Send the current robot and reference poses, and the readouts, to every page."""
        c = self.controller
        robot = self._robot_pose.pose(c.base.sim.world_data(0).qpos)
        ghost = self._ghost_pose.pose(c.reference_qpos()) if c.ghost else None
        with self.server.atomic():
            for g in self.geoms:
                self.robot[g].position = robot.geom_xpos[g]
                self.robot[g].wxyz = _xquat(robot.geom_xmat[g])
                h = self.ghost[g]
                h.visible = c.ghost
                if c.ghost:
                    h.position = ghost.geom_xpos[g]
                    h.wxyz = _xquat(ghost.geom_xmat[g])
            self.play_button.label = "Play" if c.paused else "Pause"
            self.status_text.value = c.status()
            if c.error_mm == c.error_mm:
                self.error_number.value = round(c.error_mm, 1)
            if self.ticks % 10 == 0 and c.errors:
                err = np.asarray(c.errors, dtype=np.float64)
                self.error_plot.data = (np.arange(len(err), dtype=np.float64), err)
            if self.clip_menu.value != c.clip_name:
                self.clip_menu.value = c.clip_name
        if self.follow_box.value:
            self._follow(robot.qpos[:3].copy())

    def _follow(self, at: np.ndarray) -> None:
        if self._follow_at is not None:
            delta = at - self._follow_at
            delta[2] = 0.0
            if np.abs(delta).max() > 1e-4:
                for client in self.server.get_clients().values():
                    with client.atomic():
                        client.camera.position = tuple(np.asarray(client.camera.position) + delta)
                        client.camera.look_at = tuple(np.asarray(client.camera.look_at) + delta)
        self._follow_at = at

    def tick(self) -> bool:
        """One controller tick, then a sync when something changed; returns whether it did."""
        changed = self.controller.tick()
        if changed or self.ticks == 0:
            self.sync()
        self.ticks += 1
        return changed

    def run(self, max_ticks: int | None = None, realtime: bool = True) -> int:
        """Step and serve until interrupted (Ctrl-C) or ``max_ticks``; returns the ticks run."""
        dt = self.controller.base.step_dt
        n = 0
        try:
            while max_ticks is None or n < max_ticks:
                t0 = time.perf_counter()
                self.tick()
                n += 1
                if realtime:
                    time.sleep(max(0.0, dt / max(self.speed, 1e-3) - (time.perf_counter() - t0)))
        except KeyboardInterrupt:
            pass
        return n

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def close(self) -> None:
        self.server.stop()
