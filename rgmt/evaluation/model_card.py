"""The model card of a release folder (``recipes/release.py`` writes it as ``MODEL_CARD.md``).

A card is read by someone deciding whether to use a policy, so it is written in that order:

1. a summary: what it tracks, and how well on motions it never trained on, against the peers
   and the zero-residual policy (PD tracking of the reference, ``a = 0``);
2. **Results**: the evaluator's tables, one per motion subset, each with the success on the
   upright, crouching and floating-start segments apart;
3. **Use it**: the commands, with the release's real path;
4. **Limits**: the segment kinds and subsets where success is low, with their numbers, and what
   the training config left out (domain randomisation, command noise, ...);
5. then **Training**, **Data and split**, **Evaluation protocol** and **Provenance**.

:func:`model_card` builds all of it from the release's facts alone: its provenance (what
``release.json`` holds), its training config, and the evaluation's ``metrics.json``. The parts only
an author can write (a summary in words, limits the data do not show, where the data came from
and under what licence) come from a small Markdown notes file, parsed by :func:`parse_card_notes`:

```markdown
## Summary
A walking tracker for the G1, validated on a person it never saw.

## Limits
- It only walks: ...

## Data
LAFAN1 (Ubisoft La Forge) retargeted to the 29-DoF G1, CC BY-NC-ND 4.0.
```

A section of the notes named like one of the card's (by its first word, case-insensitive:
``Summary``, ``Results``, ``Use``, ``Limits``, ``Training``, ``Data``, ``Evaluation``,
``Provenance``) goes into that section: the ``Summary`` note replaces the generated one-line
description (the measured sentence stays), every other note follows the generated content of its
section. Sections with other names (``Citation``, say) come last, in the notes' order. So a
re-release with the same notes keeps the hand-written parts and refreshes the numbers.

:func:`write_card` does not overwrite a card that is already there (it may have been edited by
hand) unless asked: it writes ``MODEL_CARD.generated.md`` beside it instead.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Mapping, Sequence

from rgmt.evaluation.falls import SEGMENT_KINDS
from rgmt.evaluation.report import interval

__all__ = ["SECTIONS", "BASELINE", "model_card", "markdown_tables", "kind_table", "held_out_subsets",
           "parse_card_notes", "write_card"]

# the training scripts in recipes/, each of which sets run.name to its own name
RECIPES = ("train_full", "ablate_selfattn", "ablate_cnn_histenc", "ablate_no_fall_recovery", "train_mlp_baseline")
BASELINE = "zero-residual"  # the name recipes/evaluate.py gives the a = 0 policy's rows
SECTIONS = {  # key (a notes heading's first word, lower case) -> the card's heading, in the card's order
    "summary": None,  # under the title, no heading of its own
    "results": "Results",
    "use": "Use it",
    "limits": "Limits",
    "training": "Training",
    "data": "Data and split",
    "evaluation": "Evaluation protocol",
    "provenance": "Provenance",
}
CARD = "MODEL_CARD.md"
GENERATED_CARD = "MODEL_CARD.generated.md"


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("" if count == 1 else "s")


def markdown_tables(metrics: Mapping, labels: Mapping[str, str] | None = None) -> str:
    """One table per subset (then ``all``): every policy's success, survival and errors, the
    evaluator's ``metrics.json`` as Markdown, each table followed by :func:`kind_table`.
    ``labels`` replaces a subset's bold caption (default: its name)."""
    labels = labels or {}
    policies = metrics["policies"]
    first = next(iter(policies.values()))
    subsets = [*first["subsets"]] if first.get("subsets") else []
    lines = []
    for s in [*subsets, "all"]:
        lines += [labels.get(s, f"**{s}**"), "", "| policy | success | survival | E_MPJPE (mm) | E_MPKPE (mm) | E_yaw (deg) |",
                  "|---|---|---|---|---|---|"]
        for name, r in policies.items():
            m = r["aggregate"] if s == "all" else r["subsets"].get(s)
            if m is None:
                continue
            ci = interval(m)
            lines.append(f"| {name} | {_pct(m['success'])}{' ' + ci if ci else ''} | {_pct(m['survival'])} | {m['mpjpe_mm']:.1f} | "
                         f"{m['mpkpe_mm']:.0f} | {m['heading_deg']:.1f} |")
        m = first["aggregate"] if s == "all" else first["subsets"].get(s) or {}
        if m.get("n"):
            lines += ["", f"n = {m['n']} episodes (segments x seeds) per policy; [lo-hi]: the 95 % Wilson interval of success."]
        lines += ["", *kind_table(policies, s)]
    return "\n".join(lines)


