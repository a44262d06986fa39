"""A training run longer than a session, kept resumable from the repository itself.

    python recipes/long_run.py run pretrained/g1_general_lafan1/training          # start, or resume where it stopped
    python recipes/long_run.py validate pretrained/g1_general_lafan1/training     # extend the validation curves
    python recipes/long_run.py save pretrained/g1_general_lafan1/training         # the resume state into the folder
    python recipes/long_run.py status pretrained/g1_general_lafan1/training       # where it is, without running anything
    python recipes/long_run.py figure pretrained/g1_general_lafan1/training       # every validation curve in one PNG
    python recipes/long_run.py amend pretrained/g1_general_lafan1/training --why "..." -- --env.reward.recovery_height_weight 1

The folder holds ``plan.json`` (the recipe, the flags of the first start, the run folder, the
validation sets) and, once saved, what a new machine needs to go on: ``resume.pt`` (the newest
checkpoint with its optimiser, normaliser, curriculum, sampler and RNG state; at most
``max_resume_mb``), ``history.npz`` (every logged scalar of the run, which the checkpoint carries
too but as Python lists that would outgrow the limit: 660 bytes an iteration), ``state.json`` (its
iteration, samples, hours and sha256) and ``validation/<set>/`` (each curve's rows, baselines and
protocol).

``run`` resumes from the run folder's ``checkpoints/last.pt`` when the machine still has it, else
from the folder's ``resume.pt`` (into the same run folder; the validation records are copied
back so the curves go on rather than start again), else starts the run with the plan's flags.
Flags after ``--`` go to the recipe: on a resume only those a resume accepts
(``rgmt.training.config.RESUMABLE_FIELDS``: threads, logging, ``--run.stop_at``).
``validate`` runs ``benchmarks/validation_curve.py`` for every set of the plan on every kept
checkpoint at multiples of its ``every`` that the curve does not have yet; a set with
``"suite": true`` runs ``recipes/robustness.py --quick`` (the perturbation suite at its deploy
levels, one seed) on every ``every``-th checkpoint instead. ``amend`` records a change of method
in the plan (``amendments``: iteration, flags, why); every later ``run`` resumes with
``--amend`` and those flags (``rgmt.training.config.AMENDABLE_FIELDS``), the checkpoint keeps
the change with its iteration, and the figure marks it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESUME, STATE, HISTORY = "resume.pt", "state.json", "history.npz"


def load_plan(folder: Path) -> dict:
    path = folder / "plan.json"
    if not path.is_file():
        raise SystemExit(f"{folder}: no plan.json (the recipe, its first flags, the run folder, the validation sets)")
    plan = json.loads(path.read_text())
    missing = [k for k in ("recipe", "start", "run_dir", "validation") if k not in plan]
    if missing:
        raise SystemExit(f"{path}: missing {', '.join(missing)}")
    return plan


def run_dir(plan: dict, given: str | None) -> Path:
    """The run folder: ``--run-dir``, else the plan's (relative to the repository root)."""
    path = Path(given or plan["run_dir"]).expanduser()
    return path if path.is_absolute() else (ROOT / path).resolve()


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def resume_source(folder: Path, run: Path) -> Path | None:
    """What ``run`` continues from: the machine's own last checkpoint, else the committed one."""
    for path in (run / "checkpoints" / "last.pt", folder / RESUME):
        if path.is_file():
            return path
    return None


def write_history(history: dict, path: Path) -> None:
    """``{key: [(step, value), ...]}`` as compressed arrays (steps int64, values float32)."""
    import numpy as np

    arrays = {}
    for i, (key, rows) in enumerate(sorted(history.items())):
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, 2)
        arrays[f"k{i}_steps"], arrays[f"k{i}_values"] = rows[:, 0].astype(np.int64), rows[:, 1].astype(np.float32)
    arrays["keys"] = np.array(sorted(history), dtype=object)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def read_history(path: Path) -> dict:
    import numpy as np

    with np.load(path, allow_pickle=True) as f:
        return {str(k): list(zip(f[f"k{i}_steps"].tolist(), f[f"k{i}_values"].astype(float).tolist()))
                for i, k in enumerate(f["keys"])}


def committed_checkpoint(folder: Path) -> dict:
    """The committed resume state with its history put back."""
    from rgmt.training.checkpoint import load_checkpoint

    ckpt = load_checkpoint(folder / RESUME, require=("optimizer",))
    if (folder / HISTORY).is_file():
        ckpt["history"] = read_history(folder / HISTORY)
    return ckpt


