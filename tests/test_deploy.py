"""Deployment: export bundle and metadata, ONNX parity, the torch-free MuJoCo runner against the
env's own evaluation, reference files, numpy quaternions, and streaming into the runner."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import torch

from rgmt import keys as K

pytest.importorskip("onnxruntime")

from rgmt.deploy import npmath  # noqa: E402
from rgmt.deploy.metadata import MetadataError, PolicyMetadata, read_metadata  # noqa: E402
from rgmt.deploy.mujoco_runner import OnnxTracker, default_model_path, run_clip  # noqa: E402
from rgmt.deploy.reference import load_reference  # noqa: E402
from rgmt.deploy.streaming import ReferenceStream, SimulatedLink, streamed_commands  # noqa: E402
from rgmt.evaluation import EvaluationConfig, OnnxPolicy, evaluate, load_checkpoint_policy  # noqa: E402
from rgmt.math import quaternion as tq  # noqa: E402
from rgmt.modules.export import export_policy_bundle  # noqa: E402
from rgmt.motion.library import MotionLibrary  # noqa: E402
from rgmt.robot import g1  # noqa: E402
from rgmt.training.environment import make_env  # noqa: E402


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.bundled()


@pytest.fixture(scope="module")
def bundle(smoke_checkpoint, library, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    lp = load_checkpoint_policy(smoke_checkpoint, library=library)
    env = make_env(library, 2, lp.config.env, lp.config.transforms)
    try:
        report = export_policy_bundle(lp.actor, env, out, {"iteration": lp.iteration})
    finally:
        env.close()
    refs = {name: library.export_reference(name, out / f"{name}.npz") for name in ("stand", "squat")}
    return out, report, lp, refs


def test_bundle_files_metadata_and_parity(bundle):
    out, report, lp, _ = bundle
    for name in ("policy.onnx", "policy.json", "policy.ts", "scene_g1.xml", "g1.xml"):
        assert (out / name).is_file(), name
    assert report["parity_random"] < 1e-5
    meta = read_metadata(out / "policy.onnx")  # from the ONNX file itself
    assert meta == PolicyMetadata.from_json((out / "policy.json").read_text())
    assert meta.joint_names == list(g1.JOINT_NAMES)
    model = mujoco.MjModel.from_xml_path(str(out / "scene_g1.xml"))
    assert np.allclose(meta.kp, model.actuator_gainprm[:, 0]) and np.allclose(meta.kd, -model.actuator_biasprm[:, 2])
    assert np.allclose(meta.action_scale, g1.ACTION_SCALE, rtol=1e-6)
    assert meta.history_length == lp.config.transforms.history_length
    assert meta.window_half_length == lp.config.transforms.window_half_length
    assert meta.control_dt == pytest.approx(0.02) and meta.decimation == 4
    assert meta.inputs["proprio_history"] == ["batch", meta.history_length, 93]
    lo, hi = np.array(meta.start_joint_lower), np.array(meta.start_joint_upper)
    assert lo.shape == (29,) and (lo < hi).all() and (lo >= model.jnt_range[1:, 0]).all()  # the env's soft limits


def test_metadata_errors_name_the_problem(tmp_path):
    good = json.loads(PolicyMetadata(
        joint_names=["a"], kp=[1.0], kd=[1.0], effort_limit=[1.0], default_joint_pos=[0.0], action_scale=[1.0],
        action_clip=1.0, history_length=2, history_padding="same", window_half_length=1, lookahead=None,
        control_dt=0.02, physics_dt=0.005, decimation=4, inputs={}, uses_mask=False).to_json())
    bad = dict(good, kp=[1.0, 2.0])
    with pytest.raises(MetadataError, match="kp has 2 values for 1 joints"):
        PolicyMetadata.from_dict(bad, "x.onnx")
    missing = {k: v for k, v in good.items() if k != "decimation"}
    with pytest.raises(MetadataError, match="decimation"):
        PolicyMetadata.from_dict(missing)
    with pytest.raises(MetadataError, match="format_version"):
        PolicyMetadata.from_dict(dict(good, format_version=99))


def test_runner_reproduces_the_env_evaluation(bundle, library):
    """Same ONNX policy, same clip, no noise: plain MuJoCo and G1TrackingEnv agree."""
    out, _, lp, refs = bundle
    tracker = OnnxTracker(out / "policy.onnx")
    model = mujoco.MjModel.from_xml_path(str(default_model_path()))
    cfg = EvaluationConfig(segment_s=1.0, seeds=(0,), observation_noise_level=0.0, command_noise_level=0.0,
                           max_segments_per_clip=1, clips=("squat",))
    env_result = evaluate(OnnxPolicy(out / "policy.onnx"), library, lp.config.env, lp.config.transforms, cfg)
    steps = env_result.episodes[0]["steps"]
    run = run_clip(tracker, load_reference(refs["squat"]), model, steps=steps)
    env = env_result.per_clip[0]
    assert run.success == bool(env["success"])
    for k in ("mpjpe_mm", "mpkpe_mm", "vel_mm_per_frame", "acc_mm_per_frame2", "heading_deg"):
        assert getattr(run, k) == pytest.approx(env[k], rel=1e-3, abs=1e-3), k


def test_streamed_reference_matches_the_file_when_the_link_is_perfect(bundle):
    out, _, _, refs = bundle
    tracker = OnnxTracker(out / "policy.onnx")
    ref = load_reference(refs["stand"])
    meta = tracker.meta
    L = meta.window_half_length
    offline = run_clip(tracker, ref, steps=40)
    link = SimulatedLink(ref.root_pos, ref.root_quat, ref.joint_pos, fps=ref.fps)
    stream = ReferenceStream(meta.control_dt, L, lookahead=L)
    streamed = run_clip(tracker, ref, commands=streamed_commands(link, stream, delay_s=(L + 1.5) * meta.control_dt), steps=40)
    assert streamed.success == offline.success
    assert streamed.mpjpe_mm == pytest.approx(offline.mpjpe_mm, rel=0.02)
    # a lossy, jittery link still runs and counts what it did
    lossy = SimulatedLink(ref.root_pos, ref.root_quat, ref.joint_pos, fps=ref.fps, latency_s=0.04, jitter_s=0.05, drop_prob=0.2, rng=1)
    s2 = ReferenceStream(meta.control_dt, L, lookahead=0)
    r = run_clip(tracker, ref, commands=streamed_commands(lossy, s2, delay_s=0.12), steps=40)
    assert np.isfinite(r.mpjpe_mm) and lossy.dropped > 0 and s2.stats.reordered > 0


def test_deploy_modules_do_not_import_torch():
    code = ("import sys, rgmt.deploy.mujoco_runner, rgmt.deploy.streaming, rgmt.deploy.metadata, rgmt.deploy.reference; "
            "bad = [m for m in ('torch', 'torchrl', 'tensordict') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_reference_file_errors(tmp_path, library):
    path = library.export_reference("squat", tmp_path / "ok.npz")
    ref = load_reference(path)
    assert ref.num_frames == int(library.clip_length[library.clip_names.index("squat")])
    data = dict(np.load(path))
    broken = dict(data)
    del broken["command"]
    np.savez(tmp_path / "missing.npz", **broken)
    with pytest.raises(ValueError, match="missing fields.*command.*missing.npz"):
        load_reference(tmp_path / "missing.npz")
    nan = dict(data)
    nan["joint_pos"] = nan["joint_pos"].copy()
    nan["joint_pos"][3, 2] = np.nan
    np.savez(tmp_path / "nan.npz", **nan)
    with pytest.raises(ValueError, match="joint_pos.*NaN"):
        load_reference(tmp_path / "nan.npz")
    window, mask = ref.window(0, 3, lookahead=1)
    assert mask.tolist() == [False, False, False, True, True, False, False]
    assert np.array_equal(window[5], window[4]) and np.array_equal(window[0], window[3])


def test_numpy_quaternions_match_torch():
    g = torch.Generator().manual_seed(0)
    a = tq.quat_normalize(torch.randn(64, 4, generator=g, dtype=torch.float64))
    b = tq.quat_normalize(torch.randn(64, 4, generator=g, dtype=torch.float64))
    v = torch.randn(64, 3, generator=g, dtype=torch.float64)
    an, bn, vn = a.numpy(), b.numpy(), v.numpy()
    assert np.allclose(npmath.quat_mul(an, bn), tq.quat_mul(a, b).numpy())
    assert np.allclose(npmath.quat_apply_inverse(an, vn), tq.quat_apply_inverse(a, v).numpy())
    assert np.allclose(npmath.quat_log(an), tq.quat_log(a).numpy(), atol=1e-9)
    assert np.allclose(npmath.quat_slerp(an, bn, 0.3), tq.quat_slerp(a, b, 0.3).numpy())
    gravity = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).expand(64, 3)
    assert np.allclose(npmath.projected_gravity(an), tq.quat_apply_inverse(a, gravity).numpy())
    assert np.allclose(npmath.projected_gravity(an[0]), npmath.projected_gravity(an)[0])  # one quaternion, as on the robot


def test_runner_matches_env_where_the_start_is_clamped(bundle, shared_motions, tmp_path):
    """sub3_largebox's first frame lies outside the soft joint limits the env clamps starts into."""
    out, _, lp, _ = bundle
    lib = MotionLibrary.from_paths([shared_motions / "sub3_largebox_003_mj.npz"])
    env_start = make_env(lib, 1, lp.config.env, lp.config.transforms)
    try:
        base = env_start.base_env
        q0 = lib.frames["joint_pos"][0]
        assert bool(((q0 < base.soft_lower) | (q0 > base.soft_upper)).any())
    finally:
        env_start.close()
    cfg = EvaluationConfig(segment_s=0.4, seeds=(0,), observation_noise_level=0.0, command_noise_level=0.0, max_segments_per_clip=1)
    env_result = evaluate(OnnxPolicy(out / "policy.onnx"), lib, lp.config.env, lp.config.transforms, cfg)
    ref = load_reference(lib.export_reference(0, tmp_path / "box.npz"))
    run = run_clip(OnnxTracker(out / "policy.onnx"), ref, steps=env_result.episodes[0]["steps"])
    assert run.mpjpe_mm == pytest.approx(env_result.per_clip[0]["mpjpe_mm"], rel=1e-4)
    assert run.heading_deg == pytest.approx(env_result.per_clip[0]["heading_deg"], rel=1e-3, abs=1e-4)


