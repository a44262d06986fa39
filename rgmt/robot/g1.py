"""The Unitree G1 (29 DoF, rev 1.0) as rgmt sees it: names, gains, limits and the MuJoCo model.

Everything downstream (motion pipeline, env, export metadata) reads robot facts from here, so a
user who swaps in their own MJCF only has to pass :func:`load_model` a file that matches these names.

Sources of the numbers (facts, not code):
- joint order, ranges, body tree, inertias: Unitree's ``g1_29dof_rev_1_0.xml`` (unitree_ros, BSD-3)
  and mjlab's primitive-collision G1 (Apache-2.0), which agree on kinematics and masses;
- motor effort limits and reflected rotor inertias (armature): Unitree motor specs as published by
  BeyondMimic / mjlab (``g1_constants.py``);
- gains: kp = armature * w^2, kd = 2 * zeta * armature * w with w = 2*pi*10 Hz, zeta = 2.0
  (BeyondMimic's critically-over-damped 10 Hz joint model);
- action scale: 0.25 * effort / kp (BeyondMimic).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

__all__ = [
    "JOINT_NAMES",
    "NUM_JOINTS",
    "BODY_NAMES",
    "KEYPOINT_BODIES",
    "ANCHOR_BODY",
    "ROOT_BODY",
    "END_EFFECTOR_BODIES",
    "FOOT_BODIES",
    "CONTACT_ALLOWED_BODIES",
    "WRIST_JOINT_INDICES",
    "DOF23_JOINT_INDICES",
    "DEFAULT_ROOT_HEIGHT",
    "DEFAULT_JOINT_POS",
    "JOINT_RANGE",
    "ARMATURE",
    "EFFORT_LIMIT",
    "VELOCITY_LIMIT",
    "KP",
    "KD",
    "ACTION_SCALE",
    "NATURAL_FREQ_HZ",
    "DAMPING_RATIO",
    "FOOT_SOLE_OFFSET",
    "FOOT_SOLE_CORNERS",
    "PHYSICS_DT",
    "DECIMATION",
    "CONTROL_DT",
    "TOTAL_MASS",
    "default_model_path",
    "load_model",
    "ModelMismatchError",
]

# MuJoCo order == qpos[7:] == LAFAN1-G1 CSV column order.
JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)
NUM_JOINTS = len(JOINT_NAMES)

# Body order of the model (MuJoCo body ids 1..30; id 0 is the world). Same order as mjlab's G1,
# which is what BeyondMimic-style NPZ files store when they store no names.
BODY_NAMES: tuple[str, ...] = ("pelvis",) + tuple(
    n.replace("_joint", "_link") for n in JOINT_NAMES[:12]
) + ("waist_yaw_link", "waist_roll_link", "torso_link") + tuple(
    n.replace("_joint", "_link") for n in JOINT_NAMES[15:]
)

# The 14 tracked bodies of BeyondMimic (keypoints for rewards, privileged obs and metrics).
KEYPOINT_BODIES: tuple[str, ...] = (
    "pelvis",
    "left_hip_roll_link",
    "left_knee_link",
    "left_ankle_roll_link",
    "right_hip_roll_link",
    "right_knee_link",
    "right_ankle_roll_link",
    "torso_link",
    "left_shoulder_roll_link",
    "left_elbow_link",
    "left_wrist_yaw_link",
    "right_shoulder_roll_link",
    "right_elbow_link",
    "right_wrist_yaw_link",
)
ROOT_BODY = "pelvis"
ANCHOR_BODY = "torso_link"
END_EFFECTOR_BODIES: tuple[str, ...] = (
    "left_ankle_roll_link",
    "right_ankle_roll_link",
    "left_wrist_yaw_link",
    "right_wrist_yaw_link",
)
FOOT_BODIES: tuple[str, ...] = ("left_ankle_roll_link", "right_ankle_roll_link")
# BeyondMimic's undesired-contact penalty applies to every body except these.
CONTACT_ALLOWED_BODIES: tuple[str, ...] = END_EFFECTOR_BODIES

# 23-DoF datasets (GMT, PBHC, ASAP) drop the six wrist joints.
WRIST_JOINT_INDICES: tuple[int, ...] = (19, 20, 21, 26, 27, 28)
DOF23_JOINT_INDICES: tuple[int, ...] = tuple(i for i in range(NUM_JOINTS) if i not in WRIST_JOINT_INDICES)

# Sole of the foot below the ankle_roll origin (m) (shared/reference/g1 README).
FOOT_SOLE_OFFSET = 0.037
# Corners of the sole in the ankle_roll_link frame (m): the extent of the 7 foot capsules
# (x -0.054..0.132, y +-0.026, capsule axis z -0.025 minus radius 0.01). The lowest corner is the
# foot's lowest point for any foot orientation; used for floor checks of reference motions.
FOOT_SOLE_CORNERS = np.array(
    [[-0.054, -0.026, -0.035], [-0.054, 0.026, -0.035], [0.132, -0.026, -0.035], [0.132, 0.026, -0.035]]
)

# ---------------------------------------------------------------------------------------------
# Per-joint tables, in JOINT_NAMES order.
# ---------------------------------------------------------------------------------------------
_LEG = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")

# Reflected rotor inertia (kg m^2) by motor type; 5020x2 = two 5020 motors through the ankle/waist
# linkage, so armature (and hence kp, kd, effort) is doubled there.
_MOTOR_ARMATURE = {"7520_14": 0.010177520, "7520_22": 0.025101925, "5020": 0.003609725, "4010": 0.004250000}
_MOTOR_EFFORT = {"7520_14": 88.0, "7520_22": 139.0, "5020": 25.0, "4010": 5.0}
_MOTOR_VELOCITY = {"7520_14": 32.0, "7520_22": 20.0, "5020": 37.0, "4010": 22.0}

_LEG_MOTORS = ("7520_14", "7520_22", "7520_14", "7520_22", "5020x2", "5020x2")
_WAIST_MOTORS = ("7520_14", "5020x2", "5020x2")
_ARM_MOTORS = ("5020", "5020", "5020", "5020", "5020", "4010", "4010")
JOINT_MOTORS: tuple[str, ...] = _LEG_MOTORS * 2 + _WAIST_MOTORS + _ARM_MOTORS * 2


def _motor_value(table: dict[str, float], motor: str) -> float:
    if motor.endswith("x2"):
        return 2.0 * table[motor[:-2]]
    return table[motor]


def _motor_velocity(motor: str) -> float:
    return _MOTOR_VELOCITY[motor.removesuffix("x2")]


NATURAL_FREQ_HZ = 10.0
DAMPING_RATIO = 2.0
_OMEGA = 2.0 * math.pi * NATURAL_FREQ_HZ

ARMATURE = np.array([_motor_value(_MOTOR_ARMATURE, m) for m in JOINT_MOTORS])
EFFORT_LIMIT = np.array([_motor_value(_MOTOR_EFFORT, m) for m in JOINT_MOTORS])
VELOCITY_LIMIT = np.array([_motor_velocity(m) for m in JOINT_MOTORS])
KP = ARMATURE * _OMEGA**2
KD = 2.0 * DAMPING_RATIO * ARMATURE * _OMEGA
ACTION_SCALE = 0.25 * EFFORT_LIMIT / KP

JOINT_RANGE = np.array(
    [
        [-2.5307, 2.8798], [-0.5236, 2.9671], [-2.7576, 2.7576], [-0.087267, 2.8798],
        [-0.87267, 0.5236], [-0.2618, 0.2618],
        [-2.5307, 2.8798], [-2.9671, 0.5236], [-2.7576, 2.7576], [-0.087267, 2.8798],
        [-0.87267, 0.5236], [-0.2618, 0.2618],
        [-2.618, 2.618], [-0.52, 0.52], [-0.52, 0.52],
        [-3.0892, 2.6704], [-1.5882, 2.2515], [-2.618, 2.618], [-1.0472, 2.0944],
        [-1.97222, 1.97222], [-1.61443, 1.61443], [-1.61443, 1.61443],
        [-3.0892, 2.6704], [-2.2515, 1.5882], [-2.618, 2.618], [-1.0472, 2.0944],
        [-1.97222, 1.97222], [-1.61443, 1.61443], [-1.61443, 1.61443],
    ]
)

# Bent-knee standing keyframe (mjlab / BeyondMimic); pelvis z 0.76 m.
DEFAULT_ROOT_HEIGHT = 0.76
_DEFAULT_NONZERO = {
    **{f"{side}_{j}": v for side in ("left", "right")
       for j, v in (("hip_pitch_joint", -0.312), ("knee_joint", 0.669), ("ankle_pitch_joint", -0.363),
                    ("elbow_joint", 0.6), ("shoulder_pitch_joint", 0.2))},
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
}

DEFAULT_JOINT_POS = np.array([_DEFAULT_NONZERO.get(n, 0.0) for n in JOINT_NAMES])

PHYSICS_DT = 0.005
DECIMATION = 4
CONTROL_DT = PHYSICS_DT * DECIMATION
TOTAL_MASS = 33.341  # kg, both reference MJCFs


# ---------------------------------------------------------------------------------------------
# Model loading and validation
# ---------------------------------------------------------------------------------------------
class ModelMismatchError(ValueError):
    """A user-supplied MJCF does not describe the 29-DoF G1 that rgmt's tables assume."""


