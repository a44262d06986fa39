"""The paper's Tables (b) and (c) on your own split: the five recipes trained on the same motions
and budget, validated, each one's pick scored clean and under command noise, in one table.

    python recipes/ablation_study.py --root ~/runs/ablations --motions recipes/splits/lafan1_walk.json:train \\
        --validation recipes/splits/lafan1_walk.json:validation --iterations 3000
    python recipes/ablation_study.py --root ~/runs/ablations ... --dry-run        # what it would run next
    python recipes/ablation_study.py --root ~/runs/ablations ... -- --run.torch_threads 2 --env.num_threads 2

Run the same command again after a stop, in any session: every step looks at what its folder
already holds. First it **times** every recipe's iteration (``benchmarks/recipe_cost.py --recipes``,
all in one process, turn by turn, with the study's flags: ``ROOT/cost.json``), on a machine that
does nothing else yet. A run's logged hours include whatever else the machine did while it
trained, so they do not compare recipes; these seconds do, and they fix the equal-hours budget
(the hours the cheapest recipe needs for ``--iterations``) before anything trains. Then for each
recipe (``--recipes``, default all five), in order, one recipe finished before the next trains:

1. **train** ``ROOT/<recipe>`` with ``--preset`` (default ``corpus_cpu``), ``--motions`` and
   ``--iterations``, nothing else changed but the ablated part (each recipe's own defaults); a
   stopped run resumes exactly from its ``last.pt``. Flags after ``--`` go to every run;
2. **validate** every ``--every``-th checkpoint on ``--validation``
   (``benchmarks/validation_curve.py``, 2 seeds);
3. **pick** the best window of ``--window`` consecutive checkpoints on that curve and average them
   (``recipes/average_checkpoints.py --best-window``, the walking release's rule), at equal samples
   (the whole curve) and at equal training hours (only the checkpoints a run reaches, at its
   measured seconds per iteration, within the hours the cheapest recipe needs for the whole
   budget; a slower run with fewer checkpoints by then gets a smaller window, or that one
   checkpoint; with none, no pick at equal hours);
4. **score** each pick on fresh seeds (``--score-seeds`` from seed 2): clean, and under command
   noise at 100 % and 200 % of Table I with the noisy PD anchor (``recipes/evaluate.py``);
5. **record** its curve, picks and scores in ``ROOT/<recipe>/study.json`` and, with
   ``--release-to DIR``, release its pick at equal samples as ``DIR/<recipe>/`` with that record
   beside it and the scores on its model card. A recipe with a record counts as done, in ``ROOT`` or in ``DIR``: a study continued on
   another machine, where the run folders are gone, keeps every recipe it released.

When every recipe has its record, ``ROOT/curves.png`` draws the curves against samples and hours,
and ``ROOT/table.md`` holds the comparison in the paper's layout (success and
E_MPJPE, mean ± std over the scoring seeds, clean / noise 100 % / noise 200 % / crouching
segments), with each pick's window, samples and hours; with ``--release-to DIR``, ``DIR/README.md``
holds the table and each run's training command (a release is ``recipes/release.py
--skip-evaluation``: the actor and its config, the ONNX export and a card). Steps 2-4 need the motions of
``--validation`` never to have been trained on: they choose and score the picks.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from rgmt.errors import FlagValueError, run_main

HERE = Path(__file__).resolve().parent
RECIPES = ("train_full", "ablate_selfattn", "ablate_cnn_histenc", "ablate_no_fall_recovery", "train_mlp_baseline")
# the paper's names for the rows of its Tables (b) and (c)
ROW_NAMES = {"train_full": "full model", "ablate_selfattn": "self-attention command encoder",
             "ablate_cnn_histenc": "CNN history encoder", "ablate_no_fall_recovery": "no fall recovery",
             "train_mlp_baseline": "plain MLP on the current frame"}
SCORES = {"clean": (), "noise100": ("--cmd-noise", "1.0", "--noisy-pd-anchor"),
          "noise200": ("--cmd-noise", "2.0", "--noisy-pd-anchor")}
PICKS = ("equal_samples", "equal_hours")
# how the card and the table explain their crouching cell (``_crouch``)
CROUCHING = "completions out of tries (segments × scoring seeds) on the segments whose reference pelvis goes below 0.6 m"


@dataclass(frozen=True)
class Step:
    """One command of the study, and why it is next."""

    recipe: str
    kind: str  # cost | train | validate | pick | score | record | release
    argv: tuple[str, ...]  # a python script and its flags
    note: str = ""

    def line(self) -> str:
        what = {"copy": lambda: f"copy {self.argv[1]} to {self.argv[2]}", "record": lambda: f"write {self.argv[1]}"}.get(
            self.argv[0], lambda: f"python {' '.join(self.argv)}")()
        return f"== {self.recipe} {self.kind}{f' ({self.note})' if self.note else ''}: {what}"


def last_iteration(run: Path) -> int:
    """The iteration of the run's ``last.pt`` (0 without one), from its kept checkpoints' names."""
    kept = sorted(int(p.stem.split("_")[1]) for p in (run / "checkpoints").glob("iter_*.pt")) if (run / "checkpoints").is_dir() else []
    return kept[-1] if kept and (run / "checkpoints" / "last.pt").is_file() else 0


def read_curve(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: float(v) if v not in ("", None) else math.nan for k, v in row.items()} for row in csv.DictReader(f)]


def curve_complete(curve: list[dict], iterations: int, every: int) -> bool:
    done = {int(r["iteration"]) for r in curve}
    return all(i in done for i in range(every, iterations + 1, every))


def read_pace(root: Path) -> dict[str, float]:
    """Seconds per iteration of each recipe, from ``ROOT/cost.json`` (``benchmarks/recipe_cost.py``,
    all of them timed in one process): what an iteration costs, without the other work a long run's
    logged hours include. Empty before that step has run."""
    path = root / "cost.json"
    if not path.is_file():
        return {}
    return {name: row["s_per_iteration"] for name, row in json.loads(path.read_text())["recipes"].items()}


def hours_at(iteration: float, s_per_iteration: float) -> float:
    """Training hours at a checkpoint, at the recipe's measured pace."""
    return float(iteration) * s_per_iteration / 3600


