"""rgmt.evaluation.topple: the outcome rules on known frames, the kick's direction, and the test
run end to end in rgmt's env and in a peer's simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rgmt.envs import G1TrackingEnvConfig
from rgmt.evaluation import ZeroResidualPolicy
from rgmt.evaluation.topple import (ToppleConfig, ToppleProbe, calibrate, summarise_topple, topple_outcomes, topple_peer,
                                    topple_policy, topple_segments)
from rgmt.motion import MotionLibrary
from rgmt.transforms import TransformsConfig
from tests.test_env import stand_clip
from tests.test_peer_perturbations import _Held

FPS = 50.0
CFG = ToppleConfig(push_at_s=1.0, get_up_within_s=2.0, stay_up_s=0.5, resumed_s=1.0)


def frames(T=300, n=1):
    return np.zeros((T, n)), np.zeros((T, n)), np.full((T, n), 30.0)


def test_a_fall_and_a_get_up_are_timed_from_the_frames():
    h, tilt, mpjpe = frames()
    h[70:130, 0] = 0.5  # falls 20 frames after the push (frame 50), down for 1.2 s
    tilt[70:140, 0] = 1.2  # and still tilted 10 frames after its height is back
    mpjpe[140:190, 0] = 80.0
    (row,) = topple_outcomes(h, tilt, mpjpe, CFG, FPS)
    assert row["fell"] and not row["fell_before_push"] and row["fall_s"] == pytest.approx(21 / FPS)
    assert row["got_up"] and row["time_to_get_up_s"] == pytest.approx(70 / FPS)
    assert row["resumed_mpjpe_mm"] == pytest.approx(80.0)


def test_a_bounce_is_not_getting_up_and_late_is_too_late():
    h, tilt, mpjpe = frames(n=3)
    h[60:, 0] = 0.5
    h[80:85, 0] = 0.0  # up for 0.1 s only (stay_up_s is 0.5)
    h[60:170, 1] = 0.5  # up 2.2 s after the fall: later than get_up_within_s
    h[10:20, 2] = 0.5  # fell before the push
    rows = topple_outcomes(h, tilt, mpjpe, CFG, FPS)
    assert rows[0]["fell"] and not rows[0]["got_up"]
    assert rows[1]["fell"] and not rows[1]["got_up"]
    assert rows[2]["fell_before_push"] and not rows[2]["fell"]
    s = summarise_topple(rows, CFG)
    assert s["pushed"] == 2 and s["fell"] == 1.0 and s["recovered"] == 0.0 and s["fell_before_push"] == pytest.approx(1 / 3)
    assert math.isnan(s["time_to_recover_s"])


def test_the_kick_is_lateral_to_the_robots_heading_once():
    probe = ToppleProbe(200, ToppleConfig(push_speed=2.0, push_at_s=1.0), FPS, root=0, seed=0)
    yaw = torch.full((200,), math.pi / 2, dtype=torch.float64)
    quat = torch.stack([torch.cos(yaw / 2), 0 * yaw, 0 * yaw, torch.sin(yaw / 2)], -1).double()
    assert probe.kick(49, quat) is None and probe.kick(51, quat) is None
    k = probe.kick(50, quat)
    assert torch.allclose(k[:, 1], torch.zeros(200, dtype=torch.float64), atol=1e-12) and (k[:, 2:] == 0).all()
    assert torch.allclose(k[:, 0].abs(), torch.full((200,), 2.0, dtype=torch.float64))  # facing +y: left is -x
    left = probe.side > 0
    assert (k[left, 0] < 0).all() and (k[~left, 0] > 0).all() and 0.3 < left.double().mean() < 0.7


def test_segments_run_the_whole_horizon_or_are_left_out():
    lib = MotionLibrary.from_clips([stand_clip(12.0), stand_clip(3.0, name="short")])
    segs = topple_segments(lib, ToppleConfig(segment_s=6.0))
    steps = int(round(ToppleConfig().horizon_s * FPS))
    assert segs and all(s.clip == 0 and s.steps == steps and s.start + steps <= lib.clip_length[0] - 1 for s in segs)


def test_calibrate_takes_the_smallest_speed_that_topples():
    falls = {0.5: 0.0, 1.0: 0.5, 1.5: 0.9, 2.0: 1.0}
    speed, tried = calibrate(lambda v: {"fell": falls[v]}, ladder=(0.5, 1.0, 1.5, 2.0), target=0.8)
    assert speed == 1.5 and tried == {"0.5": 0.0, "1": 0.5, "1.5": 0.9}
    assert calibrate(lambda v: {"fell": 0.0}, ladder=(1.0,))[0] is None


@pytest.fixture(scope="module")
def stand():
    return MotionLibrary.from_clips([stand_clip(5.0)])


SHORT = ToppleConfig(push_speed=3.0, push_at_s=0.5, get_up_within_s=1.0, stay_up_s=0.2, resumed_s=0.5, segment_s=2.0, max_segments_per_clip=2)


def _fall_times(result):
    return [d["fall_s"] for d in result["episodes_detail"]]


def test_a_hard_kick_topples_the_zero_residual_policy_in_rgmts_env_and_the_episode_goes_on(stand):
    r = topple_policy(ZeroResidualPolicy(), stand, G1TrackingEnvConfig(), TransformsConfig(), SHORT)
    assert r["episodes"] == 2 and r["fell_before_push"] == 0.0 and r["fell"] == 1.0
    assert r["recovered"] == 0.0  # PD on a standing pose does not get up
    # PD alone sinks within about 1.5 s anyway; the kick makes it fall at once
    gentle = topple_policy(ZeroResidualPolicy(), stand, G1TrackingEnvConfig(), TransformsConfig(), ToppleConfig(
        **{**SHORT.__dict__, "push_speed": 0.05}))
    assert max(_fall_times(r)) < 0.4 < min(_fall_times(gentle))


def test_the_same_kick_topples_a_peer_in_its_own_simulation(stand):
    r = topple_peer(_Held(), stand, SHORT)
    assert r["episodes"] == 2 and r["fell"] == 1.0 and r["fell_before_push"] == 0.0
    assert {d["side"] for d in r["episodes_detail"]} <= {"left", "right"}
    gentle = topple_peer(_Held(), stand, ToppleConfig(**{**SHORT.__dict__, "push_speed": 0.05}))
    assert max(_fall_times(r)) < 0.4 < min(_fall_times(gentle))


def test_a_held_reference_stays_at_the_fall_frame_until_the_robot_is_up(stand):
    """With hold_reference the reference stops at the fall and plays on once the robot is up; in
    the peer's simulation the same (a walking reference: its root moves while it plays)."""
    from rgmt.evaluation.probe import RolloutProbe
    from rgmt.evaluation.topple import ToppleProbe

    probe = ToppleProbe(2, ToppleConfig(push_at_s=0.1, hold_reference=True), FPS, root=0, seed=0)
    assert isinstance(probe, RolloutProbe)
    body = torch.zeros(2, 1, 3, dtype=torch.float64)
    ref = body.clone()
    quat = torch.tensor([[1.0, 0, 0, 0]] * 2, dtype=torch.float64)
    probe.observe(10, body, ref, quat)
    assert not probe.hold(10).any()
    down = body.clone()
    down[0, 0, 2] = -0.5
    probe.observe(11, down, ref, quat)
    assert probe.hold(11).tolist() == [True, False]
    probe.observe(12, down, ref, quat)
    assert probe.hold(12).tolist() == [True, False]
    probe.observe(13, body, ref, quat)  # up again: the reference plays on
    assert probe.hold(13).tolist() == [False, False]
    plays_on = ToppleProbe(2, ToppleConfig(push_at_s=0.1), FPS, root=0, seed=0)
    plays_on.observe(11, down, ref, quat)
    assert plays_on.hold(11) is None