def kind_table(policies: Mapping, subset: str) -> list[str]:
    """Success per segment kind (``recipes/evaluate.py``'s ``meta.segment_kinds``) in ``subset``; a
    row reused from an earlier evaluation without them shows dashes."""
    rows = {name: r["meta"].get("segment_kinds", {}).get(subset, {}) for name, r in policies.items()}
    kinds = [k for k in SEGMENT_KINDS if any(k in row for row in rows.values())]
    if not kinds:
        return []
    counts = {k: next(row[k]["segments"] for row in rows.values() if k in row) for k in kinds}
    lines = ["| policy | " + " | ".join(f"{k} ({counts[k]} segments)" for k in kinds) + " |", "|---|" + "---|" * len(kinds)]
    for name, row in rows.items():
        lines.append(f"| {name} | " + " | ".join(_pct(row[k]["success"]) if k in row else "-" for k in kinds) + " |")
    return [*lines, ""]


def parse_card_notes(text: str) -> dict[str, str]:
    """The ``## `` sections of a notes file: key -> Markdown body (stripped). A heading whose first
    word names one of :data:`SECTIONS` is keyed by that word (``## Data and split`` -> ``data``);
    any other is kept under its own heading. Text before the first ``## `` heading is ignored
    (a title or a comment for the author)."""
    notes: dict[str, str] = {}
    key, body = None, []
    for line in [*text.splitlines(), "## "]:
        if line.startswith("## "):
            if key is not None:
                if key in notes:
                    raise ValueError(f"card notes: section {key!r} appears twice")
                notes[key] = "\n".join(body).strip()
            heading = line[3:].strip()
            first = heading.split()[0].lower() if heading else ""
            key, body = (first if first in SECTIONS else heading), []
        elif key is not None:
            body.append(line)
    return {k: v for k, v in notes.items() if v}


def _training_runs(config: Mapping | None, provenance: Mapping) -> list[list[str]]:
    """The motions entries of each run, the last (its own) first, then those of the runs it started from."""
    runs = [list((config or {}).get("run", {}).get("motions") or [])]
    start = provenance.get("started_from")
    while start:
        runs.append(list(start.get("motions") or []))
        start = start.get("from")
    return runs


def _trained_on(config: Mapping | None, provenance: Mapping) -> list[str]:
    """Every motions entry the policy was trained on, once each, in order."""
    return list(dict.fromkeys(e for run in _training_runs(config, provenance) for e in run))


def _describe_runs(runs: list[list[str]]) -> str:
    text = _describe_motions(runs[0], limit=len(runs[0]) or 1)
    earlier = [e for e in dict.fromkeys(e for run in runs[1:] for e in run) if e not in runs[0]]
    if earlier:
        text += f"; the runs it started from also trained on {_describe_motions(earlier, limit=len(earlier))}"
    return text


def _subset_names(metrics: Mapping) -> list[str]:
    first = next(iter(metrics["policies"].values()))
    return [*first["subsets"]] if first.get("subsets") else []


def _split_spec(entry: str) -> tuple[str, str] | None:
    """``FILE.json:SET`` -> (the file's name, SET); None for any other motions entry."""
    m = re.fullmatch(r"(.+\.json):([^/\\]+)", entry)
    return (Path(m.group(1)).name, m.group(2)) if m else None


def held_out_subsets(metrics: Mapping, trained_on: Sequence[str]) -> list[str]:
    """The evaluated subsets the policy never trained on: ``trained_on`` holds neither the
    ``FILE.json:SET`` entry the subset was evaluated from (compared by file name and set), nor
    one of its clips' files, nor a folder named like the subset. A best guess from names alone: a
    library ``.pt`` or a folder holding other clips is not looked into. Without ``trained_on``
    (an unknown training set), the subsets not named ``train...``."""
    first = next(iter(metrics["policies"].values()))
    specs = {_split_spec(e) for e in trained_on} - {None}  # (split file's name, set)
    stems = {Path(e).stem for e in trained_on if _split_spec(e) is None}
    evaluated = {spec[1]: spec for spec in map(_split_spec, metrics.get("info", {}).get("motions") or []) if spec}
    out = []
    for s in _subset_names(metrics):
        clips = [c for c in first.get("per_clip", []) if c.get("subset") == s]
        if not trained_on:
            trained = s.lower().startswith("train")
        else:
            same_set = evaluated[s] in specs if s in evaluated else s in {set_ for _, set_ in specs}
            trained = same_set or s in stems or any(c.get("clip") in stems or Path(str(c.get("source", ""))).stem in stems
                                                    for c in clips)
        if not trained:
            out.append(s)
    return out