def equal_hours(pace: dict[str, float], iterations: int) -> float:
    """The hours the cheapest recipe needs for the whole budget, at its measured pace: the picks at
    equal hours choose only among the checkpoints each run reaches within them."""
    return min(hours_at(iterations, s) for s in pace.values())


def reached_within(train_hours: float, hours: float) -> bool:
    """A checkpoint counts at equal hours when its run had trained no longer than ``hours`` (float slack)."""
    return train_hours <= hours * (1 + 1e-6)


def within_hours(curve: list[dict], hours: float, s_per_iteration: float) -> list[dict]:
    return [r for r in curve if reached_within(hours_at(r["iteration"], s_per_iteration), hours)]


RECORD = "study.json"  # one recipe's finished part of the study: its curve, picks and scores
NOTES = "card_notes.md"  # what its release's model card says of it (recipes/release.py --card-notes)


def record_path(root: Path, recipe: str, release_to: Path | None) -> Path | None:
    """The recipe's record, in its run folder or else in its released folder; None before it is scored."""
    for folder in (root / recipe, *([release_to / recipe] if release_to is not None else [])):
        if (folder / RECORD).is_file():
            return folder / RECORD
    return None


def train_step(root: Path, recipe: str, args, extra: list[str]) -> Step | None:
    run = root / recipe
    done = last_iteration(run)
    if (run / "checkpoints" / f"iter_{args.iterations:06d}.pt").is_file():
        return None
    script = str(HERE / f"{recipe}.py")
    if done:
        from rgmt.training.config import resumable_flags

        return Step(recipe, "train", (script, "--resume", str(run / "checkpoints" / "last.pt"), *resumable_flags(extra)),
                    f"resume from last.pt, newest kept checkpoint {done} of {args.iterations}")
    argv = [script, "--preset", args.preset, "--run-dir", str(run), "--run.iterations", str(args.iterations),
            "--run.checkpoint_every", str(args.every), "--run.evaluate", "false", "--motions", *args.motions]
    return Step(recipe, "train", tuple(argv + extra), f"start, {args.iterations} iterations")


