"""Scalars to torchrl's loggers (wandb offline by default, or CSV), kept in memory for the plot."""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from pathlib import Path


def make_logger(kind: str, run_dir: Path, exp_name: str, project: str = "rgmt", wandb_mode: str = "offline"):
    """A torchrl logger, or None for ``kind="none"``."""
    if kind == "none":
        return None
    if kind == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    if kind == "wandb":
        from torchrl.record.loggers import WandbLogger

        os.environ.setdefault("WANDB_SILENT", "true")
        return WandbLogger(exp_name=exp_name, offline=wandb_mode != "online", save_dir=str(run_dir), project=project)
    raise ValueError(f"unknown logger {kind!r} (wandb, csv or none)")


class History:
    """Every logged scalar by iteration; written to ``history.json`` and plotted at the end."""

    def __init__(self):
        self.data: dict[str, list[tuple[int, float]]] = defaultdict(list)

    def add(self, step: int, scalars: dict[str, float]) -> None:
        for k, v in scalars.items():
            if v is not None and math.isfinite(float(v)):
                self.data[k].append((int(step), float(v)))

    def last(self, key: str, default=float("nan")) -> float:
        return self.data[key][-1][1] if self.data.get(key) else default

    def first(self, key: str, default=float("nan")) -> float:
        return self.data[key][0][1] if self.data.get(key) else default

    def state_dict(self) -> dict:
        return {k: list(v) for k, v in self.data.items()}

    def load_state_dict(self, state: dict) -> None:
        self.data = defaultdict(list, {k: [tuple(x) for x in v] for k, v in state.items()})

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.state_dict()))


def plot_learning_curves(history: History, path: Path, keys: list[str] | None = None) -> Path | None:
    """A PNG grid of the main curves (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = keys or [
        "train/reward", "train/episode_length", "train/success", "reward/body_pos",
        "reward/anchor_pos", "reward/body_lin_vel", "loss/critic", "ppo/kl", "ppo/lr", "policy/std",
        "recovery/success_rate", "perf/env_steps_per_s",
    ]
    keys = [k for k in keys if history.data.get(k)]
    if not keys:
        return None
    cols = 4
    rows = math.ceil(len(keys) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), squeeze=False)
    for ax, k in zip(axes.flat, keys):
        xs, ys = zip(*history.data[k])
        ax.plot(xs, ys, lw=1.2)
        ax.set_title(k, fontsize=9)
        ax.set_xlabel("iteration", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