def _roles(metrics: Mapping) -> tuple[str, str | None, list[str]]:
    """(the released policy's row, the zero-residual row or None, the peers' rows): the released
    policy is the first row, as ``recipes/release.py`` evaluates it."""
    names = list(metrics["policies"])
    baseline = BASELINE if BASELINE in names[1:] else None
    return names[0], baseline, [n for n in names[1:] if n != BASELINE]


def _segments(result: Mapping, subset: str) -> int:
    clips = result.get("per_clip", [])
    if subset == "all":
        return int(result.get("meta", {}).get("segments") or sum(int(c.get("segments", 0)) for c in clips))
    return sum(int(c.get("segments", 0)) for c in clips if c.get("subset") == subset)


def _clips(result: Mapping, subset: str) -> list[str]:
    return [str(c["clip"]) for c in result.get("per_clip", []) if subset == "all" or c.get("subset") == subset]


def _metric(result: Mapping, subset: str) -> Mapping | None:
    return result["aggregate"] if subset == "all" else result.get("subsets", {}).get(subset)


def _seeds(metrics: Mapping) -> int:
    first = next(iter(metrics["policies"].values()))
    return len(first.get("meta", {}).get("seeds") or metrics.get("info", {}).get("evaluation", {}).get("seeds") or [0])


def _describe_motions(entries: Sequence[str], limit: int = 4) -> str:
    if not entries:
        return "rgmt's bundled clips (its training config names no `--motions`)"
    shown = ", ".join(f"`{e}`" for e in entries[:limit])
    return shown + (f" and {len(entries) - limit} more" if len(entries) > limit else "")


def _summary(metrics, held, runs, notes) -> list[str]:
    fps = None
    if metrics:
        fps = next(iter(metrics["policies"].values())).get("meta", {}).get("fps")
    rate = f" at {fps:g} Hz" if fps else ""
    lines = [notes["summary"]] if "summary" in notes else [
        f"A whole-body motion tracker for the Unitree G1 in MuJoCo, trained with rgmt: it follows a reference "
        f"motion with 29 joint targets{rate}. Trained on {_describe_motions(runs[0])}."]
    if not metrics and "results" in notes:  # evaluated elsewhere (an ablation study's scores): the author's results
        return [*lines, "", "**Evaluated outside the release recipe** (`--skip-evaluation`): the results below are "
                "those its author measured, not tables `recipes/release.py` wrote."]
    if not metrics:
        return [*lines, "", "**Not evaluated**: no evaluation came with this release (`--skip-evaluation`, and no "
                "`evaluation/metrics.json` in its folder), so the card has no results yet."]
    mine, baseline, peers = _roles(metrics)
    subset = held[0] if held else "all"
    r = metrics["policies"]
    m = _metric(r[mine], subset)
    where = (f"on `{subset}`, which it never trained on ({_n(len(_clips(r[mine], subset)), 'clip')}, "
             f"{_n(_segments(r[mine], subset), 'segment')} of {_segment_s(metrics):g} s, {_n(_seeds(metrics), 'seed')})" if held
             else f"on all its evaluation motions ({_n(_segments(r[mine], 'all'), 'segment')}; these include its training motions)")
    others = [n for n in [*peers, baseline] if n and _metric(r[n], subset)]
    if others:
        said = [f"{'the zero-residual policy' if n == BASELINE else n}'s {_pct(_metric(r[n], subset)['success'])}" for n in others]
        against = (", against " + (", ".join(said[:-1]) + " and " + said[-1] if len(said) > 1 else said[0])
                   + f"; E_MPJPE {m['mpjpe_mm']:.1f} mm against "
                   + " / ".join(f"{_metric(r[n], subset)['mpjpe_mm']:.1f}" for n in others) + " mm")
    else:
        against = f"; E_MPJPE {m['mpjpe_mm']:.1f} mm"
    ci = interval(m)
    ci = f" (95 % interval {ci[1:-1].replace('-', ' to ')} %, n = {m['n']})" if ci and m.get("n") else ""
    return [*lines, "", f"**Measured** {where}: it completes {_pct(m['success'])}{ci} of the segments without a fall{against}."]


