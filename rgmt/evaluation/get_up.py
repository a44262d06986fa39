"""Getting up from the fall-recovery curriculum's fallen starts: the skill Table (c) ablates.

The topple test (:mod:`rgmt.evaluation.topple`) asks whether a policy gets up after a push fells
it mid-walk. This asks the narrower question the curriculum trains: started from one of its
randomised fallen states (:class:`~rgmt.envs.config.FallRecoveryConfig`: a random tilt and joint
pose dropped onto the floor and settled), with **no assist force**, does the policy bring itself
back inside the tracking envelope within the recovery window? The reference holds its frame
while the robot is down, as in training, and "up" is training's own criterion: none of the
termination conditions fires (anchor height and orientation, end-effector heights, at the
policy's training thresholds). A policy trained without the curriculum
(``recipes/ablate_no_fall_recovery.py``) meets these starts for the first time here.

Starts are the protocol's segment starts (:func:`~rgmt.evaluation.rollout.plan_segments`), one
fallen state per start and seed; the seed draws the pose. Some drops land close enough to
upright to count as up at once: the zero-residual policy's share is that floor.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.envs.utils import step_mdp

from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.envs.streams import KeyedStreams
from rgmt.evaluation.intervals import wilson
from rgmt.evaluation.policies import RowInvariantPolicy
from rgmt.evaluation.rollout import EvaluationConfig, Segment, keys_of, plan_segments, protocol_configs
from rgmt.motion.library import MotionLibrary
from rgmt.training.environment import make_env, use_streams

__all__ = ["GetUpConfig", "get_up_env_config", "get_up_policy", "summarise_get_up"]


@dataclass
class GetUpConfig:
    """The fallen-start test (module docstring)."""

    window_s: float = 3.0  # the curriculum's recovery window (FallRecoveryConfig.window_s)
    segment_s: float = 10.0  # starts: the protocol's segment starts
    seeds: tuple[int, ...] = (0,)
    max_segments_per_clip: int | None = None
    max_envs: int = 256


def get_up_env_config(env_config: G1TrackingEnvConfig, transforms_config, cfg: GetUpConfig):
    """The evaluation env of a policy trained with ``env_config``, every reset a fallen start, and
    the training's termination thresholds as the criterion for "up" (evaluation turns them off)."""
    env_cfg, tcfg = protocol_configs(EvaluationConfig(command_noise_level=0.0), env_config, transforms_config)
    env_cfg.termination = copy.deepcopy(env_config.termination)
    env_cfg.termination.episode_length_s = 1e9
    fr = env_cfg.fall_recovery
    fr.enabled, fr.probability, fr.window_s = True, 1.0, float(cfg.window_s)
    return env_cfg, tcfg


@torch.no_grad()
def _roll(policy, library: MotionLibrary, segs: list[Segment], env_cfg, tcfg, device: str, seed: int) -> list[dict]:
    n = len(segs)
    env = make_env(library, n, env_cfg, tcfg, device=device, seed=seed)
    base = env.base_env
    base.set_assist_scale(0.0)
    base.set_recovery_scale(1.0)
    dev = base.device
    # each start's fall (tilt, joints, drop) and noise from its own stream: the same in any batch
    use_streams(env, KeyedStreams(keys_of(segs, library, seed, device=dev)))
    policy = RowInvariantPolicy(policy)
    up_at = torch.full((n,), -1, dtype=torch.long, device=dev)  # control steps to get up; -1: not (yet)
    try:
        td = env.reset(reset_clip=torch.tensor([s.clip for s in segs], device=dev),
                       reset_frame=torch.tensor([s.start for s in segs], device=dev))
        # the env fails a start that is not up at the window's last step, so the window is the horizon
        with set_interaction_type(InteractionType.DETERMINISTIC):
            for t in range(base.recovery_window_steps):
                td = env.step(policy(td))
                up = td["next", "info", "recovery_success"].reshape(-1) & (up_at < 0)
                up_at = torch.where(up, torch.full_like(up_at, t + 1), up_at)
                if bool((up_at >= 0).all()):
                    break
                td = step_mdp(td)
    finally:
        env.close()
    dt = base.step_dt
    return [{"clip_index": s.clip, "start": s.start, "seed": int(seed), "got_up": bool(u >= 0),
             "time_to_get_up_s": float(u * dt) if u >= 0 else None} for s, u in zip(segs, up_at.tolist())]


def summarise_get_up(rows: list[dict], cfg: GetUpConfig) -> dict:
    """Share of fallen starts that got up within the window, and their mean and median time to get up."""
    times = [r["time_to_get_up_s"] for r in rows if r["got_up"]]
    return {"episodes": len(rows), "got_up": len(times) / len(rows) if rows else float("nan"),
            "got_up_ci95": list(wilson(len(times) / len(rows), len(rows))) if rows else [float("nan")] * 2,
            "time_to_get_up_s": float(np.mean(times)) if times else float("nan"),
            "median_time_to_get_up_s": float(np.median(times)) if times else float("nan"),
            "window_s": cfg.window_s, "seeds": list(cfg.seeds)}


def get_up_policy(policy, library: MotionLibrary, env_config: G1TrackingEnvConfig, transforms_config,
                  cfg: GetUpConfig | None = None, device: str = "cpu") -> dict:
    """The fallen-start test of an rgmt policy (a TensorDict callable) in rgmt's env: the
    summary of :func:`summarise_get_up` and ``episodes_detail``, a row per start and seed."""
    cfg = cfg or GetUpConfig()
    if not cfg.window_s > 0:
        raise ValueError(f"window_s must be positive, got {cfg.window_s}")
    env_cfg, tcfg = get_up_env_config(env_config, transforms_config, cfg)
    segs = plan_segments(library, cfg.segment_s, cfg.max_segments_per_clip)
    rows = []
    for seed in cfg.seeds:
        for i in range(0, len(segs), cfg.max_envs):
            rows += _roll(policy, library, segs[i : i + cfg.max_envs], env_cfg, tcfg, device, int(seed))
    return {**summarise_get_up(rows, cfg), "episodes_detail": rows}
