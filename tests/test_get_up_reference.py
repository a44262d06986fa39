"""The get-up reference: segments found in recorded get-ups, picked by posture, laid onto the
robot, tracked during the recovery window, and the user's motion back once the robot is up."""

import math

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from rgmt import keys
from rgmt.envs import G1TrackingEnv
from rgmt.envs.get_up_reference import attach_get_up_clips
from rgmt.math.quaternion import quat_from_euler_xyz, quat_mul, quat_slerp
from rgmt.motion import MotionLibrary, RawMotion, build_clip
from rgmt.motion.get_up import GetUpSegments, align_to, apply_alignment, root_gravity
from rgmt.robot import g1
from tests.test_env import quiet_config, stand_clip

FPS = 50.0


def get_up_clip(name="fallAndGetUp_synthetic", lie_s=1.0, rise_s=1.5, stand_s=1.0, face_down=False):
    """Lying on the back (pelvis pitched so its forward axis points up), or on the front, at
    0.12 m for ``lie_s``, rising to 0.757 m and upright over ``rise_s``, standing ``stand_s``."""
    lie, rise, stand = (int(round(s * FPS)) for s in (lie_s, rise_s, stand_s))
    dt = torch.float64
    u = torch.cat([torch.zeros(lie), torch.linspace(0, 1, rise, dtype=dt), torch.ones(stand)])
    z = 0.12 + (0.757 - 0.12) * u
    pitch = torch.tensor(math.pi / 2 if face_down else -math.pi / 2, dtype=dt)
    lying = quat_from_euler_xyz(torch.zeros((), dtype=dt), pitch, torch.zeros((), dtype=dt))
    up = torch.tensor([1.0, 0, 0, 0], dtype=dt)
    quat = quat_slerp(lying.expand(len(u), 4), up.expand(len(u), 4), u[:, None])
    pos = torch.stack([torch.full_like(z, 0.4), torch.full_like(z, -0.2), z], dim=-1)
    joints = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=dt).repeat(len(u), 1)
    knees = [g1.JOINT_NAMES.index(j) for j in g1.JOINT_NAMES if "knee" in j]
    joints[:, knees] += 1.2 * (1 - u)[:, None]  # knees bent on the floor, straightening as it rises
    return build_clip(RawMotion(name, "synthetic", f"<{name}>", FPS, pos, quat, joints)), lie, rise


@pytest.fixture(scope="module")
def library():
    back, _, _ = get_up_clip()
    front, _, _ = get_up_clip("fallAndGetUp_front", face_down=True)
    return MotionLibrary.from_clips([stand_clip(), back, front])


def get_up_config(**fall):
    cfg = quiet_config()
    fr = cfg.fall_recovery
    fr.enabled, fr.probability, fr.get_up_reference, fr.assist_force_max = True, 1.0, True, 0.0
    for k, v in fall.items():
        setattr(fr, k, v)
    return cfg


def test_segments_start_down_end_up_and_carry_their_posture():
    clip, lie, rise = get_up_clip(lie_s=3.0)
    lib = MotionLibrary.from_clips([stand_clip(), clip])
    seg = GetUpSegments.find(lib, stride=1, stand_s=0.2)
    assert set(seg.clip.tolist()) == {1}  # the stand clip has no get-up
    h = lib.get(seg.clip, seg.start, keys=("root_pos",))["root_pos"][:, 2]
    assert bool((h < 0.3).all())
    end = lib.get(seg.clip, seg.end, keys=("root_pos", "root_quat"))
    assert bool((end["root_pos"][:, 2] >= 0.65).all())
    # the first frame up (upright within 0.35 rad and above 0.65 m), as the clip has it
    up = (clip.root_pos[:, 2] >= 0.65) & (-root_gravity(clip.root_quat)[:, 2] >= math.cos(0.35))
    first_up = int(up.nonzero()[0])
    assert bool((seg.end == first_up + int(0.2 * FPS)).all())
    # lying frames more than 2.5 s before it are no segment starts; every later one is
    assert seg.start.tolist() == [f for f in range(first_up - int(2.5 * FPS), first_up) if float(clip.root_pos[f, 2]) < 0.3]
    # lying on the back: gravity along the pelvis' -x
    assert torch.allclose(seg.posture[0], torch.tensor([-1.0, 0.0, 0.0]), atol=1e-4)


