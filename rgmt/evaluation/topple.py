"""Push, fall, get up, resume: the paper's deployment story as a measurement.

Each episode starts like one of the protocol's segments (the reference state of its first frame)
and tracks the clip nominally. At ``push_at_s`` the robot's root gets one lateral velocity kick of
``push_speed`` m/s (left or right of its own heading, drawn per episode). From then on the episode
does not end at a fall: it runs to ``horizon_s`` while the reference plays on, and the outcome
is read from the frames it leaves:

* **fell**: the paper's criterion fired after the push (root height off the reference's by more
  than 0.2 m). Episodes that had fallen before the push count apart (``fell_before_push``) and
  are left out of the shares below;
* **got up**: within ``get_up_within_s`` of that fall, the root height is back within 0.2 m of the
  reference and the pelvis upright (tilt below ``upright_tilt_rad``), and stays so for
  ``stay_up_s``; *time to get up* runs from the fall to the first frame of that stretch;
* **resumed E_MPJPE**: the mean root-relative body error over the ``resumed_s`` after getting up.

With ``hold_reference`` the reference stays at the frame of the fall while the robot is down and
plays on from there once it is up (by the criterion above, without the stay), as a motion source
that pauses on a fall would give it, and as rgmt's fall-recovery training holds it.

The push size is one number for every policy compared. The robustness recipe finds it by
calibration (:func:`calibrate`): the smallest speed on a ladder that topples the first policy
given in at least ``target`` of its episodes. The zero-residual policy is no yardstick for it:
it falls within about 1.5 s of a walk without any push.

The same :class:`ToppleProbe` drives rgmt's env (:func:`topple_policy`) and a peer's own
simulation (:func:`topple_peer`), through the evaluators' probe hooks (:mod:`rgmt.evaluation.probe`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from rgmt.envs.streams import KeyedStreams
from rgmt.evaluation import metrics
from rgmt.evaluation.intervals import wilson
from rgmt.evaluation.rollout import EvaluationConfig, Segment, keys_of, plan_segments
from rgmt.math.quaternion import quat_yaw
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1

__all__ = ["ToppleConfig", "ToppleProbe", "topple_outcomes", "summarise_topple", "topple_segments", "topple_policy",
           "topple_peer", "calibrate", "LADDER"]

LADDER = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)  # m/s, lateral kicks tried by calibrate


@dataclass
class ToppleConfig:
    """The topple test (module docstring); every field a --topple.FIELD of the robustness recipe."""

    push_speed: float = 2.0  # m/s lateral root kick (the recipe calibrates it unless given)
    push_at_s: float = 2.0  # into the episode
    get_up_within_s: float = 5.0
    stay_up_s: float = 0.5  # up for this long counts as up (not one frame of a bounce)
    resumed_s: float = 2.0
    upright_tilt_rad: float = 0.5  # pelvis z axis within this of vertical (29 deg)
    # the reference stays at the frame of the fall until the robot is up again, then plays on (a
    # motion source that pauses while the robot is down; rgmt's fall-recovery training holds it too)
    hold_reference: bool = False
    # at the fall, switch the robot to a get-up reference and its recovery window, back to the
    # clip once up (G1TrackingEnv.begin_recovery), as a deployment of such a policy does; None: when
    # the policy was trained with one (FallRecoveryConfig.get_up_reference). rgmt's env only
    get_up_reference: bool | None = None
    fall_height: float = 0.2  # m, the paper's criterion
    segment_s: float = 10.0  # episode starts: the protocol's segment starts
    seeds: tuple[int, ...] = (0,)
    max_segments_per_clip: int | None = None
    max_envs: int = 256
    progress: bool = False

    @property
    def horizon_s(self) -> float:
        """Push, a second to fall, the time to get up, the stretch that must stay up, the resumed window."""
        return self.push_at_s + 1.0 + self.get_up_within_s + self.stay_up_s + self.resumed_s

    def steps(self, seconds: float, fps: float) -> int:
        return int(round(seconds * fps))


def _tilt(root_quat: Tensor) -> Tensor:
    """Angle between the root's z axis and the world's (rad), quats wxyz [..., 4]."""
    x, y = root_quat[..., 1], root_quat[..., 2]
    return torch.arccos((1.0 - 2.0 * (x * x + y * y)).clamp(-1.0, 1.0))


class ToppleProbe:
    """Kicks a batch once and records, per frame, what :func:`topple_outcomes` reads."""

    keep_fallen = True

    def __init__(self, n: int, cfg: ToppleConfig, fps: float, root: int, seed: int, keys: Tensor | None = None):
        """``keys``: the segments' stream keys (:func:`rgmt.envs.streams.segment_keys`), so each
        is pushed to its own side whatever shares its batch; None: one generator for the batch."""
        self.cfg, self.fps, self.root = cfg, fps, int(root)
        self.push_step = cfg.steps(cfg.push_at_s, fps)
        if keys is not None:
            u = KeyedStreams(keys.cpu(), "topple_side").uniform(())
        else:
            u = torch.rand(n, generator=torch.Generator().manual_seed(int(seed)))
        self.side = torch.where(u < 0.5, -1.0, 1.0).double()  # +1: to the robot's left
        self.height_error, self.tilt, self.mpjpe = [], [], []
        self._before = torch.zeros(n, dtype=torch.bool)  # fell before the push
        self._down = torch.zeros(n, dtype=torch.bool)  # fell after it and not up yet (online, for hold)
        self._fell = torch.zeros(n, dtype=torch.bool)
        self._new = torch.zeros(n, dtype=torch.bool)  # fell at the last observed step
        self.switch = False  # recover() hands the new falls to the env (topple_policy sets it)

    def kick(self, t: int, root_quat: Tensor) -> Tensor | None:
        if t != self.push_step:
            return None
        yaw = quat_yaw(root_quat.double())
        out = torch.zeros(len(yaw), 6, dtype=torch.float64)
        out[:, 0], out[:, 1] = -torch.sin(yaw) * self.side, torch.cos(yaw) * self.side
        return out * self.cfg.push_speed

    def observe(self, t: int, body_pos: Tensor, ref_body_pos: Tensor, root_quat: Tensor) -> None:
        r = self.root
        self.height_error.append((body_pos[:, r, 2] - ref_body_pos[:, r, 2]).abs())
        self.tilt.append(_tilt(root_quat))
        self.mpjpe.append(metrics.mpjpe(body_pos[None], ref_body_pos[None], root=r)[0])
        down = self.height_error[-1] > self.cfg.fall_height
        if t < self.push_step:
            self._before |= down
            return
        new = down & ~self._before & ~self._fell
        self._new = new
        self._fell |= new
        self._down = (self._down | new) & ~(~down & (self.tilt[-1] < self.cfg.upright_tilt_rad))

    def hold(self, t: int) -> Tensor | None:
        return self._down.clone() if self.cfg.hold_reference else None

    def recover(self, t: int) -> Tensor | None:
        """The episodes that fell at step ``t``, for the env to start their recovery (a get-up
        reference), or None when the test does not switch."""
        return self._new.clone() if self.switch else None

    def rows(self, segs: list[Segment], seed: int) -> list[dict]:
        out = topple_outcomes(torch.stack(self.height_error).numpy(), torch.stack(self.tilt).numpy(),
                              torch.stack(self.mpjpe).numpy(), self.cfg, self.fps)
        for row, s, side in zip(out, segs, self.side.tolist()):
            row.update(clip_index=s.clip, start=s.start, seed=int(seed), side="left" if side > 0 else "right")
        return out


def topple_outcomes(height_error: np.ndarray, tilt: np.ndarray, mpjpe: np.ndarray, cfg: ToppleConfig, fps: float) -> list[dict]:
    """Per-episode outcome from per-frame ``[T, n]`` root-height error (m), pelvis tilt (rad) and
    E_MPJPE (mm); frame ``t`` is the state after control step ``t`` (the kick lands before step
    ``push_step``)."""
    T, n = height_error.shape
    push = cfg.steps(cfg.push_at_s, fps)
    within, stay, resumed = (cfg.steps(s, fps) for s in (cfg.get_up_within_s, cfg.stay_up_s, cfg.resumed_s))
    down = height_error > cfg.fall_height
    up = ~down & (tilt < cfg.upright_tilt_rad)
    rows = []
    for i in range(n):
        row = {"fell_before_push": bool(down[:push, i].any()), "fell": False, "got_up": False,
               "fall_s": None, "time_to_get_up_s": None, "resumed_mpjpe_mm": None}
        after = np.flatnonzero(down[push:, i])
        if not row["fell_before_push"] and after.size:
            f = push + int(after[0])
            row.update(fell=True, fall_s=(f - push + 1) / fps)
            run = 0
            for t in range(f + 1, min(T, f + within + stay + 1)):
                run = run + 1 if up[t, i] else 0
                if run >= stay:
                    start = t - stay + 1
                    if start - f > within:
                        break
                    window = mpjpe[start : start + resumed, i]
                    row.update(got_up=True, time_to_get_up_s=(start - f) / fps, resumed_mpjpe_mm=float(window.mean()))
                    break
        rows.append(row)
    return rows


def summarise_topple(rows: list[dict], cfg: ToppleConfig) -> dict:
    """Shares and means over episodes (pooled over seeds): ``fell`` and ``recovered`` are the
    robustness JSON's; ``recovered`` is the share of the falls that got up."""
    pushed = [r for r in rows if not r["fell_before_push"]]
    fell = [r for r in pushed if r["fell"]]
    up = [r for r in fell if r["got_up"]]
    mean = lambda xs: float(np.mean(xs)) if xs else float("nan")  # noqa: E731
    return {"episodes": len(rows), "fell_before_push": len(rows) and (len(rows) - len(pushed)) / len(rows),
            "pushed": len(pushed), "fell": len(fell) / len(pushed) if pushed else float("nan"),
            "recovered": len(up) / len(fell) if fell else float("nan"),
            "recovered_of_pushed": len(up) / len(pushed) if pushed else float("nan"),
            "time_to_recover_s": mean([r["time_to_get_up_s"] for r in up]),
            "resumed_mpjpe_mm": mean([r["resumed_mpjpe_mm"] for r in up]),
            "push_speed_mps": cfg.push_speed, "push_at_s": cfg.push_at_s, "get_up_within_s": cfg.get_up_within_s,
            # Wilson 95 % intervals, each over the episodes its share counts
            "fell_ci95": list(wilson(len(fell) / len(pushed), len(pushed))) if pushed else [float("nan")] * 2,
            "recovered_ci95": list(wilson(len(up) / len(fell), len(fell))) if fell else [float("nan")] * 2}


