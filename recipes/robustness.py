"""Robustness of trackers: the evaluator's protocol under named perturbations, one family at a time.

    python recipes/robustness.py --checkpoint pretrained/g1_walk_lafan1/policy.pt --zero-policy \\
        --motions recipes/splits/lafan1_walk.json:validation --out robust/
    python recipes/robustness.py --checkpoint CKPT --motions walks/ --perturb push,friction --level all --out robust/
    python recipes/robustness.py --checkpoint CKPT --motions walks/ --quick --out robust_quick/   # deploy levels, 1 seed

Each policy is evaluated nominally and under every ``--perturb`` family (default all; levels and
ranges: ``rgmt.evaluation.perturbations``) at its ``deploy`` level, or at all its levels with
``--level all``, on the same segments and seeds as ``recipes/evaluate.py``. Writes
``DIR/robustness.json``: ``{"meta": {...}, "policies": {NAME: {"nominal": AGG, "families":
{FAMILY: {LEVEL: AGG}}}}}`` with ``AGG`` the evaluator's aggregate (success, survival, mpjpe_mm,
...); ``DIR/table.txt`` (success and E_MPJPE per policy, family and level) and
``DIR/robustness.png`` (success against level, a panel per family, a line per policy).

Runs rgmt's policies (``--checkpoint``, ``--onnx``, ``--zero-policy``). Not yet here: released
peers (TWIST2) under the physical families, another robot model, and the push-fall-get-up
protocol.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from rgmt.envs.tracking_env import make_library
from rgmt.errors import FlagValueError, require_file, run_main
from rgmt.evaluation import EvaluationConfig, evaluate
from rgmt.evaluation.perturbations import DEPLOY, FAMILIES, family_levels, perturbation
from rgmt.evaluation.policies import resolve_policies


def parse_families(text: str | None) -> list[str]:
    names = list(FAMILIES) if not text else [f.strip() for f in text.split(",") if f.strip()]
    unknown = [f for f in names if f not in FAMILIES]
    if unknown:
        raise FlagValueError(f"--perturb names {', '.join(unknown)}", "on the command line",
                             f"give families from: {', '.join(FAMILIES)}")
    return names


def table(doc: dict) -> str:
    """Success / E_MPJPE per policy, family and level (text)."""
    lines = []
    for name, r in doc["policies"].items():
        n = r["nominal"]
        lines += [name, f"  {'nominal':<16} {'':<12} {100 * n['success']:>6.1f} %  {n['mpjpe_mm']:>6.1f} mm"]
        for family, levels in r["families"].items():
            for level, agg in levels.items():
                lines.append(f"  {family:<16} {level:<12} {100 * agg['success']:>6.1f} %  {agg['mpjpe_mm']:>6.1f} mm")
        lines.append("")
    return "\n".join(lines)


def plot(doc: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = list(next(iter(doc["policies"].values()))["families"])
    cols = min(4, len(families))
    rows = -(-len(families) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows), squeeze=False)
    for ax, family in zip(axes.flat, families):
        for name, r in doc["policies"].items():
            levels = list(r["families"][family])
            ax.plot(range(len(levels)), [100 * r["families"][family][lv]["success"] for lv in levels], marker="o", label=name)
            ax.axhline(100 * r["nominal"]["success"], ls=":", lw=0.8, color=ax.lines[-1].get_color())
            ax.set_xticks(range(len(levels)), levels, fontsize=7)
        ax.set_title(family, fontsize=9)
        ax.set_ylim(-5, 105)
        ax.set_ylabel("success (%)", fontsize=8)
    for ax in list(axes.flat)[len(families):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("success under each perturbation (dotted: nominal)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", action="append", default=[], metavar="PATH", help="training checkpoint (repeatable)")
    p.add_argument("--onnx", action="append", default=[], metavar="PATH", help="exported policy (repeatable)")
    p.add_argument("--zero-policy", action="store_true", help="also the zero-residual policy (a = 0)")
    p.add_argument("--motions", nargs="+", default=None, metavar="PATH", help="motions (default: the bundled clips)")
    p.add_argument("--perturb", default=None, metavar="FAMILY[,FAMILY]", help=f"families (default all: {','.join(FAMILIES)})")
    p.add_argument("--level", choices=(DEPLOY, "all"), default=DEPLOY, help="the deploy level only, or every level")
    p.add_argument("--quick", action="store_true", help="deploy levels, one seed")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--segment-s", type=float, default=10.0)
    p.add_argument("--max-segments-per-clip", type=int, default=None)
    p.add_argument("--max-envs", type=int, default=256)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    families = parse_families(args.perturb)
    if args.quick:
        args.level, args.seeds = DEPLOY, 1
    if args.seeds < 1:
        raise FlagValueError(f"--seeds is {args.seeds}", "on the command line", "give 1 or more")
    for path in args.checkpoint:
        require_file(path, "checkpoint")
    for path in args.onnx:
        require_file(path, "ONNX policy")
    library = make_library(args.motions, args.device)
    policies = resolve_policies(args.checkpoint, args.onnx, args.zero_policy or not (args.checkpoint or args.onnx),
                                device=args.device, library=library)
    base = EvaluationConfig(segment_s=args.segment_s, seeds=tuple(range(args.first_seed, args.first_seed + args.seeds)),
                            max_envs=args.max_envs, max_segments_per_clip=args.max_segments_per_clip)
    doc = {"meta": {"motions": args.motions or ["bundled"], "seeds": list(base.seeds), "segment_s": args.segment_s,
                    "level": args.level, "families": {f: {lv: perturbation(f, lv).describe for lv in family_levels(f)}
                                                      for f in families}},
           "policies": {}}
    t0 = time.perf_counter()
    for pol in policies:
        run = lambda cfg: evaluate(pol.policy, library, pol.env_config, pol.transforms_config, cfg, device=args.device).aggregate  # noqa: E731
        entry = {"nominal": run(base), "families": {}}
        print(f"{pol.name}: nominal {100 * entry['nominal']['success']:.1f} %", flush=True)
        for family in families:
            levels = family_levels(family) if args.level == "all" else [DEPLOY]
            entry["families"][family] = {}
            for level in levels:
                agg = run(EvaluationConfig(**{**base.__dict__, "perturbation": perturbation(family, level)}))
                entry["families"][family][level] = agg
                print(f"  {family} {level}: {100 * agg['success']:.1f} % / {agg['mpjpe_mm']:.1f} mm", flush=True)
        doc["policies"][pol.name] = entry
    doc["meta"]["wall_s"] = round(time.perf_counter() - t0, 1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "robustness.json").write_text(json.dumps(doc, indent=2))
    text = table(doc)
    (out / "table.txt").write_text(text)
    png = plot(doc, out / "robustness.png")
    print(text)
    print(f"wrote {out / 'robustness.json'}, {out / 'table.txt'}, {png}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
