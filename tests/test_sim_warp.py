"""The MuJoCo Warp backend (sim="warp") on Warp's CPU device: parity with the C reference, env
behaviour (specs, partial resets, NaN isolation, randomisation, recovery starts), one training
iteration. Warp compiles its CPU kernels on first use (cached in ~/.cache/warp): fixtures are
module-scoped and N stays small so a cold cache costs one compilation (~60 s on 2 cores).

``RGMT_WARP_TEST_DEVICE=cuda`` runs the same tests on a GPU (benchmarks/device_check.sh)."""

import os
import sys
import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

pytest.importorskip("mujoco_warp", reason="sim='warp' needs mujoco-warp (pip install 'rgmt[gpu]')")

from rgmt import keys  # noqa: E402
from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig  # noqa: E402
from rgmt.envs.sim import make_sim_backend  # noqa: E402
from rgmt.envs.sim.mujoco_threads import MujocoCpuBackend  # noqa: E402
from rgmt.math.quaternion import quat_apply_inverse  # noqa: E402
from rgmt.motion import MotionLibrary  # noqa: E402
from rgmt.robot import g1  # noqa: E402

from tests.test_env import quiet_config, recovery_config, stand_clip, zero_policy  # noqa: E402

# Parity tolerance over the first 5 control steps (20 physics steps). MJWarp computes in float32
# (C MuJoCo in float64: ~1e-7 relative per operation) and its Newton solver takes other line-search
# steps, so the contact forces agree only to the solver's tolerance. Measured on Warp's CPU device:
# |dqpos| <= 7e-6, |dqvel| <= 2e-4, |dbody_pos| <= 6e-7; the bounds leave 10-80x margin and stay
# far below what a wrong input, frame or sign gives (the clips move the joints by ~1e-2 here).
QPOS_ATOL, QVEL_ATOL, BODY_ATOL = 1e-4, 5e-3, 5e-5
DEVICE = torch.device(os.environ.get("RGMT_WARP_TEST_DEVICE", "cpu"))


@pytest.fixture(scope="module")
def bundled():
    return MotionLibrary.bundled()


@pytest.fixture(scope="module")
def stand_library():
    return MotionLibrary.from_clips([stand_clip(), stand_clip(3.0, name="short")])


@pytest.fixture(scope="module")
def dr_env(stand_library):
    """One env with fall recovery and domain randomisation, shared by the env-level tests."""
    cfg = G1TrackingEnvConfig(sim="warp")
    cfg.fall_recovery.probability = 0.5
    cfg.domain_randomization.enabled = True
    cfg.domain_randomization.torso_added_mass = (0.0, 6.0)
    cfg.domain_randomization.effort_scale = (0.8, 1.2)
    env = G1TrackingEnv(stand_library, num_envs=4, config=cfg, seed=0, device=DEVICE)
    yield env
    env.close()


def _clip_start(lib, name, frame):
    c = torch.tensor([lib.clip_names.index(name)])
    ref = lib.get(c, torch.tensor([frame]))
    qpos = torch.cat([ref["root_pos"], ref["root_quat"], ref["joint_pos"]], -1)
    ang = quat_apply_inverse(ref["root_quat"], ref["body_ang_vel_w"][:, 0])
    qvel = torch.cat([ref["body_lin_vel_w"][:, 0], ang, ref["joint_vel"]], -1)
    return c, qpos, qvel