def _segment_s(metrics: Mapping) -> float:
    first = next(iter(metrics["policies"].values()))
    return float(first.get("meta", {}).get("segment_s") or metrics.get("info", {}).get("evaluation", {}).get("segment_s") or 10.0)


def _results(metrics, held, stale, notes) -> list[str]:
    lines = ["## Results", ""]
    if not metrics and "results" not in notes:
        lines += ["Not evaluated. `recipes/release.py` without `--skip-evaluation` writes the tables here "
                  "(`recipes/evaluate.py` on `--motions`, against the zero-residual policy and every `--peer`)."]
    elif metrics:
        mine, _, _ = _roles(metrics)
        r = metrics["policies"][mine]
        labels = {s: f"**{s}** ({'held out, never trained on' if s in held else 'trained on'}; "
                     f"{_n(len(_clips(r, s)), 'clip')}, {_n(_segments(r, s), 'segment')})" for s in _subset_names(metrics)}
        labels["all"] = f"**all** ({_n(len(_clips(r, 'all')), 'clip')}, {_n(_segments(r, 'all'), 'segment')}; each clip weighs the same)"
        if stale:
            lines += ["These tables are the evaluation already in `evaluation/`: this release was written with "
                      "`--skip-evaluation` and did not re-run it.", ""]
        lines += [f"Success is the share of {_segment_s(metrics):g}-s segments that end without a fall, over "
                  f"{_n(_seeds(metrics), 'observation-noise seed')} (the protocol is [below](#evaluation-protocol)); "
                  "the same tables are in `evaluation.md`.", "", markdown_tables(metrics, labels).rstrip()]
    if "results" in notes:
        lines += ["", notes["results"]] if metrics else [notes["results"]]
    return lines


def _use(path: str, config, notes) -> list[str]:
    p = path.rstrip("/")
    # --run.init_from needs this run's network to be the release's: the recipe that builds it (each
    # recipe names its runs after itself) and the flags its config set beyond the default preset
    name = (config or {}).get("run", {}).get("name")
    recipe = name if name in RECIPES else "train_full"
    same_net = " --transforms.ref_root_orientation true" if (config or {}).get("transforms", {}).get("ref_root_orientation") else ""
    lines = ["## Use it", "", "```bash",
             "# watch it track a motion (MuJoCo viewer; records a video offscreen where there is no display)",
             f"python recipes/play.py --checkpoint {p}/policy.pt --motions MOTION.csv --video track.mp4",
             "# or in a browser, from a headless machine (then open http://127.0.0.1:8080)",
             f"python recipes/play.py --checkpoint {p}/policy.pt --motions MOTION.csv --web",
             "# score it on your motions, beside TWIST2 and the zero-residual policy",
             f"python recipes/evaluate.py --checkpoint {p}/policy.pt --motions MY_MOTIONS/ --peer twist2 --zero-policy --seeds 2",
             "# torch-free, with numpy, onnxruntime and mujoco only (the reference as .npz, written by the export)",
             f"python recipes/export_onnx.py --checkpoint {p}/policy.pt --motions MOTION.csv --references --out export/",
             f"python -m rgmt.deploy.mujoco_runner --onnx {p}/policy.onnx --reference export/references/*.npz",
             "# robustness to command noise, and the Unitree SDK loop in simulation",
             f"python recipes/noise_sweep.py --checkpoint {p}/policy.pt --motions MY_MOTIONS/",
             f"python recipes/sim2sim.py --onnx {p}/policy.onnx --motions MOTION.csv --seconds 10 --out s2s/",
             "# fine-tune it on your own motions (a new optimiser; its samples and hours are counted; the network",
             "# flags must be those it was trained with, as its policy.pt's config says)",
             f"python recipes/{recipe}.py --motions MY_MOTIONS/ --run.init_from {p}/policy.pt{same_net}",
             "```", "",
             f"Files: `policy.pt` (the actor and its full training config; it loads wherever `--checkpoint` is taken, "
             f"and cannot be resumed), `policy.onnx` + `policy.json` (the torch-free runner's model and metadata), the MuJoCo "
             f"model it was exported with, `evaluation/` and `evaluation.md` (the tables above), `release.json` (provenance)."]
    if "use" in notes:
        lines += ["", notes["use"]]
    return lines


