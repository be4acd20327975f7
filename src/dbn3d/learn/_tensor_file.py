"""The checksummed tensor container of dbn3d's torch models: safetensors weights plus JSON
metadata, under one SHA-256 that covers both, with the format's name and version checked on load."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..errors import ModelFormatError


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def tensor_digest(tensors: dict, meta: dict | None = None) -> str:
    """SHA-256 of named arrays (names, dtypes, shapes, bytes) and of ``meta`` (its keys sorted;
    ``None`` for files of the first DBN format, whose checksum covered the tensors only), so
    that neither can be edited unnoticed."""
    h = hashlib.sha256()
    if meta is not None:
        h.update(json.dumps(meta, sort_keys=True).encode())
    for key in sorted(tensors):
        arr = np.ascontiguousarray(tensors[key])
        h.update(key.encode())
        h.update(arr.dtype.str.encode())
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def save_tensors(path, tensors: dict, meta: dict, *, fmt: str, version: str) -> None:
    """Write named float arrays and string metadata to one ``.safetensors`` file, atomically,
    under ``format`` / ``format_version`` and a ``sha256`` (:func:`tensor_digest`) of both: the
    file format of any torch model of dbn3d (no pickle)."""
    from safetensors.numpy import save

    from .._atomic import atomic_write_bytes

    meta = {"format": fmt, "format_version": version, **meta}
    meta["sha256"] = tensor_digest(tensors, meta)
    # serialised in memory, written by Python: a full disk is an OSError naming the file (safetensors'
    # own writer raises its SafetensorError, without the path)
    atomic_write_bytes(path, save(tensors, metadata=meta))


def load_tensors(path, *, fmt: str, readable: tuple[str, ...], what: str,
                 tensors_only_checksum: tuple[str, ...] = ()) -> tuple[dict, dict]:
    """Read a file of :func:`save_tensors`: (metadata, tensors), after checking its format, its
    version (one of ``readable``) and its checksum. ``tensors_only_checksum``: versions whose
    checksum covered the tensors only. Never executes code from the file.

    Raises
    ------
    ModelFormatError
        If the file is missing, not a safetensors file, of another format or version, or does not
        match its checksum.
    """
    from safetensors import safe_open

    from .._files import not_a_regular_file

    path = Path(path)
    what = not_a_regular_file(path)
    if what:
        raise ModelFormatError(f"{path}: is {what}, not a file")
    try:
        with safe_open(os.fspath(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
            tensors = {key: fh.get_tensor(key) for key in fh.keys()}
    except FileNotFoundError:
        raise ModelFormatError(f"{path}: no such model file") from None
    except Exception as exc:  # safetensors raises its own error types for bad headers
        raise ModelFormatError(f"{path}: not a readable model file ({exc})") from None
    if meta.get("format") != fmt:
        raise ModelFormatError(f"{path}: not a {what} (format {meta.get('format')!r})")
    version = meta.get("format_version")
    if version not in readable:
        raise ModelFormatError(f"{path}: model format version {version!r}, this dbn3d reads {', '.join(readable)}")
    covered = None if version in tensors_only_checksum else {k: v for k, v in meta.items() if k != "sha256"}
    if meta.get("sha256") != tensor_digest(tensors, covered):
        raise ModelFormatError(f"{path}: the weights or metadata do not match their checksum "
                               "(file modified or corrupt)")
    return meta, tensors
