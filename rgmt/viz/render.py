"""Offscreen rendering of a G1 tracking rollout, with the reference motion drawn as a ghost.

* :func:`gl_available` tells whether ``mujoco.Renderer`` can make an OpenGL context here (it
  honours ``MUJOCO_GL``; when that is unset it tries EGL, then OSMesa). It never raises.
* :class:`RolloutRenderer` draws one world of a :class:`~rgmt.envs.G1TrackingEnv` (or of a
  ``TransformedEnv`` / :class:`~rgmt.envs.gym_env.G1TrackingGymEnv` around one): the simulated
  robot with Unitree's meshes (:mod:`rgmt.robot.visual`; the physics keeps its primitives), the
  reference pose at the env's current motion frame as a semi-transparent ghost of the same
  meshes, and optionally a sphere marker on every reference keypoint. 1280x720 by default: on
  2 CPU cores with Mesa's software EGL a frame takes about 0.1 s.
* :func:`write_video` writes frames as MP4 (``imageio`` + ``imageio-ffmpeg``: ``pip install
  rgmt[viz]``) or GIF (Pillow); :func:`record_rollout` runs a policy and does both.

Command line::

    python -m rgmt.viz.render --motions clips/ --steps 200 --out rollout.mp4 --zero-policy

Headless Linux: EGL needs ``libegl1`` plus a driver (the GPU's, or Mesa's ``libegl-mesa0`` /
``libgl1-mesa-dri`` for software rendering); OSMesa needs ``libosmesa6``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import mujoco
import numpy as np
import torch
from tensordict import TensorDictBase

__all__ = [
    "gl_available",
    "gl_backend",
    "gl_unavailable_reason",
    "RolloutRenderer",
    "write_video",
    "record_rollout",
    "main",
]

_OFF = ("disable", "disabled", "off", "false", "0")
_BACKEND_MODULE = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw", "cgl": "mujoco.cgl"}
_PROBE_XML = '<mujoco><worldbody><light pos="0 0 2"/><geom type="sphere" size="0.2"/></worldbody></mujoco>'
_PROBE_CODE = (
    "import mujoco\n"
    f"m = mujoco.MjModel.from_xml_string({_PROBE_XML!r})\n"
    "d = mujoco.MjData(m); mujoco.mj_forward(m, d)\n"
    "r = mujoco.Renderer(m, 16, 16); r.update_scene(d); img = r.render(); r.close()\n"
    "assert img.shape == (16, 16, 3)\n"
    "print('RGMT_GL_OK')\n"
)
_GL: dict = {}  # cached result of gl_available(): ok, backend, reason


# ---------------------------------------------------------------------- GL backend discovery
def _probe_in_subprocess(backend: str | None, timeout: float) -> tuple[bool, str]:
    """Make a tiny renderer in a child process (a broken driver can crash, not just raise)."""
    env = dict(os.environ)
    if backend is not None:
        env["MUJOCO_GL"] = backend
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE_CODE], env=env, capture_output=True, text=True, timeout=timeout)
    except (OSError, subprocess.SubprocessError) as e:
        return False, f"probe failed to run: {e!r}"
    if res.returncode == 0 and "RGMT_GL_OK" in res.stdout:
        return True, ""
    lines = [ln for ln in (res.stderr or res.stdout).strip().splitlines() if ln.strip()]
    return False, lines[-1] if lines else f"probe exited with code {res.returncode}"


def _activate(backend: str | None) -> None:
    """Point ``mujoco.Renderer`` at ``backend``'s GL context in this process.

    MuJoCo picks its GL context class when ``mujoco`` is first imported, from ``MUJOCO_GL`` at that
    time; rgmt imports mujoco early, so a backend chosen later is installed here explicitly.
    """
    from mujoco.rendering.classic import gl_context

    if backend is None:
        return
    if backend in ("egl", "osmesa"):
        os.environ["MUJOCO_GL"] = backend  # also for child processes (and PyOpenGL's platform below)
    module_name = _BACKEND_MODULE.get(backend, "mujoco.glfw")
    current = getattr(gl_context, "GLContext", None)
    if current is not None and getattr(current, "__module__", "") == module_name:
        return
    import importlib

    gl_context.GLContext = importlib.import_module(module_name).GLContext


def _probe_in_process() -> None:
    m = mujoco.MjModel.from_xml_string(_PROBE_XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r = mujoco.Renderer(m, 16, 16)
    try:
        r.update_scene(d)
        img = r.render()
        if img.shape != (16, 16, 3):
            raise RuntimeError(f"probe frame has shape {img.shape}")
    finally:
        r.close()


def gl_available(timeout: float = 60.0) -> bool:
    """Whether offscreen rendering with ``mujoco.Renderer`` works in this process (cached; never raises).

    ``MUJOCO_GL`` set: only that backend is tried. Unset: EGL, then OSMesa (Linux), then MuJoCo's
    default (GLFW; CGL on macOS). Each candidate is first tried in a child process, so a driver that
    crashes cannot take this process down, then activated and checked here.
    """
    if "ok" in _GL:
        return _GL["ok"]
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    reasons = []
    if requested in _OFF:
        _GL.update(ok=False, backend=None, reason=f"rendering disabled by MUJOCO_GL={requested}")
        return False
    if requested:
        candidates: list[str | None] = [requested]
    elif platform.system() == "Linux":
        candidates = ["egl", "osmesa", None]
    else:
        candidates = [None]
    for backend in candidates:
        name = backend or "default"
        ok, why = _probe_in_subprocess(backend, timeout)
        if not ok:
            reasons.append(f"{name}: {why}")
            continue
        try:
            _activate(backend)
            _probe_in_process()
        except Exception as e:  # noqa: BLE001 - any failure means "not available"
            reasons.append(f"{name}: works in a fresh process but not in this one ({e!r})")
            continue
        _GL.update(ok=True, backend=backend or os.environ.get("MUJOCO_GL") or "default", reason="")
        return True
    _GL.update(ok=False, backend=None, reason="; ".join(reasons) or "no OpenGL backend to try")
    return False


def gl_backend() -> str | None:
    """The GL backend :func:`gl_available` found (``"egl"``, ``"osmesa"``, ...), or None."""
    gl_available()
    return _GL.get("backend")


def gl_unavailable_reason() -> str:
    """Why :func:`gl_available` is False (empty when it is True)."""
    gl_available()
    return _GL.get("reason", "")


def _require_gl() -> None:
    if not gl_available():
        raise RuntimeError(
            "offscreen rendering needs an OpenGL backend for mujoco.Renderer and none works here "
            f"({gl_unavailable_reason()}). Headless Linux: install EGL (libegl1 and a GPU or Mesa driver) "
            "or OSMesa (apt-get install libosmesa6) and set MUJOCO_GL=egl or MUJOCO_GL=osmesa."
        )


# ---------------------------------------------------------------------- the renderer
def _tracking_env(env):
    """The G1TrackingEnv inside ``env`` (itself, a TransformedEnv, the gym env or a gym wrapper)."""
    seen = 0
    while seen < 16:
        if all(hasattr(env, a) for a in ("sim", "motion_library", "clip", "frame", "model")):
            return env
        for attr in ("tracking_env", "base_env", "unwrapped", "env"):
            inner = getattr(env, attr, None)
            if inner is not None and inner is not env:
                env = inner
                break
        else:
            break
        seen += 1
    raise TypeError(f"{type(env).__name__} does not wrap a G1TrackingEnv (need .sim, .motion_library, .clip, .frame)")


class RolloutRenderer:
    """RGB frames of one world of a G1 tracking env, the reference drawn as a ghost.

    Args:
        env: a :class:`~rgmt.envs.G1TrackingEnv`, or a ``TransformedEnv`` / gym env around one.
        width: frame width in pixels (the offscreen buffer grows to fit).
        height: frame height in pixels.
        meshes: draw the G1 with its meshes (:func:`rgmt.robot.visual.visual_model`, posed from the
            world's state); False draws the simulated model itself (primitives, or whatever a
            custom model has).
        camera: ``"tracking"`` (the model's camera of that name if it has one, else the free follow
            camera), ``"follow"`` / ``None`` (a free camera aimed at the pelvis, see ``distance``,
            ``azimuth``, ``elevation``), another camera name, or a camera id.
        env_index: which world to draw.
        ghost: draw the reference pose (root pose + joint positions at the current motion frame).
        ghost_rgba: colour and opacity of the ghost.
        markers: draw a sphere on every reference keypoint (``g1.KEYPOINT_BODIES``).
    """

    def __init__(
        self,
        env,
        width: int = 1280,
        height: int = 720,
        camera: str | int | None = "tracking",
        env_index: int = 0,
        ghost: bool = True,
        ghost_rgba: Sequence[float] = (0.25, 0.6, 1.0, 0.35),
        markers: bool = False,
        marker_rgba: Sequence[float] = (1.0, 0.25, 0.1, 0.8),
        marker_radius: float = 0.03,
        distance: float = 3.0,
        azimuth: float = 135.0,
        elevation: float = -15.0,
        meshes: bool = True,
    ):
        _require_gl()
        self.env = _tracking_env(env)
        self.env_index = int(env_index)
        if not 0 <= self.env_index < self.env.num_envs:
            raise IndexError(f"env_index {env_index} out of range for {self.env.num_envs} envs")
        world = self.env.sim.world_model(self.env_index)
        self._pose = None
        if meshes:
            from rgmt.robot.visual import VisualPose, visual_model

            self.model = visual_model()
            if self.model.nq != world.nq or self.model.nbody != world.nbody:
                raise ValueError(
                    f"the env's model (nq={world.nq}, {world.nbody} bodies) is not rgmt's G1 scene, so the G1's "
                    "meshes cannot be posed from it: pass meshes=False to draw the model itself")
            self._pose = VisualPose(self.model)
        else:
            self.model = world
        self.width, self.height = int(width), int(height)
        self.ghost, self.markers = bool(ghost), bool(markers)
        self.ghost_rgba = np.asarray(ghost_rgba, dtype=np.float32)
        self.marker_rgba = np.asarray(marker_rgba, dtype=np.float32)
        self.marker_radius = float(marker_radius)
        m = self.model
        if self.width > m.vis.global_.offwidth or self.height > m.vis.global_.offheight:
            # Grow the offscreen buffer instead of failing (on a copy: the env's model stays as is).
            import copy

            m = self.model = copy.deepcopy(m)
            m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.width)
            m.vis.global_.offheight = max(m.vis.global_.offheight, self.height)
        self._renderer = mujoco.Renderer(m, height=self.height, width=self.width, max_geom=4 * m.ngeom + 256)
        self._ghost_data = mujoco.MjData(m)
        self._perturb = mujoco.MjvPerturb()
        self._option = mujoco.MjvOption()
        self._camera = self._make_camera(camera, distance, azimuth, elevation)
        from rgmt.robot import g1

        self._kp_lib = self.env.motion_library.body_index(g1.KEYPOINT_BODIES).cpu()

    def _make_camera(self, camera, distance, azimuth, elevation):
        if isinstance(camera, int):
            return camera
        if camera not in (None, "follow"):
            cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cam_id >= 0:
                return camera
            if camera != "tracking":
                raise ValueError(f"the model has no camera named {camera!r}")
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.distance, cam.azimuth, cam.elevation = float(distance), float(azimuth), float(elevation)
        return cam

    # ------------------------------------------------------------------ drawing
    def _reference(self):
        i = self.env_index
        ref = self.env.motion_library.get(self.env.clip[i : i + 1], self.env.frame[i : i + 1])
        return ref.to("cpu")

    def _add_ghost(self, scene: mujoco.MjvScene, ref) -> None:
        d = self._ghost_data
        d.qpos[:3] = ref["root_pos"][0].double().numpy()
        d.qpos[3:7] = ref["root_quat"][0].double().numpy()
        d.qpos[7:] = ref["joint_pos"][0].double().numpy()
        mujoco.mj_kinematics(self.model, d)
        start = scene.ngeom
        # only the robot's (dynamic) geoms: the floor and other static geoms are drawn once already
        mujoco.mjv_addGeoms(self.model, d, self._option, self._perturb, mujoco.mjtCatBit.mjCAT_DYNAMIC.value, scene)
        for k in range(start, scene.ngeom):
            g = scene.geoms[k]
            g.rgba[:] = self.ghost_rgba
            g.matid = -1
            g.transparent = 1 if self.ghost_rgba[3] < 1 else 0
            g.castshadow = 0
            g.segid = -1

    def _add_markers(self, scene: mujoco.MjvScene, ref) -> None:
        pos = ref["body_pos_w"][0, self._kp_lib].double().numpy()
        size = np.array([self.marker_radius, 0.0, 0.0])
        eye = np.eye(3).reshape(-1)
        for p in pos:
            if scene.ngeom >= scene.maxgeom:
                break
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE.value, size, p, eye, self.marker_rgba)
            scene.ngeom += 1

    def render(self, ghost: bool | None = None, markers: bool | None = None) -> np.ndarray:
        """The current frame of world ``env_index``: ``uint8 [height, width, 3]``."""
        data = self.env.sim.world_data(self.env_index)
        if self._pose is not None:
            data = self._pose.pose(data.qpos)
        cam = self._camera
        if isinstance(cam, mujoco.MjvCamera):
            cam.lookat[:] = data.qpos[:3]
        self._renderer.update_scene(data, camera=cam, scene_option=self._option)
        ghost = self.ghost if ghost is None else ghost
        markers = self.markers if markers is None else markers
        if ghost or markers:
            ref = self._reference()
            scene = self._renderer.scene
            if ghost:
                self._add_ghost(scene, ref)
            if markers:
                self._add_markers(scene, ref)
        return self._renderer.render().copy()

    __call__ = render

    def close(self) -> None:
        r, self._renderer = getattr(self, "_renderer", None), None
        if r is not None:
            r.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass


# ---------------------------------------------------------------------- video files
_VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".mkv", ".avi", ".webm")


def _have(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def _as_frames(frames: Iterable[np.ndarray]) -> list[np.ndarray]:
    out = [np.asarray(f) for f in frames]
    if not out:
        raise ValueError("no frames to write")
    for f in out:
        if f.ndim != 3 or f.shape[-1] not in (3, 4) or f.shape != out[0].shape:
            raise ValueError(f"frames must all be [H, W, 3] (or 4) arrays of one shape, got {f.shape} and {out[0].shape}")
    if out[0].dtype != np.uint8:
        out = [np.clip(f, 0, 255).astype(np.uint8) for f in out]
    return [f[..., :3] for f in out]


def _write_mp4(frames: list[np.ndarray], path: Path, fps: float) -> None:
    import imageio.v2 as imageio

    h, w = frames[0].shape[:2]
    ph, pw = h % 2, w % 2  # yuv420p wants even sizes: pad by one edge row/column instead of rescaling
    with imageio.get_writer(path, fps=fps, codec="libx264", quality=8, pixelformat="yuv420p", macro_block_size=1) as wr:
        for f in frames:
            wr.append_data(np.pad(f, ((0, ph), (0, pw), (0, 0)), mode="edge") if ph or pw else f)


def _write_gif_ffmpeg(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """One palette for the clip and only the changed rectangle of each frame (ffmpeg's palettegen /
    paletteuse): 100 rendered frames at 640x360 took 3.9 MB, against Pillow's 6.7 MB."""
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    graph = ("split[a][b];[a]palettegen=max_colors=128[p];"
             "[b][p]paletteuse=dither=bayer:bayer_scale=5:diff_mode=rectangle")
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", f"{fps:.6g}", "-i", "-", "-filter_complex", graph, "-loop", "0", str(path)]
    res = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames), capture_output=True)
    if res.returncode != 0:
        raise RuntimeError(f"ffmpeg could not write {path}: {res.stderr.decode(errors='replace').strip()}")


