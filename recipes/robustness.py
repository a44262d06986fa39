"""Robustness of trackers: the evaluator's protocol under named perturbations, one family at a time.

    python recipes/robustness.py --checkpoint pretrained/g1_walk_lafan1/policy.pt --peer twist2 --zero-policy \\
        --motions recipes/splits/lafan1_walk.json:validation --out robust/
    python recipes/robustness.py --checkpoint CKPT --motions walks/ --perturb push,friction --level all --out robust/
    python recipes/robustness.py --checkpoint CKPT --motions walks/ --quick --out robust_quick/   # deploy levels, 1 seed

Each policy is evaluated nominally and under every ``--perturb`` family (default all; levels and
ranges: ``rgmt.evaluation.perturbations``) at its ``deploy`` level, or at all its levels with
``--level all``, on the same segments and seeds as ``recipes/evaluate.py``. rgmt's policies
(``--checkpoint``, ``--onnx``, ``--zero-policy``) run in rgmt's env; a released peer
(``--peer twist2``) in its own simulation, the perturbation acting on its model and state the
same way (``rgmt.evaluation.peers.conditions``).

``topple`` (in the default families) is the push-fall-get-up test (``rgmt.evaluation.topple``):
one lateral kick of ``--topple-push`` m/s at 2 s, then whether the robot fell, got up within 5 s
and resumed tracking; once with the reference playing on (``topple``), once with it held while
the robot is down (``topple_held``). ``--topple-push auto`` (default) calibrates it: the smallest speed of
``topple.LADDER`` that topples the first policy given in 80 % of its episodes (2 segments per
clip, the first seed), then the same speed for every policy.

``get_up`` (in the default families) starts every segment from one of the fall-recovery
curriculum's fallen states, with no assist force, and counts the starts a policy gets up from
within the 3-s recovery window (``rgmt.evaluation.get_up``): what ``ablate_no_fall_recovery``
leaves out of training. It needs rgmt's env, so peers skip it.

Writes ``DIR/robustness.json``: ``{"meta": {...}, "policies": {NAME: {"nominal": AGG, "families":
{FAMILY: {LEVEL: AGG}}, "topple": {...}, "get_up": {...}}}}`` with ``AGG`` the evaluator's
aggregate (success, survival, mpjpe_mm, ..., ``n`` and 95 % intervals) plus ``vs_nominal`` and,
after the first policy, ``vs_first``: the paired success difference against the policy's own
nominal and against the first policy on the same segments and seeds
(:func:`rgmt.evaluation.intervals.paired_difference`); ``DIR/table.txt`` (success with its interval,
E_MPJPE and the paired differences per policy, family and level, the topple and get-up outcomes) and ``DIR/robustness.png`` (success against level, a panel per family,
a line per policy).

Another model of the G1 is run through ``recipes/sim2sim.py --robot-model`` (rgmt's policies on
TWIST2's model) and ``--twist2.model_file`` (TWIST2 on another model).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from dataclasses import replace

from rgmt.envs.tracking_env import make_library
from rgmt.errors import FlagValueError, require_file, run_main
from rgmt.evaluation import EvaluationConfig, evaluate
from rgmt.evaluation.get_up import GetUpConfig, get_up_policy
from rgmt.evaluation.intervals import paired_difference
from rgmt.evaluation.peers import add_peer_arguments, evaluate_peer, peers_from_args
from rgmt.evaluation.perturbations import COMBINED, DEPLOY, FAMILIES, family_levels, perturbation
from rgmt.evaluation.policies import resolve_policies
from rgmt.evaluation.report import interval
from rgmt.evaluation.topple import LADDER, ToppleConfig, calibrate, topple_peer, topple_policy
from rgmt.paths import new_run_dir

TOPPLE, MODEL, GET_UP = "topple", "model", "get_up"


def parse_families(text: str | None) -> list[str]:
    known = list(FAMILIES) + [COMBINED, MODEL, TOPPLE, GET_UP]
    names = known if not text else [f.strip() for f in text.split(",") if f.strip()]
    unknown = [f for f in names if f not in known]
    if unknown:
        raise FlagValueError(f"--perturb names {', '.join(unknown)}", "on the command line",
                             f"give families from: {', '.join(known)}")
    return names


def levels_of(family: str, level: str) -> list[str]:
    """The levels a run measures of ``family``: all of them, or the deploy level (the only level of ``combined``)."""
    return family_levels(family) if level == "all" and family != COMBINED else [DEPLOY]


def parse_push(text: str) -> float | None:
    """``--topple-push``: None for ``auto``, else a positive speed."""
    if text == "auto":
        return None
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0:
        raise FlagValueError(f"--topple-push is {text!r}", "on the command line", "give auto or a speed in m/s > 0")
    return v


class Tracker:
    """One policy under test, rgmt's or a peer's: its nominal/perturbed aggregate, its topple test,
    its aggregate on the other model and its fallen-start test (None: it has no way to them)."""

    def __init__(self, name: str, evaluate_fn, topple_fn, other_model_fn=None, get_up_fn=None):
        self.name, self.evaluate, self.topple, self.other_model = name, evaluate_fn, topple_fn, other_model_fn
        self.get_up = get_up_fn


def _onnx_of(path: str) -> str | None:
    """The ONNX export beside a checkpoint (a release folder has policy.pt and policy.onnx), or the path itself."""
    p = Path(path)
    onnx = p if p.suffix == ".onnx" else p.with_suffix(".onnx")
    return str(onnx) if onnx.is_file() else None


def trackers(policies, sources, peers, library, device, robot_model: str | None, peer_model: str | None) -> list[Tracker]:
    """``sources[i]``: the file policy ``i`` came from (None for the zero-residual policy)."""
    from rgmt.evaluation.peers.rgmt_onnx import RgmtOnnxPeer

    out = []
    for pol, source in zip(policies, sources):
        onnx = _onnx_of(source) if source else None
        other = (lambda cfg, onnx=onnx: evaluate_peer(RgmtOnnxPeer(onnx, robot_model, library), library, cfg)) if onnx and robot_model else None
        out.append(Tracker(
            pol.name,
            lambda cfg, pol=pol: evaluate(pol.policy, library, pol.env_config, pol.transforms_config, cfg, device=device),
            lambda tc, pol=pol: topple_policy(pol.policy, library, pol.env_config, pol.transforms_config, tc, device=device),
            other,
            lambda gc, pol=pol: get_up_policy(pol.policy, library, pol.env_config, pol.transforms_config, gc, device=device)))
    for put in peers:
        cfg = getattr(put.peer, "config", None)
        other = None
        if peer_model and cfg is not None and hasattr(cfg, "model_file"):
            def other(ecfg, put=put, cfg=cfg):
                moved = type(put.peer)(put.peer.source, replace(cfg, model_file=str(Path(peer_model).resolve())))
                return evaluate_peer(moved, library, ecfg)
        out.append(Tracker(put.name, lambda ecfg, p=put.peer: evaluate_peer(p, library, ecfg),
                           lambda tc, p=put.peer: topple_peer(p, library, tc), other))
    return out


def _signed_pts(d: dict | None) -> str:
    """A paired success difference as ``+3.1 pts [-2.0, +8.2]`` ("" where there is none)."""
    if not d or not d.get("n"):
        return ""
    lo, hi = d["ci95"]
    star = " *" if d.get("excludes_zero") else ""
    return f"{100 * d['difference']:+.1f} pts [{100 * lo:+.1f}, {100 * hi:+.1f}]{star}"


def table(doc: dict) -> str:
    """Success (95 % Wilson interval) / E_MPJPE per policy, family and level, with the paired
    differences against nominal and against the first policy; the topple and get-up outcomes (text)."""
    lines = []
    names = list(doc["policies"])
    for name, r in doc["policies"].items():
        n = r["nominal"]
        lines += [name, f"  {'':<16} {'':<12} {'success':>8} {'95 % CI':>9} {'E_MPJPE':>9}  {'- nominal (paired)':<26} "
                        + (f"- {names[0]} (paired)" if name != names[0] else ""),
                  f"  {'nominal':<16} {'':<12} {100 * n['success']:>6.1f} % {interval(n):>9} {n['mpjpe_mm']:>6.1f} mm"]
        for family, levels in r["families"].items():
            for level, agg in levels.items():
                lines.append(f"  {family:<16} {level:<12} {100 * agg['success']:>6.1f} % {interval(agg):>9} {agg['mpjpe_mm']:>6.1f} mm  "
                             f"{_signed_pts(agg.get('vs_nominal')):<26} {_signed_pts(agg.get('vs_first'))}")
        if n.get("n"):
            lines.append(f"  n = {n['n']} episodes (segments x seeds) per row; *: the paired interval excludes 0")
        for key in ("topple", "topple_held"):
            t = r.get(key)
            if t:
                lines.append(f"  {key:<16} {t['push_speed_mps']:g} m/s     fell {100 * t['fell']:.0f} % {interval(t, 'fell')} of {t['pushed']}, "
                             f"got up {100 * t['recovered']:.0f} % {interval(t, 'recovered')} of those (in {t['time_to_recover_s']:.2f} s), "
                             f"resumed E_MPJPE {t['resumed_mpjpe_mm']:.1f} mm; fell before the push {100 * t['fell_before_push']:.0f} %")
        g = r.get(GET_UP)
        if g:
            lines.append(f"  {GET_UP:<16} fallen starts got up {100 * g['got_up']:.0f} % {interval(g, 'got_up')} of {g['episodes']} within {g['window_s']:g} s "
                         f"(median {g['median_time_to_get_up_s']:.2f} s)")
        lines.append("")
    return "\n".join(lines)


def plot(doc: dict, path: Path) -> Path | None:
    """Success against level, a panel per family and a line per policy; a last panel with the
    topple and get-up outcomes (None when there is nothing to draw)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = doc["policies"]
    families = list(dict.fromkeys(f for r in policies.values() for f in r["families"]))
    outcomes = {n: r for n, r in policies.items() if r.get("topple") or r.get(GET_UP)}
    panels = len(families) + bool(outcomes)
    if not panels:
        return None
    cols = min(4, panels)
    rows = -(-panels // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows), squeeze=False)
    colors = {name: f"C{i}" for i, name in enumerate(policies)}
    for ax, family in zip(axes.flat, families):
        for name, r in policies.items():
            if family not in r["families"]:
                continue
            levels = list(r["families"][family])
            graded = [lv for lv in levels if lv != DEPLOY]  # the levels in order, a line; deploy apart, a star
            ax.plot(range(len(graded)), [100 * r["families"][family][lv]["success"] for lv in graded], marker="o", label=name,
                    color=colors[name])
            if DEPLOY in levels:
                ax.plot([len(graded)], [100 * r["families"][family][DEPLOY]["success"]], marker="*", ms=10, ls="", color=colors[name])
            ax.axhline(100 * r["nominal"]["success"], ls=":", lw=0.8, color=colors[name])
            ax.set_xticks(range(len(graded) + (DEPLOY in levels)), graded + [DEPLOY] * (DEPLOY in levels), fontsize=7)
        ax.set_title(family, fontsize=9)
        ax.set_ylim(-5, 105)
        ax.set_ylabel("success (%)", fontsize=8)
    if outcomes:
        ax = axes.flat[len(families)]
        share = lambda v: 100 * v if v == v else 0.0  # noqa: E731  (NaN: no falls, nothing got up)
        nan = float("nan")
        for k, (name, r) in enumerate(outcomes.items()):
            t, held, up = r.get("topple") or {}, r.get("topple_held") or {}, r.get(GET_UP) or {}
            vals = [share(t.get("fell", nan)), share(t.get("recovered", nan)), share(held.get("recovered", nan)), share(up.get("got_up", nan))]
            ax.bar([k * 5 + d for d in range(4)], vals, color=colors[name], label=name)
        ax.set_xticks([k * 5 + d for k in range(len(outcomes)) for d in range(4)],
                      ["fell", "got up", "held ref", "fallen start"] * len(outcomes), fontsize=6, rotation=90)
        speed = next((r["topple"]["push_speed_mps"] for r in outcomes.values() if r.get("topple")), None)
        ax.set_title((f"topple ({speed:g} m/s kick): share of pushed / of falls; " if speed else "")
                     + "fallen starts: share up", fontsize=8)
        ax.set_ylim(0, 105)
    for ax in list(axes.flat)[panels:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("success under each perturbation (dotted: nominal; star: the deploy level)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def merge(docs: list[dict]) -> dict:
    """One document from several runs of the recipe on the same motions: per policy the families
    of all (a later run's level replaces an earlier one's), the first nominal and topple found."""
    out = {"meta": {**docs[0]["meta"], "families": {}, "merged_from": len(docs)}, "policies": {}}
    for doc in docs:
        out["meta"]["families"].update(doc["meta"].get("families", {}))
        if "topple" in doc["meta"]:
            out["meta"].setdefault("topple", doc["meta"]["topple"])
        for name, r in doc["policies"].items():
            entry = out["policies"].setdefault(name, {"nominal": r["nominal"], "families": {}})
            for family, levels in r["families"].items():
                entry["families"].setdefault(family, {}).update(levels)
            for key in ("topple", "topple_episodes", "topple_held", "topple_held_episodes", GET_UP, GET_UP + "_episodes"):
                if key in r and key not in entry:
                    entry[key] = r[key]
    return out


def _store(entry: dict, key: str, result: dict) -> None:
    """A test's summary under ``key`` and its per-episode rows under ``key_episodes``."""
    entry[key] = {k: v for k, v in result.items() if k != "episodes_detail"}
    entry[key + "_episodes"] = result["episodes_detail"]


def write(doc: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "robustness.json").write_text(json.dumps(doc, indent=2))
    text = table(doc)
    (out / "table.txt").write_text(text)
    png = plot(doc, out / "robustness.png")
    print(text)
    print(f"wrote {out / 'robustness.json'}, {out / 'table.txt'}" + (f", {png}" if png else ""))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", action="append", default=[], metavar="PATH", help="training checkpoint (repeatable)")
    p.add_argument("--onnx", action="append", default=[], metavar="PATH", help="exported policy (repeatable)")
    p.add_argument("--zero-policy", action="store_true", help="also the zero-residual policy (a = 0)")
    p.add_argument("--motions", nargs="+", default=None, metavar="PATH", help="motions (default: the bundled clips)")
    p.add_argument("--perturb", default=None, metavar="FAMILY[,FAMILY]",
                   help=f"families (default all: {','.join(FAMILIES)},{COMBINED},{MODEL},{TOPPLE},{GET_UP})")
    p.add_argument("--level", choices=(DEPLOY, "all"), default=DEPLOY, help="the deploy level only, or every level")
    p.add_argument("--quick", action="store_true", help="deploy levels, one seed")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--segment-s", type=float, default=10.0)
    p.add_argument("--max-segments-per-clip", type=int, default=None)
    p.add_argument("--max-envs", type=int, default=256)
    p.add_argument("--topple-push", default="auto", metavar="auto|M/S",
                   help=f"lateral kick of the topple test; auto: calibrated on the first policy over {LADDER} m/s")
    p.add_argument("--robot-model", default=None, metavar="XML",
                   help="the other model of the G1 rgmt's policies run on in the model family (their ONNX export: --onnx, or "
                        "policy.onnx beside a --checkpoint); default: TWIST2's, from its peer folder")
    p.add_argument("--peer-robot-model", default=None, metavar="XML", help="the model peers run on in the model family (default: rgmt's)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default=str(new_run_dir("robustness")), help="output folder (default: a new runs/robustness-<date>-<time>/)")
    p.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                   help="only merge these robustness.json files (runs on the same motions) into --out's JSON, table and figure")
    add_peer_arguments(p)
    args = p.parse_args(argv)
    if args.merge:
        for path in args.merge:
            require_file(path, "robustness JSON")
        write(merge([json.loads(Path(f).read_text()) for f in args.merge]), Path(args.out))
        return 0
    families = parse_families(args.perturb)
    push = parse_push(args.topple_push)
    if args.quick:
        args.level, args.seeds = DEPLOY, 1
    if args.seeds < 1:
        raise FlagValueError(f"--seeds is {args.seeds}", "on the command line", "give 1 or more")
    for path in args.checkpoint:
        require_file(path, "checkpoint")
    for path in args.onnx:
        require_file(path, "ONNX policy")
    peers = peers_from_args(args)
    library = make_library(args.motions, args.device)
    policies = resolve_policies(args.checkpoint, args.onnx, args.zero_policy or not (args.checkpoint or args.onnx or peers),
                                device=args.device, library=library)
    robot_model = peer_model = None
    if MODEL in families:
        from rgmt.evaluation.peers import Twist2Config, default_peer_dir
        from rgmt.robot import g1

        robot_model = args.robot_model or str(default_peer_dir("twist2") / Twist2Config.model_file)
        require_file(robot_model, "robot model (--robot-model)")
        peer_model = args.peer_robot_model or str(g1.default_model_path())
        require_file(peer_model, "robot model (--peer-robot-model)")
    sources = list(args.checkpoint) + list(args.onnx) + [None] * (len(policies) - len(args.checkpoint) - len(args.onnx))
    units = trackers(policies, sources, peers, library, args.device, robot_model, peer_model)
    seeds = tuple(range(args.first_seed, args.first_seed + args.seeds))
    # clean commands unless a family sets them: a policy trained under command noise is compared at
    # the same nominal as one trained without (the evaluator's default would be its training level)
    base = EvaluationConfig(segment_s=args.segment_s, seeds=seeds, max_envs=args.max_envs, max_segments_per_clip=args.max_segments_per_clip,
                            command_noise_level=0.0)
    physical = [f for f in families if f not in (TOPPLE, MODEL, GET_UP)]
    doc = {"meta": {"motions": args.motions or ["bundled"], "seeds": list(seeds), "segment_s": args.segment_s,
                    "commands": "clean (no command noise) but in the command_noise and combined families",
                    "level": args.level, "families": {f: {lv: perturbation(f, lv).describe for lv in levels_of(f, "all")}
                                                      for f in physical}},
           "policies": {}}
    if MODEL in families:
        doc["meta"]["families"][MODEL] = {DEPLOY: f"rgmt's policies on {robot_model} (ONNX export, PD at its physics step); "
                                                  f"peers on {peer_model}"}
    t0 = time.perf_counter()
    topple_cfg = None
    if TOPPLE in families:
        topple_cfg = ToppleConfig(seeds=seeds, segment_s=args.segment_s, max_envs=args.max_envs, max_segments_per_clip=args.max_segments_per_clip)
        meta = {"push_at_s": topple_cfg.push_at_s, "get_up_within_s": topple_cfg.get_up_within_s, "stay_up_s": topple_cfg.stay_up_s,
                "resumed_s": topple_cfg.resumed_s, "upright_tilt_rad": topple_cfg.upright_tilt_rad}
        if push is None:
            probe = replace(topple_cfg, seeds=seeds[:1], max_segments_per_clip=2)
            push, tried = calibrate(lambda v: units[0].topple(replace(probe, push_speed=v)))
            print(f"topple push calibrated on {units[0].name}: fall share at each speed {tried}", flush=True)
            if push is None:
                push = LADDER[-1]
                print(f"  no speed toppled 80 %; using the largest, {push:g} m/s", flush=True)
            meta.update(calibrated_on=units[0].name, calibration_fell=tried)
        topple_cfg = replace(topple_cfg, push_speed=push)
        doc["meta"]["topple"] = {**meta, "push_speed_mps": push}
    first: dict = {}  # the first policy's episodes per (family, level): the others' paired differences are against it
    for k, unit in enumerate(units):
        nominal = unit.evaluate(base)
        entry = {"nominal": nominal.aggregate, "families": {}}
        mine = {("nominal", ""): nominal.episodes}
        print(f"{unit.name}: nominal {100 * nominal.aggregate['success']:.1f} % {interval(nominal.aggregate)}", flush=True)

        def record(family: str, level: str, result) -> None:
            agg = dict(result.aggregate)
            # paired on the same segments and seeds: the cost of the perturbation, and the gap to the first policy
            agg["vs_nominal"] = paired_difference(result.episodes, nominal.episodes, "success")
            if k and (family, level) in first:
                agg["vs_first"] = {"policy": units[0].name, **paired_difference(result.episodes, first[family, level], "success")}
            mine[family, level] = result.episodes
            entry["families"].setdefault(family, {})[level] = agg
            print(f"  {family} {level}: {100 * agg['success']:.1f} % {interval(agg)} / {agg['mpjpe_mm']:.1f} mm; "
                  f"{_signed_pts(agg['vs_nominal'])} against nominal", flush=True)

        for family in physical:
            for level in levels_of(family, args.level):
                record(family, level, unit.evaluate(replace(base, perturbation=perturbation(family, level))))
        if MODEL in families:
            if unit.other_model is None:
                print(f"  model: {unit.name} has no way onto another model (an rgmt policy needs its ONNX export)", flush=True)
            else:
                record(MODEL, DEPLOY, unit.other_model(base))
        if k == 0:
            first = mine
        if topple_cfg is not None:
            for key, cfg in (("topple", topple_cfg), ("topple_held", replace(topple_cfg, hold_reference=True))):
                result = unit.topple(cfg)
                _store(entry, key, result)
                print(f"  {key}: fell {100 * result['fell']:.0f} %, got up {100 * result['recovered']:.0f} % of those", flush=True)
        if GET_UP in families:
            if unit.get_up is None:
                print(f"  get_up: {unit.name} runs in its own simulation, which has no fallen starts", flush=True)
            else:
                result = unit.get_up(GetUpConfig(segment_s=args.segment_s, seeds=seeds, max_segments_per_clip=args.max_segments_per_clip,
                                                 max_envs=args.max_envs))
                _store(entry, GET_UP, result)
                print(f"  get_up: {100 * result['got_up']:.0f} % of {result['episodes']} fallen starts", flush=True)
        doc["policies"][unit.name] = entry
    doc["meta"]["wall_s"] = round(time.perf_counter() - t0, 1)
    write(doc, Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
