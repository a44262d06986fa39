"""Configuration of the tracking env: every number the env uses is a field here.

Defaults follow BeyondMimic (Liao et al. 2025, as configured in mjlab's tracking task) and the
RGMT paper; the source of each group is noted. All are plain dataclasses so a recipe can
override any field from the command line and save the resolved config with a checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rgmt.robot import g1


@dataclass
class RewardConfig:
    """BeyondMimic's dense tracking reward: weight and sigma of each term (exp(-err / sigma^2))."""

    anchor_pos_weight: float = 0.5
    anchor_pos_sigma: float = 0.3
    anchor_ori_weight: float = 0.5
    anchor_ori_sigma: float = 0.4
    body_pos_weight: float = 1.0
    body_pos_sigma: float = 0.3
    body_ori_weight: float = 1.0
    body_ori_sigma: float = 0.4
    body_lin_vel_weight: float = 1.0
    body_lin_vel_sigma: float = 1.0
    body_ang_vel_weight: float = 1.0
    body_ang_vel_sigma: float = 3.14
    action_rate_weight: float = -0.1
    joint_limit_weight: float = -10.0
    soft_joint_limit_factor: float = 0.9  # penalise beyond 90 % of the joint range (Isaac Lab default)
    undesired_contact_weight: float = -0.1
    undesired_contact_threshold: float = 1.0  # N
    # Shaping inside the fall-recovery window only (rgmt's; 0 = the paper's reward): the anchor's
    # height as a share of the reference's and its uprightness, each in [0, 1] and linear, so a
    # fallen robot is paid for every centimetre up (rewards.recovery_height / recovery_upright)
    recovery_height_weight: float = 0.0
    recovery_upright_weight: float = 0.0
    # Isaac Lab / mjlab multiply every term by the control dt; the PPO defaults assume that scale.
    scale_by_dt: bool = True


@dataclass
class TerminationConfig:
    """BeyondMimic's instability terminations (thresholds) and the episode time limit."""

    anchor_height_threshold: float = 0.25  # |z_ref - z| of the anchor (m)
    orientation_threshold: float = 0.8  # |g_z(ref) - g_z(robot)| in the anchor frame
    end_effector_height_threshold: float = 0.25  # |z_ref - z| of any end effector (m)
    episode_length_s: float = 10.0  # truncation (also truncated at the end of a clip)
    fall_height_threshold: float = 0.2  # the paper's evaluation fall criterion (m, root height)


@dataclass
class ResetConfig:
    """Reference state initialisation noise (BeyondMimic's ranges) and motion sampling."""

    pos_xy: float = 0.05  # m, uniform ±
    pos_z: float = 0.01
    rot_roll_pitch: float = 0.1  # rad
    rot_yaw: float = 0.2
    lin_vel_xy: float = 0.5  # m/s
    lin_vel_z: float = 0.2
    ang_vel_roll_pitch: float = 0.52  # rad/s
    ang_vel_yaw: float = 0.78
    joint_pos: float = 0.1  # rad
    # Adaptive sampling of failure-prone segments (BeyondMimic): per-bin failure statistics.
    adaptive_sampling: bool = False
    adaptive_bin_s: float = 1.0
    adaptive_uniform_ratio: float = 0.1  # share of starts drawn uniformly over time
    # EMA rate of the per-bin failure statistics. Attribution "start": they remember about
    # 1/alpha episodes per bin, so on a corpus with few envs per bin 0.001 keeps the early
    # policy's rates all run (see the `start/*` training logs). "failure": 1/alpha control steps
    # of the whole batch (BeyondMimic's 0.001 with 4,096 envs).
    adaptive_alpha: float = 0.001
    # Where a failure counts: "start", the bin its episode started in (a rate per episode; rgmt's
    # default, as the cpu preset was measured); "failure", the bin it failed in (BeyondMimic;
    # then alpha is per control step); "hazard", failures there per step spent there (rgmt's
    # variant, free of the counts' rich-get-richer loop). See rgmt/envs/sampling.py.
    adaptive_attribution: str = "start"
    adaptive_kernel: int = 3  # failures also raise the preceding bins (exponential kernel)
    adaptive_kernel_decay: float = 0.8


@dataclass
class FallRecoveryConfig:
    """The RGMT paper's fall-recovery curriculum."""

    enabled: bool = True
    probability: float = 0.15  # share of resets that start in a recovery state
    window_s: float = 3.0  # instability terminations suppressed for this long
    assist_force_max: float = 200.0  # N, upward force on the torso ~ U[0, max] x anneal
    assist_body: str = g1.ANCHOR_BODY
    # The randomised unstable start is dropped with its lowest body origin this high above the
    # floor (m); body origins sit inside geoms up to ~6 cm thick, so the minimum keeps it clear.
    drop_clearance_min: float = 0.08
    drop_clearance_max: float = 0.25
    max_tilt: float = 3.14159  # rad, roll/pitch of the start drawn in ±max_tilt
    joint_noise: float = 0.5  # rad around the reference pose
    settle_steps: int = 60  # physics steps (0.3 s): a 0.25 m drop lands after ~0.23 s
    # rgmt's (issue 52): a fallen start tracks a recorded get-up (rgmt.envs.get_up_reference)
    # instead of holding the user's standing frame; "up" is still judged against the user's motion
    get_up_reference: bool = False
    # the get-up clips: "" = the library's own clips whose names contain get_up_clip_pattern; else
    # motion files or a motion set (comma-separated), appended to the library unless already in it
    get_up_motions: str = ""
    get_up_clip_pattern: str = "fallAndGetUp"  # LAFAN1's fall-and-get-up clips
    get_up_nearest: int = 4  # a fallen robot plays one of the segments of the 4 closest postures


