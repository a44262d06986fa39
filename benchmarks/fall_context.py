"""Where the evaluated policies fell: falls per minute of tracking against the reference's turning,
speed, pelvis height (crouching) and floor clearance (a floating reference).

    python recipes/evaluate.py --checkpoint CKPT --peer twist2 --motions split.json:validation --seeds 2 --out EVAL
    python benchmarks/fall_context.py --metrics EVAL/metrics.json --plot EVAL/falls.png

Reads the evaluation's episodes (``metrics.json``) and the motions it ran on (its recorded
``--motions``, or give them again), and prints, per policy and per feature (the reference's net
turn and speed over the last second, its lowest pelvis height and floor clearance in it), the minutes tracked and the falls in each range of the
feature (:mod:`rgmt.evaluation.falls`). Peers count too: their
episodes are on the same segments. Then, per policy and subset, success on the segments by what
their reference asks for (:func:`rgmt.evaluation.falls.segment_kinds`): upright walking,
crouching or kneeling, or a start where the reference floats above the floor.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--metrics", required=True, help="metrics.json written by recipes/evaluate.py")
    p.add_argument("--motions", nargs="+", default=None, help="the evaluation's motions (default: those it recorded)")
    p.add_argument("--policy", action="append", default=None, help="policies to report (default: all in the file)")
    p.add_argument("--window", type=float, default=1.0, help="trailing window of the features (s)")
    p.add_argument("--plot", default=None, help="PNG: one panel per feature, the policies side by side")
    args = p.parse_args(argv)

    from rgmt.envs.tracking_env import make_library
    from rgmt.evaluation.falls import FEATURES, fall_rates, plot_fall_rates, reference_feature, segment_kinds, success_by_kind

    doc = json.loads(Path(args.metrics).read_text())
    motions = args.motions or doc.get("info", {}).get("motions")
    if motions == ["bundled"]:
        motions = None
    library = make_library(motions, "cpu")
    names = [c.name for c in library.clips]
    policies = args.policy or list(doc["policies"])
    features = {k: reference_feature(library, k, args.window) for k in FEATURES}
    rates = {}  # policy -> feature -> bins
    for name in policies:
        if name not in doc["policies"]:
            raise SystemExit(f"{args.metrics}: no policy {name!r} (has {', '.join(doc['policies'])})")
        r = doc["policies"][name]
        evaluated = [c["clip"] for c in r["per_clip"]]
        if evaluated != names[: len(evaluated)] or max(e["clip_index"] for e in r["episodes"]) >= library.num_clips:
            raise SystemExit(f"{args.metrics}: policy {name!r} was evaluated on clips {evaluated[:4]}..., not on these motions "
                             f"({names[:4]}...); pass the evaluation's --motions")
        print(f"\n{name}: {len(r['episodes'])} episodes, {sum(not e['success'] for e in r['episodes'])} falls")
        for feat, f in FEATURES.items():
            bins = rates.setdefault(name, {})[feat] = fall_rates(r["episodes"], library, features[feat], f.edges)
            kind = "net change" if f.change is not None else "lowest value"
            print(f"  reference {feat} ({f.unit}, {kind} over the last {args.window:g} s)")
            for b in bins:
                print(f"    {b.label:>10}  {b.minutes:6.1f} min tracked  {b.falls:4d} falls  {b.falls_per_minute:6.2f} per min")
    subsets = sorted({e.get("subset", "all") for name in policies for e in doc["policies"][name]["episodes"]})
    print("\nsuccess by what the segment asks for (upright; crouching: the pelvis below 0.6 m somewhere; "
          "floating start: no body on the floor in its first 0.3 s)")
    every = [e for name in policies for e in doc["policies"][name]["episodes"]]
    kind_of = dict(zip(((e["clip_index"], e["start"]) for e in every), segment_kinds(every, library)))  # the reference's, once
    for name in policies:
        eps = doc["policies"][name]["episodes"]
        for subset in subsets:
            mine = [e for e in eps if e.get("subset", "all") == subset]
            kinds = [kind_of[(e["clip_index"], e["start"])] for e in mine]
            parts = [f"{kind} {n} segments {100 * ok:5.1f} %" for kind, (n, ok) in success_by_kind(mine, kinds).items()]
            print(f"  {name:>28} {subset:>12}: " + "; ".join(parts))
    if args.plot:
        plot_fall_rates(rates, args.plot, title=f"Where the policies fell ({Path(args.metrics).parent})")
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
