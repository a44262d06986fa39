"""Validation curve of a training run: its checkpoints on motions it never trained on.

    python benchmarks/validation_curve.py --run runs/walk --motions recipes/splits/lafan1_walk.json:validation \\
        --every 500 --peer twist2 --out runs/walk/validation
    python benchmarks/validation_curve.py --plot runs/walk/validation/curve.csv --out docs/figures/walk_validation.png

Every checkpoint ``RUN/checkpoints/iter_*.pt`` whose iteration is a multiple of ``--every`` is
evaluated with the evaluator's protocol (``recipes/evaluate.py``: whole clips from frame 0 in
segments of ``--segment-s`` seconds, ``--seeds`` noise seeds, falls as failures) on ``--motions``,
and put against the samples and the training hours it took (summed from the run's own
``perf/iteration_s``, so evaluation time is not training time). The run may still be training:
rows already in ``OUT/curve.csv`` are kept and only new checkpoints are evaluated, so the same
command extends the curve as the run goes on. The zero-residual policy and any ``--peer`` are
evaluated once on the same segments (``OUT/baselines.json``) and drawn as horizontal lines.
Each row also has the success on the upright and on the crouching segments apart
(:func:`rgmt.evaluation.falls.segment_kinds`): the pelvis staying above 0.6 m or not.
``--get-up`` measures the fallen-start test instead (:mod:`rgmt.evaluation.get_up`: each segment
start and seed one of the curriculum's fallen states, no assist, "up" by training's own
terminations within the 3-s window): its rows hold ``got_up`` and the mean time to get up.
``--perturb FAMILY[:LEVEL]`` measures the curve under a named perturbation
(``rgmt.evaluation.perturbations``; ``combined``: every family at its deploy level at once), the
robust release's second curve. The reference commands are clean (no command noise) unless the
perturbation adds some, whatever the run trained with. ``OUT/protocol.json`` records what the rows were measured on
(clips and their frames, segment length, seeds, perturbation, commands): a rerun on other motions or another protocol into the same folder is refused
rather than mixed into one curve. Writes ``OUT/curve.csv`` and ``OUT/curve.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from pathlib import Path

# the reference commands of every curve: no command noise unless --perturb sets some, whatever the
# run was trained with, so that curves of runs trained with and without it compare
CLEAN = "clean"
# every draw of a segment from its own keyed stream (rgmt.envs.streams; issue 53), not the batch's
# generator: rows measured the old way ("batch") do not extend under it
STREAMS = "segment"

# n (episodes) and the 95 % interval of the share (Wilson, pooled over episodes; issue 53): empty
# in rows measured before they were recorded
FIELDS = ("iteration", "samples", "train_hours", "success", "survival", "mpjpe_mm", "heading_deg",
          "upright_success", "crouching_success", "n", "success_ci95_lo", "success_ci95_hi")
GET_UP_FIELDS = ("iteration", "samples", "train_hours", "got_up", "time_to_get_up_s", "n", "got_up_ci95_lo", "got_up_ci95_hi")
OPTIONAL = ("upright_success", "crouching_success", "time_to_get_up_s",  # empty where not measured (or none got up)
            "n", "success_ci95_lo", "success_ci95_hi", "got_up_ci95_lo", "got_up_ci95_hi")
TRACKING_METRICS = (("success", "success (%)", 100.0), ("survival", "survival (%)", 100.0), ("mpjpe_mm", "E_MPJPE (mm)", 1.0))
GET_UP_METRICS = (("got_up", "got up from fallen starts (%)", 100.0), ("time_to_get_up_s", "time to get up (s)", 1.0))
_ITER = re.compile(r"^iter_(\d+)\.pt$")


def checkpoints(run: Path, every: int) -> list[tuple[int, Path]]:
    """(iteration, path) of the run's kept checkpoints at multiples of ``every``, oldest first."""
    found = []
    for p in sorted((run / "checkpoints").glob("iter_*.pt")):
        m = _ITER.match(p.name)
        if m and int(m[1]) % every == 0:
            found.append((int(m[1]), p))
    return found


def read_curve(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: (int(v) if k in ("iteration", "samples") else float(v) if v not in ("", None) else float("nan"))
                 for k, v in row.items()} for row in csv.DictReader(f)]


def write_curve(path: Path, rows: list[dict], fields: tuple[str, ...] = FIELDS) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in sorted(rows, key=lambda r: r["iteration"]):
            w.writerow({k: ("" if k in OPTIONAL and (k not in r or math.isnan(r[k])) else r[k]) for k in fields})