def test_parity_with_the_c_backend_on_a_standing_and_a_dynamic_clip(bundled):
    model = g1.load_model()
    starts = [_clip_start(bundled, "stand", 0), _clip_start(bundled, "step_in_place", 120)]
    clips = torch.cat([s[0] for s in starts])
    qpos, qvel = torch.cat([s[1] for s in starts]), torch.cat([s[2] for s in starts])
    # The clips put the feet exactly on the floor (C MuJoCo: 28 contacts at dist ~ -1e-9 m); in
    # float32 that rounds to either side of zero, so one backend would start without contacts.
    # 1 mm lower, every foot contact is active in both.
    qpos[:, 2] -= 1e-3
    ids = torch.arange(2)
    warp = make_sim_backend("warp", model, 2, decimation=4, device=DEVICE)
    ref = MujocoCpuBackend(model, 2, decimation=4, num_threads=1)
    for s in (warp, ref):
        s.set_state(ids, qpos, qvel)
    errors = []
    for t in range(5):  # PD targets follow each clip's reference
        ctrl = bundled.get(clips, torch.tensor([1 + t, 121 + t]), keys=("joint_pos",))["joint_pos"]
        assert not warp.step(ctrl.to(DEVICE)).any() and not ref.step(ctrl).any()
        a, b = warp.state.rows(torch.arange(2, device=DEVICE)), ref.state
        a = type(a)(**{k: v.cpu() for k, v in a.__dict__.items()})
        errors.append([(a.qpos - b.qpos).abs().max(), (a.qvel - b.qvel).abs().max(), (a.body_pos_w - b.body_pos_w).abs().max()])
        torch.testing.assert_close(a.qpos, b.qpos, atol=QPOS_ATOL, rtol=0)
        torch.testing.assert_close(a.qvel, b.qvel, atol=QVEL_ATOL, rtol=0)
        torch.testing.assert_close(a.body_pos_w, b.body_pos_w, atol=BODY_ATOL, rtol=0)
        torch.testing.assert_close(a.body_quat_w, b.body_quat_w, atol=BODY_ATOL, rtol=0)
        torch.testing.assert_close(a.body_lin_vel_w, b.body_lin_vel_w, atol=QVEL_ATOL, rtol=0)
    moved = (warp.state.qpos.cpu() - qpos).abs().max()
    assert moved > 20 * QPOS_ATOL  # the comparison is not trivially met by a frozen state
    print("max |warp - C| per control step (qpos, qvel, body_pos):", [[f"{float(e):.1e}" for e in r] for r in errors])
    warp.close()
    ref.close()


def _standing(n: int) -> torch.Tensor:
    """qpos [n, 36] of the G1 standing at its default joints."""
    return torch.tensor(np.concatenate([[0, 0, 0.756, 1, 0, 0, 0], g1.DEFAULT_JOINT_POS]), dtype=torch.float32).repeat(n, 1)


def _assert_same_after_steps(a, b, fields) -> None:
    """Equal states after the same steps: bit for bit on Warp's CPU device; on CUDA to 1e-3, as
    contact ordering from atomics may differ between launches."""
    for k in fields:
        if DEVICE.type == "cpu":
            assert torch.equal(getattr(a, k), getattr(b, k)), k
        else:
            torch.testing.assert_close(getattr(a, k), getattr(b, k), atol=1e-3, rtol=1e-3)


def test_graph_replay_matches_plain_calls_through_steps_and_resets():
    """The captured path (CUDA graph, or Warp's CPU graph here) against the same calls made plainly."""
    model = g1.load_model()
    sims = [make_sim_backend("warp", model, 3, decimation=4, device=DEVICE, options={"graph": g}) for g in (True, False)]
    q = _standing(3)
    gen = torch.Generator().manual_seed(0)
    for s in sims:
        s.set_state(torch.arange(3), q, torch.zeros(3, 35))
    for t in range(5):
        ctrl = q[:, 7:] + 0.2 * torch.randn(3, 29, generator=gen)
        if t == 3:  # a partial reset between replays
            for s in sims:
                s.set_state(torch.tensor([1]), q[1:2] + 0.01, torch.zeros(1, 35))
        for s in sims:
            s.step(ctrl.to(DEVICE))
    a, b = sims[0].state, sims[1].state
    assert sims[0]._graphs and not sims[1]._graphs
    _assert_same_after_steps(a, b, ("qpos", "qvel", "body_pos_w", "contact_force"))
    for s in sims:
        s.close()