def _limits(metrics, held, config, low_success, notes) -> list[str]:
    lines = ["## Limits", ""]
    items = []
    if metrics:
        mine, baseline, peers = _roles(metrics)
        r = metrics["policies"]
        others = [n for n in [*peers, baseline] if n]
        subsets = _subset_names(metrics) or ["all"]
        kinds = r[mine].get("meta", {}).get("segment_kinds") or {}
        for s in subsets:
            for k in SEGMENT_KINDS:
                v = kinds.get(s, {}).get(k)
                if v is None or v["success"] >= low_success:
                    continue
                theirs = [f"{n} {_pct(r[n]['meta']['segment_kinds'][s][k]['success'])}" for n in others
                          if k in r[n].get("meta", {}).get("segment_kinds", {}).get(s, {})]
                items.append(f"- **{k.capitalize()} segments fail** on `{s}`: {_pct(v['success'])} of "
                             f"{_n(v['segments'], 'segment')} completed" + (f" ({', '.join(theirs)})." if theirs else "."))
        for s in subsets:
            m = _metric(r[mine], s)
            if m is not None and m["success"] < low_success:
                items.append(f"- **Low success on `{s}`**: {_pct(m['success'])} of its segments completed.")
        trained = [s for s in _subset_names(metrics) if s not in held]
        if held and trained:
            a, b = _metric(r[mine], trained[0]), _metric(r[mine], held[0])
            if a and b and b["success"] < a["success"]:
                items.append(f"- **Unseen motions**: {_pct(b['success'])} on `{held[0]}` (held out) against "
                             f"{_pct(a['success'])} on `{trained[0]}` (trained on).")
        if not kinds:
            items.append("- The evaluation recorded no segment kinds (upright, crouching, floating start); "
                         "`python benchmarks/fall_context.py --metrics evaluation/metrics.json` gives them.")
    else:
        items.append("- Not evaluated by the release recipe: the limits below come from its training config"
                     + (", the results above from its author." if "results" in notes else "; what it fails at is unknown."))
    if config:
        env, tr = config.get("env", {}), config.get("transforms", {})
        if not env.get("domain_randomization", {}).get("enabled", False):
            items.append("- **Trained without domain randomisation**: no pushes, no friction, mass, centre-of-mass or PD-gain changes.")
        if not float(tr.get("command_noise", {}).get("level", 0.0) or 0.0):
            items.append("- **Trained without command noise**: the reference it was given in training was exact.")
        if not float(tr.get("observation_noise", {}).get("level", 0.0) or 0.0):
            items.append("- **Trained without observation noise.**")
        if not env.get("fall_recovery", {}).get("enabled", False):
            items.append("- **No fall-recovery curriculum**: it was never trained to get up.")
    items.append("- **Simulation only**: every number here is a MuJoCo rollout; nothing in this folder shows it works on a real G1.")
    lines += items
    if "limits" in notes:
        lines += ["", notes["limits"]]
    return lines


