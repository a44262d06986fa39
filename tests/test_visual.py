"""rgmt.robot.visual: the G1's meshes for drawing, on a model whose physics is the simulated one's."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest

from rgmt.robot import g1, visual


@pytest.fixture(scope="module")
def models():
    return g1.load_model(), visual.visual_model()


def test_physics_model_is_unchanged(models):
    physics, drawn = models
    assert physics.nmesh == 0  # the simulated model never loads a mesh
    assert visual.same_physics(physics, drawn) == []
    assert drawn.nmesh == len({m.file for m in visual.MESHES})
    assert np.isclose(drawn.body_mass.sum(), g1.TOTAL_MASS, atol=1e-3)
    meshes = [i for i in range(drawn.ngeom) if drawn.geom_type[i] == mujoco.mjtGeom.mjGEOM_MESH]
    assert len(meshes) == len(visual.MESHES)
    for i in meshes:  # drawing only: no contact
        assert drawn.geom_contype[i] == 0 and drawn.geom_conaffinity[i] == 0
    # the primitive visual geoms are gone, nothing else
    prim = lambda m: [i for i in range(m.ngeom) if m.geom_group[i] == visual.VISUAL_GROUP and m.geom_type[i] != mujoco.mjtGeom.mjGEOM_MESH]  # noqa: E731
    assert prim(physics) and not prim(drawn)
    assert physics.ngeom - len(prim(physics)) + len(meshes) == drawn.ngeom


def test_same_physics_names_a_change(models):
    physics, _ = models
    other = copy.deepcopy(physics)
    foot = next(i for i in range(other.ngeom) if other.geom_priority[i] == 1)
    other.geom_friction[foot, 0] = 1.2
    other.body_mass[3] += 0.1
    diffs = visual.same_physics(physics, other)
    assert "geom_friction" in diffs and "body_mass" in diffs


def test_meshes_ship_small_with_their_licence():
    folder = visual.mesh_dir()
    files = sorted(folder.glob("*.stl"))
    assert {f.name for f in files} == {m.file for m in visual.MESHES}
    assert sum(f.stat().st_size for f in files) <= 5_000_000
    text = (folder / "LICENSE").read_text()
    assert "BSD 3-Clause" in text and "Unitree" in text


def test_meshes_sit_where_the_collision_geometry_is(models):
    """Standing, each foot mesh reaches down to its sole's capsules and the head mesh is the top."""
    physics, drawn = models
    pose = visual.VisualPose(drawn)
    qpos = np.concatenate([[0, 0, g1.DEFAULT_ROOT_HEIGHT, 1, 0, 0, 0], g1.DEFAULT_JOINT_POS])
    data = pose.pose(qpos)
    pd = mujoco.MjData(physics)
    pd.qpos[:] = qpos
    mujoco.mj_kinematics(physics, pd)

    def mesh_points(body):
        out = []
        for g in range(drawn.ngeom):
            if drawn.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and drawn.geom_bodyid[g] == body:
                m = drawn.geom_dataid[g]
                v = drawn.mesh_vert[drawn.mesh_vertadr[m] : drawn.mesh_vertadr[m] + drawn.mesh_vertnum[m]]
                out.append(v @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
        return np.concatenate(out)

    for side in ("left", "right"):
        body = mujoco.mj_name2id(drawn, mujoco.mjtObj.mjOBJ_BODY, f"{side}_ankle_roll_link")
        sole = [g for g in range(physics.ngeom) if physics.geom_bodyid[g] == body and physics.geom_contype[g]]
        lowest = min(pd.geom_xpos[g][2] - physics.geom_size[g][0] for g in sole)
        assert abs(mesh_points(body)[:, 2].min() - lowest) < 0.02
    torso = mujoco.mj_name2id(drawn, mujoco.mjtObj.mjOBJ_BODY, g1.ANCHOR_BODY)
    assert 1.1 < mesh_points(torso)[:, 2].max() < 1.4  # the head, about 1.3 m up


def test_renderer_draws_meshes_and_a_mesh_ghost(tmp_path):
    from rgmt.envs import G1TrackingEnv
    from rgmt.motion import MotionLibrary
    from rgmt.viz import RolloutRenderer, gl_available, gl_unavailable_reason
    from tests.test_env import stand_clip

    if not gl_available():
        pytest.skip(f"no OpenGL backend: {gl_unavailable_reason()}")
    env = G1TrackingEnv(MotionLibrary.from_clips([stand_clip(0.4)]), num_envs=1, seed=0)
    env.reset()
    with RolloutRenderer(env, width=96, height=72, camera="follow") as meshes, \
            RolloutRenderer(env, width=96, height=72, camera="follow", meshes=False) as prims:
        assert meshes.model.nmesh > 0 and prims.model.nmesh == 0
        a, b = meshes.render(ghost=False), prims.render(ghost=False)
        assert a.shape == b.shape == (72, 96, 3)
        assert (a != b).any(-1).mean() > 0.01  # a different robot is drawn
        assert (meshes.render() != a).any(-1).mean() > 0.005  # and its ghost
    env.close()
