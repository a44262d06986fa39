"""Deterministic evaluation rollouts over a motion set, with the paper's metrics per clip.

Protocol (what the numbers mean)
--------------------------------
* Every clip is tracked from its first to its last frame. A clip longer than
  ``EvaluationConfig.segment_s`` is split into equal consecutive **segments** of at most that
  length; each segment is an episode that starts from the reference state at its first frame
  (so one early fall does not hide the rest of a 4-minute clip). Segment starts are
  ``floor(linspace(0, T - 1, n + 1))[:-1]`` with ``n = ceil((T - 1) / (segment_s · fps))``.
* Every random draw of a segment (observation and command noise, sensor offsets, latency, pushes,
  randomised models) comes from a stream keyed by the segment (its clip's name, start frame,
  length) and the seed (:mod:`rgmt.envs.streams`), and the policy sees batches of at least 16
  rows: a segment scores the same alone, in any motion set and at any ``max_envs``.
* Start-state noise, pushes, domain randomisation, action and observation latency and sensor offsets are off
  (``EvaluationConfig.sensor_offset_level`` switches the offsets on), early terminations are off; fall
  recovery is not used to start episodes but the policy is free to recover. Observation noise
  and command noise come from the transforms config (``EvaluationConfig`` can override their
  levels); the policy acts deterministically (the Gaussian mean).
* An episode **fails** when the paper's criterion fires: the root height deviates from the
  reference by more than 0.2 m. Its error metrics are averaged over the frames before the fall.
* Per (clip, seed): success = fraction of the clip's segments without a fall; survival = mean
  fraction of a segment tracked before its fall (1 for a success; tells a policy that falls
  after 9 s from one that falls at once); errors = means over all valid frames of its segments. Per clip: mean ± std over seeds. A subset (and "all"): for
  each seed the mean over its clips (each clip weighs the same), then mean ± std over seeds.

Metric definitions: :mod:`rgmt.evaluation.metrics`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.envs.utils import step_mdp

from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.evaluation import metrics
from rgmt.evaluation.intervals import episode_intervals
from rgmt.envs.streams import KeyedStreams, segment_keys
from rgmt.evaluation.policies import RowInvariantPolicy, ZeroResidualPolicy
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1
from rgmt.training.environment import evaluation_env_config, make_env, nominal_transforms_config, use_streams
from rgmt.transforms import TransformsConfig

__all__ = ["METRICS", "EvaluationConfig", "EvaluationResult", "Segment", "plan_segments", "evaluate", "summarise", "chosen_clips", "ZeroResidualPolicy"]

METRICS = ("success", "survival", "mpjpe_mm", "mpkpe_mm", "vel_mm_per_frame", "acc_mm_per_frame2", "heading_deg")
_ERRORS = METRICS[2:]


@dataclass
class EvaluationConfig:
    """How a motion set is evaluated (see the module docstring)."""

    segment_s: float = 10.0  # long clips are split into segments of at most this length
    seeds: tuple[int, ...] = (0,)  # one rollout of every segment per seed (noise streams differ)
    observation_noise_level: float | None = None  # None: the transforms config's level
    command_noise_level: float | None = None  # None: the transforms config's level (Table I scale)
    max_envs: int = 512  # segments are rolled out in batches of at most this many envs
    max_segments_per_clip: int | None = None  # None: every segment (set for quick looks)
    clips: tuple[str, ...] = ()  # evaluate only these clips (names); () = all
    noisy_pd_anchor: bool = False  # command noise also moves the PD anchor q_ref (as on a robot)
    # per-episode sensor offsets (ObservationNoiseConfig.offset_*): a perturbation, so off here
    # whatever the policy was trained with
    sensor_offset_level: float = 0.0
    observation_delay_steps: int = 0  # the actor's observations this many control steps late (latency)
    # a named perturbation (rgmt.evaluation.perturbations): changes the env and the knobs above
    perturbation: object | None = None
    progress: bool = False


@dataclass(frozen=True)
class Segment:
    """One evaluated stretch of a clip: it starts from the reference state of frame ``start``."""

    clip: int
    start: int  # first frame (the reset state)
    steps: int  # control steps tracked (frames start+1 .. start+steps)


def keys_of(segs: list[Segment], library: MotionLibrary, seed: int, device=None):
    """The segments' random-stream keys (:func:`rgmt.envs.streams.segment_keys`): by clip name,
    start and length, so a segment's draws are its own in any motion set or batch."""
    names = library.clip_names
    return segment_keys([names[s.clip] for s in segs], [s.start for s in segs], [s.steps for s in segs], seed, device=device)


