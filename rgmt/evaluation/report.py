"""Evaluation results as files and tables: metrics.json, metrics.csv, and the paper's Table (a).

Table (a) of the paper has one row per method and, per motion subset, the success rate and
E_MPJPE (mean ± std over seeds). :func:`table_a` prints that layout for any number of policies
and subsets.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Iterable, Mapping

from rgmt.errors import FileError, MissingFileError
from rgmt.evaluation.intervals import paired_difference
from rgmt.evaluation.rollout import METRICS, EvaluationResult


class EvaluationFileError(FileError, ValueError):
    """An ``evaluation.json`` / ``metrics.json`` that is not one (a UserError: one line in a recipe)."""

    default_hint = "give a training run folder or a recipes/evaluate.py --out folder"

CSV_FIELDS = ("policy", "level", "name", "subset", "clips", "segments", "seeds", "frames") + tuple(
    x for m in METRICS for x in (m, m + "_std")
) + ("n",) + tuple(f"{m}_ci95_{end}" for m in ("success", "survival", "mpjpe_mm") for end in ("lo", "hi"))


def flat_intervals(m: Mapping) -> dict:
    """An aggregate with its ``*_ci95`` pairs as ``*_ci95_lo`` / ``*_ci95_hi`` columns."""
    out = dict(m)
    for k, v in m.items():
        if k.endswith("_ci95") and isinstance(v, (list, tuple)) and len(v) == 2:
            out[k + "_lo"], out[k + "_hi"] = v
    return out


def _num(x: float, fmt: str) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def result_rows(policy: str, result: EvaluationResult) -> list[dict]:
    """Flat rows (per clip, per subset, all) for CSV files and dataframes."""
    rows = [dict(policy=policy, level="clip", name=c["clip"], **{k: v for k, v in flat_intervals(c).items() if k in CSV_FIELDS[3:]})
            for c in result.per_clip]
    rows += [dict(policy=policy, level="subset", name=s, subset=s, **flat_intervals(v)) for s, v in result.subsets.items()]
    rows.append(dict(policy=policy, level="all", name="all", **flat_intervals(result.aggregate)))
    return rows


def write_metrics(out_dir: str | Path, results: Mapping[str, EvaluationResult], info: Mapping | None = None) -> tuple[Path, Path]:
    """``DIR/metrics.json`` (everything, per policy) and ``DIR/metrics.csv`` (per clip/subset/all)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"info": dict(info or {}), "policies": {name: r.to_dict() for name, r in results.items()},
           "paired_against_first": paired_differences(results)}
    js = out / "metrics.json"
    js.write_text(json.dumps(doc, indent=2))
    cs = out / "metrics.csv"
    with cs.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for name, r in results.items():
            w.writerows(result_rows(name, r))
    return js, cs


def interval(m: Mapping, key: str = "success", scale: float = 100.0, fmt: str = ".0f") -> str:
    """``[lo-hi]`` of an aggregate's 95 % interval on ``key`` ("" where it has none)."""
    ci = m.get(key + "_ci95")
    if not ci or any(v is None or math.isnan(v) for v in ci):
        return ""
    return f"[{format(scale * ci[0], fmt)}-{format(scale * ci[1], fmt)}]"


def paired_differences(results: Mapping[str, EvaluationResult], keys=("success", "mpjpe_mm")) -> dict[str, dict]:
    """Every policy after the first against the first, on the episodes both were scored on
    (:func:`rgmt.evaluation.intervals.paired_difference`): ``{name: {key: {difference, ci95, n, ...}}}``."""
    names = list(results)
    if len(names) < 2:
        return {}
    ref = results[names[0]].episodes
    return {n: {k: paired_difference(results[n].episodes, ref, k) for k in keys} for n in names[1:]}


def paired_table(results: Mapping[str, EvaluationResult]) -> str:
    """The paired differences as text: "A - B" per key with its 95 % interval, and whether it excludes 0."""
    diffs = paired_differences(results)
    if not diffs:
        return ""
    first = next(iter(results))
    lines = [f"paired differences against {first} on the same segments and seeds (95 % bootstrap over segments)"]
    for name, d in diffs.items():
        s, e = d["success"], d["mpjpe_mm"]
        lines.append(f"  {name} - {first}: success {_signed(100 * s['difference'], '.1f')} pts "
                     f"[{_signed(100 * s['ci95'][0], '.1f')}, {_signed(100 * s['ci95'][1], '.1f')}]"
                     f"{' *' if s['excludes_zero'] else ''}; E_MPJPE {_signed(e['difference'], '.1f')} mm "
                     f"[{_signed(e['ci95'][0], '.1f')}, {_signed(e['ci95'][1], '.1f')}]{' *' if e['excludes_zero'] else ''} "
                     f"(n = {s['n']})")
    lines.append("  *: the interval excludes 0")
    return "\n".join(lines)


def _signed(x: float, fmt: str) -> str:
    return "nan" if x is None or math.isnan(x) else format(x, "+" + fmt)


