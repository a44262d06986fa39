"""The default backend (MuJoCo's batch, all worlds in C threads) against the reference thread backend.

Both run the same MuJoCo calls on the same states (mj_step per world, mj_forward after state
writes, cfrc_ext from mj_rnePostConstraint), so trajectories must be bit-identical, not close.
"""

import mujoco
import numpy as np
import pytest
import torch

from rgmt.envs.sim import ModelRandomization, make_sim_backend
from rgmt.envs.sim.mujoco_batch import MujocoBatchBackend
from rgmt.envs.sim.mujoco_threads import MujocoCpuBackend
from rgmt.robot import g1

FIELDS = ("qpos", "qvel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "contact_force")


def _starts(n, seed=0):
    """Near the standing keyframe, feet in contact: warm starts and controls shape the contact forces."""
    g = torch.Generator().manual_seed(seed)
    q = torch.as_tensor(np.concatenate([[0, 0, 0.755], [1, 0, 0, 0], g1.DEFAULT_JOINT_POS]), dtype=torch.float32).repeat(n, 1)
    q[:, :2] += torch.rand(n, 2, generator=g) * 0.2
    q[:, 3:7] += torch.randn(n, 4, generator=g) * 0.05
    q[:, 3:7] /= q[:, 3:7].norm(dim=-1, keepdim=True)
    q[:, 7:] += torch.randn(n, 29, generator=g) * 0.05
    return q, torch.randn(n, 35, generator=g) * 0.3


def _ctrl(n, g):
    return torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=torch.float32) + 0.2 * torch.randn(n, 29, generator=g)


def _pair(n, **kw):
    model = g1.load_model()
    return (MujocoCpuBackend(model, n, num_threads=2, **kw), MujocoBatchBackend(model, n, num_threads=2, **kw))


def _assert_same(ref, new, where):
    a, b = ref.state, new.state
    for f in FIELDS:
        assert torch.equal(getattr(a, f), getattr(b, f)), f"{f} differs {where}"


def test_default_backend_is_the_batch_and_the_reference_stays_registered():
    model = g1.load_model()
    assert isinstance(make_sim_backend("mujoco", model, 2, decimation=4, device="cpu"), MujocoBatchBackend)
    assert isinstance(make_sim_backend("mujoco_threads", model, 2, decimation=4, device="cpu"), MujocoCpuBackend)


def test_trajectories_are_identical_to_the_thread_backend():
    """Steps with and without the assist wrench, partial resets, a push (reset=False) and
    recovery settling with clearance: every state field equal at every step."""
    n = 4
    ref, new = _pair(n)
    q, v = _starts(n)
    for sim in (ref, new):
        sim.set_state(torch.arange(n), q, v)
    _assert_same(ref, new, "after the first reset")
    assert (new.state.contact_force > 1.0).any(1).all()  # every world starts on the floor
    g = torch.Generator().manual_seed(1)
    body = mujoco.mj_name2id(ref.model, mujoco.mjtObj.mjOBJ_BODY, g1.ANCHOR_BODY)
    for k in range(12):
        ctrl = _ctrl(n, g)
        xfrc = None
        if k in (2, 3, 7):  # upward assist on the torso of worlds 0 and 2, then none again
            xfrc = torch.zeros(n, ref.model.nbody, 6)
            xfrc[[0, 2], body, 2] = 150.0
        bad = [sim.step(ctrl, xfrc) for sim in (ref, new)]
        assert torch.equal(bad[0], bad[1])
        _assert_same(ref, new, f"after step {k}")
        if k == 4:  # partial reset, rows given out of order
            ids = torch.tensor([3, 1])
            q2, v2 = _starts(2, seed=5)
            for sim in (ref, new):
                sim.set_state(ids, q2, v2)
            _assert_same(ref, new, "after a partial reset")
            assert (new.state.contact_force[[1, 3]] > 1.0).any(1).all()
        if k == 5:  # a push keeps warm starts
            st = ref.state
            pushed = st.qvel[[0, 2]].clone()
            pushed[:, :3] += 0.5
            for sim in (ref, new):
                sim.set_state(torch.tensor([0, 2]), st.qpos[[0, 2]], pushed, reset=False)
            _assert_same(ref, new, "after a push")
        if k == 8:  # recovery start: reset, lift by clearance, settle
            ids = torch.tensor([2, 0])
            q2, _ = _starts(2, seed=7)
            for sim in (ref, new):
                sim.set_state(ids, q2, torch.zeros(2, 35))
                sim.settle(ids, q2[:, 7:], 30, clearance=torch.tensor([0.1, 0.2]))
            _assert_same(ref, new, "after settling")
            assert (new.state.body_pos_w[[0, 2], :, 2].amin(1) < 0.25).all()  # they fell to the floor
    assert (ref.state.contact_force > 1.0).any()  # contacts were part of the comparison
    ref.close(), new.close()


