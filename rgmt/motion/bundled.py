"""Motion clips that rgmt generates itself, so training, evaluation and tests run without data files.

Every clip is built the same way: a pelvis trajectory, foot targets (flat feet on the floor, or a
swing foot lifted off it) and upper-body joint trajectories around
:data:`rgmt.robot.g1.DEFAULT_JOINT_POS` are specified analytically; the twelve leg joints are then
solved by a small batched Gauss-Newton IK (analytic Jacobian of each 6-DoF leg chain, read off the
MuJoCo model) so that every planted foot stays exactly where it was put. The result is
kinematically valid on the model: a planted foot's sole is at z = 0 (lowest sole corner,
:func:`rgmt.motion.kinematics.lowest_foot_point`) and does not slide, all joints are within
:data:`~rgmt.robot.g1.JOINT_RANGE` and the trajectories are smooth (minimum-jerk profiles).

=================  ======  ==================================================================
name               length  content
=================  ======  ==================================================================
``stand``          6 s     quiet stance with a small, slow sway of pelvis, arms and waist
``squat``          8 s     two squats (pelvis 0.20 m down, hips back, arms forward)
``arm_swing``      6 s     alternating arm swing with waist twist, feet planted
``weight_shift``   8 s     lateral weight shifts from foot to foot
``step_in_place``  8 s     five alternating 7 cm foot lifts, weight moved over the stance foot
``turn_in_place``  8.4 s   six steps turning 90 degrees to the left
``reach``          7 s     forward-up reach with each arm in turn, waist turning into it
=================  ======  ==================================================================

All clips are generated at 50 fps (:data:`BUNDLED_FPS`); generation is deterministic (no random
numbers) and cached, and takes well under a second for all clips. :func:`bundled_foot_contacts`
gives the planted-foot flags each clip was built with.

Files: :func:`write_bundled` writes holosoma-style NPZ (``fps`` stored, read back at 50 fps by
rgmt and holosoma) by default, or LAFAN1-G1 CSV (36 columns, root quaternion **x y z w**, no
header). CSV stores no frame rate and rgmt's CSV reader assumes 30 fps, so read bundled CSVs with
``fps=50`` (``--source-fps 50`` on the command line).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
import torch
from torch import Tensor

from rgmt.math.quaternion import quat_from_euler_xyz, quat_make_continuous, quat_to_matrix, wxyz_to_xyzw
from rgmt.motion.clip import MotionClip, RawMotion
from rgmt.robot import g1

__all__ = [
    "BUNDLED_FPS",
    "SOURCE_FORMAT",
    "bundled_clip_names",
    "generate_bundled",
    "bundled_motions",
    "bundled_foot_contacts",
    "bundled_library_clips",
    "write_bundled",
]

BUNDLED_FPS = 50.0
SOURCE_FORMAT = "rgmt_bundled"
_DT = torch.float64

# Height of the ankle_roll_link origin above the floor for a flat, planted foot: the sole corners
# (rgmt.robot.g1.FOOT_SOLE_CORNERS) then touch z = 0 exactly.
_FOOT_Z = float(-g1.FOOT_SOLE_CORNERS[:, 2].min())
_LEG_JOINTS = (tuple(range(0, 6)), tuple(range(6, 12)))  # left, right (JOINT_NAMES indices)
_FOOT_BODY = ("left_ankle_roll_link", "right_ankle_roll_link")

# Stepping timing (s): lift duration, weight-shift ramp before/after a lift, spacing of steps.
_LIFT, _RAMP = 0.6, 0.5
_SWAY = 0.95


# ---------------------------------------------------------------------------------------------
# Leg kinematics and IK
# ---------------------------------------------------------------------------------------------
def _axis_rotation(axis: Tensor, angle: Tensor) -> Tensor:
    """Rotation matrices [..., 3, 3] about the unit ``axis`` [3] by ``angle`` [...] (Rodrigues)."""
    k = torch.zeros(3, 3, dtype=angle.dtype)
    k[0, 1], k[0, 2], k[1, 0], k[1, 2], k[2, 0], k[2, 1] = -axis[2], axis[1], axis[2], -axis[0], -axis[1], axis[0]
    s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
    return torch.eye(3, dtype=angle.dtype) + s * k + (1.0 - c) * (k @ k)


@dataclass(frozen=True)
class _LegChain:
    """Pelvis → ankle_roll_link: six bodies, one hinge each (joint anchors at the body origins)."""

    pos: Tensor  # [6, 3] body offsets in the parent frame
    rot: Tensor  # [6, 3, 3] body orientation in the parent frame
    axis: Tensor  # [6, 3] hinge axes in the body frame

    @staticmethod
    def from_model(model: mujoco.MjModel, foot_body: str) -> "_LegChain":
        chain = []
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, foot_body)
        while b > 1:  # body 1 is the pelvis
            chain.append(b)
            b = int(model.body_parentid[b])
        chain.reverse()
        if len(chain) != 6 or any(int(model.body_jntnum[i]) != 1 for i in chain):
            raise ValueError(f"{foot_body}: expected a chain of six single-hinge bodies below the pelvis")
        quat = torch.as_tensor(model.body_quat[chain], dtype=_DT)
        axis = torch.as_tensor(model.jnt_axis[[int(model.body_jntadr[i]) for i in chain]], dtype=_DT)
        return _LegChain(torch.as_tensor(model.body_pos[chain], dtype=_DT), quat_to_matrix(quat), axis)

    def forward(self, p0: Tensor, r0: Tensor, q: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Foot position [T,3] and rotation [T,3,3], joint positions [T,6,3] and world axes [T,6,3]."""
        p, r = p0, r0
        jpos, jaxis = [], []
        for i in range(6):
            p = p + (r @ self.pos[i])
            r = r @ self.rot[i]
            jpos.append(p)
            jaxis.append(r @ self.axis[i])
            r = r @ _axis_rotation(self.axis[i], q[:, i])
        return p, r, torch.stack(jpos, 1), torch.stack(jaxis, 1)


