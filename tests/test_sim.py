"""The CPU simulator backend: batched state matches MuJoCo's own quantities; rows stay independent."""

import mujoco
import numpy as np
import torch

from rgmt.envs.sim import MujocoCpuBackend
from rgmt.robot import g1


def _state(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = torch.tensor(np.concatenate([[0, 0, 0.9, 0.9, 0.1, 0.2, 0.3], g1.DEFAULT_JOINT_POS]), dtype=torch.float32).repeat(n, 1)
    q[:, 3:7] /= q[:, 3:7].norm(dim=-1, keepdim=True)
    return q, torch.randn(n, 35, generator=g)


def test_body_velocities_at_body_origins_match_mujoco():
    model = g1.load_model()
    sim = MujocoCpuBackend(model, 2, num_threads=2)
    q, v = _state(2)
    sim.set_state(torch.tensor([0, 1]), q, v)
    st = sim.state
    res = np.zeros(6)
    for i in range(2):
        for b in range(1, model.nbody):
            mujoco.mj_objectVelocity(model, sim.datas[i], mujoco.mjtObj.mjOBJ_XBODY, b, res, 0)
            np.testing.assert_allclose(st.body_lin_vel_w[i, b - 1].numpy(), res[3:], atol=1e-5)
            np.testing.assert_allclose(st.body_ang_vel_w[i, b - 1].numpy(), res[:3], atol=1e-5)
        np.testing.assert_allclose(st.body_pos_w[i].numpy(), sim.datas[i].xpos[1:], atol=1e-6)
    sim.close()


def test_step_matches_plain_mujoco_and_threads_do_not_mix_rows():
    model = g1.load_model()
    sim = MujocoCpuBackend(model, 3, decimation=4, num_threads=2)
    q, v = _state(3)
    v[1] *= 0.0
    sim.set_state(torch.arange(3), q, v)
    ctrl = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=torch.float32).repeat(3, 1)
    ctrl[2] += 0.2
    bad = sim.step(ctrl)
    assert not bad.any()
    for i in range(3):
        d = mujoco.MjData(model)
        d.qpos[:] = q[i].double().numpy()
        d.qvel[:] = v[i].double().numpy()
        d.ctrl[:] = ctrl[i].double().numpy()
        for _ in range(4):
            mujoco.mj_step(model, d)
        np.testing.assert_allclose(sim.state.qpos[i].numpy(), d.qpos, atol=1e-5)
    sim.close()


def test_unstable_world_is_flagged_alone():
    model = g1.load_model()
    sim = MujocoCpuBackend(model, 3, num_threads=2)
    q, v = _state(3)
    sim.set_state(torch.arange(3), q, v * 0)
    sim.datas[0].qvel[10] = 1e6  # exploding velocity
    sim.datas[2].qpos[2] = np.nan
    bad = sim.step(torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=torch.float32).repeat(3, 1))
    assert bad.tolist() == [True, False, True]
    sim.close()
