"""Average the policies of a run's last checkpoints into one (stochastic weight averaging).

    python recipes/average_checkpoints.py runs/walk/checkpoints/iter_00{11..16}00.pt --out runs/walk/avg_1100_1600.pt
    python recipes/evaluate.py --checkpoint runs/walk/avg_1100_1600.pt --motions recipes/splits/lafan1_walk.json:validation
    python recipes/release.py --checkpoint runs/walk/avg_1100_1600.pt --out pretrained/my_walker ...

The actor's and critic's weights are the mean of the checkpoints'; the normalisers' running
statistics, the config and the training history (samples, hours) are the newest checkpoint's.
The file loads wherever ``--checkpoint`` or ``--run.init_from`` is taken; it cannot be resumed.
Why and what it measured: ``rgmt.training.averaging``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoints", nargs="+", help="training checkpoints of one run (any order; at least two)")
    p.add_argument("--out", required=True, help="the averaged checkpoint to write")
    args = p.parse_args(argv)

    from rgmt.training.averaging import average_checkpoints
    from rgmt.training.checkpoint import save_checkpoint, training_cost

    try:
        avg = average_checkpoints(args.checkpoints)
    except (ValueError, FileNotFoundError) as err:
        p.error(str(err))
    out = save_checkpoint(Path(args.out), avg)
    samples, hours = training_cost(avg)
    its = avg["averaged"]["iterations"]
    print(f"{out}: the mean of {len(its)} checkpoints (iterations {', '.join(map(str, its))}); "
          f"{samples / 1e6:.1f} M samples, {hours:.2f} training hours up to the newest")
    return 0


if __name__ == "__main__":
    sys.exit(main())