def _rotation_error(target: Tensor, current: Tensor) -> Tensor:
    """World-frame rotation vector (small-angle form) taking ``current`` to ``target``."""
    m = target @ current.transpose(-1, -2)
    return 0.5 * torch.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]], dim=-1)


def _solve_leg(chain: _LegChain, p0: Tensor, r0: Tensor, foot_p: Tensor, foot_r: Tensor, q_init: Tensor, name: str) -> Tensor:
    """Leg joint angles [T, 6] putting the foot frame at (foot_p, foot_r), all frames at once."""
    q = q_init.clone()
    eye = torch.eye(6, dtype=_DT)
    for _ in range(40):
        p, r, jp, ja = chain.forward(p0, r0, q)
        err = torch.cat([foot_p - p, _rotation_error(foot_r, r)], dim=-1)  # [T, 6]
        if float(err.abs().max()) < 1e-11:
            break
        jac = torch.cat([torch.linalg.cross(ja, p[:, None, :] - jp, dim=-1), ja], dim=-1).transpose(1, 2)  # [T, 6, 6]
        jt = jac.transpose(1, 2)
        dq = torch.linalg.solve(jt @ jac + 1e-9 * eye, (jt @ err[..., None]))[..., 0]
        # Newton steps far from the solution overshoot: cap each frame's step at 0.3 rad.
        q = q + dq * (0.3 / dq.abs().amax(dim=1, keepdim=True).clamp_min(0.3))
    else:
        raise RuntimeError(f"bundled clip {name!r}: leg IK did not converge (residual {float(err.abs().max()):.2e})")
    return q


@functools.lru_cache(maxsize=1)
def _chains() -> tuple[_LegChain, _LegChain]:
    model = g1.load_model()
    return _LegChain.from_model(model, _FOOT_BODY[0]), _LegChain.from_model(model, _FOOT_BODY[1])


