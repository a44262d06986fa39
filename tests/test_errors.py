"""One-line errors for what users get wrong (rgmt.errors): each case through a real entry point.

Every case runs the command as a user would (a subprocess of ``python recipes/...`` or
``python -m rgmt.motion``) and checks what the user sees: exit status 2, exactly one line on
stderr, ``error: <what>, <where>, <what to do>`` naming the file or flag, and no traceback. Each
fails before envs are built, so each takes the seconds of its imports.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from rgmt.errors import (
    CheckpointError,
    FlagValueError,
    IncompatiblePolicyError,
    MissingFileError,
    MotionFileError,
    UnknownFormatError,
    UnreadableFileError,
    UserError,
    check_range,
    require_file,
    run_main,
)
from tests.scripts import RECIPES, REPO


def run(*args: str, env: dict | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    """``python ARGS`` in the repository, as a user types it (``recipes/x.py ...`` or ``-m rgmt.motion ...``)."""
    full = {k: v for k, v in os.environ.items() if k != "RGMT_DEBUG"} | {"OMP_NUM_THREADS": "1"} | (env or {})
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=full)


def assert_one_line_error(proc: subprocess.CompletedProcess, *names) -> str:
    """Status 2, one stderr line ``error: ...`` naming every one of ``names``, no traceback; the line."""
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


# ------------------------------------------------------------------------------------- files
@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """The wrong inputs: a malformed CSV, a file of unknown format, a folder named like a file,
    things that are not checkpoints, a policy checkpoint and motion libraries that do not fit it."""
    import torch

    from rgmt.motion.library import MotionLibrary
    from rgmt.training import TrainConfig

    d = tmp_path_factory.mktemp("wrong_inputs")
    (d / "bad.csv").write_text("1,2,3\n4,5,6\n")  # 3 columns, not 36
    (d / "motion.xyz").write_text("HIERARCHY\n")
    (d / "folder.pt").mkdir()
    (d / "random.pt").write_bytes(os.urandom(512))
    (d / "json.pt").write_text('{"actor": [1, 2, 3]}\n')
    torch.save({"weights": torch.zeros(3)}, d / "not_rgmt.pt")
    (d / "split.json").write_text('{"root": ".", "sets": {"train": [')  # truncated JSON
    # a policy checkpoint's config (no weights needed: the fit is checked before any are loaded)
    torch.save({"config": TrainConfig().to_dict(), "actor": {}, "iteration": 0}, d / "policy.pt")
    MotionLibrary.bundled(fps=30.0).save(d / "lib_30fps.pt")
    lib = MotionLibrary.bundled()
    lib.frames.set("joint_pos", lib.frames["joint_pos"][:, :23].contiguous())
    lib.save(d / "lib_23dof.pt")
    return {p.name: p for p in d.iterdir()} | {"dir": d}


def _train(files, *flags):
    run_dir = files["dir"] / "run"
    return run(RECIPES / "train_full.py", "--preset", "smoke", "--run-dir", run_dir, "--run.logger", "none", *flags), run_dir


# ------------------------------------------------------------------------------------- cases
def test_missing_motion_file(files):
    line = assert_one_line_error(run("-m", "rgmt.motion", "inspect", files["dir"] / "nope.csv"), files["dir"] / "nope.csv")
    assert "does not exist" in line


def test_missing_checkpoint(files):
    nope = files["dir"] / "nope.pt"
    assert_one_line_error(run(RECIPES / "evaluate.py", "--checkpoint", nope, "--out", files["dir"] / "out"), nope, "does not exist")


def test_missing_training_motions_end_before_the_run_folder_is_made(files):
    proc, run_dir = _train(files, "--motions", files["dir"] / "nope.csv")
    assert_one_line_error(proc, files["dir"] / "nope.csv")
    assert not run_dir.exists()


def test_unreadable_checkpoint_a_folder(files):
    assert_one_line_error(run(RECIPES / "export_onnx.py", "--checkpoint", files["folder.pt"], "--out", files["dir"] / "out"),
                          files["folder.pt"], "is a folder")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads a file whatever its permissions")
def test_unreadable_motion_file_no_permission(files, tmp_path):
    locked = tmp_path / "locked.csv"
    locked.write_text("0," * 35 + "0\n")
    locked.chmod(0)
    assert_one_line_error(run("-m", "rgmt.motion", "inspect", locked), locked, "cannot be read")


def test_malformed_motion_file(files):
    line = assert_one_line_error(run("-m", "rgmt.motion", "inspect", files["bad.csv"]), files["bad.csv"])
    assert "expected 36 columns, got 3" in line and "line 1" in line


def test_malformed_training_motions_leave_no_run_folder(files):
    proc, run_dir = _train(files, "--motions", files["bad.csv"])
    assert_one_line_error(proc, files["bad.csv"], "expected 36 columns")
    assert not run_dir.exists()


def test_malformed_motion_set_file(files):
    proc, _ = _train(files, "--motions", f"{files['split.json']}:train")
    assert_one_line_error(proc, files["split.json"], "not valid JSON")


@pytest.mark.parametrize("entry", ["motion", "train"])
def test_unknown_motion_format(files, entry):
    if entry == "motion":
        proc = run("-m", "rgmt.motion", "inspect", files["motion.xyz"])
    else:
        proc, _ = _train(files, "--motions", files["motion.xyz"])
    assert_one_line_error(proc, files["motion.xyz"], "unknown extension '.xyz'")


@pytest.mark.parametrize("flags, named", [
    (("--run.num_envs", "0"), "--run.num_envs is 0"),
    (("--ppo.lr", "-0.001"), "--ppo.lr is -0.001"),
    (("--env.fall_recovery.probability", "1.5"), "--env.fall_recovery.probability is 1.5"),
    (("--run.logger", "tensorboard"), "wandb, csv, none"),
])
def test_flag_value_out_of_range(files, flags, named):
    proc, run_dir = _train(files, *flags)
    assert_one_line_error(proc, named, flags[0])
    assert not run_dir.exists()


def test_motion_cli_flag_out_of_range():
    assert_one_line_error(run("-m", "rgmt.motion", "inspect", "bundled", "--fps", "0"), "--fps is 0.0", "> 0")


@pytest.mark.parametrize("name", ["random.pt", "json.pt", "not_rgmt.pt"])
def test_a_checkpoint_that_is_not_one(files, name):
    line = assert_one_line_error(run(RECIPES / "evaluate.py", "--checkpoint", files[name], "--out", files["dir"] / "out"), files[name])
    assert ("not a readable torch checkpoint" if name != "not_rgmt.pt" else "not an rgmt training checkpoint") in line


@pytest.mark.parametrize("library, problem", [("lib_30fps.pt", "acts at 50 Hz but the motions are at 30 fps"),
                                              ("lib_23dof.pt", "drives 29 joints but the motions have 23")])
def test_a_policy_that_does_not_fit_the_motions(files, library, problem):
    proc = run(RECIPES / "evaluate.py", "--checkpoint", files["policy.pt"], "--motions", files[library], "--out", files["dir"] / "out")
    assert_one_line_error(proc, files["policy.pt"], files[library], problem)


@pytest.mark.parametrize("how", ["flag", "env"])
def test_debug_shows_the_traceback(files, how):
    flags = ("--run.num_envs", "0") + (("--debug",) if how == "flag" else ())
    proc = run(RECIPES / "train_full.py", *flags, env={"RGMT_DEBUG": "1"} if how == "env" else None)
    assert proc.returncode == 1 and "Traceback" in proc.stderr, proc.stderr
    assert proc.stderr.rstrip().splitlines()[-1].startswith("rgmt.errors.FlagValueError: --run.num_envs is 0")


# ------------------------------------------------------------------------------------- the guard itself
def test_guard_prints_one_line_and_strips_debug():
    import io

    seen = []

    def main(argv):
        seen.append(argv)
        raise MotionFileError("a.csv", "line 3: expected 36 columns,\n got 2", hint="fix it")

    err = io.StringIO()
    assert run_main(main, ["x", "--", "--debug"], stream=err) == 2  # after "--": an argument for main, not the guard's
    assert err.getvalue() == "error: line 3: expected 36 columns, got 2, a.csv, fix it\n" and seen == [["x", "--", "--debug"]]
    with pytest.raises(MotionFileError):
        run_main(main, ["--debug", "y"])
    assert seen[-1] == ["y"]  # --debug taken out before main sees it
    assert run_main(lambda argv: None, []) == 0 and run_main(lambda argv: 3, []) == 3 and run_main(lambda argv: "table", []) == 0


def test_bugs_keep_their_traceback_and_argparse_exits_pass_through():
    def bug(argv):
        raise KeyError("not a user error")

    with pytest.raises(KeyError):
        run_main(bug, [])

    def usage(argv):
        raise SystemExit(2)

    with pytest.raises(SystemExit):
        run_main(usage, [])


def test_error_classes_are_the_builtins_raised_before(tmp_path):
    assert isinstance(MissingFileError(tmp_path / "x"), FileNotFoundError)
    assert isinstance(UnreadableFileError(tmp_path, "is a folder"), OSError)
    for cls in (MotionFileError, UnknownFormatError, CheckpointError):
        assert issubclass(cls, ValueError) and issubclass(cls, UserError)
    assert issubclass(FlagValueError, ValueError) and issubclass(IncompatiblePolicyError, ValueError)
    from rgmt.motion import MotionFormatError

    assert MotionFormatError is MotionFileError and issubclass(UnknownFormatError, MotionFormatError)
    assert str(UserError("what", "", "hint")) == "what, hint"  # empty parts left out
    err = pickle.loads(pickle.dumps(MotionFileError("a.csv", "bad", "fix")))  # crosses process boundaries intact
    assert (type(err), err.path, err.problem, str(err)) == (MotionFileError, "a.csv", "bad", "bad, a.csv, fix")
    with pytest.raises(UnreadableFileError, match="is a folder"):
        require_file(tmp_path, "checkpoint")
    with pytest.raises(FlagValueError, match=r"--x is 2, on the command line, give a value >= 0 and <= 1"):
        check_range("--x", 2, low=0, high=1)


ENTRY_POINTS = sorted(RECIPES.glob("*.py")) + [REPO / "rgmt" / "motion" / "cli.py", REPO / "rgmt" / "viz" / "render.py",
                                                 REPO / "rgmt" / "deploy" / "mujoco_runner.py"]


@pytest.mark.parametrize("path", ENTRY_POINTS, ids=lambda p: p.name)
def test_every_entry_point_uses_the_guard(path):
    assert "run_main(" in path.read_text(), f"{path}: its main does not run through rgmt.errors.run_main"
