"""Reading an rgmt checkpoint file, with nothing above torch imported: what both the training
stack and :func:`rgmt.load_policy` (which must not build an env) read checkpoints with."""

from __future__ import annotations

from pathlib import Path

import torch

from rgmt.errors import CheckpointError, brief, require_file


def load_checkpoint(path: str | Path, map_location="cpu", require: tuple[str, ...] = ()) -> dict:
    """The dict a checkpoint file holds, with the entries ``require`` names.

    The user's mistakes are :mod:`rgmt.errors` errors naming the file, so a recipe reports them in
    one line: a path that does not exist (:class:`~rgmt.errors.MissingFileError`, a
    FileNotFoundError) or is a folder, and a file that is not a torch checkpoint or not rgmt's
    (:class:`~rgmt.errors.CheckpointError`, a ValueError)."""
    path = require_file(path, "checkpoint")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as err:  # not a torch file, truncated, another format (JSON, ONNX, ...)
        raise CheckpointError(path, f"not a readable torch checkpoint ({brief(err)})") from err
    if not isinstance(ckpt, dict):
        raise CheckpointError(path, f"not an rgmt checkpoint (it holds a {type(ckpt).__name__}, not a dict)")
    missing = [k for k in require if k not in ckpt]
    if missing:
        raise CheckpointError(path, f"not an rgmt training checkpoint (no {' or '.join(map(repr, missing))} entry)")
    return ckpt
