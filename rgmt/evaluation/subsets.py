"""Which subset (e.g. mocap / video-derived / ground-interaction) each evaluated clip belongs to.

The paper reports success and E_MPJPE per motion source (its Table (a)). A subset is given either

* by **folder**: ``--motions data/mocap data/video`` or a root with one folder per subset; the
  subset of a clip is the first folder below the root it was found under (files directly in a
  root belong to the subset named after the root folder); or
* by a **manifest**, a JSON file ``{"subset": ["file name, clip name or glob", ...], ...}``.

Nothing is guessed silently: with a manifest, a clip matching no entry is reported under
``"unassigned"`` (and :func:`assign_subsets` returns which), a clip matching two subsets is an
error, and entries that match no clip are returned as warnings.
"""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path
from typing import Sequence

from rgmt.errors import FileError

UNASSIGNED = "unassigned"


class ManifestError(FileError, ValueError):
    """A subset manifest that cannot be read or is ambiguous: ``ManifestError(path, problem, hint)``
    (a :class:`~rgmt.errors.UserError`, so a recipe reports it in one line)."""

    default_hint = 'a manifest holds {"subset name": ["file name, clip name or glob", ...]}'


def read_manifest(path: str | Path) -> dict[str, list[str]]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ManifestError(path, "manifest not found", "check the path") from None
    except json.JSONDecodeError as err:
        raise ManifestError(path, f"not valid JSON ({err})") from None
    if not isinstance(data, dict) or not all(isinstance(v, list) and all(isinstance(x, str) for x in v) for v in data.values()):
        raise ManifestError(path, 'expected {"subset name": ["file name, clip name or glob", ...], ...}')
    return {str(k): list(v) for k, v in data.items()}


def _matches(pattern: str, name: str, source: str) -> bool:
    p = Path(source)
    candidates = (name, p.name, p.stem, source)
    return any(fnmatch.fnmatchcase(c, pattern) for c in candidates)


def subsets_from_manifest(clips: Sequence, manifest: dict[str, list[str]], path="manifest") -> tuple[list[str], list[str]]:
    """Subset per clip (``ClipInfo``-like: ``name``, ``source_path``) and the manifest entries that
    matched nothing."""
    used: set[tuple[str, str]] = set()
    out = []
    for c in clips:
        hits = [(s, p) for s, pats in manifest.items() for p in pats if _matches(p, c.name, c.source_path)]
        names = sorted({s for s, _ in hits})
        if len(names) > 1:
            raise ManifestError(path, f"clip {c.name!r} ({c.source_path}) matches several subsets: {names}",
                                "make each clip match one subset's entries")
        used.update(hits)
        out.append(names[0] if names else UNASSIGNED)
    unmatched = [f"{s}: {p}" for s, pats in manifest.items() for p in pats if (s, p) not in used]
    return out, unmatched


def subsets_from_folders(clips: Sequence, roots: Sequence[str | Path]) -> list[str]:
    """Subset per clip from the folder layout below the given ``--motions`` roots; a motion-set
    root (``split.json:validation``, :mod:`rgmt.motion.motion_sets`) names its clips' subset."""
    from rgmt.motion.motion_sets import expand_motion_set, is_motion_set_spec
    from rgmt.motion.selection import parse_motion_spec

    named: dict[Path, str] = {}
    for r in roots:
        if is_motion_set_spec(r):
            for entry in expand_motion_set(r):
                named.setdefault(parse_motion_spec(entry).path.resolve(), str(r).rsplit(":", 1)[1])
    resolved = [Path(r).resolve() for r in roots if not is_motion_set_spec(r)]
    out = []
    for c in clips:
        src = Path(c.source_path).resolve() if c.source_path else None
        subset = named.get(src)
        if subset is not None:
            out.append(subset)
            continue
        for root in resolved:
            if src is None:
                break
            if root.is_file() and src == root:
                subset = root.parent.name
                break
            if root.is_dir() and root in src.parents:
                rel = src.relative_to(root)
                subset = rel.parts[0] if len(rel.parts) > 1 else root.name
                break
        out.append(subset or UNASSIGNED)
    return out


def assign_subsets(clips: Sequence, manifest: str | Path | None = None, roots: Sequence[str | Path] = ()) -> tuple[list[str], list[str]]:
    """``(subset per clip, warnings)``: by manifest if given, else by folder."""
    if manifest is not None:
        return subsets_from_manifest(clips, read_manifest(manifest), manifest)
    return subsets_from_folders(clips, roots), []
