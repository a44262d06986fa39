"""Quality control of reference motions: the data-curation step before training.

Retargeted motion data contains clips a policy cannot or should not learn from: corrupt numbers,
poses beyond the robot's joint ranges, feet sunk into the floor, bodies floating above it, glitch
frames with impossible speeds, fragments too short to track and the same take twice. Each check
below reports what it found with numbers and frame indices, so a dropped clip can be fixed or
argued with.

| code | severity | rule (defaults in :class:`QCConfig`) |
| --- | --- | --- |
| ``non_finite`` | fail | any NaN/inf in a per-frame field |
| ``too_short`` | fail | duration < 1.0 s |
| ``joint_limit`` | fail | a joint beyond its range by > 0.10 rad (warn above 0.02 rad); joints padded by a 23-DoF source are excluded |
| ``ground_penetration`` | fail | lowest foot-sole point < -5 cm for >= 0.1 s of frames in total (warn below -2.5 cm) |
| ``body_penetration`` | warn | lowest point of a non-foot body (collision capsules) < -5 cm for >= 0.1 s; hands, knees and the pelvis legitimately touch the floor when kneeling or lying, and mocap of those phases is imprecise |
| ``floating`` | fail | lowest point of the whole body > 10 cm for > 0.5 s continuously (longer than any plausible flight phase of a jump) |
| ``joint_velocity`` | fail | abs(joint velocity) > 1.5 x the motor's velocity limit (or > 60 rad/s) |
| ``root_velocity`` | fail | pelvis linear speed > 8 m/s or angular speed > 15 rad/s |
| ``duplicate`` | fail | near-duplicate of an earlier/longer clip (:func:`check_clips`) |

Lowest points are rotation-aware: the foot sole is the lowest corner of
:data:`rgmt.robot.g1.FOOT_SOLE_CORNERS` (as :func:`rgmt.motion.kinematics.lowest_foot_point`), other
bodies use the model's collision capsules and spheres. Everything is vectorised over frames.

Near-duplicates: clip A duplicates clip B when, at some time offset, A's trajectory matches B over
at least 90 % of A with a per-feature RMS difference below 0.03 (features: the joint angles both
clips really have, in rad, pelvis height in m, pelvis tilt as the horizontal components of the
gravity direction in the pelvis frame; all invariant to where on the floor and in which heading a
clip was recorded). The search slides a 1 s probe from the middle of A over every offset of B
(sampled at 10 Hz inside the window, every frame as offset), after a cheap necessary-condition
prefilter over all pairs (the probe's feature means must lie within B's range); candidate offsets
are verified over the whole overlap. The shorter clip (or the later one, for equal coverage) is
reported as the duplicate; the clip it duplicates is kept.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field, fields
from typing import Sequence

import mujoco
import numpy as np
import torch
from torch import Tensor

from rgmt.math.quaternion import quat_apply
from rgmt.motion.clip import MotionClip
from rgmt.robot import g1

__all__ = [
    "QCConfig",
    "QCIssue",
    "QCReport",
    "check_clip",
    "check_clips",
    "filter_clips",
    "find_duplicates",
    "lowest_points",
    "format_frames",
]

logger = logging.getLogger("rgmt.motion")

FAIL, WARN = "fail", "warn"

# Per-frame tensor fields of a MotionClip checked for NaN/inf.
_FIELDS = (
    "root_pos", "root_quat", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w",
    "body_ang_vel_w", "root_lin_vel_b", "root_ang_vel_b", "gravity_b", "command",
)


@dataclass(frozen=True)
class QCConfig:
    """Every threshold of the checks. Lengths in m, angles in rad, times in s.

    ``downgrade`` lists issue codes reported as warnings instead of failures (e.g.
    ``("ground_penetration",)`` to keep clips whose feet sink, such as video-derived data).
    """

    # Too short to learn from (and shorter than typical tracking windows / episode starts).
    min_duration: float = 1.0
    # Joint ranges: numeric noise and retargeting slack below ``joint_limit_warn`` is ignored; the
    # simulator clamps at the range, so beyond ``joint_limit_tolerance`` the reference is unreachable.
    joint_limit_warn: float = 0.02
    joint_limit_tolerance: float = 0.10
    # Feet: a sole 5 cm into the floor is far beyond mocap/retargeting noise (the LAFAN1-G1 walk stays
    # within about 2 cm); a few frames of it (a glitch) are tolerated, 0.1 s in total is not.
    penetration_depth: float = 0.05
    penetration_warn_depth: float = 0.025
    penetration_min_duration: float = 0.1
    # Other bodies through the floor (kneeling, lying): reported as a warning only.
    body_penetration_depth: float = 0.05
    # Floating: nothing within 10 cm of the floor for longer than a jump's flight phase. A 0.5 s
    # flight clearing 10 cm throughout needs a ~0.4 m jump, beyond the G1 (and the data: the highest
    # jumps in the reference set stay above 10 cm for at most 0.44 s).
    floating_height: float = 0.10
    floating_min_duration: float = 0.5
    # Speeds: the G1's motors reach 20-37 rad/s; human mocap rarely exceeds the limits, glitches
    # (a frame with a flipped joint or teleporting root) exceed them by far.
    joint_vel_limit_scale: float = 1.5
    joint_vel_abs_cap: float = 60.0
    root_lin_vel_max: float = 8.0  # m/s, faster than a sprinting human
    root_ang_vel_max: float = 15.0  # rad/s, well above the fastest spins in the data (~11 rad/s)
    # Near-duplicates (check_clips only).
    check_duplicates: bool = True
    duplicate_tolerance: float = 0.03  # per-feature RMS difference (rad / m)
    duplicate_min_overlap: float = 0.9  # fraction of the shorter clip that must match
    duplicate_window: float = 1.0  # s, probe length
    duplicate_rate: float = 10.0  # Hz, sampling inside windows
    # Issue codes reported as warnings instead of failures.
    downgrade: tuple[str, ...] = ()

    def replace(self, **changes) -> "QCConfig":
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise KeyError(f"unknown QC setting(s) {unknown}; settings: {', '.join(sorted(names))}")
        return QCConfig(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})


@dataclass(frozen=True)
class QCIssue:
    """One finding. ``frames`` are half-open runs ``(start, stop)`` of control-rate frame indices."""

    code: str
    severity: str  # "fail" | "warn"
    message: str
    frames: tuple[tuple[int, int], ...] = ()
    details: dict = field(default_factory=dict, compare=False)

    def __str__(self) -> str:
        return f"[{self.severity.upper()}] {self.code}: {self.message}"


@dataclass
class QCReport:
    """All findings for one clip; ``passed`` is False when any issue has severity ``fail``."""

    name: str
    issues: list[QCIssue] = field(default_factory=list)
    source_path: str = ""

    @property
    def passed(self) -> bool:
        return not self.failures

    @property
    def failures(self) -> list[QCIssue]:
        return [i for i in self.issues if i.severity == FAIL]

    @property
    def warnings(self) -> list[QCIssue]:
        return [i for i in self.issues if i.severity == WARN]

    @property
    def verdict(self) -> str:
        """One line: ``PASS``, ``PASS (warn: a, b)`` or ``FAIL: a, b (warn: c)``."""
        def codes(items):
            return ", ".join(dict.fromkeys(i.code for i in items))

        warn = f"warn: {codes(self.warnings)}" if self.warnings else ""
        if self.passed:
            return f"PASS ({warn})" if warn else "PASS"
        return f"FAIL: {codes(self.failures)}" + (f" ({warn})" if warn else "")

    def __str__(self) -> str:
        return "\n".join([f"{self.name}: {self.verdict}"] + [f"  {i}" for i in self.issues])


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------
def _runs(mask: Tensor) -> list[tuple[int, int]]:
    """Half-open (start, stop) runs of True in a 1-D bool tensor."""
    if mask.numel() == 0:
        return []
    m = torch.zeros(mask.numel() + 2, dtype=torch.int8)
    m[1:-1] = mask.to(torch.int8)
    d = m[1:] - m[:-1]
    starts = torch.nonzero(d == 1).flatten().tolist()
    stops = torch.nonzero(d == -1).flatten().tolist()
    return list(zip(starts, stops))


def format_frames(runs: Sequence[tuple[int, int]], limit: int = 4) -> str:
    """``frames 3-7, 20, 31-40 (+2 more runs)`` (inclusive ranges) from half-open runs."""
    if not runs:
        return "no frames"
    parts = [f"{a}" if b - a == 1 else f"{a}-{b - 1}" for a, b in runs[:limit]]
    more = f" (+{len(runs) - limit} more runs)" if len(runs) > limit else ""
    n = sum(b - a for a, b in runs)
    return f"frame{'s' if n > 1 else ''} {', '.join(parts)}{more}"


def _seconds(n_frames: int, fps: float) -> str:
    return f"{n_frames / fps:.2f} s"


@functools.lru_cache(maxsize=1)
def _geometry() -> dict:
    """Collision capsules/spheres of the default model, per body, for lowest-point estimates."""
    model = g1.load_model()
    names = g1.BODY_NAMES
    feet = {names.index(b) for b in g1.FOOT_BODIES}
    body, pos, axis, half, radius = [], [], [], [], []
    for gi in range(model.ngeom):
        b = int(model.geom_bodyid[gi]) - 1
        if b < 0 or b in feet or not (model.geom_contype[gi] or model.geom_conaffinity[gi]):
            continue
        gtype = int(model.geom_type[gi])
        if gtype not in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE):
            continue  # (rgmt's model has only these; anything else falls back to the body origin)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[gi])
        body.append(b)
        pos.append(model.geom_pos[gi])
        axis.append(rot.reshape(3, 3)[:, 2])
        half.append(model.geom_size[gi, 1] if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0)
        radius.append(model.geom_size[gi, 0])
    t = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    return {
        "body": torch.as_tensor(body, dtype=torch.int64),
        "pos": t(pos),
        "axis": t(axis),
        "half": t(half),
        "radius": t(radius),
        "feet": tuple(names.index(b) for b in g1.FOOT_BODIES),
        "bare": tuple(i for i in range(len(names)) if i not in feet and i not in set(body)),
    }


def lowest_points(body_pos_w: Tensor, body_quat_w: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Per frame: (lowest foot-sole point [T], lowest non-foot point [T], its body index [T]).

    Feet use the sole corners; other bodies their collision capsules/spheres (bodies without any
    use their origin). Bodies are in :data:`rgmt.robot.g1.BODY_NAMES` order.
    """
    geo = _geometry()
    dt = body_pos_w.dtype
    corners = torch.as_tensor(g1.FOOT_SOLE_CORNERS, dtype=dt)
    feet = list(geo["feet"])
    fp, fq = body_pos_w[:, feet, None, :], body_quat_w[:, feet, None, :]  # [T, 2, 1, .]
    c = corners.expand(fp.shape[0], len(feet), -1, 3)
    foot_z = (fp + quat_apply(fq.expand(c.shape[:-1] + (4,)), c))[..., 2].flatten(1).amin(dim=1)
    b = geo["body"]
    bp, bq = body_pos_w[:, b], body_quat_w[:, b]  # [T, G, .]
    centre = bp + quat_apply(bq, geo["pos"].to(dt).expand_as(bp))
    ax_z = quat_apply(bq, geo["axis"].to(dt).expand_as(bp))[..., 2]
    z = centre[..., 2] - ax_z.abs() * geo["half"].to(dt) - geo["radius"].to(dt)  # [T, G]
    body_of = b
    if geo["bare"]:
        bare = list(geo["bare"])
        z = torch.cat([z, body_pos_w[:, bare, 2]], dim=1)
        body_of = torch.cat([b, torch.as_tensor(bare, dtype=torch.int64)])
    low, arg = z.min(dim=1)
    return foot_z, low, body_of[arg]


