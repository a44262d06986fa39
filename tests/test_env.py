"""Behaviour of G1TrackingEnv: specs, partial resets, determinism, tracking, NaN isolation, recovery."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from rgmt import keys
from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
from rgmt.envs import terminations as term
from rgmt.motion import MotionLibrary, RawMotion, build_clip
from rgmt.robot import g1


def stand_clip(seconds=6.0, fps=50.0, name="stand"):
    T = int(seconds * fps) + 1
    dt = torch.float64
    return build_clip(
        RawMotion(
            name, "synthetic", f"<{name}>", fps,
            torch.tensor([0.0, 0.0, 0.757], dtype=dt).repeat(T, 1),
            torch.tensor([1.0, 0, 0, 0], dtype=dt).repeat(T, 1),
            torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=dt).repeat(T, 1),
        )
    )


@pytest.fixture(scope="module")
def stand_library():
    return MotionLibrary.from_clips([stand_clip(), stand_clip(3.0, name="short")])


def quiet_config(**over) -> G1TrackingEnvConfig:
    """No start noise, no recovery, no randomisation: the env becomes a deterministic tracker."""
    cfg = G1TrackingEnvConfig()
    r = cfg.reset
    r.pos_xy = r.pos_z = r.rot_roll_pitch = r.rot_yaw = 0.0
    r.lin_vel_xy = r.lin_vel_z = r.ang_vel_roll_pitch = r.ang_vel_yaw = r.joint_pos = 0.0
    cfg.fall_recovery.enabled = False
    for k, v in over.items():
        setattr(cfg, k, v)
    return cfg


def recovery_config() -> G1TrackingEnvConfig:
    """Quiet, but every reset starts a fall-recovery episode."""
    cfg = quiet_config()
    cfg.fall_recovery.enabled = True
    cfg.fall_recovery.probability = 1.0
    return cfg


def zero_policy(td):
    return td.set("action", torch.zeros(td.batch_size + (29,)))


@pytest.mark.parametrize("recovery,randomize", [(False, False), (True, False), (True, True)])
def test_check_env_specs(stand_library, recovery, randomize):
    cfg = G1TrackingEnvConfig()
    cfg.fall_recovery.enabled = recovery
    cfg.fall_recovery.probability = 0.5
    cfg.domain_randomization.enabled = randomize
    env = G1TrackingEnv(stand_library, num_envs=3, config=cfg, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td[keys.PROPRIO].shape == (3, 93) and td[keys.COMMAND].shape == (3, 38)
    assert td[keys.PRIVILEGED].shape == (3, env.observation_spec[keys.PRIVILEGED].shape[-1])
    env.close()


def test_same_seed_same_rollout(stand_library):
    def run():
        env = G1TrackingEnv(stand_library, num_envs=4, seed=7)
        gen = torch.Generator().manual_seed(1)
        policy = lambda td: td.set("action", 0.3 * torch.randn(4, 29, generator=gen))  # noqa: E731
        out = env.rollout(30, policy=policy, break_when_any_done=False)
        env.close()
        return out

    a, b = run(), run()
    for key in (keys.PROPRIO, keys.PRIVILEGED, ("next", "reward"), ("next", "done"), keys.MOTION_FRAME):
        assert torch.equal(a[key], b[key]), key


def test_partial_reset_touches_only_reset_rows(stand_library):
    env = G1TrackingEnv(stand_library, num_envs=4, config=G1TrackingEnvConfig(), seed=0)
    td = env.reset()
    for _ in range(5):
        td = env.step(zero_policy(td))["next"]
    qpos_before = env.sim.state.qpos.clone()
    frame_before = env.frame.clone()
    steps_before = env.episode_step.clone()
    reset = torch.tensor([[False], [True], [False], [True]])
    out = env.reset(td.clone().set("_reset", reset))
    keep = ~reset.squeeze(-1)
    assert torch.equal(env.sim.state.qpos[keep], qpos_before[keep])
    assert torch.equal(env.frame[keep], frame_before[keep])
    assert torch.equal(env.episode_step[keep], steps_before[keep])
    assert (env.episode_step[~keep] == 0).all()
    assert not torch.equal(env.sim.state.qpos[~keep], qpos_before[~keep])
    assert torch.equal(out[keys.PROPRIO][keep], td[keys.PROPRIO][keep])
    env.close()


def test_zero_action_tracks_a_stand_while_physics_allows(stand_library):
    """Zero residual = pure PD on the reference. Nominal gains cannot balance a passive G1 (see
    test_robot), so it tracks near-perfectly first and tips later; with stiff leg gains the same
    zero-action rollout tracks for the whole clip without any termination."""
    lib = MotionLibrary.from_clips([stand_clip()])
    env = G1TrackingEnv(lib, num_envs=2, config=quiet_config(), seed=0)
    env.sampler.sample = lambda n, generator=None: (torch.zeros(n, dtype=torch.long), torch.zeros(n, dtype=torch.long))
    out = env.rollout(15, policy=zero_policy, break_when_any_done=False)
    for k in ("anchor_pos", "anchor_ori", "body_pos", "body_ori"):
        assert out["next", "info", k].min() > 0.9, k
    assert not out["next", "done"].any()
    env.close()

    env = G1TrackingEnv(lib, num_envs=2, config=quiet_config(decimation=10), seed=0, model=g1.passive_stand_model())
    env.sampler.sample = lambda n, generator=None: (torch.zeros(n, dtype=torch.long), torch.zeros(n, dtype=torch.long))
    out = env.rollout(300, policy=zero_policy, break_when_any_done=False)
    assert not out["next", "terminated"].any()
    assert out["next", "truncated"][:, -1].all()  # the clip (6 s = 301 frames) ends: time limit
    assert out["next", "info", "body_pos"].min() > 0.9
    assert out["next", "info", "fell"].sum() == 0
    env.close()


def test_planted_nan_resets_only_that_env(stand_library):
    def make():
        return G1TrackingEnv(stand_library, num_envs=3, config=quiet_config(), seed=3)

    env, twin = make(), make()
    td, td_twin = env.reset(), twin.reset()
    env.sim.datas[1].qpos[2] = np.nan
    out = env.step(zero_policy(td))["next"]
    ref = twin.step(zero_policy(td_twin))["next"]
    assert out["info", "unstable"].squeeze(-1).tolist() == [False, True, False]
    assert out["terminated"].squeeze(-1).tolist() == [False, True, False]
    assert out["reward"][1].item() == 0.0
    for k in (keys.PROPRIO, keys.PRIVILEGED):
        assert torch.isfinite(out[k]).all()
        assert torch.equal(out[k][[0, 2]], ref[k][[0, 2]])
    env.reset(TensorDict({"_reset": out["done"]}, batch_size=[3]))
    after = env.step(zero_policy(out))["next"]
    assert not after["info", "unstable"].any()
    env.close()
    twin.close()


def test_fall_recovery_window_and_assist(stand_library):
    cfg = recovery_config()
    cfg.fall_recovery.window_s = 0.5  # 25 control steps
    env = G1TrackingEnv(stand_library, num_envs=4, config=cfg, seed=0)
    td = env.reset()
    assert td[keys.RECOVERY].all()
    frame0 = env.frame.clone()
    magnitude = env.assist_magnitude.clone()
    assert (magnitude > 0).all() and (magnitude <= 200.0).all()
    env.set_assist_scale(0.5)
    xfrc = env._external_forces()
    assert torch.allclose(xfrc[:, env._assist_body, 2], 0.5 * magnitude)
    assert xfrc.abs().sum() == pytest.approx((0.5 * magnitude).sum().item(), rel=1e-5)
    # inside the window: lying on the floor does not terminate, and the reference waits
    outs = []
    for _ in range(24):
        td = env.step(zero_policy(td))["next"]
        outs.append(td)
        still = td[keys.RECOVERY].squeeze(-1)
        assert not td["terminated"][still].any()
        assert torch.equal(env.frame[still], frame0[still])
    # at the end of the window, any env still down terminates as a recovery failure
    td = env.step(zero_policy(td))["next"]
    failed = td["info", "recovery_failure"].squeeze(-1)
    still = env.recovering
    assert torch.equal(failed, still)
    assert td["terminated"].squeeze(-1)[failed].all()
    env.set_assist_scale(0.0)
    assert env._external_forces() is None
    env.close()


def test_recovery_starts_land_in_contact_without_being_launched(stand_library):
    cfg = recovery_config()
    env = G1TrackingEnv(stand_library, num_envs=32, config=cfg, seed=1)
    env.reset()
    st = env.sim.state
    assert (st.body_pos_w[:, :, 2].amin(1) < 0.25).all()  # every world is down on the floor
    assert (st.qpos[:, 2] < 0.9).all()  # nobody was ejected by a start inside the floor
    assert ((st.contact_force > 1.0).any(1)).float().mean() > 0.9
    assert st.body_lin_vel_w[:, 0].norm(dim=-1).median() < 1.0  # mostly come to rest
    env.close()


def test_recovered_env_rejoins_the_motion(stand_library):
    cfg = recovery_config()
    env = G1TrackingEnv(stand_library, num_envs=2, config=cfg, seed=0)
    env.reset()
    # put world 0 back on its feet at the reference: it recovers at the next step
    ref = env._reference(env.clip, env.frame)
    qpos = torch.cat([ref["root_pos"], ref["root_quat"], ref["joint_pos"]], -1)
    env.sim.set_state(torch.tensor([0]), qpos[:1], torch.zeros(1, 35))
    frame0 = env.frame.clone()
    td = env.step(TensorDict({"action": torch.zeros(2, 29)}, batch_size=[2]))["next"]
    assert td["info", "recovery_success"].squeeze(-1).tolist()[0] is True
    assert not td[keys.RECOVERY][0].item()
    env.step(td.set("action", torch.zeros(2, 29)))
    assert env.frame[0] == frame0[0] + 1  # motion resumes after recovery
    env.close()


def test_recovery_shaping_is_paid_while_down_and_stops_once_up(stand_library):
    """With the shaping weights on, a world still down is paid its height share and uprightness,
    one put back on its feet is paid ~1 + 1 for the step it recovers in, then nothing; the reward
    differs from the unshaped env's by exactly weight x term x dt."""
    rewards, infos = [], []
    for weight in (0.0, 1.5):
        cfg = recovery_config()
        cfg.reward.recovery_height_weight = cfg.reward.recovery_upright_weight = weight
        env = G1TrackingEnv(stand_library, num_envs=2, config=cfg, seed=0)
        env.reset()
        ref = env._reference(env.clip, env.frame)
        env.sim.set_state(torch.tensor([0]), torch.cat([ref["root_pos"], ref["root_quat"], ref["joint_pos"]], -1)[:1], torch.zeros(1, 35))
        td = env.step(TensorDict({"action": torch.zeros(2, 29)}, batch_size=[2]))["next"]
        second = env.step(td.set("action", torch.zeros(2, 29)))["next"]
        rewards.append(td["reward"].squeeze(-1))
        infos.append((td["info"], second["info"]))
        env.close()
    (first, second) = infos[1]
    h, u = first["recovery_height"], first["recovery_upright"]
    assert h[0].item() == pytest.approx(1.0, abs=0.02) and u[0].item() == pytest.approx(1.0, abs=0.02)  # on its feet
    assert 0.0 < h[1].item() < 0.7  # world 1 lies on the floor
    assert second["recovery_height"][0].item() == 0.0 and second["recovery_upright"][0].item() == 0.0  # up: no more shaping
    assert torch.equal(infos[0][0]["recovery_height"], h)  # the terms are logged whatever the weight
    assert torch.allclose(rewards[1] - rewards[0], 1.5 * (h + u) * 0.02, atol=1e-6)  # 50 Hz control