def parse_baselines(items: list[str]) -> list[tuple[str, str]]:
    """``--baseline NAME=CHECKPOINT`` pairs, the file checked to exist before anything runs."""
    out = []
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise SystemExit(f"--baseline {item}: give NAME=CHECKPOINT")
        if not Path(path).is_file():
            raise SystemExit(f"--baseline {item}: {path} does not exist")
        out.append((name, path))
    return out


def get_up_row(pol, library, segment_s: float, seeds: int) -> dict:
    """The fallen-start test of one loaded policy on every segment start of ``library``."""
    from rgmt.evaluation.get_up import GetUpConfig, get_up_policy

    cfg = GetUpConfig(segment_s=segment_s, seeds=tuple(range(max(1, seeds))),
                      window_s=pol.config.env.fall_recovery.window_s)
    summary = get_up_policy(pol.actor, library, pol.config.env, pol.config.transforms, cfg)
    lo, hi = summary["got_up_ci95"]
    return {"got_up": float(summary["got_up"]), "time_to_get_up_s": float(summary["time_to_get_up_s"]),
            "n": summary["episodes"], "got_up_ci95_lo": float(lo), "got_up_ci95_hi": float(hi)}


def _row(aggregate: dict) -> dict:
    row = {k: float(aggregate[k]) for k in ("success", "survival", "mpjpe_mm", "heading_deg")}
    if aggregate.get("success_ci95"):
        row.update(n=aggregate["n"], success_ci95_lo=float(aggregate["success_ci95"][0]),
                   success_ci95_hi=float(aggregate["success_ci95"][1]))
    return row


def interval_band(ax, xs: list[float], rows: list[dict], key: str, scale: float, **style) -> None:
    """Shade the 95 % interval of ``key`` where the rows have it (``KEY_ci95_lo`` / ``_hi``)."""
    pts = [(x, r[key + "_ci95_lo"], r[key + "_ci95_hi"]) for x, r in zip(xs, rows)
           if not math.isnan(r.get(key + "_ci95_lo", float("nan")))]
    if pts:
        x, lo, hi = zip(*pts)
        ax.fill_between(x, [v * scale for v in lo], [v * scale for v in hi], alpha=0.15, lw=0, **style)


def _by_kind(result, library) -> dict:
    """Success on the upright and the crouching segments apart (:func:`rgmt.evaluation.falls.segment_kinds`;
    NaN where the motions have none); segments whose reference floats at the start are in neither."""
    from rgmt.evaluation.falls import segment_kinds, success_by_kind

    kinds = success_by_kind(result.episodes, segment_kinds(result.episodes, library))
    return {f"{k}_success": kinds[k][1] if k in kinds else float("nan") for k in ("upright", "crouching")}


def protocol(library, motions: list[str], segment_s: float, seeds: int, perturb: str | None = None) -> dict:
    """What a curve's rows were measured on: the clips by name and length (not the spelling of
    ``--motions``, which may name the same files another way), the segment length, the seeds and
    the perturbation (None: nominal)."""
    return {"clips": {c.name: c.num_frames for c in library.clips}, "segment_s": float(segment_s), "seeds": int(seeds),
            "motions": list(motions), "perturbation": perturb, "commands": CLEAN, "streams": STREAMS}


def parse_perturb(text: str | None):
    """``--perturb FAMILY[:LEVEL]`` (level default deploy) as a Perturbation, or None."""
    if not text:
        return None
    from rgmt.evaluation.perturbations import DEPLOY, perturbation

    family, _, level = text.partition(":")
    try:
        return perturbation(family, level or DEPLOY)
    except KeyError as err:
        raise SystemExit(f"--perturb {text}: {err.args[0]}") from None


def check_protocol(path: Path, current: dict, has_rows: bool, trained_command_noise: float = 0.0) -> None:
    """Refuse to extend ``OUT`` measured on another protocol; record the protocol on first use.

    Curves from before ``"commands"`` was recorded ran the commands at the run's training noise
    level: the same protocol as clean commands only where that level is 0 (``trained_command_noise``).
    """
    if not path.is_file():
        if has_rows:  # a folder from before protocol.json: its rows are taken as measured on this one
            print(f"{path.parent}: no protocol.json beside curve.csv; recording this run's protocol for its rows")
        path.write_text(json.dumps(current, indent=2))
        return
    saved = json.loads(path.read_text())
    if "commands" not in saved and trained_command_noise == 0.0:
        saved["commands"] = CLEAN
        path.write_text(json.dumps(saved, indent=2))
    saved.setdefault("streams", "batch")  # curves from before keyed streams drew each batch's noise from one generator
    differ = [k for k in ("clips", "segment_s", "seeds", "perturbation", "commands", "test", "streams") if saved.get(k) != current.get(k)]
    if differ:
        detail = "; ".join(f"{k}: saved {saved.get(k)!r}, now {current.get(k)!r}" for k in differ if k != "clips")
        if "clips" in differ:
            a, b = set(saved.get("clips") or {}), set(current["clips"])
            detail = "; ".join(x for x in (f"clips only in the saved curve: {sorted(a - b)}" if a - b else "",
                                          f"clips only now: {sorted(b - a)}" if b - a else "",
                                          "same clips, other lengths" if a == b else "", detail) if x)
        raise SystemExit(f"{path.parent} holds a curve measured on another protocol ({detail}); "
                         "give another --out or remove that folder")


