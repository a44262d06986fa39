"""Named motion sets in one JSON file: ``splits/lafan1_walk.json:train`` names a training set.

A split is what a generalisation claim rests on, so it lives in a file that the training run,
the validation curve and the evaluation all read, instead of being retyped as file lists::

    {"root": "../../../shared/lafan1_g1",          # relative to this file's folder (or absolute)
     "sets": {"train": ["walk1_subject1.csv", ...],
              "validation": ["walk2_subject3.csv", "walk3_subject3.csv[0:3000]"]}}

Entries are motion paths relative to ``root`` and may carry a frame range (``[START:END]``,
:mod:`rgmt.motion.selection`). Wherever a motion path is accepted, ``FILE.json:SET`` expands to the
set's entries; a missing set, a malformed file or an entry that does not exist is an error that
names the file.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from rgmt.errors import MissingFileError, MotionFileError

_SET_SPEC = re.compile(r"^(?P<path>.+\.json):(?P<name>[A-Za-z0-9_.-]+)$")


_LAYOUT = 'a motion-set file holds {"root": FOLDER, "sets": {NAME: [motion paths]}}'


class MotionSetError(MotionFileError):
    """A motion-set file that cannot be read as one: ``MotionSetError(path, problem, hint)``
    (a :class:`~rgmt.errors.MotionFileError`, so a ValueError reported in one line)."""

    default_hint = _LAYOUT


def is_motion_set_spec(spec) -> bool:
    return isinstance(spec, (str, Path)) and _SET_SPEC.match(str(spec)) is not None


def read_motion_sets(path: str | Path) -> tuple[Path, dict[str, list[str]]]:
    """(root folder, {set name: entries}) of a motion-set file."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "motion-set file does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise MotionSetError(path, f"not valid JSON ({err})") from err
    if not isinstance(data, dict) or not isinstance(data.get("sets"), dict) or not data["sets"]:
        raise MotionSetError(path, "not a motion-set file (no non-empty 'sets' object)")
    for name, entries in data["sets"].items():
        if not isinstance(entries, list) or not entries or not all(isinstance(e, str) and e for e in entries):
            raise MotionSetError(path, f"set {name!r} must be a non-empty list of motion paths")
    root = Path(data.get("root", "."))
    root = Path(os.path.normpath(root if root.is_absolute() else path.parent / root))
    return root, {k: list(v) for k, v in data["sets"].items()}


def expand_motion_set(spec: str | Path) -> list[str]:
    """``FILE.json:SET`` → the set's motion specs with ``root`` applied (each checked to exist)."""
    m = _SET_SPEC.match(str(spec))
    if m is None:
        raise MotionSetError(spec, "not a motion-set reference", "write FILE.json:SET")
    path, name = Path(m["path"]), m["name"]
    root, sets = read_motion_sets(path)
    if name not in sets:
        raise MotionSetError(path, f"no set named {name!r}", f"give one of its sets: {', '.join(sets)}")
    from rgmt.motion.selection import parse_motion_spec

    out = []
    for entry in sets[name]:
        full = str(root / entry)
        target = parse_motion_spec(full).path
        if not target.exists():
            raise MissingFileError(path, f"set {name!r} entry {entry!r} does not exist ({target}; root {root})",
                                   "fix the entry or the file's root folder")
        out.append(full)
    return out


def expand_motion_specs(specs) -> list:
    """Motion specs with every ``FILE.json:SET`` replaced by its entries (others pass through)."""
    if isinstance(specs, (str, Path)):
        specs = [specs]
    out: list = []
    for s in specs:
        out += expand_motion_set(s) if is_motion_set_spec(s) else [s]
    return out
