"""How long a policy takes to load: ``rgmt.load_policy`` (from the checkpoint's recorded interface)
against the path before it (a bundled motion library and a one-env env built to learn the shapes),
in the same process, each timed over repeats after one warm-up.

    python benchmarks/policy_load.py                       # every shipped release
    python benchmarks/policy_load.py --checkpoint runs/x/checkpoints/last.pt --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def legacy_load(path: str):
    from rgmt.evaluation.policies import legacy_interface
    from rgmt.policy import build_policy
    from rgmt.training.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path)
    actor = build_policy(legacy_interface(path, ckpt), ckpt["config"])
    actor.load_state_dict(ckpt["actor"])
    return actor.eval()


def timed(fn, repeats: int) -> float:
    fn()  # warm-up: imports, first allocations
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", nargs="+", default=None)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    import rgmt

    paths = args.checkpoint or sorted(str(q.relative_to(REPO)) for q in (REPO / "pretrained").rglob("policy.pt"))
    print(f"{'checkpoint':55s} {'load_policy':>12s} {'env path':>10s} {'ratio':>7s}")
    for path in paths:
        new = timed(lambda: rgmt.load_policy(path), args.repeats)
        old = timed(lambda: legacy_load(path), args.repeats)
        print(f"{path:55s} {new * 1e3:9.1f} ms {old * 1e3:7.1f} ms {old / new:6.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