def cost_step(root: Path, args, extra: list[str]) -> Step:
    """Every recipe's iteration timed in one process, with the flags its run trains with."""
    return Step("all", "cost", (
        str(HERE.parent / "benchmarks" / "recipe_cost.py"), "--recipes", *args.recipes, "--preset", args.preset,
        "--run.iterations", str(args.iterations), "--motions", *args.motions, *extra, "--out", str(root / "cost.json")),
        "seconds per iteration, every recipe in one process")


def finish_steps(root: Path, recipe: str, args, hours: float, pace: dict[str, float]) -> list[Step]:
    """A trained run's validation, then its picks and their scores, then its record."""
    run = root / recipe
    curve = read_curve(run / "validation" / "curve.csv")
    if not curve_complete(curve, args.iterations, args.every):
        return [Step(recipe, "validate", (
            str(HERE.parent / "benchmarks" / "validation_curve.py"), "--run", str(run), "--motions", *args.validation,
            "--every", str(args.every), "--seeds", "2", "--out", str(run / "validation")))]
    steps = []
    for pick in PICKS:
        out = run / f"pick_{pick}.pt"
        # at equal hours a slower run may have fewer checkpoints than a window: a smaller window, the one, or none
        window = args.window if pick == "equal_samples" else min(args.window, len(within_hours(curve, hours, pace[recipe])))
        if window == 0:
            continue
        if not out.is_file():
            note = pick + (f", {window} checkpoints within {hours:.2f} h" if pick == "equal_hours" else "")
            if window < 2:
                first = int(min(r["iteration"] for r in curve))
                steps.append(Step(recipe, "pick", ("copy", str(run / "checkpoints" / f"iter_{first:06d}.pt"), str(out)), note))
            else:
                argv = [str(HERE / "average_checkpoints.py"), "--best-window", str(window), "--run", str(run), "--out", str(out)]
                if pick == "equal_hours":
                    argv += ["--curve", str(run / "validation" / "curve_equal_hours.csv")]
                steps.append(Step(recipe, "pick", tuple(argv), note))
        for score, flags in SCORES.items():
            folder = run / "score" / f"{pick}_{score}"
            if not (folder / "metrics.json").is_file():
                steps.append(Step(recipe, "score", (
                    str(HERE / "evaluate.py"), "--checkpoint", str(out), "--motions", *args.validation,
                    "--seeds", str(args.score_seeds), "--first-seed", "2", "--quiet", *flags, "--out", str(folder)), f"{pick}, {score}"))
    return steps or [Step(recipe, "record", ("record", str(run / RECORD)), "its curve, picks and scores")]


def release_steps(root: Path, recipe: str, release_to: Path) -> list[Step]:
    """The pick at equal samples released as ``DIR/<recipe>/``, then the record copied beside it."""
    dst = release_to / recipe
    steps = []
    if not (dst / "policy.pt").is_file():
        steps.append(Step(recipe, "release", (
            str(HERE / "release.py"), "--checkpoint", str(root / recipe / "pick_equal_samples.pt"), "--out", str(dst),
            "--skip-evaluation", "--card-notes", str(root / recipe / NOTES), "--overwrite-card"), "the pick at equal samples"))
    return steps + [Step(recipe, "release", ("copy", str(root / recipe / RECORD), str(dst / RECORD)), "its record")]


