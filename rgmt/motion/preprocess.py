"""Raw motion → MotionClip: resample to the control rate, forward kinematics, velocities, command.

Everything a step of the env or a metric needs from the reference is computed here once, so the
env only gathers (DESIGN.md, performance principles).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from rgmt.errors import MissingFileError
from rgmt.math.quaternion import angular_velocity_from_quats, quat_apply_inverse, quat_make_continuous
from rgmt.motion.clip import MotionClip, MotionFormatError, RawMotion
from rgmt.motion.kinematics import ForwardKinematics
from rgmt.robot import g1

DEFAULT_FPS = 50.0  # control rate: physics 0.005 s x decimation 4
# Stored body positions (BeyondMimic / holosoma NPZ) must match our FK to this tolerance (m).
# 1.5 cm accepts files made with Unitree's older g1_29dof.xml (waist/torso offsets differ by up to
# 1.03 cm, measured on holosoma's OMOMO clip) and still refuses swapped neighbours such as
# ankle_pitch/ankle_roll (1.76 cm apart). The worst deviation is kept in the clip's meta.
BODY_CHECK_TOLERANCE = 0.015

_FK_CACHE: dict[int, ForwardKinematics] = {}


def default_fk() -> ForwardKinematics:
    if 0 not in _FK_CACHE:
        _FK_CACHE[0] = ForwardKinematics(g1.load_model())
    return _FK_CACHE[0]


def finite_difference(x: Tensor, dt: float) -> Tensor:
    """Time derivative along dim 0: central differences inside, one-sided at the ends."""
    if x.shape[0] < 2:
        return torch.zeros_like(x)
    v = torch.empty_like(x)
    v[1:-1] = (x[2:] - x[:-2]) / (2.0 * dt)
    v[0] = (x[1] - x[0]) / dt
    v[-1] = (x[-1] - x[-2]) / dt
    return v


def command_from_reference(root_lin_vel_b: Tensor, root_ang_vel_b: Tensor, gravity_b: Tensor, joint_pos: Tensor) -> Tensor:
    """The paper's command frame g_t (38) = [v_ref (3), ω_ref (3), g_ref (3), q_ref (29)], body frame."""
    return torch.cat([root_lin_vel_b, root_ang_vel_b, gravity_b, joint_pos], dim=-1)


def check_stored_bodies(raw: RawMotion, body_pos: Tensor, body_names: tuple[str, ...]) -> float:
    """Refuse files whose stored bodies are not the bodies our FK says they are (e.g. mis-ordered)."""
    if raw.stored_body_pos is None:
        return 0.0
    stored = raw.stored_body_pos.to(body_pos.dtype)
    names = raw.stored_body_names or body_names[: stored.shape[1]]
    if stored.shape[1] != len(names):
        raise MotionFormatError(raw.source_path, f"{stored.shape[1]} stored bodies but {len(names)} body names")
    index = {n: i for i, n in enumerate(body_names)}
    unknown = [n for n in names if n not in index]
    if unknown:
        raise MotionFormatError(raw.source_path, f"stored bodies not in the G1 model: {unknown}")
    ours = body_pos[:, [index[n] for n in names]]
    err = (ours - stored).norm(dim=-1).amax(dim=0)  # [B] worst frame per body
    bad = [(names[i], float(err[i])) for i in range(len(names)) if err[i] > BODY_CHECK_TOLERANCE]
    if bad:
        hint = ""
        if raw.stored_body_names is None:
            hint = " (the file stores no body names, so rgmt assumes the G1 body order; the stored bodies are in another order or from another model)"
        worst = ", ".join(f"{n}: {e * 100:.1f} cm" for n, e in bad[:6])
        raise MotionFormatError(
            raw.source_path,
            f"stored body positions disagree with forward kinematics of the joint data for {len(bad)} bodies "
            f"(worst frame: {worst}){hint}; refusing a silently mis-ordered or mismatched file",
        )
    return float(err.max())


def build_clip(raw: RawMotion, fps: float = DEFAULT_FPS, fk: ForwardKinematics | None = None) -> MotionClip:
    """Resample ``raw`` to ``fps`` and derive every per-frame reference quantity."""
    from rgmt.motion.resample import resample  # local: readers/resampling live beside this module

    fk = default_fk() if fk is None else fk
    meta = dict(raw.meta)
    if raw.stored_body_pos is not None:
        bp_src, _ = fk(raw.root_pos, raw.root_quat, raw.joint_pos)
        meta["stored_body_max_error_m"] = check_stored_bodies(raw, bp_src, fk.body_names)
    res = resample(raw, fps)
    dt = 1.0 / fps
    root_quat = quat_make_continuous(res.root_quat)
    body_pos, body_quat = fk(res.root_pos, root_quat, res.joint_pos)
    body_quat = quat_make_continuous(body_quat, dim=0)
    body_lin_vel = finite_difference(body_pos, dt)
    body_ang_vel = angular_velocity_from_quats(body_quat, dt, dim=0, frame="world")
    joint_vel = finite_difference(res.joint_pos, dt)
    root_lin_vel_b = quat_apply_inverse(root_quat, body_lin_vel[:, 0])
    root_ang_vel_b = quat_apply_inverse(root_quat, body_ang_vel[:, 0])
    gravity_b = quat_apply_inverse(root_quat, root_quat.new_tensor([0.0, 0.0, -1.0]).expand(res.num_frames, 3))
    command = command_from_reference(root_lin_vel_b, root_ang_vel_b, gravity_b, res.joint_pos)
    f32 = lambda x: x.to(torch.float32).contiguous()  # noqa: E731
    meta.setdefault("source_fps", raw.fps)
    return MotionClip(
        name=raw.name,
        source_format=raw.source_format,
        source_path=raw.source_path,
        fps=float(fps),
        root_pos=f32(res.root_pos),
        root_quat=f32(root_quat),
        joint_pos=f32(res.joint_pos),
        joint_vel=f32(joint_vel),
        body_pos_w=f32(body_pos),
        body_quat_w=f32(body_quat),
        body_lin_vel_w=f32(body_lin_vel),
        body_ang_vel_w=f32(body_ang_vel),
        root_lin_vel_b=f32(root_lin_vel_b),
        root_ang_vel_b=f32(root_ang_vel_b),
        gravity_b=f32(gravity_b),
        command=f32(command),
        padded_joints=tuple(raw.padded_joints),
        source_fps=float(raw.fps),
        meta=meta,
    )


