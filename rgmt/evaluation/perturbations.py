"""Named perturbations of the evaluation protocol: what a policy meets on a real robot, one family
at a time, each at a few levels and at the level a deployment should expect (``deploy``).

A :class:`Perturbation` changes the evaluation env (after :func:`~rgmt.training.environment.
evaluation_env_config` has switched everything off) and the evaluation's noise knobs, nothing
else: the segments, seeds, success criterion and metrics stay those of
:mod:`rgmt.evaluation.rollout`, so a perturbed number sits beside the nominal one. Pass one as
``EvaluationConfig(perturbation=...)``.

Families (the ranges are BeyondMimic's training ranges where it has them, as configured in mjlab's
tracking task; the levels are the robustness suite's):

* ``push``: root velocity impulses at uniform 1-3 s intervals, linear ±(0.5, 0.5, 0.2) m/s and
  angular ±(0.52, 0.52, 0.78) rad/s, scaled by the level (0.5 / 1 / 2 / 3; deploy 1);
* ``friction``: the feet's sliding friction (0.3 / 0.6 / 1.0 / 1.6; the model's is 0.6); deploy:
  0.3, the worse end of BeyondMimic's 0.3-1.6 for a walker (both ends are levels);
* ``payload``: kg on the torso at its COM (0 / 3 / 6), with the torso COM offset within
  ±(0.025, 0.05, 0.05) m; deploy 3 kg;
* ``motor``: kp and kd x 0.8 / 1.0 / 1.2, and the torque limits x 0.8 (``torque 0.8``); deploy:
  kp, kd and torque limits each drawn per world within ±10 %;
* ``latency``: sensor-to-torque latency of 5 / 10 ms (``5ms``, ``10ms``: the PD target lands 1 / 2
  physics steps into its control step), and the PD target reaching the motors and the actor
  reading its observations 0 / 1 / 2 control steps late (0 / 20 / 40 ms each way); deploy 10 ms
  each way, as the 20 ms of sensor-to-torque latency they add up to (4 physics steps; users
  report 5-20 ms of DDS jitter on G1 deployments);
* ``sensor``: per-episode gyro bias, IMU tilt and joint-encoder offsets (±0.02 rad) at
  0.5 / 1 / 2 times :class:`~rgmt.transforms.observation_noise.ObservationNoiseConfig`'s offset
  ranges; deploy 1;
* ``command_noise``: the paper's Table I jitter x 0 / 1 / 2 / 5 with the noisy PD anchor; deploy 1.

Families that change the model draw their values per world when the env is built (the env's
domain randomisation with every other range held at the nominal value), so a level with a range
gives each segment its own robot.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from typing import Callable

from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.robot import g1

__all__ = ["Perturbation", "FAMILIES", "family_levels", "perturbation", "combine", "COMBINED", "DEPLOY"]

DEPLOY = "deploy"
COMBINED = "combined"  # every family at its deploy level at once (perturbation(COMBINED))
NOMINAL_FOOT_FRICTION = 0.6  # rgmt/robot/assets/g1.xml, the feet's class
PUSH_LIN = (0.5, 0.5, 0.2)  # m/s, BeyondMimic
PUSH_ANG = (0.52, 0.52, 0.78)  # rad/s, BeyondMimic
TORSO_COM = (0.025, 0.05, 0.05)  # m, BeyondMimic
NEVER = (1e9, 1e9)  # a push interval that never runs out


def _neutral(cfg: G1TrackingEnvConfig) -> G1TrackingEnvConfig:
    """Domain randomisation switched on with every range at the nominal value and no pushes: the
    base each model-changing family sets one part of."""
    cfg = copy.deepcopy(cfg)
    dr = cfg.domain_randomization
    dr.enabled = True
    dr.foot_friction = (NOMINAL_FOOT_FRICTION, NOMINAL_FOOT_FRICTION)
    dr.torso_com_offset = (0.0, 0.0, 0.0)
    dr.mass_scale = dr.kp_scale = dr.kd_scale = dr.effort_scale = dr.armature_scale = (1.0, 1.0)
    dr.torso_added_mass = (0.0, 0.0)
    dr.push_interval_s = NEVER
    return cfg


@dataclass(frozen=True)
class Perturbation:
    """One family at one level: how it changes the evaluation env and the evaluation's knobs."""

    family: str
    level: str  # as reported: "1", "0.3", "deploy", ...
    env: Callable[[G1TrackingEnvConfig], G1TrackingEnvConfig] = field(compare=False, repr=False, default=copy.deepcopy)
    evaluation: dict = field(default_factory=dict, compare=False)  # EvaluationConfig fields
    describe: str = ""
    # the domain-randomisation fields this level sets (the rest stay nominal): what a peer's own
    # simulation (rgmt.evaluation.peers.conditions) changes of its model, and nothing else
    randomizes: dict = field(default_factory=dict, compare=False)

    def apply_env(self, cfg: G1TrackingEnvConfig) -> G1TrackingEnvConfig:
        """A changed copy of the evaluation env config (``cfg`` is not touched)."""
        return self.env(copy.deepcopy(cfg))

    def apply_evaluation(self, cfg):
        """A copy of the :class:`~rgmt.evaluation.rollout.EvaluationConfig` with this family's knobs."""
        return replace(cfg, **self.evaluation) if self.evaluation else cfg


# ------------------------------------------------------------------------------- the families
def _dr(text: str, **fields):
    """A family level that sets ``fields`` of the (neutral) domain randomisation, and its description."""
    def env(cfg):
        cfg = _neutral(cfg)
        for name, value in fields.items():
            setattr(cfg.domain_randomization, name, value)
        return cfg
    return env, text, {}, fields


