"""Atomic checkpoints: a run can be killed at any moment and still resume from the last file."""

from __future__ import annotations

import hashlib
import os
import random
from pathlib import Path

import numpy as np
import torch

from rgmt.checkpoint_io import load_checkpoint  # noqa: F401  (re-exported: where the training code reads it)


def rng_state() -> dict:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """Write to a temporary file in the same folder, then rename over the target (atomic on POSIX)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def file_sha256(path: str | Path) -> str:
    """The file's sha256: what a release or an average records of the checkpoints it came from."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def training_cost(ckpt: dict) -> tuple[int, float]:
    """(samples collected, training hours) up to a checkpoint: iterations x envs x steps x ranks, and
    the sum of its logged ``perf/iteration_s`` (so evaluation and idle time between sessions are not
    counted)."""
    if "release" in ckpt:  # a released policy (recipes/release.py) carries its cost in its provenance
        return int(ckpt["release"]["samples"]), float(ckpt["release"]["train_hours"])
    cfg = ckpt["config"]
    it = int(ckpt["iteration"])
    samples = it * int(cfg["run"]["num_envs"]) * int(cfg["ppo"]["steps_per_env"]) * int(ckpt.get("world_size", 1))
    times = ckpt.get("history", {}).get("perf/iteration_s", [])
    hours = sum(float(v) for step, v in times if int(step) <= it) / 3600.0
    pre = ckpt.get("pretraining") or {}  # a fine-tuned run (run.init_from) also cost what its start cost
    return samples + int(pre.get("samples", 0)), hours + float(pre.get("hours", 0.0))


def pretraining_record(path: str | Path, ckpt: dict) -> dict:
    """What a fine-tuned run started from: the checkpoint, its motions and what it cost to train."""
    samples, hours = training_cost(ckpt)
    return {"checkpoint": str(path), "iteration": int(ckpt.get("iteration", 0)), "samples": samples, "hours": hours,
            "motions": list(ckpt["config"]["run"].get("motions", [])), "from": ckpt.get("pretraining")}
