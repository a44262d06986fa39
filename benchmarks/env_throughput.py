"""Env throughput against raw MuJoCo stepping of the same model, in the same process.

    python benchmarks/env_throughput.py [--num-envs 64 256 1024] [--steps 100] [--threads 0]

For each N: (a) raw: N MjData of rgmt's G1, ``decimation`` mj_step calls per control step, on the
same thread pool layout the env uses, nothing else; (b) env: G1TrackingEnv.step with random
actions (observations, rewards, terminations, auto-resets included, via ``step_and_maybe_reset``).
Prints env-steps/s for both and the ratio env/raw (target: >= 0.8 at N = 256).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch

from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
from rgmt.robot import g1


def raw_mujoco(num_envs: int, steps: int, decimation: int, threads: int, seed: int = 0) -> float:
    model = g1.load_model()
    datas = [mujoco.MjData(model) for _ in range(num_envs)]
    for d in datas:
        mujoco.mj_resetDataKeyframe(model, d, model.key("stand").id)
    rng = np.random.default_rng(seed)
    scale = g1.ACTION_SCALE
    chunks = [c for c in np.array_split(np.arange(num_envs), threads) if len(c)]
    ctrl = np.zeros((num_envs, model.nu))

    def work(chunk):
        for i in chunk:
            d = datas[i]
            d.ctrl[:] = ctrl[i]
            for _ in range(decimation):
                mujoco.mj_step(model, d)

    with ThreadPoolExecutor(threads) as pool:
        def one_step():
            ctrl[:] = g1.DEFAULT_JOINT_POS + scale * rng.uniform(-1, 1, (num_envs, model.nu))
            list(pool.map(work, chunks))

        for _ in range(5):
            one_step()
        t0 = time.perf_counter()
        for _ in range(steps):
            one_step()
        return num_envs * steps / (time.perf_counter() - t0)


def env_steps(num_envs: int, steps: int, threads: int, device: str, seed: int = 0) -> tuple[float, dict]:
    cfg = G1TrackingEnvConfig(num_threads=threads)
    env = G1TrackingEnv(None, num_envs=num_envs, device=device, config=cfg, seed=seed)
    gen = torch.Generator(device=device).manual_seed(seed)
    td = env.reset()

    def policy(td):
        return td.set("action", torch.rand(num_envs, 29, device=device, generator=gen) * 2 - 1)

    for _ in range(5):
        _, td = env.step_and_maybe_reset(policy(td))
    resets = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        out, td = env.step_and_maybe_reset(policy(td))
        resets += int(out["next", "done"].sum())
    rate = num_envs * steps / (time.perf_counter() - t0)
    env.close()
    return rate, {"resets_per_step": resets / steps}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--threads", type=int, default=0, help="0 = all cores")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    threads = args.threads or os.cpu_count() or 1
    print(f"rgmt env throughput | torch {torch.__version__} | mujoco {mujoco.__version__} | threads {threads} | device {args.device}")
    print(f"{'N':>6} {'raw steps/s':>12} {'env steps/s':>12} {'ratio':>6} {'resets/step':>12}")
    for n in args.num_envs:
        raw = raw_mujoco(n, args.steps, g1.DECIMATION, threads)
        env, extra = env_steps(n, args.steps, threads, args.device)
        print(f"{n:>6} {raw:>12.0f} {env:>12.0f} {env / raw:>6.2f} {extra['resets_per_step']:>12.2f}", flush=True)


if __name__ == "__main__":
    main()