def materialise(folder: Path, run: Path) -> Path:
    """The committed resume state as a whole checkpoint in the run folder (what ``--resume`` reads)."""
    from rgmt.training.checkpoint import save_checkpoint

    return save_checkpoint(run / "checkpoints" / "from_repository.pt", committed_checkpoint(folder))


def restore_records(folder: Path, run: Path) -> list[str]:
    """Copy the committed validation records into a run folder that lacks them (a new machine)."""
    restored = []
    for src in sorted((folder / "validation").glob("*/curve.csv")):
        dst = run / "validation" / src.parent.name
        if not (dst / "curve.csv").is_file():
            dst.mkdir(parents=True, exist_ok=True)
            for f in src.parent.iterdir():
                if f.is_file():
                    shutil.copy2(f, dst / f.name)
            restored.append(src.parent.name)
    return restored


def command(plan: dict, folder: Path, run: Path, extra: list[str]) -> list[str]:
    from rgmt.training.config import resumable_flags

    source = resume_source(folder, run)
    script = [sys.executable, str(ROOT / plan["recipe"])]
    if source is None:
        return [*script, *plan["start"], "--run-dir", str(run), *extra]
    if source == folder / RESUME:  # the run reads it whole, history included, from the run folder
        source = run / "checkpoints" / "from_repository.pt"
    return [*script, "--resume", str(source), "--run-dir", str(run), *amend_flags(plan), *resumable_flags(extra)]


def amend_flags(plan: dict) -> list[str]:
    """``--amend`` and every amendment's flags in order (a later one wins): each resume passes them
    all, and a checkpoint that has them already records nothing new."""
    flags = [f for a in plan.get("amendments", []) for f in a["flags"]]
    return ["--amend", *flags] if flags else []


def cmd_run(args, plan, folder, run) -> int:
    argv = command(plan, folder, run, args.extra)
    if args.dry_run:
        print(" ".join(argv))
        return 0
    if resume_source(folder, run) == folder / RESUME:
        print(f"{run} has no last.pt: resuming from the committed {folder / RESUME}")
        materialise(folder, run)
    restored = restore_records(folder, run)
    if restored:
        print(f"restored the validation records of {', '.join(restored)} into {run / 'validation'}")
    print(" ".join(argv), flush=True)
    return subprocess.call(argv, cwd=ROOT)


def validation_argv(entry: dict, run: Path, every: int) -> list[str]:
    argv = [sys.executable, str(ROOT / "benchmarks" / "validation_curve.py"), "--run", str(run), "--motions", *entry["motions"],
            "--every", str(entry.get("every", every)), "--seeds", str(entry.get("seeds", 2)),
            "--out", str(run / "validation" / entry["name"])]
    if entry.get("get_up"):
        argv.append("--get-up")
    if entry.get("perturb"):
        argv += ["--perturb", entry["perturb"]]
    for peer in entry.get("peers", []):
        argv += ["--peer", peer]
    for name, path in entry.get("baselines", {}).items():
        argv += ["--baseline", f"{name}={path}"]
    return argv