def test_a_library_without_get_up_clips_is_an_error_naming_the_pattern():
    with pytest.raises(ValueError, match="fallAndGetUp"):
        GetUpSegments.find(MotionLibrary.from_clips([stand_clip()]))


def test_choose_picks_the_closest_posture():
    back, _, _ = get_up_clip()
    front, _, _ = get_up_clip("fallAndGetUp_front", face_down=True)
    seg = GetUpSegments.find(MotionLibrary.from_clips([back, front]))
    on_back = torch.tensor([[-0.95, 0.1, -0.1]])
    on_front = torch.tensor([[0.9, -0.2, 0.1]])
    for u in (0.0, 0.5, 0.99):
        assert int(seg.clip[seg.choose(on_back, torch.tensor([u]))]) == 0
        assert int(seg.clip[seg.choose(on_front, torch.tensor([u]))]) == 1


def test_alignment_lays_the_reference_onto_the_robot_and_keeps_its_heights():
    g = torch.Generator().manual_seed(0)
    n = 16
    ref_pos = torch.rand(n, 3, generator=g) * 4 - 2
    ref_quat = quat_from_euler_xyz(torch.full((n,), 0.3), torch.full((n,), -1.4), torch.rand(n, generator=g) * 6)
    yaw = torch.rand(n, generator=g) * 6 - 3
    turn = quat_from_euler_xyz(torch.zeros(n), torch.zeros(n), yaw)
    robot_quat = quat_mul(turn, ref_quat)
    robot_pos = torch.rand(n, 3, generator=g) * 4 - 2
    q, shift = align_to(ref_pos, ref_quat, robot_pos, robot_quat)
    moved = apply_alignment({"root_pos": ref_pos, "root_quat": ref_quat}, q, shift)
    assert torch.allclose(moved["root_pos"][:, :2], robot_pos[:, :2], atol=1e-5)
    assert torch.allclose(moved["root_pos"][:, 2], ref_pos[:, 2])  # lies on the floor as recorded
    dot = (moved["root_quat"] * robot_quat).sum(-1).abs()
    assert bool((dot > 1 - 1e-5).all())


def test_a_fallen_start_tracks_a_get_up_laid_where_it_lies_while_the_user_frame_holds(library):
    env = G1TrackingEnv(library, num_envs=6, config=get_up_config(), seed=3)
    check_env_specs(env, seed=0)
    td = env.reset(reset_clip=0, reset_frame=10)
    gu = env.get_up
    assert bool(gu.active.all())
    assert set(td[keys.MOTION_CLIP].tolist()) <= {1, 2}  # a get-up clip, not the user's stand
    ref, _, _ = env._tracked()
    robot = env.sim.state.qpos
    assert torch.allclose(ref["root_pos"][:, :2], robot[:, :2], atol=1e-4)
    # the segment played is one of the `get_up_nearest` postures closest to the robot's
    g_robot, g_ref = root_gravity(robot[:, 3:7]), root_gravity(ref["root_quat"])
    assert torch.allclose(g_ref, gu.segments.posture[gu.segment], atol=1e-5)  # a yaw keeps the posture
    kth = torch.cdist(g_robot, gu.segments.posture).sort(dim=1).values[:, env.config.fall_recovery.get_up_nearest - 1]
    assert bool(((g_robot - g_ref).norm(dim=-1) <= kth + 1e-5).all())
    frame0 = td[keys.MOTION_FRAME].clone()
    for _ in range(5):
        td = env.step(td.set("action", torch.zeros(6, 29)))["next"]
    still = gu.active
    assert bool(still.any())
    assert torch.equal(td[keys.MOTION_FRAME][still], frame0[still] + 5)  # the get-up plays on
    assert bool((env.frame == 10).all())  # the user's motion holds its frame meanwhile
    # the PD targets are residuals around the get-up's joints, not the held standing frame's
    q_get_up = env.motion_library.get(td[keys.MOTION_CLIP], td[keys.MOTION_FRAME], keys=("joint_pos",))["joint_pos"]
    q_user = env.motion_library.get(env.clip, env.frame, keys=("joint_pos",))["joint_pos"]
    assert torch.equal(env._reference_joints()[still], q_get_up[still])
    assert not torch.allclose(q_get_up[still], q_user[still], atol=0.1)
    env.close()


