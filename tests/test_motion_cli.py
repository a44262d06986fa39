"""``python -m rgmt.motion``: inspect / qc / convert, bad files, exit codes."""

from __future__ import annotations

import io

import numpy as np
import pytest

from rgmt.motion.bundled import bundled_clip_names, generate_bundled, write_bundled
from rgmt.motion.cli import EXIT_BAD_INPUT, EXIT_OK, EXIT_QC_FAILED, main


def run(*argv):
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv) + ["--no-progress"], out=out, err=err)
    return code, out.getvalue(), err.getvalue()


def test_inspect_bundled_prints_table():
    code, out, err = run("inspect", "bundled")
    print(out)
    assert code == EXIT_OK and err == ""
    header = out.splitlines()[0].split()
    assert header == ["clip", "format", "fps", "frames", "duration", "DoF", "QC"]
    for name in bundled_clip_names():
        row = next(line for line in out.splitlines() if line.startswith(name + " "))
        assert "rgmt_bundled" in row and "50->50" in row and row.rstrip().endswith("PASS")
    assert f"{len(bundled_clip_names())} clips: {len(bundled_clip_names())} passed" in out


def test_qc_bundled_strict_passes():
    code, out, _ = run("qc", "bundled", "--strict")
    print(out)
    assert code == EXIT_OK


@pytest.fixture
def folder_with_bad_file(tmp_path):
    write_bundled(tmp_path, format="npz", names=("stand", "reach"))
    bad = tmp_path / "sub" / "broken.csv"
    bad.parent.mkdir()
    bad.write_text("1,2,3\n4,5,6\n")
    return tmp_path, bad


def test_bad_file_is_named_and_others_still_processed(folder_with_bad_file):
    folder, bad = folder_with_bad_file
    code, out, err = run("qc", str(folder))
    print(out, err)
    assert code == EXIT_BAD_INPUT
    assert str(bad) in err and "expected 36 columns" in err
    assert "stand" in out and "reach" in out and "holosoma_npz" in out
    assert "1 input could not be read" in out
    # --strict stops at the first unreadable file
    code, out, err = run("inspect", str(folder), "--strict")
    assert code == EXIT_BAD_INPUT and str(bad) in err


def test_missing_path_reported(tmp_path):
    code, out, err = run("inspect", "bundled", str(tmp_path / "nope.csv"))
    assert code == EXIT_BAD_INPUT and "nope.csv" in err
    assert "stand" in out


def test_qc_strict_fails_on_bad_clip_and_lists_issues(tmp_path):
    raw = generate_bundled("stand")
    qpos = np.concatenate([raw.root_pos.numpy(), raw.root_quat.numpy(), raw.joint_pos.numpy()], axis=1)
    qpos[:, 2] -= 0.10
    np.savez(tmp_path / "sunken.npz", fps=np.array([50.0]), joint_pos=qpos)
    code, out, _ = run("qc", str(tmp_path))
    print(out)
    assert code == EXIT_OK
    assert "FAIL: ground_penetration" in out
    assert "sunken: [FAIL] ground_penetration: lowest foot-sole point down to -0.100 m" in out
    code, _, _ = run("qc", str(tmp_path), "--strict")
    assert code == EXIT_QC_FAILED
    code, out, _ = run("qc", str(tmp_path), "--strict", "--qc", "downgrade=ground_penetration")
    assert code == EXIT_OK and "PASS (warn: ground_penetration" in out


def test_source_fps_applies_to_csv(tmp_path):
    write_bundled(tmp_path, format="csv", names=("squat",))
    _, out30, _ = run("inspect", str(tmp_path))
    _, out50, _ = run("inspect", str(tmp_path), "--source-fps", "50")
    assert "30->50" in out30 and "13.32 s" in out30  # rgmt's CSV default is 30 fps
    assert "50->50" in out50 and "8.00 s" in out50


def test_convert_writes_library(tmp_path):
    from rgmt.motion.library import MotionLibrary

    raw = generate_bundled("stand")
    qpos = np.concatenate([raw.root_pos.numpy(), raw.root_quat.numpy(), raw.joint_pos.numpy()], axis=1)
    qpos[:, 2] += 0.3
    src = tmp_path / "src"
    src.mkdir()
    np.savez(src / "floating.npz", fps=np.array([50.0]), joint_pos=qpos)
    out_path = tmp_path / "lib.pt"
    code, out, _ = run("convert", "bundled", str(src), "-o", str(out_path))
    assert code == EXIT_OK and out_path.is_file() and "wrote" in out
    lib = MotionLibrary.load(out_path)
    assert lib.num_clips == len(bundled_clip_names()) + 1
    code, out, _ = run("convert", "bundled", str(src), "-o", str(out_path), "--drop-failing")
    assert code == EXIT_OK and "dropped 1 clip" in out
    lib = MotionLibrary.load(out_path)
    assert "floating" not in lib.clip_names and lib.num_clips == len(bundled_clip_names())
    out2 = tmp_path / "strict.pt"
    code, _, err = run("convert", str(src), "-o", str(out2), "--strict")
    assert code == EXIT_QC_FAILED and not out2.exists()


def test_usage_errors():
    assert run("inspect")[0] == EXIT_BAD_INPUT  # no path (argparse)
    code, _, err = run("qc", "bundled", "--qc", "nonsense=1")
    assert code == EXIT_BAD_INPUT and "nonsense" in err
