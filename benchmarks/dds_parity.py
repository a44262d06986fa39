"""DDS parity: an exported policy over the robot's protocol (``recipes/sim2sim.py``: the simulated
G1 and the controller as two processes on loopback) beside the in-process plain-MuJoCo runner, on
every evaluation segment of a motion set, and beside rgmt's env with sensor-to-torque latency.

    python benchmarks/dds_parity.py --onnx pretrained/g1_walk_lafan1/policy.onnx \\
        --motions recipes/splits/lafan1_walk.json:validation --realtime 10 --out runs/dds_parity

Each segment (the evaluator's: whole clips in ``--segment-s`` pieces) becomes a reference file
and one ``sim2sim`` run (real time: about ``segment_s + 4`` s each), whose ``report.json`` is kept
in ``OUT/segments/<clip>_<start>/``; a rerun skips the segments already there. ``--env-latency``
also runs rgmt's evaluator on the same ONNX file and segments with the PD targets 0, 5, 10 and
20 ms after the sensors (physics steps: ``rgmt.evaluation.perturbations``, family ``latency``),
so a segment that the DDS loop loses can be told apart: lost in process at the loop's latency
too (the latency itself), or only over DDS (the path). Writes ``OUT/parity.json`` and
``OUT/table.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
LATENCY_LEVELS = ("0", "5ms", "10ms", "deploy")  # 0 / 5 / 10 / 20 ms sensor-to-torque


def segment_reference(library, seg, path: Path) -> Path:
    """The segment's frames (its last frame included) as a reference file of their own."""
    from rgmt.deploy.reference import FIELDS, load_reference

    whole = path.with_name(path.stem + "_clip.npz")
    ref = load_reference(library.export_reference(seg.clip, whole))
    whole.unlink()
    end = seg.start + seg.steps + 1
    part = replace(ref, name=f"{ref.name}[{seg.start}:{end}]", **{k: getattr(ref, k)[seg.start:end] for k in FIELDS})
    return part.save(path)


def run_segment(onnx: str, ref: Path, out: Path, realtime: int, extra: list[str]) -> dict:
    argv = [sys.executable, str(REPO / "recipes" / "sim2sim.py"), "--onnx", onnx, "--motions", str(ref), "--out", str(out),
            "--realtime", str(realtime), *extra]
    done = subprocess.run(argv, cwd=REPO, capture_output=True, text=True)
    report = out / "report.json"
    if done.returncode or not report.is_file():
        return {"error": (done.stderr or done.stdout)[-1500:], "rc": done.returncode}
    return json.loads(report.read_text())


def env_latency(onnx: str, library, segment_s: float) -> dict[str, list[dict]]:
    """rgmt's evaluator on the ONNX policy at each latency level: its episodes per level."""
    from rgmt.evaluation import EvaluationConfig, evaluate
    from rgmt.evaluation.perturbations import perturbation
    from rgmt.evaluation.policies import resolve_policies

    pol = resolve_policies([], [onnx], library=library)[0]
    out = {}
    for level in LATENCY_LEVELS:
        cfg = EvaluationConfig(segment_s=segment_s, seeds=(0,), progress=False, command_noise_level=0.0,
                               observation_noise_level=0.0, perturbation=None if level == "0" else perturbation("latency", level))
        out[level] = evaluate(pol.policy, library, pol.env_config, pol.transforms_config, cfg).episodes
    return out


def _mm(value, unit=" mm", digits=1) -> str:
    return f"{value:.{digits}f}{unit}" if _finite(value) else "-"


def summarise(rows: list[dict]) -> dict:
    ok = [r for r in rows if "error" not in r["dds"]]
    agree = [r for r in ok if r["dds"]["success"] == r["dds"]["in_process"]["success"]]
    mean = lambda xs: statistics.fmean(xs) if xs else float("nan")  # noqa: E731
    p99 = [r["dds"]["latency_ms"]["p99"] for r in ok if r["dds"]["latency_ms"]["p99"] is not None]
    return {
        "segments": len(rows), "ran": len(ok), "agree_on_success": len(agree),
        "dds_success": mean([float(r["dds"]["success"]) for r in ok]),
        "in_process_success": mean([float(r["dds"]["in_process"]["success"]) for r in ok]),
        # E_MPJPE over the frames each run tracked (none where the robot fell at once): both ways
        # on the segments where both have one
        "dds_mpjpe_mm": mean([r["dds"]["mpjpe_mm"] for r in ok if _both(r)]),
        "in_process_mpjpe_mm": mean([r["dds"]["in_process"]["mpjpe_mm"] for r in ok if _both(r)]),
        "mpjpe_segments": sum(1 for r in ok if _both(r)),
        "both_completed": {"segments": len(done := [r for r in ok if r["dds"]["success"] and r["dds"]["in_process"]["success"]]),
                           "dds_mpjpe_mm": mean([r["dds"]["mpjpe_mm"] for r in done]),
                           "in_process_mpjpe_mm": mean([r["dds"]["in_process"]["mpjpe_mm"] for r in done])},
        "latency_p99_ms": {"median": statistics.median(p99) if p99 else None, "max": max(p99) if p99 else None},
        "differ": [{"segment": r["segment"], "dds": r["dds"]["success"], "in_process": r["dds"]["in_process"]["success"],
                    "dds_fell_at_step": r["dds"]["details"]["fell_at_step"],
                    "in_process_fell_at_step": r["dds"]["in_process"]["fell_at_step"],
                    "latency_p99_ms": r["dds"]["latency_ms"]["p99"], "env_latency": r.get("env_latency")}
                   for r in ok if r not in agree],
    }