def _issue(config: QCConfig, code: str, severity: str, message: str, frames=(), **details) -> QCIssue:
    if severity == FAIL and code in config.downgrade:
        severity = WARN
    return QCIssue(code, severity, message, tuple((int(a), int(b)) for a, b in frames), details)


# ---------------------------------------------------------------------------------------------
# Per-clip checks
# ---------------------------------------------------------------------------------------------
def _check_finite(clip: MotionClip, config: QCConfig) -> tuple[list[QCIssue], Tensor]:
    issues = []
    bad_frame = torch.zeros(clip.num_frames, dtype=torch.bool)
    for name in _FIELDS:
        x = getattr(clip, name, None)
        if not isinstance(x, Tensor) or x.numel() == 0:
            continue
        bad = ~torch.isfinite(x)
        if not bool(bad.any()):
            continue
        per_frame = bad.flatten(1).any(dim=1)
        bad_frame |= per_frame
        first = torch.nonzero(bad)[0].tolist()
        where = ""
        if name in ("joint_pos", "joint_vel") and len(first) == 2:
            where = f" (first: {g1.JOINT_NAMES[first[1]]})"
        elif name.startswith("body_") and len(first) == 3:
            where = f" (first: {g1.BODY_NAMES[first[1]]})"
        runs = _runs(per_frame)
        issues.append(_issue(
            config, "non_finite", FAIL,
            f"{int(bad.sum())} NaN/inf value(s) in {name} at {format_frames(runs)}{where}",
            runs, field=name, count=int(bad.sum()),
        ))
    return issues, ~bad_frame