@pytest.mark.parametrize("sim_name", ["mujoco", "mujoco_threads"])
def test_push_adds_velocity_to_the_masked_rows_only(sim_name):
    """``push(mask, dqvel)``, domain randomisation's interval push, is ``set_state`` of the pushed
    rows with their velocity raised, ``reset=False``: the same trajectory after it; none pushed, none changed."""
    n, model = 4, g1.load_model()
    sims = [make_sim_backend(sim_name, model, n, decimation=4, device="cpu", num_threads=2) for _ in range(2)]
    q, v = _starts(n)
    g = torch.Generator().manual_seed(3)
    for sim in sims:
        sim.set_state(torch.arange(n), q, v)
        sim.step(_ctrl(n, torch.Generator().manual_seed(0)))
    mask = torch.tensor([True, False, False, True])
    dq = torch.zeros(n, model.nv)
    dq[:, :6] = torch.rand(n, 6, generator=g) - 0.5
    before = sims[0].state
    sims[0].push(mask, dq)
    st = sims[1].state
    sims[1].set_state(torch.tensor([0, 3]), st.qpos[[0, 3]], st.qvel[[0, 3]] + dq[[0, 3]], reset=False)
    _assert_same(sims[0], sims[1], "after the push")
    after = sims[0].state
    assert torch.equal(after.qvel[~mask], before.qvel[~mask]) and not torch.equal(after.qvel[mask], before.qvel[mask])
    ctrl = _ctrl(n, g)
    for sim in sims:
        sim.step(ctrl)
    _assert_same(sims[0], sims[1], "a step after the push")
    sims[0].push(torch.zeros(n, dtype=torch.bool), dq)
    _assert_same(sims[0], sims[1], "after an empty push")
    for sim in sims:
        sim.close()


def test_settle_without_steps_only_lifts():
    ref, new = _pair(2)
    q, v = _starts(2)
    for sim in (ref, new):
        sim.set_state(torch.arange(2), q, v)
        sim.settle(torch.tensor([1]), q[1:, 7:], 0, clearance=torch.tensor([0.3]))
    _assert_same(ref, new, "after a lift")
    assert new.state.body_pos_w[1, :, 2].min() == pytest.approx(0.3, abs=1e-5)
    assert torch.equal(new.state.qpos[0], ref.state.qpos[0])


def test_thread_count_does_not_change_the_trajectory():
    """Why --env.num_threads may change on --resume: each world is stepped by one thread alone."""
    model = g1.load_model()
    one, two = MujocoBatchBackend(model, 4, num_threads=1), MujocoBatchBackend(model, 4, num_threads=2)
    q, v = _starts(4)
    g1_, g2_ = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    for sim in (one, two):
        sim.set_state(torch.arange(4), q, v)
    for _ in range(20):
        one.step(_ctrl(4, g1_))
        two.step(_ctrl(4, g2_))
    _assert_same(one, two, "after 20 steps with 1 and 2 threads")


def test_partial_reset_touches_only_its_rows():
    sim = MujocoBatchBackend(g1.load_model(), 3, num_threads=2)
    q, v = _starts(3)
    sim.set_state(torch.arange(3), q, v)
    sim.step(_ctrl(3, torch.Generator().manual_seed(0)))
    before = sim.state
    q2, v2 = _starts(1, seed=3)
    sim.set_state(torch.tensor([1]), q2, v2)
    after = sim.state
    for f in FIELDS:
        assert torch.equal(getattr(after, f)[[0, 2]], getattr(before, f)[[0, 2]]), f
    assert torch.equal(after.qpos[1], q2[0].double().float())
    assert torch.equal(sim.state_rows(torch.tensor([1])).qpos, after.qpos[[1]])
    with pytest.raises(ValueError, match="repeat"):
        sim.set_state(torch.tensor([1, 1]), q[:2], v[:2])


def test_unstable_world_is_flagged_alone_and_the_others_run_on():
    model = g1.load_model()
    sim, twin = MujocoBatchBackend(model, 3, num_threads=2), MujocoBatchBackend(model, 3, num_threads=2)
    q, v = _starts(3)
    for s in (sim, twin):
        s.set_state(torch.arange(3), q, v * 0)
    sim.datas[0].qvel[10] = 1e6  # exploding velocity
    sim.datas[2].qpos[2] = np.nan  # MuJoCo resets this world itself: its clock reveals it
    ctrl = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=torch.float32).repeat(3, 1)
    bad = sim.step(ctrl)
    assert bad.tolist() == [True, False, True]
    twin.step(ctrl)
    for f in FIELDS:
        assert torch.equal(getattr(sim.state, f)[1], getattr(twin.state, f)[1]), f
    sim.set_state(torch.tensor([0, 2]), q[[0, 2]], v[[0, 2]] * 0)
    assert not sim.step(ctrl).any()


