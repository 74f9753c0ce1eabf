"""The ``eetrack`` command: :func:`main`, the console script.

:mod:`eetrack.cli.parser` holds the options and the help text, :mod:`eetrack.cli.commands` what
every command does, :mod:`eetrack.cli.arguments` the argument types. :func:`main` reports
every error on one line with exit status 2 (``--debug``: the traceback) and Ctrl-C with 130.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

from eetrack.cli.arguments import UsageError
from eetrack.cli.parser import build_parser

__all__ = ["build_parser", "main"]


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _error_message(err: BaseException) -> str:
    """What :func:`main` prints for an error: eetrack's own messages name the file and problem."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        files = " -> ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
        return _one_line(f"{files}: {err.strerror}")
    if isinstance(err, OSError) or (isinstance(err, ValueError) and _raised_in_eetrack(err)):
        return _one_line(err)
    return _one_line(f"internal error: {type(err).__name__}: {err} "
                     "(run with --debug for the traceback)")


def _raised_in_eetrack(err: BaseException) -> bool:
    """Whether eetrack raised ``err`` (its messages are for users), not a library under it."""
    tb = err.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and Path(tb.tb_frame.f_code.co_filename).is_relative_to(
        Path(__file__).parents[1])


def _warning_format(prog: str):
    """A :func:`warnings.formatwarning` writing one line ``<prog>: warning: <message>``."""
    def format_warning(message, category, filename, lineno, line=None):
        kind = "" if category is UserWarning else f"{category.__name__}: "
        return f"{prog}: warning: {kind}{_one_line(message)}\n"
    return format_warning


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A :func:`warnings.showwarning` through tqdm, which clears a progress bar's line first.

    The warning would otherwise follow the bar on its line.
    """
    from tqdm import tqdm

    tqdm.write(warnings.formatwarning(message, category, filename, lineno, line),
               file=file or sys.stderr, end="")


def main(argv: list[str] | None = None) -> int:
    """Run the ``eetrack`` command.

    Returns
    -------
    int
        The exit status: 0 (also when the reader of stdout closes it early, ``| head``), 2 for
        any error (one line on stderr naming the file or option and the problem; ``--debug``
        raises it instead) or 130 when interrupted (Ctrl-C).
    """
    try:
        args = build_parser().parse_args(argv)
    except UsageError as err:
        print(f"{err.prog}: error: {_one_line(err)} (see {err.prog} --help)", file=sys.stderr)
        return 2
    prog = " ".join(["eetrack", args.command,
                     *filter(None, [getattr(args, f"{args.command}_command", None)])])
    if not args.debug:  # no lines of FFmpeg's or OpenCV's own around eetrack's one line
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # read at the first video opened
        os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")  # read when cv2 is first imported
    format_warning, warnings.formatwarning = warnings.formatwarning, _warning_format(prog)
    show_warning = warnings.showwarning
    if sys.stderr.isatty():  # where progress bars are drawn over their own line
        warnings.showwarning = _show_warning
    try:
        args.func(args)
    except BrokenPipeError:  # the reader of stdout went away (| head): no more to say
        devnull = os.open(os.devnull, os.O_WRONLY)  # where the flush at exit goes quietly
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 0
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("eetrack: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if args.debug:
            raise
        print(f"{prog}: error: {_error_message(err)}", file=sys.stderr)
        return 2
    finally:
        warnings.formatwarning, warnings.showwarning = format_warning, show_warning
    return 0


if __name__ == "__main__":
    sys.exit(main())
