"""Release a trained tracker: a small checkpoint, its ONNX export and its evaluation tables, in one folder.

    python recipes/release.py --checkpoint runs/walk/checkpoints/iter_008000.pt --out pretrained/g1_walk_lafan1 \\
        --motions recipes/splits/lafan1_walk.json:train recipes/splits/lafan1_walk.json:validation --peer twist2

Writes into ``OUT``:

* ``policy.pt``: what every recipe taking ``--checkpoint`` reads (evaluate, play, export_onnx,
  noise_sweep): the actor's weights and the full training config, plus where it came from
  (source checkpoint and its sha256, iteration, samples, training hours). The optimiser, the
  critic and the RNG states stay behind, so it is a fraction of a training checkpoint and cannot
  be resumed;
* ``policy.onnx`` and ``policy.json`` (metadata for the torch-free runner, ``recipes/export_onnx.py``
  with its parity check), and the MuJoCo model files it was exported with;
* ``evaluation/`` (``recipes/evaluate.py`` on ``--motions``: each ``FILE.json:SET`` is a subset of
  the tables) and ``evaluation.md``: per subset, the policy against the zero-residual policy and
  every ``--peer``, as Markdown tables for the model card, each followed by the success on the
  upright, crouching and floating-start segments apart;
* ``MODEL_CARD.md`` (``rgmt.evaluation.model_card``): the summary a user decides on (what it
  tracks, how well on the subsets it never trained on), the tables, how to run it and its limits,
  then training, data and provenance. ``--card-notes NOTES.md`` adds the hand-written parts
  (``## Summary``, ``## Limits``, ``## Data``, ...) so that a re-release keeps them. A card
  already in ``OUT`` may be hand-edited, so it stays: the new one is written beside it as
  ``MODEL_CARD.generated.md`` unless ``--overwrite-card``.

``--skip-evaluation`` only writes the policy files and the card (e.g. to refresh them without
re-running the evaluation; the card uses an ``evaluation/`` already there, or says it was not
evaluated). ``--baselines EARLIER/evaluation/metrics.json`` reuses an earlier release's
zero-residual and peer rows instead of re-running them (TWIST2's 1 ms physics makes it the slow
part): it must have been evaluated on the same motions, with the same evaluation settings, in
the same env and transforms as the protocol runs them (another checkpoint of the same run, or a
fine-tune of it under domain randomisation, latency or training noise, which the protocol turns
off), or the release stops and says what differs. The policy is scored on clean commands, as in
``recipes/robustness.py``'s nominal, whatever noise it was trained under.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import date
from pathlib import Path

from rgmt.evaluation.model_card import BASELINE, markdown_tables, model_card, parse_card_notes, write_card

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling recipes (export_onnx, evaluate)

RELEASE_KEYS = ("config", "actor", "iteration", "world_size", "parameter_counts", "interface")
# the source may be a run's checkpoint or the average of several (recipes/average_checkpoints.py)


def slim_checkpoint(source: Path, out: Path) -> dict:
    """Write the release checkpoint (actor + config + provenance) and return its provenance."""
    import torch

    from rgmt.training.checkpoint import file_sha256, load_checkpoint, save_checkpoint, training_cost

    ckpt = load_checkpoint(source)
    missing = [k for k in ("config", "actor", "iteration") if k not in ckpt]
    if missing:
        from rgmt.errors import CheckpointError

        raise CheckpointError(source, f"not an rgmt training checkpoint (no {', '.join(missing)})")
    samples, hours = training_cost(ckpt)
    provenance = {"source_checkpoint": str(source), "source_sha256": file_sha256(source), "iteration": int(ckpt["iteration"]),
                  "started_from": ckpt.get("pretraining"),  # run.init_from: the run it was fine-tuned from (cost included)
                  "samples": samples, "train_hours": round(hours, 3), "released": date.today().isoformat(),
                  "torch": torch.__version__}
    if "averaged" in ckpt:  # recipes/average_checkpoints.py: the mean of these checkpoints' weights
        provenance["averaged"] = ckpt["averaged"]
    payload = {k: ckpt[k] for k in RELEASE_KEYS if k in ckpt} | {"release": provenance}
    if "interface" not in payload:  # a source from before it was recorded: a release loads without an env
        from rgmt.evaluation.policies import legacy_interface

        payload["interface"] = legacy_interface(source, ckpt)
    save_checkpoint(out, payload)
    return provenance


def _env_transforms(policy: Path) -> dict:
    """What the zero-residual and peer rows depend on besides the motions: the env and transforms config."""
    from rgmt.training.checkpoint import load_checkpoint

    cfg = load_checkpoint(policy)["config"]
    return json.loads(json.dumps({"env": cfg["env"], "transforms": cfg["transforms"]}))  # as metrics.json holds it


def _differences(a, b, prefix="") -> list[str]:
    """Dotted names of the fields where two JSON values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in _differences(a.get(k), b.get(k), f"{prefix}{k}.")]
    return [] if a == b else [prefix.rstrip(".") or "value"]


