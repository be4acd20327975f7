"""What every command of the ``dbn3d`` command line shares: argument types, output folders, the
naming of an input in its errors and warnings."""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import Dbn3dError, Dbn3dWarning

EXIT_USAGE = 2


def _positive_float(text: str) -> float:
    """A finite number > 0 (radii, leaves, scales in metres)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text}")
        return value
    return parse


_count = _at_least(1)  # views, workers, layer sizes, budgets


_non_negative = _at_least(0)  # pre-training epochs, scenes


def add_threads_option(p) -> None:
    """``--threads N`` of a command that computes in this process (``main`` applies it:
    :func:`dbn3d.set_threads`)."""
    p.add_argument("--threads", type=_count, default=None, metavar="N",
                   help="threads of this process's kernels and of torch (default: one a core). Beside other busy "
                        "processes give fewer than the cores: a thread that waits for a core stalls the others "
                        "(docs/benchmarks.md, beside another job)")


# folders that _output_folder created in this run, the deepest last: main() removes those still empty when the
# command fails, so that a failed train / evaluate / scene leaves nothing behind
_CREATED_FOLDERS: list[Path] = []


def _output_folder(path) -> Path:
    """Create an output folder now and prove it writable, so that a long job (training, an
    evaluation) never fails at its very end on a read-only or missing place."""
    import os

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise Dbn3dError(f"{p}: exists and is not a folder")
    new = [q for q in (p, *p.parents) if not q.exists()][::-1]
    p.mkdir(parents=True, exist_ok=True)
    _CREATED_FOLDERS.extend(new)
    probe = p / f".dbn3d-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
    finally:
        probe.unlink(missing_ok=True)
    return p


def _remove_empty_created_folders() -> None:
    """Remove the output folders this run created and left empty (a command that failed)."""
    for folder in reversed(_CREATED_FOLDERS):
        try:
            folder.rmdir()  # only an empty folder: anything written stays
        except OSError:
            pass
    _CREATED_FOLDERS.clear()


def _is_feature_store(path: Path) -> bool:
    """Whether ``path`` looks like a feature store folder (written by ``dbn3d extract``)."""
    return (path / "meta.json").exists() and (path / "views.csv").exists()


def _is_unfinished_store(path: Path) -> bool:
    """Whether ``path`` is a feature store whose first extraction has not finished (no views.csv yet)."""
    meta = path / "meta.json"
    return meta.is_file() and '"dbn3d-feature-store"' in meta.read_text(errors="replace")


def _fraction(*, zero: bool, auto: bool):
    """An argparse type: a number in [0, 1) (``zero``) or (0, 1), or also "auto" (``auto``)."""
    what = ("'auto' or " if auto else "") + f"a number in {'[' if zero else '('}0, 1)"

    def parse(text: str):
        if auto and text == "auto":
            return "auto"
        try:
            value = float(text)
        except ValueError:
            value = -1.0
        if not (0 <= value < 1 if zero else 0 < value < 1):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value

    return parse


_threshold = _fraction(zero=True, auto=True)  # --unknown-threshold


_floor = _fraction(zero=False, auto=False)  # --proba-floor


def _cascade(text: str) -> float | str | None:
    """An argparse type for ``--cascade``: a number in [0, 1], "off" (None) or "model" (the model's own)."""
    if text in ("off", "model"):
        return None if text == "off" else text
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be 'model', 'off' or a number in [0, 1], got {text!r}")
    return value


_smoothing = _fraction(zero=True, auto=False)  # --global-smoothing


_SMOOTHING_HELP = ("mixes {whose} whole-view posterior with the uniform one at weight S before the product, so a "
                   "confidently wrong whole view cannot veto the keypoints (default: the Recognizer's "
                   "global_smoothing; 0: the plain product)")


def _given(**settings) -> dict:
    """The settings given on the command line (None: left to the Recognizer's default)."""
    return {k: v for k, v in settings.items() if v is not None}


def _check_part_flag(store, kind: str, part) -> None:
    """``--local-part`` / ``--global-part PART`` names a part of the store's keypoint / whole-view
    descriptor: refused as the flag's error, before any work (the Recognizer's own check speaks
    of its parameter)."""
    if part in (None, "auto", "whole"):
        return
    from ..features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS

    name = store.features["descriptor"] if kind == "local" else store.features.get("global_descriptor")
    table = LOCAL_DESCRIPTORS if kind == "local" else GLOBAL_DESCRIPTORS
    parts = list(table[name].part_columns()) if name in table else []
    if part not in parts:
        what = f"its parts are {', '.join(parts)}" if parts else "it has no parts: use whole or auto"
        raise ValueError(f"{store.folder}: --{kind}-part {part}: the store's "
                         f"{'keypoint' if kind == 'local' else 'whole-view'} descriptor is {name}; {what}")


def _part_names(kind: str) -> list[str]:
    """Every part of a registered keypoint (``"local"``) or whole-view descriptor."""
    from ..features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS

    table = LOCAL_DESCRIPTORS if kind == "local" else GLOBAL_DESCRIPTORS
    return list(dict.fromkeys(p for d in table.values() for p in d.part_columns()))


def _named(path, message: str) -> str:
    """``message`` about one input, with the input's path in front unless it already names it."""
    return message if str(path) in message else f"{path}: {message}"


@contextmanager
def _warnings_named(path, notes: list):
    """dbn3d's warnings about one input, printed as ``dbn3d: warning: FILE: message`` (not Python's
    ``module.py:181: Dbn3dWarning`` and a source line, which name neither the input nor the fix) and
    kept in ``notes`` for the JSON output; any other warning shows as it would have."""
    import warnings

    caught = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", Dbn3dWarning)
            yield
    finally:  # replayed once the recording has stopped: a warning shown inside it would be recorded again
        for w in caught:
            if not issubclass(w.category, Dbn3dWarning):
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
                continue
            msg = _named(path, str(w.message))
            notes.append(msg)
            print(f"dbn3d: warning: {msg}", file=sys.stderr)


def _trust_flag(p) -> None:
    """``--trust-unverified`` of the commands that load a model (Recognizer.load's trust_unverified)."""
    p.add_argument("--trust-unverified", action="store_true",
                   help="load a model whose recognizer.json carries no checksums (with a warning); only for models "
                        "from a source you trust")


def _finite_numbers(text: str, n: int) -> list[float] | None:
    """``n`` finite numbers separated by commas or spaces, or None."""
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        return None
    return values if len(values) == n and all(np.isfinite(values)) else None


def _direction(text: str):
    values = _finite_numbers(text, 3)
    if values is None or not any(values):
        raise argparse.ArgumentTypeError(f"expected a direction x,y,z, got {text!r}")
    return values
