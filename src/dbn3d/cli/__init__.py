"""The ``dbn3d`` command line: a thin shell over the library.

Every command parses its arguments and calls public functions; errors a user can cause
(bad files, bad arguments) print one line ``dbn3d: error: ...`` and exit with code 2. Each
module of this package owns a group of commands and adds their parsers (``add_commands``).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .. import __version__
from ..errors import Dbn3dError, Dbn3dWarning
from ._common import _CREATED_FOLDERS, EXIT_USAGE, _remove_empty_created_folders

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dbn3d",
        description="3D object recognition from RGB-D point clouds (SIFT + SHOT/CSHOT + DBN).",
    )
    parser.add_argument("--version", action="version", version=f"dbn3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    from . import data, learning, recognition, scenes

    for group in (data, learning, recognition, scenes):
        group.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    import warnings

    if (sys.argv[1:] if argv is None else list(argv)) == ["--version"]:
        print(f"dbn3d {__version__}")  # before the parser, whose choices import the registries (about 1 s)
        return 0
    parser = build_parser()
    args = parser.parse_args(argv)
    _CREATED_FOLDERS.clear()
    if getattr(args, "threads", None) is not None:
        from .. import set_threads

        set_threads(args.threads)
    finished = False
    # degenerate inputs (a flat patch, identical points) make numpy warn about 0/0 on the way to a
    # handled NaN; the command line reports results and errors, not numpy's arithmetic
    try:
        with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"numpy(\.|$)")
            warnings.showwarning = _one_line_warning(warnings.showwarning)
            code = int(args.func(args) or 0)
        finished = True
        return code
    except (Dbn3dError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"dbn3d: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a missing file, a full disk, a read-only output, a parent that is a file, ...
        where = exc.filename or ""
        what = exc.strerror or (str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        print(f"dbn3d: error: {where}{': ' if where else ''}{what}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("dbn3d: interrupted", file=sys.stderr)
        return 130
    finally:
        if not finished:
            _remove_empty_created_folders()


def _one_line_warning(show):
    """``warnings.showwarning`` for the command line: a dbn3d warning (which names its input) as one
    ``dbn3d: warning: ...`` line, written around any progress bar; any other through ``show``."""

    def showwarning(message, category, filename, lineno, file=None, line=None):
        if not issubclass(category, Dbn3dWarning):
            return show(message, category, filename, lineno, file, line)
        from tqdm.auto import tqdm

        tqdm.write(f"dbn3d: warning: {str(message).splitlines()[0]}", file=sys.stderr)

    return showwarning
