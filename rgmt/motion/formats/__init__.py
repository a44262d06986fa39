"""Readers for the motion-file formats rgmt accepts, and format detection.

Every reader has the signature ``reader(path, fps=None) -> list[RawMotion]`` and returns motions in
rgmt's conventions (29 joints in JOINT_NAMES order, unit wxyz quaternions made sign-continuous,
float64 CPU tensors). ``fps`` overrides the file's own rate (the file's is kept in
``meta["stored_fps"]``). Bad files raise :class:`~rgmt.motion.clip.MotionFormatError`.

=================  =======================  ===========================================
format name        files                    reader
=================  =======================  ===========================================
``lafan_csv``      ``*.csv``                :func:`~.lafan_csv.read_lafan_csv`
``mjlab_npz``      ``*.npz`` (qpos-less)    :func:`~.mjlab_npz.read_mjlab_npz`
``holosoma_npz``   ``*.npz`` (36-col qpos)  :func:`~.holosoma_npz.read_holosoma_npz`
``gmr_pkl``        ``*.pkl`` (one dict)     :func:`~.gmr_pickle.read_gmr_pickle`
``phc_joblib``     ``*.pkl`` (dict of clips) :func:`~.phc_joblib.read_phc_joblib`
=================  =======================  ===========================================

Add your own format with :func:`register_reader` (or by putting a reader in :data:`READERS` and
passing ``format=``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from rgmt.errors import UnknownFormatError
from rgmt.motion.clip import MotionFormatError, RawMotion
from rgmt.motion.formats._common import check_readable, decode_names, load_npz, load_pickle_any
from rgmt.motion.formats.gmr_pickle import gmr_from_object, is_gmr_object, read_gmr_pickle
from rgmt.motion.formats.holosoma_npz import read_holosoma_npz
from rgmt.motion.formats.lafan_csv import read_lafan_csv
from rgmt.motion.formats.mjlab_npz import read_mjlab_npz
from rgmt.motion.formats.phc_joblib import is_phc_object, phc_from_object, read_phc_joblib

__all__ = [
    "READERS",
    "Reader",
    "read_motion_file",
    "detect_format",
    "register_reader",
    "read_lafan_csv",
    "read_mjlab_npz",
    "read_holosoma_npz",
    "read_gmr_pickle",
    "read_phc_joblib",
    "MotionFormatError",
    "UnknownFormatError",
    "supported_extensions",
]

Reader = Callable[..., "list[RawMotion]"]

READERS: dict[str, Reader] = {
    "lafan_csv": read_lafan_csv,
    "mjlab_npz": read_mjlab_npz,
    "holosoma_npz": read_holosoma_npz,
    "gmr_pkl": read_gmr_pickle,
    "phc_joblib": read_phc_joblib,
}

PICKLE_EXTENSIONS = (".pkl", ".pickle", ".joblib")
# Extensions claimed by user-registered formats (checked before the built-in rules).
_USER_EXTENSIONS: dict[str, str] = {}


def register_reader(name: str, reader: Reader, extensions: tuple[str, ...] | list[str] = ()) -> None:
    """Add (or replace) a format. ``extensions`` (e.g. ``(".bvh",)``) route files to it by suffix."""
    READERS[name] = reader
    for ext in extensions:
        ext = ext.lower() if ext.startswith(".") else "." + ext.lower()
        _USER_EXTENSIONS[ext] = name


def _npz_format(path: Path) -> str:
    data = load_npz(path)
    jp = data.get("joint_pos")
    if jp is not None and jp.ndim == 2:
        if "joint_names" in data:
            n = len(decode_names(path, data["joint_names"], "joint_names"))
            if jp.shape[1] == n + 7:
                return "holosoma_npz"
        elif jp.shape[1] == 36:
            return "holosoma_npz"
    return "mjlab_npz"


def _pickle_format(path: Path, obj) -> str:
    if is_gmr_object(obj):
        return "gmr_pkl"
    if is_phc_object(obj):
        return "phc_joblib"
    if isinstance(obj, dict):
        keys = ", ".join(map(str, list(obj.keys())[:12]))
        raise UnknownFormatError(
            path,
            "pickle is neither a GMR dict (needs 'root_pos' and 'dof_pos') nor a PHC dict of clips "
            f"(each with 'root_trans_offset' and 'dof'); top-level keys: {keys or 'none'}",
        )
    raise UnknownFormatError(path, f"pickle holds a {type(obj).__name__}, expected a dict (GMR or PHC format)")


def detect_format(path: str | Path) -> str:
    """The format name for a file, by extension and (for .npz/.pkl) content."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext in _USER_EXTENSIONS:
        return _USER_EXTENSIONS[ext]
    check_readable(path)
    if ext == ".csv":
        return "lafan_csv"
    if ext == ".npz":
        return _npz_format(path)
    if ext in PICKLE_EXTENSIONS:
        return _pickle_format(path, load_pickle_any(path))
    raise unknown_extension(path)


def unknown_extension(path: str | Path) -> UnknownFormatError:
    """The error for a file whose extension no reader claims (what :func:`detect_format` raises)."""
    ext = Path(path).suffix.lower()
    return UnknownFormatError(
        path, f"unknown extension {ext or '(none)'!r} for a motion file",
        f"give a {', '.join(supported_extensions())} file, or add a reader for it (rgmt.motion.formats.register_reader)",
    )


def supported_extensions() -> list[str]:
    """The file extensions rgmt reads motions from: the built-in ones, then the registered ones."""
    return [".csv", ".npz", *PICKLE_EXTENSIONS, *sorted(set(_USER_EXTENSIONS) - {".csv", ".npz", *PICKLE_EXTENSIONS})]


def read_motion_file(path: str | Path, fps: float | None = None, format: str | None = None) -> list[RawMotion]:
    """Read every motion in ``path``; ``format`` (a key of :data:`READERS`) skips detection."""
    path = Path(path)
    if format is not None:
        if format not in READERS:
            raise UnknownFormatError(path, f"unknown format {format!r}", f"give one of: {', '.join(sorted(READERS))}")
        return READERS[format](path, fps=fps)
    ext = path.suffix.lower()
    if ext in PICKLE_EXTENSIONS and ext not in _USER_EXTENSIONS:
        # Load once and dispatch on content (unless the user replaced a built-in pickle reader).
        check_readable(path)
        obj = load_pickle_any(path)
        fmt = _pickle_format(path, obj)
        if fmt == "gmr_pkl" and READERS.get(fmt) is read_gmr_pickle:
            return gmr_from_object(path, obj, fps)
        if fmt == "phc_joblib" and READERS.get(fmt) is read_phc_joblib:
            return phc_from_object(path, obj, fps)
        return READERS[fmt](path, fps=fps)
    return READERS[detect_format(path)](path, fps=fps)
