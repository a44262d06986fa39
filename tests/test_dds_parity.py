"""benchmarks/dds_parity.py without DDS: the segment references it writes and the table it draws."""

from __future__ import annotations

import numpy as np

from tests.scripts import REPO, load_script


def _report(dds_ok, inproc_ok, mm=50.0, p99=3.0, fell=None):
    return {"success": dds_ok, "mpjpe_mm": mm + 1, "latency_ms": {"p99": p99},
            "in_process": {"success": inproc_ok, "mpjpe_mm": mm, "fell_at_step": None},
            "details": {"fell_at_step": fell}}


def test_a_segments_reference_is_its_frames_of_the_clip(tmp_path):
    from rgmt.deploy.reference import load_reference
    from rgmt.evaluation.rollout import plan_segments
    from rgmt.motion import MotionLibrary

    mod = load_script(REPO / "benchmarks" / "dds_parity.py", "bench_dds_parity")
    lib = MotionLibrary.bundled()
    seg = plan_segments(lib, 2.0)[1]
    part = load_reference(mod.segment_reference(lib, seg, tmp_path / "seg.npz"))
    whole = load_reference(lib.export_reference(seg.clip, tmp_path / "whole.npz"))
    assert part.num_frames == seg.steps + 1
    assert np.array_equal(part.joint_pos, whole.joint_pos[seg.start : seg.start + seg.steps + 1])
    assert np.array_equal(part.command, whole.command[seg.start : seg.start + seg.steps + 1])
    assert not (tmp_path / "seg_clip.npz").exists()


def test_summary_counts_agreement_and_lists_the_segments_that_differ():
    mod = load_script(REPO / "benchmarks" / "dds_parity.py", "bench_dds_parity")
    rows = [{"segment": "a_0", "dds": _report(True, True)}, {"segment": "a_500", "dds": _report(False, True, fell=84, p99=4.5),
            "env_latency": {"0": True, "5ms": False, "10ms": False, "deploy": False}},
            {"segment": "b_0", "dds": {"error": "boom", "rc": 1}}]
    s = mod.summarise(rows)
    assert (s["segments"], s["ran"], s["agree_on_success"]) == (3, 2, 1)
    assert s["dds_success"] == 0.5 and s["in_process_success"] == 1.0 and s["dds_mpjpe_mm"] == 51.0
    assert s["both_completed"]["segments"] == 1
    assert [d["segment"] for d in s["differ"]] == ["a_500"] and s["differ"][0]["dds_fell_at_step"] == 84
    text = mod.table(s, rows, levels=True)
    assert "| a_500 | fell | done | 84 | 4.50 | done / fell / fell / fell |" in text