def plan_segments(library: MotionLibrary, segment_s: float, max_per_clip: int | None = None,
                  clips: tuple[int, ...] | None = None) -> list[Segment]:
    """Consecutive equal segments covering every clip (or those in ``clips``) from its first to its last frame."""
    if not segment_s > 0:
        raise ValueError(f"segment_s must be positive, got {segment_s}")
    max_steps = max(1, int(round(segment_s * library.fps)))
    out = []
    for c, length in enumerate(library.clip_length.tolist()):
        if clips is not None and c not in clips:
            continue
        steps = max(1, length - 1)
        n = max(1, math.ceil(steps / max_steps))
        bounds = np.floor(np.linspace(0, steps, n + 1)).astype(int)
        segs = [Segment(c, int(a), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:])]
        out.extend(segs[:max_per_clip] if max_per_clip else segs)
    return out


@dataclass
class EvaluationResult:
    """Episodes (segment × seed), per-clip and aggregated metrics; JSON-ready dicts."""

    episodes: list[dict] = field(default_factory=list)
    per_clip: list[dict] = field(default_factory=list)
    aggregate: dict = field(default_factory=dict)
    subsets: dict[str, dict] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def table(self, title: str = "") -> str:
        head = f"{'clip':<36} {'subset':<14} {'success':>8} {'survive':>8} {'MPJPE':>8} {'MPKPE':>8} {'E_vel':>7} {'E_acc':>7} {'E_yaw°':>7}"
        lines = ([title] if title else []) + [head, "-" * len(head)]
        rows = self.per_clip + [dict(v, clip=f"ALL {k}", subset=f"{v['clips']} clips") for k, v in self.subsets.items()]
        rows.append(dict(self.aggregate, clip="ALL (mean over clips)", subset=f"{len(self.per_clip)} clips"))
        for row in rows:
            lines.append(
                f"{row['clip'][:36]:<36} {str(row.get('subset', ''))[:14]:<14} {100 * row['success']:>7.1f}% {100 * row['survival']:>7.1f}% "
                f"{row['mpjpe_mm']:>8.1f} {row['mpkpe_mm']:>8.1f} {row['vel_mm_per_frame']:>7.2f} {row['acc_mm_per_frame2']:>7.2f} "
                f"{row['heading_deg']:>7.1f}"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"meta": self.meta, "aggregate": self.aggregate, "subsets": self.subsets, "per_clip": self.per_clip, "episodes": self.episodes}


@torch.no_grad()
def _roll_batch(policy, library: MotionLibrary, segs: list[Segment], env_config, tcfg, device, seed, progress, probe=None) -> list[dict]:
    """Roll one batch of segments (one env each) and return per-episode metric sums and counts;
    ``probe``: a :class:`~rgmt.evaluation.probe.RolloutProbe`."""
    n = len(segs)
    env = make_env(library, n, env_config, tcfg, device=device, seed=seed)
    base = env.base_env
    dev = base.device
    # every draw a segment makes comes from its own stream (clip, start, length, seed), and the
    # policy sees batches of at least 16 rows: a segment scores the same in any batch
    use_streams(env, KeyedStreams(keys_of(segs, library, seed, device=dev)))
    policy = RowInvariantPolicy(policy)
    clip = torch.tensor([s.clip for s in segs], device=dev)
    start = torch.tensor([s.start for s in segs], device=dev)
    steps = torch.tensor([s.steps for s in segs], device=dev)
    model_bodies = torch.tensor([g1.BODY_NAMES.index(b) for b in library.body_names], device=dev)
    kp = library.body_index(g1.KEYPOINT_BODIES).to(dev)
    root = int(library.body_index([g1.ROOT_BODY])[0])
    alive = torch.ones(n, dtype=torch.bool, device=dev)
    success = torch.ones(n, dtype=torch.bool, device=dev)

    root_model = int(model_bodies[root])

    def positions():
        """Robot and reference body positions, then robot and reference root quaternions."""
        state = base.sim.state
        ref = library.get(base.clip, base.frame, keys=("body_pos_w", "body_quat_w"))
        return (state.body_pos_w[:, model_bodies], ref["body_pos_w"].to(dev),
                state.body_quat_w[:, root_model], ref["body_quat_w"][:, root].to(dev))

    td = env.reset(reset_clip=clip, reset_frame=start)
    errors = metrics.SegmentErrors(*positions()[:2], kp, root)
    horizon = int(steps.max())
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=horizon, desc=f"evaluate seed {seed} ({n} envs)", leave=False)
    try:
        with set_interaction_type(InteractionType.DETERMINISTIC):
            for t in range(horizon):
                if not bool(((alive | (probe is not None and probe.keep_fallen)) & (t < steps)).any()):
                    break
                if probe is not None:
                    kick = probe.kick(t, base.sim.state.body_quat_w[:, root_model].to("cpu", torch.float64))
                    if kick is not None:
                        dqvel = torch.zeros_like(base.sim.state.qvel)
                        dqvel[:, :6] = kick.to(dqvel)
                        base.sim.push((kick != 0).any(-1).to(dev), dqvel)
                td = env.step(policy(td))
                fell = td["next", "info", "fell"].reshape(-1)
                in_seg = t < steps
                success &= ~(fell & alive & in_seg)
                alive &= ~fell
                valid = alive & in_seg
                bp, rp, bq, rq = positions()
                errors.add(bp, rp, valid, bq, rq)
                if probe is not None:
                    probe.observe(t, *(x.to("cpu", torch.float64) for x in (bp, rp, bq)))
                    held = probe.hold(t)
                    if held is not None:
                        base.hold_reference(held)
                    down = probe.recover(t) if hasattr(probe, "recover") else None
                    if down is not None:
                        base.begin_recovery(down.to(dev))  # a get-up reference where the env has one
                td = step_mdp(td)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        env.close()
    return errors.rows(segs, seed, success)