def test_ref_root_orientation_policy_runs_the_same_in_plain_mujoco(smoke_checkpoint_orientation, library, tmp_path):
    """A policy that reads its heading error: the runner computes the input as the env does, the
    bundle declares it, and runner and env evaluation agree, offline and streamed."""
    lp = load_checkpoint_policy(smoke_checkpoint_orientation, library=library)
    env = make_env(library, 2, lp.config.env, lp.config.transforms)
    cfg = copy.deepcopy(lp.config.env)
    cfg.reset.rot_yaw = 0.6
    noisy = make_env(library, 8, cfg, lp.config.transforms)
    try:
        export_policy_bundle(lp.actor, env, tmp_path, {"iteration": lp.iteration})
        base = noisy.base_env
        td = base.reset()
        state = base.sim.state_rows(torch.arange(8))
        ref_quat = library.get(base.clip, base.frame, keys=["root_quat"])["root_quat"]
        got = np.stack([OnnxTracker.ref_root_orientation(q, r) for q, r in zip(state.qpos[:, 3:7].double().numpy(), ref_quat.double().numpy())])
        np.testing.assert_allclose(got, td[K.REF_ROOT_ORIENTATION].numpy(), atol=1e-5)
        assert np.abs(got[:, 1]).max() > 0.05  # the start yaw noise shows as heading error
    finally:
        env.close()
        noisy.close()
    meta = read_metadata(tmp_path / "policy.onnx")
    assert meta.uses_ref_root_orientation and meta.inputs[K.ACTOR_REF_ROOT_ORIENTATION] == ["batch", 6]
    tracker = OnnxTracker(tmp_path / "policy.onnx")
    ref_path = library.export_reference("turn_in_place", tmp_path / "turn.npz")
    ecfg = EvaluationConfig(segment_s=1.0, seeds=(0,), observation_noise_level=0.0, command_noise_level=0.0,
                            max_segments_per_clip=1, clips=("turn_in_place",))
    env_result = evaluate(OnnxPolicy(tmp_path / "policy.onnx"), library, lp.config.env, lp.config.transforms, ecfg)
    run = run_clip(tracker, load_reference(ref_path), steps=env_result.episodes[0]["steps"])
    for k in ("mpjpe_mm", "mpkpe_mm", "heading_deg"):
        assert getattr(run, k) == pytest.approx(env_result.per_clip[0][k], rel=1e-3, abs=1e-3), k
    ref = load_reference(ref_path)
    L = tracker.meta.window_half_length
    link = SimulatedLink(ref.root_pos, ref.root_quat, ref.joint_pos, fps=ref.fps)
    streamed = run_clip(tracker, ref, commands=streamed_commands(link, ReferenceStream(0.02, L, lookahead=L),
                                                                  delay_s=(L + 1.5) * 0.02), steps=40)
    assert streamed.mpjpe_mm == pytest.approx(run_clip(tracker, ref, steps=40).mpjpe_mm, rel=0.02)
    tracker.reset()
    with pytest.raises(ValueError, match="reads the reference root orientation"):
        tracker.act(np.zeros(93, np.float32), ref.window(0, L)[0], ref.window(0, L)[1])
