"""Deployment latency of the deterministic actor: batch 1, ONE CPU thread, against the 20 ms budget.

The G1 runs the policy at 50 Hz, so one forward pass has at most 20 ms (and in practice shares the
control computer with state estimation and the PD loop). For each actor variant this times one
observation → mean action on a single thread (``torch.set_num_threads(1)``; onnxruntime with
``intra_op_num_threads = inter_op_num_threads = 1``), three ways:

* ``torch``: the plain-tensor ``DeterministicActor`` (eager, ``no_grad``), what export traces;
* ``torchrl``: the TensorDict actor (``ProbabilisticActor``: backbone, scale, distribution and
  log-prob, deterministic interaction), what the trainer and the evaluation rollouts call;
* ``onnxruntime``: the ``rgmt.modules.export.export_onnx`` file (exported to a temporary folder).

The input is a real observation of a one-world env (``make_env``, as the trainer builds it). After
``--warmup`` calls, ``--iters`` calls are timed one by one; the table gives the median and p99 in
ms per call, the median's share of the 20 ms budget, and the ONNX output's largest deviation from
torch. Numbers only, no assertions.

    python benchmarks/inference_latency.py                         # paper-size model, 4 variants
    python benchmarks/inference_latency.py --checkpoint runs/x/checkpoints/last.pt
    python benchmarks/inference_latency.py --preset cpu --arch full mlp --iters 2000
"""

from __future__ import annotations

import argparse
import copy
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import InteractionType, set_interaction_type

from rgmt.evaluation.policies import build_actor, load_checkpoint_policy
from rgmt.modules import DeterministicActor, parameter_counts
from rgmt.modules.export import export_onnx
from rgmt.motion.library import MotionLibrary
from rgmt.training.config import PRESETS, TrainConfig
from rgmt.training.environment import make_env

VARIANTS = {
    "full": ("causal_transformer", "cross_attention"),
    "selfattn": ("causal_transformer", "self_attention"),
    "cnn": ("cnn", "cross_attention"),
    "mlp": ("mlp", "mlp"),
}
BUDGET_MS = 20.0  # 50 Hz control


def time_calls(fn, iters: int, warmup: int, warmup_s: float = 0.5) -> tuple[float, float]:
    """(median, p99) in ms over ``iters`` individually timed calls, after ``warmup`` calls and at
    least ``warmup_s`` seconds of calls (the first calls of a process are slower for a while)."""
    end = time.perf_counter() + warmup_s
    done = 0
    while done < warmup or time.perf_counter() < end:
        fn()
        done += 1
    times = np.empty(iters)
    for i in range(iters):
        t0 = time.perf_counter_ns()
        fn()
        times[i] = time.perf_counter_ns() - t0
    times *= 1e-6
    return float(statistics.median(times)), float(np.percentile(times, 99))


def ort_session(path: str):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(path, sess_options=so, providers=["CPUExecutionProvider"])


def build(cfg: TrainConfig, variant: tuple[str, str], env):
    """An untrained actor of ``variant`` (history encoder, command encoder) for ``env``'s specs."""
    cfg = copy.deepcopy(cfg)
    cfg.arch.history_encoder, cfg.arch.command_encoder = variant
    return build_actor(cfg, env).eval()


def bench_variant(name: str, actor, td, args, tmp: Path) -> list[tuple]:
    plain = DeterministicActor(actor).eval()
    tensors = tuple(td[k] for k in plain.input_names)
    rows = []
    with torch.no_grad():
        ref = plain(*tensors)
        rows.append((name, "torch", *time_calls(lambda: plain(*tensors), args.iters, args.warmup), 0.0))
        with set_interaction_type(InteractionType.DETERMINISTIC):
            td_in = td.clone()
            out = actor(td_in)
            dev = float((out["action"] - ref).abs().max())
            rows.append((name, "torchrl", *time_calls(lambda: actor(td_in), args.iters, args.warmup), dev))
    if not args.no_onnx:
        try:
            sess = ort_session(export_onnx(actor, tmp / f"{name}.onnx", example=tensors))
        except ImportError as err:
            warnings.warn(f"onnxruntime unavailable, skipping: {err}", stacklevel=1)
            return rows
        feeds = {k: t.numpy() for k, t in zip(plain.input_names, tensors)}
        dev = float(np.abs(sess.run(None, feeds)[0] - ref.numpy()).max())
        rows.append((name, "onnxruntime", *time_calls(lambda: sess.run(None, feeds), args.iters, args.warmup), dev))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default=None, help="trainer checkpoint: its config and actor weights "
                        "(then --arch and --preset are ignored)")
    parser.add_argument("--preset", default="none", choices=["none", *sorted(PRESETS)],
                        help="model sizes of a training preset (default none: the paper-size ModelConfig)")
    parser.add_argument("--arch", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), help="variants to time")
    parser.add_argument("--iters", type=int, default=500, help="timed calls per variant and backend")
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--no-onnx", action="store_true", help="skip the onnxruntime backend")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    loaded = None
    library = MotionLibrary.bundled()
    if args.checkpoint:
        loaded = load_checkpoint_policy(args.checkpoint, library=library)
        cfg = loaded.config
        arch = (cfg.arch.history_encoder, cfg.arch.command_encoder)
        name = next((k for k, v in VARIANTS.items() if v == arch), "+".join(arch))
        variants = {name: arch}
        source = f"checkpoint {args.checkpoint} (iteration {loaded.iteration})"
    else:
        cfg = TrainConfig()
        if args.preset != "none":
            PRESETS[args.preset](cfg)
        variants = {k: VARIANTS[k] for k in args.arch}
        source = f"untrained, ModelConfig of preset {args.preset!r}" if args.preset != "none" else "untrained, paper-size ModelConfig"
    # the observation specs and a real observation of one world (the clips do not change the shapes)
    env = make_env(library, 1, cfg.env, cfg.transforms, device="cpu", seed=args.seed)
    td = env.reset()

    versions = f"torch {torch.__version__}"
    try:
        import onnxruntime

        versions += f", onnxruntime {onnxruntime.__version__}"
    except ImportError:
        pass
    m = cfg.model
    print(f"{versions}; torch threads {torch.get_num_threads()}, onnxruntime intra/inter-op threads 1/1")
    print(f"model: {source}; n_embd {m.n_embd}, actor head {m.actor_hidden}; "
          f"K+1 = {cfg.transforms.history_length}, 2L+1 = {2 * cfg.transforms.window_half_length + 1}")
    print(f"batch 1, {args.warmup} warm-up + {args.iters} timed calls each; budget {BUDGET_MS:g} ms (50 Hz)\n")
    print(f"{'variant':<9} {'backend':<12} {'params':>9} {'median_ms':>10} {'p99_ms':>8} {'budget_used':>12} {'max|Δa|':>9}")
    with tempfile.TemporaryDirectory(prefix="rgmt_latency_") as tmp:
        for name, variant in variants.items():
            actor = loaded.actor if loaded is not None else build(cfg, variant, env)
            params = parameter_counts(actor)["actor"]
            for vname, backend, med, p99, dev in bench_variant(name, actor, td, args, Path(tmp)):
                print(f"{vname:<9} {backend:<12} {params:>9,} {med:>10.3f} {p99:>8.3f} "
                      f"{100 * med / BUDGET_MS:>11.1f}% {dev:>9.1e}", flush=True)
    env.close()


if __name__ == "__main__":
    main()
