"""Time to track: train a preset and measure how tracking improves against wall-clock minutes.

    python benchmarks/time_to_track.py --eval-every 25 --out runs/ttt-new [any training flag...]
    python benchmarks/time_to_track.py --plot runs/ttt-old/curve.csv runs/ttt-new/curve.csv --out docs/figures/ttt.png

The training run is exactly the recipe's (``recipes/train_full.py`` with the same flags): every
``--eval-every`` iterations the actor's weights and the training time so far are kept in memory,
and nothing else changes (no checkpoint, no episode restart). After training, each snapshot is
evaluated with the final evaluation's protocol (``Trainer.final_evaluation``: the training clips,
whole clips from frame 0, ``--run.eval_seeds`` seeds), so evaluation time is not counted as
training time. Writes ``OUT/curve.csv`` (iteration, train minutes, success, survival, MPJPE, E_yaw and
the zero-residual policy's numbers) and ``OUT/curve.png``. On a shared or loaded machine the
minutes are not the quiet machine's: plot against ``--x iteration`` and multiply by the seconds
per iteration of ``benchmarks/train_throughput.py`` measured on a quiet machine.
"""

from __future__ import annotations

import argparse
import copy
import csv
import sys
from pathlib import Path

from rgmt.training import Trainer, TrainConfig, parse_config

class SnapshotTrainer(Trainer):
    """The recipe's trainer, keeping the actor's weights every ``every`` iterations."""

    def __init__(self, cfg: TrainConfig, every: int):
        super().__init__(cfg)
        self.every = int(every)
        self.train_s = 0.0
        self.snapshots: list[tuple[int, float, dict]] = [(0, 0.0, copy.deepcopy(self.actor.state_dict()))]

    def _log(self, scalars: dict[str, float]) -> None:
        super()._log(scalars)
        self.train_s += scalars["perf/iteration_s"]
        if self.iteration % self.every == 0 or self.iteration == self.cfg.run.iterations:
            self.snapshots.append((self.iteration, self.train_s, copy.deepcopy(self.actor.state_dict())))


def evaluate_snapshots(tr: SnapshotTrainer) -> list[dict]:
    from rgmt.evaluation import EvaluationConfig, ZeroResidualPolicy, evaluate

    r = tr.cfg.run
    ecfg = EvaluationConfig(segment_s=r.eval_segment_s, seeds=tuple(range(max(1, r.eval_seeds))),
                            max_segments_per_clip=r.eval_max_segments_per_clip or None)
    kw = dict(library=tr.library, env_config=tr.cfg.env, transforms_config=tr.cfg.transforms, config=ecfg, device=str(tr.device))
    zero = evaluate(ZeroResidualPolicy(), **kw).aggregate
    rows = []
    tr.actor.eval()
    for it, seconds, state in tr.snapshots:
        tr.actor.load_state_dict(state)
        agg = evaluate(tr.actor, **kw).aggregate
        row = {"iteration": it, "train_min": seconds / 60.0, "success": agg["success"], "survival": agg["survival"],
               "mpjpe_mm": agg["mpjpe_mm"], "zero_success": zero["success"], "zero_survival": zero["survival"],
               "zero_mpjpe_mm": zero["mpjpe_mm"], "heading_deg": agg["heading_deg"]}
        rows.append(row)
        print(f"iter {it:5d}  {row['train_min']:6.1f} min  success {100 * row['success']:5.1f} %  "
              f"survival {100 * row['survival']:5.1f} %  MPJPE {row['mpjpe_mm']:6.1f} mm  E_yaw {row['heading_deg']:5.1f}°", flush=True)
    return rows


def read_curve(path: Path) -> list[dict]:
    with open(path) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def plot(curves: dict[str, list[dict]], out: Path, x: str = "train_min") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for (label, rows), color in zip(curves.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"]):
        t = [r[x] for r in rows]
        for ax, key, scale in zip(axes, ("success", "survival", "mpjpe_mm"), (100, 100, 1)):
            ax.plot(t, [scale * r[key] for r in rows], "o-", color=color, label=label, ms=3)
            ax.axhline(scale * rows[0]["zero_" + key], color=color, ls=":", lw=1)
    for ax, title in zip(axes, ("success (%)", "survival (%)", "E_MPJPE (mm, frames before a fall)")):
        ax.set_title(title)
        ax.set_xlabel("training wall-clock (min)" if x == "train_min" else "PPO iterations")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("time to track (dotted: zero-residual policy)", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, add_help=False)
    p.add_argument("--eval-every", type=int, default=25, help="iterations between snapshots")
    p.add_argument("--out", required=True, help="output folder (training) or PNG path (--plot)")
    p.add_argument("--plot", nargs="+", metavar="CSV", help="only plot these curve.csv files (label: their folder)")
    p.add_argument("--x", choices=("train_min", "iteration"), default="train_min",
                   help="x axis of the plot (iterations compare runs made on a loaded machine)")
    args, rest = p.parse_known_args(argv)
    if args.plot:
        print(plot({Path(c).parent.name: read_curve(Path(c)) for c in args.plot}, Path(args.out), args.x))
        return
    out = Path(args.out)
    defaults = TrainConfig()  # train_full's choices: causal transformer, cross-attention, fall recovery
    defaults.run.name = "time_to_track"
    cfg, _ = parse_config(rest + ["--run-dir", str(out / "run"), "--run.evaluate", "false"], defaults, description=__doc__)
    tr = SnapshotTrainer(cfg, args.eval_every)
    tr.train()
    rows = evaluate_snapshots(tr)
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(plot({out.name: rows}, out / "curve.png"))


if __name__ == "__main__":
    main(sys.argv[1:])
