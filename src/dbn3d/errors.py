"""Exceptions and warnings raised by dbn3d: every class in one place.

Every error a user can cause with a bad file or a bad argument is one of these
(or a plain ``ValueError``), so that callers and the CLI can report it in one line. The modules
that raise them re-export them (``dbn3d.store.StoreError`` is this ``StoreError``).
"""

from __future__ import annotations

import os


class Dbn3dError(Exception):
    """Base class of every dbn3d-specific error."""


class CloudFormatError(Dbn3dError, ValueError):
    """A point-cloud or image file is malformed or cannot be read.

    Parameters
    ----------
    path : str or os.PathLike or None
        The offending file, named in the message.
    problem : str
        What is wrong with it.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class MissingDependencyError(Dbn3dError, ImportError):
    """An optional dependency a feature needs is not installed; the message says what to install
    (``pip install 'dbn3d[ros]'``). An ``ImportError`` too, for callers that catch those."""


class Dbn3dWarning(UserWarning):
    """A recoverable oddity in the input (for example a PCD file without header)."""


class GeneratorError(Dbn3dError, ValueError):
    """Bad generator arguments or an output folder that cannot be used."""


class SceneFormatError(CloudFormatError):
    """A label file (``.mat``) that is not in the RGB-D Scenes layout, or a folder without scenes."""


class SceneError(CloudFormatError):
    """A frame that cannot be read or holds no scene to segment (no support plane, no points).

    The message names the file and the problem.
    """


class TrainingDivergedError(Dbn3dError, ValueError):
    """Training produced non-finite numbers (a learning rate too high for the data or the layer
    sizes); the message names the stage, layer, epoch and rate. Raised instead of returning a
    model whose every prediction would be NaN."""


class ModelTooLargeError(Dbn3dError, ValueError):
    """A network whose weights and training state would not fit in this machine's memory,
    refused before any training."""


class ModelFormatError(Dbn3dError, ValueError):
    """A saved model file is truncated, tampered with, or not a dbn3d model."""


class UnsafeModelError(Dbn3dError, ValueError):
    """A model file that holds types dbn3d does not trust, or cannot be read."""


class StoreError(Dbn3dError):
    """A feature store cannot be built: an unreachable scheduler, an unusable output."""


class OutputLockedError(Dbn3dError):
    """Another dbn3d run is writing this output folder (its ``.lock`` names the process)."""


class StoreLockedError(StoreError, OutputLockedError):
    """Another run is writing this feature store."""


class PipelineFormatError(Dbn3dError, ValueError):
    """A saved Recognizer or feature store is from another version or has missing parts."""