def topple_segments(library: MotionLibrary, cfg: ToppleConfig) -> list[Segment]:
    """The protocol's segment starts, each run for the topple horizon where its clip is long enough."""
    steps = cfg.steps(cfg.horizon_s, library.fps)
    length = library.clip_length.tolist()
    return [Segment(s.clip, s.start, steps) for s in plan_segments(library, cfg.segment_s, cfg.max_segments_per_clip)
            if s.start + steps <= length[s.clip] - 1]


def _run(cfg: ToppleConfig, library: MotionLibrary, roll) -> dict:
    segs = topple_segments(library, cfg)
    if not segs:
        raise ValueError(f"no clip is long enough for the topple test ({cfg.horizon_s:g} s from a segment start)")
    root = library.body_names.index(g1.ROOT_BODY)
    rows = []
    for seed in cfg.seeds:
        for i in range(0, len(segs), cfg.max_envs):
            batch = segs[i : i + cfg.max_envs]
            probe = ToppleProbe(len(batch), cfg, library.fps, root, int(seed), keys=keys_of(batch, library, int(seed)))
            roll(batch, int(seed), probe)
            rows += probe.rows(batch, int(seed))
    return {**summarise_topple(rows, cfg), "episodes_detail": rows}


def topple_policy(policy, library: MotionLibrary, env_config, transforms_config, cfg: ToppleConfig | None = None,
                  device: str = "cpu") -> dict:
    """The topple test of an rgmt policy (a TensorDict callable) in rgmt's env, nominal otherwise."""
    from rgmt.evaluation.rollout import _roll_batch, protocol_configs

    cfg = cfg or ToppleConfig()
    env_cfg, tcfg = protocol_configs(EvaluationConfig(command_noise_level=0.0), env_config, transforms_config)  # clean commands
    trained = env_config.fall_recovery
    switch = bool(trained.get_up_reference) if cfg.get_up_reference is None else bool(cfg.get_up_reference)
    if switch:
        env_cfg = get_up_switch_config(env_cfg, env_config)

    def roll(segs, seed, probe):
        probe.switch = switch
        return _roll_batch(policy, library, segs, env_cfg, tcfg, device, seed, cfg.progress, probe)

    return _run(cfg, library, roll)


