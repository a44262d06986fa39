"""Reward terms on hand-made states: maximal at perfect tracking, exact values for known errors."""

import math

import pytest
import torch

from rgmt.envs import rewards as rew
from rgmt.envs.config import RewardConfig
from rgmt.math.quaternion import quat_apply, quat_from_axis_angle, quat_mul, quat_normalize

K, ANCHOR = 14, 7


def random_pose(n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "body_pos_w": torch.randn(n, K, 3, generator=g),
        "body_quat_w": quat_normalize(torch.randn(n, K, 4, generator=g)),
        "body_lin_vel_w": torch.randn(n, K, 3, generator=g),
        "body_ang_vel_w": torch.randn(n, K, 3, generator=g),
    }


def test_all_tracking_terms_are_one_at_perfect_tracking():
    ref = random_pose()
    terms = rew.tracking_terms({k: v.clone() for k, v in ref.items()}, ref, ANCHOR, RewardConfig())
    for name, value in terms.items():
        assert torch.allclose(value, torch.ones(3), atol=1e-5), name


def test_any_error_lowers_every_affected_term():
    ref = random_pose()
    robot = {k: v.clone() for k, v in ref.items()}
    robot["body_lin_vel_w"] = robot["body_lin_vel_w"] + 0.5
    robot["body_quat_w"] = quat_mul(quat_from_axis_angle(torch.tensor([1.0, 0, 0]).expand(3, K, 3), torch.full((3, K), 0.3)), robot["body_quat_w"])
    t = rew.tracking_terms(robot, ref, ANCHOR, RewardConfig())
    assert (t["body_lin_vel"] < 1).all() and (t["body_ori"] < 1).all() and (t["anchor_ori"] < 1).all()
    assert torch.allclose(t["body_pos"], torch.ones(3), atol=1e-5)


def test_known_anchor_position_error_value():
    ref = random_pose()
    robot = {k: v.clone() for k, v in ref.items()}
    robot["body_pos_w"] = robot["body_pos_w"] + torch.tensor([0.3, 0.0, 0.0])  # whole robot 30 cm off in x
    cfg = RewardConfig()
    t = rew.tracking_terms(robot, ref, ANCHOR, cfg)
    assert torch.allclose(t["anchor_pos"], torch.full((3,), math.exp(-0.09 / cfg.anchor_pos_sigma**2)), atol=1e-6)
    # relative body terms are re-anchored in xy: a pure xy offset costs nothing there
    assert torch.allclose(t["body_pos"], torch.ones(3), atol=1e-5)


def test_relative_terms_ignore_heading_and_xy_but_not_height():
    ref = random_pose(n=2)
    yaw = torch.tensor([0.9, -2.0])
    dq = torch.stack([torch.cos(yaw / 2), 0 * yaw, 0 * yaw, torch.sin(yaw / 2)], -1)[:, None].expand(2, K, 4)
    robot = {
        "body_pos_w": quat_apply(dq, ref["body_pos_w"]) + torch.tensor([[[1.0, -2.0, 0.0]], [[0.5, 0.5, 0.0]]]),
        "body_quat_w": quat_mul(dq, ref["body_quat_w"]),
        "body_lin_vel_w": ref["body_lin_vel_w"],
        "body_ang_vel_w": ref["body_ang_vel_w"],
    }
    t = rew.tracking_terms(robot, ref, ANCHOR, RewardConfig())
    assert torch.allclose(t["body_pos"], torch.ones(2), atol=1e-5)
    assert torch.allclose(t["body_ori"], torch.ones(2), atol=1e-5)
    robot["body_pos_w"] = robot["body_pos_w"] + torch.tensor([0.0, 0.0, 0.1])  # 10 cm lower/higher matters
    t = rew.tracking_terms(robot, ref, ANCHOR, RewardConfig())
    # anchor z moves with the robot, but the re-anchored reference keeps the reference's z
    assert torch.allclose(t["body_pos"], torch.full((2,), math.exp(-0.01 / 0.09)), atol=1e-5)


def test_penalties():
    a = torch.tensor([[0.1, -0.2, 0.0]])
    assert rew.action_rate(a, torch.zeros(1, 3)).item() == pytest.approx(0.05)
    lower, upper = rew.soft_joint_limits(torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 2.0]), 0.9)
    assert torch.allclose(lower, torch.tensor([-0.9, 0.1])) and torch.allclose(upper, torch.tensor([0.9, 1.9]))
    q = torch.tensor([[0.95, 0.0]])  # 0.05 over the upper soft limit of joint 0, 0.1 under joint 1's lower
    assert rew.joint_limit_violation(q, lower, upper).item() == pytest.approx(0.15)
    force = torch.tensor([[0.5, 2.0, 30.0, 5.0]])
    penalised = torch.tensor([True, True, True, False])
    assert rew.undesired_contacts(force, penalised, 1.0).item() == 2.0


def test_combine_weights_and_dt():
    cfg = RewardConfig()
    terms = {"body_pos": torch.tensor([1.0]), "action_rate": torch.tensor([2.0])}
    assert rew.combine(terms, cfg, 0.02).item() == pytest.approx((1.0 - 0.1 * 2.0) * 0.02)
    cfg.scale_by_dt = False
    assert rew.combine(terms, cfg, 0.02).item() == pytest.approx(0.8)


def test_recovery_shaping_pays_height_and_uprightness_only_in_the_window():
    x = torch.tensor([1.0, 0.0, 0.0])
    upright = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    lying = quat_from_axis_angle(x.expand(1, 3), torch.tensor([math.pi / 2]))
    upside_down = quat_from_axis_angle(x.expand(1, 3), torch.tensor([math.pi]))
    tilted = quat_from_axis_angle(x.expand(1, 3), torch.tensor([math.pi / 3]))
    assert rew.uprightness(upright).item() == pytest.approx(1.0)
    assert rew.uprightness(lying).item() == pytest.approx(0.0, abs=1e-6)
    assert rew.uprightness(upside_down).item() == pytest.approx(-1.0)
    assert rew.uprightness(tilted).item() == pytest.approx(0.5, abs=1e-6)  # cos 60 degrees
    on = torch.ones(1)
    assert rew.recovery_upright(upside_down, on).item() == 0.0  # clipped: no pay for being upside down
    assert rew.recovery_upright(tilted, on).item() == pytest.approx(0.5, abs=1e-6)
    assert rew.recovery_upright(tilted, torch.zeros(1)).item() == 0.0
    # linear in height (the exp kernel's gradient vanishes far from the reference), capped at the reference
    z_ref = torch.tensor([0.8, 0.8, 0.8])
    h = rew.recovery_height(torch.tensor([0.2, 0.4, 1.0]), z_ref, torch.tensor([1.0, 1.0, 1.0]))
    assert torch.allclose(h, torch.tensor([0.25, 0.5, 1.0]))
    assert rew.recovery_height(torch.tensor([0.4]), torch.tensor([0.8]), torch.zeros(1)).item() == 0.0
    cfg = RewardConfig(recovery_height_weight=2.0, recovery_upright_weight=1.0, scale_by_dt=False)
    assert rew.combine({"recovery_height": h[:1], "recovery_upright": torch.tensor([0.5])}, cfg, 0.02).item() == pytest.approx(1.0)
    assert RewardConfig().recovery_height_weight == 0.0 and RewardConfig().recovery_upright_weight == 0.0  # the paper's reward
