"""Compare finished training runs and evaluations: per clip success / E_MPJPE (mm) / E_yaw (degrees)
as a Markdown table. A training run folder gives its trained policy (the first run's zero-residual
policy is added as the floor); a ``recipes/evaluate.py --out`` folder gives every policy it holds.

    python recipes/compare_runs.py runs/train_full-* runs/ablate_selfattn-* [--names full selfattn]
    python recipes/compare_runs.py runs/train_full-* eval_twist2/
"""

import argparse
import sys
from pathlib import Path

from rgmt.errors import run_main
from rgmt.evaluation.report import comparison_table, load_evaluations, with_floor


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders (evaluation.json) or evaluate.py output folders (metrics.json)")
    p.add_argument("--names", nargs="+", default=None, help="row names (default: the folders' names)")
    p.add_argument("--out", default=None, help="also write the table to this file")
    args = p.parse_args(argv)
    names = args.names or [Path(r).name for r in args.runs]
    if len(names) != len(args.runs):
        p.error(f"--names gives {len(names)} names for {len(args.runs)} runs")
    table = comparison_table(with_floor(load_evaluations(r, n) for n, r in zip(names, args.runs)))
    print(table)
    if args.out:
        Path(args.out).write_text(table + "\n")
    return table


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