def _check_joint_limits(clip: MotionClip, config: QCConfig, ok: Tensor) -> list[QCIssue]:
    q = clip.joint_pos.to(torch.float64)
    lo = torch.as_tensor(g1.JOINT_RANGE[:, 0], dtype=torch.float64)
    hi = torch.as_tensor(g1.JOINT_RANGE[:, 1], dtype=torch.float64)
    excess = torch.maximum(lo - q, q - hi).clamp_min(0.0)  # [T, J]
    excess[~ok] = 0.0
    if clip.padded_joints:
        excess[:, list(clip.padded_joints)] = 0.0
    worst = excess.amax(dim=0)
    issues = []
    for j in torch.nonzero(worst > config.joint_limit_warn).flatten().tolist():
        sev = FAIL if worst[j] > config.joint_limit_tolerance else WARN
        thr = config.joint_limit_tolerance if sev == FAIL else config.joint_limit_warn
        runs = _runs(excess[:, j] > thr)
        t = int(excess[:, j].argmax())
        side = "below its lower" if q[t, j] < lo[j] else "above its upper"
        bound = float(lo[j] if q[t, j] < lo[j] else hi[j])
        issues.append(_issue(
            config, "joint_limit", sev,
            f"{g1.JOINT_NAMES[j]} {side} limit {bound:+.3f} rad by up to {float(worst[j]):.3f} rad "
            f"(worst frame {t}: {float(q[t, j]):+.3f}); beyond {thr:.2f} rad at {format_frames(runs)}",
            runs, joint=g1.JOINT_NAMES[j], excess=float(worst[j]),
        ))
    return issues