def _finite(value) -> bool:
    return value is not None and math.isfinite(value)


def _both(row: dict) -> bool:
    return _finite(row["dds"]["mpjpe_mm"]) and _finite(row["dds"]["in_process"]["mpjpe_mm"])


def table(summary: dict, rows: list[dict], levels: bool) -> str:
    s = summary
    lines = [f"| | over DDS | in process |", "| --- | --- | --- |",
             f"| success ({s['ran']} segments) | {100 * s['dds_success']:.1f} % | {100 * s['in_process_success']:.1f} % |",
             f"| E_MPJPE ({s['mpjpe_segments']} segments with frames both ways) | {s['dds_mpjpe_mm']:.1f} mm | {s['in_process_mpjpe_mm']:.1f} mm |",
             f"| E_MPJPE ({s['both_completed']['segments']} segments both completed) | {s['both_completed']['dds_mpjpe_mm']:.1f} mm | "
             f"{s['both_completed']['in_process_mpjpe_mm']:.1f} mm |",
             "", f"Agree on success: {s['agree_on_success']} of {s['ran']}; sensor-to-command latency p99: median "
             f"{s['latency_p99_ms']['median']} ms, worst {s['latency_p99_ms']['max']} ms over the segments.", ""]
    if s["differ"]:
        head = "| segment | over DDS | in process | DDS fell at step | p99 (ms) |"
        if levels:
            head += " env at " + " / ".join(LATENCY_LEVELS) + " |"
        lines += [head, "| --- " * (head.count("|") - 1) + "|"]
        for d in s["differ"]:
            row = (f"| {d['segment']} | {'done' if d['dds'] else 'fell'} | {'done' if d['in_process'] else 'fell'} | "
                   f"{d['dds_fell_at_step']} | {_mm(d['latency_p99_ms'], '', 2)} |")
            if levels:
                row += " " + " / ".join("done" if v else "fell" for v in (d["env_latency"] or {}).values()) + " |"
            lines.append(row)
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", required=True)
    p.add_argument("--motions", required=True, nargs="+")
    p.add_argument("--segment-s", type=float, default=10.0)
    p.add_argument("--max-segments", type=int, default=0, help="the first N segments only (0: all)")
    p.add_argument("--realtime", type=int, default=0, help="SCHED_FIFO priority of both processes (root; 0: normal)")
    p.add_argument("--env-latency", action="store_true", help="also rgmt's env at 0 / 5 / 10 / 20 ms of sensor-to-torque latency")
    p.add_argument("--sim2sim-arg", action="append", default=[], metavar="ARG", help="passed on to recipes/sim2sim.py")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)

    from rgmt.envs.tracking_env import make_library
    from rgmt.evaluation.rollout import plan_segments

    out = Path(args.out)
    library = make_library(args.motions, "cpu")
    segs = plan_segments(library, args.segment_s)
    segs = segs[: args.max_segments] if args.max_segments else segs
    levels = None
    if args.env_latency:  # kept: a rerun that adds segments does not evaluate them again
        cached = out / "env_latency.json"
        if cached.is_file():
            levels = json.loads(cached.read_text())
        else:
            levels = env_latency(args.onnx, library, args.segment_s)
            out.mkdir(parents=True, exist_ok=True)
            cached.write_text(json.dumps(levels))
    rows = []
    for i, seg in enumerate(segs):
        name = f"{library.clip_names[seg.clip]}_{seg.start}"
        folder = out / "segments" / name
        if (folder / "report.json").is_file():
            dds = json.loads((folder / "report.json").read_text())
        else:
            folder.mkdir(parents=True, exist_ok=True)
            dds = run_segment(args.onnx, segment_reference(library, seg, folder / "segment.npz"), folder, args.realtime,
                              args.sim2sim_arg)
        row = {"segment": name, "dds": dds}
        if levels is not None:
            row["env_latency"] = {lv: next(bool(e["success"]) for e in levels[lv] if e["clip_index"] == seg.clip and
                                           e["start"] == seg.start) for lv in LATENCY_LEVELS}
        rows.append(row)
        if "error" in dds:
            print(f"[{i + 1}/{len(segs)}] {name}: sim2sim failed (rc {dds['rc']}): {dds['error'][-300:]}", flush=True)
        else:
            print(f"[{i + 1}/{len(segs)}] {name}: DDS {'done' if dds['success'] else 'fell'} {_mm(dds['mpjpe_mm'])}, in process "
                  f"{'done' if dds['in_process']['success'] else 'fell'} {_mm(dds['in_process']['mpjpe_mm'])}, "
                  f"p99 {_mm(dds['latency_ms']['p99'], ' ms', 2)}", flush=True)
    summary = summarise(rows)
    (out / "parity.json").write_text(json.dumps({"summary": summary, "rows": rows, "onnx": args.onnx, "motions": args.motions,
                                                 "segment_s": args.segment_s, "realtime": args.realtime}, indent=2))
    (out / "table.md").write_text(table(summary, rows, levels is not None))
    print(table(summary, rows, levels is not None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