def _write_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    if _have("imageio_ffmpeg") and fps <= 50:
        _write_gif_ffmpeg(frames, path, fps)
        return
    from PIL import Image

    # GIF delays are whole centiseconds and players slow anything under 2 cs down: drop frames above 50 fps.
    stride = max(1, math.ceil(fps / 50.0 - 1e-9))
    frames = frames[::stride]
    delay_ms = int(round(100.0 * stride / fps)) * 10 or 20
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=delay_ms, loop=0, optimize=False, disposal=1)


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float = 50.0) -> Path:
    """Write RGB ``frames`` to ``path`` and return the path written.

    ``.mp4`` (and other video suffixes) need ``imageio`` + ``imageio-ffmpeg`` (``pip install
    rgmt[viz]``); without them the video is written as a GIF next to it (same name, ``.gif``) with a
    warning. ``.gif`` uses ffmpeg's palette filters where imageio-ffmpeg is installed (and ``fps``
    is at most 50), else Pillow. Anything else raises.
    """
    path = Path(path)
    frames = _as_frames(frames)
    fps = float(fps)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    suffix = path.suffix.lower()
    if suffix not in _VIDEO_SUFFIXES + (".gif",):
        raise ValueError(f"unsupported video suffix {path.suffix!r}: use .mp4 (or {', '.join(_VIDEO_SUFFIXES[1:])}) or .gif")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix in _VIDEO_SUFFIXES:
        if _have("imageio") and _have("imageio_ffmpeg"):
            _write_mp4(frames, path, fps)
            return path
        if not _have("PIL"):
            raise RuntimeError(f"writing {path.name} needs imageio and imageio-ffmpeg: pip install 'rgmt[viz]'")
        gif = path.with_suffix(".gif")
        warnings.warn(
            f"imageio/imageio-ffmpeg are not installed, writing {gif.name} instead of {path.name} "
            "(pip install 'rgmt[viz]' for MP4)", stacklevel=2,
        )
        path = gif
    if not _have("PIL") and not _have("imageio_ffmpeg"):
        raise RuntimeError(f"writing {path.name} needs Pillow: pip install pillow (or 'rgmt[viz]' and an .mp4 path)")
    _write_gif(frames, path, fps)
    return path


