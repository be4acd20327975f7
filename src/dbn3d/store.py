"""The feature store: descriptors of every view of a dataset, on disk, resumable, streamable.

Layout of a store folder::

    meta.json          feature parameters, dbn3d version, state ("extracting" / "complete"), and
                       the SHA-256 of the descriptor rows (the store's fingerprint reads it)
    parts/<view>.npz   one finished view: descriptors (n, D) and its counts, written atomically
    descriptors.npy    all rows, float32 or float16 (memory-mappable: training reads it lazily)
    views.csv          per view: name, category, instance, video, frame, kind, points, keypoints,
                       nan_rows, offset, count (rows offset:offset+count of descriptors.npy)
    failures.csv       files that could not be read, with the reason
    .lock              present while a run owns the store

A killed run leaves only complete parts (each is renamed into place when done); running again
skips them (each part records its source files' sizes and mtimes: a view whose files changed is
described again, and a store refuses another dataset root), and consolidation rebuilds ``descriptors.npy`` and ``views.csv`` in the dataset's
view order, so the store is identical to an uninterrupted run's.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._atomic import FolderLock, atomic_path, atomic_write_bytes, atomic_write_text
from ._parallel import run_tasks
from .datasets.washington import RELEASE_PREFERENCE, View, load_view, scan
from .description import (
    DEFAULT_NORMAL_RADIUS,
    DEFAULT_SUPPORT_RADIUS,
    FeatureParams,
    describe,
    renamed_params,
)
from .errors import Dbn3dError, Dbn3dWarning, PipelineFormatError, StoreError, StoreLockedError
from .features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS

__all__ = ["extract", "FeatureStore", "StoreError", "StoreLockedError", "STORE_VERSION"]

STORE_VERSION = 1
STORE_DTYPES = ("float32", "float16")  # what a store's descriptor rows may be
VIEW_FIELDS = ["name", "category", "instance", "video", "frame", "kind", "points", "keypoints", "nan_rows",
               "offset", "count"]


def _part_name(view: View) -> str:
    return f"{view.name}.npz"


class _RepeatedNotes:
    """The warnings of an extraction, grouped by kind (the note less its leading count): the
    first ``SHOWN`` views of each kind are named one a line, the rest summed up once at the end
    (a real dataset gives hundreds of views a few stray background pixels each)."""

    SHOWN = 3

    def __init__(self):
        self._kinds: dict[str, list[tuple[float, str]]] = {}

    def shown(self, view: View, note: str) -> bool:
        """Record ``note`` of ``view``; whether it is to be printed now."""
        import re

        number = re.match(r"\s*(\d+(\.\d+)?)\s*", note)  # "33 stray points ...": 33 and the rest
        kind = note[number.end():] if number else note
        seen = self._kinds.setdefault(kind, [])
        seen.append((float(number[1]) if number else 0.0, view.name))
        return len(seen) <= self.SHOWN

    def summaries(self) -> list[str]:
        """One line per kind with more views than were shown: their count and the worst of them
        (the largest leading number: the most stray points)."""
        lines = []
        for kind, seen in self._kinds.items():
            if len(seen) > self.SHOWN:
                rest = seen[self.SHOWN:]
                worst = sorted(rest, key=lambda s: -s[0])[:3]
                named = ", ".join(f"{name} ({n:g})" if n else name for n, name in worst)
                lines.append(f"{len(rest)} more views: {kind}; the most: {named}")
        return lines


def _source_signature(view: View) -> str:
    """What a part was computed from: each source file's role, name, size and mtime (ns)."""
    sig = {}
    for role, path in sorted(view.paths.items()):
        try:
            st = os.stat(path)
            sig[role] = [Path(path).name, st.st_size, st.st_mtime_ns]
        except OSError:
            sig[role] = [Path(path).name, None, None]
    return json.dumps(sig, sort_keys=True)


def _part_is_current(path: Path, view: View) -> bool:
    """A finished part whose source files are those of ``view`` as they are now."""
    try:
        with np.load(path) as part:
            return "source" in part.files and str(part["source"]) == _source_signature(view)
    except (OSError, ValueError, KeyError):
        return False  # unreadable: computed again