def test_push_is_a_masked_set_state_bit_for_bit():
    """The Warp push writes all rows masked (no read-back of the mask on a GPU); it must equal
    ``set_state`` of the pushed rows with ``reset=False``, kinematics of the others kept."""
    model = g1.load_model()
    sims = [make_sim_backend("warp", model, 3, decimation=4, device=DEVICE) for _ in range(2)]
    q = _standing(3)
    ctrl = (q[:, 7:] + 0.2 * torch.randn(3, 29, generator=torch.Generator().manual_seed(0))).to(DEVICE)
    for s in sims:
        s.set_state(torch.arange(3), q, torch.zeros(3, 35))
        s.step(ctrl)
    mask = torch.tensor([False, True, False], device=DEVICE)
    dq = torch.zeros(3, 35, device=DEVICE)
    dq[:, :6] = 0.3
    sims[0].push(mask, dq)
    st = sims[1].state
    sims[1].set_state(torch.tensor([1]), st.qpos[[1]], st.qvel[[1]] + dq[[1]], reset=False)
    for k in ("qpos", "qvel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        assert torch.equal(getattr(sims[0].state, k), getattr(sims[1].state, k)), k
    for s in sims:
        s.step(ctrl)
    a, b = sims[0].state, sims[1].state
    _assert_same_after_steps(a, b, ("qpos", "qvel", "body_pos_w"))
    for s in sims:
        s.close()


@pytest.mark.skipif(DEVICE.type != "cuda", reason="host syncs exist only on a GPU (RGMT_WARP_TEST_DEVICE=cuda)")
def test_a_step_with_pushes_and_adaptive_starts_reads_nothing_back(stand_library):
    """The env's step on the GPU, with domain randomisation's pushes due and the adaptive start
    sampler recording episodes, makes no synchronising torch call (resets aside: they read back
    which rows restart)."""
    cfg = G1TrackingEnvConfig(sim="warp")
    cfg.domain_randomization.enabled = True
    cfg.domain_randomization.push_interval_s = (0.02, 0.05)  # due at once, again and again
    cfg.reset.adaptive_sampling = True
    env = G1TrackingEnv(stand_library, num_envs=4, config=cfg, seed=0, device=DEVICE)
    td = env.reset()
    td = env._step(td.set("action", torch.zeros(4, 29, device=DEVICE)))  # warm-up (graph capture)
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        for _ in range(3):
            td = env._step(td.set("action", torch.zeros(4, 29, device=DEVICE)))
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert torch.isfinite(td["reward"]).all()
    env.close()


def test_check_env_specs_with_recovery_and_randomisation(dr_env):
    check_env_specs(dr_env, seed=0)
    td = dr_env.reset()
    assert td[keys.PROPRIO].shape == (4, 93) and torch.isfinite(td[keys.PROPRIO]).all()


def test_randomised_fields_differ_per_world_and_stay_in_range(dr_env):
    sim, cfg, base = dr_env.sim, dr_env.config.domain_randomization, dr_env.model
    geoms = torch.as_tensor(dr_env.randomizer.foot_geoms)
    friction = sim.model_field("geom_friction")[:, geoms.to(DEVICE), 0].cpu()
    assert friction.shape[0] == 4 and (friction[:, :1] == friction).all()  # one value per world
    assert friction[:, 0].unique().numel() == 4
    assert (friction >= cfg.foot_friction[0]).all() and (friction <= cfg.foot_friction[1]).all()
    mass = sim.model_field("body_mass")[:, 1:].cpu() / torch.as_tensor(base.body_mass[1:], dtype=torch.float32)
    scaled = torch.ones(mass.shape[1], dtype=torch.bool)
    scaled[dr_env.randomizer.torso - 1] = False  # the torso also carries the payload (below)
    assert (mass[:, scaled] >= cfg.mass_scale[0] - 1e-6).all() and (mass[:, scaled] <= cfg.mass_scale[1] + 1e-6).all()
    assert mass[:, 0].unique().numel() == 4
    kp = sim.model_field("actuator_gainprm")[:, :, 0].cpu() / torch.as_tensor(base.actuator_gainprm[:, 0], dtype=torch.float32)
    assert (kp >= cfg.kp_scale[0] - 1e-6).all() and (kp <= cfg.kp_scale[1] + 1e-6).all() and kp[:, 0].unique().numel() == 4
    # the payload and the torque limits: one value per world, in range
    torso = dr_env.randomizer.torso
    drawn_scale = torch.as_tensor(dr_env.randomizer.drawn["mass_scale"][:, torso], dtype=torch.float32)
    payload = sim.model_field("body_mass")[:, torso].cpu() - float(base.body_mass[torso]) * drawn_scale
    assert torch.allclose(payload, torch.as_tensor(dr_env.randomizer.drawn["torso_added_mass"], dtype=torch.float32), atol=1e-4)
    assert (payload >= -1e-4).all() and (payload <= 6.0 + 1e-4).all() and payload.unique().numel() == 4
    effort = sim.model_field("actuator_forcerange")[:, :, 1].cpu() / torch.as_tensor(base.actuator_forcerange[:, 1], dtype=torch.float32)
    assert (effort >= 0.8 - 1e-6).all() and (effort <= 1.2 + 1e-6).all() and torch.allclose(effort, effort[:, :1].expand_as(effort))
    np.testing.assert_allclose(sim.world_model(1).actuator_forcerange[:, 1], base.actuator_forcerange[:, 1] * effort[1].numpy(), rtol=1e-5)
    com = sim.model_field("body_ipos")[:, dr_env.randomizer.torso].cpu() - torch.as_tensor(base.body_ipos[dr_env.randomizer.torso], dtype=torch.float32)
    assert (com.abs() <= torch.tensor(cfg.torso_com_offset) + 1e-6).all() and com[:, 0].unique().numel() == 4
    # the host model of a world (rendering) carries that world's values
    np.testing.assert_allclose(sim.world_model(2).geom_friction[geoms.numpy(), 0], friction[2].numpy(), rtol=1e-6)
    np.testing.assert_allclose(sim.world_data(2).qpos, sim.state.qpos[2].cpu().numpy(), atol=1e-6)


def test_partial_reset_touches_only_reset_rows(dr_env):
    td = dr_env.reset()
    for _ in range(3):
        td = dr_env.step(td.set("action", torch.zeros(4, 29, device=DEVICE)))["next"]
    before = {k: v.clone() for k, v in dr_env.sim.state.__dict__.items()}
    reset = torch.tensor([[False], [True], [False], [True]], device=DEVICE)
    out = dr_env.reset(td.clone().set("_reset", reset))
    keep = ~reset.squeeze(-1)
    after = dr_env.sim.state
    for k, v in before.items():
        assert torch.equal(getattr(after, k)[keep], v[keep]), k
    assert not torch.equal(after.qpos[~keep], before["qpos"][~keep])
    assert torch.equal(out[keys.PROPRIO][keep], td[keys.PROPRIO][keep])


def test_planted_nan_world_is_flagged_and_reset_alone(stand_library):
    def make():
        return G1TrackingEnv(stand_library, num_envs=3, config=quiet_config(sim="warp"), seed=3, device=DEVICE)

    env, twin = make(), make()
    td, td_twin = env.reset(), twin.reset()
    env.sim.v["qpos"][1, 2] = float("nan")
    out = env.step(zero_policy(td))["next"]
    ref = twin.step(zero_policy(td_twin))["next"]
    assert out["info", "unstable"].squeeze(-1).tolist() == [False, True, False]
    assert out["terminated"].squeeze(-1).tolist() == [False, True, False]
    for k in (keys.PROPRIO, keys.PRIVILEGED):
        assert torch.isfinite(out[k]).all()
        assert torch.equal(out[k][[0, 2]], ref[k][[0, 2]])
    kept = env.sim.state.qpos[[0, 2]].clone()
    env.reset(TensorDict({"_reset": out["done"]}, batch_size=[3], device=DEVICE))
    assert torch.equal(env.sim.state.qpos[[0, 2]], kept) and torch.isfinite(env.sim.state.qpos).all()
    after = env.step(zero_policy(out))["next"]
    assert not after["info", "unstable"].any()
    env.close()
    twin.close()


def test_recovery_starts_are_fallen_random_and_inside_joint_limits(stand_library):
    env = G1TrackingEnv(stand_library, num_envs=8, config=_warp(recovery_config()), seed=1, device=DEVICE)
    for _ in range(2):  # the first reset primes the bank; the second draws from it and refills it
        td = env.reset()
        st = env.sim.state
        assert td[keys.RECOVERY].all()
        assert (st.qpos[:, 2] < 0.6).all()  # pelvis low: down on the floor (standing: 0.76 m)
        assert (st.body_pos_w[:, :, 2].amin(1) < 0.25).all()
        joints = st.qpos[:, 7:]
        # MuJoCo's joint limits are soft constraints: a landing presses a joint up to ~0.045 rad past
        # its limit on the C backend too (measured, 16 worlds); requests are clamped to the limits
        slack = 0.06
        assert (joints >= env.joint_lower - slack).all() and (joints <= env.joint_upper + slack).all()
        assert joints.std(0).mean() > 0.1  # random poses, not one pose copied
        assert st.qpos[:, :2].sub(env._reference(env.clip, env.frame)["root_pos"][:, :2]).norm(dim=-1).max() < 0.5
        assert ((st.contact_force > 1.0).any(1)).float().mean() > 0.7  # lying in contact
        assert st.body_lin_vel_w[:, 0].norm(dim=-1).median() < 1.0  # settled, not launched
    out = env.step(td.set("action", torch.zeros(8, 29, device=DEVICE)))["next"]
    assert not out["info", "unstable"].any()
    env.close()


def _warp(cfg):
    cfg.sim = "warp"
    return cfg


@pytest.mark.skipif(DEVICE.type == "cuda", reason="a 60-step tumble amplifies the GPU's float32 summation order")
def test_exact_recovery_mode_settles_like_the_c_backend(stand_library):
    """recovery="exact" settles the requested poses themselves: the same drops as the C backend's
    settle (measured: pelvis heights within 0.01 m after 60 steps of falling)."""
    states = []
    for sim in ("mujoco_threads", "warp"):
        cfg = recovery_config()
        cfg.sim = sim
        cfg.warp.recovery = "exact"
        env = G1TrackingEnv(stand_library, num_envs=4, config=cfg, seed=1)
        env.reset()
        states.append(env.sim.state.qpos.clone())
        env.close()
    c, w = states
    torch.testing.assert_close(w[:, :3], c[:, :3], atol=0.03, rtol=0)
    assert (c[:, 2] < 0.6).all()


def test_buffer_overflow_is_reported_with_the_setting_to_raise():
    model = g1.load_model()
    sim = make_sim_backend("warp", model, 2, decimation=4, device=DEVICE, options={"nconmax": 4, "njmax": 320, "overflow_check_interval": 1})
    q = _standing(2)
    sim.set_state(torch.arange(2), q, torch.zeros(2, 35))  # standing 1 mm deep: 28 foot contacts each
    with pytest.warns(RuntimeWarning, match="nconmax"):
        bad = sim.step(q[:, 7:].to(DEVICE))
    assert bad.all() and sim.overflow_count == 1
    sim.close()


def test_settle_without_steps_only_lifts_its_rows():
    model = g1.load_model()
    sim = make_sim_backend("warp", model, 2, decimation=4, device=DEVICE)
    q = torch.tensor(np.concatenate([[0, 0, 0.5, 1, 0, 0, 0], g1.DEFAULT_JOINT_POS]), dtype=torch.float32).repeat(2, 1)
    v = torch.randn(2, 35, generator=torch.Generator().manual_seed(0))
    sim.set_state(torch.arange(2), q, v)
    before = sim.state.body_pos_w.clone()
    sim.settle(torch.tensor([1]), q[1:, 7:], 0, clearance=torch.tensor([0.1]))
    st = sim.state
    assert torch.equal(st.body_pos_w[0], before[0])
    assert float(st.body_pos_w[1, :, 2].min()) == pytest.approx(0.1, abs=1e-5)
    torch.testing.assert_close(st.qvel.cpu(), v)
    sim.close()


def test_missing_package_and_cuda_without_cuda_are_clear_errors(monkeypatch):
    model = g1.load_model()
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="CUDA"):
            make_sim_backend("warp", model, 1, decimation=4, device="cuda")
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)
    with pytest.raises(ImportError, match="pip install"):
        make_sim_backend("warp", model, 1, decimation=4, device="cpu")


def test_one_smoke_training_iteration_with_warp(tmp_path):
    from rgmt.training import TrainConfig, Trainer, parse_config

    argv = ["--preset", "smoke", "--env.sim", "warp", "--device", str(DEVICE), "--run.iterations", "1", "--run-dir", str(tmp_path),
            "--run.logger", "none", "--run.progress", "false", "--run.evaluate", "false"]
    cfg, _ = parse_config(argv, TrainConfig())
    assert cfg.env.sim == "warp"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no buffer overflow in training
        Trainer(cfg, quiet=True).train()
    assert (tmp_path / "checkpoints" / "last.pt").exists()
