"""Evaluation: metric values on known trajectories, the fall criterion, segments, subsets,
reports, the evaluation of real policies, the noise sweep and the recipes' outputs."""

from __future__ import annotations

import csv
import json
import math

import pytest
import torch

from rgmt.envs import G1TrackingEnvConfig
from rgmt.envs.terminations import fell
from rgmt.evaluation import (
    EvaluationConfig,
    ZeroResidualPolicy,
    acceleration_error,
    evaluate,
    load_checkpoint_policy,
    mpjpe,
    mpkpe,
    plan_segments,
    velocity_error,
)
from rgmt.evaluation.policies import resolve_policies
from rgmt.evaluation.report import table_a, write_metrics
from rgmt.evaluation.subsets import ManifestError, UNASSIGNED, assign_subsets, subsets_from_manifest
from rgmt.evaluation.sweep import noise_sweep, plot_sweep, write_sweep_csv
from rgmt.motion.library import ClipInfo, MotionLibrary
from rgmt.training.environment import make_env
from rgmt.transforms import TransformsConfig


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.bundled()


# ------------------------------------------------------------------ metrics on known trajectories
def test_mpjpe_is_root_relative_and_exact():
    T, B = 4, 3
    ref = torch.randn(T, B, 3, dtype=torch.float64)
    shifted = ref + torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)  # a global offset only
    assert float(mpjpe(shifted, ref)) == pytest.approx(0.0, abs=1e-9)
    body = ref.clone()
    body[:, 1, 0] += 0.030  # body 1 off by 3 cm, bodies 0 (root) and 2 exact
    assert float(mpjpe(body, ref, root=0)) == pytest.approx(1000 * 0.030 / 3, abs=1e-9)  # 10 mm
    assert float(mpkpe(shifted, ref)) == pytest.approx(1000 * math.sqrt(1 + 4 + 0.25), abs=1e-6)


def test_velocity_and_acceleration_errors_are_exact():
    t = torch.arange(6, dtype=torch.float64)
    ref = torch.zeros(6, 1, 3, dtype=torch.float64)
    drift = ref.clone()
    drift[:, 0, 0] = 0.002 * t  # 2 mm/frame constant drift, no acceleration
    assert float(velocity_error(drift, ref)) == pytest.approx(2.0, abs=1e-9)
    assert float(acceleration_error(drift, ref)) == pytest.approx(0.0, abs=1e-9)
    para = ref.clone()
    para[:, 0, 2] = 0.001 * t**2  # second difference 2 mm/frame²
    assert float(acceleration_error(para, ref)) == pytest.approx(2.0, abs=1e-9)


def test_masked_frames_are_left_out():
    ref = torch.zeros(3, 2, 3)
    body = ref.clone()
    body[2, :, 0] += 1.0  # 1 m error on the last frame only
    mask = torch.tensor([True, True, False])
    assert float(mpkpe(body, ref, mask=mask)) == 0.0
    assert float(mpkpe(body, ref)) == pytest.approx(1000 / 3, rel=1e-6)


def test_heading_error_is_the_wrapped_yaw_difference_in_degrees():
    from rgmt.evaluation.metrics import SegmentErrors, heading_error
    from rgmt.math.quaternion import quat_from_euler_xyz

    def q(yaw_deg, pitch=0.0):
        y = torch.tensor([math.radians(yaw_deg)], dtype=torch.float64)
        return quat_from_euler_xyz(torch.zeros_like(y), torch.full_like(y, pitch), y)

    assert float(heading_error(q(30.0), q(0.0))) == pytest.approx(30.0, abs=1e-9)
    assert float(heading_error(q(-170.0), q(170.0))) == pytest.approx(20.0, abs=1e-9)  # wrapped, not 340
    assert float(heading_error(q(15.0, pitch=0.3), q(15.0))) == pytest.approx(0.0, abs=1e-9)  # tilt is not heading
    rob = torch.cat([q(10.0), q(50.0)])[:, None]  # [T=2, 1, 4]
    ref = torch.cat([q(0.0), q(0.0)])[:, None]
    assert float(heading_error(rob, ref, mask=torch.tensor([[True], [False]]))) == pytest.approx(10.0, abs=1e-9)
    # per segment in SegmentErrors: counted over the same valid frames as the position errors
    pos = torch.zeros(2, 3, 3, dtype=torch.float64)
    e = SegmentErrors(pos, pos, [0, 1], root=0)
    e.add(pos, pos, torch.tensor([True, True]), torch.cat([q(90.0), q(0.0)]), torch.cat([q(0.0), q(0.0)]))
    e.add(pos, pos, torch.tensor([True, False]), torch.cat([q(60.0), q(45.0)]), torch.cat([q(0.0), q(0.0)]))
    rows = e.rows([type("S", (), dict(clip=0, start=0, steps=2))()] * 2, seed=0, success=[True, False])
    assert rows[0]["heading_deg_sum"] / rows[0]["heading_deg_count"] == pytest.approx(75.0)
    assert rows[1]["heading_deg_sum"] == pytest.approx(0.0) and rows[1]["heading_deg_count"] == 1


