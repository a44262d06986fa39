"""Facts of rgmt's G1 model: names, mass, gains, limits, contacts, and that it stands."""

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from rgmt.robot import g1

# Values from the mjlab / BeyondMimic actuator table (shared/reference/g1/actuator_table.txt).
TABLE = {  # joint: (effort, armature, kp, kd, action_scale)
    "left_hip_pitch_joint": (88.0, 0.010178, 40.179, 2.5579, 0.5475),
    "left_hip_roll_joint": (139.0, 0.025102, 99.098, 6.3088, 0.3507),
    "left_knee_joint": (139.0, 0.025102, 99.098, 6.3088, 0.3507),
    "left_ankle_pitch_joint": (50.0, 0.007219, 28.501, 1.8144, 0.4386),
    "waist_yaw_joint": (88.0, 0.010178, 40.179, 2.5579, 0.5475),
    "waist_pitch_joint": (50.0, 0.007219, 28.501, 1.8144, 0.4386),
    "right_shoulder_pitch_joint": (25.0, 0.003610, 14.251, 0.9072, 0.4386),
    "right_wrist_roll_joint": (25.0, 0.003610, 14.251, 0.9072, 0.4386),
    "right_wrist_yaw_joint": (5.0, 0.004250, 16.778, 1.0681, 0.0745),
}


@pytest.fixture(scope="module")
def model():
    return g1.load_model()


def _names(model, obj, n):
    return [mujoco.mj_id2name(model, obj, i) for i in range(n)]


def test_joint_and_body_order(model):
    joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    assert joints[0] == "floating_base_joint"
    assert tuple(joints[1:]) == g1.JOINT_NAMES
    assert (model.nq, model.nv, model.nu) == (36, 35, 29)
    assert tuple(_names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)[1:]) == g1.BODY_NAMES
    assert len(g1.KEYPOINT_BODIES) == 14 and g1.ANCHOR_BODY in g1.KEYPOINT_BODIES
    assert set(g1.END_EFFECTOR_BODIES) <= set(g1.KEYPOINT_BODIES)


def test_total_mass(model):
    assert model.body_mass.sum() == pytest.approx(33.34, abs=0.05)


def test_gains_follow_reflected_inertia_formula_and_table(model):
    w = 2 * np.pi * 10.0
    np.testing.assert_allclose(g1.KP, g1.ARMATURE * w**2)
    np.testing.assert_allclose(g1.KD, 2 * 2.0 * g1.ARMATURE * w)
    np.testing.assert_allclose(g1.ACTION_SCALE, 0.25 * g1.EFFORT_LIMIT / g1.KP)
    for name, (effort, arm, kp, kd, scale) in TABLE.items():
        i = g1.JOINT_NAMES.index(name)
        assert g1.EFFORT_LIMIT[i] == effort
        assert g1.ARMATURE[i] == pytest.approx(arm, abs=2e-6)
        assert g1.KP[i] == pytest.approx(kp, abs=2e-3)
        assert g1.KD[i] == pytest.approx(kd, abs=2e-4)
        assert g1.ACTION_SCALE[i] == pytest.approx(scale, abs=1e-4)


def test_model_actuators_match_tables(model):
    # position actuator: force = kp * ctrl - kp * q - kv * qdot, clamped to forcerange
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], g1.KP, rtol=1e-4)
    np.testing.assert_allclose(-model.actuator_biasprm[:, 1], g1.KP, rtol=1e-4)
    np.testing.assert_allclose(-model.actuator_biasprm[:, 2], g1.KD, rtol=1e-4)
    np.testing.assert_allclose(model.actuator_forcerange[:, 1], g1.EFFORT_LIMIT)
    np.testing.assert_allclose(model.actuator_forcerange[:, 0], -g1.EFFORT_LIMIT)
    assert model.actuator_forcelimited.all()
    np.testing.assert_allclose(model.dof_armature[6:], g1.ARMATURE, rtol=1e-6)
    np.testing.assert_allclose(model.jnt_range[1:], g1.JOINT_RANGE)
    targets = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in model.actuator_trnid[:, 0]]
    assert tuple(targets) == g1.JOINT_NAMES


def test_linkage_joints_are_doubled():
    for name in ("left_ankle_pitch_joint", "right_ankle_roll_joint", "waist_roll_joint", "waist_pitch_joint"):
        i = g1.JOINT_NAMES.index(name)
        assert g1.EFFORT_LIMIT[i] == 50.0
        assert g1.ARMATURE[i] == pytest.approx(2 * 0.003609725)