def test_a_robot_that_is_up_goes_back_to_the_user_motion(library):
    """begin_recovery on a robot standing at its reference: up at once by the user's criteria,
    so the get-up segment stops and the user's clip plays on."""
    env = G1TrackingEnv(library, num_envs=2, config=get_up_config(probability=0.0), seed=0)
    td = env.reset(reset_clip=0, reset_frame=10)
    assert not bool(env.get_up.active.any())
    env.get_up.begin(torch.arange(2), env.sim.state.qpos[:, :3], env.sim.state.qpos[:, 3:7], torch.zeros(2))
    env.recovering[:] = True
    td = env.step(td.set("action", torch.zeros(2, 29)))["next"]
    assert bool(td["info", "recovery_success"].all())
    assert not bool(env.get_up.active.any())
    td = env.step(td.set("action", torch.zeros(2, 29)))["next"]
    assert td[keys.MOTION_CLIP].tolist() == [0, 0]


def test_begin_recovery_switches_a_fallen_robot_to_a_get_up(library):
    env = G1TrackingEnv(library, num_envs=2, config=get_up_config(probability=0.0), seed=0)
    td = env.reset(reset_clip=0, reset_frame=10)
    # lay robot 1 on its back where it stands
    qpos = env.sim.state.qpos.clone()
    qpos[1, 2] = 0.15
    qpos[1, 3:7] = quat_from_euler_xyz(torch.zeros(()), torch.tensor(-math.pi / 2), torch.zeros(()))
    env.sim.set_state(torch.tensor([1]), qpos[1:2], torch.zeros(1, env.sim.state.qvel.shape[-1]))
    env.begin_recovery(torch.tensor([False, True]))
    assert env.get_up.active.tolist() == [False, True] and env.recovering.tolist() == [False, True]
    td = env.step(td.set("action", torch.zeros(2, 29)))["next"]
    assert int(td[keys.MOTION_CLIP][0]) == 0 and int(td[keys.MOTION_CLIP][1]) == 1  # on its back: the back clip
    assert not bool(td["terminated"][1])  # the window suppresses the instability termination


def test_a_user_frame_that_is_itself_down_is_held_not_replaced(library):
    """A fallen start from a lying frame of a get-up clip keeps that frame (as without the reference)."""
    env = G1TrackingEnv(library, num_envs=2, config=get_up_config(), seed=0)
    env.reset(reset_clip=1, reset_frame=5)
    assert not bool(env.get_up.active.any())


def test_get_up_clips_from_files_are_appended_once(library, tmp_path):
    stand_only = MotionLibrary.from_clips([stand_clip()])
    combined, idx = attach_get_up_clips(stand_only, "", "fallAndGetUp", "cpu")
    assert idx == [] and combined is stand_only
    extra = library.select([1, 2])
    path = tmp_path / "get_up.pt"
    extra.save(path)
    combined, idx = attach_get_up_clips(stand_only, str(path), "fallAndGetUp", "cpu")
    assert combined.clip_names == ("stand", "fallAndGetUp_synthetic", "fallAndGetUp_front") and idx == [1, 2]
    again, idx2 = attach_get_up_clips(combined, str(path), "fallAndGetUp", "cpu")
    assert again is combined and idx2 == [1, 2]  # already in it by name: not added twice
    env = G1TrackingEnv(stand_only, num_envs=2, config=get_up_config(get_up_motions=str(path)), seed=0)
    assert env.motion_library.num_clips == 3 and env.sampler is not None
    td = env.reset()
    assert bool(env.get_up.active.all())  # starts from the stand clip, get-ups from the file
    assert set(env.clip.tolist()) == {0}
    env.close()


def test_without_the_reference_the_env_is_unchanged(library):
    cfg = get_up_config(get_up_reference=False)
    a = G1TrackingEnv(library, num_envs=3, config=cfg, seed=1)
    assert a.get_up is None
    td = a.reset(reset_clip=0, reset_frame=10)
    for _ in range(3):
        td = a.step(td.set("action", torch.zeros(3, 29)))["next"]
    assert td[keys.MOTION_CLIP].tolist() == [0, 0, 0] and td[keys.MOTION_FRAME].tolist() == [10, 10, 10]
    a.close()
