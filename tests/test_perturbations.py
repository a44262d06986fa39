"""rgmt.evaluation.perturbations: each family changes what it says and nothing else, and runs
under the evaluator's protocol."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
from rgmt.evaluation import EvaluationConfig, ZeroResidualPolicy, evaluate
from rgmt.evaluation.perturbations import DEPLOY, FAMILIES, family_levels, perturbation
from rgmt.motion import MotionLibrary
from rgmt.robot import g1
from rgmt.training.environment import evaluation_env_config
from rgmt.transforms import TransformsConfig
from tests.test_env import stand_clip


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.from_clips([stand_clip(0.6)])


def env_under(library, family, level, n=2, seed=0):
    cfg = perturbation(family, level).apply_env(evaluation_env_config(G1TrackingEnvConfig()))
    return G1TrackingEnv(library, num_envs=n, config=cfg, seed=seed)


def test_every_family_has_levels_and_a_deploy_level():
    assert set(FAMILIES) == {"push", "friction", "payload", "motor", "latency", "sensor", "command_noise"}
    for family in FAMILIES:
        levels = family_levels(family)
        assert levels[-1] == DEPLOY and len(levels) >= 4
    with pytest.raises(KeyError, match="have push"):
        perturbation("wind")
    with pytest.raises(KeyError, match="no level '9'"):
        perturbation("push", "9")


def test_apply_leaves_the_input_config_alone():
    base = evaluation_env_config(G1TrackingEnvConfig())
    before = repr(base)
    for family in FAMILIES:
        for level in family_levels(family):
            perturbation(family, level).apply_env(base)
    assert repr(base) == before and not base.domain_randomization.enabled


def test_model_families_change_their_part_of_the_robot_only(library):
    nominal = g1.load_model()
    torso = mujoco.mj_name2id(nominal, mujoco.mjtObj.mjOBJ_BODY, g1.ANCHOR_BODY)
    feet = [i for i in range(nominal.ngeom) if "_foot" in (mujoco.mj_id2name(nominal, mujoco.mjtObj.mjOBJ_GEOM, i) or "")
            and nominal.geom_contype[i]]

    def world(family, level):
        env = env_under(library, family, level)
        m = env.sim.world_model(0)
        env.close()
        return m

    m = world("friction", "0.3")
    assert np.allclose(m.geom_friction[feet, 0], 0.3) and np.allclose(m.body_mass, nominal.body_mass)
    m = world("payload", "3")
    assert m.body_mass[torso] == pytest.approx(nominal.body_mass[torso] + 3.0)
    others = np.arange(nominal.nbody) != torso
    assert np.allclose(m.body_mass[others], nominal.body_mass[others])
    assert np.abs(m.body_ipos[torso] - nominal.body_ipos[torso]).max() <= 0.05 + 1e-9
    m = world("motor", "0.8")
    assert np.allclose(m.actuator_gainprm[:, 0], 0.8 * nominal.actuator_gainprm[:, 0])
    assert np.allclose(m.actuator_forcerange, nominal.actuator_forcerange)
    m = world("motor", "torque 0.8")
    assert np.allclose(m.actuator_forcerange, 0.8 * nominal.actuator_forcerange)
    assert np.allclose(m.actuator_gainprm[:, 0], nominal.actuator_gainprm[:, 0])
    m = world("push", DEPLOY)  # pushes only: the robot is the nominal one
    assert np.allclose(m.body_mass, nominal.body_mass) and np.allclose(m.geom_friction[feet, 0], 0.6)
    env = env_under(library, "latency", "2")
    env.reset()
    assert (env.action_delay == 2).all()
    env.close()
    for level, steps in (("5ms", 1), ("10ms", 2)):
        env = env_under(library, "latency", level)
        env.reset()
        assert (env.physics_delay == steps).all() and (env.action_delay == 0).all()
        env.close()


def test_pushes_push(library):
    def rollout(family, level):
        env = env_under(library, family, level, n=8)
        td = env.reset()
        for _ in range(5):  # no push before 1 s
            td = env.step(td.set("action", torch.zeros(8, 29)))["next"]
        if family == "push":
            env.randomizer.push_timer[:] = 0.0  # every world due now: pushed after this step, seen after the next
        for _ in range(2):
            td = env.step(td.set("action", torch.zeros(8, 29)))["next"]
        v = env.sim.state.qvel[:, :3].clone()
        env.close()
        return v

    calm, pushed, hard = rollout("friction", "0.6"), rollout("push", "1"), rollout("push", "3")
    assert (pushed - calm).abs().max() > 0.05
    assert (hard - calm).abs().amax(0).max() > (pushed - calm).abs().amax(0).max()


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_each_family_runs_under_the_evaluator(library, family):
    pert = perturbation(family, DEPLOY)
    result = evaluate(ZeroResidualPolicy(), library, G1TrackingEnvConfig(), TransformsConfig(),
                      EvaluationConfig(perturbation=pert, seeds=(0,)))
    meta = result.meta
    assert meta["perturbation"] == {"family": family, "level": DEPLOY, "describe": pert.describe}
    assert 0.0 <= result.aggregate["survival"] <= 1.0 and np.isfinite(result.aggregate["mpjpe_mm"])
    if family == "command_noise":
        assert meta["command_noise_level"] == 1.0 and meta["noisy_pd_anchor"] is True
    if family == "sensor":
        assert meta["sensor_offset_level"] == 1.0
    if family == "latency":  # 10 ms each way: 20 ms from the sensors to the motors, in physics steps
        assert meta["observation_delay_steps"] == 0
        assert pert.apply_env(G1TrackingEnvConfig()).physics_delay_steps == (4, 4)


def test_combined_sets_every_familys_deploy_part_at_once():
    from rgmt.evaluation.perturbations import COMBINED

    base = evaluation_env_config(G1TrackingEnvConfig())
    both = perturbation(COMBINED)
    cfg = both.apply_env(base)
    dr = cfg.domain_randomization
    assert dr.enabled and dr.foot_friction == (0.3, 0.3) and dr.torso_added_mass == (3.0, 3.0)
    assert dr.kp_scale == (0.9, 1.1) and dr.effort_scale == (0.9, 1.1) and dr.push_interval_s == (1.0, 3.0)
    assert cfg.action_delay_steps == (0, 0) and cfg.physics_delay_steps == (4, 4)
    knobs = both.apply_evaluation(EvaluationConfig())
    assert knobs.observation_delay_steps == 0 and knobs.sensor_offset_level == 1.0
    assert knobs.command_noise_level == 1.0 and knobs.noisy_pd_anchor
    assert all(f in both.describe for f in FAMILIES) and not base.domain_randomization.enabled