def _training(provenance, config, parameter_counts, runs, notes) -> list[str]:
    rows = []
    if config:
        arch, tr, env, ppo, run = (config.get(k, {}) for k in ("arch", "transforms", "env", "ppo", "run"))
        model = (f"{arch.get('history_encoder', '?')} history encoder ({tr.get('history_length', '?')} past steps), "
                 f"{arch.get('command_encoder', '?')} command encoder over a ±{tr.get('window_half_length', '?')}-frame reference window")
        if tr.get("ref_root_orientation"):
            model += ", plus the heading-error input (`transforms.ref_root_orientation`)"
        if parameter_counts and "actor" in parameter_counts:
            model += f"; {int(parameter_counts['actor']):,} actor parameters"
        if config.get("model", {}).get("n_embd"):
            model += f" (`n_embd` {config['model']['n_embd']})"
        rows += [("model", model),
                 ("control", f"decimation {env.get('decimation', '?')} of the physics step, action scale `{env.get('action_scale', '?')}`, "
                             f"actions clipped to ±{env.get('action_clip', '?')}"),
                 ("trained with", f"observation noise level {tr.get('observation_noise', {}).get('level', 0)}, command noise level "
                                  f"{tr.get('command_noise', {}).get('level', 0)}; domain randomisation "
                                  f"{'on' if env.get('domain_randomization', {}).get('enabled') else 'off'}; fall-recovery curriculum "
                                  f"{'on' if env.get('fall_recovery', {}).get('enabled') else 'off'}"),
                 ("PPO (last run)", f"{run.get('num_envs', '?')} envs × {ppo.get('steps_per_env', '?')} steps per iteration, lr "
                                    f"{ppo.get('lr', '?')}, entropy bonus {ppo.get('entropy_coeff', '?')}, KL target {ppo.get('target_kl', '?')}")]
    rows.append(("iteration", f"{int(provenance.get('iteration', 0)):,} of its last run"))
    if provenance.get("samples") is not None:
        rows.append(("samples", f"{provenance['samples'] / 1e6:.1f} M env steps ({int(provenance['samples']):,}), "
                                "counting the runs it started from"))
    if provenance.get("train_hours") is not None:
        rows.append(("training hours", f"{float(provenance['train_hours']):.2f}, the sum of the runs' own per-iteration times"))
    avg = provenance.get("averaged")
    if avg:
        its = [int(i) for i in avg.get("iterations", [])]
        rows.append(("weights", f"the mean of {len(its)} checkpoints (iterations {', '.join(f'{i:,}' for i in its)}; "
                                "`recipes/average_checkpoints.py`)"))
    start, chain = provenance.get("started_from"), []
    while start:
        chain.append(f"`{start.get('checkpoint')}` (iteration {int(start.get('iteration', 0)):,}, "
                     f"{float(start.get('samples', 0)) / 1e6:.1f} M samples)")
        start = start.get("from")
    if chain:
        rows.append(("started from", ", which started from ".join(chain)))
    rows.append(("training motions", _describe_runs(runs)))
    lines = ["## Training", "", "| | |", "| --- | --- |", *(f"| {k} | {v} |" for k, v in rows)]
    if "training" in notes:
        lines += ["", notes["training"]]
    return lines


def _data(metrics, held, motions, runs, notes) -> list[str]:
    lines = ["## Data and split", "", f"- Trained on: {_describe_runs(runs)}."]
    if motions:
        lines.append(f"- Evaluated on: {_describe_motions(motions, limit=len(motions))}.")
    if metrics:
        mine, _, _ = _roles(metrics)
        r = metrics["policies"][mine]
        for s in _subset_names(metrics):
            clips = _clips(r, s)
            lines.append(f"  - `{s}` ({'held out' if s in held else 'trained on'}; {_n(_segments(r, s), 'segment')}): "
                         + ", ".join(f"`{c}`" for c in clips))
    if "data" in notes:
        lines += ["", notes["data"]]
    return lines


def _evaluation(path, metrics, motions, peers, config, notes) -> list[str]:
    p = path.rstrip("/")
    lines = ["## Evaluation protocol", ""]
    if not metrics:
        lines += [] if "evaluation" in notes else ["Not evaluated."]
    else:
        info = metrics.get("info", {})
        _, baseline, rows = _roles(metrics)
        peers = list(peers) or rows
        cmd = f"python recipes/evaluate.py --checkpoint {p}/policy.pt --zero-policy"
        cmd += "".join(f" --peer {n}" for n in peers) + f" --seeds {_seeds(metrics)}"
        ev_motions = list(info.get("motions") or motions or [])
        if ev_motions:
            cmd += " \\\n    --motions " + " ".join(ev_motions)
        fall = (config or {}).get("env", {}).get("termination", {}).get("fall_height_threshold")
        fall_txt = f" (root height off the reference's by more than {fall:g} m)" if fall is not None else ""
        lines += [f"`recipes/evaluate.py`: every clip from its first frame in {_segment_s(metrics):g}-s segments, each started "
                  f"from the reference state, {_n(_seeds(metrics), 'observation-noise seed')}, the policy's mean action. "
                  f"Success = the segment ends without a fall{fall_txt}; survival = the share of a segment tracked before "
                  "its fall; E_MPJPE = root-relative body position error over the frames before a fall; E_MPKPE = the "
                  "global keypoint error (it includes position drift); E_yaw = heading error.", ""]
        for n in rows:
            meta = metrics["policies"][n].get("meta", {})
            dt = meta.get("physics_dt")
            lines.append(f"- `{n}`: a released tracker run through its own MuJoCo model"
                         + (f" at {1000 * float(dt):g} ms physics" if dt else "") + ", on the same segments.")
        if baseline:
            lines.append(f"- `{baseline}`: sends `a = 0`, i.e. PD tracking of the reference joints.")
        if info.get("baselines_from"):
            lines.append(f"- The zero-residual and peer rows were reused from `{info['baselines_from']}` "
                         "(checked to be evaluated alike).")
        lines += ["", "Command (written by `recipes/release.py`, files in `evaluation/`):", "", "```bash", cmd, "```"]
    if "evaluation" in notes:
        lines += ["", notes["evaluation"]] if metrics else [notes["evaluation"]]
    return lines