def test_sim_settings_and_contacts(model):
    assert model.opt.timestep == 0.005
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert model.opt.iterations == 10
    geoms = _names(model, mujoco.mjtObj.mjOBJ_GEOM, model.ngeom)
    feet = [i for i, n in enumerate(geoms) if n and re.fullmatch(r"(left|right)_foot[1-7]_collision", n)]
    assert len(feet) == 14
    assert (model.geom_condim[feet] == 3).all()
    np.testing.assert_allclose(model.geom_friction[feet, 0], 0.6)
    other = [i for i, n in enumerate(geoms) if n and n.endswith("_collision") and i not in feet]
    assert other and (model.geom_condim[other] == 1).all()
    visual = [i for i in range(model.ngeom) if model.geom_group[i] == 2]
    assert visual and (model.geom_contype[visual] == 0).all() and (model.geom_conaffinity[visual] == 0).all()
    for site in ("imu_in_pelvis", "imu_in_torso", "left_foot", "right_foot"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    for body in g1.KEYPOINT_BODIES:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"keypoint_{body}") >= 0


def test_default_pose_keyframe_puts_feet_on_floor(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    np.testing.assert_allclose(data.qpos[7:], g1.DEFAULT_JOINT_POS)
    np.testing.assert_allclose(data.ctrl, g1.DEFAULT_JOINT_POS)
    mujoco.mj_forward(model, data)
    for site in ("left_foot", "right_foot"):
        z = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)][2]
        assert abs(z) < 0.01


def _simulate_stand(model, seconds, start_height=g1.DEFAULT_ROOT_HEIGHT):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    data.qpos[2] = start_height
    heights = []
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        heights.append(data.qpos[2])
    up = data.xmat[1].reshape(3, 3)[:, 2]  # pelvis z axis in world
    return np.array(heights), up, data


@pytest.mark.parametrize("start_height", [0.75, 0.76, 0.77])
def test_stands_for_10_seconds_with_stiff_leg_gains(start_height):
    """ctrl = default pose, legs/waist at 4x and ankles at 16x the training gains: upright for 10 s.

    With the nominal (training) gains the passive robot tips over within ~1.5 s: the ankles'
    2 x 28.5 N m/rad cannot hold an inverted pendulum whose gravity stiffness is ~200 N m/rad;
    holding the pose needs a balancing policy. The stiff stand checks the model itself: mass
    distribution, contacts and actuators in equilibrium.
    """
    model = g1.passive_stand_model()
    heights, up, data = _simulate_stand(model, 10.0, start_height)
    assert heights.min() > 0.70
    assert abs(heights[-1] - g1.DEFAULT_ROOT_HEIGHT) < 0.03
    assert up[2] > 0.98  # tilt < ~11 deg
    assert heights[-400:].std() < 0.005  # settled: the pelvis height is steady over the last 2 s
    assert np.linalg.norm(data.qpos[:2]) < 0.1


def test_nominal_gains_need_a_policy_to_stand(model):
    """Documents the fact above so nobody mistakes a passive fall for a model bug."""
    heights, _, _ = _simulate_stand(model, 3.0)
    assert heights.min() < 0.5


def test_load_model_rejects_mismatched_mjcf(tmp_path):
    src = Path(g1.default_model_path()).parent
    robot = (src / "g1.xml").read_text()
    scene = (src / "scene_g1.xml").read_text()
    bad = robot.replace('name="left_knee_joint"', 'name="left_knee"').replace(
        '<position name="right_wrist_yaw" joint="right_wrist_yaw_joint" kp="16.7783" kv="1.06814" forcerange="-5 5"/>', ""
    )
    (tmp_path / "g1.xml").write_text(bad.replace('joint="left_knee_joint"', 'joint="left_knee"'))
    (tmp_path / "scene_g1.xml").write_text(scene.split("<keyframe>")[0] + "</mujoco>\n")
    with pytest.raises(g1.ModelMismatchError) as err:
        g1.load_model(tmp_path / "scene_g1.xml")
    msg = str(err.value)
    assert "left_knee_joint" in msg and "left_knee" in msg and "29 actuators, got 28" in msg


def test_load_model_accepts_user_copy(tmp_path):
    src = Path(g1.default_model_path()).parent
    for f in ("g1.xml", "scene_g1.xml"):
        (tmp_path / f).write_text((src / f).read_text())
    model = g1.load_model(tmp_path / "scene_g1.xml")
    assert model.nu == 29


def test_load_model_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.xml"):
        g1.load_model(tmp_path / "nope.xml")