@dataclass
class DomainRandomizationConfig:
    """Startup and interval randomisation (BeyondMimic's ranges where it has them)."""

    enabled: bool = False
    foot_friction: tuple[float, float] = (0.3, 1.6)  # BeyondMimic static friction range
    torso_com_offset: tuple[float, float, float] = (0.025, 0.05, 0.05)  # m, uniform ± (BeyondMimic)
    mass_scale: tuple[float, float] = (0.9, 1.1)  # rgmt's choice: per-body mass scale
    kp_scale: tuple[float, float] = (0.9, 1.1)  # rgmt's choice
    kd_scale: tuple[float, float] = (0.9, 1.1)
    torso_added_mass: tuple[float, float] = (0.0, 0.0)  # kg, uniform: a payload at the torso's COM (rgmt's)
    effort_scale: tuple[float, float] = (1.0, 1.0)  # the motors' torque limits x this (rgmt's)
    # each joint's armature (reflected rotor inertia) x this, drawn per world and joint (rgmt's):
    # benchmarks/model_gap.py found the armature to be what a policy trained on rgmt's model fails
    # on in TWIST2's model; (0, 1.5) spans no rotor inertia to half again rgmt's values
    armature_scale: tuple[float, float] = (1.0, 1.0)
    push_interval_s: tuple[float, float] = (1.0, 3.0)  # BeyondMimic
    push_lin_vel: tuple[float, float, float] = (0.5, 0.5, 0.2)  # m/s, uniform ±
    push_ang_vel: tuple[float, float, float] = (0.52, 0.52, 0.78)  # rad/s, uniform ±


@dataclass
class WarpSimConfig:
    """The MuJoCo Warp backend (``sim="warp"``, :mod:`rgmt.envs.sim.warp`): buffers and recovery starts."""

    # Contact / constraint buffers per world. A fallen G1 made at most 23 contacts and 77 constraint
    # rows in C MuJoCo (64 worlds x 60 steps of random recovery starts); 4 rows per pyramidal
    # contact + 29 joint limits fit 72 contacts in 320 rows. An overflow is reported, never silent.
    nconmax: int = 64
    njmax: int = 320
    graph: bool = True  # replay each control step's physics as one graph (CUDA graph; Warp's CPU graph on cpu)
    overflow_check_interval: int = 50  # control steps between host reads of the overflow flags (CUDA)
    # "bank": recovery starts drawn from a side batch of settled fallen poses, refilled with the
    # env's requests (no full-batch steps per reset); "exact": settle the requested poses themselves
    recovery: str = "bank"
    # side-batch worlds; 0 = num_envs / 8 within [8, 512]. A slot settles in settle_steps / decimation
    # control steps, so the bank serves size * decimation / settle_steps starts per step (34 at 512)
    recovery_bank_size: int = 0


@dataclass
class G1TrackingEnvConfig:
    """Everything :class:`~rgmt.envs.G1TrackingEnv` is built from: simulator, action, reward,
    terminations, resets, fall recovery and domain randomisation (each a flag ``--env.FIELD``)."""

    decimation: int = g1.DECIMATION  # physics steps per control step (never "frame_skip")
    # simulator backend (rgmt.envs.sim.SIM_BACKENDS): "mujoco" steps all worlds in MuJoCo's C thread
    # pool (mujoco.batch); "mujoco_threads" is the reference (mj_step per world from Python threads)
    sim: str = "mujoco"
    warp: WarpSimConfig = field(default_factory=WarpSimConfig)  # options of sim="warp"
    num_threads: int = 0  # simulator threads; 0 = all cores
    # torch intra-op threads inside step/reset on CPU (0 = leave torch's setting). The env's tensors
    # are small; on 2 loaded cores, OpenMP sync made a 256-row gather 15 ms instead of 0.02 ms.
    torch_threads: int = 1
    # Residual action: q_target = q_ref + action_scale * clip(a, ±action_clip).
    # action_scale "beyondmimic" = 0.25 * effort / kp per joint; a float applies to all joints
    # (1.0 recovers the paper's q_tar = q_ref + a).
    action_scale: str | float = "beyondmimic"
    action_clip: float = 10.0
    # Where the PD anchor q_ref comes from: None = the clean library reference; a key (e.g.
    # "noisy_command", written by CommandNoise(current_key=...)) = the joint part of that command
    # frame in the step input, so that a corrupted reference also corrupts the setpoint, as it
    # does on a robot fed by a noisy source (evaluation under command noise).
    pd_anchor_key: str | None = None
    # Action latency: the PD target computed at a control step reaches the motors this many control
    # steps later (0 / 1 / 2 = 0 / 20 / 40 ms at 50 Hz), drawn per env at each reset in [lo, hi]. The
    # whole target is late, reference included, as a command delayed on its way to the robot's motor
    # drivers would be; the policy still sees its own last action. (0, 0): none.
    action_delay_steps: tuple[int, int] = (0, 0)
    # Sensor-to-torque latency at physics-step granularity (5 ms a step at 200 Hz): the PD target
    # computed at a control step reaches the motors this many physics steps into the step (the
    # previous target drives the steps before), drawn per env at each reset in [lo, hi] with
    # hi <= decimation (a whole control step: use action_delay_steps beyond). The latency
    # curriculum phases it in as it does action_delay_steps. (0, 0): none.
    physics_delay_steps: tuple[int, int] = (0, 0)
    max_joint_velocity: float = 200.0  # rad/s or m/s: beyond this a world counts as unstable
    reward: RewardConfig = field(default_factory=RewardConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    reset: ResetConfig = field(default_factory=ResetConfig)
    fall_recovery: FallRecoveryConfig = field(default_factory=FallRecoveryConfig)
    domain_randomization: DomainRandomizationConfig = field(default_factory=DomainRandomizationConfig)
