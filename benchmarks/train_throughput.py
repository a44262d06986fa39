"""Training throughput at a preset: collection alone, a full PPO iteration, and the time split.

    python benchmarks/train_throughput.py [--preset cpu] [--num-envs N] [--iterations 3] [--device cuda] [CONFIG OVERRIDES]

Any further arguments are recipe config overrides, e.g. ``--env.sim mujoco_threads`` (the reference
simulator backend) to compare against the default.

Data parallel: under ``torchrun --nproc_per_node K`` every rank runs ``--num-envs`` envs and the
figures are the job's (K x the envs, timed by the slowest rank), e.g. on 2 cores at 256 envs in all:

    OMP_NUM_THREADS=1 torchrun --standalone --nproc_per_node 2 benchmarks/train_throughput.py --num-envs 128 \
        --run.torch_threads 1 --env.num_threads 1
    python benchmarks/train_throughput.py --num-envs 256 --run.torch_threads 2 --env.num_threads 2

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
from rgmt.training.placement import to_learner


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="cpu")
    p.add_argument("--num-envs", type=int, default=None)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--device", default="cpu")
    args, overrides = p.parse_known_args()
    extra = ["--preset", args.preset, "--device", args.device, "--run.logger", "none", "--run.progress", "false",
             "--run-dir", tempfile.mkdtemp(prefix="rgmt-bench-")]
    if args.num_envs:
        extra += ["--run.num_envs", str(args.num_envs)]
    cfg, _ = parse_config(extra + overrides, TrainConfig())
    tr = Trainer(cfg, quiet=True)
    n, T = cfg.run.num_envs, cfg.ppo.steps_per_env
    world = tr.dist.world_size
    if tr.dist.is_main:
        print(f"rgmt train throughput | preset {args.preset} | {n} envs x {T} steps | device {args.device} | sim {cfg.env.sim} | torch threads {torch.get_num_threads()}"
              + (f" | {world} ranks x {n} envs" if world > 1 else ""))

    def sync():  # CUDA work is asynchronous: wait for it before reading a clock
        if torch.cuda.is_available() and torch.device(args.device).type == "cuda":
            torch.cuda.synchronize()

    it = iter(tr.collector)
    next(it)  # warm-up
    sync()
    tr.dist.barrier()
    t0 = time.perf_counter()
    batches = [next(it) for _ in range(args.iterations)]
    sync()
    collect = (time.perf_counter() - t0) / args.iterations
    tr.dist.barrier()
    t0 = time.perf_counter()
    for b in batches:
        tr.update(to_learner(b, tr.placement))
    sync()
    learn = (time.perf_counter() - t0) / args.iterations

    # split of collection: policy forward vs env step (same loop the collector runs)
    env, actor = tr.env, tr.policy_on_env_device()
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
            sync()
            t_env += time.perf_counter() - s
    if world > 1:  # the job advances at its slowest rank's pace
        collect, learn, t_env, t_policy = (max(x) for x in zip(*tr.dist.all_gather((collect, learn, t_env, t_policy))))
    frames = n * T * world
    total = collect + learn
    if not tr.dist.is_main:
        tr.collector.shutdown()
        tr.dist.close()
        return
    print(f"collection alone      : {frames / collect:9.0f} env-steps/s ({collect:.2f} s per iteration)")
    print(f"full PPO iteration    : {frames / total:9.0f} env-steps/s ({total:.2f} s per iteration)")
    print(f"split of an iteration : simulation {100 * t_env / (t_env + t_policy) * collect / total:5.1f} %  "
          f"policy inference {100 * t_policy / (t_env + t_policy) * collect / total:5.1f} %  learning {100 * learn / total:5.1f} %")
    tr.collector.shutdown()
    tr.dist.close()


if __name__ == "__main__":
    main()