def get_up_switch_config(env_cfg, trained_config):
    """``env_cfg`` with the trained policy's get-up reference armed for falls found mid-episode
    (no fallen starts, no assist) and the training's termination thresholds as the criterion for
    being up again; the episode never ends on them (the evaluators ignore ``terminated``)."""
    cfg = copy.deepcopy(env_cfg)
    cfg.fall_recovery = copy.deepcopy(trained_config.fall_recovery)
    fr = cfg.fall_recovery
    fr.enabled, fr.get_up_reference, fr.probability, fr.assist_force_max = True, True, 0.0, 0.0
    cfg.termination = copy.deepcopy(trained_config.termination)
    cfg.termination.episode_length_s = 1e9
    return cfg


def topple_peer(peer, library: MotionLibrary, cfg: ToppleConfig | None = None) -> dict:
    """The topple test of a peer in its own simulation."""
    from rgmt.evaluation.peers.base import _check_rates, _roll_peer_batch

    cfg = cfg or ToppleConfig()
    _check_rates(peer, library)
    return _run(cfg, library, lambda segs, seed, probe: _roll_peer_batch(peer, library, segs, seed, 0.0, cfg.progress, probe=probe))


def calibrate(run, ladder=LADDER, target: float = 0.8) -> tuple[float | None, dict[str, float]]:
    """The smallest push speed of ``ladder`` whose topple test ``run(speed) -> summary`` makes a
    ``target`` share of the pushed episodes fall, and the fall share at each speed tried (None
    when none does)."""
    tried = {}
    for speed in ladder:
        fell = run(float(speed))["fell"]
        tried[f"{speed:g}"] = fell
        if not math.isnan(fell) and fell >= target:
            return float(speed), tried
    return None, tried