@functools.lru_cache(maxsize=1)
def _nominal() -> tuple[float, float, float]:
    """(foot x, foot |y|, pelvis height) of the default stance with flat feet on the floor."""
    chain = _chains()[0]
    q = torch.as_tensor(g1.DEFAULT_JOINT_POS[list(_LEG_JOINTS[0])], dtype=_DT)[None]
    p, _, _, _ = chain.forward(torch.zeros(1, 3, dtype=_DT), torch.eye(3, dtype=_DT)[None], q)
    x, y, z = (float(v) for v in p[0])
    return x, abs(y), _FOOT_Z - z


# ---------------------------------------------------------------------------------------------
# Trajectory building blocks
# ---------------------------------------------------------------------------------------------
def _minjerk(u: Tensor) -> Tensor:
    """0 → 1 minimum-jerk profile on u ∈ [0, 1] (zero velocity and acceleration at both ends)."""
    u = u.clamp(0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def _window(t: Tensor, start: float, end: float, ramp: float) -> Tensor:
    """Smoothly 0 → 1 over [start, start + ramp], 1, then 1 → 0 over [end - ramp, end]."""
    return _minjerk((t - start) / ramp) * (1.0 - _minjerk((t - end + ramp) / ramp))


def _bump(t: Tensor, start: float, duration: float) -> Tensor:
    """0 → 1 → 0 over [start, start + duration] (sin², zero velocity at lift-off and touchdown)."""
    u = ((t - start) / duration).clamp(0.0, 1.0)
    return torch.sin(math.pi * u) ** 2


@dataclass
class _Plan:
    """What a generator specifies; the legs are solved from it."""

    t: Tensor  # [T]
    pelvis_pos: Tensor  # [T, 3]
    pelvis_rpy: Tensor  # [T, 3]
    foot_pos: Tensor  # [T, 2, 3] ankle_roll_link origins (left, right)
    foot_yaw: Tensor  # [T, 2] feet stay flat
    joints: Tensor  # [T, 29] upper body (leg entries are ignored)
    contact: Tensor  # [T, 2] bool, planted feet


def _base_plan(duration: float) -> _Plan:
    n = int(round(duration * BUNDLED_FPS)) + 1
    t = torch.arange(n, dtype=_DT) / BUNDLED_FPS
    fx, fy, h = _nominal()
    pelvis = torch.zeros(n, 3, dtype=_DT)
    pelvis[:, 2] = h
    feet = torch.tensor([[fx, fy, _FOOT_Z], [fx, -fy, _FOOT_Z]], dtype=_DT).expand(n, 2, 3).clone()
    joints = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=_DT).expand(n, -1).clone()
    return _Plan(t, pelvis, torch.zeros(n, 3, dtype=_DT), feet, torch.zeros(n, 2, dtype=_DT), joints, torch.ones(n, 2, dtype=torch.bool))


def _j(name: str) -> int:
    return g1.JOINT_NAMES.index(name)