def plan(root: Path, args, extra: list[str]) -> list[Step]:
    """Every step still to run, in order, given what ``root`` (and ``--release-to``) holds now: the
    timing first, then each trained recipe finished, then the next run trained (a stopped one first).
    A step whose inputs do not exist yet waits for the next call to plan it."""
    pace = read_pace(root)
    if set(args.recipes) - set(pace):
        return [cost_step(root, args, extra)]
    pace = {r: pace[r] for r in args.recipes}
    hours = equal_hours(pace, args.iterations)
    steps: list[Step] = []
    untrained = []
    for recipe in args.recipes:
        if record_path(root, recipe, args.release_to) is not None:
            if args.release_to is not None and not (args.release_to / recipe / RECORD).is_file():
                steps += release_steps(root, recipe, args.release_to)
            continue
        if train_step(root, recipe, args, extra) is None:
            steps += finish_steps(root, recipe, args, hours, pace)
        else:
            untrained.append(recipe)
    if untrained:
        stopped = [r for r in untrained if last_iteration(root / r)]
        steps.append(train_step(root, (stopped or untrained)[0], args, extra))
    return steps


def make_record(root: Path, recipe: str, args, hours: float, pace: dict[str, float]) -> dict:
    """What the table, the figure and a release's README need of one recipe, in one file that
    outlives its run folder: the training command, the curve and its baselines, each pick's cost
    and scores."""
    run = root / recipe
    cfg = json.loads((run / "config.json").read_text()) if (run / "config.json").is_file() else {}
    r = cfg.get("run", {})
    command = (f"python recipes/{recipe}.py --preset {args.preset} --motions {' '.join(r.get('motions', args.motions))} "
               f"--run.iterations {r.get('iterations', args.iterations)}")
    baselines = run / "validation" / "baselines.json"
    picks = {}
    for pick in PICKS:
        path = run / f"pick_{pick}.pt"
        if path.is_file():
            picks[pick] = {"cost": {**_pick_cost(path), "s_per_iteration": pace[recipe]},
                           **{s: _score(run / "score" / f"{pick}_{s}") for s in SCORES}}
    curve = [{k: int(v) if k in ("iteration", "samples") else None if math.isnan(v) else v for k, v in row.items()}
             for row in read_curve(run / "validation" / "curve.csv")]
    return {"recipe": recipe, "command": command, "validation": list(args.validation), "s_per_iteration": pace[recipe],
            "equal_hours_h": hours, "curve": curve,
            "baselines": json.loads(baselines.read_text()) if baselines.is_file() else {}, "picks": picks}


def card_notes(record: dict, score_seeds: int) -> str:
    """The model card's summary, results and protocol for a study's pick, from its record: the
    release recipe does not evaluate it (``--skip-evaluation``), the study did."""
    recipe, picks = record["recipe"], record["picks"]
    cost = picks["equal_samples"]["cost"]
    validation = " ".join(f"`{m}`" for m in record["validation"])
    lines = ["## Summary", "",
             f"The ablation study's pick for `{recipe}` ({ROW_NAMES.get(recipe, recipe)}): the mean of the "
             f"{cost.get('checkpoints', 'six')} consecutive validated checkpoints with its best validation success ({cost['window']}), after "
             f"{cost['samples_m']:.1f} M samples (`{record['command']}`). One arm of the paper's Tables (b) and (c) at CPU "
             "scale, released to be checked and compared with the other recipes' picks (`pretrained/ablations/README.md`), "
             "not to drive a robot.", "",
             "## Results", "",
             f"On {validation}, motions no run of the study trained on; mean ± std over {score_seeds} fresh seeds:", "",
             "| pick | clean | noise 100 % | noise 200 % | crouching (clean) |", "| --- | --- | --- | --- | --- |"]
    for pick, p in picks.items():
        c = p.get("clean")
        label = {"equal_samples": "this one (equal samples)", "equal_hours": f"equal hours ({record['equal_hours_h']:.2f} h)"}[pick]
        lines.append(f"| {label}, {p['cost']['window']} | {_cell(c)} | {_cell(p.get('noise100'))} | {_cell(p.get('noise200'))} | {_crouch(c)} |")
    for name, b in record.get("baselines", {}).items():
        lines += ["", f"The `{name}` policy on the same walks (validation protocol, 2 seeds): {100 * b['success']:.1f} % "
                  f"success, {b['mpjpe_mm']:.1f} mm."]
    lines += ["", "## Evaluation protocol", "",
              f"`recipes/evaluate.py --checkpoint PICK --motions {' '.join(record['validation'])} --seeds {score_seeds} "
              "--first-seed 2` (10-s segments from each clip's first frame, falls count as failures), then the same with "
              "`--cmd-noise 1.0 --noisy-pd-anchor` and `--cmd-noise 2.0 --noisy-pd-anchor` (the paper's Table I noise). "
              f"Crouching: {CROUCHING}. Written by `recipes/ablation_study.py`."]
    return "\n".join(lines) + "\n"


