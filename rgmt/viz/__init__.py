"""Visualisation: offscreen frames and videos of tracking rollouts (reference drawn as a ghost).

The names below live in :mod:`rgmt.viz.render` and are loaded on first use, so that
``python -m rgmt.viz.render`` runs the module cleanly as a script.
"""

from __future__ import annotations

__all__ = ["RolloutRenderer", "gl_available", "gl_backend", "gl_unavailable_reason", "record_rollout", "write_video"]


def __getattr__(name: str):
    if name in __all__:
        from rgmt.viz import render

        return getattr(render, name)
    raise AttributeError(f"module 'rgmt.viz' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