_NOISE_KNOBS = ("observation_noise_level", "command_noise_level", "noisy_pd_anchor")


def _evaluated_in(env_transforms: dict, evaluation: dict) -> dict:
    """The env and transforms an evaluation ran the zero-residual policy and the peers in: the
    policy's configs as the protocol turns them (``rgmt.evaluation.rollout.protocol_configs``: no
    randomisation, latency, start noise or recovery starts; the evaluation's noise levels), without
    what cannot change a rollout (reward weights, thread counts, switched-off parts' ranges). So a
    fine-tune trained under domain randomisation or latency reuses its parent's baseline rows."""
    from dataclasses import asdict

    from rgmt.evaluation import EvaluationConfig
    from rgmt.evaluation.rollout import protocol_configs
    from rgmt.training import TrainConfig

    cfg = TrainConfig.from_dict(env_transforms)
    knobs = {k: evaluation[k] for k in _NOISE_KNOBS if evaluation.get(k) is not None}
    env, transforms = protocol_configs(EvaluationConfig(**knobs), cfg.env, cfg.transforms)
    out = json.loads(json.dumps({"env": asdict(env), "transforms": asdict(transforms)}))
    for key in ("reward", "num_threads", "torch_threads"):
        out["env"].pop(key, None)
    for part in ("domain_randomization", "fall_recovery"):
        if not out["env"][part].get("enabled", True):
            out["env"][part] = {"enabled": False}
    return out


def merge_baselines(evaluation: Path, baselines: Path, policy: Path, peers: list[str]) -> None:
    """Add the zero-residual and ``peers`` rows of an earlier ``metrics.json`` to ``evaluation``'s,
    after checking that both were evaluated alike; rewrites metrics.json, metrics.csv and table.txt."""
    from rgmt.evaluation import EvaluationResult
    from rgmt.evaluation.report import table_a, write_metrics

    new, old = (json.loads(Path(f).read_text()) for f in (evaluation / "metrics.json", baselines))
    info = new["info"] | {"env_transforms": _env_transforms(policy)}
    if "env_transforms" not in old["info"]:
        raise SystemExit(f"--baselines {baselines}: does not record the env and transforms its rows ran in; re-run without --baselines")
    ran = {}
    for name, m in (("old", old["info"]), ("new", info)):
        ran[name] = {"motions": m.get("motions"), "manifest": m.get("manifest"),
                     "evaluation": {k: v for k, v in (m.get("evaluation") or {}).items() if k not in _NOISE_KNOBS},
                     "env_transforms": _evaluated_in(m["env_transforms"], m.get("evaluation") or {})}
    for key in ("motions", "manifest", "evaluation", "env_transforms"):
        diff = _differences(ran["old"][key], ran["new"][key])
        if diff:
            raise SystemExit(f"--baselines {baselines}: evaluated with another {key} than this release "
                             f"(differs in {', '.join(diff[:8])}); re-run without --baselines")
    wanted = [BASELINE, *peers]
    missing = [n for n in wanted if n not in old["policies"]]
    if missing:
        raise SystemExit(f"--baselines {baselines}: no rows for {', '.join(missing)} (has {', '.join(old['policies'])})")
    results = {n: EvaluationResult(**r) for n, r in new["policies"].items()}
    results |= {n: EvaluationResult(**old["policies"][n]) for n in wanted}
    info["baselines_from"] = str(baselines)
    write_metrics(evaluation, results, info)
    texts = [r.table(f"{n} ({'reused from ' + str(baselines) if n in wanted else 'this release'})") for n, r in results.items()]
    (evaluation / "table.txt").write_text("\n\n".join(texts + [table_a(results)]) + "\n")


def release_card(out: Path, provenance: dict, notes: dict, args) -> Path:
    """Write the model card from what the folder holds (``rgmt.evaluation.model_card``) and return
    its path: ``MODEL_CARD.md``, or ``MODEL_CARD.generated.md`` beside a card already there."""
    from rgmt.training.checkpoint import load_checkpoint

    ckpt = load_checkpoint(out / "policy.pt")
    found = out / "evaluation" / "metrics.json"
    metrics = json.loads(found.read_text()) if found.is_file() else None
    text = model_card(out.name, provenance, metrics, path=str(out), config=ckpt["config"],
                      parameter_counts=ckpt.get("parameter_counts"), motions=args.motions, peers=args.peer, notes=notes,
                      stale_evaluation=bool(args.skip_evaluation and metrics))
    written = write_card(out, text, overwrite=args.overwrite_card)
    if written.name != "MODEL_CARD.md":
        print(f"{out / 'MODEL_CARD.md'} is already there and stays as it is (it may be hand-edited); wrote the "
              f"generated card to {written} (--overwrite-card replaces the card instead)")
    return written


