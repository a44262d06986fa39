"""Replay a motion as a live teleoperation source: pose messages (rgmt.deploy.teleop, version 1) over UDP.

    python recipes/teleop_replay.py --reference ref.npz --port 15025 --jitter 0.05 --drop 0.05 --bad-every 10
    python -m rgmt.deploy.controller --onnx export/policy.onnx --teleop-port 15025 --interface lo

Sends the clip at 30 Hz in real time (each message up to ``--jitter`` s late, which reorders
them when it exceeds the 33 ms period), drops a fraction ``--drop``, and with ``--bad-every N``
sends a bad message (truncated, oversized, wrong magic, wrong version, NaN; in turn) after every
N-th good one. Prints what was sent as JSON. ``--motions FILE[START:END]`` reads any motion file
(needs the training stack); ``--reference`` a reference .npz (numpy only).
"""

import argparse
import json
import sys

from rgmt.deploy.reference import load_reference
from rgmt.deploy.teleop import DEFAULT_PORT, replay
from rgmt.errors import run_main


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--reference", help="reference .npz (MotionLibrary.export_reference)")
    src.add_argument("--motions", nargs="+", help="one motion file, optionally FILE[START:END]")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=DEFAULT_PORT)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--jitter", type=float, default=0.0, help="max extra send delay per message (s)")
    p.add_argument("--drop", type=float, default=0.0, help="probability of dropping a message")
    p.add_argument("--bad-every", type=int, default=0, help="send a bad message after every N-th good one (0: none)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.reference:
        ref = load_reference(args.reference)
    else:
        import tempfile
        from pathlib import Path

        from rgmt.envs.tracking_env import make_library

        lib = make_library(args.motions, "cpu")
        ref = load_reference(lib.export_reference(0, Path(tempfile.mkdtemp()) / "ref.npz"))
    sent = replay(ref.root_pos, ref.root_quat, ref.joint_pos, ref.fps, args.port, args.host, args.fps, args.jitter,
                  args.drop, args.bad_every, args.seed)
    print(json.dumps(sent))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