def read_records(root: Path, recipes, release_to: Path | None) -> dict[str, dict]:
    """The records there are, in ``recipes`` order (all of them once the study is done)."""
    paths = {r: record_path(root, r, release_to) for r in recipes}
    return {r: json.loads(path.read_text()) for r, path in paths.items() if path is not None}


def release_readme(records: dict[str, dict], table: str, recipes=RECIPES) -> str:
    """``--release-to``'s README: the table, then each run's training command (from its config);
    rewritten after every release, so it says which recipes are still to come."""
    todo = [r for r in recipes if r not in records]
    lines = ["# The ablation study's picks", "",
             "Each folder holds one recipe's pick at equal samples (the mean of its best six consecutive validated "
             "checkpoints), released with `recipes/release.py --skip-evaluation`: `policy.pt` loads wherever a recipe "
             "takes `--checkpoint`, and `study.json` holds the run's validation curve, both picks and their scores "
             "(`recipes/ablation_study.py`). How they compare:", "", table]
    if todo:
        lines += [f"Still to come: {', '.join(f'`{r}`' for r in todo)} (the study trains one recipe at a time).", ""]
    lines += ["## How each was trained", ""]
    for recipe, record in records.items():
        lines += [f"- `{recipe}`: `{record['command']}`"]
    return "\n".join(lines) + "\n"


def write_curve_at_pace(root: Path, recipe: str, s_per_iteration: float, name: str, hours: float | None = None) -> Path:
    """``ROOT/<recipe>/validation/<name>``: the run's curve with its hours at the recipe's measured
    pace and, given ``hours``, only the checkpoints reached within them."""
    src = root / recipe / "validation" / "curve.csv"
    with src.open() as f:
        reader = csv.DictReader(f)
        rows, fields = list(reader), reader.fieldnames
    for r in rows:
        r["train_hours"] = hours_at(r["iteration"], s_per_iteration)
    if hours is not None:
        rows = [r for r in rows if reached_within(r["train_hours"], hours)]
    dst = src.parent / name
    with dst.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return dst


def plot_curves(root: Path, records: dict[str, dict]) -> Path:
    """``ROOT/curves.png``: every recipe's validation curve against samples and against hours at its
    pace (``benchmarks/validation_curve.py --plot`` on ``ROOT/curves/<recipe>/curve.csv``, the first
    record's zero-residual policy as a baseline)."""
    paced = []
    for recipe, record in records.items():
        rows = [{**row, "train_hours": hours_at(row["iteration"], record["s_per_iteration"])} for row in record["curve"]]
        path = root / "curves" / recipe / "curve.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows([{k: "" if v is None else v for k, v in row.items()} for row in rows])
        paced.append(str(path))
    first = next(iter(records.values()))
    (root / "curves" / next(iter(records)) / "baselines.json").write_text(json.dumps(first["baselines"], indent=2))
    out = root / "curves.png"
    subprocess.run([sys.executable, str(HERE.parent / "benchmarks" / "validation_curve.py"), "--plot", *paced, "--out", str(out),
                    "--title", "validation walks; hours at each recipe's measured seconds per iteration"], check=True,
                   stdout=subprocess.DEVNULL)
    return out