# ---------------------------------------------------------------------- rollouts
def _zero_policy(td: TensorDictBase) -> TensorDictBase:
    return td.set("action", torch.zeros(*td.batch_size, 29, device=td.device))


def record_rollout(
    env,
    policy: Callable[[TensorDictBase], TensorDictBase] | None = None,
    steps: int = 200,
    path: str | Path | None = None,
    fps: float | None = None,
    renderer: RolloutRenderer | None = None,
    start: Mapping | None = None,
    **renderer_kwargs,
) -> list[np.ndarray]:
    """Run ``policy`` for ``steps`` steps from a reset and return the frames of world 0 (``steps + 1``).

    ``env`` is a TorchRL env (a :class:`~rgmt.envs.G1TrackingEnv`, or a ``TransformedEnv`` around one
    when the policy reads transformed keys); ``policy`` maps a tensordict to one with ``"action"``
    (``None``: zero residual actions, i.e. PD control on the reference). Done worlds are reset and
    go on; a frame shows the state after each step, before any reset. With ``path`` the frames are
    also written by :func:`write_video` (at ``fps``, default the control rate). ``start`` holds keyword
    arguments for the first ``env.reset`` (e.g. ``{"reset_clip": c, "reset_frame": f}`` to choose the starts).
    """
    policy = policy or _zero_policy
    own = renderer is None
    renderer = renderer or RolloutRenderer(env, **renderer_kwargs)
    base = _tracking_env(env)
    frames = []
    try:
        with torch.no_grad():
            td = env.reset(**(start or {}))
            frames.append(renderer.render())
            for _ in range(int(steps)):
                td = env.step(policy(td))
                frames.append(renderer.render())
                td = env.maybe_reset(env.step_mdp(td) if hasattr(env, "step_mdp") else td["next"])
    finally:
        if own:
            renderer.close()
    if path is not None:
        write_video(frames, path, fps=fps if fps is not None else 1.0 / base.step_dt)
    return frames