def test_topple_with_a_held_reference_runs_in_both_simulations(stand):
    held = ToppleConfig(**{**SHORT.__dict__, "hold_reference": True})
    r = topple_policy(ZeroResidualPolicy(), stand, G1TrackingEnvConfig(), TransformsConfig(), held)
    p = topple_peer(_Held(), stand, held)
    assert r["fell"] == p["fell"] == 1.0 and r["episodes"] == p["episodes"] == 2


def test_the_envs_hold_reference_stops_only_the_held_frames(stand):
    from rgmt.envs import G1TrackingEnv

    env = G1TrackingEnv(stand, num_envs=3, seed=0)
    td = env.reset()
    start = env.frame.clone()
    env.hold_reference(torch.tensor([True, False, True]))
    for _ in range(3):
        td["action"] = torch.zeros(3, 29)
        td = env.step(td)["next"].clone()
    assert (env.frame[[0, 2]] == start[[0, 2]]).all() and env.frame[1] == start[1] + 3
    env.hold_reference(torch.zeros(3, dtype=torch.bool))
    td["action"] = torch.zeros(3, 29)
    env.step(td)
    assert (env.frame[[0, 2]] == start[[0, 2]] + 1).all()


def test_a_policy_trained_with_a_get_up_reference_is_switched_to_one_at_the_fall(stand, tmp_path):
    """The topple test of such a policy hands each fall to the env (begin_recovery): from the
    step after it the policy is shown a get-up clip, and the paper's fall is still measured
    against the stand clip (the evaluator's reference)."""
    from rgmt import keys
    from tests.test_get_up_reference import get_up_clip

    clip, _, _ = get_up_clip()
    path = tmp_path / "get_up.pt"
    MotionLibrary.from_clips([clip]).save(path)
    trained = G1TrackingEnvConfig()
    trained.fall_recovery.get_up_reference, trained.fall_recovery.get_up_motions = True, str(path)

    class Watching(ZeroResidualPolicy):
        def __init__(self):
            self.seen = []

        def __call__(self, td):
            self.seen.append(td[keys.MOTION_CLIP][:2].clone())
            return super().__call__(td)

    watching = Watching()
    r = topple_policy(watching, stand, trained, TransformsConfig(), SHORT)
    assert r["fell"] == 1.0
    clips = torch.stack(watching.seen)  # [steps, 2]: 0 = the stand clip, 1 = the appended get-up clip
    fall_step = [int(round(d["fall_s"] * FPS + SHORT.push_at_s * FPS)) for d in r["episodes_detail"]]
    for row, t in enumerate(fall_step):
        assert bool((clips[: t - 1, row] == 0).all()) and bool((clips[t + 2 :, row] == 1).any())
    unswitched = Watching()
    off = topple_policy(unswitched, stand, trained, TransformsConfig(),
                        ToppleConfig(**{**SHORT.__dict__, "get_up_reference": False}))
    assert off["fell"] == 1.0 and bool((torch.stack(unswitched.seen) == 0).all())