# ------------------------------------------------------------------------------------ the table
def _score(folder: Path) -> dict | None:
    path = folder / "metrics.json"
    if not path.is_file():
        return None
    (policy,) = json.loads(path.read_text())["policies"].values()
    agg = policy["aggregate"]
    kinds = policy["meta"].get("segment_kinds", {}).get("all", {})
    return {"success": agg["success"], "success_std": agg.get("success_std", 0.0), "mpjpe_mm": agg["mpjpe_mm"],
            "mpjpe_mm_std": agg.get("mpjpe_mm_std", 0.0), "crouching": kinds.get("crouching", {}).get("success"),
            "crouching_segments": kinds.get("crouching", {}).get("segments"), "seeds": len(policy["meta"].get("seeds", []))}


def _pick_cost(path: Path) -> dict:
    from rgmt.training.checkpoint import load_checkpoint, training_cost

    ckpt = load_checkpoint(path)
    samples, hours = training_cost(ckpt)
    its = ckpt.get("averaged", {}).get("iterations", [ckpt.get("iteration")])
    return {"window": f"{its[0]}-{its[-1]}", "checkpoints": len(its), "last_iteration": int(its[-1]), "samples_m": samples / 1e6,
            "logged_hours": hours}


def _cell(s: dict | None) -> str:
    if s is None:
        return "-"
    return f"{100 * s['success']:.1f} ± {100 * s['success_std']:.1f} % / {s['mpjpe_mm']:.1f} ± {s['mpjpe_mm_std']:.1f} mm"


def _crouch(clean: dict | None) -> str:
    """Completions out of tries (segments × scoring seeds): too few to read as a percentage."""
    if not clean or clean["crouching"] is None:
        return "-"
    if not clean.get("seeds"):  # a record written before the seeds were kept
        return f"{100 * clean['crouching']:.1f} % of {clean['crouching_segments']}"
    tries = clean["crouching_segments"] * clean["seeds"]
    return f"{round(clean['crouching'] * tries)} of {tries}"