def _view_file(view: View) -> Path:
    """The file that holds a view's points (its PCD, else its depth image), to name it in messages."""
    paths = view.paths
    return Path(paths.get("pcd") or paths.get("depth") or next(iter(paths.values())))


def _named(view: View, message: str) -> str:
    """``message`` about ``view`` with its file in front, unless the message names one of its files."""
    return message if any(str(f) in message for f in view.paths.values()) else f"{_view_file(view)}: {message}"


def _describe_view(view: View, params: dict, dtype: str):
    """Worker: (view, its descriptors as the bytes of its part file or None, the reason when None,
    dbn3d's warnings about it). The warnings travel back as text (a Dask worker's would otherwise
    be printed in its own process, or lost) and the driver issues them naming the view's file."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", Dbn3dWarning)
        try:
            import numba

            numba.set_num_threads(1)
            d = describe(load_view(view), **params)
        except (Dbn3dError, ValueError, OSError) as exc:
            d, error = None, str(exc).splitlines()[0]
    for w in caught:  # anything else (a library's own warning) shows as it would have
        if not issubclass(w.category, Dbn3dWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    notes = [str(w.message).splitlines()[0] for w in caught if issubclass(w.category, Dbn3dWarning)]
    if d is None:
        return view, None, error, notes
    data = d.descriptors.astype(dtype)
    buf = io.BytesIO()
    extra = {} if d.global_descriptor is None else {"global": np.asarray(d.global_descriptor, np.float32)}
    np.savez(buf, descriptors=data, counts=np.array([d.n_points, d.n_keypoints, d.n_nan], np.int64),
             source=np.array(_source_signature(view)), **extra)
    return view, buf.getvalue(), None, notes


def extract(root, store, *, descriptor="cshot", keypoints="sift", support_radius=DEFAULT_SUPPORT_RADIUS, normal_radius=DEFAULT_NORMAL_RADIUS,
            keypoint_params=None, aggregate="local", voxel_leaf=None, global_descriptor="colour-shape", every=1,
            kinds=RELEASE_PREFERENCE, workers=1, scheduler=None, dtype="float32", strict=False, progress=True,
            limit=None) -> FeatureStore:
    """Compute the descriptors of every view under ``root`` into the store folder ``store``.

    Parameters are the feature parameters of :class:`~dbn3d.pipeline.Recognizer`, plus:
    every (frame subsampling), kinds (release preference), workers (local processes; > 1 starts a
    Dask ``LocalCluster``), scheduler (address of a running Dask scheduler, e.g.
    ``tcp://host:8786``), dtype (of the stored rows: ``"float32"`` or ``"float16"``, half the
    size, about 3 significant digits), strict (stop at the first unreadable file).
    ``global_descriptor`` (a name of :data:`dbn3d.features.GLOBAL_DESCRIPTORS`, or None) is
    stored once per view, float32, beside the local descriptors (``global.npy``).

    Returns
    -------
    FeatureStore
    """
    store = Path(store)
    if dtype not in STORE_DTYPES:
        raise ValueError(f"dtype must be one of {', '.join(STORE_DTYPES)}, got {dtype!r}")
    params = FeatureParams(descriptor=descriptor, keypoints=keypoints, support_radius=support_radius,
                           normal_radius=normal_radius, keypoint_params=keypoint_params, aggregate=aggregate,
                           voxel_leaf=voxel_leaf, global_descriptor=global_descriptor).as_dict()
    meta = {"format": "dbn3d-feature-store", "version": STORE_VERSION, "features": params,
            "dtype": dtype, "root": str(Path(root).resolve()), "every": int(every),
            "kinds": list(kinds)}
    views = scan(root, every=every, kinds=tuple(kinds))
    if limit:
        views = views[: int(limit)]
    if not views:
        raise PipelineFormatError(f"{root}: no Washington views found")
    try:
        return _extract(root, store, views, params, meta, dtype, workers, scheduler, strict, progress)
    except OSError as exc:  # a full or read-only disk: name the store (writes do not name their file)
        if exc.filename or exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror, str(store)) from None


def _extract(root, store, views, params, meta, dtype, workers, scheduler, strict, progress):
    store.mkdir(parents=True, exist_ok=True)
    with FolderLock(store, error=StoreLockedError, doing="another extraction is writing this store"):
        meta_path = store / "meta.json"
        if meta_path.exists():
            old = json.loads(meta_path.read_text())
            old_core = {k: old.get(k) for k in ("format", "version", "features", "dtype", "every", "kinds")}
            try:  # a store written before the keypoint defaults were recorded describes the same features
                old_core["features"] = FeatureParams.from_dict(old_core["features"]).as_dict()
            except (TypeError, ValueError, AttributeError):
                pass
            new_core = {k: json.loads(json.dumps(meta))[k] for k in old_core}
            if old_core != new_core:
                raise PipelineFormatError(f"{store}: holds features with other parameters; use another folder")
            if old.get("root") != meta["root"]:
                raise PipelineFormatError(f"{store}: holds the features of {old.get('root')}, not of "
                                          f"{meta['root']}; use another folder")
        atomic_write_text(meta_path, json.dumps({**meta, "state": "extracting"}, indent=1) + "\n")
        parts = store / "parts"
        parts.mkdir(exist_ok=True)
        # a view is done when its part exists and was computed from its files as they are now;
        # a view whose files changed (size or mtime) is described again
        todo = [v for v in views if not _part_is_current(parts / _part_name(v), v)]
        failures = []
        start = time.perf_counter()
        from tqdm.auto import tqdm

        bar = tqdm(total=len(views), initial=len(views) - len(todo), unit="view", desc="extracting",
                   disable=not progress, smoothing=0.05)
        repeated = _RepeatedNotes()
        for view, data, error, notes in _run(todo, params, dtype, workers, scheduler):
            for note in notes:
                if repeated.shown(view, note):
                    warnings.warn(_named(view, note), Dbn3dWarning, stacklevel=3)
            if data is None:
                failures.append((view, error))
                if strict:
                    bar.close()
                    raise PipelineFormatError(f"view {view.name}: {_named(view, error)}")
            else:
                atomic_write_bytes(parts / _part_name(view), data)
            bar.update(1)
        bar.close()
        for summary in repeated.summaries():
            warnings.warn(f"{store}: {summary}", Dbn3dWarning, stacklevel=3)
        elapsed = time.perf_counter() - start
        result = _consolidate(store, views, failures, meta, dtype)
        result.extraction_seconds = elapsed
        result.n_extracted = len(todo)
        return result


def _run(todo, params, dtype, workers, scheduler):
    """Yield (view, part bytes, error, warnings) for every view: in process, on a local Dask cluster,
    or remote."""
    yield from run_tasks(_describe_view, [(view, params, dtype) for view in todo], workers=workers,
                         scheduler=scheduler)


def _consolidate(store: Path, views: list[View], failures, meta, dtype) -> FeatureStore:
    from .features import LOCAL_DESCRIPTORS

    parts = store / "parts"
    rows, offset = [], 0
    failed = {v.name: reason for v, reason in failures}
    blocks, globals_ = [], []
    name = meta["features"]["descriptor"]
    width = LOCAL_DESCRIPTORS[name].length
    for view in views:
        path = parts / _part_name(view)
        if not path.exists():
            continue
        with np.load(path) as part:
            d, counts = part["descriptors"], part["counts"]
            g = part["global"] if "global" in part.files else None
        if len(d) and (d.ndim != 2 or d.shape[1] != width):  # never written into the store's rows
            raise PipelineFormatError(f"{path}: descriptors of {d.shape[-1]} values, not the {width} of {name}: "
                                      "not a part of this store; remove it and extract again")
        blocks.append((d.reshape(len(d), width), view, counts))
        globals_.append(g)
        offset += len(d)
    # written with plain writes, never through a memory map: a full disk is then an OSError
    # (ENOSPC) with the temporary file removed, not a SIGBUS
    with atomic_path(store / "descriptors.npy") as tmp, open(tmp, "wb") as fh:
        header = {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False,
                  "shape": (offset, width)}
        np.lib.format.write_array_header_1_0(fh, header)
        pos = 0
        digest = hashlib.sha256()  # of the rows as written: the store's contents, whatever its mtime
        for d, view, counts in blocks:
            row_bytes = np.ascontiguousarray(d, dtype=dtype).tobytes()
            fh.write(row_bytes)
            digest.update(row_bytes)
            rows.append([view.name, view.category, view.instance, view.video, view.frame, view.kind,
                         int(counts[0]), int(counts[1]), int(counts[2]), pos, len(d)])
            pos += len(d)
    checks = {"descriptors_sha256": digest.hexdigest()}
    if meta["features"].get("global_descriptor"):
        if any(g is None for g in globals_):
            raise PipelineFormatError(f"{store}: a part has no global descriptor; remove parts/ and extract again")
        from .features import GLOBAL_DESCRIPTORS

        width_g = GLOBAL_DESCRIPTORS[meta["features"]["global_descriptor"]].length
        table = np.stack(globals_).astype(np.float32) if globals_ else np.empty((0, width_g), np.float32)
        buf_g = io.BytesIO()
        np.save(buf_g, table)
        atomic_write_bytes(store / "global.npy", buf_g.getvalue())
        checks["global_sha256"] = hashlib.sha256(table.tobytes()).hexdigest()
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(VIEW_FIELDS)
    writer.writerows(rows)
    atomic_write_text(store / "views.csv", buf.getvalue())
    checks["views_sha256"] = hashlib.sha256(buf.getvalue().encode()).hexdigest()
    fbuf = io.StringIO()
    fw = csv.writer(fbuf, lineterminator="\n")
    fw.writerow(["view", "files", "reason"])
    for view, reason in failures:
        fw.writerow([view.name, " ".join(str(p) for p in view.paths.values()), reason])
    atomic_write_text(store / "failures.csv", fbuf.getvalue())
    final = {**meta, "state": "complete", "n_views": len(rows), "n_rows": pos, "n_failed": len(failed), **checks}
    final["meta_sha256"] = _meta_digest(final)
    atomic_write_text(store / "meta.json", json.dumps(final, indent=1) + "\n")
    return FeatureStore(store)


def _meta_digest(meta: dict) -> str:
    """SHA-256 of a store's meta.json contents but its own digest: its settings, counts and the
    digests of its rows, views and whole-view descriptors."""
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _check_digest(path: Path, what: str, digest: str, recorded: str) -> None:
    if digest != recorded:
        raise PipelineFormatError(f"{path}: its {what} are not the ones the extraction recorded in meta.json "
                                  "(SHA-256 differs: the file was edited, replaced or damaged); extract the "
                                  "dataset again")


@dataclass
class ViewRecord:
    name: str
    category: str
    instance: str
    video: int
    frame: int
    kind: str
    points: int
    keypoints: int
    nan_rows: int
    offset: int
    count: int


def _check_features(features, path) -> None:
    if not isinstance(features, dict):
        raise PipelineFormatError(f"{path}: 'features' is missing or not an object")
    if not isinstance(features.get("descriptor"), str) or features["descriptor"] not in LOCAL_DESCRIPTORS:
        raise PipelineFormatError(f"{path}: features.descriptor {features.get('descriptor')!r} is not one of "
                                  f"{', '.join(LOCAL_DESCRIPTORS)}")
    for key in ("support_radius", "normal_radius"):
        v = features.get(key)
        if not (isinstance(v, int | float) and not isinstance(v, bool) and 0 < v < float("inf")):
            raise PipelineFormatError(f"{path}: features.{key} {v!r} is not a radius")
    for key in ("keypoints", "aggregate"):
        if not isinstance(features.get(key), str):
            raise PipelineFormatError(f"{path}: features.{key} is missing")
    g = features.get("global_descriptor")
    if g is not None and (not isinstance(g, str) or g not in GLOBAL_DESCRIPTORS):
        raise PipelineFormatError(f"{path}: features.global_descriptor {g!r} is unknown")


def _read_views(path, n_rows) -> list:
    """views.csv, every field checked: the rows it names must lie inside descriptors.npy."""
    views = []
    try:
        with open(path, newline="") as fh:
            for line, r in enumerate(csv.DictReader(fh), start=2):
                try:
                    v = ViewRecord(r["name"], r["category"], r["instance"], int(r["video"]), int(r["frame"]),
                                   r["kind"], int(r["points"]), int(r["keypoints"]), int(r["nan_rows"]),
                                   int(r["offset"]), int(r["count"]))
                except (KeyError, TypeError, ValueError) as exc:
                    raise PipelineFormatError(f"{path}: line {line} is not a view record ({exc})") from None
                if not (isinstance(v.name, str) and v.name and isinstance(v.category, str) and v.category):
                    raise PipelineFormatError(f"{path}: line {line} has no view name or category")
                if v.offset < 0 or v.count < 0 or v.offset + v.count > n_rows:
                    raise PipelineFormatError(f"{path}: line {line} names rows {v.offset}..{v.offset + v.count} of "
                                              f"{n_rows} in descriptors.npy")
                views.append(v)
    except UnicodeDecodeError as exc:
        raise PipelineFormatError(f"{path}: not text ({exc})") from None
    return views


class FeatureStore:
    """A read-only view of a complete feature store (descriptors memory-mapped)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        meta_path = self.folder / "meta.json"
        if not meta_path.exists():
            raise PipelineFormatError(f"{self.folder}: not a dbn3d feature store (meta.json is missing)")
        try:
            self.meta = json.loads(meta_path.read_text())
        except (ValueError, UnicodeDecodeError) as exc:
            raise PipelineFormatError(f"{meta_path}: not readable JSON ({exc})") from None
        except RecursionError:
            raise PipelineFormatError(f"{meta_path}: not readable JSON (nested too deeply)") from None
        if not isinstance(self.meta, dict) or self.meta.get("format") != "dbn3d-feature-store":
            raise PipelineFormatError(f"{meta_path}: not a dbn3d feature store")
        if self.meta.get("version") != STORE_VERSION:
            raise PipelineFormatError(f"{meta_path}: feature store version {self.meta.get('version')!r}, "
                                      f"this dbn3d reads {STORE_VERSION}")
        if self.meta.get("state") != "complete":
            raise PipelineFormatError(f"{self.folder}: the extraction did not finish; run dbn3d extract again")
        for part in ("descriptors.npy", "views.csv"):
            if not (self.folder / part).exists():
                raise PipelineFormatError(f"{self.folder}: {part} is missing")
        try:
            self.descriptors = np.load(self.folder / "descriptors.npy", mmap_mode="r")
        except Exception as exc:  # numpy parses the header with ast: a corrupt one raises anything
            raise PipelineFormatError(f"{self.folder / 'descriptors.npy'}: not a readable array ({exc})") from None
        self.features = self.meta.get("features")
        _check_features(self.features, meta_path)
        self.features = renamed_params(self.features)  # a store written before a setting was renamed
        length = LOCAL_DESCRIPTORS[self.features["descriptor"]].length
        if self.descriptors.ndim != 2 or self.descriptors.shape[1] != length:
            raise PipelineFormatError(f"{self.folder / 'descriptors.npy'}: shape {self.descriptors.shape}, expected "
                                      f"(rows, {length}) for {self.features['descriptor']}")
        self.views = _read_views(self.folder / "views.csv", len(self.descriptors))
        self.global_descriptors = None  # (n_views, G) float32, or None (a store without them)
        if self.features.get("global_descriptor"):
            path = self.folder / "global.npy"
            if not path.exists():
                raise PipelineFormatError(f"{self.folder}: global.npy is missing")
            try:
                self.global_descriptors = np.load(path)
            except Exception as exc:  # as descriptors.npy
                raise PipelineFormatError(f"{path}: not a readable array ({exc})") from None
            if self.global_descriptors.ndim != 2 or len(self.global_descriptors) != len(self.views) or \
                    self.global_descriptors.shape[1] != GLOBAL_DESCRIPTORS[self.features["global_descriptor"]].length:
                raise PipelineFormatError(f"{path}: {self.global_descriptors.shape} rows for {len(self.views)} views")
        self.extraction_seconds = None
        self.n_extracted = None
        self._verified = False

    def verify(self) -> None:
        """Check that ``meta.json`` (settings, counts), ``views.csv`` (labels, row offsets),
        ``descriptors.npy`` and ``global.npy`` still hold what the extraction wrote: their SHA-256
        against the ones ``meta.json`` recorded (a store written before dbn3d recorded them is not
        checked). Reads the file once (about 0.2 s for 150 MB here); later calls return at once.

        Raises
        ------
        PipelineFormatError
            The rows were edited, replaced or damaged since the extraction.
        """
        if self._verified:
            return
        recorded = self.meta.get("meta_sha256")  # self.meta is meta.json as read (features are renamed apart)
        if recorded is not None:
            _check_digest(self.folder / "meta.json", "settings and counts", _meta_digest(self.meta), recorded)
        recorded = self.meta.get("views_sha256")
        if recorded is not None:
            digest = hashlib.sha256((self.folder / "views.csv").read_bytes()).hexdigest()
            _check_digest(self.folder / "views.csv", "views (labels, offsets, counts)", digest, recorded)
        recorded = self.meta.get("descriptors_sha256")
        if recorded:
            digest = hashlib.sha256()
            with open(self.folder / "descriptors.npy", "rb") as fh:
                fh.seek(self.descriptors.offset)  # the rows, after the .npy header
                while chunk := fh.read(1 << 24):
                    digest.update(chunk)
            _check_digest(self.folder / "descriptors.npy", "descriptor rows", digest.hexdigest(), recorded)
        recorded = self.meta.get("global_sha256")
        if recorded and self.global_descriptors is not None:
            digest = hashlib.sha256(np.ascontiguousarray(self.global_descriptors).tobytes()).hexdigest()
            _check_digest(self.folder / "global.npy", "whole-view descriptors", digest, recorded)
        self._verified = True

    def __len__(self):
        return len(self.views)

    def fingerprint(self) -> str:
        """A SHA-256 hex digest of the store's contents: its ``meta.json`` (which records the SHA-256
        of the descriptor rows, computed as they were written), ``views.csv`` and whole-view
        descriptors, byte for byte. The same views extracted again give the same fingerprint. For a
        store written before dbn3d recorded that digest, the size and modification time of
        ``descriptors.npy`` stand in for it (a copy that did not keep them then gets another
        fingerprint: a cache misses, it is never wrong). Calls :meth:`verify` first."""
        self.verify()  # the recorded digest stands for the rows only while they are those rows
        h = hashlib.sha256()
        for name in ("meta.json", "views.csv"):
            h.update((self.folder / name).read_bytes())
        if self.global_descriptors is not None:
            h.update(np.ascontiguousarray(self.global_descriptors).tobytes())
        if not self.meta.get("descriptors_sha256"):
            st = (self.folder / "descriptors.npy").stat()
            h.update(f"{st.st_size} {st.st_mtime_ns}".encode())
        return h.hexdigest()

    def view_descriptors(self, index: int) -> np.ndarray:
        v = self.views[index]
        return np.asarray(self.descriptors[v.offset:v.offset + v.count], dtype=np.float32)

    def per_view(self, indices) -> list[np.ndarray]:
        return [self.view_descriptors(i) for i in indices]

    def globals(self, indices) -> np.ndarray | None:
        """The whole-view descriptors of these views, (len(indices), G), or None."""
        if self.global_descriptors is None:
            return None
        return self.global_descriptors[np.asarray(indices, dtype=np.int64)]

    def labels(self, task: str) -> np.ndarray:
        if task not in ("instance", "category"):
            raise ValueError(f"task must be 'instance' or 'category', got {task!r}")
        return np.array([getattr(v, task) for v in self.views])

    def failures(self) -> list[dict]:
        path = self.folder / "failures.csv"
        if not path.exists():
            return []
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))