def test_fall_criterion_edges():
    ref = torch.tensor([[0.0, 0.0, 0.75]]).expand(5, 3)
    z = torch.tensor([0.75, 0.55 + 1e-4, 0.5499, 0.9501, 0.95 - 1e-4])
    got = fell(torch.stack([torch.zeros(5), torch.zeros(5), z], -1), ref)
    assert got.tolist() == [False, False, True, True, False]  # |dz| > 0.2 m, both directions


# ------------------------------------------------------------------ segments
def test_segments_cover_every_clip_exactly_once(library):
    segs = plan_segments(library, segment_s=1.5)
    max_steps = round(1.5 * library.fps)
    for c, length in enumerate(library.clip_length.tolist()):
        mine = [s for s in segs if s.clip == c]
        assert mine[0].start == 0
        assert all(a.start + a.steps == b.start for a, b in zip(mine, mine[1:]))
        assert mine[-1].start + mine[-1].steps == length - 1  # to the last frame
        assert all(0 < s.steps <= max_steps for s in mine)
    assert len(plan_segments(library, 1.5, max_per_clip=1)) == library.num_clips
    with pytest.raises(ValueError):
        plan_segments(library, 0.0)


def test_explicit_starts_pass_through_the_transform_stack(library):
    env = make_env(library, 3, G1TrackingEnvConfig(), TransformsConfig())
    try:
        env.reset(reset_clip=torch.tensor([4, 5, 6]), reset_frame=torch.tensor([0, 7, 20]))
        assert env.base_env.clip.tolist() == [4, 5, 6]
        assert env.base_env.frame.tolist() == [0, 7, 20]
        with pytest.raises(IndexError):
            env.reset(reset_clip=99, reset_frame=0)
    finally:
        env.close()


# ------------------------------------------------------------------ evaluation of policies
def test_zero_policy_evaluation_is_reproducible(library):
    kw = dict(env_config=G1TrackingEnvConfig(), transforms_config=TransformsConfig(),
              config=EvaluationConfig(segment_s=0.6, seeds=(0,), max_segments_per_clip=2, clips=("squat", "stand")))
    a = evaluate(ZeroResidualPolicy(), library, **kw)
    b = evaluate(ZeroResidualPolicy(), library, **kw)
    assert [c["clip"] for c in a.per_clip] == ["squat", "stand"]
    assert len(a.episodes) == 4 and sum(e["start"] == 0 for e in a.episodes) == 2
    assert all(0 < e["steps"] <= 30 for e in a.episodes)
    assert a.per_clip == b.per_clip and a.aggregate == b.aggregate
    for c in a.per_clip:
        assert c["success"] == 1.0 and c["survival"] == 1.0  # PD alone stays up for 0.6 s from the reference state
        assert 0 < c["mpjpe_mm"] < 100 and c["frames"] == sum(e["steps"] for e in a.episodes if e["clip"] == c["clip"])
        assert 0 <= c["heading_deg"] < 10  # neither clip turns; PD from the reference state keeps the heading
    assert "E_yaw" in a.table()


def test_checkpoint_policy_is_rebuilt_and_evaluated(smoke_checkpoint, library):
    lp = load_checkpoint_policy(smoke_checkpoint, library=library)
    assert lp.iteration == 2 and not lp.actor.training
    cfg = EvaluationConfig(segment_s=0.2, seeds=(0, 1), max_segments_per_clip=1, clips=("stand",))
    r = evaluate(lp.actor, library, lp.config.env, lp.config.transforms, cfg)
    assert r.aggregate["mpjpe_mm"] > 0 and math.isfinite(r.aggregate["mpjpe_mm_std"])
    assert len(r.episodes) == 2 and {e["seed"] for e in r.episodes} == {0, 1}
    with pytest.raises(ValueError, match="no policy"):
        resolve_policies()