def _check_floor(clip: MotionClip, config: QCConfig, ok: Tensor) -> list[QCIssue]:
    fps = clip.fps
    foot_z, low_z, low_body = lowest_points(clip.body_pos_w.to(torch.float64), clip.body_quat_w.to(torch.float64))
    foot_z = torch.where(ok, foot_z, torch.zeros_like(foot_z))
    low_z = torch.where(ok, low_z, torch.zeros_like(low_z))
    issues = []
    min_frames = max(1, int(math.ceil(config.penetration_min_duration * fps - 1e-9)))
    for depth, sev in ((config.penetration_depth, FAIL), (config.penetration_warn_depth, WARN)):
        below = foot_z < -depth
        n = int(below.sum())
        if n >= min_frames:
            runs = _runs(below)
            t = int(foot_z.argmin())
            issues.append(_issue(
                config, "ground_penetration", sev,
                f"lowest foot-sole point down to {float(foot_z[t]):+.3f} m (frame {t}); below -{depth:.3f} m in "
                f"{n} frames ({_seconds(n, fps)}) at {format_frames(runs)}",
                runs, min_z=float(foot_z[t]), frames_below=n,
            ))
            break  # the warning level is implied by the failure
    all_z = torch.minimum(foot_z, low_z)
    below = low_z < -config.body_penetration_depth
    n = int(below.sum())
    if n >= min_frames:
        runs = _runs(below)
        t = int(torch.where(below, low_z, torch.full_like(low_z, math.inf)).argmin())
        bodies = sorted({g1.BODY_NAMES[int(b)] for b in low_body[below].unique()})
        issues.append(_issue(
            config, "body_penetration", WARN,
            f"non-foot bodies down to {float(low_z[t]):+.3f} m below the floor ({g1.BODY_NAMES[int(low_body[t])]}, frame {t}); "
            f"below -{config.body_penetration_depth:.3f} m in {n} frames ({_seconds(n, fps)}) at {format_frames(runs)}; "
            f"bodies: {', '.join(bodies[:6])}{' ...' if len(bodies) > 6 else ''}",
            runs, min_z=float(low_z[t]), bodies=bodies,
        ))
    above = (all_z > config.floating_height) & ok
    runs = [r for r in _runs(above) if (r[1] - r[0]) / fps > config.floating_min_duration]
    if runs:
        longest = max(runs, key=lambda r: r[1] - r[0])
        seg = all_z[longest[0]:longest[1]]
        issues.append(_issue(
            config, "floating", FAIL,
            f"whole body above {config.floating_height:.2f} m for {_seconds(longest[1] - longest[0], fps)} without a break "
            f"(lowest point {float(seg.min()):.3f}-{float(seg.max()):.3f} m, frames {longest[0]}-{longest[1] - 1}); "
            f"longer than {config.floating_min_duration:.2f} s of flight at {format_frames(runs)}",
            runs, longest_s=(longest[1] - longest[0]) / fps, min_height=float(seg.min()),
        ))
    return issues