def default_model_path() -> Path:
    """Path of rgmt's own G1 scene (robot + floor)."""
    return Path(str(resources.files("rgmt.robot") / "assets" / "scene_g1.xml"))


def load_model(xml_path: str | Path | None = None) -> mujoco.MjModel:
    """Load rgmt's G1 scene, or validate and load a user MJCF (e.g. one with meshes).

    A user model must have a free joint first followed by the 29 hinge joints of
    :data:`JOINT_NAMES` in that order, and one actuator per joint in the same order; otherwise a
    :class:`ModelMismatchError` lists every difference found.
    """
    path = Path(xml_path) if xml_path is not None else default_model_path()
    if not path.exists():
        raise FileNotFoundError(f"G1 model file not found: {path}")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:  # mujoco raises ValueError on XML / compile errors
        raise ModelMismatchError(f"{path}: MuJoCo could not compile the model: {err}") from err
    validate_model(model, source=str(path))
    return model


def validate_model(model: mujoco.MjModel, source: str = "<model>") -> None:
    problems: list[str] = []
    if model.njnt < 1 or model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
        problems.append("the first joint must be a free joint (floating base)")
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    hinge = names[1:] if names and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE else names
    if tuple(hinge) != JOINT_NAMES:
        missing = [n for n in JOINT_NAMES if n not in hinge]
        extra = [n for n in hinge if n not in JOINT_NAMES]
        if missing:
            problems.append(f"missing joints: {missing}")
        if extra:
            problems.append(f"unexpected joints: {extra}")
        if not missing and not extra:
            wrong = [f"#{i}: expected {e}, got {g}" for i, (e, g) in enumerate(zip(JOINT_NAMES, hinge)) if e != g]
            problems.append("joint order differs: " + "; ".join(wrong))
    if model.nq != 7 + NUM_JOINTS or model.nv != 6 + NUM_JOINTS:
        problems.append(f"expected nq=36, nv=35, got nq={model.nq}, nv={model.nv}")
    if model.nu != NUM_JOINTS:
        problems.append(f"expected {NUM_JOINTS} actuators, got {model.nu}")
    else:
        targets = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[a, 0]))
            for a in range(model.nu)
        ]
        wrong = [f"actuator #{a} drives {t}, expected {e}" for a, (t, e) in enumerate(zip(targets, JOINT_NAMES)) if t != e]
        if wrong:
            problems.append("actuator order differs: " + "; ".join(wrong))
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)]
    missing_bodies = [b for b in set(KEYPOINT_BODIES) | {ANCHOR_BODY} if b not in bodies]
    if missing_bodies:
        problems.append(f"missing tracked bodies: {sorted(missing_bodies)}")
    if problems:
        raise ModelMismatchError(f"{source} is not a 29-DoF G1 model usable by rgmt:\n  - " + "\n  - ".join(problems))


