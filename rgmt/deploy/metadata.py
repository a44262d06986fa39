"""The contract between an exported policy and whoever runs it: ``PolicyMetadata``.

``recipes/export_onnx.py`` stores it as JSON in the ONNX file's metadata (key ``"rgmt"``) and in
a ``policy.json`` beside it, so a runner needs nothing but the file to know the joint order, the
PD gains and limits the policy was trained with, how actions become joint targets, and how the
observation is laid out.

Control law (per control step of ``control_dt``, ``decimation`` physics steps)::

    q_target = q_ref + action_scale * clip(action, -action_clip, action_clip)

with ``q_ref`` the reference joint positions of the current frame; position actuators with the
listed ``kp``/``kd`` track ``q_target``.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path

from rgmt.errors import CheckpointError, brief, require_file

METADATA_KEY = "rgmt"
FORMAT_VERSION = 1

# Observation layouts (name, size) in the order the inputs concatenate them (rgmt.keys).
PROPRIO_LAYOUT = (
    ("projected_gravity_b", 3),  # gravity direction (0, 0, -1) in the pelvis frame
    ("base_ang_vel_b", 3),  # pelvis angular velocity in the pelvis frame (MuJoCo qvel[3:6])
    ("joint_pos_minus_default", 29),  # q - default_joint_pos
    ("joint_vel", 29),  # qdot
    ("last_action", 29),  # the previous policy output after clipping to ±action_clip, zeros after a reset
)
COMMAND_LAYOUT = (
    ("ref_root_lin_vel_b", 3),  # reference pelvis linear velocity in the reference pelvis frame
    ("ref_root_ang_vel_b", 3),  # reference pelvis angular velocity in the reference pelvis frame
    ("ref_gravity_b", 3),  # gravity direction in the reference pelvis frame
    ("ref_joint_pos", 29),  # reference joint positions
)
# Input actor_ref_root_orientation (only where uses_ref_root_orientation): R = R(q_root)^T R(q_ref_root),
# the reference pelvis orientation in the robot pelvis frame. Both quaternions must share one world
# frame: on a robot, the IMU's yaw aligned with the reference's at the start.
REF_ROOT_ORIENTATION_LAYOUT = (
    ("R_col0", 3),  # first column of R
    ("R_col1", 3),  # second column of R
)


class MetadataError(CheckpointError):
    """Missing or inconsistent policy metadata: ``MetadataError(source, problem)`` (a
    :class:`~rgmt.errors.CheckpointError`, so a ValueError a recipe reports in one line)."""

    default_hint = "export the policy with recipes/export_onnx.py"


@dataclass
class PolicyMetadata:
    joint_names: list[str]
    kp: list[float]
    kd: list[float]
    effort_limit: list[float]
    default_joint_pos: list[float]
    action_scale: list[float]
    action_clip: float
    history_length: int  # K + 1 frames of actor_proprio, oldest first
    history_padding: str  # "same": after a reset the history repeats the first observation
    window_half_length: int  # L: command window of 2L + 1 frames, index L = now
    lookahead: int | None  # None: offline window; k: offsets > k masked (streaming)
    control_dt: float
    physics_dt: float
    decimation: int
    inputs: dict[str, list]  # input name -> shape (first axis "batch")
    uses_mask: bool
    uses_ref_root_orientation: bool = False  # the heading-error input (REF_ROOT_ORIENTATION_LAYOUT)
    proprio_layout: list = field(default_factory=lambda: [list(x) for x in PROPRIO_LAYOUT])
    command_layout: list = field(default_factory=lambda: [list(x) for x in COMMAND_LAYOUT])
    model_file: str = "scene_g1.xml"
    # what the evaluation metrics compare (rgmt.evaluation.metrics)
    root_body: str = "pelvis"
    keypoint_bodies: list[str] = field(default_factory=list)
    fall_height_threshold: float = 0.2
    # The training env clamps start joint positions into these (its soft joint limits), so a
    # runner that starts from a reference state does the same to reproduce it; None: no clamp.
    start_joint_lower: list[float] | None = None
    start_joint_upper: list[float] | None = None
    observation_noise: str = "none at deployment (training added uniform noise to actor_proprio)"
    training: dict = field(default_factory=dict)
    format_version: int = FORMAT_VERSION

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @classmethod
    def from_dict(cls, data: dict, source="metadata") -> "PolicyMetadata":
        if data.get("format_version") != FORMAT_VERSION:
            raise MetadataError(source, f"format_version {data.get('format_version')!r}, this rgmt reads {FORMAT_VERSION}")
        names = {f.name for f in fields(cls)}
        required = [f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING]
        missing = [k for k in required if k not in data]
        if missing:
            raise MetadataError(source, f"missing fields {missing}")
        meta = cls(**{k: v for k, v in data.items() if k in names})
        n = len(meta.joint_names)
        for k in ("kp", "kd", "effort_limit", "default_joint_pos", "action_scale"):
            if len(getattr(meta, k)) != n:
                raise MetadataError(source, f"{k} has {len(getattr(meta, k))} values for {n} joints")
        return meta

    @classmethod
    def from_json(cls, text: str, source="metadata") -> "PolicyMetadata":
        try:
            return cls.from_dict(json.loads(text), source)
        except json.JSONDecodeError as err:
            raise MetadataError(source, f"metadata is not valid JSON ({err})") from None


def read_metadata(onnx_path: str | Path) -> PolicyMetadata:
    """Metadata of an exported policy: from the ONNX file itself, else from ``policy.json`` beside it."""
    path = require_file(onnx_path, "policy file")
    try:
        import onnxruntime as ort

        try:
            session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime's own error types: not a model, truncated, ...
            raise MetadataError(path, f"not an ONNX model onnxruntime can load ({brief(err)})") from err
        meta = session.get_modelmeta().custom_metadata_map
        if METADATA_KEY in meta:
            return PolicyMetadata.from_json(meta[METADATA_KEY], path)
    except ImportError:  # pragma: no cover - onnxruntime is a deploy dependency
        pass
    sidecar = path.with_suffix(".json")
    if sidecar.is_file():
        return PolicyMetadata.from_json(sidecar.read_text(), sidecar)
    raise MetadataError(path, f"no {METADATA_KEY!r} metadata in the file and no {sidecar.name} beside it")
