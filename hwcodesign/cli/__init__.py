"""The ``hwcodesign`` command: a thin layer over the package.

One module per command group (:mod:`.landmarks`, :mod:`.train`, :mod:`.export`,
:mod:`.verify`, :mod:`.cnn`, :mod:`.explore`, :mod:`.data`, :mod:`.dsm`); each command is a
:class:`~hwcodesign.cli.base.Command` with ``add_arguments(parser)`` and ``run(args)``, and
:data:`COMMANDS` is the one table that builds the parser.  Building it imports neither torch nor
optuna (command modules import the library inside ``run``).  Errors a user can cause are
printed as one line (``hwcodesign: error: ...``) with the error's exit code (2; 3 when no face
is found; 130 on Ctrl-C), never a traceback: :func:`exit_code` is the one mapping.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from .. import __version__
from ..errors import HwcodesignError
from . import calibrate, cnn, data, dsm, explore, export, landmarks, train, verify

__all__ = ["COMMANDS", "build_parser", "exit_code", "main"]

#: every command, in the order ``hwcodesign --help`` lists them
COMMANDS = (landmarks.Info, landmarks.Predict, landmarks.Demo, landmarks.Test, train.Train,
            export.Export, verify.Verify, cnn.Macs, cnn.Compress, explore.Explore, data.Data,
            calibrate.Calibrate, dsm.Dsm)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every command (see :data:`COMMANDS`)."""
    parser = argparse.ArgumentParser(
        prog="hwcodesign",
        description="Hardware/software co-design of embedded perception models.")
    parser.add_argument("--version", action="version", version=f"hwcodesign {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        parser_of = sub.add_parser(command.name, help=command.help)
        parser_of.set_defaults(func=command.run)
        command.add_arguments(parser_of)
    return parser


def exit_code(exc: BaseException) -> tuple[int, str]:
    """(exit code, one-line message) for an error that reached the command line."""
    if isinstance(exc, HwcodesignError):
        return exc.exit_code, f"hwcodesign: error: {exc}"
    if isinstance(exc, KeyboardInterrupt):
        return 130, "hwcodesign: interrupted"
    if isinstance(exc, MemoryError):
        return 2, "hwcodesign: error: out of memory (the input or an option asks for more " \
                  "memory than this machine has)"
    raise exc


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); return its exit code."""
    for stream in (sys.stdout, sys.stderr):  # a path of undecodable bytes is shown escaped
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            return args.func(args)
    except (HwcodesignError, KeyboardInterrupt, MemoryError) as exc:
        code, message = exit_code(exc)
        print(message, file=sys.stderr)
        return code


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Our warnings as ``hwcodesign: warning: ...`` lines; others' with their category."""
    ours = category is UserWarning
    text = f"hwcodesign: warning: {message}" if ours else \
        f"hwcodesign: warning: {category.__name__}: {message}"
    print(text, file=sys.stderr if file is None else file)


if __name__ == "__main__":
    sys.exit(main())
