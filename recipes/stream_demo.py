"""Teleoperation demo: replay a recorded clip as a live stream into an exported policy in MuJoCo.

    python recipes/export_onnx.py --checkpoint CKPT --out export/ --references
    python recipes/stream_demo.py --onnx export/policy.onnx --reference export/references/squat.npz \\
        --source-fps 30 --latency 0.05 --jitter 0.03 --drop 0.1

The clip is resampled to --source-fps (a mocap suit or retargeter rarely runs at 50 Hz), sent
over a simulated link (latency + uniform jitter, so frames arrive out of order, and dropped
frames), buffered by rgmt.deploy.streaming.ReferenceStream and tracked by the policy with plain
MuJoCo (rgmt.deploy.mujoco_runner). The playback delay is what the stream costs: latency +
jitter + one source period + the look-ahead the window uses. Prints the tracking metrics
against the original clip next to the offline (file) run of the same policy, and the link's
counters.
"""

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import mujoco
import numpy as np

from rgmt.deploy.mujoco_runner import OnnxTracker, default_model_path, run_clip
from rgmt.deploy.npmath import quat_slerp
from rgmt.deploy.reference import load_reference
from rgmt.deploy.streaming import ReferenceStream, SimulatedLink, streamed_commands
from rgmt.errors import require_file, run_main


def resample(ref, fps: float):
    """The reference's root pose and joints at ``fps`` (lerp / slerp), as a sender would have them."""
    t = np.arange(0.0, (ref.num_frames - 1) / ref.fps + 1e-9, 1.0 / fps)
    x = t * ref.fps
    i = np.minimum(np.floor(x).astype(int), ref.num_frames - 2)
    a = (x - i)[:, None]
    lerp = lambda v: v[i] + a * (v[i + 1] - v[i])  # noqa: E731
    return lerp(ref.root_pos), quat_slerp(ref.root_quat[i], ref.root_quat[i + 1], a[:, 0]), lerp(ref.joint_pos)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", required=True)
    p.add_argument("--reference", required=True, help="reference .npz (export_onnx.py --references)")
    p.add_argument("--source-fps", type=float, default=30.0)
    p.add_argument("--latency", type=float, default=0.05, help="s")
    p.add_argument("--jitter", type=float, default=0.03, help="s, uniform extra delay per frame")
    p.add_argument("--drop", type=float, default=0.1, help="probability a frame is lost")
    p.add_argument("--lookahead", type=int, default=None, help="window offsets shown (default: the policy's; None = all L)")
    p.add_argument("--delay", type=float, default=None, help="playback delay (s); default latency + jitter + 1/fps + lookahead")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    require_file(args.onnx, "ONNX policy")
    require_file(args.reference, "reference")

    tracker = OnnxTracker(args.onnx)
    meta = tracker.meta
    ref = load_reference(args.reference)
    xml = Path(args.onnx).with_name(meta.model_file)
    model = mujoco.MjModel.from_xml_path(str(xml if xml.is_file() else default_model_path()))
    lookahead = args.lookahead if args.lookahead is not None else (meta.lookahead if meta.lookahead is not None else meta.window_half_length)
    delay = args.delay if args.delay is not None else args.latency + args.jitter + 1.0 / args.source_fps + max(0, lookahead) * meta.control_dt
    steps = args.steps or ref.num_frames - 1

    offline = run_clip(tracker, ref, model, steps=steps)
    link = SimulatedLink(*resample(ref, args.source_fps), fps=args.source_fps, latency_s=args.latency,
                         jitter_s=args.jitter, drop_prob=args.drop, rng=args.seed)
    stream = ReferenceStream(meta.control_dt, meta.window_half_length, lookahead=lookahead, buffer_s=max(1.0, 4 * delay))
    streamed = run_clip(tracker, ref, model, commands=streamed_commands(link, stream, delay), steps=steps)

    print(f"clip {ref.name}: {steps} control steps; stream {args.source_fps:g} Hz, latency {args.latency * 1000:.0f} ms, "
          f"jitter {args.jitter * 1000:.0f} ms, drop {100 * args.drop:.0f} % ({link.dropped} frames), lookahead {lookahead}, "
          f"playback delay {delay * 1000:.0f} ms")
    print(f"{'run':<10} {'success':>8} {'MPJPE':>8} {'MPKPE':>8} {'E_vel':>7} {'E_acc':>7}")
    for name, r in (("offline", offline), ("streamed", streamed)):
        print(f"{name:<10} {r.success!s:>8} {r.mpjpe_mm:>8.1f} {r.mpkpe_mm:>8.1f} {r.vel_mm_per_frame:>7.2f} {r.acc_mm_per_frame2:>7.2f}")
    print("link:", stream.stats.as_dict())
    if args.json:
        Path(args.json).write_text(json.dumps({"offline": asdict(offline), "streamed": asdict(streamed),
                                               "stats": stream.stats.as_dict(), "delay_s": delay, "dropped": link.dropped}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
