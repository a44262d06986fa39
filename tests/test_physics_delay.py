"""Sensor-to-torque latency at physics-step granularity (``G1TrackingEnvConfig.physics_delay_steps``)
and the joint-armature randomisation (``DomainRandomizationConfig.armature_scale``), on every
simulator backend that has them."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import torch

from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
from rgmt.envs.randomization import DomainRandomizer
from rgmt.envs.sim import make_sim_backend
from rgmt.envs.sim.base import delay_segments
from rgmt.errors import FlagValueError
from rgmt.motion import MotionLibrary
from rgmt.robot import g1
from rgmt.training import TrainConfig
from rgmt.training.config import validate_config
from tests.test_env import quiet_config, stand_clip

HAVE_WARP = importlib.util.find_spec("mujoco_warp") is not None
BACKENDS = ["mujoco", "mujoco_threads"] + (["warp"] if HAVE_WARP else [])
N = 4


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.from_clips([stand_clip(2.0)])


def _standing(n: int) -> torch.Tensor:
    return torch.tensor(np.concatenate([[0, 0, 0.756, 1, 0, 0, 0], g1.DEFAULT_JOINT_POS]), dtype=torch.float32).repeat(n, 1)


def test_delay_segments_cut_the_step_only_at_the_delays_present():
    assert [(a, c, late.tolist()) for a, c, late in delay_segments(np.array([0, 0]), 4)] == [(0, 4, [False, False])]
    assert [(a, c, late.tolist()) for a, c, late in delay_segments(np.array([4, 4]), 4)] == [(0, 4, [True, True])]
    segs = delay_segments(np.array([0, 2, 4, 1]), 4)
    assert [(a, c) for a, c, _ in segs] == [(0, 1), (1, 1), (2, 2)]
    assert [late.tolist() for _, _, late in segs] == [[False, True, True, True], [False, True, True, False],
                                                      [False, False, True, False]]


@pytest.mark.parametrize("sim_name", BACKENDS)
def test_a_delayed_step_is_the_old_target_for_delay_physics_steps_then_the_new(sim_name):
    """Against the same backend at one physics step per call, given each world's control by hand."""
    model = g1.load_model()
    delayed = make_sim_backend(sim_name, model, N, decimation=4, device="cpu")
    by_hand = make_sim_backend(sim_name, model, N, decimation=1, device="cpu")
    q, g = _standing(N), torch.Generator().manual_seed(0)
    for s in (delayed, by_hand):
        s.set_state(torch.arange(N), q, torch.zeros(N, 35))
    delay = torch.tensor([0, 1, 3, 4])
    for _ in range(3):
        prev, new = (q[:, 7:] + 0.3 * torch.randn(N, 29, generator=g) for _ in range(2))
        delayed.step(new, ctrl_prev=prev, delay=delay)
        for sub in range(4):
            by_hand.step(torch.where((delay > sub)[:, None], prev, new))
    a, b = delayed.state, by_hand.state
    for f in ("qpos", "qvel", "body_pos_w", "contact_force"):
        assert torch.equal(getattr(a, f), getattr(b, f)), f
    for s in (delayed, by_hand):
        s.close()


@pytest.mark.parametrize("sim_name", BACKENDS)
def test_zero_delay_is_the_plain_step_bit_for_bit(sim_name):
    model = g1.load_model()
    sims = [make_sim_backend(sim_name, model, N, decimation=4, device="cpu") for _ in range(2)]
    q, g = _standing(N), torch.Generator().manual_seed(1)
    for s in sims:
        s.set_state(torch.arange(N), q, torch.zeros(N, 35))
    for _ in range(3):
        prev, new = (q[:, 7:] + 0.3 * torch.randn(N, 29, generator=g) for _ in range(2))
        sims[0].step(new)
        sims[1].step(new, ctrl_prev=prev, delay=torch.zeros(N, dtype=torch.long))
    assert torch.equal(sims[0].state.qpos, sims[1].state.qpos)
    for s in sims:
        s.close()


