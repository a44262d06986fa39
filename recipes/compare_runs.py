"""Compare finished training runs: per clip success / E_MPJPE (mm) of each run's final evaluation,
with the zero-residual policy of the first run as the floor, as a Markdown table.

    python recipes/compare_runs.py runs/train_full-* runs/ablate_selfattn-* [--names full selfattn]
"""

import argparse
from pathlib import Path

from rgmt.evaluation.report import compare_runs, load_run_evaluation


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders holding evaluation.json")
    p.add_argument("--names", nargs="+", default=None, help="row names (default: the folders' names)")
    p.add_argument("--out", default=None, help="also write the table to this file")
    args = p.parse_args(argv)
    names = args.names or [Path(r).name for r in args.runs]
    if len(names) != len(args.runs):
        p.error(f"--names gives {len(names)} names for {len(args.runs)} runs")
    table = compare_runs({n: load_run_evaluation(r) for n, r in zip(names, args.runs)})
    print(table)
    if args.out:
        Path(args.out).write_text(table + "\n")
    return table


if __name__ == "__main__":
    main()