def body_ids(model: mujoco.MjModel, names: tuple[str, ...] | list[str]) -> np.ndarray:
    """MuJoCo body ids for ``names`` (raises KeyError naming the missing body)."""
    ids = []
    for n in names:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
        if i < 0:
            raise KeyError(f"body {n!r} not in model")
        ids.append(i)
    return np.asarray(ids, dtype=np.int64)


def scale_pd_gains(
    model: mujoco.MjModel,
    kp_scale: float | np.ndarray = 1.0,
    kd_scale: float | np.ndarray | None = None,
    actuators: slice | np.ndarray | list[int] = slice(None),
) -> mujoco.MjModel:
    """Scale the position actuators' kp and kv in place (kv defaults to kp_scale too).

    Used for domain randomisation and for a stiff passive stand. Note that with the nominal
    (BeyondMimic 10 Hz) gains the G1 cannot stand *passively*: the two ankles give
    2 x 28.5 N m/rad while gravity tips the body with about m g h ~ 200 N m/rad, so holding the
    default pose needs a balancing policy (or leg gains scaled about x6 or more).
    """
    kd_scale = kp_scale if kd_scale is None else kd_scale
    model.actuator_gainprm[actuators, 0] *= kp_scale
    model.actuator_biasprm[actuators, 1] *= kp_scale
    model.actuator_biasprm[actuators, 2] *= kd_scale
    return model


_ANKLE_ACTUATORS = [JOINT_NAMES.index(n) for n in JOINT_NAMES if "ankle" in n]


def passive_stand_model(model: mujoco.MjModel | None = None) -> mujoco.MjModel:
    """A model that holds the default pose with zero action: a check of the model, not the robot.

    Legs and waist get 4x kp, the ankles 16x (kv by the square root): the ankles are the joints
    that must out-stiffen gravity (~200 N m/rad). Such stiff joints on light links need a smaller
    physics step: 0.002 s (use decimation 10 for 50 Hz control). At 0.005 s the stiff ankles
    chatter and the feet creep (measured: 18-20 cm in 10 s); at 0.002 s the robot stands still.
    """
    model = load_model() if model is None else model
    model.opt.timestep = 0.002
    scale_pd_gains(model, 4.0, 2.0, actuators=slice(0, 15))
    scale_pd_gains(model, 4.0, 2.0, actuators=_ANKLE_ACTUATORS)
    return model