def _rollout(env, steps=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    td = env.reset()
    out = []
    for _ in range(steps):
        td = env.step(td.set("action", 0.3 * torch.randn(env.num_envs, 29, generator=g)))["next"]
        out.append(env.sim.state.qpos.clone())
    return torch.stack(out)


def test_a_whole_control_step_in_physics_steps_is_the_control_step_delay(library):
    """physics_delay_steps = decimation sends every physics step the previous target, which is what
    action_delay_steps = 1 does: the trajectories agree bit for bit."""
    phys = G1TrackingEnv(library, num_envs=2, config=quiet_config(physics_delay_steps=(4, 4)), seed=0)
    ctrl = G1TrackingEnv(library, num_envs=2, config=quiet_config(action_delay_steps=(1, 1)), seed=0)
    plain = G1TrackingEnv(library, num_envs=2, config=quiet_config(), seed=0)
    a, b, c = _rollout(phys), _rollout(ctrl), _rollout(plain)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    for env in (phys, ctrl, plain):
        env.close()


def test_a_delay_within_the_step_lies_between_none_and_a_whole_step(library):
    """Two physics steps late: the trajectory is neither the undelayed nor the whole-step one, and
    its first step's joints sit between theirs (the old target drives half the step)."""
    runs = {d: G1TrackingEnv(library, num_envs=1, config=quiet_config(physics_delay_steps=(d, d)), seed=0) for d in (0, 2, 4)}
    first = {d: _rollout(env, steps=1)[0, 0, 7:] for d, env in runs.items()}
    assert not torch.equal(first[2], first[0]) and not torch.equal(first[2], first[4])
    moved, half = (first[0] - first[4]).abs(), (first[2] - first[4]).abs()
    big = moved > 1e-3
    assert big.any() and ((half[big] > 0) & (half[big] < moved[big])).float().mean() > 0.8
    for env in runs.values():
        env.close()


def test_delays_are_drawn_per_env_at_reset_and_phased_in_by_the_latency_share(library):
    env = G1TrackingEnv(library, num_envs=64, config=quiet_config(physics_delay_steps=(0, 4)), seed=0)
    env.reset()
    assert set(env.physics_delay.tolist()) == {0, 1, 2, 3, 4}
    env.set_latency_scale(0.0)
    env.reset()
    assert (env.physics_delay == 0).all()
    env.close()


def test_a_partial_reset_refills_only_its_rows(library):
    env = G1TrackingEnv(library, num_envs=3, config=quiet_config(physics_delay_steps=(1, 3)), seed=0)
    td = env.reset()
    td = env.step(td.set("action", torch.ones(3, 29)))["next"]
    before, delay = env._sent_target.clone(), env.physics_delay.clone()
    reset = torch.tensor([[False], [True], [False]])
    env.reset(td.set("_reset", reset))
    assert torch.equal(env._sent_target[[0, 2]], before[[0, 2]]) and torch.equal(env.physics_delay[[0, 2]], delay[[0, 2]])
    start = env.motion_library.get(env.clip[1:2], env.frame[1:2], keys=("joint_pos",))["joint_pos"]
    assert torch.equal(env._sent_target[1:2], start)
    env.close()


def test_out_of_range_delays_are_refused_with_the_flag(library):
    cfg = TrainConfig()
    cfg.env.physics_delay_steps = (0, 5)
    with pytest.raises(FlagValueError, match="physics_delay_steps"):
        validate_config(cfg)
    with pytest.raises(ValueError, match="physics_delay_steps"):
        G1TrackingEnv(library, num_envs=1, config=quiet_config(physics_delay_steps=(3, 2)), seed=0)


# ------------------------------------------------------------------------------ armature
@pytest.mark.parametrize("sim_name", BACKENDS)
def test_armature_is_drawn_per_world_and_joint_within_its_range(sim_name):
    model = g1.load_model()
    sim = make_sim_backend(sim_name, model, N, decimation=4, device="cpu", per_env_models=True)
    cfg = G1TrackingEnvConfig().domain_randomization
    cfg.armature_scale = (0.0, 1.5)
    drawn = DomainRandomizer(cfg, sim, 0.02, torch.device("cpu")).randomize_models(torch.Generator().manual_seed(0))
    scale = drawn["armature_scale"]
    assert scale.shape == (N, 29) and scale.min() >= 0.0 and scale.max() <= 1.5
    assert len(np.unique(scale.round(6))) == scale.size  # every world and joint its own value
    for i in range(N):
        arm = sim.world_model(i).dof_armature
        np.testing.assert_allclose(arm[6:], model.dof_armature[6:] * scale[i], rtol=1e-5)
        assert np.array_equal(arm[:6], model.dof_armature[:6])  # the floating base has none
    sim.close()


def test_more_armature_slows_a_joint_driven_by_the_same_target():
    """The physics reads the drawn armature: a world with 1.5x rgmt's rotor inertia moves its
    joints less in one step towards the same target than a world with none."""
    model = g1.load_model()
    sim = make_sim_backend("mujoco", model, 2, decimation=4, device="cpu", per_env_models=True)
    cfg = G1TrackingEnvConfig().domain_randomization
    gen = torch.Generator().manual_seed(0)
    randomizer = DomainRandomizer(cfg, sim, 0.02, torch.device("cpu"))
    from rgmt.envs.randomization import draw_model_randomization

    params = draw_model_randomization(cfg, 2, model.nbody, model.nu, randomizer.foot_geoms, int(randomizer.torso), gen)
    params.mass_scale[:] = params.kp_scale[:] = params.kd_scale[:] = 1.0
    params.com_offset[:] = 0.0
    params.armature_scale = torch.tensor([[0.0] * 29, [1.5] * 29], dtype=torch.float64)
    sim.randomize_model(params)
    q = _standing(2)
    sim.set_state(torch.arange(2), q, torch.zeros(2, 35))
    sim.step(q[:, 7:] + 0.3)
    moved = (sim.state.qpos[:, 7:] - q[:, 7:]).abs().sum(1)
    assert moved[0] > moved[1] * 1.2
    sim.close()
