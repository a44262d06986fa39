"""Watch a policy track a clip, live, in MuJoCo's interactive viewer, with the reference as a ghost.

    python recipes/play.py --checkpoint runs/train_full-*/checkpoints/last.pt --clip walk
    python recipes/play.py --onnx export/policy.onnx --motions clips/
    python recipes/play.py --zero-policy                      # PD tracking of the reference only
    python recipes/play.py --checkpoint CKPT --video play.mp4  # offscreen video instead of the viewer
    python recipes/play.py --checkpoint CKPT --web             # in the browser: http://127.0.0.1:8080

Keys in the viewer: space pause / resume; right arrow one control step (while paused); enter
restart the clip; N / P next / previous clip; G ghost on / off. The clip restarts when it ends
(or when the robot would have been terminated in training: play uses the evaluation env, which
does not terminate; press enter after a fall).

Without a display (no ``DISPLAY`` / ``WAYLAND_DISPLAY`` on Linux, or the viewer fails to open)
it says so and records the same rollout offscreen instead (:mod:`rgmt.viz.render`, needs EGL or
OSMesa), to ``--video`` (default ``play.mp4``; a GIF without imageio), 1280x720 by default.
On a headless machine ``--web`` serves the live rollout to a browser instead (:mod:`rgmt.viz.web`:
play / pause / step, speed, clip and segment, the tracking error); it binds to 127.0.0.1 unless
``--host`` says otherwise (reach it with ``ssh -L 8080:127.0.0.1:8080 HOST``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from tensordict.nn import InteractionType, set_interaction_type

from rgmt.viz.playback import KEY_ACTIONS, KEY_HELP, PlayController  # noqa: F401 - KEY_ACTIONS for callers

GHOST_RGBA = np.array([0.25, 0.6, 1.0, 0.35], dtype=np.float32)


def display_available() -> tuple[bool, str]:
    """Whether an on-screen window can be opened here, and why not."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False, "no display: neither DISPLAY nor WAYLAND_DISPLAY is set"
    return True, ""


class ViewerScene:
    """The viewer's model and ``MjData``: the G1 with its meshes (:mod:`rgmt.robot.visual`), posed
    from the env's world 0, and the reference ghost in ``user_scn``."""

    def __init__(self, controller: PlayController, meshes: bool = True):
        from rgmt.robot.visual import visual_model

        self.controller = controller
        world = controller.base.sim.world_model(0)
        self.model = visual_model() if meshes else world
        self.data = mujoco.MjData(self.model)
        self._ghost_data = mujoco.MjData(self.model)
        self._option, self._perturb = mujoco.MjvOption(), mujoco.MjvPerturb()

    def update(self, user_scn: mujoco.MjvScene) -> None:
        src = self.controller.base.sim.world_data(0)
        self.data.qpos[:], self.data.qvel[:] = src.qpos, src.qvel
        self.data.time = src.time
        mujoco.mj_forward(self.model, self.data)
        user_scn.ngeom = 0
        if self.controller.ghost:
            self._add_ghost(user_scn)

    def _add_ghost(self, scn: mujoco.MjvScene) -> None:
        d = self._ghost_data
        d.qpos[:] = self.controller.reference_qpos()
        mujoco.mj_kinematics(self.model, d)
        start = scn.ngeom
        mujoco.mjv_addGeoms(self.model, d, self._option, self._perturb, mujoco.mjtCatBit.mjCAT_DYNAMIC.value, scn)
        for k in range(start, scn.ngeom):
            g = scn.geoms[k]
            g.rgba[:] = GHOST_RGBA
            g.matid, g.segid, g.castshadow, g.transparent = -1, -1, 0, 1


def run_viewer(controller: PlayController, viewer, scene: ViewerScene, realtime: bool = True,
               max_ticks: int | None = None) -> int:
    """Drive ``viewer`` (a ``mujoco.viewer.Handle`` or anything with ``is_running``, ``lock``,
    ``sync`` and ``user_scn``) until it closes; returns the ticks run."""
    dt = controller.base.step_dt
    ticks, last_status = 0, None
    while viewer.is_running() and (max_ticks is None or ticks < max_ticks):
        t0 = time.perf_counter()
        if controller.tick() or ticks == 0:
            with viewer.lock():
                scene.update(viewer.user_scn)
            viewer.sync()
        status = controller.status()
        if hasattr(viewer, "set_texts") and status != last_status:
            viewer.set_texts((None, None, status, KEY_HELP))
            last_status = status
        ticks += 1
        if realtime:
            time.sleep(max(0.0, dt - (time.perf_counter() - t0)))
    return ticks


# ---------------------------------------------------------------------- policy and env
def load_policy(args, library):
    """The command line's policy with the env and transforms configs it was trained with
    (:class:`rgmt.evaluation.policies.PolicyUnderTest`)."""
    from rgmt.evaluation.policies import resolve_policies

    return resolve_policies(
        checkpoints=[args.checkpoint] if args.checkpoint else [], onnx=[args.onnx] if args.onnx else [],
        zero_policy=args.zero_policy, library=library,
    )[0]


def make_play_env(library, pol, seed: int = 0):
    from rgmt.training.environment import evaluation_env_config, make_env, nominal_transforms_config

    return make_env(library, 1, evaluation_env_config(pol.env_config), nominal_transforms_config(pol.transforms_config), device="cpu", seed=seed)