L_SP, L_SR, L_SY, L_EL = (_j(f"left_{n}_joint") for n in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow"))
R_SP, R_SR, R_SY, R_EL = (_j(f"right_{n}_joint") for n in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow"))
W_YAW, W_ROLL, W_PITCH = _j("waist_yaw_joint"), _j("waist_roll_joint"), _j("waist_pitch_joint")


def _sin(t: Tensor, freq: float, phase: float = 0.0) -> Tensor:
    return torch.sin(2.0 * math.pi * freq * t + phase)


def _stand() -> _Plan:
    p = _base_plan(6.0)
    t = p.t
    p.pelvis_pos[:, 0] += 0.006 * _sin(t, 0.21)
    p.pelvis_pos[:, 1] += 0.008 * _sin(t, 0.17)
    p.pelvis_pos[:, 2] -= 0.004 * (1.0 - torch.cos(2 * math.pi * 0.13 * t)) / 2
    p.pelvis_rpy[:, 0] = 0.01 * _sin(t, 0.17)
    p.pelvis_rpy[:, 1] = 0.012 * _sin(t, 0.11)
    p.joints[:, W_YAW] += 0.03 * _sin(t, 0.09)
    for sp, el, ph in ((L_SP, L_EL, 0.0), (R_SP, R_EL, 1.3)):
        p.joints[:, sp] += 0.05 * _sin(t, 0.3, ph)
        p.joints[:, el] += 0.06 * _sin(t, 0.23, ph)
    return p


def _squat() -> _Plan:
    p = _base_plan(8.0)
    t = p.t
    depth = torch.zeros_like(t)
    for start in (0.8, 4.4):  # down 1.2 s, hold 0.6 s, up 1.2 s
        depth = depth + _minjerk((t - start) / 1.2) * (1.0 - _minjerk((t - start - 1.8) / 1.2))
    p.pelvis_pos[:, 2] -= 0.20 * depth
    p.pelvis_pos[:, 0] -= 0.07 * depth
    p.pelvis_rpy[:, 1] = 0.35 * depth
    p.joints[:, W_PITCH] += 0.10 * depth
    for sp, el in ((L_SP, L_EL), (R_SP, R_EL)):
        p.joints[:, sp] -= 1.10 * depth
        p.joints[:, el] -= 0.40 * depth
    return p


def _arm_swing() -> _Plan:
    p = _base_plan(6.0)
    t = p.t
    a = _window(t, 0.4, 5.6, 1.0) * _sin(t - 0.4, 0.8)
    p.joints[:, L_SP] += 0.6 * a
    p.joints[:, R_SP] -= 0.6 * a
    p.joints[:, L_EL] += 0.25 * a
    p.joints[:, R_EL] -= 0.25 * a
    p.joints[:, W_YAW] += 0.15 * a
    p.pelvis_rpy[:, 2] = -0.04 * a
    p.pelvis_pos[:, 2] -= 0.005 * a * a
    return p


def _weight_shift() -> _Plan:
    p = _base_plan(8.0)
    t = p.t
    s = _window(t, 0.5, 7.5, 1.0) * _sin(t - 0.5, 1.0 / 3.5)  # 2 shifts each way
    _, fy, _ = _nominal()
    p.pelvis_pos[:, 1] += 0.6 * fy * s
    p.pelvis_pos[:, 2] -= 0.012 * s * s
    p.pelvis_rpy[:, 0] = -0.04 * s
    p.joints[:, W_ROLL] += 0.06 * s
    p.joints[:, L_SR] += 0.08 * s.clamp_min(0)
    p.joints[:, R_SR] += 0.08 * s.clamp_max(0)
    return p


def _stepping(duration: float, steps: list[tuple[int, float, float]], height: float) -> _Plan:
    """Steps (foot 0=left/1=right, lift time, new foot yaw); feet turn about the stance centre."""
    p = _base_plan(duration)
    t = p.t
    fx, fy, _ = _nominal()
    centre = torch.tensor([fx, 0.0], dtype=_DT)
    lateral = torch.tensor([[0.0, fy], [0.0, -fy]], dtype=_DT)
    yaw = torch.zeros(t.shape[0], 2, dtype=_DT)
    current = [0.0, 0.0]
    for foot, t0, new_yaw in steps:
        yaw[:, foot] = yaw[:, foot] + (new_yaw - current[foot]) * _minjerk((t - t0) / _LIFT)
        current[foot] = new_yaw
        p.contact[(t > t0 + 1e-9) & (t < t0 + _LIFT - 1e-9), foot] = False
    c, s = torch.cos(yaw), torch.sin(yaw)
    offs = torch.stack([c * lateral[:, 0] - s * lateral[:, 1], s * lateral[:, 0] + c * lateral[:, 1]], dim=-1)  # [T, 2, 2]
    p.foot_pos[..., :2] = centre + offs
    p.foot_yaw = yaw
    sway = torch.zeros(t.shape[0], 2, dtype=_DT)
    for foot, t0, _ in steps:
        p.foot_pos[:, foot, 2] += height * _bump(t, t0, _LIFT)
        stance = 1 - foot
        w = _window(t, t0 - _RAMP, t0 + _LIFT + _RAMP, _RAMP)
        # Weight over the stance foot (pelvis 95 % of the way from the centre to it, torso leaning
        # over it), so the centre of mass stays above the stance sole while the other foot is up.
        sway = sway + w[:, None] * _SWAY * (p.foot_pos[:, stance, :2] - centre)
        p.joints[:, W_ROLL] += (-0.12 if stance == 0 else 0.12) * w  # +roll tilts the torso to the right
        arm = _bump(t, t0 - 0.2, _LIFT + 0.4)
        sign = 1.0 if foot == 0 else -1.0  # arm opposite to the swing leg goes forward
        p.joints[:, L_SP] += 0.15 * sign * arm
        p.joints[:, R_SP] -= 0.15 * sign * arm
    p.pelvis_pos[:, :2] = centre + sway
    p.pelvis_pos[:, 2] -= 0.015 * sway.norm(dim=-1) / (_SWAY * fy)
    p.pelvis_rpy[:, 2] = yaw.mean(dim=-1)
    return p


def _step_in_place() -> _Plan:
    return _stepping(8.0, [(k % 2, 0.8 + 1.4 * k, 0.0) for k in range(5)], height=0.07)


def _turn_in_place() -> _Plan:
    d = math.pi / 6  # each left-right pair turns 30 degrees, 90 in all
    steps = [(k % 2, 0.7 + 1.2 * k, d * (k // 2 + 1)) for k in range(6)]
    p = _stepping(8.4, steps, height=0.06)
    p.joints[:, W_YAW] += 0.5 * (p.foot_yaw[:, 0] - p.foot_yaw[:, 1])  # lead the turn with the torso
    return p


def _reach() -> _Plan:
    p = _base_plan(7.0)
    t = p.t
    for start, sp, sr, el, side in ((0.6, R_SP, R_SR, R_EL, -1.0), (3.8, L_SP, L_SR, L_EL, 1.0)):
        r = _minjerk((t - start) / 1.1) * (1.0 - _minjerk((t - start - 1.7) / 1.1))
        p.joints[:, sp] -= 1.5 * r
        p.joints[:, sr] += side * 0.15 * r
        p.joints[:, el] -= 0.5 * r
        p.joints[:, W_YAW] += side * 0.35 * r
        p.joints[:, W_PITCH] += 0.12 * r
        p.pelvis_pos[:, 0] -= 0.02 * r
        p.pelvis_pos[:, 1] += side * 0.02 * r
        p.pelvis_rpy[:, 1] += 0.06 * r
    return p


_GENERATORS = {
    "stand": _stand,
    "squat": _squat,
    "arm_swing": _arm_swing,
    "weight_shift": _weight_shift,
    "step_in_place": _step_in_place,
    "turn_in_place": _turn_in_place,
    "reach": _reach,
}


# ---------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------
def bundled_clip_names() -> tuple[str, ...]:
    """Names of the clips rgmt generates (``stand``, ``squat``, ...)."""
    return tuple(_GENERATORS)


def _yaw_matrix(yaw: Tensor) -> Tensor:
    z = torch.zeros_like(yaw)
    return quat_to_matrix(quat_from_euler_xyz(z, z, yaw))


@functools.lru_cache(maxsize=None)
def _generate(name: str) -> tuple[RawMotion, Tensor]:
    if name not in _GENERATORS:
        raise KeyError(f"no bundled clip named {name!r}; bundled clips: {', '.join(_GENERATORS)}")
    plan = _GENERATORS[name]()
    root_quat = quat_make_continuous(quat_from_euler_xyz(*plan.pelvis_rpy.unbind(-1)))
    r0 = quat_to_matrix(root_quat)
    joints = plan.joints.clone()
    default = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=_DT)
    for side, chain in enumerate(_chains()):
        idx = list(_LEG_JOINTS[side])
        q0 = default[idx].expand(plan.t.shape[0], 6)
        joints[:, idx] = _solve_leg(chain, plan.pelvis_pos, r0, plan.foot_pos[:, side], _yaw_matrix(plan.foot_yaw[:, side]), q0, name)
    lo, hi = (torch.as_tensor(g1.JOINT_RANGE[:, k], dtype=_DT) for k in (0, 1))
    over = torch.maximum(lo - joints, joints - hi).amax(dim=0)
    if bool((over > 0).any()):
        j = int(over.argmax())
        raise RuntimeError(f"bundled clip {name!r}: {g1.JOINT_NAMES[j]} exceeds its range by {float(over[j]):.3f} rad")
    raw = RawMotion(
        name=name,
        source_format=SOURCE_FORMAT,
        source_path=f"rgmt:bundled/{name}",
        fps=BUNDLED_FPS,
        root_pos=plan.pelvis_pos.contiguous(),
        root_quat=root_quat.contiguous(),
        joint_pos=joints.contiguous(),
        meta={"generator": "rgmt.motion.bundled", "source_fps": BUNDLED_FPS},
    )
    return raw, plan.contact


def _copy_raw(raw: RawMotion) -> RawMotion:
    return replace(raw, root_pos=raw.root_pos.clone(), root_quat=raw.root_quat.clone(), joint_pos=raw.joint_pos.clone(), meta=dict(raw.meta))


def generate_bundled(name: str) -> RawMotion:
    """The bundled clip ``name`` at 50 fps (a fresh copy; generation itself is cached)."""
    return _copy_raw(_generate(name)[0])


def bundled_foot_contacts(name: str) -> Tensor:
    """[T, 2] bool (left, right): which feet the clip keeps planted at each 50 fps frame."""
    return _generate(name)[1].clone()


def bundled_motions(names: tuple[str, ...] | list[str] | None = None) -> list[RawMotion]:
    """All bundled clips (or those in ``names``) as RawMotions at 50 fps."""
    return [generate_bundled(n) for n in (bundled_clip_names() if names is None else names)]


@functools.lru_cache(maxsize=8)
def _library_clips(fps: float) -> tuple[MotionClip, ...]:
    from rgmt.motion.preprocess import build_clip

    return tuple(build_clip(_generate(n)[0], fps=fps) for n in bundled_clip_names())


def _copy_clip(clip: MotionClip) -> MotionClip:
    return MotionClip(**{k: (v.clone() if isinstance(v, Tensor) else v) for k, v in clip.__dict__.items()} | {"meta": dict(clip.meta)})


def bundled_library_clips(fps: float = 50.0) -> list[MotionClip]:
    """All bundled clips preprocessed for the library at control rate ``fps`` (fresh copies)."""
    return [_copy_clip(c) for c in _library_clips(float(fps))]


def write_bundled(folder: str | Path, format: str = "npz", names: tuple[str, ...] | list[str] | None = None) -> list[Path]:
    """Write the bundled clips to ``folder`` and return the paths.

    ``format="npz"`` (default): holosoma-style NPZ (``fps`` = 50, ``joint_pos`` = qpos [T, 36] with
    a wxyz root quaternion, ``joint_names``), which carries its frame rate.
    ``format="csv"``: LAFAN1-G1 CSV, no header, 36 columns (root x y z, root quaternion x y z w,
    29 joints), **50 fps** — the format stores no rate, so read it back with ``fps=50``.
    """
    if format not in ("npz", "csv"):
        raise ValueError(f"format must be 'npz' or 'csv', got {format!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for raw in bundled_motions(names):
        if format == "npz":
            path = folder / f"{raw.name}.npz"
            qpos = torch.cat([raw.root_pos, raw.root_quat, raw.joint_pos], dim=-1).numpy()
            np.savez(path, fps=np.array([raw.fps]), joint_pos=qpos, joint_names=np.array(g1.JOINT_NAMES))
        else:
            path = folder / f"{raw.name}.csv"
            rows = torch.cat([raw.root_pos, wxyz_to_xyzw(raw.root_quat), raw.joint_pos], dim=-1).numpy()
            np.savetxt(path, rows, delimiter=",", fmt="%.9g")
        paths.append(path)
    return paths
