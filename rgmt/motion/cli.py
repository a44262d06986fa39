"""``python -m rgmt.motion`` (also ``rgmt-motion``): inspect, quality-check and convert motion data.

Subcommands take motion files and folders (searched recursively); the special path ``bundled``
stands for the clips rgmt generates itself (write ``./bundled`` for a folder of that name). See
``python -m rgmt.motion --help`` for the exit codes and the handling of unreadable files.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import textwrap
import traceback
from pathlib import Path
from typing import Sequence, TextIO

from rgmt.errors import FlagValueError, UserError, check_range, debug_requested, run_main
from rgmt.motion.clip import MotionClip
from rgmt.motion.qc import QCConfig, QCReport, check_clips

__all__ = ["main", "build_parser", "collect_clips", "format_table", "ClipEntry"]

BUNDLED = "bundled"
EXIT_OK, EXIT_QC_FAILED, EXIT_BAD_INPUT = 0, 1, 2
# Formats that store no frame rate: --source-fps applies to these files only.
_RATELESS_SUFFIXES = (".csv",)

_EPILOG = f"""\
paths:
  Files (.csv, .npz, .pkl, .pickle, .joblib) and folders (searched recursively). The path
  '{BUNDLED}' means rgmt's own generated clips; use ./{BUNDLED} for a folder of that name.

unreadable input:
  A file that cannot be read or preprocessed (or a path that does not exist) is reported on
  stderr with the file name and the problem, and the remaining files are processed; the exit
  status is then {EXIT_BAD_INPUT}. 'convert' still writes a library of the clips that could be read.
  With --strict the first unreadable file stops the command (nothing is written).

exit status:
  {EXIT_OK}  everything was read (and, with --strict, every clip passed QC)
  {EXIT_QC_FAILED}  --strict and at least one clip failed QC ('convert' then writes nothing,
     unless --drop-failing removed the failing clips)
  {EXIT_BAD_INPUT}  an input could not be read, or a usage error (one line 'error: ...'; --debug
     or RGMT_DEBUG=1 shows the traceback)