def clip_index(library, clip: str | None) -> int:
    if clip is None:
        return 0
    names = library.clip_names
    if clip in names:
        return names.index(clip)
    if clip.lstrip("-").isdigit() and 0 <= int(clip) < len(names):
        return int(clip)
    raise SystemExit(f"error: no clip {clip!r} in the motions (have {', '.join(names)})")


def record_offscreen(env, policy, clip: int, path: str, steps: int | None, ghost: bool, width: int, height: int,
                     stride: int = 1) -> Path | None:
    """The offscreen video path (rgmt.viz.render); None (and a message) without a GL backend."""
    from rgmt.viz.render import gl_available, gl_unavailable_reason, record_rollout, write_video

    if not gl_available():
        print(f"error: offscreen rendering needs an OpenGL backend (MUJOCO_GL=egl or osmesa): {gl_unavailable_reason()}",
              file=sys.stderr)
        return None
    base = getattr(env, "base_env", env)
    n = int(base.motion_library.clip_length[clip]) - 1 if steps is None else int(steps)

    def act(td):
        with set_interaction_type(InteractionType.DETERMINISTIC):
            return policy(td)

    t0 = time.perf_counter()
    frames = record_rollout(env, act, steps=n, start={"reset_clip": clip, "reset_frame": 0}, ghost=ghost,
                            width=width, height=height)
    per_frame = (time.perf_counter() - t0) / len(frames)
    print(f"rendered {len(frames)} frames at {width}x{height}, {per_frame:.3f} s a frame (rollout included)")
    return write_video(frames[:: max(1, int(stride))], path, fps=1.0 / base.step_dt / max(1, int(stride)))


def serve_web(env, pol, clip: int, ghost: bool, host: str, port: int, max_ticks: int | None = None) -> int:
    """The browser viewer (rgmt.viz.web) until Ctrl-C."""
    from rgmt.viz.web import WebViewer

    controller = PlayController(env, pol.policy, clip=clip, ghost=ghost)
    viewer = WebViewer(controller, host=host, port=port)
    print(f"serving {pol.name} on {controller.clip_name} at {viewer.url} (Ctrl-C stops)"
          + ("" if host in ("127.0.0.1", "localhost") else "; the page has no authentication"), flush=True)
    try:
        viewer.run(max_ticks=max_ticks)
    finally:
        viewer.close()
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="training checkpoint (.pt)")
    src.add_argument("--onnx", help="exported policy (.onnx, with its metadata)")
    src.add_argument("--zero-policy", action="store_true", help="a = 0: PD tracking of the reference joints")
    p.add_argument("--clip", default=None, help="clip name or index to start with (default: the first)")
    p.add_argument("--motions", nargs="+", default=None, metavar="PATH", help="motion files/folders or a library .pt (default: bundled)")
    p.add_argument("--video", default=None, metavar="OUT", help="record offscreen to OUT (.mp4/.gif) instead of opening the viewer")
    p.add_argument("--steps", type=int, default=None, help="video length in control steps (default: the clip's length)")
    p.add_argument("--no-ghost", action="store_true", help="start with the reference ghost hidden")
    p.add_argument("--width", type=int, default=1280, help="video width (default: 1280)")
    p.add_argument("--height", type=int, default=720, help="video height (default: 720)")
    p.add_argument("--stride", type=int, default=1, help="keep every N-th frame in the video (a smaller GIF; default: 1)")
    p.add_argument("--web", action="store_true", help="serve the rollout to a browser (viser) instead of a window")
    p.add_argument("--host", default="127.0.0.1", help="--web: address to bind (default: 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8080, help="--web: port (default: 8080)")
    p.add_argument("--max-ticks", type=int, default=None, help=argparse.SUPPRESS)  # tests: stop the web viewer
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.width < 16 or args.height < 16:
        p.error(f"--width and --height must be at least 16 pixels, got {args.width}x{args.height}")
    if args.stride < 1:
        p.error(f"--stride must be at least 1, got {args.stride}")
    if not 0 < args.port < 65536:
        p.error(f"--port must be in 1-65535, got {args.port}")

    from rgmt.envs.tracking_env import make_library

    library = make_library(args.motions, "cpu")
    clip = clip_index(library, args.clip)
    pol = load_policy(args, library)
    env = make_play_env(library, pol, seed=args.seed)
    try:
        if args.web:
            return serve_web(env, pol, clip, not args.no_ghost, args.host, args.port, args.max_ticks)
        video = args.video
        if video is None:
            ok, why = display_available()
            if ok:
                try:
                    import mujoco.viewer

                    controller = PlayController(env, pol.policy, clip=clip, ghost=not args.no_ghost)
                    scene = ViewerScene(controller)
                    print(f"playing {pol.name} on {controller.clip_name}; keys: {KEY_HELP}")
                    with mujoco.viewer.launch_passive(scene.model, scene.data, key_callback=controller.key_callback) as viewer:
                        run_viewer(controller, viewer, scene)
                    return 0
                except Exception as err:  # no GLFW, no usable GL context, ...
                    why = f"the interactive viewer could not open ({type(err).__name__}: {err})"
            video = "play.mp4"
            print(f"{why}. The interactive viewer needs a display; recording the rollout offscreen to {video} instead "
                  "(choose the file with --video OUT; python -m rgmt.viz.render has more options).")
        out = record_offscreen(env, pol.policy, clip, video, args.steps, not args.no_ghost, args.width, args.height,
                               args.stride)
        if out is None:
            return 2
        print(f"wrote {out} ({pol.name} on {library.clip_names[clip]})")
        return 0
    finally:
        env.close()


if __name__ == "__main__":
    from rgmt.errors import run_main

    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
