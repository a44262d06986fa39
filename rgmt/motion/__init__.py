"""Motion data: files → RawMotion → MotionClip (control rate, FK, command) → MotionLibrary.

Conventions inside rgmt: quaternions wxyz, joints in :data:`rgmt.robot.g1.JOINT_NAMES` order,
world frame z-up with the floor at z = 0, SI units.
"""

from rgmt.motion.bundled import bundled_clip_names, bundled_library_clips, bundled_motions, write_bundled
from rgmt.motion.clip import MotionClip, MotionFormatError, RawMotion
from rgmt.motion.formats import READERS, detect_format, read_motion_file, register_reader
from rgmt.motion.kinematics import ForwardKinematics, lowest_foot_point
from rgmt.motion.library import MotionLibrary
from rgmt.motion.preprocess import build_clip, expand_motion_paths, load_motion, load_motions
from rgmt.motion.qc import QCConfig, QCIssue, QCReport, check_clip, check_clips, filter_clips
from rgmt.motion.resample import resample

__all__ = [
    "MotionClip",
    "RawMotion",
    "MotionFormatError",
    "READERS",
    "detect_format",
    "read_motion_file",
    "register_reader",
    "ForwardKinematics",
    "lowest_foot_point",
    "MotionLibrary",
    "build_clip",
    "expand_motion_paths",
    "load_motion",
    "load_motions",
    "resample",
    "QCConfig",
    "QCIssue",
    "QCReport",
    "check_clip",
    "check_clips",
    "filter_clips",
    "bundled_clip_names",
    "bundled_motions",
    "bundled_library_clips",
    "write_bundled",
]