def _clip_seed_metrics(rows: list[dict]) -> dict:
    """Success over a clip's segments and frame-weighted errors (one clip, one seed)."""
    m = {"success": float(np.mean([r["success"] for r in rows])),
         "survival": float(np.mean([r["frames"] / max(1, r["steps"]) for r in rows]))}
    for k in _ERRORS:
        count = sum(r[k + "_count"] for r in rows)
        m[k] = sum(r[k + "_sum"] for r in rows) / count if count else float("nan")
    return m


def _mean_std(values: list[dict], keys=METRICS) -> dict:
    out = {}
    for k in keys:
        x = np.array([v[k] for v in values], dtype=float)
        out[k] = float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")
        out[k + "_std"] = float(np.nanstd(x)) if len(x) > 1 and np.isfinite(x).any() else 0.0
    return out


def resolve_config(config: EvaluationConfig | None, overrides: dict, library: MotionLibrary,
                   subsets: list[str] | None) -> EvaluationConfig:
    """A copy of ``config`` (default :class:`EvaluationConfig`) with ``overrides`` applied, checked
    against the library (shared by the evaluators of rgmt policies and of peers)."""
    cfg = copy.deepcopy(config) if config is not None else EvaluationConfig()
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise TypeError(f"unknown evaluation option {k!r}")
        setattr(cfg, k, v)
    if subsets is not None and len(subsets) != library.num_clips:
        raise ValueError(f"{len(subsets)} subset names for {library.num_clips} clips")
    return cfg


def protocol_configs(cfg: EvaluationConfig, env_config: G1TrackingEnvConfig,
                     transforms_config: TransformsConfig) -> tuple[G1TrackingEnvConfig, TransformsConfig]:
    """The env and transforms configs an evaluation under ``cfg`` (its perturbation's knobs
    already applied) runs a policy trained with ``env_config`` / ``transforms_config`` in."""
    tcfg = nominal_transforms_config(transforms_config, cfg.observation_delay_steps, cfg.sensor_offset_level)
    if cfg.observation_noise_level is not None:
        tcfg.observation_noise.level = float(cfg.observation_noise_level)
    if cfg.command_noise_level is not None:
        tcfg.command_noise.level = float(cfg.command_noise_level)
    tcfg.seed = None  # make_env seeds the noise from each seed
    env_cfg = evaluation_env_config(env_config)
    if cfg.perturbation is not None:
        env_cfg = cfg.perturbation.apply_env(env_cfg)
    if cfg.noisy_pd_anchor:
        tcfg.noisy_command_key = tcfg.noisy_command_key or "noisy_command"
        env_cfg.pd_anchor_key = tcfg.noisy_command_key
    return env_cfg, tcfg


