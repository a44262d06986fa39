"""Perturbations on a peer's own simulation (rgmt.evaluation.peers.conditions): each family
changes the part of the peer's model or loop it names, gives the model back afterwards, and on
rgmt's own model acts as it does in rgmt's env."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rgmt.envs import G1TrackingEnvConfig
from rgmt.evaluation import EvaluationConfig, ZeroResidualPolicy, evaluate
from rgmt.evaluation.peers import evaluate_peer
from rgmt.evaluation.peers.conditions import PeerConditions, foot_contact_geoms
from rgmt.evaluation.perturbations import DEPLOY, FAMILIES, perturbation
from rgmt.motion import MotionLibrary
from rgmt.robot import g1
from rgmt.transforms import TransformsConfig
from tests.test_env import stand_clip
from tests.test_peers import _HoldReference


class _Held(_HoldReference):
    def pose_ctrl(self, joint_pos):
        return np.asarray(joint_pos, dtype=float).copy()


@pytest.fixture()
def peer():
    return _Held()


def _start(n):
    qpos = np.tile(np.concatenate([[0, 0, 0.757, 1, 0, 0, 0], g1.DEFAULT_JOINT_POS]), (n, 1))
    return qpos, np.zeros((n, 6 + g1.NUM_JOINTS))


def _conditions(peer, family, level=DEPLOY, n=4, seed=0):
    return PeerConditions(peer, perturbation(family, level), n, seed, *_start(n))


def test_friction_takes_the_foot_floor_contact_and_is_given_back(peer):
    m = peer.model
    before = {f: getattr(m, f).copy() for f in ("geom_friction", "geom_priority", "body_mass")}
    c = _conditions(peer, "friction", "1.6")
    feet = foot_contact_geoms(m)
    c.swap.write(2)
    assert np.allclose(m.geom_friction[feet, 0], 1.6) and (m.geom_priority[feet] > np.delete(m.geom_priority, feet).max()).all()
    others = np.setdiff1d(np.arange(m.ngeom), feet)
    assert np.array_equal(m.geom_friction[others], before["geom_friction"][others])
    assert np.array_equal(m.body_mass, before["body_mass"])  # friction touches nothing else
    c.close()
    for f, v in before.items():
        assert np.array_equal(getattr(m, f), v), f


def test_payload_and_motor_draw_per_episode_within_their_ranges(peer):
    m = peer.model
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, g1.ANCHOR_BODY)
    mass0, ipos0, gain0, bias0, frc0 = (m.body_mass.copy(), m.body_ipos.copy(), m.actuator_gainprm.copy(),
                                        m.actuator_biasprm.copy(), m.actuator_forcerange.copy())
    pay = _conditions(peer, "payload", n=6)
    offsets = []
    for i in range(6):
        pay.swap.write(i)
        assert m.body_mass[torso] == pytest.approx(mass0[torso] + 3.0)
        assert np.array_equal(np.delete(m.body_mass, torso), np.delete(mass0, torso))
        offsets.append(m.body_ipos[torso] - ipos0[torso])
    offsets = np.array(offsets)
    assert (np.abs(offsets) <= np.array([0.025, 0.05, 0.05]) + 1e-12).all() and offsets.std(0).min() > 0
    pay.close()
    motor = _conditions(peer, "motor", n=6)
    kp = []
    for i in range(6):
        motor.swap.write(i)
        kp.append(m.actuator_gainprm[:, 0] / gain0[:, 0])
        assert np.allclose(-m.actuator_biasprm[:, 1] / m.actuator_gainprm[:, 0], 1.0)  # the PD law keeps its form
        scale = m.actuator_forcerange / frc0
        assert np.allclose(scale, scale[0, 0]) and 0.9 <= scale[0, 0] <= 1.1  # one torque-limit scale per episode
    kp = np.array(kp)
    assert kp.min() >= 0.9 and kp.max() <= 1.1 and kp.std() > 0
    motor.close()
    assert np.array_equal(m.actuator_gainprm, gain0) and np.array_equal(m.actuator_biasprm, bias0)


def test_latency_delays_both_ways_in_policy_periods(peer):
    # _HoldReference acts at 50 Hz: one control step of latency is one of its policy periods
    c = _conditions(peer, "latency", "2", n=2)
    assert c.action_delay.tolist() == [2, 2] and c.observation_delay == 2
    rows = np.arange(2)
    start = c.peer.pose_ctrl(_start(2)[0][:, 7:])
    sent = [c.send(rows, np.full((2, g1.NUM_JOINTS), float(k))) for k in range(4)]
    assert np.allclose(sent[0], start) and np.allclose(sent[1], start)
    assert np.allclose(sent[2], 0.0) and np.allclose(sent[3], 1.0)
    qpos, qvel = _start(2)
    seen = []
    for k in range(4):
        qp = qpos.copy()
        qp[:, 7] = k + 1.0
        seen.append(c.read(rows, qp, qvel)[0][:, 7])
    assert np.allclose(seen[0], qpos[:, 7]) and np.allclose(seen[2], 1.0) and np.allclose(seen[3], 2.0)


def test_physics_step_latency_splits_a_policy_period_and_joins_whole_ones_to_the_action_delay(peer):
    # _HoldReference: 5 ms physics steps, 4 to a 20 ms policy period
    five = _conditions(peer, "latency", "5ms", n=2)
    assert five.physics_late.tolist() == [1, 1] and five.action_delay.tolist() == [0, 0] and five.observation_delay == 0
    whole = _conditions(peer, "latency", DEPLOY, n=2)  # 20 ms: one whole period, nothing split
    assert whole.physics_late.tolist() == [0, 0] and whole.action_delay.tolist() == [1, 1]
    # the late step runs the control that reached the motors before, then the new one
    calls = []
    five.peer.physics = lambda data, ctrl, nstep=None: calls.append((ctrl.copy(), nstep))
    start = five.applied[0].copy()
    five.physics(0, None, np.ones(g1.NUM_JOINTS))
    five.physics(0, None, 2 * np.ones(g1.NUM_JOINTS))
    assert [n for _, n in calls] == [1, 3, 1, 3]
    assert np.allclose(calls[0][0], start) and np.allclose(calls[1][0], 1.0)
    assert np.allclose(calls[2][0], 1.0) and np.allclose(calls[3][0], 2.0)


def test_sensor_offsets_are_per_episode_and_bounded(peer):
    c = _conditions(peer, "sensor", "2", n=8)
    qpos, qvel = _start(8)
    rows = np.arange(8)
    a, b = c.read(rows, qpos, qvel), c.read(rows, qpos, qvel)
    assert np.array_equal(a[0], b[0])  # the same offset all episode long
    dq = a[0][:, 7:] - qpos[:, 7:]
    assert np.abs(dq).max() <= 2 * 0.02 + 1e-12 and dq.std(0).min() > 0
    assert np.abs(a[1][:, 3:6]).max() <= 2 * 0.05 + 1e-12 and np.abs(a[1][:, 3:6]).min() > 0
    tilt = 2 * np.arccos(np.clip(np.abs(a[0][:, 3]), 0, 1))
    assert (tilt > 0).all() and (tilt <= np.sqrt(2) * 2 * 0.035 + 1e-9).all()
    assert np.array_equal(a[0][:, :3], qpos[:, :3]) and np.array_equal(a[1][:, 6:], qvel[:, 6:])  # position and joint rates stay true


def test_pushes_kick_the_root_on_the_reference_grid(peer):
    c = _conditions(peer, "push", "1", n=5, seed=3)
    datas = [mujoco.MjData(peer.model) for _ in range(5)]
    rows = np.arange(5)
    for _ in range(150):  # 3 s: every episode is pushed at least once (intervals of 1-3 s)
        c.after_frame(rows, datas)
    assert (c.pushed >= 1).all()
    for d in datas:
        assert np.abs(d.qvel[:6]).max() > 0 and not d.qvel[6:].any()
    quiet = _conditions(peer, "friction", n=2)
    assert quiet.push_bound is None


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_runs_on_a_peer_and_gives_the_model_back(peer, family):
    lib = MotionLibrary.from_clips([stand_clip(0.6)])
    m = peer.model
    saved = {f: getattr(m, f).copy() for f in ("geom_friction", "geom_priority", "body_mass", "body_ipos", "actuator_gainprm",
                                               "actuator_biasprm", "actuator_forcerange")}
    res = evaluate_peer(peer, lib, EvaluationConfig(seeds=(0, 1), perturbation=perturbation(family)))
    assert res.meta["perturbation"]["family"] == family and 0.0 <= res.aggregate["success"] <= 1.0
    assert np.isfinite(res.aggregate["mpjpe_mm"])
    for f, v in saved.items():
        assert np.array_equal(getattr(m, f), v), f


@pytest.mark.parametrize("family,level", [("friction", "0.3"), ("latency", "1"), ("latency", "5ms"), ("latency", DEPLOY)])
def test_a_peer_on_rgmts_model_meets_the_perturbation_as_rgmts_env_does(family, level):
    """The zero-residual policy, once in rgmt's env and once as a peer on the same model: under a
    deterministic level the two simulations still fall on the same frames, within a few percent."""
    lib = MotionLibrary.bundled()
    cfg = EvaluationConfig(segment_s=2.0, seeds=(0,), max_segments_per_clip=1, clips=("squat", "step_in_place"),
                           perturbation=perturbation(family, level))
    peer = evaluate_peer(_Held(), lib, cfg)
    env = evaluate(ZeroResidualPolicy(), lib, G1TrackingEnvConfig(), TransformsConfig(), cfg)
    nominal = evaluate(ZeroResidualPolicy(), lib, G1TrackingEnvConfig(), TransformsConfig(), EvaluationConfig(
        segment_s=2.0, seeds=(0,), max_segments_per_clip=1, clips=("squat", "step_in_place")))
    for a, b, c in zip(peer.per_clip, env.per_clip, nominal.per_clip):
        assert a["survival"] == pytest.approx(b["survival"], abs=0.03)
        assert a["mpjpe_mm"] == pytest.approx(b["mpjpe_mm"], rel=0.05)
    # the level reaches the env (5 ms of lag moves the zero-residual policy's error by less than 0.1 %)
    rel = 1e-6 if level == "5ms" else 1e-3
    assert any(b["mpjpe_mm"] != pytest.approx(c["mpjpe_mm"], rel=rel) for b, c in zip(env.per_clip, nominal.per_clip))


# ------------------------------------------------------------------ an rgmt policy on another model
RELEASE_ONNX = "pretrained/g1_walk_lafan1/policy.onnx"


def test_an_exported_policy_as_a_peer_on_rgmts_model_matches_the_env(tmp_path):
    """The torch-free policy side on rgmt's own model, in the peer evaluator, reproduces the env's
    evaluation of the same export: the two paths agree before another model is trusted."""
    pytest.importorskip("onnxruntime")
    from rgmt.evaluation.peers.rgmt_onnx import RgmtOnnxPeer
    from rgmt.evaluation.policies import resolve_policies

    lib = MotionLibrary.bundled()
    cfg = EvaluationConfig(segment_s=2.0, seeds=(0,), max_segments_per_clip=1, clips=("step_in_place", "turn_in_place"))
    pol = resolve_policies([], [RELEASE_ONNX], library=lib)[0]
    env = evaluate(pol.policy, lib, pol.env_config, pol.transforms_config, cfg)
    peer = RgmtOnnxPeer(RELEASE_ONNX, g1.default_model_path(), lib)
    assert peer.physics_dt == g1.PHYSICS_DT and peer.decimation == g1.DECIMATION
    res = evaluate_peer(peer, lib, cfg)
    for a, b in zip(res.per_clip, env.per_clip):
        assert a["success"] == b["success"] and a["mpjpe_mm"] == pytest.approx(b["mpjpe_mm"], rel=0.03)
    bad = tmp_path / "one_joint.xml"
    bad.write_text('<mujoco><worldbody><body><freejoint/><geom size="0.1"/><body><joint name="j" type="hinge"/>'
                   '<geom size="0.1"/></body></body></worldbody><actuator><motor joint="j"/></actuator></mujoco>')
    from rgmt.evaluation.peers import PeerError

    with pytest.raises(PeerError, match="one_joint.xml: the model's hinge joints are not rgmt's 29"):
        RgmtOnnxPeer(RELEASE_ONNX, bad, lib)


def test_model_gap_prints_a_row_per_variant(tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    from tests.scripts import REPO, load_script

    mod = load_script(REPO / "benchmarks" / "model_gap.py", "bench_model_gap")
    lib = MotionLibrary.from_clips([stand_clip(0.4)]).save(tmp_path / "stand.pt")
    assert mod.main(["--onnx", RELEASE_ONNX, "--model", str(g1.default_model_path()), "--motions", str(lib)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.endswith("s") and "%" in line]
    assert [r.split("  ")[0].strip() for r in rows] == list(mod.VARIANTS)
