"""Checkpoint averaging: the mean of a run's last policies, a steadier policy than any one of them.

Late in a run at the ``cpu`` preset's KL target the policy moves a lot between checkpoints (clip
fraction ~0.4): on held-out walks one checkpoint held 47 % of the segments and the one 100
iterations before it 59 %. Averaging the weights of checkpoints along one trajectory (stochastic
weight averaging, Izmailov et al., *Averaging Weights Leads to Wider Optima and Better
Generalization*, UAI 2018) keeps what they share and cancels much of that jitter, without
choosing one checkpoint on the validation set. ``docs/results/walking-corpus.md`` has the
measurement.

What is averaged: every floating-point weight of the actor and the critic. What is not: the
observation normalisers' running statistics (``RunningNorm``'s ``mean``/``var``/``count``), which
are a record of the data rather than learned, and are taken from the newest checkpoint, as are
the config and the training history (so its samples and hours are the newest's). The result has
no optimiser or RNG state: it evaluates, plays, exports, releases and fine-tunes
(``--run.init_from``), but it cannot be resumed.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from rgmt.errors import CheckpointError, require_file
from rgmt.training.checkpoint import file_sha256, load_checkpoint, training_cost

# what makes two checkpoints the same policy: the network and what it observes
SAME_SECTIONS = ("arch", "model", "transforms")
KEPT_FROM_NEWEST = ("config", "iteration", "history", "world_size", "parameter_counts", "pretraining", "interface")
NORM_BUFFERS = ("mean", "var", "count")


def running_statistics(state: dict[str, torch.Tensor]) -> set[str]:
    """Keys of the normalisers' running statistics: a prefix holding ``mean``, ``var`` and a
    0-dim ``count`` (``rgmt.modules.normalization.RunningNorm``'s buffers)."""
    prefixes = {k.rsplit(".", 1)[0] for k in state if k.rsplit(".", 1)[-1] == "count" and state[k].dim() == 0}
    return {f"{p}.{b}" for p in prefixes if all(f"{p}.{b}" in state for b in NORM_BUFFERS) for b in NORM_BUFFERS}


def average_state(states: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The mean of state dicts of one network; running statistics and integer tensors from the last."""
    newest = states[-1]
    keep = running_statistics(newest)
    out = {}
    for k, v in newest.items():
        if k in keep or not v.is_floating_point():
            out[k] = v.clone()
        else:
            out[k] = torch.stack([s[k].to(torch.float64) for s in states]).mean(0).to(v.dtype)
    return out


def _check_compatible(paths: list[Path], ckpts: list[dict]) -> None:
    first = ckpts[0]
    for path, c in zip(paths[1:], ckpts[1:]):  # each has config and actor (average_checkpoints checked)
        differ = [s for s in SAME_SECTIONS if c["config"].get(s) != first["config"].get(s)]
        if differ:
            raise ValueError(f"{path} and {paths[0]}: other {', '.join(differ)} config; only checkpoints of one "
                             "policy (network and observations) can be averaged")
        for net in ("actor", "critic"):
            a, b = first.get(net) or {}, c.get(net) or {}
            shapes = {k: tuple(v.shape) for k, v in a.items()}, {k: tuple(v.shape) for k, v in b.items()}
            if shapes[0] != shapes[1]:
                bad = sorted(set(shapes[0]) ^ set(shapes[1])) or [k for k in shapes[0] if shapes[0][k] != shapes[1][k]]
                raise ValueError(f"{path} and {paths[0]}: their {net} weights differ ({', '.join(bad[:4])})")


def average_checkpoints(paths: list[str | Path]) -> dict:
    """One checkpoint whose actor and critic are the mean of ``paths``' (ordered by the samples
    they were trained with, so a fine-tuned run's checkpoints follow its start's; the newest gives
    config, history and normaliser statistics); ``averaged`` records the sources."""
    if len(paths) < 2:
        raise ValueError("averaging needs at least two checkpoints")
    paths = [require_file(p, "checkpoint") for p in paths]  # every typo before the first (slow) load
    ckpts = [load_checkpoint(p, require=("config", "actor", "iteration")) for p in paths]
    for p, c in zip(paths, ckpts):
        if "averaged" in c or "release" in c:
            raise CheckpointError(p, "already an averaged or released policy", "average the run's own checkpoints")
    samples = [training_cost(c)[0] for c in ckpts]
    order = sorted(range(len(ckpts)), key=lambda i: samples[i])
    paths, ckpts, samples = [paths[i] for i in order], [ckpts[i] for i in order], [samples[i] for i in order]
    if len(set(samples)) < len(samples):
        dup = sorted({str(paths[i]) for i in range(len(paths)) if samples.count(samples[i]) > 1})
        raise ValueError(f"checkpoints trained with the same number of samples (the same one twice?): {', '.join(dup)}")
    its = [int(c["iteration"]) for c in ckpts]
    _check_compatible(paths, ckpts)
    newest = ckpts[-1]
    out = {k: newest[k] for k in KEPT_FROM_NEWEST if k in newest}
    out["actor"] = average_state([c["actor"] for c in ckpts])
    if all("critic" in c for c in ckpts):
        out["critic"] = average_state([c["critic"] for c in ckpts])
    out["averaged"] = {"iterations": its, "checkpoints": [{"path": str(p), "iteration": i, "samples": n, "sha256": file_sha256(p)}
                                                          for p, i, n in zip(paths, its, samples)]}
    return out


def mean_curve(curves: list[list[dict]], metric: str = "success") -> list[dict]:
    """One curve whose ``metric`` at each iteration is the mean over ``curves`` (iterations that
    every curve has): how a release chosen under two protocols at once (nominal and perturbed)
    weighs them, equally."""
    by_it = [{int(r["iteration"]): float(r[metric]) for r in c if metric in r} for c in curves]
    common = sorted(set.intersection(*(set(b) for b in by_it))) if by_it else []
    return [{"iteration": it, metric: sum(b[it] for b in by_it) / len(by_it)} for it in common]


def best_window(curve: list[dict], size: int, metric: str = "success") -> list[int]:
    """Iterations of the ``size`` consecutive validation checkpoints with the highest mean ``metric``.

    The release rule of ``docs/results/walking-corpus.md``, fixed before a lineage is scored: the
    window is chosen on the validation curve (``benchmarks/validation_curve.py``'s rows), then
    its average is scored on fresh seeds. Consecutive means evenly spaced at the curve's step; a
    window across a missing checkpoint is not one. Of equal means, the later window wins (more
    training, the same score). A row without ``metric`` (NaN) cannot be in the window.
    """
    if size < 2:
        raise ValueError(f"a window averages at least two checkpoints, got {size}")
    rows = sorted((int(r["iteration"]), float(r[metric])) for r in curve if metric in r)
    steps = [b[0] - a[0] for a, b in zip(rows, rows[1:])]
    step = min(steps, default=0)
    best, best_mean = None, float("-inf")
    for i in range(len(rows) - size + 1):
        window = rows[i:i + size]
        values = [v for _, v in window]
        if any(steps[j] != step for j in range(i, i + size - 1)) or any(math.isnan(v) for v in values):
            continue
        mean = sum(values) / size
        if mean >= best_mean - 1e-9:  # equal up to float rounding: the later
            best, best_mean = [it for it, _ in window], mean
    if best is None:
        raise ValueError(f"no {size} evenly spaced validation checkpoints with a {metric} among "
                         f"{len(rows)} rows (iterations {[it for it, _ in rows]})")
    return best
