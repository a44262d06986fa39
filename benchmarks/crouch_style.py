"""How a motion set crouches: torso lean and where the pelvis is over the feet, on its low frames.

    python benchmarks/crouch_style.py --set train=recipes/splits/lafan1_corpus.json:train \\
        --set validation=recipes/splits/lafan1_walk.json:validation --plot crouch_style.png

A policy falls where its unseen reference asks for a pose that none of its training clips held
(``docs/results/walking-corpus.md``: the walking release completes 97 % of subject 3's upright
segments and 18 % of the crouching ones). The pelvis height alone does not say whether a
training set crouches the way a validation set does: a deep squat under an upright torso and a
stoop with the torso near horizontal and the pelvis ahead of the feet are both "low". So for
every frame whose pelvis is below ``--below`` (m), this prints per clip and per set the torso's
lean (the torso link's z-axis from vertical) and the pelvis's horizontal offset ahead of the
ankles' midpoint in its heading frame, and how much of each set's low frames lies near some low
frame of each set before it (``--near``: lean, offset and pelvis height all within range).
"""

from __future__ import annotations

import argparse
import math
import sys

import torch


def low_frame_style(library, below: float) -> dict[str, torch.Tensor]:
    """Per low frame of ``library`` (pelvis below ``below`` m): its clip, pelvis height, torso
    lean (deg) and pelvis offset ahead of the ankles (m, heading frame)."""
    from rgmt.math.quaternion import quat_apply, quat_yaw
    from rgmt.robot import g1

    pos, quat = library.frames["body_pos_w"], library.frames["body_quat_w"]
    pelvis, torso, left, right = (int(i) for i in library.body_index(
        [g1.ROOT_BODY, "torso_link", "left_ankle_roll_link", "right_ankle_roll_link"]))
    height = pos[:, pelvis, 2]
    up = quat_apply(quat[:, torso], torch.tensor([0.0, 0.0, 1.0]).expand(len(height), 3))
    lean = torch.rad2deg(torch.acos(up[:, 2].clamp(-1.0, 1.0)))
    yaw = quat_yaw(quat[:, pelvis])
    offset = pos[:, pelvis, :2] - 0.5 * (pos[:, left, :2] + pos[:, right, :2])
    ahead = offset[:, 0] * torch.cos(yaw) + offset[:, 1] * torch.sin(yaw)
    clip, _ = library.locate(torch.arange(library.num_frames, device=height.device))
    low = height < below
    return {"clip": clip[low], "height": height[low], "lean": lean[low], "ahead": ahead[low]}


def near_share(query: dict, reference: dict, near: tuple[float, float, float]) -> float:
    """Share of ``query``'s low frames with a ``reference`` low frame within ``near`` (lean deg,
    ahead m, height m) on every axis."""
    if len(query["lean"]) == 0:
        return float("nan")
    if len(reference["lean"]) == 0:
        return 0.0
    scale = torch.tensor(near, dtype=torch.float64)
    q = torch.stack([query[k].double() for k in ("lean", "ahead", "height")], -1) / scale
    r = torch.stack([reference[k].double() for k in ("lean", "ahead", "height")], -1) / scale
    hit = torch.zeros(len(q), dtype=torch.bool)
    for chunk in range(0, len(q), 2048):  # Chebyshev distance <= 1: within range on every axis
        d = torch.cdist(q[chunk:chunk + 2048], r, p=math.inf)
        hit[chunk:chunk + 2048] = (d <= 1.0).any(-1)
    return float(hit.double().mean())


def plot(styles: dict[str, dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for name, s in sorted(styles.items(), key=lambda kv: -len(kv[1]["lean"])):  # the smaller sets on top
        step = max(1, len(s["lean"]) // 4000)  # a readable scatter
        ax.scatter(s["ahead"][::step], s["lean"][::step], s=4, alpha=0.35, label=f"{name} ({len(s['lean'])} frames)")
    ax.set_xlabel("pelvis ahead of the ankles' midpoint, heading frame (m)")
    ax.set_ylabel("torso lean from vertical (deg)")
    ax.set_title("low frames (pelvis below the threshold)")
    ax.legend(markerscale=4, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--set", action="append", required=True, metavar="NAME=MOTIONS",
                   help="a named motion set (files, folders or split.json:set; comma-separated); each is compared with those before it")
    p.add_argument("--below", type=float, default=0.6, help="a frame is low when its pelvis is below this (m)")
    p.add_argument("--near", type=float, nargs=3, default=(10.0, 0.05, 0.05), metavar=("DEG", "AHEAD_M", "HEIGHT_M"),
                   help="ranges within which a low frame counts as near another")
    p.add_argument("--plot", default=None, help="PNG: lean against pelvis offset, one colour per set")
    args = p.parse_args(argv)

    from rgmt.envs.tracking_env import make_library

    styles = {}
    for spec in args.set:
        name, sep, motions = spec.partition("=")
        if not sep or not motions:
            raise SystemExit(f"--set {spec!r}: expected NAME=MOTIONS")
        library = make_library(motions.split(","), "cpu")
        s = styles[name] = low_frame_style(library, args.below)
        print(f"\n{name}: {library}")
        print(f"  {'clip':<28} {'minutes':>7} {'low':>7} {'lean':>7} {'ahead':>7}")
        for i, clip in enumerate(library.clips):
            mine = s["clip"] == i
            n, total = int(mine.sum()), int(library.clip_length[i])
            lean = f"{float(s['lean'][mine].mean()):5.1f}°" if n else "-"
            ahead = f"{float(s['ahead'][mine].mean()):+.3f}" if n else "-"
            print(f"  {clip.name:<28} {total / library.fps / 60:7.2f} {n / total:7.1%} {lean:>7} {ahead:>7}")
        n = len(s["lean"])
        if n:
            q = torch.tensor([0.1, 0.5, 0.9])
            lean_q = ", ".join(f"{v:.0f}" for v in torch.quantile(s["lean"], q).tolist())
            ahead_q = ", ".join(f"{v:+.2f}" for v in torch.quantile(s["ahead"], q).tolist())
            print(f"  all: {n / library.num_frames:.1%} of frames low; lean deciles 1/5/9 {lean_q}°, "
                  f"ahead {ahead_q} m")
    names = list(styles)
    if len(names) > 1:
        print(f"\nlow frames near one of an earlier set's (within {args.near[0]:g}°, {args.near[1]:g} m ahead, "
              f"{args.near[2]:g} m in height)")
    for i, name in enumerate(names[1:], 1):
        shares = ", ".join(f"{near_share(styles[name], styles[ref], tuple(args.near)):.1%} near {ref}" for ref in names[:i])
        print(f"  {name}: {shares}")
    if args.plot:
        plot(styles, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