def _check_velocities(clip: MotionClip, config: QCConfig, ok: Tensor) -> list[QCIssue]:
    issues = []
    qd = clip.joint_vel.to(torch.float64).abs()
    qd[~ok] = 0.0
    if clip.padded_joints:
        qd[:, list(clip.padded_joints)] = 0.0
    limit = torch.as_tensor(g1.VELOCITY_LIMIT, dtype=torch.float64) * config.joint_vel_limit_scale
    limit = limit.clamp_max(config.joint_vel_abs_cap)
    over = qd > limit
    for j in torch.nonzero(over.any(dim=0)).flatten().tolist():
        runs = _runs(over[:, j])
        t = int(qd[:, j].argmax())
        issues.append(_issue(
            config, "joint_velocity", FAIL,
            f"{g1.JOINT_NAMES[j]} moves at up to {float(qd[t, j]):.1f} rad/s (frame {t}); limit {float(limit[j]):.1f} rad/s "
            f"({config.joint_vel_limit_scale:g} x motor limit {g1.VELOCITY_LIMIT[j]:g}) exceeded at {format_frames(runs)}",
            runs, joint=g1.JOINT_NAMES[j], max_vel=float(qd[t, j]),
        ))
    for what, vel, cap, unit in (
        ("linear speed", clip.body_lin_vel_w[:, 0], config.root_lin_vel_max, "m/s"),
        ("angular speed", clip.body_ang_vel_w[:, 0], config.root_ang_vel_max, "rad/s"),
    ):
        speed = vel.to(torch.float64).norm(dim=-1)
        speed[~ok] = 0.0
        over = speed > cap
        if bool(over.any()):
            runs = _runs(over)
            t = int(speed.argmax())
            issues.append(_issue(
                config, "root_velocity", FAIL,
                f"pelvis {what} up to {float(speed[t]):.1f} {unit} (frame {t}) > {cap:g} {unit} at {format_frames(runs)}",
                runs, quantity=what, max=float(speed[t]),
            ))
    return issues