def suite_argvs(entry: dict, run: Path) -> list[list[str]]:
    """``recipes/robustness.py --quick`` (every family at its deploy level, one seed) on each kept
    checkpoint at multiples of the entry's ``every`` that has no result yet."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from validation_curve import checkpoints

    out = []
    for it, path in checkpoints(run, int(entry["every"])):
        dst = run / "validation" / entry["name"] / f"iter_{it:06d}"
        if not (dst / "robustness.json").is_file():
            out.append([sys.executable, str(ROOT / "recipes" / "robustness.py"), "--checkpoint", str(path), "--motions",
                        *entry["motions"], "--quick", *entry.get("args", []), "--out", str(dst)])
    return out


def cmd_validate(args, plan, folder, run) -> int:
    restore_records(folder, run)
    every = int(plan["validation"].get("every", 500))
    for entry in plan["validation"]["sets"]:
        if args.only and entry["name"] not in args.only:
            continue
        if entry.get("suite"):
            for argv in suite_argvs(entry, run):
                print(f"--- {entry['name']}: {' '.join(argv)}", flush=True)
                rc = subprocess.call(argv, cwd=ROOT)
                if rc:
                    return rc
            continue
        argv = validation_argv(entry, run, every)
        print(f"--- {entry['name']}: {' '.join(argv)}", flush=True)
        rc = subprocess.call(argv, cwd=ROOT)
        if rc:
            return rc
    return 0


def checkpoint_state(ckpt: dict) -> dict:
    from rgmt.training.checkpoint import training_cost

    samples, hours = training_cost(ckpt)
    return {"iteration": int(ckpt["iteration"]), "samples": samples, "train_hours": round(hours, 4),
            "iterations_planned": int(ckpt["config"]["run"]["iterations"])}


def cmd_save(args, plan, folder, run) -> int:
    last = run / "checkpoints" / "last.pt"
    if not last.is_file():
        raise SystemExit(f"{run}: no checkpoints/last.pt to save")
    from rgmt.training.checkpoint import load_checkpoint, save_checkpoint

    ckpt = load_checkpoint(last, require=("optimizer",))
    state = checkpoint_state(ckpt)
    history = ckpt.pop("history", {})
    folder.mkdir(parents=True, exist_ok=True)
    tmp = save_checkpoint(folder / (RESUME + ".tmp"), ckpt)
    limit = float(plan.get("max_resume_mb", 10.0))
    size = tmp.stat().st_size / 2**20
    if size > limit:
        tmp.unlink()
        raise SystemExit(f"{last} without its history is {size:.1f} MB, over the plan's max_resume_mb {limit:g}: not saved")
    write_history(history, folder / HISTORY)
    tmp.replace(folder / RESUME)
    state |= {"sha256": sha256(folder / RESUME), "size_mb": round(size, 2),
              "history_mb": round((folder / HISTORY).stat().st_size / 2**20, 2),
              "saved": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    (folder / STATE).write_text(json.dumps(state, indent=2) + "\n")
    kept = []
    for result in sorted((run / "validation").glob("*/iter_*/robustness.json")):  # the suite's rows
        dst = folder / "validation" / result.parent.parent.name / result.parent.name
        dst.mkdir(parents=True, exist_ok=True)
        for name in ("robustness.json", "table.txt"):
            if (result.parent / name).is_file():
                shutil.copy2(result.parent / name, dst / name)
        kept.append(f"{result.parent.parent.name}/{result.parent.name}")
    for curve in sorted((run / "validation").glob("*/curve.csv")):
        dst = folder / "validation" / curve.parent.name
        dst.mkdir(parents=True, exist_ok=True)
        for name in ("curve.csv", "baselines.json", "protocol.json", "curve.png"):
            if (curve.parent / name).is_file():
                shutil.copy2(curve.parent / name, dst / name)
        kept.append(curve.parent.name)
    print(f"saved iteration {state['iteration']} ({state['samples'] / 1e6:.1f} M samples, {state['train_hours']:.2f} h, "
          f"{size:.1f} MB) to {folder / RESUME}; validation records: {', '.join(kept) or 'none yet'}")
    return 0


def cmd_amend(args, plan, folder, run) -> int:
    """Record a change of method in the plan (the flags after ``--``, why, from which iteration):
    ``run`` resumes with them from then on (``--resume --amend``), and the figure marks the point."""
    from rgmt.training.config import AMENDABLE_FIELDS, amendable

    if not args.extra:
        raise SystemExit("amend: give the flags after --, e.g. -- --env.reward.recovery_height_weight 1")
    if not args.why:
        raise SystemExit("amend: say why with --why (it goes on the record beside the flags)")
    bad = [f for f in args.extra if f.startswith("--") and not amendable(f[2:])]
    if bad:
        raise SystemExit(f"amend: {', '.join(bad)} cannot change mid-run (may: {', '.join(AMENDABLE_FIELDS)}, env.reward.*, curriculum.*)")
    source = resume_source(folder, run)
    if source is None:
        raise SystemExit(f"{run}: the run has not started; put the flags in the plan's start instead")
    from rgmt.training.checkpoint import load_checkpoint

    ckpt = committed_checkpoint(folder) if source == folder / RESUME else load_checkpoint(source)
    entry = {"iteration": int(ckpt["iteration"]), "flags": list(args.extra), "why": args.why}
    plan.setdefault("amendments", []).append(entry)
    (folder / "plan.json").write_text(json.dumps(plan, indent=2) + "\n")
    print(f"amendment from iteration {entry['iteration']}: {' '.join(entry['flags'])} (stop the run and `run` again to apply it)")
    return 0


def cmd_status(args, plan, folder, run) -> int:
    source = resume_source(folder, run)
    print(f"run folder: {run}")
    if source is None:
        print("not started: `run` starts it with the plan's flags")
        return 0
    from rgmt.training.checkpoint import load_checkpoint

    ckpt = committed_checkpoint(folder) if source == folder / RESUME else load_checkpoint(source)
    print(f"resumes from {source}: {json.dumps(checkpoint_state(ckpt))}")
    for a in plan.get("amendments", []):
        print(f"amended from iteration {a['iteration']}: {' '.join(a['flags'])} ({a['why'][:100]}{'...' if len(a['why']) > 100 else ''})")
    committed = folder / STATE
    if committed.is_file():
        print(f"committed: {committed.read_text().strip()}")
    for curve in sorted((run / "validation").glob("*/curve.csv")):
        rows = curve.read_text().strip().splitlines()
        print(f"validation {curve.parent.name}: {len(rows) - 1} rows; last: {rows[-1] if len(rows) > 1 else '-'}")
    return 0


def cmd_figure(args, plan, folder, run) -> int:
    """One figure of every validation set's headline metric against samples and hours, with the
    baselines each set measured (dashed): where the run is, at a glance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from validation_curve import interval_band, read_curve

    sets = [e for e in plan["validation"]["sets"] if (run / "validation" / e["name"] / "curve.csv").is_file()]
    if not sets:
        raise SystemExit(f"{run / 'validation'}: no curves yet (run `validate` first)")
    fig, axes = plt.subplots(2, len(sets), figsize=(4.8 * len(sets), 7), squeeze=False)
    for c, entry in enumerate(sets):
        base = run / "validation" / entry["name"]
        rows = sorted(read_curve(base / "curve.csv"), key=lambda r: r["iteration"])
        key, label = ("got_up", "got up (%)") if entry.get("get_up") else ("success", "success (%)")
        baselines = json.loads((base / "baselines.json").read_text()) if (base / "baselines.json").is_file() else {}
        for r, (x, xlabel, scale) in enumerate((("samples", "samples of this run (millions)", 1e-6),
                                                ("train_hours", "training hours (this run)", 1.0))):
            ax = axes[r, c]
            offset = plan.get("samples_before" if x == "samples" else "hours_before", 0.0)  # what the start cost
            xs = [(row[x] - offset) * scale for row in rows]
            line, = ax.plot(xs, [100 * row[key] for row in rows], marker="o", ms=3, label=plan.get("name", run.name))
            interval_band(ax, xs, rows, key, 100.0, color=line.get_color())  # the 95 % interval, where recorded
            for i, (name, b) in enumerate(baselines.items()):
                if key in b:
                    ax.axhline(100 * b[key], ls="--", lw=1, color=f"C{i + 1}", label=name)
            its = [row["iteration"] for row in rows]
            for a in plan.get("amendments", []):  # where the method changed
                if its and its[0] <= a["iteration"] <= its[-1]:  # inside the curve: no marker extrapolated past its rows
                    at = float(np.interp(a["iteration"], its, [row[x] for row in rows]))
                    ax.axvline((at - offset) * scale, color="0.4", ls=":", lw=1)
            ax.set_ylim(-2, 102)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            ax.set_title(f"{entry['name']}: {' '.join(entry['motions'])}", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0, c].legend(fontsize=7)
    fig.tight_layout()
    out = Path(args.out or folder / "validation.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(out)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", choices=("run", "validate", "save", "status", "figure", "amend"))
    p.add_argument("folder", help="the run's folder in the repository (holds plan.json)")
    p.add_argument("--run-dir", default=None, help="the run folder (default: the plan's)")
    p.add_argument("--dry-run", action="store_true", help="run: print the command only")
    p.add_argument("--only", nargs="+", default=None, help="validate: these sets only")
    p.add_argument("--out", default=None, help="figure: the PNG (default: FOLDER/validation.png)")
    p.add_argument("--why", default=None, help="amend: the reason, kept in plan.json beside the flags")
    args = p.parse_args(argv)
    args.extra = extra
    folder = Path(args.folder)
    plan = load_plan(folder)
    run = run_dir(plan, args.run_dir)
    actions = {"run": cmd_run, "validate": cmd_validate, "save": cmd_save, "status": cmd_status, "figure": cmd_figure,
               "amend": cmd_amend}
    return actions[args.action](args, plan, folder, run)


if __name__ == "__main__":
    from rgmt.errors import run_main

    sys.exit(run_main(main))  # a user's mistake: one line, status 2
