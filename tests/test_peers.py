"""Peers (released trackers) under rgmt's protocol: TWIST2's observation terms against hand
computations on a known clip, its control law, standing, the evaluator's peer row, the noise
sweep and the command line, and clear errors for bad peer folders.

Tests that run TWIST2 itself need its files (``$RGMT_PEERS_DIR/twist2`` or
``../shared/peers/twist2``) and skip with the reason when they are absent.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from rgmt.evaluation import METRICS, EvaluationConfig
from rgmt.evaluation.peers import Peer, PeerError, PeerUnderTest, ReferenceFrames, Twist2, Twist2Config, Twist2Observation
from rgmt.evaluation.peers import add_peer_arguments, default_peer_dir, evaluate_peer, make_peer, peers_from_args, resolve_peers
from rgmt.evaluation.peers.twist2 import roll_pitch_from_gravity, roll_pitch_from_quat
from rgmt.motion.clip import RawMotion
from rgmt.motion.library import MotionLibrary
from rgmt.motion.preprocess import build_clip
from rgmt.robot import g1
from tests.scripts import RECIPES, load_script

TWIST2_DIR = default_peer_dir("twist2")


@pytest.fixture(scope="module")
def twist2() -> Twist2:
    if not (TWIST2_DIR / Twist2Config.onnx_file).is_file():
        pytest.skip(f"TWIST2 peer files not available: {TWIST2_DIR} (set RGMT_PEERS_DIR to the folder holding twist2/)")
    return make_peer("twist2", TWIST2_DIR)


# ------------------------------------------------------------------ a clip with known answers
FPS, T = 50.0, 60
V_W = np.array([0.6, -0.25, 0.0])  # world root velocity, m/s
YAW_RATE, ROLL, PITCH, HEIGHT = 0.4, 0.08, -0.12, 0.74  # rad/s, rad, rad, m


def _quat_zyx(yaw, pitch, roll):
    cy, sy, cp, sp, cr, sr = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(pitch / 2), np.sin(pitch / 2), np.cos(roll / 2), np.sin(roll / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], -1)


def _rot_zyx(yaw, pitch, roll):
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    return rz @ ry @ rx


def _joints(t):
    return g1.DEFAULT_JOINT_POS[None] + 0.2 * np.sin(2 * np.pi * 0.5 * t[:, None] + np.arange(g1.NUM_JOINTS)[None])


@pytest.fixture(scope="module")
def known_library() -> MotionLibrary:
    """Constant world velocity, constant yaw rate at a fixed roll and pitch, sinusoidal joints."""
    t = np.arange(T) / FPS
    root_pos = np.array([0.3, -0.1, HEIGHT]) + t[:, None] * V_W
    quat = _quat_zyx(YAW_RATE * t + 0.3, np.full(T, PITCH), np.full(T, ROLL))
    f64 = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    raw = RawMotion("known", "test", "known.npz", FPS, f64(root_pos), f64(quat), f64(_joints(t)))
    return MotionLibrary.from_clips([build_clip(raw, fps=FPS)])


def test_mimic_observation_terms_match_hand_computation(known_library):
    k = np.array([20, 31, 45])
    t = k / FPS
    ref = ReferenceFrames.gather(known_library, torch.zeros(3, dtype=torch.long), torch.from_numpy(k))
    m = Twist2Observation().mimic(ref)
    assert m.shape == (3, 35)
    for i, ti in enumerate(t):
        r = _rot_zyx(YAW_RATE * ti + 0.3, PITCH, ROLL)
        v_b = r.T @ V_W  # world velocity in the reference root frame
        np.testing.assert_allclose(m[i, 0:2], v_b[:2], atol=1e-4)
        assert m[i, 2] == pytest.approx(HEIGHT, abs=1e-6)
        np.testing.assert_allclose(m[i, 3:5], [ROLL, PITCH], atol=1e-5)
        # ω_world = (0, 0, yaw rate); its z in the root frame is yaw rate · cos(roll) · cos(pitch)
        assert m[i, 5] == pytest.approx(YAW_RATE * math.cos(ROLL) * math.cos(PITCH), abs=1e-4)
        np.testing.assert_allclose(m[i, 6:], _joints(np.array([ti]))[0], atol=1e-6)


def test_roll_pitch_from_gravity_equals_their_euler_angles():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    from rgmt.deploy.npmath import projected_gravity

    np.testing.assert_allclose(roll_pitch_from_gravity(projected_gravity(q)), roll_pitch_from_quat(q), atol=1e-9)
    np.testing.assert_allclose(roll_pitch_from_quat(_quat_zyx(np.array([1.0]), np.array([-0.3]), np.array([0.2])))[0], [0.2, -0.3], atol=1e-12)


def test_command_noise_reaches_only_the_terms_twist2_reads(known_library):
    ref = ReferenceFrames.gather(known_library, torch.zeros(2, dtype=torch.long), torch.tensor([10, 30]))
    obs = Twist2Observation()
    clean = obs.mimic(ref)
    unread = ReferenceFrames(**{**ref.__dict__, "command": ref.command.copy()})
    unread.command[:, [2, 3, 4]] += 0.7  # v_z, ω_x, ω_y: not in TWIST2's mimic obs
    np.testing.assert_array_equal(obs.mimic(unread), clean)
    from rgmt.transforms import CommandNoise

    noisy = ReferenceFrames.gather(known_library, torch.zeros(2, dtype=torch.long), torch.tensor([10, 30]), noise=CommandNoise(2.0, seed=0))
    m = obs.mimic(noisy)
    assert (m[:, 2] == clean[:, 2]).all()  # root height: no Table I term
    changed = np.abs(m - clean) > 1e-6
    assert changed[:, [0, 1, 3, 4, 5]].all() and changed[:, 6:].all()
    assert np.abs(m[:, 6:] - clean[:, 6:]).max() <= 0.2 + 1e-6  # joint jitter ±0.1 rad × level 2


def test_proprio_terms_and_history_layout():
    obs = Twist2Observation()
    c = obs.config
    rng = np.random.default_rng(1)
    qpos = np.concatenate([[0.1, 0.2, 0.7], _quat_zyx(np.array([0.5]), np.array([0.1]), np.array([-0.2]))[0], rng.normal(size=29)])[None]
    qvel = rng.normal(size=(1, 35))
    last = rng.normal(size=(1, 29)).astype(np.float32)
    p = obs.proprio(qpos, qvel, last)[0]
    assert p.shape == (92,)
    np.testing.assert_allclose(p[0:3], 0.25 * qvel[0, 3:6])
    np.testing.assert_allclose(p[3:5], [-0.2, 0.1], atol=1e-12)
    np.testing.assert_allclose(p[5:34], qpos[0, 7:] - np.asarray(c.default_joint_pos))
    expect_dq = 0.05 * qvel[0, 6:]
    expect_dq[[4, 5, 10, 11]] = 0.0  # ankles
    np.testing.assert_allclose(p[34:63], expect_dq)
    np.testing.assert_allclose(p[63:92], last[0])

    # input = [f_t, f_{t-10} .. f_{t-1} (oldest first, zeros at start), m_t]; rows keep their own history
    obs.reset(2)
    rows = np.array([1])
    frames = []
    for step in range(3):
        m = np.full((1, 35), float(step + 1))
        x = obs(rows, qpos, qvel, m)
        assert x.shape == (1, c.input_dim) == (1, 1432)
        np.testing.assert_array_equal(x[0, -35:], m[0])
        hist = x[0, 127:-35].reshape(10, 127)
        assert (hist[: 10 - step] == 0).all()
        for j, f in enumerate(frames):  # earlier frames, oldest first, at the end of the history
            np.testing.assert_array_equal(hist[10 - step + j], f)
        frames.append(x[0, :127].copy())
        obs.push(rows, x, np.full((1, 29), 3.0 + step, dtype=np.float32))
    assert (obs.history[0] == 0).all() and (obs.last_action[0] == 0).all()
    assert (obs.last_action[1] == 5.0).all()  # the raw action, unclipped by the push


# ------------------------------------------------------------------ the peer evaluator without peer files
class _HoldReference(Peer):
    """rgmt's zero-residual policy written as a peer: rgmt's model, its rates, PD on q_ref."""

    name = "hold-reference"
    physics_dt, policy_dt, reference_dt = g1.PHYSICS_DT, g1.CONTROL_DT, g1.CONTROL_DT

    def __init__(self):
        self.model, self.source = g1.load_model(), "rgmt"

    def start_state(self, ref):
        from rgmt.deploy.npmath import quat_apply_inverse

        return (np.concatenate([ref.root_pos, ref.root_quat, ref.joint_pos], -1),
                np.concatenate([ref.root_lin_vel_w, quat_apply_inverse(ref.root_quat, ref.root_ang_vel_w), ref.joint_vel], -1))

    def reset(self, n):
        pass

    def reference_observation(self, ref):
        return ref.command[:, 9:]

    def act(self, rows, qpos, qvel, q_ref):
        return q_ref


def test_a_peer_that_is_the_zero_residual_policy_gets_its_row():
    """Same protocol, two simulations: falls on the same frames, errors within a few percent
    (the env clamps start joints to soft limits and reads bodies at its own point of the step)."""
    from rgmt.envs import G1TrackingEnvConfig
    from rgmt.evaluation import ZeroResidualPolicy, evaluate
    from rgmt.transforms import TransformsConfig

    lib = MotionLibrary.bundled()
    cfg = EvaluationConfig(segment_s=2.0, seeds=(0,), max_segments_per_clip=1, clips=("squat", "step_in_place"))
    peer = evaluate_peer(_HoldReference(), lib, cfg)
    env = evaluate(ZeroResidualPolicy(), lib, G1TrackingEnvConfig(), TransformsConfig(), cfg)
    for a, b in zip(peer.per_clip, env.per_clip):
        assert a["clip"] == b["clip"] and a["success"] == b["success"] == 0.0  # PD alone falls within 2 s
        assert a["survival"] == pytest.approx(b["survival"], abs=0.03)
        for k in ("mpjpe_mm", "mpkpe_mm", "vel_mm_per_frame", "acc_mm_per_frame2"):
            assert a[k] == pytest.approx(b[k], rel=0.05), k
    with pytest.raises(ValueError, match="reads a reference every 0.02 s; the library is at 30"):
        evaluate_peer(_HoldReference(), MotionLibrary.bundled(fps=30.0), cfg)


# ------------------------------------------------------------------ bad peer folders
def _onnx_model(path: Path, width: int, out: int = 29) -> Path:
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    w = numpy_helper.from_array(np.zeros((width, out), np.float32), "w")
    graph = helper.make_graph([helper.make_node("MatMul", ["input", "w"], ["output"])], "g",
                              [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", width])],
                              [helper.make_tensor_value_info("output", TensorProto.FLOAT, ["batch", out])], [w])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return path


def test_bad_peer_folders_give_clear_errors(tmp_path):
    with pytest.raises(PeerError, match="peer folder not found"):
        Twist2(tmp_path / "absent")
    (tmp_path / Twist2Config.model_file).write_text("<mujoco/>")
    with pytest.raises(PeerError, match=rf"{Twist2Config.onnx_file}: file not found"):
        Twist2(tmp_path)
    bad = _onnx_model(tmp_path / Twist2Config.onnx_file, width=1402)  # a wrong width
    with pytest.raises(PeerError, match=rf"{bad.name}: input 'input' takes 1402 floats; TWIST2's observation has 1432"):
        Twist2(tmp_path)
    _onnx_model(bad, width=1432, out=23)
    with pytest.raises(PeerError, match="output 'output' has 23 values"):
        Twist2(tmp_path)
    with pytest.raises(ValueError, match="unknown peer 'gmt'"):
        make_peer("gmt", tmp_path)
    with pytest.raises(ValueError, match="2 --peer-dir for 1 --peer"):
        resolve_peers(["twist2"], [tmp_path, tmp_path])


def _peer_args(argv: list[str]):
    import argparse

    p = argparse.ArgumentParser()
    add_peer_arguments(p)
    return p.parse_args(argv)


def test_every_peer_config_field_is_a_flag():
    args = _peer_args(["--peer", "twist2", "--twist2.physics_dt", "0.005", "--twist2.torque_limit"] + ["50"] * 29
                      + ["--twist2.zeroed_joint_vel", "4", "5"])
    assert args.__dict__["twist2.physics_dt"] == 0.005
    fields = {f for f in Twist2Config.__dataclass_fields__}
    assert {k.split(".", 1)[1] for k in vars(args) if k.startswith("twist2.")} == fields
    with pytest.raises(ValueError, match=r"--twist2.physics_dt given without --peer twist2"):
        peers_from_args(_peer_args(["--twist2.physics_dt", "0.005"]))
    with pytest.raises(ValueError, match="'none' stands alone"):
        peers_from_args(_peer_args(["--peer", "twist2", "--twist2.torque_limit", "none", "50"]))


def test_peer_flags_reach_the_peer(twist2):
    (peer,) = peers_from_args(_peer_args(["--peer", "twist2", "--peer-dir", str(TWIST2_DIR), "--twist2.physics_dt", "0.005",
                                          "--twist2.torque_limit", "none"]))
    assert peer.peer.config.physics_dt == 0.005 and peer.peer.model.opt.timestep == 0.005
    assert peer.peer.config.torque_limit is None
    assert peer.peer.describe()["config"]["physics_dt"] == 0.005  # recorded with the results (metrics.json meta)
    (default,) = peers_from_args(_peer_args(["--peer", "twist2", "--peer-dir", str(TWIST2_DIR)]))
    assert default.peer.config == Twist2Config() and default.peer.model.opt.timestep == Twist2Config.physics_dt


def test_bad_peer_models_give_clear_errors(tmp_path):
    _onnx_model(tmp_path / Twist2Config.onnx_file, width=1432)
    xml = tmp_path / Twist2Config.model_file
    xml.write_text("<mujoco><worldbody><body name='pelvis'><freejoint/><geom size='0.1'/>"
                   "<body><joint name='knee' type='hinge'/><geom size='0.1'/></body></body></worldbody></mujoco>")
    with pytest.raises(PeerError, match=rf"{xml.name}: the model's hinge joints are not rgmt's 29 JOINT_NAMES"):
        Twist2(tmp_path)
    xml.write_text("<mujoco><worldbody><geom type='mesh' mesh='missing'/></worldbody></mujoco>")
    with pytest.raises(PeerError, match=rf"{xml.name}: MuJoCo cannot load the model"):
        Twist2(tmp_path)


def test_recipe_names_the_bad_peer_folder(tmp_path, capsys):
    with pytest.raises(SystemExit):
        _recipe("evaluate").main(["--peer", "twist2", "--peer-dir", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")])
    assert str(tmp_path / "nowhere") in capsys.readouterr().err


# ------------------------------------------------------------------ TWIST2 itself
def test_control_law_in_the_actuators_is_the_readme_formula(twist2):
    """PD inside MuJoCo (gain kp, bias -kp, -kd, force range ±tau_max) == their Python torque loop."""
    raw = mujoco.MjModel.from_xml_path(twist2.model_path)
    raw.opt.timestep = 0.001
    qpos, qvel = twist2.default_start_state()
    target = twist2.obs.default_q + np.random.default_rng(0).uniform(-1.5, 1.5, 29)  # saturates the weak joints
    kp, kd, tau = (np.asarray(x, dtype=float) for x in (twist2.config.kp, twist2.config.kd, twist2.config.kp))
    a, b = mujoco.MjData(twist2.model), mujoco.MjData(raw)
    for d, m in ((a, twist2.model), (b, raw)):
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
    ctrl = np.empty(29)
    ctrl[twist2.actuators] = target
    saturated = 0
    for _ in range(20):
        twist2.physics(a, ctrl)
        for _ in range(10):
            torque = np.clip(kp * (target - b.qpos[7:]) - kd * b.qvel[6:], -tau, tau)
            saturated += int((np.abs(torque) == tau).sum())
            b.ctrl[twist2.actuators] = torque
            mujoco.mj_step(raw, b)
    assert saturated > 0
    np.testing.assert_allclose(a.qpos, b.qpos, atol=1e-9)
    np.testing.assert_allclose(a.qvel, b.qvel, atol=1e-7)


def test_standing_with_the_default_reference_keeps_twist2_up_for_5s(twist2):
    d = mujoco.MjData(twist2.model)
    d.qpos[:], d.qvel[:] = twist2.default_start_state()
    mujoco.mj_forward(twist2.model, d)
    twist2.reset(1)
    rows, m = np.array([0]), twist2.obs.default_mimic(1)
    heights = []
    for _ in range(500):  # 5 s at 100 Hz
        twist2.physics(d, twist2.act(rows, d.qpos[None].copy(), d.qvel[None].copy(), m)[0])
        heights.append(d.qpos[2])
    assert min(heights) > 0.7
    assert np.abs(roll_pitch_from_quat(d.qpos[3:7])).max() < 0.2 and np.linalg.norm(d.qpos[:2]) < 0.3


def test_start_state_puts_the_peer_on_the_reference_bodies(twist2):
    lib = MotionLibrary.bundled()
    n = lib.num_clips
    ref = ReferenceFrames.gather(lib, torch.arange(n), torch.full((n,), 12))
    qpos, qvel = twist2.start_state(ref)
    ids, kept = twist2.body_ids(lib.body_names)
    assert len(kept) == len(lib.body_names) == 30
    d = mujoco.MjData(twist2.model)
    for i in range(n):
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(twist2.model, d)
        assert np.linalg.norm(d.xpos[ids] - ref.body_pos_w[i][kept], axis=-1).max() < 1e-3
        # root angular velocity: body frame in qvel, back to the world frame it came from
        np.testing.assert_allclose(d.xmat[ids[0]].reshape(3, 3) @ d.qvel[3:6], ref.root_ang_vel_w[i], atol=1e-5)


def test_evaluator_peer_row_has_every_metric(twist2, tmp_path):
    from rgmt.envs import G1TrackingEnvConfig
    from rgmt.evaluation import ZeroResidualPolicy, evaluate
    from rgmt.evaluation.report import table_a, write_metrics
    from rgmt.transforms import TransformsConfig

    lib = MotionLibrary.bundled()
    subsets = ["calm" if n == "stand" else "stepping" for n in lib.clip_names]
    cfg = EvaluationConfig(segment_s=1.0, seeds=(0, 1), max_segments_per_clip=1, clips=("stand", "step_in_place"))
    r = evaluate_peer(twist2, lib, cfg, subsets=subsets)
    assert len(r.episodes) == 4 and [c["clip"] for c in r.per_clip] == ["stand", "step_in_place"]
    for row in [r.aggregate, *r.subsets.values(), *r.per_clip]:
        for k in METRICS:
            assert math.isfinite(row[k]) and math.isfinite(row[k + "_std"]), (k, row)
    assert r.aggregate["success"] == 1.0 and 0 < r.aggregate["mpjpe_mm"] < 100 and r.aggregate["acc_mm_per_frame2"] > 0
    assert all(e["frames"] == e["steps"] == 50 for e in r.episodes)  # 1 s on the 50 Hz grid
    a, b = ([e for e in r.episodes if e["seed"] == s] for s in (0, 1))
    # no noise: the same rollout for every seed, marked as a repeat (not counted in n)
    assert [dict({k: v for k, v in e.items() if k != "repeat_of"}, seed=0) for e in b] == a
    assert all(e["repeat_of"] == 0 for e in b) and r.aggregate["n"] == len(a)
    assert r.meta["peer"] == "twist2" and r.meta["bodies_not_in_peer_model"] == []

    zero = evaluate(ZeroResidualPolicy(), lib, G1TrackingEnvConfig(), TransformsConfig(), cfg, subsets=subsets)
    js, cs = write_metrics(tmp_path, {"zero-residual": zero, "twist2": r})
    assert json.loads(js.read_text())["policies"]["twist2"]["aggregate"]["mpkpe_mm"] == r.aggregate["mpkpe_mm"]
    rows = [x for x in csv.DictReader(cs.open()) if x["policy"] == "twist2"]
    assert [x["level"] for x in rows] == ["clip", "clip", "subset", "subset", "all"]
    assert all(x[k] not in ("", "nan") for x in rows for k in METRICS)
    text = table_a({"zero-residual": zero, "twist2": r})
    assert text.splitlines()[-2].startswith("twist2") and text.count("±") == 6
    assert text.splitlines()[-1].startswith("n = ")


def test_noise_sweep_carries_a_peer_curve(twist2):
    from rgmt.evaluation.sweep import noise_sweep

    lib = MotionLibrary.bundled()
    cfg = EvaluationConfig(segment_s=0.5, seeds=(0, 1), max_segments_per_clip=1, clips=("step_in_place",))
    rows = noise_sweep([PeerUnderTest("twist2", twist2)], lib, levels=(0.0, 10.0), config=cfg)
    assert [(r["policy"], r["percent"]) for r in rows] == [("twist2", 0.0), ("twist2", 1000.0)]
    assert rows[0]["mpjpe_mm_std"] == 0.0 and rows[1]["mpjpe_mm_std"] > 0.0  # noise streams differ per seed
    assert rows[1]["mpjpe_mm"] != rows[0]["mpjpe_mm"]


def _recipe(name: str):
    return load_script(RECIPES / f"{name}.py", f"recipe_{name}")


def test_evaluate_recipe_with_a_peer(twist2, tmp_path, capsys):
    out = tmp_path / "eval"
    assert _recipe("evaluate").main(["--peer", "twist2", "--peer-dir", str(TWIST2_DIR), "--out", str(out), "--seeds", "1",
                                     "--segment-s", "0.4", "--max-segments-per-clip", "1", "--quiet"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert list(doc["policies"]) == ["twist2"] and doc["policies"]["twist2"]["meta"]["source"] == str(TWIST2_DIR)
    assert "twist2" in (out / "table.txt").read_text().split("Table (a)")[1]


def test_noise_sweep_recipe_with_a_peer(twist2, tmp_path):
    out = tmp_path / "sweep"
    assert _recipe("noise_sweep").main(["--peer", "twist2", "--peer-dir", str(TWIST2_DIR), "--clips", "stand", "--levels", "0", "5",
                                        "--seeds", "1", "--segment-s", "0.3", "--max-segments-per-clip", "1", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "noise_sweep.csv").open()))
    assert [(r["policy"], r["percent"]) for r in rows] == [("twist2", "0.0"), ("twist2", "500.0")]
    assert (out / "noise_sweep.png").read_bytes()[:4] == b"\x89PNG"


def test_twist2_under_a_perturbation_in_its_own_simulation(twist2):
    """Pushes and a payload act on TWIST2's model and state; its model is its own again afterwards."""
    from rgmt.evaluation.perturbations import perturbation

    lib = MotionLibrary.from_clips([build_clip(RawMotion("stand", "test", "stand.npz", 50.0,
                                                         torch.tensor([[0.0, 0.0, 0.793]], dtype=torch.float64).repeat(160, 1),
                                                         torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64).repeat(160, 1),
                                                         torch.as_tensor(twist2.config.default_joint_pos, dtype=torch.float64).repeat(160, 1)),
                                               fps=50.0)])
    mass = twist2.model.body_mass.copy()
    nominal = evaluate_peer(twist2, lib, EvaluationConfig(seeds=(0,)))
    for family, level in (("push", "3"), ("payload", "6")):
        res = evaluate_peer(twist2, lib, EvaluationConfig(seeds=(0,), perturbation=perturbation(family, level)))
        assert res.meta["perturbation"]["family"] == family
        assert res.aggregate["mpjpe_mm"] != pytest.approx(nominal.aggregate["mpjpe_mm"], rel=1e-4)
    assert np.array_equal(twist2.model.body_mass, mass)
