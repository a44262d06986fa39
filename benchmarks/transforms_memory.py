"""Memory per collected rollout step and per-step cost of the paper's transform stack.

Three stacks on the same env, identical except for how the proprio history is kept:

* ``rgmt``       — :func:`rgmt.transforms.make_paper_transforms` as the trainer builds it
  (``root_only=True``): ``ProprioHistory`` and the other actor-only outputs stored at the root
  of each collected step only;
* ``rgmt-next``  — the same transforms in TorchRL's usual layout (the default, ``root_only=False``): every
  output stored at the root and in ``"next"``;
* ``catframes``  — the history from ``UnsqueezeTransform`` + ``CatFrames(N=10, dim=-2)`` (its
  temporary key excluded), the rest as ``rgmt-next``.

Memory is measured on what a ``torchrl.collectors.Collector`` hands back (``batch.bytes() /
(T·N)``), plus the bytes of the history entries alone. Cost is the wall time of
``env.step_and_maybe_reset`` (random actions, no policy) for the base env and each stack, as a
ratio to the base env step. The mock env's step is nearly free, so there the ratio is only an
upper bound; ``--env g1`` measures against the real MuJoCo env. Numbers only, no assertions.

    python benchmarks/transforms_memory.py --num-envs 1024 [--env g1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.envs import CatFrames, Compose, ExcludeTransform, TransformedEnv, UnsqueezeTransform

from rgmt import keys as K
from rgmt.transforms import (
    CommandNoise,
    CommandWindow,
    ObservationNoise,
    TransformsConfig,
    make_paper_transforms,
)


def make_base_env(name: str, num_envs: int, device: str):
    if name == "mock":
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.mocks import MockTrackingEnv, make_library

        return MockTrackingEnv(make_library(), num_envs=num_envs, episode_length=torch.full((num_envs,), 200), device=device)
    if name == "g1":
        from rgmt.envs import G1TrackingEnv

        return G1TrackingEnv(num_envs=num_envs, device=device, seed=0)
    raise ValueError(name)


def make_stack(kind: str, base, history: int = 10, half_length: int = 10) -> Compose:
    if kind == "rgmt":
        return make_paper_transforms(base, command_noise_level=1.0, seed=0, config=TransformsConfig(root_only=True))
    if kind == "rgmt-next":
        return make_paper_transforms(base, command_noise_level=1.0, seed=0, config=TransformsConfig(root_only=False))
    if kind == "catframes":
        return Compose(
            ObservationNoise(seed=0),
            UnsqueezeTransform(dim=-2, in_keys=[K.ACTOR_PROPRIO], out_keys=["_proprio_1"]),
            CatFrames(N=history, dim=-2, in_keys=["_proprio_1"], out_keys=[K.PROPRIO_HISTORY]),
            ExcludeTransform("_proprio_1"),
            CommandWindow(getattr(base, "motion_library", None), half_length),
            CommandNoise(1.0, seed=1),
        )
    raise ValueError(kind)


def history_bytes(batch) -> int:
    total = 0
    for key in (K.PROPRIO_HISTORY, ("next", K.PROPRIO_HISTORY)):
        if key in batch.keys(True):
            total += batch.get(key).numel() * batch.get(key).element_size()
    return total


def memory_per_step(env, steps: int) -> tuple[float, float]:
    n = env.batch_size.numel()
    collector = Collector(env, None, frames_per_batch=steps * n, total_frames=steps * n)
    try:
        batch = next(iter(collector))
        frames = batch.numel()
        return batch.bytes() / frames, history_bytes(batch) / frames
    finally:
        collector.shutdown()


class StepTimer:
    """Times ``env.step_and_maybe_reset`` (fixed random action, no policy) a few steps at a time,
    so that the envs being compared can be interleaved on a busy machine."""

    def __init__(self, env, warmup: int = 3):
        self.env = env
        self.td = env.reset()
        self.action = env.action_spec.rand()
        self.times: list[float] = []
        self.run(warmup)
        self.times.clear()

    def run(self, steps: int) -> None:
        cuda = self.td.device is not None and self.td.device.type == "cuda"
        for _ in range(steps):
            self.td.set("action", self.action)
            t0 = time.perf_counter()
            _, self.td = self.env.step_and_maybe_reset(self.td)
            if cuda:
                torch.cuda.synchronize()
            self.times.append(time.perf_counter() - t0)

    @property
    def median_ms(self) -> float:
        return statistics.median(self.times) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="mock", choices=["mock", "g1"])
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=8, help="collected steps per env for the memory figure")
    ap.add_argument("--timing-steps", type=int, default=30)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (0: leave torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)  # as G1TrackingEnvConfig.torch_threads: OpenMP sync dominates small ops

    N = args.num_envs
    print(f"env={args.env} N={N} device={args.device} torch threads={torch.get_num_threads()}")
    base = make_base_env(args.env, N, args.device)
    kinds = ("rgmt", "rgmt-next", "catframes")
    envs = {kind: TransformedEnv(make_base_env(args.env, N, args.device), make_stack(kind, base)) for kind in kinds}

    timers = {"base": StepTimer(base), **{kind: StepTimer(env) for kind, env in envs.items()}}
    rounds = 5
    for _ in range(rounds):  # interleaved, so machine load hits every env alike
        for timer in timers.values():
            timer.run(max(1, args.timing_steps // rounds))
    base_ms = timers["base"].median_ms
    # memory last: a collector closes its env when it is done
    mem_base, _ = memory_per_step(base, args.steps)
    memory = {kind: memory_per_step(env, args.steps) for kind, env in envs.items()}

    print(f"\nbase env: {mem_base:,.0f} B per collected step, step_and_maybe_reset {base_ms:.3f} ms (median)")
    print(f"\n{'stack':<11} {'B/step':>9} {'history B/step':>15} {'MiB/step@1024':>15} {'step ms':>8} {'x base':>7} {'stack ms':>9}")
    for kind in kinds:
        mem, hist = memory[kind]
        ms = timers[kind].median_ms
        print(f"{kind:<11} {mem:>9,.0f} {hist:>15,.0f} {mem * 1024 / 2**20:>15.2f} {ms:>8.3f} {ms / base_ms:>7.2f} {ms - base_ms:>9.3f}")
    (ours, ours_hist), (cat, cat_hist) = memory["rgmt"], memory["catframes"]
    print(
        f"\nrgmt vs CatFrames: {ours / cat:.2f}x the bytes per collected env step "
        f"({cat - ours:,.0f} B less; {(cat - ours) * N / 2**20:.1f} MiB less per collected step of all {N} envs); "
        f"history entries {ours_hist:,.0f} vs {cat_hist:,.0f} B per env step"
    )
    print("'stack ms' = step time with the stack minus the base env's; 'x base' = ratio of step times.")

if __name__ == "__main__":
    main()