def test_termination_functions():
    a = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 0.6]])
    r = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert term.anchor_height_error(a, r, 0.25).tolist() == [False, True]
    ident = torch.tensor([[1.0, 0, 0, 0]])
    tilted = torch.tensor([[np.cos(0.6), np.sin(0.6), 0, 0]], dtype=torch.float32)  # 1.2 rad roll
    assert term.anchor_orientation_error(tilted, ident, 0.8).item() is False  # 1 - cos(1.2) = 0.64
    flipped = torch.tensor([[0.0, 1.0, 0, 0]])  # upside down: g_z flips from -1 to +1
    assert term.anchor_orientation_error(flipped, ident, 0.8).item() is True
    ee = torch.zeros(1, 4, 3)
    ee_ref = ee.clone()
    ee_ref[0, 2, 2] = 0.3
    assert term.end_effector_height_error(ee, ee_ref, 0.25).item() is True
    assert term.fell(torch.tensor([[0, 0, 0.5]]), torch.tensor([[0, 0, 0.75]])).item() is True
    assert term.fell(torch.tensor([[0, 0, 0.6]]), torch.tensor([[0, 0, 0.75]])).item() is False


def test_partial_reset_through_the_paper_stack_keeps_other_rows(stand_library):
    from torchrl.envs import TransformedEnv

    from rgmt.transforms import make_paper_transforms

    base = G1TrackingEnv(stand_library, num_envs=4, seed=0)
    env = TransformedEnv(base, make_paper_transforms(base))
    td = env.reset()
    for _ in range(4):
        _, td = env.step_and_maybe_reset(zero_policy(td))
    before = td.clone()
    reset = torch.tensor([[True], [False], [False], [True]])
    out = env.reset(td.clone().set("_reset", reset))
    keep = ~reset.squeeze(-1)
    for key in (keys.PROPRIO, keys.PRIVILEGED, keys.COMMAND, keys.PROPRIO_HISTORY, keys.COMMAND_WINDOW, keys.ACTOR_PROPRIO):
        assert torch.equal(out[key][keep], before[key][keep]), key
    # reset rows: a fresh history filled with the reset observation, real observations
    hist = out[keys.PROPRIO_HISTORY][~keep]
    assert torch.equal(hist, hist[:, -1:].expand_as(hist))
    assert (out[keys.PROPRIO][~keep].abs().sum(-1) > 0).all()
    assert torch.equal(out[keys.COMMAND][~keep], base._reference(base.clip[~keep], base.frame[~keep])["command"])
    env.close()


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error a CPU-only install gives")
def test_cuda_request_without_cuda_is_a_clear_error():
    with pytest.raises(RuntimeError, match="no CUDA device"):
        G1TrackingEnv(None, num_envs=2, device="cuda")