def write_get_up(policy: Path, out: Path) -> Path | None:
    """``get_up.npz`` for a policy trained with a get-up reference (rgmt.deploy.get_up): the
    segments it learned from, found as in training; None for one trained without."""
    import torch

    from rgmt.envs.get_up_reference import attach_get_up_clips
    from rgmt.motion.get_up import GetUpSegments, export_get_up
    from rgmt.training.config import TrainConfig

    cfg = TrainConfig.from_dict(torch.load(policy, map_location="cpu", weights_only=False)["config"])
    fr = cfg.env.fall_recovery
    if not (fr.enabled and fr.get_up_reference):
        return None
    if not fr.get_up_motions:
        raise SystemExit(f"{policy}: trained with a get-up reference from its own training clips "
                         "(env.fall_recovery.get_up_motions is empty); the release needs them named")
    from rgmt.motion.library import MotionLibrary

    library, clips = attach_get_up_clips(MotionLibrary.bundled(), fr.get_up_motions, fr.get_up_clip_pattern, "cpu")
    segments = GetUpSegments.find(library, clips, pattern=fr.get_up_clip_pattern)
    return export_get_up(library, segments, out / "get_up.npz", cfg.transforms.window_half_length, fr.get_up_nearest)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="training checkpoint to release")
    p.add_argument("--out", required=True, help="release folder")
    p.add_argument("--motions", nargs="+", default=None, help="evaluation motions (FILE.json:SET entries become subsets)")
    p.add_argument("--peer", action="append", default=[], help="released tracker to compare with (e.g. twist2)")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--skip-evaluation", action="store_true")
    p.add_argument("--baselines", default=None, metavar="METRICS_JSON",
                   help="reuse the zero-residual and --peer rows of an earlier release's evaluation/metrics.json")
    p.add_argument("--card-notes", default=None, metavar="NOTES_MD",
                   help="hand-written card sections (## Summary, ## Limits, ## Data, ...) merged into MODEL_CARD.md")
    p.add_argument("--overwrite-card", action="store_true",
                   help="replace a MODEL_CARD.md already in --out (default: write MODEL_CARD.generated.md beside it)")
    args = p.parse_args(argv)
    notes = parse_card_notes(Path(args.card_notes).read_text()) if args.card_notes else {}  # read before the slow part

    import evaluate
    import export_onnx

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    policy = out / "policy.pt"
    provenance = slim_checkpoint(Path(args.checkpoint), policy)
    export_argv = ["--checkpoint", str(policy), "--out", str(out), "--no-torchscript"]
    if args.motions:
        export_argv += ["--motions", *args.motions]
    export_onnx.main(export_argv)
    get_up = write_get_up(policy, out)
    if get_up is not None:
        print(f"get-up references: {get_up} (the controller's --get-up)")
    if not args.skip_evaluation:
        # clean commands, as recipes/robustness.py's nominal: a policy trained under command noise is
        # not scored under it
        eval_argv = ["--checkpoint", str(policy), "--out", str(out / "evaluation"), "--seeds", str(args.seeds), "--quiet",
                     "--cmd-noise", "0"]
        if not args.baselines:
            eval_argv.append("--zero-policy")
            for name in args.peer:
                eval_argv += ["--peer", name]
        if args.motions:
            eval_argv += ["--motions", *args.motions]
        evaluate.main(eval_argv)
        if args.baselines:
            merge_baselines(out / "evaluation", Path(args.baselines), policy, args.peer)
        else:  # record what the rows depend on, so a later release can reuse them
            m = json.loads((out / "evaluation" / "metrics.json").read_text())
            m["info"]["env_transforms"] = _env_transforms(policy)
            (out / "evaluation" / "metrics.json").write_text(json.dumps(m, indent=2))
        metrics = json.loads((out / "evaluation" / "metrics.json").read_text())
        (out / "evaluation.md").write_text(markdown_tables(metrics))
    (out / "release.json").write_text(json.dumps(provenance, indent=2) + "\n")
    release_card(out, provenance, notes, args)
    sizes = {f.name: f.stat().st_size for f in out.iterdir() if f.is_file()}
    print(f"released {out}: " + ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sorted(sizes.items())))
    return 0


if __name__ == "__main__":
    from rgmt.errors import run_main

    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
