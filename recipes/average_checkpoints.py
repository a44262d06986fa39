"""Average the policies of a run's last checkpoints into one (stochastic weight averaging).

    python recipes/average_checkpoints.py runs/walk/checkpoints/iter_00{11..16}00.pt --out runs/walk/avg_1100_1600.pt
    python recipes/evaluate.py --checkpoint runs/walk/avg_1100_1600.pt --motions recipes/splits/lafan1_walk.json:validation
    python recipes/release.py --checkpoint runs/walk/avg_1100_1600.pt --out pretrained/my_walker ...

Or let the validation curve choose (the release rule: the six consecutive checkpoints with the
best mean validation success, ``rgmt.training.averaging.best_window``)::

    python benchmarks/validation_curve.py --run runs/walk --motions recipes/splits/lafan1_walk.json:validation --every 100 --out runs/walk/validation
    python recipes/average_checkpoints.py --best-window 6 --run runs/walk

With several ``--curve`` files (a nominal and a perturbed validation curve, say) the window is the
best on their mean success, each curve weighing the same.

The actor's and critic's weights are the mean of the checkpoints'; the normalisers' running
statistics, the config and the training history (samples, hours) are the newest checkpoint's.
The file loads wherever ``--checkpoint`` or ``--run.init_from`` is taken; it cannot be resumed.
Why and what it measured: ``rgmt.training.averaging``.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from rgmt.errors import UserError, run_main


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoints", nargs="*", help="training checkpoints of one run (any order; at least two)")
    p.add_argument("--best-window", type=int, metavar="N",
                   help="instead: the N consecutive checkpoints of --run with the best mean validation success")
    p.add_argument("--run", type=Path, help="with --best-window: the run folder (its checkpoints/ and validation curve)")
    p.add_argument("--curve", type=Path, action="append", default=None,
                   help="with --best-window: the validation curve (default RUN/validation/curve.csv); repeat to choose on their mean")
    p.add_argument("--out", type=Path, help="the averaged checkpoint to write (default with --best-window: RUN/avg_FIRST_LAST.pt)")
    args = p.parse_args(argv)

    from rgmt.training.averaging import average_checkpoints, best_window, mean_curve
    from rgmt.training.checkpoint import save_checkpoint, training_cost

    paths = args.checkpoints
    if args.best_window is not None:
        if paths or args.run is None:
            p.error("--best-window chooses from --run's checkpoints: give --run and no checkpoint paths")
        curves = args.curve or [args.run / "validation" / "curve.csv"]
        tables = []
        for curve in curves:
            if not curve.is_file():
                p.error(f"{curve}: no validation curve (benchmarks/validation_curve.py --run {args.run} ... --out {curve.parent} writes it)")
            with curve.open() as f:
                tables.append([{k: float(v) if v not in ("", None) else float("nan") for k, v in r.items()} for r in csv.DictReader(f)])
        rows = tables[0] if len(tables) == 1 else mean_curve(tables)
        name = " + ".join(map(str, curves))
        try:
            its = best_window(rows, args.best_window)
        except ValueError as err:
            p.error(f"{name}: {err}")
        mean = sum(r["success"] for r in rows if int(r["iteration"]) in its) / len(its)
        print(f"{name}: best window of {len(its)}: iterations {its[0]}-{its[-1]}, mean validation success {100 * mean:.1f} %")
        paths = [args.run / "checkpoints" / f"iter_{i:06d}.pt" for i in its]
        args.out = args.out or args.run / f"avg_{its[0]}_{its[-1]}.pt"
    elif args.out is None or args.run is not None or args.curve is not None:
        p.error("give the checkpoints and --out, or --best-window N --run RUN")

    try:
        avg = average_checkpoints(paths)
    except UserError:
        raise  # a file that is missing or not a checkpoint: one line (rgmt.errors.run_main)
    except (ValueError, FileNotFoundError) as err:
        p.error(str(err))
    out = save_checkpoint(args.out, avg)
    samples, hours = training_cost(avg)
    its = avg["averaged"]["iterations"]
    print(f"{out}: the mean of {len(its)} checkpoints (iterations {', '.join(map(str, its))}); "
          f"{samples / 1e6:.1f} M samples, {hours:.2f} training hours up to the newest")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
