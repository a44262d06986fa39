"""rgmt.evaluation.get_up: fallen starts with no assist, training's criterion for "up", the window."""

from __future__ import annotations

import math

import pytest
import torch

from rgmt.envs import G1TrackingEnvConfig
from rgmt.evaluation import ZeroResidualPolicy
from rgmt.evaluation.get_up import GetUpConfig, get_up_env_config, get_up_policy, summarise_get_up
from rgmt.motion import MotionLibrary
from rgmt.transforms import TransformsConfig
from tests.test_env import stand_clip

QUICK = GetUpConfig(window_s=1.0, segment_s=1.0, seeds=(0, 1))


@pytest.fixture(scope="module")
def stand():
    return MotionLibrary.from_clips([stand_clip(4.0)])


def test_every_start_is_fallen_and_up_is_judged_at_the_training_thresholds():
    trained = G1TrackingEnvConfig()
    trained.fall_recovery.enabled = False  # as ablate_no_fall_recovery trains: the test still starts it fallen
    trained.termination.anchor_height_threshold = 0.3
    env_cfg, _ = get_up_env_config(trained, TransformsConfig(), GetUpConfig(window_s=2.0))
    fr = env_cfg.fall_recovery
    assert fr.enabled and fr.probability == 1.0 and fr.window_s == 2.0
    assert env_cfg.termination.anchor_height_threshold == 0.3  # the evaluation's inf would call every start up
    assert math.isfinite(env_cfg.termination.orientation_threshold)
    assert not env_cfg.domain_randomization.enabled and env_cfg.reset.pos_xy == 0.0
    assert not trained.fall_recovery.enabled  # the policy's config is left alone


def test_an_upright_drop_is_up_at_once_and_a_tumbled_one_mostly_not(stand):
    upright = G1TrackingEnvConfig()
    upright.fall_recovery.max_tilt = upright.fall_recovery.joint_noise = 0.0
    up = get_up_policy(ZeroResidualPolicy(), stand, upright, TransformsConfig(), QUICK)
    tumbled = get_up_policy(ZeroResidualPolicy(), stand, G1TrackingEnvConfig(), TransformsConfig(), QUICK)
    assert up["episodes"] == tumbled["episodes"] == 8 == len(up["episodes_detail"])  # 4 starts x 2 seeds
    assert up["got_up"] == 1.0 and up["median_time_to_get_up_s"] <= 0.1
    assert tumbled["got_up"] <= 0.25  # PD on a standing pose does not stand a fallen robot up


def test_a_shorter_window_gets_up_from_a_subset_of_the_same_starts(stand):
    """Same seeds, same fallen poses, a deterministic policy: what is up within 0.1 s is up within 1 s."""
    cfg = G1TrackingEnvConfig()
    cfg.fall_recovery.max_tilt = 0.6
    long = get_up_policy(ZeroResidualPolicy(), stand, cfg, TransformsConfig(), QUICK)
    short = get_up_policy(ZeroResidualPolicy(), stand, cfg, TransformsConfig(), GetUpConfig(**{**QUICK.__dict__, "window_s": 0.1}))
    pairs = list(zip(short["episodes_detail"], long["episodes_detail"]))
    assert any(l["got_up"] for _, l in pairs) and all(s["got_up"] <= l["got_up"] for s, l in pairs)
    assert all(s["time_to_get_up_s"] is None or s["time_to_get_up_s"] <= 0.1 + 1e-9 for s, _ in pairs)
    again = get_up_policy(ZeroResidualPolicy(), stand, cfg, TransformsConfig(), GetUpConfig(**{**QUICK.__dict__, "window_s": 0.1}))
    assert again["episodes_detail"] == short["episodes_detail"]


class _Learned(torch.nn.Module):
    """The zero-residual policy through a parameter that requires grad, as a trained actor's does."""

    def __init__(self):
        super().__init__()
        self.scale = torch.nn.Parameter(torch.zeros(()))

    def forward(self, td):
        td = ZeroResidualPolicy()(td)
        return td.set("action", td["action"] * self.scale)


def test_a_policy_with_parameters_runs_without_gradients(stand):
    r = get_up_policy(_Learned(), stand, G1TrackingEnvConfig(), TransformsConfig(), GetUpConfig(window_s=0.1, segment_s=4.0))
    assert r["episodes"] == 1


def test_the_summary_of_known_rows():
    rows = [{"got_up": True, "time_to_get_up_s": 0.5}, {"got_up": True, "time_to_get_up_s": 1.5},
            {"got_up": False, "time_to_get_up_s": None}, {"got_up": True, "time_to_get_up_s": 2.5}]
    s = summarise_get_up(rows, GetUpConfig())
    assert s["episodes"] == 4 and s["got_up"] == 0.75
    assert s["time_to_get_up_s"] == pytest.approx(1.5) and s["median_time_to_get_up_s"] == pytest.approx(1.5)
    assert math.isnan(summarise_get_up(rows[2:3], GetUpConfig())["time_to_get_up_s"])
    with pytest.raises(ValueError, match="window_s"):
        get_up_policy(ZeroResidualPolicy(), None, G1TrackingEnvConfig(), TransformsConfig(), GetUpConfig(window_s=0.0))
