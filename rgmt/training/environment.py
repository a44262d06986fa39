"""The env a recipe trains or evaluates on: G1TrackingEnv + StepCounter + the paper's transforms."""

from __future__ import annotations

import copy

from torchrl.envs import Compose, StepCounter, TransformedEnv

from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
from rgmt.motion.library import MotionLibrary
from rgmt.transforms import TransformsConfig, key_transforms, make_paper_transforms


def make_env(
    library: MotionLibrary,
    num_envs: int,
    env_config: G1TrackingEnvConfig,
    transforms_config: TransformsConfig,
    device: str = "cpu",
    seed: int = 0,
) -> TransformedEnv:
    base = G1TrackingEnv(library, num_envs=num_envs, device=device, config=env_config, seed=seed)
    tcfg = copy.deepcopy(transforms_config)
    if tcfg.seed is None:
        tcfg.seed = seed
    stack = make_paper_transforms(base, config=tcfg)
    return TransformedEnv(base, Compose(StepCounter(), *stack.transforms))


def use_streams(env: TransformedEnv, streams) -> TransformedEnv:
    """Every random draw of ``env`` (the base env's and each noise transform's) from per-row keyed
    streams (:class:`rgmt.envs.streams.KeyedStreams`, one row per env) from the next reset on;
    ``None`` goes back to the seeded generators. Evaluations key them by segment."""
    env.base_env.set_streams(streams)
    key_transforms(env.transform, streams.child("transforms") if streams is not None else None)
    return env


def nominal_transforms_config(transforms_config: TransformsConfig, observation_delay_steps: int = 0,
                              sensor_offset_level: float = 0.0) -> TransformsConfig:
    """A copy without the perturbations a policy may have been trained with (observation latency,
    per-episode sensor offsets), or with exactly the ones asked for: what evaluation, playback and
    videos run (:mod:`rgmt.evaluation.perturbations`). Noise levels stay the training's."""
    cfg = copy.deepcopy(transforms_config)
    cfg.observation_delay_steps = (int(observation_delay_steps),) * 2
    cfg.observation_noise.offset_level = float(sensor_offset_level)
    return cfg


def evaluation_env_config(env_config: G1TrackingEnvConfig) -> G1TrackingEnvConfig:
    """Deterministic tracking from the clip start: no start noise, pushes, randomisation or latency, and no
    early terminations (falls are measured with the paper's criterion instead); fall recovery may
    still act on the policy's side, but no env starts fallen."""
    cfg = copy.deepcopy(env_config)
    r = cfg.reset
    r.pos_xy = r.pos_z = r.rot_roll_pitch = r.rot_yaw = 0.0
    r.lin_vel_xy = r.lin_vel_z = r.ang_vel_roll_pitch = r.ang_vel_yaw = r.joint_pos = 0.0
    r.adaptive_sampling = False
    cfg.fall_recovery.enabled = False
    cfg.domain_randomization.enabled = False
    cfg.action_delay_steps = (0, 0)  # latency is randomisation too: a perturbation of its own (not the nominal protocol)
    cfg.physics_delay_steps = (0, 0)
    t = cfg.termination
    t.anchor_height_threshold = t.orientation_threshold = t.end_effector_height_threshold = float("inf")
    t.episode_length_s = 1e9
    return cfg


def policy_env(policy, library: MotionLibrary, num_envs: int = 1, device: str = "cpu", seed: int = 0,
               nominal: bool = True) -> TransformedEnv:
    """The env and transforms that make a loaded policy's inputs (:func:`rgmt.load_policy`), from
    the config the policy was trained with: ``nominal`` (default) is the evaluation protocol (no
    start noise, randomisation, latency or terminations; observation noise as trained), else the
    training env itself. ``policy(td)`` then acts on what ``env.reset()`` / ``env.step`` return."""
    from rgmt.training.config import TrainConfig

    cfg = TrainConfig.from_dict(policy.config)
    env_cfg, tcfg = cfg.env, copy.deepcopy(cfg.transforms)
    tcfg.root_only = False  # the usual TorchRL layout: every output at the root and in "next"
    if nominal:
        env_cfg, tcfg = evaluation_env_config(env_cfg), nominal_transforms_config(tcfg)
    return make_env(library, num_envs, env_cfg, tcfg, device=device, seed=seed)
