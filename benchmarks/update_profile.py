"""Where a PPO update's time goes, and what the exact KL from the loss's own pass saves.

    python benchmarks/update_profile.py [--preset cpu] [--repeats 2] [training flags...]

Collects one batch with the preset's trainer, then times the pieces of ``Trainer.update``
(GAE, minibatch indexing, loss forward, backward, optimiser step, normaliser update) and, in the
same process, the separate actor pass per minibatch that measuring the KL used to cost
(``rgmt.objectives.measure_kl``), printed as a ratio to the update without it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time

import torch

from rgmt.modules import update_normalizers
from rgmt.objectives import measure_kl
from rgmt.training import Trainer, TrainConfig, parse_config


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=2)
    args, rest = p.parse_known_args(argv)
    cfg, _ = parse_config(["--run.logger", "none", "--run.progress", "false", "--run.evaluate", "false",
                           "--run-dir", tempfile.mkdtemp(prefix="rgmt-prof-")] + rest, TrainConfig())
    tr = Trainer(cfg, quiet=True)
    ppo = cfg.ppo
    batch = next(iter(tr.collector))
    times: dict[str, float] = {}

    def timed(key, fn):
        t0 = time.perf_counter()
        out = fn()
        if tr.device.type == "cuda":
            torch.cuda.synchronize()
        times[key] = times.get(key, 0.0) + time.perf_counter() - t0
        return out

    for _ in range(args.repeats):
        with torch.no_grad():
            timed("GAE", lambda: tr.gae(batch))
        flat = batch.reshape(-1)
        mb = flat.numel() // ppo.minibatches
        for _ in range(ppo.epochs):
            perm = torch.randperm(flat.numel(), device=flat.device)
            for j in range(ppo.minibatches):
                m = timed("minibatch indexing", lambda: flat[perm[j * mb:(j + 1) * mb]])
                timed("separate KL pass (removed)", lambda: measure_kl(tr.actor, m, m.numel()))
                out = timed("loss forward (incl. KL)", lambda: tr.loss(m))
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                tr.optimizer.zero_grad(set_to_none=True)
                timed("backward", total.backward)
                timed("clip + optimiser step", lambda: (torch.nn.utils.clip_grad_norm_(tr.params, ppo.max_grad_norm), tr.optimizer.step()))
        timed("normaliser update", lambda: update_normalizers(tr.actor, tr.critic, tensordict=flat))
    removed = times.pop("separate KL pass (removed)") / args.repeats
    update = sum(times.values()) / args.repeats
    print(f"rgmt update profile | {cfg.run.num_envs} envs x {ppo.steps_per_env} steps, {ppo.epochs} epochs x {ppo.minibatches} "
          f"minibatches | device {tr.device} | torch threads {torch.get_num_threads()}")
    for k, v in times.items():
        print(f"  {k:26s} {v / args.repeats:7.3f} s  {100 * v / args.repeats / update:5.1f} %")
    print(f"  {'update':26s} {update:7.3f} s")
    print(f"separate KL pass: {removed:.3f} s per update; update with it / without it = {(update + removed) / update:.2f}")
    tr.collector.shutdown()


if __name__ == "__main__":
    main(sys.argv[1:])
