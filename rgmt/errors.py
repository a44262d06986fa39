"""Errors that are the user's to fix, and the guard that reports them in one line.

A missing file, a malformed motion file, a flag out of range or a checkpoint that does not fit
the motions is not a bug, and a 30-line traceback whose last line holds the message buries it.
Such problems are raised as a :class:`UserError`, which carries three parts: *what* is wrong,
*where* (the file, the flag) and *what to do*. Every entry point (the recipes,
``python -m rgmt.motion``, ``python -m rgmt.deploy.mujoco_runner``, ``python -m rgmt.viz.render``)
runs its ``main`` through :func:`run_main`, which prints a UserError as one line and exits with
status 2::

    error: line 1: expected 36 columns, got 3, data/walk.csv, a LAFAN1-G1 CSV has 36 numbers per line: ...

``--debug`` on the command line (or ``RGMT_DEBUG=1``) shows the traceback instead. Anything that
is not a UserError is a bug and keeps its traceback.

Each subclass also derives from the builtin exception the code raised before it existed
(``ValueError``, ``FileNotFoundError``, ``OSError``), so ``except ValueError`` and
``pytest.raises(FileNotFoundError)`` keep working. This module imports nothing but the standard
library: the torch-free deployment runner uses it too.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Callable, Sequence, TextIO

__all__ = [
    "UserError",
    "FileError",
    "MissingFileError",
    "UnreadableFileError",
    "MotionFileError",
    "UnknownFormatError",
    "CheckpointError",
    "FlagValueError",
    "IncompatiblePolicyError",
    "require_file",
    "brief",
    "check_range",
    "check_choice",
    "debug_requested",
    "run_main",
    "EXIT_USER_ERROR",
    "DEBUG_FLAG",
    "DEBUG_ENV",
]

EXIT_USER_ERROR = 2  # argparse's status for a usage error: both mean "the command was wrong"
DEBUG_FLAG = "--debug"
DEBUG_ENV = "RGMT_DEBUG"


def _rebuild(cls, state: dict):
    """Unpickle a UserError without calling its (subclass-specific) ``__init__``."""
    err = cls.__new__(cls)
    err.__dict__.update(state)
    Exception.__init__(err, str(err))
    return err


class UserError(Exception):
    """A problem the user can fix: ``what`` is wrong, ``where`` (a file, a flag) and what to do
    (``hint``). ``str()`` is ``"<what>, <where>, <hint>"`` with empty parts left out, one line.

    ``hint=None`` takes the class's :attr:`default_hint`; ``hint=""`` gives none.
    """

    default_hint = ""

    def __init__(self, what: str, where: str | Path = "", hint: str | None = None):
        self.what = str(what)
        self.where = str(where) if where not in (None, "") else ""
        self.hint = self.default_hint if hint is None else str(hint)
        super().__init__(self.message)

    @property
    def message(self) -> str:
        """The one-line message: the non-empty parts, comma separated, whitespace collapsed."""
        return " ".join(", ".join(p for p in (self.what, self.where, self.hint) if p).split())

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):  # subclasses take other positional arguments; rebuild from the parts
        return _rebuild, (type(self), dict(self.__dict__))


class FileError(UserError):
    """A problem with one file (``path``): ``FileError(path, problem, hint)``. Its ``where`` is the path."""

    def __init__(self, path: str | Path, problem: str, hint: str | None = None):
        self.path, self.problem = str(path), str(problem)
        super().__init__(self.problem, self.path, hint)


class MissingFileError(FileError, FileNotFoundError):
    """A file (or folder) the user named does not exist."""

    default_hint = "check the path"

    def __init__(self, path: str | Path, problem: str = "no such file", hint: str | None = None):
        super().__init__(path, problem, hint)
        self.filename = self.path


class UnreadableFileError(FileError, OSError):
    """The path exists but cannot be read as a file: a folder, no permission."""

    def __init__(self, path: str | Path, problem: str, hint: str | None = None):
        super().__init__(path, problem, hint)
        self.filename = self.path


class MotionFileError(FileError, ValueError):
    """A motion file (or motion-set / reference / library file) that cannot be read as one: the
    problem names the line, field or frame. :class:`rgmt.motion.MotionFormatError` is this class."""

    default_hint = "fix or leave out the file (the formats rgmt reads: docs/guides/motions.md)"


class UnknownFormatError(MotionFileError):
    """A motion file whose format rgmt does not know (by extension or content)."""

    default_hint = "convert it to a format rgmt reads, or add a reader (rgmt.motion.formats.register_reader)"


class CheckpointError(FileError, ValueError):
    """A file given as a policy or checkpoint that is not one (not a torch file, not rgmt's, corrupt)."""

    default_hint = "give a checkpoint rgmt wrote (runs/NAME/checkpoints/*.pt, a release's policy.pt)"


class FlagValueError(UserError, ValueError):
    """A flag or config value out of its range, or not one of its choices. ``where`` is the flag."""


class IncompatiblePolicyError(UserError, ValueError):
    """A policy that does not fit the motions or the simulator (joint count, frame rate, bodies)."""


# ------------------------------------------------------------------------------------ checks
def brief(err: BaseException, limit: int = 160) -> str:
    """``"Type: first line of the message"``, at most ``limit`` characters: how a library's own
    error (torch.load's can run to 20 lines) is quoted inside a one-line UserError."""
    lines = str(err).strip().splitlines()
    text = f"{type(err).__name__}: {lines[0].strip()}" if lines else type(err).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def require_file(path: str | Path, what: str = "file", hint: str | None = None) -> Path:
    """``path`` as a Path if it is a readable file; else :class:`MissingFileError` or
    :class:`UnreadableFileError` naming it. Cheap: recipes call it on every file argument before
    loading motions or building envs, so a typo costs seconds, not the time to load a corpus."""
    p = Path(path)
    if not p.exists():
        raise MissingFileError(p, f"{what} does not exist", hint)
    if p.is_dir():
        raise UnreadableFileError(p, f"{what} is a folder, not a file", hint or "give a file inside it")
    try:
        with p.open("rb"):
            pass
    except OSError as err:
        raise UnreadableFileError(p, f"{what} cannot be read ({err.strerror or type(err).__name__})",
                                  hint or "check its permissions") from None
    return p


def check_range(flag: str, value, *, low=None, high=None, low_open: bool = False, high_open: bool = False,
                hint: str = "") -> None:
    """Raise :class:`FlagValueError` unless ``low <= value <= high`` (``<`` where ``*_open``) and,
    for a float, finite. The message says what was given and what is allowed, e.g.
    ``--run.num_envs is 0, on the command line, give a value >= 1``."""
    bad = (low is not None and (value <= low if low_open else value < low)) or \
          (high is not None and (value >= high if high_open else value > high)) or \
          (isinstance(value, float) and not math.isfinite(value))
    if not bad:
        return
    def bound(op: str, x) -> str:
        return f"{op} {x:g}" if isinstance(x, float) else f"{op} {x}"

    parts = ([bound(">" if low_open else ">=", low)] if low is not None else []) + \
            ([bound("<" if high_open else "<=", high)] if high is not None else [])
    allowed = "give a value " + " and ".join(parts)
    raise FlagValueError(f"{flag} is {value!r}", "on the command line", allowed + (f" ({hint})" if hint else ""))


def check_choice(flag: str, value, choices: Sequence) -> None:
    """Raise :class:`FlagValueError` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise FlagValueError(f"{flag} is {value!r}", "on the command line", "give one of: " + ", ".join(map(str, choices)))


# ------------------------------------------------------------------------------------ the guard
_debug_depth = 0  # > 0 while run_main runs a main given --debug (which it takes out of argv)


def debug_requested(argv: Sequence[str] | None = None) -> bool:
    """Whether to show tracebacks: ``--debug`` among the options of ``argv`` (before a ``--``),
    ``RGMT_DEBUG`` set to a true value, or inside a :func:`run_main` given ``--debug``. Code that
    reports a UserError itself and goes on (``python -m rgmt.motion`` skips a bad file) asks this
    to print the traceback as well."""
    if _debug_depth > 0 or os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no", "off"):
        return True
    args = list(argv or ())
    return DEBUG_FLAG in (args[: args.index("--")] if "--" in args else args)


def _strip_debug(argv: Sequence[str]) -> list[str]:
    args = list(argv)
    cut = args.index("--") if "--" in args else len(args)
    return [a for a in args[:cut] if a != DEBUG_FLAG] + args[cut:]


def run_main(main: Callable[[list[str]], object], argv: Sequence[str] | None = None, stream: TextIO | None = None) -> int:
    """Run an entry point's ``main(argv)`` and return its exit status (its int, else 0).

    A :class:`UserError` becomes one line ``error: <what>, <where>, <what to do>`` on ``stream``
    (stderr) and status 2. ``--debug`` is taken out of ``argv`` (so parsers need not know it)
    and, like ``RGMT_DEBUG=1``, lets the error propagate with its traceback. Every other
    exception (a bug) propagates untouched, and so does ``SystemExit`` (argparse's usage errors
    and ``--help``). Use it as ``sys.exit(run_main(main))`` in a ``__main__`` block.
    """
    global _debug_depth
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = debug_requested(argv)
    _debug_depth += debug
    try:
        status = main(_strip_debug(argv))
    except UserError as err:
        if debug:
            raise
        print(f"error: {err.message}", file=sys.stderr if stream is None else stream, flush=True)
        return EXIT_USER_ERROR
    finally:
        _debug_depth -= debug
    return status if isinstance(status, int) and not isinstance(status, bool) else 0