SUPPORTED_SUFFIXES = (".csv", ".npz", ".pkl", ".pickle", ".joblib")


def expand_motion_paths(paths: str | Path | list[str | Path] | tuple) -> list[Path]:
    """Files and folders (searched recursively for supported files) → sorted list of files."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in SUPPORTED_SUFFIXES)
            if not found:
                raise MissingFileError(p, f"folder contains no motion files ({', '.join(SUPPORTED_SUFFIXES)})",
                                       "give the folder that holds them, or the files")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise MissingFileError(p, "motion path does not exist")
    return out


def check_motion_sources(specs) -> None:
    """Every motion source in ``specs`` exists and has an extension rgmt reads, without reading
    any file: what a training run checks before it creates its folder, so a typo or a wrong file
    ends it in a second with a one-line error (:mod:`rgmt.errors`) rather than minutes later.
    Takes what :func:`read_raw_motions` takes; a saved library (``.pt``) only has to exist."""
    from rgmt.errors import require_file
    from rgmt.motion.formats import supported_extensions, unknown_extension
    from rgmt.motion.motion_sets import expand_motion_specs
    from rgmt.motion.selection import parse_motion_spec

    known = set(supported_extensions())
    for spec in map(parse_motion_spec, expand_motion_specs(specs)):
        if spec.path.suffix == ".pt":
            require_file(spec.path, "motion library")
            continue
        for f in expand_motion_paths(spec.path):
            if f.suffix.lower() not in known:
                raise unknown_extension(f)


def read_raw_motions(paths, source_fps: float | None = None, progress: bool = False) -> list[RawMotion]:
    """Every motion in ``paths``: files, folders, files with a frame range ``a.csv[START:END]``
    (:mod:`rgmt.motion.selection`) or named sets ``split.json:train`` (:mod:`rgmt.motion.motion_sets`)."""
    from rgmt.motion.formats import read_motion_file
    from rgmt.motion.motion_sets import expand_motion_specs
    from rgmt.motion.selection import parse_motion_spec, slice_motion

    paths = expand_motion_specs(paths)
    jobs: list[tuple[Path, slice | None]] = []
    for spec in map(parse_motion_spec, paths):
        files = expand_motion_paths(spec.path)
        if spec.frames is not None and (len(files) != 1 or spec.path.is_dir()):
            raise MotionFormatError(spec.path, f"{spec}: a frame range needs one motion file, and this is a folder",
                                    "give the range on a file inside it (FILE.csv[START:END])")
        jobs += [(f, spec.frames) for f in files]
    it = jobs
    if progress and len(jobs) > 1:
        from tqdm.auto import tqdm

        it = tqdm(jobs, desc="reading motions", unit="file")
    out: list[RawMotion] = []
    for f, frames in it:
        raws = read_motion_file(f, fps=source_fps)
        out += raws if frames is None else [slice_motion(r, frames) for r in raws]
    return out


def load_motions(
    paths, fps: float = DEFAULT_FPS, source_fps: float | None = None, progress: bool = False, mirror: bool = False
) -> list[MotionClip]:
    """Every clip in ``paths`` (files or folders, any supported format), ready for the library;
    ``mirror`` adds each clip's left-right mirror image after it (:mod:`rgmt.motion.mirror`)."""
    raws = read_raw_motions(paths, source_fps=source_fps, progress=progress)
    if mirror:
        from rgmt.motion.mirror import with_mirrors

        raws = with_mirrors(raws)
    it = raws
    if progress and len(raws) > 1:
        from tqdm.auto import tqdm

        it = tqdm(raws, desc="kinematics", unit="clip")
    fk = default_fk()
    return [build_clip(r, fps=fps, fk=fk) for r in it]


def load_motion(path: str | Path, fps: float = DEFAULT_FPS, source_fps: float | None = None, clip: str | None = None) -> MotionClip:
    """One clip from one file; ``clip`` picks by name in files that hold several (PHC joblib)."""
    from rgmt.motion.formats import read_motion_file

    raws = read_motion_file(path, fps=source_fps)
    if clip is not None:
        match = [r for r in raws if r.name == clip or r.name.split("/")[-1] == clip]
        if not match:
            raise KeyError(f"{path}: no clip named {clip!r}; clips: {[r.name for r in raws]}")
        raws = match
    if len(raws) != 1:
        raise ValueError(f"{path} holds {len(raws)} clips ({[r.name for r in raws]}); pass clip=NAME or use load_motions")
    return build_clip(raws[0], fps=fps)