QC settings can be changed with --qc NAME=VALUE (repeatable), e.g. --qc penetration_depth=0.08
--qc downgrade=ground_penetration,body_penetration (report those as warnings). Settings (see
rgmt.motion.qc.QCConfig for their meaning and defaults):
{textwrap.fill(', '.join(f.name for f in dataclasses.fields(QCConfig)), width=94, initial_indent='  ', subsequent_indent='  ')}
"""


class _Abort(Exception):
    """Stop the command (--strict) with the given exit status."""

    def __init__(self, status: int):
        self.status = status


@dataclasses.dataclass
class ClipEntry:
    """One clip row of the table."""

    clip: MotionClip
    source_fps: float


def _parse_qc(settings: Sequence[str]) -> QCConfig:
    config = QCConfig()
    types = {f.name: f for f in dataclasses.fields(QCConfig)}
    changes = {}
    for item in settings:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in types:
            raise FlagValueError(f"--qc is {item!r}", "on the command line", f"give NAME=VALUE with NAME one of: {', '.join(types)}")
        default = getattr(config, name)
        if isinstance(default, bool):
            if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                raise FlagValueError(f"--qc {name} is {value!r}", "on the command line", "give true or false")
            changes[name] = value.lower() in ("1", "true", "yes")
        elif isinstance(default, tuple):
            changes[name] = tuple(v.strip() for v in value.split(",") if v.strip())
        else:
            try:
                changes[name] = type(default)(value)
            except ValueError:
                raise FlagValueError(f"--qc {name} is {value!r}", "on the command line", "give a number") from None
    return config.replace(**changes)


def _report_error(err: str, out: TextIO) -> None:
    if debug_requested() and sys.exc_info()[0] is not None:  # --debug / RGMT_DEBUG=1: the handled error's traceback too
        traceback.print_exc(file=out)
    print(f"error: {err}", file=out)


def collect_clips(
    paths: Sequence[str],
    fps: float = 50.0,
    source_fps: float | None = None,
    strict: bool = False,
    progress: bool = True,
    err: TextIO | None = None,
) -> tuple[list[ClipEntry], list[str]]:
    """Read and preprocess every clip under ``paths``: (entries, error messages)."""
    from rgmt.motion.bundled import bundled_library_clips
    from rgmt.motion.formats import read_motion_file
    from rgmt.motion.preprocess import build_clip, default_fk, expand_motion_paths

    err = sys.stderr if err is None else err
    entries: list[ClipEntry] = []
    errors: list[str] = []

    def bad(message: str) -> None:
        errors.append(message)
        _report_error(message, err)
        if strict:
            raise _Abort(EXIT_BAD_INPUT)

    files: list[Path] = []
    for p in paths:
        if p == BUNDLED:
            entries.extend(ClipEntry(c, float(c.source_fps or c.fps)) for c in bundled_library_clips(fps=fps))
            continue
        try:
            files.extend(expand_motion_paths(p))
        except (UserError, FileNotFoundError) as exc:
            bad(str(exc))
    it = files
    if progress and len(files) > 1:
        from tqdm.auto import tqdm

        it = tqdm(files, desc="reading motions", unit="file", file=err, disable=None)
    fk = default_fk() if files else None
    for f in it:
        try:
            override = source_fps if f.suffix.lower() in _RATELESS_SUFFIXES else None
            for raw in read_motion_file(f, fps=override):
                entries.append(ClipEntry(build_clip(raw, fps=fps, fk=fk), float(raw.fps)))
        except UserError as exc:  # names the file: MotionFormatError, UnknownFormatError, ...
            bad(str(exc))
        except (OSError, ValueError, KeyError, RuntimeError) as exc:  # e.g. a clip too short to resample
            bad(f"{f}: {type(exc).__name__}: {exc}")
    return entries, errors


def _shorten(text: str, width: int) -> str:
    if len(text) <= width:
        return text
    keep = width - 3
    return text[: (keep + 1) // 2] + "..." + text[len(text) - keep // 2:]


def _fmt_fps(x: float) -> str:
    return f"{x:.2f}".rstrip("0").rstrip(".") if not math.isclose(x, round(x)) else f"{x:.0f}"


def format_table(entries: Sequence[ClipEntry], reports: Sequence[QCReport], name_width: int = 48) -> str:
    """The clip table: clip, format, fps (source→control), frames, duration, DoF, QC verdict."""
    header = ("clip", "format", "fps", "frames", "duration", "DoF", "QC")
    rows = []
    for e, r in zip(entries, reports):
        c = e.clip
        dof = "29" if not c.padded_joints else f"{29 - len(c.padded_joints)}-padded"
        rows.append((
            _shorten(c.name, name_width), c.source_format, f"{_fmt_fps(e.source_fps)}->{_fmt_fps(c.fps)}",
            str(c.num_frames), f"{c.duration:.2f} s", dof, r.verdict,
        ))
    widths = [max(len(h), *(len(row[k]) for row in rows)) if rows else len(h) for k, h in enumerate(header)]
    right = {3, 4}

    def line(cells):
        out = [(c.rjust(w) if k in right else c.ljust(w)) for k, (c, w) in enumerate(zip(cells, widths))]
        return "  ".join(out).rstrip()

    lines = [line(header), line(["-" * w for w in widths])] + [line(r) for r in rows]
    return "\n".join(lines)


def _summary(reports: Sequence[QCReport], errors: Sequence[str]) -> str:
    n = len(reports)
    failed = sum(not r.passed for r in reports)
    warned = sum(r.passed and bool(r.warnings) for r in reports)
    text = f"{n} clip{'s' if n != 1 else ''}: {n - failed} passed ({warned} with warnings), {failed} failed QC"
    if errors:
        text += f"; {len(errors)} input{'s' if len(errors) != 1 else ''} could not be read"
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m rgmt.motion",
        description="Inspect, quality-check and convert G1 reference motions.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="{inspect,qc,convert,crouch}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("paths", nargs="+", metavar="PATH", help=f"motion files, folders, or '{BUNDLED}'")
    common.add_argument("--fps", type=float, default=50.0, help="control rate the clips are resampled to (default 50)")
    common.add_argument(
        "--source-fps", type=float, default=None,
        help="frame rate of files that store none (LAFAN1 CSV; rgmt assumes 30). Files that store their rate keep it",
    )
    common.add_argument("--strict", action="store_true", help="stop at the first unreadable file; exit 1 if any clip fails QC")
    common.add_argument("--qc", action="append", default=[], metavar="NAME=VALUE", help="change a QC setting (repeatable)")
    common.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.add_parser("inspect", parents=[common], help="table of clips: format, rates, frames, duration, DoF, QC verdict",
                   epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub.add_parser("qc", parents=[common], help="the table plus every QC finding",
                   epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    conv = sub.add_parser("convert", parents=[common], help="preprocess into a MotionLibrary file (.pt)",
                          epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    conv.add_argument("-o", "--output", required=True, metavar="OUT.pt", help="library file to write")
    conv.add_argument("--drop-failing", action="store_true", help="leave clips that fail QC out of the library")
    conv.add_argument("--device", default="cpu", help=argparse.SUPPRESS)
    _add_crouch_parser(sub)
    return parser


def _add_crouch_parser(sub) -> None:
    from rgmt.motion.crouch import CrouchConfig

    cr = sub.add_parser(
        "crouch", help="write crouched copies (pelvis lowered, feet kept in place) as LAFAN1-G1 CSVs",
        description="Crouched copies of motions (rgmt.motion.crouch): the pelvis lowered and leaning forward, the "
                    "centre of mass and both feet where they were. One <name>~crouch.csv per clip (30 fps) and a "
                    "crouch.json with the settings and what each copy reached.",
    )
    cr.add_argument("paths", nargs="+", metavar="PATH", help="motion files, folders or motion sets (SPLIT.json:SET)")
    cr.add_argument("-o", "--output-dir", required=True, metavar="DIR", help="folder to write the copies to")
    cr.add_argument("--source-fps", type=float, default=None, help="frame rate of files that store none (LAFAN1 CSV: 30)")
    cr.add_argument("--no-progress", action="store_true", help="no progress bar")
    for f in dataclasses.fields(CrouchConfig):
        cr.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default, dest=f.name,
                        help=f"(default {f.default})")


def main(argv: Sequence[str] | None = None, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Run the command; returns the exit status (see ``--help``). A usage error the parser does
    not catch (a flag out of range, a crouch that cannot start) is one line ``error: ...`` on
    ``err`` and status 2 (:func:`rgmt.errors.run_main`); ``--debug`` shows its traceback."""
    err_stream = sys.stderr if err is None else err
    return run_main(lambda args: _main(args, out, err), argv, stream=err_stream)


