"""Seconds a frame of rgmt.viz.render.RolloutRenderer, by size, with the G1's meshes and with the
simulated model's primitives (the reference ghost drawn in both), in one process.

    MUJOCO_GL=egl python benchmarks/render_frame.py --frames 20
"""

from __future__ import annotations

import argparse
import time

SIZES = ((1280, 720), (640, 360), (384, 216))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=20)
    args = p.parse_args(argv)
    from rgmt.envs import G1TrackingEnv
    from rgmt.viz import RolloutRenderer, gl_backend

    env = G1TrackingEnv(None, num_envs=1, seed=0)
    env.reset()
    print(f"GL backend: {gl_backend()}")
    print(f"{'size':>10} {'meshes s/frame':>15} {'primitives s/frame':>19} {'ratio':>6}")
    for w, h in SIZES:
        t = {}
        for meshes in (True, False):
            with RolloutRenderer(env, width=w, height=h, meshes=meshes) as r:
                r.render()
                t0 = time.perf_counter()
                for _ in range(args.frames):
                    r.render()
                t[meshes] = (time.perf_counter() - t0) / args.frames
        print(f"{w:>5}x{h:<4} {t[True]:>15.3f} {t[False]:>19.3f} {t[True] / t[False]:>6.2f}")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
