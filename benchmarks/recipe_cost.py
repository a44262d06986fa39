"""What one PPO iteration of each recipe costs on this machine, all measured in one process, turn
by turn, so that every recipe meets the same background load.

    python benchmarks/recipe_cost.py --runs ~/runs/abl/train_full ~/runs/abl/ablate_selfattn [--iterations 6]
    python benchmarks/recipe_cost.py --recipes train_full train_mlp_baseline --preset corpus_cpu \\
        --motions recipes/splits/lafan1_walk.json:train [CONFIG OVERRIDES]

``--runs`` times each run folder's own config (its ``config.json``: the recipe, preset, motions and
threads it trained with); ``--recipes`` times each recipe's defaults with the overrides given.
Nothing is written into a run folder. Weights are fresh: an iteration's cost does not depend on
them (only through how often episodes reset, which is batched).

Why: the logged training hours of a long run include whatever else the machine did meanwhile
(evaluations, tests), so they do not compare recipes; an iteration's seconds measured here do.
``recipes/ablation_study.py`` runs it before anything trains and compares its runs at equal
training hours with these figures.

Prints seconds per iteration (collection, learning, total) and each recipe's ratio to the first
(``train_full`` where it is timed); ``--out FILE`` writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

from rgmt.errors import FlagValueError, run_main
from rgmt.training import Trainer, TrainConfig, parse_config
from rgmt.training.config import apply_overrides, build_parser, resume_overrides
from rgmt.training.placement import to_learner

RECIPE_DIR = Path(__file__).resolve().parents[1] / "recipes"


def recipe_defaults(recipe: str) -> TrainConfig:
    """``recipes/<recipe>.py``'s ``defaults()`` (the recipes are scripts, not modules)."""
    import importlib.util

    path = RECIPE_DIR / f"{recipe}.py"
    if not path.is_file():
        raise FlagValueError(f"--recipes: no recipe {path}")
    spec = importlib.util.spec_from_file_location(f"rgmt_recipe_{recipe}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.defaults()


def run_config(run: Path, overrides: list[str]) -> TrainConfig:
    path = run / "config.json"
    if not path.is_file():
        raise FlagValueError(f"--runs: {run} holds no config.json (not a training run folder)")
    data = json.loads(path.read_text())
    data.pop("world_size", None)
    cfg = TrainConfig.from_dict(data)
    ns = build_parser("", cfg).parse_args(overrides)
    resume_overrides(cfg, apply_overrides(cfg, ns))  # the run's config as it trained: only what a resume may change
    return cfg


def sync(device: str) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()  # CUDA work is asynchronous: wait for it before reading a clock


def time_iterations(trainers: dict[str, Trainer], iterations: int) -> dict[str, dict]:
    """One warm-up iteration each, then ``iterations`` rounds of one timed iteration per recipe."""
    streams = {name: iter(tr.collector) for name, tr in trainers.items()}
    times = {name: {"collect_s": [], "learn_s": []} for name in trainers}
    for round_ in range(iterations + 1):
        for name, tr in trainers.items():
            device = str(tr.device)
            t0 = time.perf_counter()
            batch = to_learner(next(streams[name]), tr.placement)
            sync(device)
            t1 = time.perf_counter()
            tr.update(batch)
            sync(device)
            t2 = time.perf_counter()
            if round_ > 0:
                times[name]["collect_s"].append(t1 - t0)
                times[name]["learn_s"].append(t2 - t1)
    out = {}
    for name, t in times.items():
        total = [c + le for c, le in zip(t["collect_s"], t["learn_s"])]
        out[name] = {"s_per_iteration": statistics.median(total), "collect_s": statistics.median(t["collect_s"]),
                     "learn_s": statistics.median(t["learn_s"]), "samples_per_iteration": trainers[name].frames_per_batch,
                     "timed_iterations": len(total)}
    first = next(iter(out.values()))["s_per_iteration"]
    for row in out.values():
        row["ratio_to_first"] = row["s_per_iteration"] / first
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--runs", nargs="+", type=Path, metavar="DIR", help="training run folders: each one's own config")
    what.add_argument("--recipes", nargs="+", metavar="NAME", help="recipes/<NAME>.py's defaults, with the overrides given")
    p.add_argument("--iterations", type=int, default=6, help="timed iterations per recipe, after one warm-up (median reported)")
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    args, overrides = p.parse_known_args(argv)
    if args.iterations < 1:
        raise FlagValueError(f"--iterations is {args.iterations}: give at least 1")
    forced = ["--run.logger", "none", "--run.progress", "false"]
    if args.runs:
        configs = {run.name: run_config(run.expanduser(), overrides + forced) for run in args.runs}
    else:
        configs = {name: parse_config(overrides + forced, recipe_defaults(name))[0] for name in args.recipes}
    trainers = {}
    for name, cfg in configs.items():
        cfg.run.run_dir = tempfile.mkdtemp(prefix=f"rgmt-cost-{name}-")
        trainers[name] = Trainer(cfg, quiet=True)
    figures = time_iterations(trainers, args.iterations)
    for tr in trainers.values():
        tr.collector.shutdown()
        shutil.rmtree(tr.run_dir, ignore_errors=True)  # the throwaway folder each Trainer made
    base = next(iter(figures))
    print(f"rgmt recipe cost | {args.iterations} timed iterations each, turn by turn | torch threads {torch.get_num_threads()}")
    print(f"{'recipe':28s} {'s/iteration':>11s} {'collect':>8s} {'learn':>7s} {'x ' + base:>18s}")
    for name, row in figures.items():
        print(f"{name:28s} {row['s_per_iteration']:11.2f} {row['collect_s']:8.2f} {row['learn_s']:7.2f} {row['ratio_to_first']:18.2f}")
    doc = {"meta": {"iterations": args.iterations, "torch_threads": torch.get_num_threads(), "first": base,
                    "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())},
           "recipes": figures}
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=2))
        print(f"wrote {args.out}")
    return doc


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake: one line, status 2