def check_clip(clip: MotionClip, config: QCConfig = QCConfig()) -> QCReport:
    """Every per-clip check (all but near-duplicates) on one preprocessed clip."""
    report = QCReport(clip.name, source_path=clip.source_path)
    issues, ok = _check_finite(clip, config)
    if clip.duration < config.min_duration:
        issues.append(_issue(
            config, "too_short", FAIL,
            f"{clip.duration:.2f} s ({clip.num_frames} frames at {clip.fps:g} fps) < minimum {config.min_duration:g} s",
            ((0, clip.num_frames),), duration=clip.duration,
        ))
    if clip.num_frames > 0 and bool(ok.any()):
        issues += _check_joint_limits(clip, config, ok)
        issues += _check_floor(clip, config, ok)
        issues += _check_velocities(clip, config, ok)
    report.issues = issues
    return report


# ---------------------------------------------------------------------------------------------
# Near-duplicates
# ---------------------------------------------------------------------------------------------
_FEATURE_NAMES = g1.JOINT_NAMES + ("root_height", "pelvis_tilt_x", "pelvis_tilt_y")


def _features(clip: MotionClip) -> tuple[Tensor, Tensor]:
    """Frame-invariant features [T, D] and the mask [D] of features the clip really has."""
    x = torch.cat([clip.joint_pos, clip.root_pos[:, 2:3], clip.gravity_b[:, :2]], dim=-1).to(torch.float32)
    valid = torch.ones(x.shape[1], dtype=torch.bool)
    if clip.padded_joints:
        valid[list(clip.padded_joints)] = False
    return x, valid