def test_ref_root_orientation_is_the_heading_error_of_the_start(stand_library):
    """With yaw start noise only, the reference orientation in the robot root frame is a pure yaw
    by minus the start offset; turning robot and reference together leaves it unchanged."""
    from rgmt.envs.observations import ref_root_orientation
    from rgmt.math.quaternion import quat_from_euler_xyz, quat_mul, quat_yaw

    cfg = quiet_config()
    cfg.reset.rot_yaw = 0.5
    env = G1TrackingEnv(stand_library, num_envs=4, config=cfg, seed=3)
    ori = env.reset()[keys.REF_ROOT_ORIENTATION]
    q_robot = env.sim.state_rows(torch.arange(4)).qpos[:, 3:7].float()
    robot_yaw = quat_yaw(q_robot)
    assert robot_yaw.abs().max() > 0.05  # the noise did act
    torch.testing.assert_close(torch.atan2(ori[:, 1], ori[:, 0]), -robot_yaw, atol=1e-5, rtol=0)  # the stand faces yaw 0
    torch.testing.assert_close(ori[:, 2], torch.zeros(4), atol=1e-5, rtol=0)  # no tilt
    turn = quat_from_euler_xyz(torch.zeros(4), torch.zeros(4), torch.full((4,), 1.3))
    q_ref = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(4, 4)
    torch.testing.assert_close(ref_root_orientation(quat_mul(turn, q_robot), quat_mul(turn, q_ref)), ori, atol=1e-5, rtol=0)
    env.close()


def test_failure_time_sampler_counts_a_failure_where_it_happened(stand_library):
    """An env started at frame 0 and made to fail ~1.2 s in counts in bin 1 (its failure), not bin 0."""
    cfg = quiet_config()
    cfg.reset.adaptive_sampling = True
    cfg.reset.adaptive_attribution = "failure"
    env = G1TrackingEnv(stand_library, num_envs=3, config=cfg, seed=3)
    env.sampler.sample = lambda n, generator=None: (torch.zeros(n, dtype=torch.long), torch.zeros(n, dtype=torch.long))
    td = env.reset()
    for _ in range(60):
        td = env.step(zero_policy(td))["next"]
    assert not td["done"].any() and env.sampler.failure_rate.sum() == 0
    env.sim.datas[1].qpos[2] = np.nan
    out = env.step(zero_policy(td))["next"]
    assert out["terminated"].squeeze(-1).tolist() == [False, True, False]
    counted = env.sampler.failure_rate.nonzero().flatten().tolist()
    assert counted == [env.sampler.bin_of(torch.tensor(0), env.frame[1]).item()] == [1]
    env.close()