def table_a(results: Mapping[str, EvaluationResult], subsets: list[str] | None = None) -> str:
    """The paper's Table (a) layout: methods × subsets, Succ. with its 95 % interval (Wilson, over
    the n episodes) and E_MPJPE (mean ± std over seeds)."""
    first = next(iter(results.values()))
    names = subsets or ([*first.subsets, "all"] if first.subsets else ["all"])
    def cell(r: EvaluationResult, s: str) -> str:
        m = r.aggregate if s == "all" or not r.subsets else r.subsets.get(s)
        if m is None:
            return f"{'-':>8} {'-':>9} {'-':>15}"
        return (f"{_num(100 * m['success'], '.1f') + '%':>8} {interval(m):>9} "
                f"{_num(m['mpjpe_mm'], '.2f') + ' ± ' + _num(m['mpjpe_mm_std'], '.2f'):>15}")
    width = max(12, *(len(n) for n in results))
    head1 = f"{'':<{width}} " + " ".join(f"{s[:34]:^34}" for s in names)
    head2 = f"{'method':<{width}} " + " ".join(f"{'Succ.':>8} {'95 % CI':>9} {'E_MPJPE (mm)':>15}" for _ in names)
    lines = [head1, head2, "-" * len(head2)]
    lines += [f"{n:<{width}} " + " ".join(cell(r, s) for s in names) for n, r in results.items()]
    n = first.aggregate.get("n")
    if n:
        lines.append(f"n = {n} episodes (segments x seeds) in 'all'; success interval: Wilson, 95 %")
    return "\n".join(lines)


def _read_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise EvaluationFileError(path, f"not valid JSON ({err})") from None
    if not isinstance(doc, dict):
        raise EvaluationFileError(path, f"holds a JSON {type(doc).__name__}, not an object")
    return doc


def load_run_evaluation(run_dir: str | Path) -> dict:
    """A training run's final evaluation (``RUN/evaluation.json``, written by ``Trainer.final_evaluation``)."""
    path = Path(run_dir) / "evaluation.json"
    if not path.is_file():
        raise MissingFileError(path, "no final evaluation in this run folder",
                               "give a run that finished with --run.evaluate true, or a recipes/evaluate.py --out folder")
    doc = _read_json(path)
    if "trained" not in doc or "per_clip" not in doc["trained"]:
        raise EvaluationFileError(path, "not a final evaluation (expected 'trained' with 'per_clip')")
    return doc


def load_evaluations(folder: str | Path, name: str | None = None) -> dict[str, dict]:
    """Named results from a training run folder (``evaluation.json``: the trained policy as
    ``name``, the zero-residual policy as ``zero-residual``) or from ``recipes/evaluate.py --out``
    (``metrics.json``: every policy, as ``name/policy``); ``name`` defaults to the folder's name."""
    folder = Path(folder)
    name = name or folder.name
    if (folder / "evaluation.json").is_file() or not (folder / "metrics.json").is_file():
        doc = load_run_evaluation(folder)
        out = {name: doc["trained"]}
        if "zero_residual" in doc:
            out["zero-residual"] = doc["zero_residual"]
        return out
    path = folder / "metrics.json"
    doc = _read_json(path)
    if not isinstance(doc.get("policies"), dict) or not all("per_clip" in r for r in doc["policies"].values()):
        raise EvaluationFileError(path, "not an evaluation (expected 'policies', each with 'per_clip')")
    return {f"{name}/{policy}": r for policy, r in doc["policies"].items()}


def with_floor(evaluations: Iterable[Mapping[str, Mapping]], floor: str = "zero-residual") -> dict[str, Mapping]:
    """Merge named results (each mapping as :func:`load_evaluations` returns) into table rows:
    every result once, and of the ``floor`` policy only the first, placed last."""
    rows, first = {}, None
    for named in evaluations:
        for key, result in named.items():
            if key != floor:
                rows[key] = result
            elif first is None:
                first = result
    if first is not None:
        rows[floor] = first
    return rows


def compare_runs(runs: Mapping[str, Mapping], baseline: str = "zero_residual") -> str:
    """Markdown table of training runs' final evaluations (:func:`load_run_evaluation`): one row
    per run (its trained policy) plus the first run's ``baseline`` policy; see :func:`comparison_table`."""
    floor = baseline.replace("_", "-")
    named = ({name: doc["trained"], **({floor: doc[baseline]} if baseline in doc else {})} for name, doc in runs.items())
    return comparison_table(with_floor(named, floor))


def comparison_table(rows: Mapping[str, Mapping]) -> str:
    """Markdown: one row per named evaluation result (``per_clip`` and ``aggregate``), per clip
    ``success / E_MPJPE`` (and ``/ E_yaw`` in degrees where the evaluation has it); the last column
    is the mean over clips. Clips missing from a result show ``-``."""
    clips: list[str] = []
    for r in rows.values():
        clips += [c["clip"] for c in r["per_clip"] if c["clip"] not in clips]

    def cell(m: Mapping | None) -> str:
        if m is None:
            return "-"
        yaw = f" / {_num(m['heading_deg'], '.0f')}°" if "heading_deg" in m else ""
        return f"{_num(100 * m['success'], '.0f')} % / {_num(m['mpjpe_mm'], '.1f')}{yaw}"

    lines = ["| run | " + " | ".join(clips) + " | all (survival) |", "|---" * (len(clips) + 2) + "|"]
    for name, r in rows.items():
        per = {c["clip"]: c for c in r["per_clip"]}
        agg = r["aggregate"]
        lines.append(f"| {name} | " + " | ".join(cell(per.get(c)) for c in clips)
                     + f" | {cell(agg)} ({_num(100 * agg['survival'], '.1f')} %) |")
    return "\n".join(lines)