def _main(argv: Sequence[str], out: TextIO | None, err: TextIO | None) -> int:
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    if args.command == "crouch":
        return _crouch(args, out, err)
    config = _parse_qc(args.qc)
    check_range("--fps", args.fps, low=0.0, low_open=True, hint="the control rate, e.g. 50")
    if args.source_fps is not None:
        check_range("--source-fps", args.source_fps, low=0.0, low_open=True, hint="the files' frame rate, e.g. 30")
    try:
        return _run(args, config, out, err)
    except _Abort as stop:
        return stop.status


def _run(args, config: QCConfig, out: TextIO, err: TextIO) -> int:
    entries, errors = collect_clips(
        args.paths, fps=args.fps, source_fps=args.source_fps, strict=args.strict,
        progress=not args.no_progress, err=err,
    )
    reports = check_clips([e.clip for e in entries], config)
    if entries:
        print(format_table(entries, reports), file=out)
    if args.command == "qc":
        found = [(r, i) for r in reports for i in r.issues]
        if found:
            print("", file=out)
            for r, i in found:
                print(f"{r.name}: {i}", file=out)
    print("", file=out)
    print(_summary(reports, errors), file=out)
    failed = [r for r in reports if not r.passed]
    status = EXIT_BAD_INPUT if errors else EXIT_OK

    if args.command == "convert":
        from rgmt.motion.library import MotionLibrary

        keep = [e.clip for e, r in zip(entries, reports) if r.passed or not args.drop_failing]
        if args.drop_failing and failed:
            print(f"dropped {len(failed)} clip(s) failing QC: {', '.join(r.name for r in failed)}", file=out)
        if args.strict and failed and not args.drop_failing:
            _report_error(f"{len(failed)} clip(s) failed QC; nothing written (use --drop-failing to leave them out)", err)
            return EXIT_QC_FAILED
        if not keep:
            _report_error("no clips to write", err)
            return EXIT_BAD_INPUT
        lib = MotionLibrary.from_clips(keep, device=args.device)
        path = lib.save(args.output)
        frames = sum(c.num_frames for c in keep)
        print(f"wrote {path}: {len(keep)} clips, {frames} frames ({frames / args.fps:.1f} s) at {_fmt_fps(args.fps)} fps", file=out)
        return status
    if args.strict and failed:
        return EXIT_QC_FAILED
    return status


