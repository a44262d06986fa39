"""Robustness to corrupted references: metrics against the command-noise level, per policy.

The paper's robustness figure evaluates trackers under command noise from 0 to 1500 % of its
Table I (level 0.0 … 15.0, :class:`rgmt.transforms.CommandNoise`) and plots E_MPJPE, E_vel and
E_acc (and success) against the level, one line per policy. :func:`noise_sweep` produces those
rows; :func:`plot_sweep` the figure.
"""

from __future__ import annotations

import copy
import csv
from pathlib import Path
from typing import Sequence

from rgmt.evaluation.peers.base import evaluate_peer
from rgmt.evaluation.report import flat_intervals
from rgmt.evaluation.rollout import METRICS, EvaluationConfig, evaluate

PAPER_LEVELS = (0.0, 1.0, 2.0, 5.0, 10.0, 15.0)  # 0 … 1500 %
_LABELS = {"success": "success rate (%)", "survival": "segment tracked before a fall (%)", "mpjpe_mm": "E_MPJPE (mm)", "mpkpe_mm": "E_MPKPE (mm)",
           "vel_mm_per_frame": "E_vel (mm/frame)", "acc_mm_per_frame2": "E_acc (mm/frame²)", "heading_deg": "E_yaw (degrees)"}


def noise_sweep(policies: Sequence, library, levels: Sequence[float] = PAPER_LEVELS, config: EvaluationConfig | None = None,
                device: str = "cpu", progress=None) -> list[dict]:
    """One row per (policy, level): the aggregate metrics (mean ± std over seeds).

    ``policies`` are :class:`rgmt.evaluation.policies.PolicyUnderTest` or
    :class:`rgmt.evaluation.peers.PeerUnderTest`; ``progress`` is called
    with each finished row (e.g. to print it).
    """
    rows = []
    for pol in policies:
        for level in levels:
            cfg = copy.deepcopy(config) if config is not None else EvaluationConfig()
            cfg.command_noise_level = float(level)
            if hasattr(pol, "peer"):  # a released tracker in its own simulation (rgmt.evaluation.peers)
                r = evaluate_peer(pol.peer, library, cfg)
            else:
                r = evaluate(pol.policy, library, pol.env_config, pol.transforms_config, cfg, device=device)
            row = {"policy": pol.name, "level": float(level), "percent": 100.0 * float(level), **r.aggregate}
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows


def write_sweep_csv(rows: list[dict], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fields = ["policy", "level", "percent", "clips"] + [x for m in METRICS for x in (m, m + "_std")] + ["n"] + [
        f"{m}_ci95_{end}" for m in ("success", "survival", "mpjpe_mm") for end in ("lo", "hi")]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(flat_intervals(r) for r in rows)
    return path


def plot_sweep(rows: list[dict], path: str | Path, metrics: Sequence[str] = ("success", "survival", "mpjpe_mm", "vel_mm_per_frame", "acc_mm_per_frame2"),
               title: str = "") -> Path:
    """Each metric against the noise level (%), one line per policy, its 95 % interval shaded
    (± std over seeds where it has none)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for name in dict.fromkeys(r["policy"] for r in rows):
            pts = sorted((r for r in rows if r["policy"] == name), key=lambda r: r["level"])
            x = [r["percent"] for r in pts]
            scale = 100.0 if m in ("success", "survival") else 1.0
            y = [scale * r[m] for r in pts]
            ax.plot(x, y, marker="o", label=name)
            ci = [r.get(m + "_ci95") for r in pts]
            if all(c is not None and all(v == v for v in c) for c in ci):  # the 95 % interval where there is one
                lo, hi = [scale * c[0] for c in ci], [scale * c[1] for c in ci]
            else:  # else ± std over seeds
                s = [scale * r.get(m + "_std", 0.0) for r in pts]
                lo, hi = [a - b for a, b in zip(y, s)], [a + b for a, b in zip(y, s)]
            ax.fill_between(x, lo, hi, alpha=0.15)
        ax.set_xlabel("command noise level (% of Table I)")
        ax.set_ylabel(_LABELS.get(m, m))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