# ------------------------------------------------------------------ subsets and reports
def _clips(*names_and_paths):
    return [ClipInfo(n, "x", p, 10, 50.0, ()) for n, p in names_and_paths]


def test_manifest_subsets_and_their_errors(tmp_path):
    clips = _clips(("walk", "/d/walk.csv"), ("punch", "/d/punch.pkl"), ("odd", "/d/odd.npz"))
    got, unmatched = subsets_from_manifest(clips, {"mocap": ["walk*"], "video": ["punch.pkl", "missing*"]})
    assert got == ["mocap", "video", UNASSIGNED] and unmatched == ["video: missing*"]
    with pytest.raises(ManifestError, match="several subsets"):
        subsets_from_manifest(clips, {"a": ["walk"], "b": ["walk.csv"]})
    bad = tmp_path / "m.json"
    bad.write_text("{not json")
    with pytest.raises(ManifestError, match="m.json"):
        assign_subsets(clips, bad)


def test_folder_subsets(tmp_path):
    (tmp_path / "mocap").mkdir()
    (tmp_path / "video").mkdir()
    clips = _clips(("a", str(tmp_path / "mocap" / "a.csv")), ("b", str(tmp_path / "video" / "b.csv")),
                   ("c", str(tmp_path / "c.csv")), ("d", "/elsewhere/d.csv"))
    got, _ = assign_subsets(clips, roots=[tmp_path])
    assert got == ["mocap", "video", tmp_path.name, UNASSIGNED]


def test_reports_write_json_csv_and_table_a(library, tmp_path):
    subsets = ["calm" if n in ("stand", "squat") else "active" for n in library.clip_names]
    cfg = EvaluationConfig(segment_s=0.2, seeds=(0, 1), max_segments_per_clip=1, clips=("stand", "squat", "reach"))
    r = evaluate(ZeroResidualPolicy(), library, G1TrackingEnvConfig(), TransformsConfig(), cfg, subsets=subsets)
    assert set(r.subsets) == {"calm", "active"} and r.subsets["calm"]["clips"] == 2
    js, cs = write_metrics(tmp_path, {"zero": r})
    doc = json.loads(js.read_text())
    assert doc["policies"]["zero"]["aggregate"]["success"] == r.aggregate["success"]
    rows = list(csv.DictReader(cs.open()))
    assert [x["level"] for x in rows] == ["clip"] * 3 + ["subset"] * 2 + ["all"]
    text = table_a({"zero": r, "zero again": r})
    assert "calm" in text and "active" in text and text.count("±") == 6  # calm, active, all × two rows


