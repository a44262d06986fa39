"""Parameter counts and CPU forward latency of the actor variants (deterministic, no grad).

For each variant — full (causal transformer + cross-attention, the paper's), selfattn (self-attention
command encoder ablation), cnn (CNN history encoder ablation), mlp (plain-MLP baseline) — prints the
actor / critic parameter counts and the median latency at batch 1 (one robot, deployment) and batch
4096 (rollout collection), both through the TorchRL actor (tensordict in, tensordict out) and through
the plain-tensor ``DeterministicActor`` that is exported. Numbers only, no assertions.

    python benchmarks/modules_latency.py --threads 1
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Composite, Unbounded

from rgmt import keys as K
from rgmt.modules import DeterministicActor, make_actor_critic, parameter_counts

VARIANTS = {
    "full": ("causal_transformer", "cross_attention"),
    "selfattn": ("causal_transformer", "self_attention"),
    "cnn": ("cnn", "cross_attention"),
    "mlp": ("mlp", "mlp"),
}


def make_spec(history: int, window: int, privileged: int) -> Composite:
    return Composite(
        {
            K.PROPRIO_HISTORY: Unbounded((history, K.PROPRIO_DIM)),
            K.COMMAND_WINDOW: Unbounded((window, K.COMMAND_DIM)),
            K.COMMAND_WINDOW_MASK: Unbounded((window,), dtype=torch.bool),
            K.ACTOR_PROPRIO: Unbounded((K.PROPRIO_DIM,)),
            K.PROPRIO: Unbounded((K.PROPRIO_DIM,)),
            K.COMMAND: Unbounded((K.COMMAND_DIM,)),
            K.PRIVILEGED: Unbounded((privileged,)),
        }
    )


def batch(spec: Composite, n: int) -> TensorDict:
    td = TensorDict({k: torch.randn(n, *spec[k].shape) for k in spec.keys() if k != K.COMMAND_WINDOW_MASK}, [n])
    td[K.COMMAND_WINDOW_MASK] = torch.ones(n, *spec[K.COMMAND_WINDOW_MASK].shape, dtype=torch.bool)
    return td


def median_ms(fn, iters: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(iters):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 4096])
    parser.add_argument("--iters-small", type=int, default=200, help="timed iterations at batch <= 64")
    parser.add_argument("--iters-large", type=int, default=10, help="timed iterations at larger batches")
    parser.add_argument("--history", type=int, default=10, help="K + 1")
    parser.add_argument("--window", type=int, default=21, help="2L + 1")
    parser.add_argument("--privileged", type=int, default=130)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    spec = make_spec(args.history, args.window, args.privileged)
    action_spec = Unbounded((K.NUM_ACTIONS,))
    print(f"torch {torch.__version__}, threads={torch.get_num_threads()}, K+1={args.history}, 2L+1={args.window}")
    header = f"{'variant':<9} {'hist_enc':>9} {'cmd_enc':>9} {'head':>8} {'actor':>9} {'critic':>8}"
    for b in args.batch_sizes:
        header += f" {'td@' + str(b):>11} {'plain@' + str(b):>11}"
    print(header + "   (latency: median ms per forward)")
    for name in args.variants:
        actor, critic = make_actor_critic(spec, action_spec, *VARIANTS[name])
        actor.eval()
        plain = DeterministicActor(actor).eval()
        c = parameter_counts(actor, critic)
        row = (
            f"{name:<9} {c['history_encoder']:>9,} {c['command_encoder']:>9,} {c['actor_head']:>8,}"
            f" {c['actor']:>9,} {c['critic']:>8,}"
        )
        for b in args.batch_sizes:
            td = batch(spec, b)
            tensors = [td[k] for k in plain.input_names]
            iters = args.iters_small if b <= 64 else args.iters_large
            with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
                t_td = median_ms(lambda: actor(td), iters)
                t_plain = median_ms(lambda: plain(*tensors), iters)
            row += f" {t_td:>11.3f} {t_plain:>11.3f}"
        print(row, flush=True)


if __name__ == "__main__":
    main()