def evaluate_baselines(library, cfg, env_config, transforms_config, peers: list[str]) -> dict[str, dict]:
    from rgmt.evaluation import ZeroResidualPolicy, evaluate, evaluate_peer
    from rgmt.evaluation.peers import make_peer

    out = {"zero-residual": _row(evaluate(ZeroResidualPolicy(), library, env_config, transforms_config, cfg).aggregate)}
    for name in peers:
        out[name] = _row(evaluate_peer(make_peer(name), library, cfg).aggregate)
    return out


def plot(curves: dict[str, list[dict]], baselines: dict[str, dict], out: Path, title: str = "",
         metrics: tuple = TRACKING_METRICS) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(metrics), figsize=(4.7 * len(metrics), 7.5), squeeze=False)
    for r, (xkey, xlabel, xscale) in enumerate((("samples", "samples (millions)", 1e-6), ("train_hours", "training hours", 1.0))):
        for c, (key, label, scale) in enumerate(metrics):
            ax = axes[r, c]
            for name, rows in curves.items():
                rows = sorted(rows, key=lambda row: row["iteration"])
                xs = [row[xkey] * xscale for row in rows]
                line, = ax.plot(xs, [row[key] * scale for row in rows], marker="o", ms=3, label=name)
                interval_band(ax, xs, rows, key, scale, color=line.get_color())
            for i, (name, b) in enumerate(baselines.items()):
                if key in b and not math.isnan(b[key]):
                    ax.axhline(b[key] * scale, ls="--", lw=1, color=f"C{i + len(curves)}", label=name)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if label.endswith("(%)"):
                ax.set_ylim(-2, 102)
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", help="run folder (holds checkpoints/iter_*.pt)")
    p.add_argument("--motions", nargs="+", help="validation motions: files, folders or FILE.json:SET")
    p.add_argument("--every", type=int, default=500, help="evaluate checkpoints at multiples of this iteration")
    p.add_argument("--seeds", type=int, default=2, help="rollouts per segment (noise seeds 0..n-1)")
    p.add_argument("--segment-s", type=float, default=10.0)
    p.add_argument("--peer", action="append", default=[], help="released tracker drawn as a baseline (e.g. twist2)")
    p.add_argument("--baseline", action="append", default=[], metavar="NAME=CHECKPOINT",
                   help="a checkpoint or release drawn as a baseline (evaluated once, e.g. the policy a fine-tune started from)")
    p.add_argument("--get-up", action="store_true", help="the fallen-start test at every segment start instead of tracking")
    p.add_argument("--perturb", default=None, metavar="FAMILY[:LEVEL]", help="measure under this perturbation (combined: all at deploy)")
    p.add_argument("--out", required=True, help="output folder (or PNG path with --plot)")
    p.add_argument("--plot", nargs="+", metavar="CSV", help="only plot these curve.csv files (with baselines.json beside the first)")
    p.add_argument("--title", default="")
    args = p.parse_args(argv)

    if args.plot:
        # named by their run: RUN/validation/curve.csv is "RUN" (two curves must not share a name)
        names = [Path(c).parent.parent.name if Path(c).parent.name == "validation" else Path(c).parent.name for c in args.plot]
        if len(set(names)) < len(names):
            names = [str(Path(c).parent) for c in args.plot]
        curves = {n: read_curve(Path(c)) for n, c in zip(names, args.plot)}
        bpath = Path(args.plot[0]).with_name("baselines.json")
        baselines = json.loads(bpath.read_text()) if bpath.is_file() else {}
        get_up = any("got_up" in r for rows in curves.values() for r in rows)
        print(plot(curves, baselines, Path(args.out), args.title, GET_UP_METRICS if get_up else TRACKING_METRICS))
        return 0
    if not args.run or not args.motions:
        p.error("--run and --motions are needed (or --plot)")

    from rgmt.envs.tracking_env import make_library
    from rgmt.evaluation import EvaluationConfig, evaluate, load_checkpoint_policy
    from rgmt.training.checkpoint import load_checkpoint, training_cost

    parse_baselines(args.baseline)
    run, out = Path(args.run), Path(args.out)
    todo = checkpoints(run, args.every)
    if not todo:
        p.error(f"{run}/checkpoints holds no iter_*.pt at multiples of {args.every}")
    library = make_library(args.motions, "cpu")
    cfg = EvaluationConfig(segment_s=args.segment_s, seeds=tuple(range(max(1, args.seeds))), progress=False,
                           perturbation=parse_perturb(args.perturb), command_noise_level=0.0)
    curve_path = out / "curve.csv"
    rows = read_curve(curve_path)
    out.mkdir(parents=True, exist_ok=True)
    trained = load_checkpoint(todo[0][1])["config"]["transforms"]["command_noise"]["level"]
    measured = protocol(library, args.motions, args.segment_s, len(cfg.seeds), args.perturb)
    if args.get_up:
        if args.perturb or args.peer:
            p.error("--get-up runs the fallen-start test alone (no --perturb, no --peer)")
        measured["test"] = "get_up"
    check_protocol(out / "protocol.json", measured, bool(rows), float(trained))
    done = {r["iteration"] for r in rows}
    print(f"{library}; {len(todo)} checkpoints at multiples of {args.every}, {len(done)} already in {curve_path}")
    for it, path in todo:
        if it in done:
            continue
        ckpt = load_checkpoint(path)
        samples, hours = training_cost(ckpt)
        pol = load_checkpoint_policy(path, library=library)
        if args.get_up:
            rows.append({"iteration": it, "samples": samples, "train_hours": hours,
                         **get_up_row(pol, library, args.segment_s, args.seeds)})
            write_curve(curve_path, rows, GET_UP_FIELDS)
            r = rows[-1]
            print(f"iter {it:6d}  {samples / 1e6:6.1f} M samples  {hours:5.2f} h  got up {100 * r['got_up']:5.1f} % "
                  f"(mean {r['time_to_get_up_s']:.2f} s)", flush=True)
            continue
        result = evaluate(pol.actor, library, pol.config.env, pol.config.transforms, cfg)
        agg, kinds = result.aggregate, _by_kind(result, library)
        rows.append({"iteration": it, "samples": samples, "train_hours": hours, **_row(agg), **kinds})
        write_curve(curve_path, rows)
        print(f"iter {it:6d}  {samples / 1e6:6.1f} M samples  {hours:5.2f} h  success {100 * agg['success']:5.1f} %  "
              f"survival {100 * agg['survival']:5.1f} %  E_MPJPE {agg['mpjpe_mm']:6.1f} mm  E_yaw {agg['heading_deg']:5.1f} deg  "
              f"(upright {100 * kinds['upright_success']:5.1f} %, crouching {100 * kinds['crouching_success']:5.1f} %)", flush=True)
    bpath = out / "baselines.json"
    baselines = json.loads(bpath.read_text()) if bpath.is_file() else {}
    for name, path in parse_baselines(args.baseline):
        if name not in baselines:
            pol = load_checkpoint_policy(path, library=library)
            if args.get_up:
                baselines[name] = get_up_row(pol, library, args.segment_s, args.seeds)
            else:
                baselines[name] = _row(evaluate(pol.actor, library, pol.config.env, pol.config.transforms, cfg).aggregate)
            bpath.write_text(json.dumps(baselines, indent=2))
    if args.get_up:
        if "zero-residual" not in baselines:  # the floor: drops that land close enough to upright
            from rgmt.evaluation import ZeroResidualPolicy

            pol = load_checkpoint_policy(todo[-1][1], library=library)
            pol.actor = ZeroResidualPolicy()
            baselines["zero-residual"] = get_up_row(pol, library, args.segment_s, args.seeds)
            bpath.write_text(json.dumps(baselines, indent=2))
        for name, b in baselines.items():
            print(f"{name:>14}: got up {100 * b['got_up']:5.1f} %")
        print(plot({run.name: rows}, baselines, out / "curve.png", args.title or f"{run.name}: get-up on {' '.join(args.motions)}",
                   GET_UP_METRICS))
        return 0
    missing = [n for n in ["zero-residual", *args.peer] if n not in baselines]
    if missing:
        pol = load_checkpoint_policy(todo[-1][1], library=library)
        baselines |= evaluate_baselines(library, cfg, pol.config.env, pol.config.transforms, [n for n in args.peer if n in missing])
        bpath.write_text(json.dumps(baselines, indent=2))
    for name, b in baselines.items():
        print(f"{name:>14}: success {100 * b['success']:5.1f} %  survival {100 * b['survival']:5.1f} %  E_MPJPE {b['mpjpe_mm']:6.1f} mm  "
              f"E_yaw {b['heading_deg']:5.1f} deg")
    print(plot({run.name: rows}, baselines, out / "curve.png", args.title or f"{run.name} on {' '.join(args.motions)}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