def test_randomised_worlds_match_the_reference_and_differ_from_each_other():
    n, model = 3, g1.load_model()
    g = torch.Generator().manual_seed(0)
    geoms = [i for i in range(model.ngeom) if "_foot" in (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or "")]
    params = ModelRandomization(
        geom_ids=torch.as_tensor(geoms), foot_friction=torch.tensor([1.0, 0.3, 1.6], dtype=torch.float64),
        com_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ANCHOR_BODY),
        com_offset=torch.rand(n, 3, generator=g, dtype=torch.float64) * 0.05,
        mass_scale=0.9 + 0.2 * torch.rand(n, model.nbody, generator=g, dtype=torch.float64),
        kp_scale=0.9 + 0.2 * torch.rand(n, model.nu, generator=g, dtype=torch.float64),
        kd_scale=0.9 + 0.2 * torch.rand(n, model.nu, generator=g, dtype=torch.float64),
        added_mass=torch.tensor([0.0, 3.0, 6.0], dtype=torch.float64),
        effort_scale=torch.tensor([1.0, 0.8, 1.2], dtype=torch.float64)[:, None].expand(n, model.nu).contiguous(),
    )
    ref, new = _pair(n, per_env_models=True)
    q, v = _starts(1)
    for sim in (ref, new):
        sim.randomize_model(params)
        sim.set_state(torch.arange(n), q.repeat(n, 1), v.repeat(n, 1))  # the same start in every world
    ctrl = _ctrl(1, g).repeat(n, 1)
    for k in range(5):
        for sim in (ref, new):
            sim.step(ctrl)
        _assert_same(ref, new, f"after step {k}")
    st = new.state
    assert not torch.equal(st.qpos[0], st.qpos[1]) and not torch.equal(st.qpos[1], st.qpos[2])
    m1 = new.world_model(1)
    torso = params.com_body
    expected = model.body_mass * params.mass_scale[1].numpy()
    expected[torso] += 3.0  # the payload
    np.testing.assert_allclose(m1.body_mass[1:], expected[1:])
    np.testing.assert_allclose(m1.actuator_forcerange, 0.8 * model.actuator_forcerange)
    np.testing.assert_allclose(ref.world_model(2).actuator_forcerange, 1.2 * model.actuator_forcerange)
    assert m1.geom_friction[geoms[0], 0] == 0.3 and model.geom_friction[geoms[0], 0] != 0.3  # the env's model untouched
    with pytest.raises(RuntimeError, match="per_env_models"):
        MujocoBatchBackend(model, 2).randomize_model(params)


def test_world_data_is_the_worlds_state_with_kinematics():
    model = g1.load_model()
    sim = MujocoBatchBackend(model, 2, num_threads=2)
    q, v = _starts(2)
    sim.set_state(torch.arange(2), q, v)
    d = sim.world_data(1)
    assert d.time == pytest.approx(1.0e4)
    np.testing.assert_array_equal(d.qpos, sim.state.qpos[1].double().numpy().astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(d.xpos[1:], sim.state.body_pos_w[1].double().numpy(), atol=1e-6)
    assert sim.world_model(1).nsensordata == model.nsensordata  # nothing added to the model


def test_a_model_without_contact_force_sensors_is_refused_clearly():
    model = g1.load_model()
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    with pytest.raises(ValueError, match="mujoco_threads"):
        MujocoBatchBackend(model, 2)


def test_env_outputs_are_identical_with_either_backend():
    """The whole env on both backends, bundled clips, random actions, fall-recovery starts with
    the assist force, domain randomisation with pushes, auto-resets: every output equal."""
    from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig

    def run(sim):
        cfg = G1TrackingEnvConfig(sim=sim, num_threads=2)
        cfg.fall_recovery.probability = 0.5
        cfg.domain_randomization.enabled = True
        cfg.domain_randomization.push_interval_s = (0.1, 0.3)
        env = G1TrackingEnv(None, num_envs=6, config=cfg, seed=2)
        g = torch.Generator().manual_seed(0)
        td, outs = env.reset(), []
        for _ in range(25):
            td.set("action", torch.rand(6, 29, generator=g) * 2 - 1)
            out, td = env.step_and_maybe_reset(td)
            outs.append(out)
        env.close()
        return torch.stack(outs)

    ref, new = run("mujoco_threads"), run("mujoco")
    assert ref["next", "done"].any() and ref["next", "info", "assist_force"].gt(0).any()  # resets and assists happened
    for key in ref.keys(include_nested=True, leaves_only=True):
        assert torch.equal(ref[key], new[key]), key
