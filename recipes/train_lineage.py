"""The walking release's whole training in one command: three stages, each started from the
last, every one resumable (run the same command again after a stop, in any session).

    python recipes/train_lineage.py --root ~/runs/walk --motions recipes/splits/lafan1_walk.json:train
    python recipes/train_lineage.py --root ~/runs/walk --motions recipes/splits/lafan1_walk.json:train data/walks_crouched
    python recipes/train_lineage.py --root ~/runs/walk --motions ... --dry-run      # what it would run
    python recipes/train_lineage.py --root ~/runs/walk --motions ... -- --run.torch_threads 2 --env.num_threads 2

The stages are those of ``pretrained/g1_walk_lafan1`` (its MODEL_CARD.md tells why each changed
what it did), on the ``corpus_cpu`` preset, 8,138 iterations x 6,144 samples = 50.0 M in all:

1. ``stage1``: the preset, its schedules over 8,000 iterations, stopped at 4,138 (``--run.stop_at``);
2. ``stage2``: from that checkpoint, entropy bonus 0.001, schedules over 4,000, stopped at 1,600;
   its checkpoints 1,100-1,600 are averaged (``recipes/average_checkpoints.py``);
3. ``stage3``: from that mean, PPO's KL target 0.01 and lr 3e-4, the assist from 0.5 to 0 by two
   thirds, 2,400 iterations.

Each stage lives in ``ROOT/<stage>``. A stage whose last checkpoint exists is skipped; one that
was stopped is resumed exactly from its ``last.pt``. Flags after ``--`` go to every stage as it
starts (a resumed stage keeps its saved config and takes only those a resume accepts: threads,
logging). Which checkpoints to release is left to the validation curve, as
``docs/guides/corpus.md`` shows::

    python benchmarks/validation_curve.py --run ROOT/stage3 --motions recipes/splits/lafan1_walk.json:validation --every 100 --out ROOT/stage3/validation
    python recipes/average_checkpoints.py --best-window 6 --run ROOT/stage3
    python recipes/evaluate.py --checkpoint ROOT/stage3/avg_FIRST_LAST.pt --motions recipes/splits/lafan1_walk.json:validation \
        --seeds 4 --first-seed 2 --peer twist2 --out ROOT/stage3/fresh_seeds
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from rgmt.errors import run_main


@dataclass(frozen=True)
class Stage:
    name: str
    iterations: int  # the length its schedules (assist, recovery ramp, KL anneal) are measured against
    stop_at: int = 0  # end after this iteration (0: at ``iterations``)
    flags: tuple[str, ...] = ()  # what the stage changes, on top of the preset
    average: tuple[int, ...] = ()  # checkpoints whose mean starts the next stage (none: the last one)

    @property
    def end(self) -> int:
        return self.stop_at or self.iterations


PRESET = "corpus_cpu"
STAGES = (
    Stage("stage1", 8000, stop_at=4138),
    Stage("stage2", 4000, stop_at=1600, flags=("--ppo.entropy_coeff", "0.001"), average=tuple(range(1100, 1601, 100))),
    Stage("stage3", 2400, flags=("--ppo.entropy_coeff", "0.001", "--ppo.target_kl", "0.01", "--ppo.lr", "0.0003",
                                 "--curriculum.assist_start", "0.5", "--curriculum.assist_end_progress", "0.667")),
)


def checkpoint(root: Path, stage: Stage, iteration: int) -> Path:
    return root / stage.name / "checkpoints" / f"iter_{iteration:06d}.pt"


def start_of(root: Path, stage: Stage) -> Path:
    """What the next stage starts from: this stage's mean of ``average``, or its last checkpoint."""
    if stage.average:
        return root / stage.name / f"avg_{stage.average[0]}_{stage.average[-1]}.pt"
    return checkpoint(root, stage, stage.end)


def stage_argv(root: Path, index: int, motions: list[str], extra: list[str]) -> list[str]:
    """The ``train_full`` flags that start stage ``index``, or resume it where it stopped."""
    from rgmt.training.config import resumable_flags

    stage = STAGES[index]
    last = root / stage.name / "checkpoints" / "last.pt"
    if last.is_file():
        # the stage's own length and end, whatever the run was started with (the same values: no change)
        return ["--resume", str(last), "--run.iterations", str(stage.iterations), "--run.stop_at", str(stage.stop_at),
                *resumable_flags(extra)]
    argv = ["--preset", PRESET, "--run-dir", str(root / stage.name), "--run.iterations", str(stage.iterations),
            "--run.stop_at", str(stage.stop_at), *stage.flags]
    if motions:
        argv += ["--motions", *motions]
    if index > 0:
        argv += ["--run.init_from", str(start_of(root, STAGES[index - 1]))]
    return argv + extra


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", required=True, help="folder of the lineage: one run folder per stage")
    p.add_argument("--motions", nargs="+", default=[], metavar="PATH", help="training motions, as train_full takes them")
    p.add_argument("--dry-run", action="store_true", help="print each stage's train_full flags and stop")
    args = p.parse_args(argv)
    root = Path(args.root).expanduser()

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from train_full import defaults  # the full model's recipe: every stage trains it

    from rgmt.training import run_recipe
    from rgmt.training.averaging import average_checkpoints
    from rgmt.training.checkpoint import save_checkpoint

    for i, stage in enumerate(STAGES):
        final = checkpoint(root, stage, stage.end)
        if not final.is_file():
            flags = stage_argv(root, i, args.motions, extra)
            print(f"== {stage.name}: python recipes/train_full.py {' '.join(flags)}", flush=True)
            if args.dry_run:
                continue
            run_recipe(defaults(), flags)
            if not final.is_file():
                print(f"{stage.name} stopped before iteration {stage.end}: run the same command again to continue it")
                return 1
        else:
            print(f"== {stage.name}: done ({final})")
        start = start_of(root, stage)
        if stage.average and not start.is_file() and not args.dry_run:
            save_checkpoint(start, average_checkpoints([checkpoint(root, stage, k) for k in stage.average]))
            print(f"   {start}: the mean of iterations {', '.join(map(str, stage.average))}")
    if not args.dry_run:
        print(f"lineage done: validate {root / STAGES[-1].name} with benchmarks/validation_curve.py and release by its curve")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