def _push(scale: float):
    return _dr(f"pushes every 1-3 s, BeyondMimic's ranges x {scale:g}", push_interval_s=(1.0, 3.0),
               push_lin_vel=tuple(scale * v for v in PUSH_LIN), push_ang_vel=tuple(scale * v for v in PUSH_ANG))


def _friction(mu: float):
    return _dr(f"foot friction {mu:g}", foot_friction=(mu, mu))


def _payload(kg: float):
    return _dr(f"{kg:g} kg on the torso, its COM within ±{TORSO_COM} m", torso_added_mass=(kg, kg), torso_com_offset=TORSO_COM)


def _motor(gain: tuple[float, float], effort: tuple[float, float]):
    span = lambda r: f"{r[0]:g}" if r[0] == r[1] else f"{r[0]:g}-{r[1]:g}"  # noqa: E731
    return _dr(f"kp, kd x {span(gain)}, torque limits x {span(effort)}", kp_scale=gain, kd_scale=gain, effort_scale=effort)


def _latency(steps: int):
    def env(cfg):
        cfg.action_delay_steps = (steps, steps)
        return cfg
    return env, f"PD targets and the actor's observations {steps} control step(s) late", {"observation_delay_steps": steps}, {}


def _physics_latency(ms: float, text: str = ""):
    steps = int(round(ms / 1000.0 / g1.PHYSICS_DT))

    def env(cfg):
        cfg.physics_delay_steps = (steps, steps)
        return cfg
    return env, text or f"PD targets {ms:g} ms ({steps} physics steps) after the sensors are read", {}, {}


def _table(entries: dict[str, tuple], family: str, knobs: Callable | None = None) -> dict[str, Perturbation]:
    out = {}
    for level, made in entries.items():
        if knobs is None:
            env, text, evaluation, fields = made
            out[level] = Perturbation(family, level, env=env, evaluation=evaluation, describe=text, randomizes=fields)
        else:
            out[level] = Perturbation(family, level, evaluation=knobs(made), describe=f"{family} x {made:g}")
    return out


def _families() -> dict[str, dict[str, Perturbation]]:
    fam = {
        "push": _table({"0.5": _push(0.5), "1": _push(1.0), "2": _push(2.0), "3": _push(3.0), DEPLOY: _push(1.0)}, "push"),
        "friction": _table({"0.3": _friction(0.3), "0.6": _friction(0.6), "1.0": _friction(1.0), "1.6": _friction(1.6),
                            DEPLOY: _friction(0.3)}, "friction"),
        "payload": _table({"0": _payload(0.0), "3": _payload(3.0), "6": _payload(6.0), DEPLOY: _payload(3.0)}, "payload"),
        "motor": _table({"0.8": _motor((0.8, 0.8), (1.0, 1.0)), "1.0": _motor((1.0, 1.0), (1.0, 1.0)),
                         "1.2": _motor((1.2, 1.2), (1.0, 1.0)), "torque 0.8": _motor((1.0, 1.0), (0.8, 0.8)),
                         DEPLOY: _motor((0.9, 1.1), (0.9, 1.1))}, "motor"),
        "latency": _table({"0": _latency(0), "5ms": _physics_latency(5.0), "10ms": _physics_latency(10.0), "1": _latency(1),
                           "2": _latency(2),
                           DEPLOY: _physics_latency(20.0, "10 ms each way: PD targets 20 ms (4 physics steps) after the sensors are read")},
                          "latency"),
        "sensor": _table({"0.5": 0.5, "1": 1.0, "2": 2.0, DEPLOY: 1.0}, "sensor",
                         knobs=lambda v: {"sensor_offset_level": float(v)}),
        "command_noise": _table({"0": 0.0, "1": 1.0, "2": 2.0, "5": 5.0, DEPLOY: 1.0}, "command_noise",
                                knobs=lambda v: {"command_noise_level": float(v), "noisy_pd_anchor": True}),
    }
    return fam


FAMILIES: dict[str, dict[str, Perturbation]] = _families()


def family_levels(family: str) -> list[str]:
    """The levels of ``family`` in order, ``deploy`` last."""
    if family not in FAMILIES:
        raise KeyError(f"no perturbation family {family!r} (have {', '.join(FAMILIES)})")
    return list(FAMILIES[family])


def combine(parts, family: str = COMBINED, level: str = DEPLOY) -> Perturbation:
    """Several perturbations at once: the domain-randomisation fields each sets, the latency and
    the evaluation knobs of all (where two set the same field, the later one's value)."""
    parts = list(parts)
    fields, evaluation = {}, {}
    for part in parts:
        fields.update(part.randomizes)
        evaluation.update(part.evaluation)

    def env(cfg):
        cfg = _neutral(cfg) if fields else cfg
        for name, value in fields.items():
            setattr(cfg.domain_randomization, name, value)
        for part in parts:
            if not part.randomizes:  # latency: its env function sets the delays only
                cfg = part.env(cfg)
        return cfg

    return Perturbation(family, level, env=env, evaluation=evaluation, randomizes=fields,
                        describe="; ".join(f"{part.family}: {part.describe}" for part in parts))


def perturbation(family: str, level: str = DEPLOY) -> Perturbation:
    """``FAMILIES[family][level]``, with the names said when either is unknown; ``COMBINED``: every
    family at its deploy level at once (its only level)."""
    if family == COMBINED and level == DEPLOY:
        return combine(perturbation(f) for f in FAMILIES)
    levels = FAMILIES.get(family)
    if levels is None:
        raise KeyError(f"no perturbation family {family!r} (have {', '.join(FAMILIES)})")
    if level not in levels:
        raise KeyError(f"perturbation family {family!r} has no level {level!r} (have {', '.join(levels)})")
    return levels[level]