# ---------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m rgmt.viz.render",
        description=(
            "Render a G1 tracking rollout offscreen to a video: the simulated robot, with the reference "
            "motion drawn as a semi-transparent ghost (and, with --markers, its keypoints as spheres). "
            "Needs an OpenGL backend for mujoco.Renderer: on headless Linux set MUJOCO_GL=egl or "
            "MUJOCO_GL=osmesa (tried in that order when unset)."
        ),
        epilog=(
            "Examples:\n"
            "  python -m rgmt.viz.render --steps 200 --out rollout.mp4 --zero-policy\n"
            "  python -m rgmt.viz.render --motions clips/ --clip walk --out walk.gif\n"
            "MP4 needs imageio and imageio-ffmpeg (pip install 'rgmt[viz]'); otherwise a GIF is written."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--motions", nargs="*", default=None, metavar="PATH",
                   help="motion files or folders, or a saved library (.pt); default: the bundled clips")
    p.add_argument("--steps", type=int, default=200, help="control steps to roll out (default: 200, 4 s at 50 Hz)")
    p.add_argument("--out", default="rollout.mp4", help="output video, .mp4 or .gif (default: rollout.mp4)")
    p.add_argument("--zero-policy", action="store_true",
                   help="zero residual actions (pure PD tracking of the reference joints); "
                        "default: Gaussian random residuals of std --action-std")
    p.add_argument("--action-std", type=float, default=0.1, help="std of the random residual actions (default: 0.1)")
    p.add_argument("--clip", default=None, help="start at this clip (index or name) instead of a sampled one")
    p.add_argument("--frame", type=int, default=0, help="start frame within --clip (default: 0)")
    p.add_argument("--quiet-start", action="store_true", help="no start-state noise and no fall-recovery starts")
    p.add_argument("--seed", type=int, default=0, help="env seed (default: 0)")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--no-meshes", action="store_true", help="draw the simulated model's primitives instead of the G1's meshes")
    p.add_argument("--camera", default="tracking",
                   help="'tracking' (the model's tracking camera), 'follow' (free camera on the pelvis) or a camera name")
    p.add_argument("--markers", action="store_true", help="also draw the reference keypoints as spheres")
    p.add_argument("--no-ghost", action="store_true", help="do not draw the reference ghost")
    p.add_argument("--fps", type=float, default=None, help="video frame rate (default: the control rate, 50)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not gl_available():
        print(f"error: no OpenGL backend for offscreen rendering: {gl_unavailable_reason()}", file=sys.stderr)
        return 2
    from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig

    cfg = G1TrackingEnvConfig()
    if args.quiet_start:
        r = cfg.reset
        r.pos_xy = r.pos_z = r.rot_roll_pitch = r.rot_yaw = 0.0
        r.lin_vel_xy = r.lin_vel_z = r.ang_vel_roll_pitch = r.ang_vel_yaw = r.joint_pos = 0.0
        cfg.fall_recovery.enabled = False
    motions = args.motions
    if motions is not None and len(motions) == 1:
        motions = motions[0]
    env = G1TrackingEnv(motions or None, num_envs=1, config=cfg, seed=args.seed)
    start = None
    if args.clip is not None:
        lib = env.motion_library
        clip = lib.clip_names.index(args.clip) if args.clip in lib.clip_names else int(args.clip)
        start = {"reset_clip": clip, "reset_frame": args.frame}
    if args.zero_policy:
        policy = _zero_policy
    else:
        gen = torch.Generator().manual_seed(args.seed)
        std = float(args.action_std)

        def policy(td):
            return td.set("action", std * torch.randn(*td.batch_size, 29, generator=gen))

    frames = record_rollout(
        env, policy, steps=args.steps, start=start, width=args.width, height=args.height,
        camera=None if args.camera == "follow" else args.camera, ghost=not args.no_ghost, markers=args.markers,
        meshes=not args.no_meshes,
    )
    out = write_video(frames, args.out, fps=args.fps or 1.0 / env.step_dt)
    env.close()
    print(f"wrote {len(frames)} frames to {out}")
    return 0


if __name__ == "__main__":
    from rgmt.errors import run_main

    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