def _match(a: Tensor, b: Tensor, valid: Tensor, stride: int, width: int, config: QCConfig):
    """Best alignment of a inside b: (shift, overlap frames, worst feature, its RMS) or None."""
    ta, tb = a.shape[0], b.shape[0]
    span = min((width - 1) * stride + 1, ta, tb)
    w_idx = torch.arange(0, span, stride)
    a0 = max(0, (ta - span) // 2)  # probe from the middle of a
    probe = a[a0 + w_idx][:, valid]  # [W, D]
    offsets = tb - span + 1
    cols = b[:, valid]
    # windows of b at every offset: [O, W, D]
    win = cols[torch.arange(offsets)[:, None] + w_idx[None, :]]
    msq = ((win - probe) ** 2).mean(dim=1).amax(dim=1)  # worst feature's mean square per offset
    shifts = torch.arange(offsets) - a0  # b index = a index + shift
    overlap = torch.clamp(tb - shifts, max=ta) - torch.clamp(-shifts, min=0)
    cand = torch.nonzero((msq <= config.duplicate_tolerance**2) & (overlap >= config.duplicate_min_overlap * ta)).flatten()
    if cand.numel() == 0:
        return None
    best = None
    # Verify the best few candidate offsets over the whole overlap.
    for o in cand[torch.argsort(msq[cand])][:5].tolist():
        shift = o - a0
        start, stop = max(0, -shift), min(ta, tb - shift)
        idx = torch.arange(start, stop, max(1, stride // 2))
        rms = ((a[idx][:, valid] - b[idx + shift][:, valid]) ** 2).mean(dim=0).sqrt()
        worst = float(rms.max())
        if worst <= config.duplicate_tolerance and (best is None or worst < best[3]):
            feat = [n for n, v in zip(_FEATURE_NAMES, valid.tolist()) if v][int(rms.argmax())]
            best = (shift, (start, stop), feat, worst)
    return best


def find_duplicates(clips: Sequence[MotionClip], config: QCConfig = QCConfig()) -> dict[int, tuple[int, QCIssue]]:
    """``{index of duplicate: (index of the clip it duplicates, issue)}`` over ``clips``."""
    feats = [_features(c) for c in clips]
    usable = [
        i for i, c in enumerate(clips)
        if c.num_frames >= 2 and bool(torch.isfinite(feats[i][0]).all())
    ]
    if len(usable) < 2:
        return {}
    tol = config.duplicate_tolerance
    # Cheap necessary condition for every pair: |mean(a_probe) - mean(b_window)| <= RMS <= tol, and
    # a window's mean lies within b's range.
    mins = torch.stack([feats[i][0].amin(dim=0) for i in usable])
    maxs = torch.stack([feats[i][0].amax(dim=0) for i in usable])
    probes = []
    for i in usable:
        c = clips[i]
        stride = max(1, int(round(c.fps / config.duplicate_rate)))
        width = max(2, int(round(config.duplicate_window * config.duplicate_rate)))
        span = min((width - 1) * stride + 1, c.num_frames)
        a0 = max(0, (c.num_frames - span) // 2)
        probes.append(feats[i][0][a0:a0 + span:stride].mean(dim=0))
    means = torch.stack(probes)
    valid = torch.stack([feats[i][1] for i in usable])
    lengths = torch.tensor([clips[i].num_frames for i in usable])
    rates = torch.tensor([float(clips[i].fps) for i in usable])
    pairs = []
    for a0 in range(0, len(usable), 256):  # blocks of probes keep memory at 256 x N x D
        a1 = min(a0 + 256, len(usable))
        m = means[a0:a1, None]
        inside = (m >= mins[None] - tol) & (m <= maxs[None] + tol)  # [a, B, D]
        inside |= ~(valid[a0:a1, None] & valid[None])
        ok = inside.all(dim=-1)
        ok &= lengths[None, :] >= config.duplicate_min_overlap * lengths[a0:a1, None]
        ok &= (rates[None, :] - rates[a0:a1, None]).abs() < 1e-6
        ok[torch.arange(a1 - a0), torch.arange(a0, a1)] = False
        pairs += (torch.nonzero(ok) + torch.tensor([a0, 0])).tolist()

    found: dict[int, tuple[int, QCIssue]] = {}
    for ai, bi in pairs:
        i, j = usable[ai], usable[bi]
        a, b = clips[i], clips[j]
        stride = max(1, int(round(a.fps / config.duplicate_rate)))
        width = max(2, int(round(config.duplicate_window * config.duplicate_rate)))
        m = _match(feats[i][0], feats[j][0], valid[ai] & valid[bi], stride, width, config)
        if m is None:
            continue
        shift, (start, stop), feat, worst = m
        # a lies inside b: the shorter clip is the duplicate; for equal coverage, the later one.
        if a.num_frames < b.num_frames:
            dup, orig = i, j
        else:
            dup, orig = max(i, j), min(i, j)
        if dup in found or found.get(orig, (None,))[0] == dup:
            continue
        da, db = (start, stop), (start + shift, stop + shift)  # frames in a, in b
        if dup != i:
            da, db = db, da
        issue = _issue(
            config, "duplicate", FAIL,
            f"near-duplicate of {clips[orig].name!r} ({clips[orig].source_path}): its frames {da[0]}-{da[1] - 1} match "
            f"frames {db[0]}-{db[1] - 1} there (worst per-feature RMS {worst:.4f} on {feat}, tolerance {tol:g})",
            (da,), duplicate_of=clips[orig].name, duplicate_of_index=orig, shift=db[0] - da[0], rms=worst,
        )
        found[dup] = (orig, issue)
    return found


def check_clips(clips: Sequence[MotionClip], config: QCConfig = QCConfig()) -> list[QCReport]:
    """:func:`check_clip` on each clip plus near-duplicate detection across them."""
    reports = [check_clip(c, config) for c in clips]
    if config.check_duplicates:
        for dup, (_, issue) in sorted(find_duplicates(clips, config).items()):
            reports[dup].issues.append(issue)
    return reports


def filter_clips(clips: Sequence[MotionClip], config: QCConfig = QCConfig()) -> tuple[list[MotionClip], list[QCReport]]:
    """(clips that pass, reports for all); every dropped clip is logged with its reasons."""
    reports = check_clips(clips, config)
    kept = []
    for clip, rep in zip(clips, reports):
        if rep.passed:
            kept.append(clip)
        else:
            logger.warning("dropping motion clip %r (%s): %s", clip.name, clip.source_path,
                           "; ".join(f"{i.code}: {i.message}" for i in rep.failures))
    if len(kept) < len(clips):
        logger.info("motion QC kept %d of %d clips", len(kept), len(clips))
    return kept, reports
