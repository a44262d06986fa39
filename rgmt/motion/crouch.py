"""Crouched copies of motions: the same steps with the pelvis lowered and the feet where they were.

Why: subject 3 of LAFAN1 walks crouched for 23 % of its walks, the training subjects for 4 %, and
a walking tracker trained on them falls where the pelvis goes low (``docs/results/walking-corpus.md``).
A crouched copy of an upright walk asks for the same footholds from a lower pelvis, so the
policy sees bent-knee gaits and the transitions into and out of them.

The copy lowers the pelvis by a raised-cosine profile (down and back up once per ``period_s``,
at most ``depth``, never below ``min_height`` nor below where the clip already is), pitches it
forward with the drop and moves it back until the whole-body centre of mass is above where it
was; the waist and arms keep their angles. The twelve leg joints are solved by damped least
squares so that each foot (ankle-roll link) keeps its world position and orientation within the
joint limits. Where the legs cannot, or where a knee or a hand would go into the floor, that
stretch crouches less; a clip whose feet cannot be kept at all is an error naming the clip and
the frame, never a silently sliding foot.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import torch
from torch import Tensor

from rgmt.math.quaternion import quat_apply, quat_conjugate, quat_from_axis_angle, quat_log, quat_mul, yaw_quat
from rgmt.motion.clip import RawMotion
from rgmt.motion.kinematics import ForwardKinematics
from rgmt.robot import g1

CROUCH_SUFFIX = "~crouch"
_LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
# the joints of each leg, in rgmt.robot.g1.FOOT_BODIES order (left, right)
_LEGS = tuple([g1.JOINT_NAMES.index(f"{side}_{j}_joint") for j in _LEG_JOINTS] for side in ("left", "right"))


@dataclass(frozen=True)
class CrouchConfig:
    """How deep and how often a crouched copy lowers the pelvis."""

    depth: float = 0.3  # m, the deepest lowering of the pelvis
    period_s: float = 8.0  # one crouch down and back up per period
    min_height: float = 0.4  # m, the pelvis is never lowered below this
    # the pelvis pitches forward by this many radians per metre it is lowered (LAFAN1's training
    # walks: about 1.2-1.5 rad/m between pelvis heights 0.75 and 0.5 m), and it moves back so that
    # the centre of mass stays above where it was
    lean_per_m: float = 1.5
    # each foot stays within these of its original pose; where the legs cannot, the crouch is shallower
    max_foot_error_m: float = 0.005
    max_foot_tilt_rad: float = 0.05
    # no other body (origin) is lowered below this height, nor below where it already was
    min_body_height: float = 0.05
    iterations: int = 30  # damped least-squares steps per balance round
    balance_rounds: int = 4  # pelvis moved by the centre of mass's shift, legs solved again
    reach_rounds: int = 8  # shallower where the feet cannot be kept, legs solved again

    def __post_init__(self):
        if not self.depth > 0:
            raise ValueError(f"crouch depth must be > 0 m, got {self.depth}")
        if not self.period_s > 0:
            raise ValueError(f"crouch period must be > 0 s, got {self.period_s}")
        for name in ("iterations", "balance_rounds", "reach_rounds"):
            if getattr(self, name) < 1:
                raise ValueError(f"crouch {name} must be at least 1, got {getattr(self, name)}")


def crouch_drop(height: Tensor, t: Tensor, cfg: CrouchConfig) -> Tensor:
    """How far [T] to lower the pelvis at times ``t`` [s] given its heights ``height`` [T]."""
    wave = 0.5 * cfg.depth * (1.0 - torch.cos(2.0 * math.pi * t / cfg.period_s))
    return torch.minimum(wave, (height - cfg.min_height).clamp(min=0.0))


def solve_feet(
    fk: ForwardKinematics, root_pos: Tensor, root_quat: Tensor, joint_pos: Tensor, target_pos: Tensor,
    target_quat: Tensor, iterations: int = 40, damping: float = 1e-3, max_step: float = 0.1,
) -> tuple[Tensor, Tensor, Tensor]:
    """Leg joints that put both feet at ``target_pos`` [T, 2, 3] / ``target_quat`` [T, 2, 4].

    Batched damped Gauss-Newton over frames, each leg's six joints moving only its own foot, with
    the exact hinge Jacobian (:meth:`ForwardKinematics.joint_axes`), steps of at most ``max_step``
    rad per joint, clamped to the joint limits.
    Returns the joints [T, 29] and what is left per foot [T, 2]: position error (m) and
    orientation error (rad)."""
    fk = fk.restricted(g1.FOOT_BODIES)  # the pelvis and the legs: 13 of 30 bodies
    feet = [fk.body_names.index(f) for f in g1.FOOT_BODIES]
    column = {j: i for i, j in enumerate(fk.joint_ids)}
    legs = [[column[j] for j in joints] for joints in _LEGS]  # each leg's joints among joint_axes' columns
    lo = torch.as_tensor(g1.JOINT_RANGE[:, 0], dtype=joint_pos.dtype)
    hi = torch.as_tensor(g1.JOINT_RANGE[:, 1], dtype=joint_pos.dtype)
    q = joint_pos.clone()
    eye = torch.eye(6, dtype=q.dtype)

    def residual(q):
        pos, quat = fk(root_pos, root_quat, q)
        err = torch.cat([target_pos - pos[:, feet], quat_log(quat_mul(target_quat, quat_conjugate(quat[:, feet])))], dim=-1)
        return pos, quat, err  # err [T, 2, 6]: world position and rotation-vector errors

    for _ in range(iterations):
        pos, quat, err = residual(q)
        anchor, axis = fk.joint_axes(pos, quat)
        for leg, (foot, joints, cols) in enumerate(zip(feet, _LEGS, legs)):
            a = axis[:, cols]  # [T, 6 joints, 3]
            lin = torch.linalg.cross(a, pos[:, foot].unsqueeze(1) - anchor[:, cols])
            jac = torch.cat([lin, a], dim=-1).transpose(-1, -2)  # [T, 6 errors, 6 joints]
            jt = jac.transpose(-1, -2)
            dq = torch.linalg.solve(jt @ jac + damping * eye, jt @ err[:, leg].unsqueeze(-1)).squeeze(-1)
            # a bounded step: near a straight knee the Jacobian is nearly singular
            q[:, joints] = (q[:, joints] + dq.clamp(-max_step, max_step)).clamp(lo[joints], hi[joints])
    _, _, err = residual(q)
    return q, err[..., :3].norm(dim=-1), err[..., 3:].norm(dim=-1)


@functools.lru_cache(maxsize=1)
def _body_masses() -> tuple[Tensor, Tensor]:
    """Mass [B] and centre-of-mass offset in the body frame [B, 3] of rgmt's G1 bodies."""
    model = g1.load_model()
    return torch.as_tensor(model.body_mass[1:], dtype=torch.float64), torch.as_tensor(model.body_ipos[1:], dtype=torch.float64)


