"""Curriculum hooks the trainer calls every iteration with the training progress in [0, 1]."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class CurriculumConfig:
    """How the fall-recovery assist force, the share of recovery starts and the share of latency
    change over training."""

    # The paper anneals the fall-recovery assist force linearly to a negligible level.
    assist_start: float = 1.0
    assist_end: float = 0.0
    assist_end_progress: float = 0.8  # reached at 80 % of training, then held
    # Share of the configured fall-recovery probability (FallRecoveryConfig.probability) in use:
    # 0 until recovery_start_progress, then linear to 1 at recovery_full_progress. The defaults
    # (0, 0) are the paper's: recovery starts at the full probability from the first iteration.
    recovery_start_progress: float = 0.0
    recovery_full_progress: float = 0.0
    # Share of resets that draw a latency (env.action_delay_steps, env.physics_delay_steps,
    # transforms.observation_delay_steps;
    # the others get the range's lower end): 0 until latency_start_progress, then linear to 1 at
    # latency_full_progress. The defaults (0, 0): every reset draws from the start. A release
    # fine-tuned with a full step each way at once lost its tracking (docs/results/robustness.md).
    latency_start_progress: float = 0.0
    latency_full_progress: float = 0.0


def linear_anneal(progress: float, start: float, end: float, end_progress: float) -> float:
    t = min(1.0, max(0.0, progress / max(end_progress, 1e-9)))
    return start + (end - start) * t


def linear_ramp(progress: float, start_progress: float, full_progress: float) -> float:
    """0 before ``start_progress``, 1 from ``full_progress``, linear between."""
    if progress >= full_progress:
        return 1.0
    if progress < start_progress:
        return 0.0
    return (progress - start_progress) / max(full_progress - start_progress, 1e-9)


class FallRecoveryCurriculum:
    """Anneals the upward assist force (``env.set_assist_scale``, the factor on U[0, 200] N),
    phases in fall-recovery starts (``env.set_recovery_scale``, the factor on their probability)
    and latency (``set_latency_scale`` of the env and of every transform that has it, such as
    :class:`~rgmt.transforms.ObservationDelay`).

    Why the phase-in exists: a recovery episode lasts its whole 3 s window while an early tracking
    episode falls within ~0.6 s, so at the paper's 15 % of resets recovery episodes take ~37 % of
    a small run's samples (measured with the cpu preset) before the policy can track at all.
    """

    def __init__(self, cfg: CurriculumConfig | None = None):
        self.cfg = cfg or CurriculumConfig()
        self.scale = self.cfg.assist_start
        self.recovery_scale = linear_ramp(0.0, self.cfg.recovery_start_progress, self.cfg.recovery_full_progress)
        self.latency_scale = linear_ramp(0.0, self.cfg.latency_start_progress, self.cfg.latency_full_progress)

    def update(self, progress: float, env, transform=None) -> dict[str, float]:
        """Set this progress's scales on ``env`` and on the parts of ``transform`` (a transform or a
        ``Compose``, e.g. the training env's ``.transform``) that take a latency scale."""
        c = self.cfg
        self.scale = linear_anneal(progress, c.assist_start, c.assist_end, c.assist_end_progress)
        self.recovery_scale = linear_ramp(progress, c.recovery_start_progress, c.recovery_full_progress)
        self.latency_scale = linear_ramp(progress, c.latency_start_progress, c.latency_full_progress)
        env.set_assist_scale(self.scale)
        env.set_recovery_scale(self.recovery_scale)
        for part in [env, *(transform.modules() if transform is not None else ())]:  # nested Compose included
            if hasattr(part, "set_latency_scale"):
                part.set_latency_scale(self.latency_scale)
        return {"curriculum/assist_scale": self.scale, "curriculum/recovery_scale": self.recovery_scale,
                "curriculum/latency_scale": self.latency_scale}

    def state_dict(self) -> dict:
        return {"scale": self.scale, "recovery_scale": self.recovery_scale, "latency_scale": self.latency_scale,
                "config": asdict(self.cfg)}

    def load_state_dict(self, state: dict) -> None:
        self.scale = float(state["scale"])
        self.recovery_scale = float(state.get("recovery_scale", 1.0))
        self.latency_scale = float(state.get("latency_scale", 1.0))


AssistForceCurriculum = FallRecoveryCurriculum  # the name before recovery starts were phased in
