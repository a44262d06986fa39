"""Step rate of the gymnasium vector env against the TorchRL env it wraps, in the same process.

    python benchmarks/vector_env_throughput.py [--num-envs 16 256] [--steps 20] [--repeats 5] [--sync-max 32]

For each N, env-steps per second of:

* ``torchrl``       — ``G1TrackingEnv.step_and_maybe_reset`` (the baseline, ratio 1.00);
* ``vector``        — ``gymnasium.make_vec("rgmt/G1Tracking-v0", num_envs=N)``
  (:class:`rgmt.envs.G1TrackingVectorEnv`, numpy in and out, same-step autoreset);
* ``vector-torch``  — the same wrapped in :class:`rgmt.envs.TorchVectorEnv` (torch in and out);
* ``torchrl-paper`` / ``vector-paper`` — both with the paper's transform stack (``observations="paper"``);
* ``sync``          — what ``make_vec`` returned before (``vectorization_mode="sync"``: gymnasium's
  ``SyncVectorEnv`` over N one-robot envs), only for N <= ``--sync-max``.

All get the same uniform random actions in [-1, 1] from the same seed, and the env seeds match,
so ``torchrl``, ``vector`` and ``vector-torch`` simulate the same episodes (falls and resets
included) and their ratios measure the interface alone. They are timed in
alternating blocks of ``--steps`` calls, ``--repeats`` times, so machine noise hits all alike;
medians and the ratio to ``torchrl`` are printed. Numbers only, no assertions.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium
import torch
from torchrl.envs import TransformedEnv

import rgmt.envs  # noqa: F401 - registers rgmt/G1Tracking-v0
from rgmt.envs import G1TrackingEnv, TorchVectorEnv
from rgmt.envs.gym_env import ENV_ID
from rgmt.transforms import make_paper_transforms


class TorchRLRunner:
    def __init__(self, env, n: int, seed: int):
        self.env, self.n = env, n
        self.gen = torch.Generator().manual_seed(seed)
        env.set_seed(seed, static_seed=True)  # as the gym env's reset(seed=seed): the same episodes
        self.td = env.reset()

    def run(self, steps: int) -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            a = torch.rand((self.n, 29), generator=self.gen) * 2 - 1
            _, self.td = self.env.step_and_maybe_reset(self.td.set("action", a))
        return self.n * steps / (time.perf_counter() - t0)


class GymRunner:
    def __init__(self, envs, n: int, seed: int, torch_actions: bool = False):
        self.envs, self.n, self.torch_actions = envs, n, torch_actions
        self.gen = torch.Generator().manual_seed(seed)
        envs.reset(seed=seed)

    def run(self, steps: int) -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            a = torch.rand((self.n, 29), generator=self.gen) * 2 - 1  # the torchrl runner's actions
            self.envs.step(a if self.torch_actions else a.numpy())
        return self.n * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--num-envs", type=int, nargs="+", default=[16, 256])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sync-max", type=int, default=32, help="largest N for the SyncVectorEnv baseline (0: never)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (0: leave torch's default)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch threads={torch.get_num_threads()}, {args.repeats} rounds of {args.steps} calls, env-steps/s (median)")
    for n in args.num_envs:
        base = G1TrackingEnv(num_envs=n, seed=args.seed)
        paper_base = G1TrackingEnv(num_envs=n, seed=args.seed)
        runners = {
            "torchrl": TorchRLRunner(base, n, args.seed),
            "vector": GymRunner(gymnasium.make_vec(ENV_ID, num_envs=n, seed=args.seed), n, args.seed),
            "vector-torch": GymRunner(TorchVectorEnv(gymnasium.make_vec(ENV_ID, num_envs=n, seed=args.seed)), n, args.seed, True),
            "torchrl-paper": TorchRLRunner(TransformedEnv(paper_base, make_paper_transforms(paper_base, seed=1)), n, args.seed),
            "vector-paper": GymRunner(gymnasium.make_vec(ENV_ID, num_envs=n, seed=args.seed, observations="paper"), n, args.seed),
        }
        if n <= args.sync_max:
            runners["sync"] = GymRunner(gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync"), n, args.seed)
        for r in runners.values():  # warm-up
            r.run(2)
        rates: dict[str, list[float]] = {k: [] for k in runners}
        for _ in range(args.repeats):
            for k, r in runners.items():
                rates[k].append(r.run(args.steps))
        ref = statistics.median(rates["torchrl"])
        print(f"\nN = {n}")
        print(f"{'env':<14} {'steps/s':>10} {'x torchrl':>10}")
        for k, v in rates.items():
            med = statistics.median(v)
            base_k = statistics.median(rates["torchrl-paper"]) if k == "vector-paper" else ref
            note = " (x torchrl-paper)" if k == "vector-paper" else ""
            print(f"{k:<14} {med:>10,.0f} {med / base_k:>10.2f}{note}")
        for r in runners.values():
            getattr(r, "envs", getattr(r, "env", None)).close()


if __name__ == "__main__":
    main()