def center_of_mass(body_pos: Tensor, body_quat: Tensor) -> Tensor:
    """Whole-body centre of mass [..., 3] from the G1's body poses [..., B, 3] / [..., B, 4]."""
    mass, ipos = (x.to(body_pos) for x in _body_masses())
    com = body_pos + quat_apply(body_quat, ipos.expand(body_pos.shape))
    return (mass.unsqueeze(-1) * com).sum(dim=-2) / mass.sum()


def _envelope(x: Tensor, half_width: int) -> Tensor:
    """A smooth curve nowhere above ``x`` [T]: a running minimum, then a running mean, over ±``half_width``."""
    if half_width < 1:
        return x
    k = 2 * half_width + 1
    low = -torch.nn.functional.max_pool1d(-x.view(1, 1, -1), k, stride=1, padding=half_width).view(-1)
    padded = torch.nn.functional.pad(low.view(1, 1, -1), (half_width, half_width), mode="replicate")
    return torch.nn.functional.avg_pool1d(padded, k, stride=1).view(-1)


def crouch_raw(raw: RawMotion, cfg: CrouchConfig | None = None, fk: ForwardKinematics | None = None) -> RawMotion:
    """The crouched copy of ``raw``, named ``<name>~crouch``; stored body positions are dropped
    (they belong to the original pose).

    Where the legs cannot keep a foot in place (the ankle's dorsiflexion limit of 50 deg binds
    first) or a body would go below the floor, that stretch crouches less: its drop is halved (at
    least 3 cm less, none at all below 5 mm) and smoothed over half a second, and the legs are
    solved again, until every foot is within ``max_foot_error_m`` and ``max_foot_tilt_rad`` of
    where it was."""
    from rgmt.motion.preprocess import default_fk

    cfg = cfg or CrouchConfig()
    fk = fk or default_fk()
    n = raw.num_frames
    t = torch.arange(n, dtype=raw.root_pos.dtype) / raw.fps
    body_pos, body_quat = fk(raw.root_pos, raw.root_quat, raw.joint_pos)
    feet = [fk.body_names.index(f) for f in g1.FOOT_BODIES]
    com_target = center_of_mass(body_pos, body_quat)[:, :2]
    # knees, hands and the rest may not go into the floor: the lowest of them stays above min_body_height
    # (or where it already was, when lower); the ankles sit on the feet, which stay where they were
    others = [i for i, b in enumerate(fk.body_names) if "ankle" not in b]
    floor = body_pos[:, others, 2].amin(dim=-1).clamp(max=cfg.min_body_height)
    lateral = quat_apply(yaw_quat(raw.root_quat), torch.tensor([0.0, 1.0, 0.0], dtype=t.dtype).expand(n, 3))
    cap = (raw.root_pos[:, 2] - cfg.min_height).clamp(min=0.0)
    joint_pos, shift = raw.joint_pos, torch.zeros(n, 2, dtype=t.dtype)
    half = max(1, int(round(0.25 * raw.fps)))
    steps = cfg.iterations  # the first solve starts from the upright legs; later ones from the last
    for r in range(cfg.reach_rounds):
        drop = crouch_drop(raw.root_pos[:, 2], t, cfg).minimum(cap)
        # lean forward about the heading's lateral axis, lower, then shift until the centre of mass is back
        root_quat = quat_mul(quat_from_axis_angle(lateral, cfg.lean_per_m * drop), raw.root_quat)
        root_pos = raw.root_pos.clone()
        root_pos[:, 2] -= drop
        for _ in range(cfg.balance_rounds if r == 0 else 2):  # the shift carries over: fewer rounds later
            root_pos[:, :2] = raw.root_pos[:, :2] + shift
            joint_pos, foot_err, foot_tilt = solve_feet(
                fk, root_pos, root_quat, joint_pos, body_pos[:, feet], body_quat[:, feet], iterations=steps
            )
            steps = max(5, cfg.iterations // 2)
            pose = fk(root_pos, root_quat, joint_pos)  # the solved pose, before the next shift
            shift = shift + com_target - center_of_mass(*pose)[:, :2]
        low = pose[0][:, others, 2].amin(dim=-1)
        bad = (foot_err.amax(dim=-1) > cfg.max_foot_error_m) | (foot_tilt.amax(dim=-1) > cfg.max_foot_tilt_rad)
        bad |= low < floor - 1e-3
        if not bool(bad.any()):
            break
        # half as deep (at least 3 cm less; none below 5 mm) where the feet were not kept, smoothly
        less = torch.minimum(0.5 * drop, drop - 0.03)
        cap = _envelope(torch.where(bad, torch.where(less < 0.005, torch.zeros_like(less), less), cap), half)
        # the failed frames start again from the upright legs: a warm start from a pose that could not
        # reach can sit in the wrong basin of the least-squares problem
        joint_pos = torch.where(bad.unsqueeze(-1), raw.joint_pos, joint_pos)
        steps = cfg.iterations
    com_err = (center_of_mass(*pose)[:, :2] - com_target).norm(dim=-1)
    if bool(bad.any()):
        f = int(bad.nonzero()[0])
        raise ValueError(
            f"{raw.source_path} ({raw.name}): after {cfg.reach_rounds} rounds the crouch of {float(drop[f]):.3f} m at frame {f} "
            f"({float(t[f]):.2f} s) still leaves a foot {1000 * float(foot_err[f].max()):.1f} mm and "
            f"{float(foot_tilt[f].max()):.3f} rad from where it was, or a body at {float(low[f]):.3f} m (floor "
            f"{float(floor[f]):.3f} m): use a smaller depth or more reach_rounds"
        )
    return dataclasses.replace(
        raw,
        name=raw.name + CROUCH_SUFFIX,
        root_pos=root_pos,
        root_quat=root_quat,
        joint_pos=joint_pos,
        stored_body_pos=None,
        stored_body_names=None,
        meta=dict(raw.meta, crouch=dataclasses.asdict(cfg), crouch_max_drop_m=float(drop.max()),
                  crouch_mean_drop_m=float(drop.mean()), crouch_max_foot_error_m=float(foot_err.max()),
                  crouch_max_foot_tilt_rad=float(foot_tilt.max()), crouch_max_com_error_m=float(com_err.max())),
    )