def _crouch(args, out: TextIO, err: TextIO) -> int:
    """``crouch``: one crouched CSV per clip; a clip that cannot be read or crouched is reported and skipped."""
    import json

    from rgmt.motion.crouch import CROUCH_SUFFIX, CrouchConfig, crouch_raw
    from rgmt.motion.formats.lafan_csv import LAFAN_FPS, write_lafan_csv
    from rgmt.motion.preprocess import read_raw_motions
    from rgmt.motion.resample import resample

    try:
        cfg = CrouchConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(CrouchConfig)})
        raws = read_raw_motions(args.paths, source_fps=args.source_fps)
    except (ValueError, KeyError, OSError) as exc:
        _report_error(str(exc), err)
        return EXIT_BAD_INPUT
    outdir = Path(args.output_dir)
    rows, failed = [], 0
    it = raws
    if not args.no_progress and len(raws) > 1:
        from tqdm.auto import tqdm

        it = tqdm(raws, desc="crouching", unit="clip", file=err)
    for raw in it:
        try:
            copy = crouch_raw(resample(raw, LAFAN_FPS), cfg)
        except ValueError as exc:
            _report_error(str(exc), err)
            failed += 1
            continue
        path = write_lafan_csv(copy, outdir / f"{raw.name.replace('/', '_')}{CROUCH_SUFFIX}.csv")
        rows.append({"source": raw.source_path, "clip": raw.name, "file": path.name,
                     **{k[len("crouch_"):]: v for k, v in copy.meta.items() if k.startswith("crouch_")}})
    if rows:
        (outdir / "crouch.json").write_text(json.dumps({"config": dataclasses.asdict(cfg), "clips": rows}, indent=2))
        print(f"{'clip':<28} {'max drop':>9} {'mean drop':>10} {'foot err':>9} {'foot tilt':>10}", file=out)
        for r in rows:
            print(f"{r['clip']:<28} {r['max_drop_m']:>8.3f}m {r['mean_drop_m']:>9.3f}m {1000 * r['max_foot_error_m']:>7.1f}mm "
                  f"{math.degrees(r['max_foot_tilt_rad']):>8.1f}deg", file=out)
    print(f"wrote {len(rows)} crouched cop{'y' if len(rows) == 1 else 'ies'} to {outdir}"
          + (f"; {failed} clip(s) could not be crouched" if failed else ""), file=out)
    return EXIT_BAD_INPUT if failed or not rows else EXIT_OK
