"""Env throughput against raw MuJoCo stepping of the same model, in the same process.

    python benchmarks/env_throughput.py [--num-envs 64 256 1024] [--steps 20] [--repeats 5] [--threads 0]

For each N: (a) raw: N MjData of rgmt's G1, ``decimation`` mj_step calls per control step, on the
same thread pool layout the env uses, and a world whose pelvis drops below 0.45 m is put back on
the standing keyframe (one C call), so that raw stepping sees the same mix of standing and falling
robots as the env (contact-rich standing worlds cost more to step than robots lying still); (b) env:
G1TrackingEnv.step_and_maybe_reset with uniform random actions in [-1, 1] (observations, rewards,
terminations and auto-resets included). The two are timed in alternating blocks of ``--steps``
control steps, ``--repeats`` times, so that machine noise hits both alike; medians are printed
with the ratio env / raw (target: >= 0.8 at N = 256).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch

from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
from rgmt.robot import g1


class RawStepper:
    def __init__(self, num_envs: int, decimation: int, threads: int, seed: int = 0):
        self.model = model = g1.load_model()
        self.datas = [mujoco.MjData(model) for _ in range(num_envs)]
        self.key = model.key("stand").id
        for d in self.datas:
            mujoco.mj_resetDataKeyframe(model, d, self.key)
        self.rng = np.random.default_rng(seed)
        self.decimation = decimation
        self.n = num_envs
        self.chunks = [c for c in np.array_split(np.arange(num_envs), threads) if len(c)]
        self.ctrl = np.zeros((num_envs, model.nu))
        self.pool = ThreadPoolExecutor(threads)

    def _work(self, chunk) -> None:
        m = self.model
        for i in chunk:
            d = self.datas[i]
            d.ctrl[:] = self.ctrl[i]
            for _ in range(self.decimation):
                mujoco.mj_step(m, d)
            if d.qpos[2] < 0.45:
                mujoco.mj_resetDataKeyframe(m, d, self.key)

    def run(self, steps: int) -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            self.ctrl[:] = g1.DEFAULT_JOINT_POS + g1.ACTION_SCALE * self.rng.uniform(-1, 1, (self.n, self.model.nu))
            list(self.pool.map(self._work, self.chunks))
        return self.n * steps / (time.perf_counter() - t0)


class EnvStepper:
    def __init__(self, num_envs: int, threads: int, device: str, seed: int = 0):
        self.env = G1TrackingEnv(None, num_envs=num_envs, device=device, config=G1TrackingEnvConfig(num_threads=threads), seed=seed)
        self.gen = torch.Generator(device=device).manual_seed(seed)
        self.td = self.env.reset()
        self.n = num_envs
        self.resets = 0
        self.steps = 0

    def run(self, steps: int) -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            self.td.set("action", torch.rand(self.n, 29, device=self.env.device, generator=self.gen) * 2 - 1)
            out, self.td = self.env.step_and_maybe_reset(self.td)
            self.resets += int(out["next", "done"].sum())
        self.steps += steps
        return self.n * steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--steps", type=int, default=20, help="control steps per timed block")
    p.add_argument("--repeats", type=int, default=5, help="alternating blocks per variant")
    p.add_argument("--threads", type=int, default=0, help="0 = all cores")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    threads = args.threads or os.cpu_count() or 1
    print(f"rgmt env throughput | torch {torch.__version__} | mujoco {mujoco.__version__} | threads {threads} | device {args.device}")
    print(f"{'N':>6} {'raw steps/s':>12} {'env steps/s':>12} {'ratio':>6} {'resets/step':>12}")
    for n in args.num_envs:
        raw, env = RawStepper(n, g1.DECIMATION, threads), EnvStepper(n, threads, args.device)
        raw.run(3), env.run(3)  # warm-up
        env.resets = env.steps = 0
        r, e = [], []
        for _ in range(args.repeats):
            r.append(raw.run(args.steps))
            e.append(env.run(args.steps))
        ratios = [a / b for a, b in zip(e, r)]
        print(f"{n:>6} {statistics.median(r):>12.0f} {statistics.median(e):>12.0f} {statistics.median(ratios):>6.2f} "
              f"{env.resets / max(1, env.steps):>12.2f}", flush=True)
        env.env.close()
        raw.pool.shutdown()


if __name__ == "__main__":
    main()
