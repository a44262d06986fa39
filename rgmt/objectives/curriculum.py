"""Curriculum hooks the trainer calls every iteration with the training progress in [0, 1]."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class CurriculumConfig:
    # The paper anneals the fall-recovery assist force linearly to a negligible level.
    assist_start: float = 1.0
    assist_end: float = 0.0
    assist_end_progress: float = 0.8  # reached at 80 % of training, then held


def linear_anneal(progress: float, start: float, end: float, end_progress: float) -> float:
    t = min(1.0, max(0.0, progress / max(end_progress, 1e-9)))
    return start + (end - start) * t


class AssistForceCurriculum:
    """Anneals ``env.set_assist_scale`` (the factor on the U[0, 200] N upward assist force)."""

    def __init__(self, cfg: CurriculumConfig | None = None):
        self.cfg = cfg or CurriculumConfig()
        self.scale = self.cfg.assist_start

    def update(self, progress: float, env) -> dict[str, float]:
        c = self.cfg
        self.scale = linear_anneal(progress, c.assist_start, c.assist_end, c.assist_end_progress)
        env.set_assist_scale(self.scale)
        return {"curriculum/assist_scale": self.scale}

    def state_dict(self) -> dict:
        return {"scale": self.scale, "config": asdict(self.cfg)}

    def load_state_dict(self, state: dict) -> None:
        self.scale = float(state["scale"])