def _provenance(provenance, notes) -> list[str]:
    lines = ["## Provenance", "",
             f"- Source checkpoint: `{provenance.get('source_checkpoint')}`, sha256 `{provenance.get('source_sha256')}`.",
             f"- Released {provenance.get('released', '?')} with torch {provenance.get('torch', '?')}."]
    avg = provenance.get("averaged")
    if avg and avg.get("checkpoints"):
        lines += ["", "| averaged checkpoint | iteration | samples | sha256 |", "| --- | --- | --- | --- |"]
        lines += [f"| `{c.get('path')}` | {int(c.get('iteration', 0)):,} | {int(c.get('samples', 0)):,} | `{c.get('sha256')}` |"
                  for c in avg["checkpoints"]]
    lines += ["", "All of it is in `release.json`, and inside `policy.pt` (its `release` entry)."]
    if "provenance" in notes:
        lines += ["", notes["provenance"]]
    return lines


def model_card(name: str, provenance: Mapping, metrics: Mapping | None = None, *, path: str | None = None,
               config: Mapping | None = None, parameter_counts: Mapping | None = None, motions: Sequence[str] | None = None,
               peers: Sequence[str] = (), notes: Mapping[str, str] | None = None, stale_evaluation: bool = False,
               low_success: float = 0.5) -> str:
    """A release's model card as Markdown, in the order a user reads it (see the module notes).

    Args:
        name: the release's name, the card's title (e.g. the folder's name).
        provenance: what ``recipes/release.py`` writes to ``release.json``: ``iteration``,
            ``samples``, ``train_hours``, ``source_checkpoint``, ``source_sha256``, and where
            present ``averaged`` and ``started_from``.
        metrics: the evaluation's ``metrics.json`` (the released policy's rows first, then
            ``zero-residual`` and the peers); None: the card says it was not evaluated.
        path: the release folder as a user types it, for the commands (default: ``name``).
        config: the training config saved in the checkpoint (model, noise, domain randomisation).
        parameter_counts: the checkpoint's ``parameter_counts`` (``actor`` is shown).
        motions: the ``--motions`` entries it was evaluated on.
        peers: the ``--peer`` names (default: every row but the first and ``zero-residual``).
        notes: hand-written sections, :func:`parse_card_notes`'s output.
        stale_evaluation: the tables come from an ``evaluation/`` that this release did not re-run.
        low_success: segment kinds and subsets below this success are listed under Limits.

    Returns:
        The card's Markdown text, ending with a newline.
    """
    notes = dict(notes or {})
    runs = _training_runs(config, provenance)
    held = held_out_subsets(metrics, _trained_on(config, provenance)) if metrics else []
    path = path or name
    parts = [[f"# {name}", "", *_summary(metrics, held, runs, notes)],
             _results(metrics, held, stale_evaluation, notes),
             _use(path, config, notes),
             _limits(metrics, held, config, low_success, notes),
             _training(provenance, config, parameter_counts, runs, notes),
             _data(metrics, held, motions, runs, notes),
             _evaluation(path, metrics, motions, peers, config, notes),
             _provenance(provenance, notes)]
    parts += [[f"## {k}", "", v] for k, v in notes.items() if k not in SECTIONS]
    return "\n\n".join("\n".join(p).rstrip() for p in parts) + "\n"


def write_card(folder: str | Path, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` as ``folder/MODEL_CARD.md``; if that card exists and ``overwrite`` is false,
    write ``MODEL_CARD.generated.md`` beside it instead (the existing card may be hand-edited).
    Returns the path written."""
    folder = Path(folder)
    target = folder / CARD
    if target.exists() and not overwrite:
        target = folder / GENERATED_CARD
    target.write_text(text)
    return target
