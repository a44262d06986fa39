"""ObservationNoise's per-episode sensor offsets: constant within an episode, redrawn on reset rows
only, on the gravity, gyro and joint-position parts alone, and off unless asked for."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from rgmt import keys as K
from rgmt.transforms import ObservationNoise, ObservationNoiseConfig

D = 3 + 3 + 3 * K.NUM_ACTIONS


def td(n, value=0.0):
    return TensorDict({K.PROPRIO: torch.full((n, D), value)}, batch_size=[n])


def test_offsets_are_off_by_default_and_leave_the_noise_stream_alone():
    a = ObservationNoise(seed=3)
    b = ObservationNoise(ObservationNoiseConfig(offset_gravity=1.0), seed=3)
    for t in (a, b):
        t._reset(None, td(4))
    assert a.episode_offset is None and b.episode_offset is None
    assert torch.equal(a._call(td(4))[K.ACTOR_PROPRIO], b._call(td(4))[K.ACTOR_PROPRIO])


def test_offsets_hold_through_an_episode_on_their_parts_only():
    t = ObservationNoise(level=0.0, offset_level=1.0, seed=0)
    first = t._reset(None, td(64))[K.ACTOR_PROPRIO]
    for _ in range(3):
        assert torch.equal(t._call(td(64))[K.ACTOR_PROPRIO], first)  # the same bias every step
    cfg, nj = ObservationNoiseConfig(), K.NUM_ACTIONS
    bound = torch.tensor([cfg.offset_gravity] * 3 + [cfg.offset_ang_vel] * 3 + [cfg.offset_joint_pos] * nj)
    assert (first[:, : 6 + nj].abs() <= bound).all() and (first[:, : 6 + nj].abs().amax(0) > 0.8 * bound).all()
    assert (first[:, 6 + nj :] == 0).all()  # joint velocities and the last action: no offset
    assert torch.allclose(t.episode_offset, first)


def test_a_partial_reset_redraws_its_rows_only():
    t = ObservationNoise(level=0.0, offset_level=2.0, seed=1)
    before = t._reset(None, td(6))[K.ACTOR_PROPRIO]
    mask = torch.tensor([True, False, True, False, False, False])
    after = t._reset(TensorDict({"_reset": mask[:, None]}, batch_size=[6]), td(6))[K.ACTOR_PROPRIO]
    assert torch.equal(after[~mask], before[~mask]) and not torch.equal(after[mask], before[mask])
    assert (after[:, 6:9].abs() <= 2.0 * ObservationNoiseConfig().offset_joint_pos + 1e-7).all()  # offset_level scales


def test_evaluation_switches_training_offsets_off_unless_asked(monkeypatch):
    import pytest

    from rgmt.envs import G1TrackingEnvConfig
    from rgmt.evaluation import EvaluationConfig, ZeroResidualPolicy, evaluate
    from rgmt.evaluation import rollout
    from rgmt.motion import MotionLibrary
    from rgmt.transforms import TransformsConfig
    from tests.test_env import stand_clip

    seen = []

    def capture(library, n, env_cfg, tcfg, **kw):
        seen.append(tcfg.observation_noise.offset_level)
        raise RuntimeError("captured")

    monkeypatch.setattr(rollout, "make_env", capture)
    trained = TransformsConfig()
    trained.observation_noise.offset_level = 1.0  # a policy trained with sensor offsets
    lib = MotionLibrary.from_clips([stand_clip(0.4)])
    for cfg in (EvaluationConfig(), EvaluationConfig(sensor_offset_level=1.5)):
        with pytest.raises(RuntimeError, match="captured"):
            evaluate(ZeroResidualPolicy(), lib, G1TrackingEnvConfig(), trained, cfg)
    assert seen == [0.0, 1.5] and trained.observation_noise.offset_level == 1.0  # the policy's config is not touched
