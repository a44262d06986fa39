"""Deterministic evaluation rollouts: every clip from its first frame, metrics per clip.

A world that falls (the paper's criterion: root height off the reference by more than 0.2 m) is
a failed rollout; its error metrics are averaged over the frames before the fall. Clips longer
than ``max_steps`` control steps are evaluated on their first ``max_steps`` frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.envs.utils import step_mdp

from rgmt.evaluation import metrics
from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1
from rgmt.training.environment import evaluation_env_config, make_env
from rgmt.transforms import TransformsConfig

METRICS = ("success", "mpjpe_mm", "mpkpe_mm", "vel_mm_per_frame", "acc_mm_per_frame2")


class ZeroResidualPolicy:
    """a = 0: the PD controller tracks the reference joints on its own."""

    def __call__(self, td: TensorDict) -> TensorDict:
        return td.set("action", torch.zeros(td.batch_size + (g1.NUM_JOINTS,), device=td.device))


@dataclass
class EvaluationResult:
    per_clip: list[dict] = field(default_factory=list)
    aggregate: dict = field(default_factory=dict)

    def table(self, title: str = "") -> str:
        head = f"{'clip':<36} {'success':>8} {'MPJPE':>8} {'MPKPE':>8} {'E_vel':>7} {'E_acc':>7}"
        lines = ([title] if title else []) + [head, "-" * len(head)]
        for row in self.per_clip + [dict(self.aggregate, clip="ALL (mean over clips)")]:
            lines.append(
                f"{row['clip'][:36]:<36} {100 * row['success']:>7.1f}% {row['mpjpe_mm']:>8.1f} {row['mpkpe_mm']:>8.1f} "
                f"{row['vel_mm_per_frame']:>7.2f} {row['acc_mm_per_frame2']:>7.2f}"
            )
        return "\n".join(lines)


@torch.no_grad()
def evaluate(
    policy,
    library: MotionLibrary,
    env_config: G1TrackingEnvConfig,
    transforms_config: TransformsConfig,
    episodes_per_clip: int = 1,
    max_steps: int | None = 500,
    device: str = "cpu",
    seed: int = 0,
) -> EvaluationResult:
    """Roll ``policy`` (a TensorDict callable, e.g. a ProbabilisticActor) deterministically."""
    n_clips = library.num_clips
    n = n_clips * episodes_per_clip
    env = make_env(library, n, evaluation_env_config(env_config), transforms_config, device=device, seed=seed)
    base = env.base_env
    clip = torch.arange(n_clips, device=base.device).repeat_interleave(episodes_per_clip)
    length = library.clip_length[clip]
    horizon = int(length.max()) - 1
    if max_steps is not None:
        horizon = min(horizon, int(max_steps))
    td = env.reset(TensorDict({"reset_clip": clip, "reset_frame": torch.zeros_like(clip)}, batch_size=[n], device=base.device))
    # compare the bodies the library keeps (all 30 by default), in the library's body order
    model_bodies = torch.tensor([g1.BODY_NAMES.index(b) for b in library.body_names], device=base.device)
    kp = library.body_index(g1.KEYPOINT_BODIES)
    root = int(library.body_index([g1.ROOT_BODY])[0])
    robot_pos, ref_pos, valid = [], [], []
    alive = torch.ones(n, dtype=torch.bool, device=base.device)
    success = torch.ones(n, dtype=torch.bool, device=base.device)
    with set_interaction_type(InteractionType.DETERMINISTIC):
        for t in range(horizon):
            in_clip = t < length - 1
            if not bool((alive & in_clip).any()):
                break
            td = env.step(policy(td))
            nxt = td["next"]
            fell = nxt["info", "fell"].reshape(-1)
            success &= ~(fell & alive & in_clip)
            alive &= ~fell
            valid.append(alive & in_clip)
            robot_pos.append(base.sim.state.body_pos_w[:, model_bodies])
            ref_pos.append(library.get(base.clip, base.frame, keys=("body_pos_w",))["body_pos_w"])
            td = step_mdp(td)
    env.close()
    bp, rp, mask = torch.stack(robot_pos), torch.stack(ref_pos), torch.stack(valid)
    values = {
        "success": success.float(),
        "mpjpe_mm": metrics.mpjpe(bp, rp, root=root, mask=mask),
        "mpkpe_mm": metrics.mpkpe(bp[..., kp, :], rp[..., kp, :], mask=mask),
        "vel_mm_per_frame": metrics.velocity_error(bp[..., kp, :], rp[..., kp, :], mask=mask),
        "acc_mm_per_frame2": metrics.acceleration_error(bp[..., kp, :], rp[..., kp, :], mask=mask),
    }
    result = EvaluationResult()
    for c in range(n_clips):
        rows = clip == c
        entry = {"clip": library.clips[c].name, "episodes": episodes_per_clip, "frames": int(mask[:, rows].sum())}
        for k, v in values.items():
            entry[k] = float(v[rows].mean())
            entry[k + "_std"] = float(v[rows].std()) if episodes_per_clip > 1 else 0.0
        result.per_clip.append(entry)
    result.aggregate = {k: float(np.mean([r[k] for r in result.per_clip])) for k in METRICS}
    return result