def test_noise_sweep_writes_csv_and_png(smoke_checkpoint, library, tmp_path):
    pols = resolve_policies([smoke_checkpoint], zero_policy=True, library=library)
    cfg = EvaluationConfig(segment_s=0.2, seeds=(0,), max_segments_per_clip=1, clips=("stand",))
    rows = noise_sweep(pols, library, levels=(0.0, 15.0), config=cfg)
    assert [(r["policy"], r["percent"]) for r in rows] == [(pols[0].name, 0.0), (pols[0].name, 1500.0),
                                                          ("zero-residual", 0.0), ("zero-residual", 1500.0)]
    # the zero-residual policy ignores the command window: noise cannot change its rollout
    assert rows[2]["mpjpe_mm"] == rows[3]["mpjpe_mm"]
    assert rows[0]["mpjpe_mm"] != rows[1]["mpjpe_mm"]  # the trained actor reads the noisy window
    path = write_sweep_csv(rows, tmp_path / "s.csv")
    assert len(list(csv.DictReader(path.open()))) == 4
    png = plot_sweep(rows, tmp_path / "s.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_noisy_pd_anchor_moves_the_setpoint_only_under_noise(library):
    base = dict(segment_s=0.4, seeds=(0,), max_segments_per_clip=1, clips=("squat",))
    run = lambda **kw: evaluate(ZeroResidualPolicy(), library, G1TrackingEnvConfig(), TransformsConfig(),  # noqa: E731
                                EvaluationConfig(**base, **kw)).aggregate
    clean = run()
    assert run(noisy_pd_anchor=True, command_noise_level=0.0) == clean  # anchor = the exact current frame
    assert run(command_noise_level=5.0) == clean  # a = 0 ignores the noisy window
    assert run(noisy_pd_anchor=True, command_noise_level=5.0)["mpjpe_mm"] != clean["mpjpe_mm"]


def test_worst_episodes_put_early_falls_first():
    from rgmt.evaluation import EvaluationResult
    from rgmt.evaluation.videos import worst_episodes

    def ep(clip, start, success, frames, mpjpe):
        return {"clip_index": clip, "clip": f"c{clip}", "start": start, "steps": 100, "success": success, "frames": frames,
                "seed": 0, "mpjpe_mm_sum": mpjpe * frames, "mpjpe_mm_count": frames}

    r = EvaluationResult(episodes=[ep(0, 0, True, 100, 90.0), ep(1, 0, False, 80, 20.0), ep(2, 0, False, 10, 30.0),
                                   ep(3, 0, True, 100, 40.0), ep(2, 0, False, 12, 30.0)])  # last: same segment, other seed
    assert [(e["clip_index"], e["frames"]) for e in worst_episodes(r, 4)] == [(2, 10), (1, 80), (0, 100), (3, 100)]


def _final_eval(per_clip: dict[str, tuple[float, float]], survival: float = 0.5) -> dict:
    rows = [dict(clip=c, success=s, mpjpe_mm=e, survival=survival) for c, (s, e) in per_clip.items()]
    agg = dict(success=sum(r["success"] for r in rows) / len(rows), mpjpe_mm=sum(r["mpjpe_mm"] for r in rows) / len(rows),
               survival=survival)
    return {"per_clip": rows, "aggregate": agg}


def test_compare_runs_table_rows_columns_and_missing_clips(tmp_path):
    import json

    from rgmt.evaluation.report import compare_runs, load_run_evaluation

    a = {"trained": _final_eval({"stand": (1.0, 30.0), "squat": (0.5, 55.25)}), "zero_residual": _final_eval({"stand": (0.0, 53.0), "squat": (0.0, 60.4)}, 0.2)}
    b = {"trained": _final_eval({"stand": (0.0, 40.0)})}
    for name, doc in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "evaluation.json").write_text(json.dumps(doc))
    table = compare_runs({"full": load_run_evaluation(tmp_path / "a"), "abl": load_run_evaluation(tmp_path / "b")})
    lines = table.splitlines()
    assert lines[0] == "| run | stand | squat | all (survival) |"
    assert lines[2] == "| full | 100 % / 30.0 | 50 % / 55.2 | 75 % / 42.6 (50.0 %) |"
    assert lines[3] == "| abl | 0 % / 40.0 | - | 0 % / 40.0 (50.0 %) |"  # a clip the run lacks is '-'
    assert lines[4].startswith("| zero-residual | 0 % / 53.0 | 0 % / 60.4 |")
    a["trained"]["per_clip"][0]["heading_deg"] = 12.4  # evaluations with E_yaw show it in degrees
    assert "| 100 % / 30.0 / 12° |" in compare_runs({"full": a})
    with pytest.raises(FileNotFoundError, match="evaluation.json"):
        load_run_evaluation(tmp_path / "missing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "evaluation.json").write_text("{}")
    with pytest.raises(ValueError, match="not a final evaluation"):
        load_run_evaluation(tmp_path / "bad")


def test_compare_runs_recipe_mixes_run_folders_and_evaluate_outputs(tmp_path):
    import json
    import runpy

    run = {"trained": _final_eval({"stand": (1.0, 30.0)}), "zero_residual": _final_eval({"stand": (0.0, 53.0)}, 0.2)}
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "evaluation.json").write_text(json.dumps(run))
    (tmp_path / "ev").mkdir()  # recipes/evaluate.py --out: every policy it evaluated
    (tmp_path / "ev" / "metrics.json").write_text(json.dumps({"info": {}, "policies": {"twist2": _final_eval({"stand": (1.0, 20.0)}, 1.0)}}))
    main = runpy.run_path("recipes/compare_runs.py")["main"]
    table = main([str(tmp_path / "run"), str(tmp_path / "ev"), "--names", "full", "peer"]).splitlines()
    assert [line.split(" | ")[0] for line in table[2:]] == ["| full", "| peer/twist2", "| zero-residual"]  # the floor last
    (tmp_path / "ev" / "metrics.json").write_text(json.dumps({"policies": {"x": {}}}))
    with pytest.raises(ValueError, match="not an evaluation"):
        main([str(tmp_path / "ev")])
    with pytest.raises(FileNotFoundError, match="evaluation.json"):
        main([str(tmp_path / "nothing")])
