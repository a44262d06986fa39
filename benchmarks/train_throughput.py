"""Training throughput at a preset: collection alone, a full PPO iteration, and the time split.

    python benchmarks/train_throughput.py [--preset cpu] [--num-envs N] [--iterations 3] [--device cuda]

Prints env-steps/s of (a) the torchrl Collector alone, (b) a full iteration (collect + GAE +
epochs of minibatch updates), and the split of one iteration between simulation (env step incl.
transforms), policy inference during collection, and learning.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch
from tensordict.nn import InteractionType, set_interaction_type

from rgmt.training import Trainer, TrainConfig, parse_config


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="cpu")
    p.add_argument("--num-envs", type=int, default=None)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    extra = ["--preset", args.preset, "--device", args.device, "--run.logger", "none", "--run.progress", "false",
             "--run-dir", tempfile.mkdtemp(prefix="rgmt-bench-")]
    if args.num_envs:
        extra += ["--run.num_envs", str(args.num_envs)]
    cfg, _ = parse_config(extra, TrainConfig())
    tr = Trainer(cfg, quiet=True)
    n, T = cfg.run.num_envs, cfg.ppo.steps_per_env
    print(f"rgmt train throughput | preset {args.preset} | {n} envs x {T} steps | device {args.device} | torch threads {torch.get_num_threads()}")

    it = iter(tr.collector)
    next(it)  # warm-up
    t0 = time.perf_counter()
    batches = [next(it) for _ in range(args.iterations)]
    collect = (time.perf_counter() - t0) / args.iterations
    t0 = time.perf_counter()
    for b in batches:
        tr.update(b)
    learn = (time.perf_counter() - t0) / args.iterations

    # split of collection: policy forward vs env step (same loop the collector runs)
    env, actor = tr.env, tr.actor
    td = env.reset()
    t_policy = t_env = 0.0
    with torch.no_grad(), set_interaction_type(InteractionType.RANDOM):
        for _ in range(T):
            s = time.perf_counter()
            td = actor(td)
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            t_policy += time.perf_counter() - s
            s = time.perf_counter()
            out, td = env.step_and_maybe_reset(td)
            t_env += time.perf_counter() - s
    frames = n * T
    total = collect + learn
    print(f"collection alone      : {frames / collect:9.0f} env-steps/s ({collect:.2f} s per iteration)")
    print(f"full PPO iteration    : {frames / total:9.0f} env-steps/s ({total:.2f} s per iteration)")
    print(f"split of an iteration : simulation {100 * t_env / (t_env + t_policy) * collect / total:5.1f} %  "
          f"policy inference {100 * t_policy / (t_env + t_policy) * collect / total:5.1f} %  learning {100 * learn / total:5.1f} %")
    tr.collector.shutdown()


if __name__ == "__main__":
    main()