def study_table(rows: dict[str, dict]) -> str:
    """Markdown, one table per pick: ``rows[recipe] = {pick: {"cost": ..., "clean": score, ...}}``."""
    out = []
    for pick in PICKS:
        title = {"equal_samples": "At equal samples (each run's whole budget)",
                 "equal_hours": "At equal training hours (checkpoints each run reaches within the hours the cheapest recipe needs for the whole budget)"}[pick]
        out += [f"**{title}**", "",
                "| recipe | clean | noise 100 % | noise 200 % | crouching (clean) | window | samples | hours (logged) | s / iteration |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for recipe, r in rows.items():
            p = r.get(pick)
            if p is None:
                continue
            c = p.get("clean")
            cost = p["cost"]
            pace = cost.get("s_per_iteration")
            hours = "-" if pace is None else f"{cost['last_iteration'] * pace / 3600:.2f}"
            out.append(f"| {ROW_NAMES.get(recipe, recipe)} (`{recipe}`) | {_cell(c)} | {_cell(p.get('noise100'))} | "
                       f"{_cell(p.get('noise200'))} | {_crouch(c)} | {cost['window']} | {cost['samples_m']:.1f} M | "
                       f"{hours} ({cost['logged_hours']:.2f}) | {'-' if pace is None else f'{pace:.2f}'} |")
        out.append("")
    out.append("Success and E_MPJPE: mean ± std over the scoring seeds; noise at 100 / 200 % of the paper's Table I "
               f"with the noisy PD anchor; crouching: {CROUCHING}. Hours: the "
               "window's last iteration at the recipe's seconds per iteration, every recipe timed in one process "
               "(`benchmarks/recipe_cost.py`, `cost.json`); in brackets the run's logged hours, which include whatever "
               "else the machine did meanwhile.")
    return "\n".join(out) + "\n"


def collect(records: dict[str, dict]) -> dict[str, dict]:
    """The table's rows: each recipe's picks, as its record holds them."""
    return {recipe: record["picks"] for recipe, record in records.items()}


# ------------------------------------------------------------------------------------ command line
def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", required=True, type=Path, help="the study's folder: one run folder per recipe")
    p.add_argument("--motions", nargs="+", required=True, metavar="PATH", help="training motions (as train_full takes them)")
    p.add_argument("--validation", nargs="+", required=True, metavar="PATH", help="motions never trained on: choose and score the picks")
    p.add_argument("--iterations", type=int, default=3000, help="budget of every run (default: 3000 = 18.4 M samples)")
    p.add_argument("--preset", default="corpus_cpu")
    p.add_argument("--recipes", nargs="+", default=list(RECIPES), choices=RECIPES)
    p.add_argument("--every", type=int, default=100, help="checkpoint and validation interval (iterations)")
    p.add_argument("--window", type=int, default=6, help="checkpoints averaged into a pick")
    p.add_argument("--score-seeds", type=int, default=4, help="fresh noise seeds (from 2) that score a pick")
    p.add_argument("--release-to", type=Path, default=None, metavar="DIR",
                   help="after the table: release each pick at equal samples as DIR/<recipe>/ and write DIR/README.md")
    p.add_argument("--dry-run", action="store_true", help="print the steps still to run, and the table of the recipes done so far")
    args = p.parse_args(argv)
    if args.iterations < args.every * args.window:
        raise FlagValueError(f"--iterations is {args.iterations}", "on the command line",
                             f"give at least --every x --window = {args.every * args.window} checkpoints' worth")
    root = args.root.expanduser()
    while True:
        steps = plan(root, args, extra)
        if args.dry_run or not steps:
            break
        step = steps[0]
        measured = read_pace(root)
        pace = {r: measured[r] for r in args.recipes} if step.kind != "cost" else {}
        if step.kind == "pick" and step.note.startswith("equal_hours"):
            write_curve_at_pace(root, step.recipe, pace[step.recipe], "curve_equal_hours.csv", equal_hours(pace, args.iterations))
        print(step.line(), flush=True)
        if step.argv[0] == "copy":  # one checkpoint within the hours is the pick; a record goes beside its release
            Path(step.argv[2]).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(step.argv[1], step.argv[2])
            if step.kind == "release":  # the README's table so far
                records = read_records(root, args.recipes, args.release_to)
                (args.release_to / "README.md").write_text(release_readme(records, study_table(collect(records)), args.recipes))
            continue
        if step.argv[0] == "record":
            record = make_record(root, step.recipe, args, equal_hours(pace, args.iterations), pace)
            Path(step.argv[1]).write_text(json.dumps(record, indent=2))
            (root / step.recipe / NOTES).write_text(card_notes(record, args.score_seeds))
            continue
        rc = subprocess.call([sys.executable, *step.argv])
        if rc != 0:
            print(f"{step.recipe} {step.kind} ended with status {rc}: run the same command again to continue", file=sys.stderr)
            return 1 if rc != 2 else 2
        if step.kind == "train" and train_step(root, step.recipe, args, extra) is not None:
            print(f"{step.recipe} stopped before iteration {args.iterations}: run the same command again to continue it")
            return 1
    if args.dry_run:
        for step in steps:
            print(step.line())
        if not steps:
            print("nothing left to run")
        records = read_records(root, args.recipes, args.release_to)
        if records and steps:  # the table so far, of the recipes already done
            print(f"\nso far ({len(records)} of {len(args.recipes)} recipes):\n")
            print(study_table(collect(records)))
        return 0
    records = read_records(root, args.recipes, args.release_to)
    table = study_table(collect(records))
    root.mkdir(parents=True, exist_ok=True)
    (root / "table.md").write_text(table)
    print(table)
    print(f"wrote {root / 'table.md'}")
    print(f"wrote {plot_curves(root, records)}")
    if args.release_to is not None:
        (args.release_to / "README.md").write_text(release_readme(records, table, args.recipes))
        print(f"wrote {args.release_to / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