def evaluate(
    policy,
    library: MotionLibrary,
    env_config: G1TrackingEnvConfig,
    transforms_config: TransformsConfig,
    config: EvaluationConfig | None = None,
    device: str = "cpu",
    subsets: list[str] | None = None,
    **overrides,
) -> EvaluationResult:
    """Roll ``policy`` (a TensorDict callable) over every clip of ``library``; see the module docstring.

    ``subsets`` names a subset per clip (see :mod:`rgmt.evaluation.subsets`); ``overrides`` set
    fields of ``config`` (e.g. ``seeds=(0, 1, 2)``, ``segment_s=5.0``).
    """
    cfg = resolve_config(config, overrides, library, subsets)
    if cfg.perturbation is not None:
        cfg = cfg.perturbation.apply_evaluation(cfg)
    env_cfg, tcfg = protocol_configs(cfg, env_config, transforms_config)
    chosen = chosen_clips(library, cfg)
    segs = plan_segments(library, cfg.segment_s, cfg.max_segments_per_clip, chosen)
    episodes: list[dict] = []
    for seed in cfg.seeds:
        for i in range(0, len(segs), cfg.max_envs):
            episodes += _roll_batch(policy, library, segs[i : i + cfg.max_envs], env_cfg, tcfg, device, int(seed), cfg.progress)
    result = summarise(episodes, library, chosen, cfg.seeds, subsets)
    result.meta = {"segment_s": cfg.segment_s, "seeds": list(cfg.seeds), "observation_noise_level": tcfg.observation_noise.level,
                   "command_noise_level": tcfg.command_noise.level,
                   "noisy_pd_anchor": cfg.noisy_pd_anchor, "sensor_offset_level": cfg.sensor_offset_level,
                   "observation_delay_steps": cfg.observation_delay_steps,
                   "fps": library.fps, "segments": len(segs)}
    if cfg.perturbation is not None:
        pert = cfg.perturbation
        result.meta["perturbation"] = {"family": pert.family, "level": pert.level, "describe": pert.describe}
    return result


def chosen_clips(library: MotionLibrary, cfg: EvaluationConfig) -> tuple[int, ...]:
    """Indices of the clips ``cfg.clips`` names (all clips for ``()``); unknown names are an error."""
    names = library.clip_names
    unknown = [c for c in cfg.clips if c not in names]
    if unknown:
        raise KeyError(f"no clips named {unknown} in the library (have {list(names)})")
    return tuple(names.index(c) for c in cfg.clips) if cfg.clips else tuple(range(library.num_clips))


def summarise(episodes: list[dict], library: MotionLibrary, chosen: tuple[int, ...], seeds, subsets: list[str] | None = None) -> EvaluationResult:
    """Per-clip, per-subset and overall metrics from episode rows (any simulator's, same fields
    as :func:`_roll_batch` writes), aggregated as the module docstring says."""
    names = library.clip_names
    seeds = tuple(seeds)
    subset_of = list(subsets) if subsets is not None else ["all"] * library.num_clips
    for e in episodes:
        e["clip"], e["subset"] = names[e["clip_index"]], subset_of[e["clip_index"]]

    result = EvaluationResult(episodes=episodes)
    per_clip_seed: dict[tuple[int, int], dict] = {}
    for c in chosen:
        for seed in seeds:
            per_clip_seed[c, seed] = _clip_seed_metrics([e for e in episodes if e["clip_index"] == c and e["seed"] == seed])
        rows = [e for e in episodes if e["clip_index"] == c]
        entry = {"clip": names[c], "subset": subset_of[c], "source": library.clips[c].source_path,
                 "segments": len(rows) // len(seeds), "seeds": len(seeds), "frames": sum(e["frames"] for e in rows)}
        entry.update(_mean_std([per_clip_seed[c, s] for s in seeds]))
        entry.update(episode_intervals(rows, errors=()))  # n and Wilson intervals (no bootstrap per clip)
        result.per_clip.append(entry)

    def group(clips: list[int]) -> dict:
        per_seed = [{k: float(np.nanmean([per_clip_seed[c, s][k] for c in clips])) for k in METRICS} for s in seeds]
        # n = segments x seeds and 95 % intervals on the pooled episodes (rgmt.evaluation.intervals)
        return {"clips": len(clips), **_mean_std(per_seed), **episode_intervals([e for e in episodes if e["clip_index"] in clips])}

    result.aggregate = group(list(chosen))
    present = [subset_of[c] for c in chosen]
    if len(set(present)) > 1:
        for name in dict.fromkeys(present):
            result.subsets[name] = group([c for c in chosen if subset_of[c] == name])
    return result
