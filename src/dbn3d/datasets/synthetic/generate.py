"""``dbn3d generate``: a synthetic Washington-style RGB-D object dataset.

For every (category, instance, video, frame): the instance's mesh turned by the turntable,
ray cast (trimesh + Embree) from the video's Kinect pose over the object's image region,
passed through the sensor model, and written as the cropped release (``_crop.png``,
``_depthcrop.png`` in mm, ``_maskcrop.png``, ``_loc.txt``) and the PCD release (``x y z rgb imX
imY``, ascii, the dataset's y-forward / z-up axes) under ``<root>/<category>/<category>_<instance>/``.
Every file is written atomically; a view is complete once its PCD (written last) exists, so a
killed run resumes where it stopped. Same seed and parameters give byte-identical files.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import zlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ..._atomic import atomic_write_bytes, atomic_write_text
from ...errors import GeneratorError
from ...io.rgbd import depth_to_cloud
from .camera import HEIGHT, WIDTH, turntable_camera
from .families import GENERATED_CATEGORIES, make_shape
from .sensor import STYLES, measure_depth, randomize_sensor, shade
from .shapes import CATEGORIES, randomize_instance

__all__ = ["generate", "GeneratorError", "VIDEOS", "GENERATOR_VERSION"]

GENERATOR_VERSION = 1
MAX_INSTANCES = 1000
MAX_FRAMES = 3600
MIN_DISTANCE, MAX_DISTANCE = 0.5, 3.0  # metres: a Kinect v1's depth range
MIN_ELEVATION, MAX_ELEVATION = 0.0, 85.0  # degrees above the turntable: level with it up to nearly overhead
VIDEOS = (1, 2, 4)
TABLE_ALBEDO = np.array([0.55, 0.5, 0.45])


def _seed(*parts) -> np.random.Generator:
    return np.random.default_rng([int(p) if not isinstance(p, str) else zlib.crc32(p.encode()) for p in parts])


# -------------------------------------------------------------------------- render
def render_view(shape, intersector, category_index, instance, video, frame, n_frames, seed, style, distance=None,
                elevation=None):
    """Render one view; returns (rgb crop, depth crop mm, mask crop, (col, row) 1-based).

    ``distance``: None, the style's turntable distance (one an instance); (low, high) metres, one
    drawn for each video of an instance from that range. ``elevation``: None, the Washington
    video's elevation; (low, high) degrees, one drawn for each video of an instance from its own
    third of that range (video 1 the lowest, 4 the highest)."""
    model = STYLES[style]
    rng = _seed(seed, category_index, instance, video, frame, style)
    randomized = model.randomize
    if randomized:  # one sensor a view, from its own stream
        model = randomize_sensor(_seed(seed, "sensor", category_index, instance, video, frame), model)
    height = shape.mesh.bounds[1, 2]
    if distance is None:
        distance = _seed(seed, "distance", category_index, instance).uniform(*((0.68, 0.92) if randomized else (0.72, 0.82)))
    else:
        distance = _seed(seed, "distance", category_index, instance, video).uniform(*distance)
    if elevation is not None:
        k = VIDEOS.index(video)
        u = (k + _seed(seed, "elevation", category_index, instance, video).uniform()) / len(VIDEOS)
        elevation = elevation[0] + (elevation[1] - elevation[0]) * u
    camera = turntable_camera(video, rng, distance, 0.5 * height, elevation)
    angle = 2 * np.pi * (frame - 1) / n_frames + rng.normal(0, np.deg2rad(1.5))
    offset = np.array([*rng.normal(0, 0.008, 2), 0.0])
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])  # object -> world (turntable)
    corners = np.array(np.meshgrid(*shape.mesh.bounds.T)).reshape(3, -1).T @ rot.T + offset
    px = camera.project(corners)
    u0, v0 = np.floor(px.min(axis=0)).astype(int) - 4
    u1, v1 = np.ceil(px.max(axis=0)).astype(int) + 4
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, WIDTH - 1), min(v1, HEIGHT - 1)
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    h, w = uu.shape
    dirs = camera.rays(uu.ravel().astype(float), vv.ravel().astype(float))
    # rays into the object frame: the mesh and its BVH never move
    origin_obj = (camera.centre - offset) @ rot
    dirs_obj = dirs @ rot
    locations, index_ray, index_tri = intersector.intersects_location(
        np.tile(origin_obj, (len(dirs), 1)), dirs_obj, multiple_hits=False)
    hit = np.zeros(h * w, bool)
    hit[index_ray] = True
    depth_true = np.full(h * w, np.nan)
    depth_true[index_ray] = (locations - origin_obj) @ (camera.rotation[2] @ rot)
    normals = shape.mesh.face_normals[index_tri]
    facing = np.einsum("ij,ij->i", normals, dirs_obj[index_ray])
    normals[facing > 0] *= -1
    cos_inc = np.abs(facing)
    # the table (world z = 0) behind the object
    table = ~hit & (dirs[:, 2] < 0)
    t_table = -camera.centre[2] / np.where(table, dirs[:, 2], -1.0)
    table_pts = camera.centre + dirs * t_table[:, None]
    table &= np.hypot(table_pts[:, 0], table_pts[:, 1]) < 0.45
    depth_true[table] = camera.depth(table_pts[table])
    # sensor: depth
    mask = hit.reshape(h, w)
    edge = np.zeros_like(mask)
    edge[1:, :] |= mask[1:, :] & ~mask[:-1, :]
    edge[:-1, :] |= mask[:-1, :] & ~mask[1:, :]
    edge[:, 1:] |= mask[:, 1:] & ~mask[:, :-1]
    edge[:, :-1] |= mask[:, :-1] & ~mask[:, 1:]
    cos_all = np.ones(h * w)
    cos_all[index_ray] = cos_inc
    cos_all[table] = np.abs(dirs[table, 2])
    valid = hit | table
    albedo = shape.albedo(locations, shape.part[index_tri])
    luminance = np.full(h * w, 0.5)
    luminance[index_ray] = albedo @ np.array([0.299, 0.587, 0.114])
    if model.flying_pixels > 0:  # mixed pixels at the silhouette: depth between the object's and what is behind
        fly = np.flatnonzero(edge.ravel() & (rng.random(h * w) < model.flying_pixels))
        depth_true[fly] += rng.uniform(0.0, 1.0, len(fly)) * rng.uniform(0.02, 0.15, len(fly))
    depth_mm = np.zeros(h * w, np.uint16)
    depth_mm[valid] = measure_depth(depth_true[valid], cos_all[valid], edge.ravel()[valid], model, rng,
                                    luminance[valid])
    # sensor: colour, under a light that varies a little per video
    light_rng = _seed(seed, "light", video, style) if not randomized else \
        _seed(seed, "light", category_index, instance, video, frame)
    light = np.array([0.3, -0.6, 0.75]) + light_rng.normal(0, 0.08 if not randomized else 0.45, 3)
    if randomized:
        light[2] = abs(light[2]) + 0.1  # from above the turntable
    light /= np.linalg.norm(light)
    background = 40 if model.background is None else round(255 * model.background)
    rgb = np.full((h * w, 3), background, np.uint8)
    view = dirs_obj[index_ray] if model.specular > 0 else None
    rgb[index_ray] = shade(albedo, normals, light @ rot, model, rng, view)
    texture = 1 + 0.05 * np.sin(table_pts[table, 0] * 150) * np.sin(table_pts[table, 1] * 130)
    table_albedo = TABLE_ALBEDO if model.table_albedo is None else np.asarray(model.table_albedo)
    rgb[table] = shade(table_albedo * texture[:, None], np.tile([0.0, 0.0, 1.0], (table.sum(), 1)), light, model, rng)
    rgb, depth_mm = rgb.reshape(h, w, 3), depth_mm.reshape(h, w)
    if not mask.any():
        raise GeneratorError(f"view {category_index}/{instance}/{video}/{frame}: the object is outside the image")
    rgb = _photograph(rgb, model)
    if model.mask_grow_px and model.mask_keep > 0:  # real masks keep a few turntable pixels around the object
        from scipy.ndimage import binary_dilation

        ring = binary_dilation(mask, iterations=model.mask_grow_px) & ~mask & table.reshape(h, w)
        mask = mask | (ring & (rng.random(ring.shape) < model.mask_keep))
    rows, cols = np.nonzero(mask)
    r0, r1 = max(rows.min() - 3, 0), min(rows.max() + 3, h - 1)
    c0, c1 = max(cols.min() - 3, 0), min(cols.max() + 3, w - 1)
    crop = np.s_[r0:r1 + 1, c0:c1 + 1]
    return rgb[crop], depth_mm[crop], mask[crop], (u0 + c0 + 1, v0 + r0 + 1)


def _photograph(rgb: np.ndarray, model) -> np.ndarray:
    """The colour camera's blur and its registration error against depth (randomized style)."""
    if model.blur_px > 0:
        from scipy.ndimage import gaussian_filter

        rgb = np.clip(np.round(gaussian_filter(rgb.astype(np.float32), (model.blur_px, model.blur_px, 0))),
                      0, 255).astype(np.uint8)
    if any(model.shift_px):
        rgb = np.roll(rgb, model.shift_px, axis=(0, 1))
    return rgb


# --------------------------------------------------------------------------- files
def _png(array, mode=None) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array, mode=mode).save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def washington_pcd_bytes(cloud) -> bytes:
    """The PCD release's format: ``x y z rgb imX imY`` float32 ascii, no VERSION line,
    rgb a uint32 0x00RRGGBB reinterpreted as float32."""
    n = len(cloud)
    rgb = cloud.rgb.astype(np.uint32)
    packed = ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)
    header = ("# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb imX imY\nSIZE 4 4 4 4 4 4\n"
              "TYPE F F F F F F\nCOUNT 1 1 1 1 1 1\n"
              f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n")
    cols = [np.char.mod("%.9g", cloud.xyz[:, i].astype(np.float64)) for i in range(3)]
    cols.append(np.char.mod("%.9g", packed.astype(np.float64)))
    cols += [cloud.pixels[:, i].astype(str) for i in range(2)]
    lines = cols[0].astype(object)
    for col in cols[1:]:
        lines = lines + " " + col.astype(object)
    return (header + "\n".join(lines.tolist()) + ("\n" if n else "")).encode("ascii")


def _view_paths(root: Path, category: str, instance: int, video: int, frame: int) -> dict[str, Path]:
    folder = root / category / f"{category}_{instance}"
    stem = f"{category}_{instance}_{video}_{frame}"
    return {"rgb": folder / f"{stem}_crop.png", "depth": folder / f"{stem}_depthcrop.png",
            "mask": folder / f"{stem}_maskcrop.png", "loc": folder / f"{stem}_loc.txt", "pcd": folder / f"{stem}.pcd"}


def instance_shape(seed: int, category: str, instance: int, style: str):
    """The mesh and albedo of one instance of a dataset (the object views and the scenes of one
    seed and style show the same objects)."""
    ci = GENERATED_CATEGORIES.index(category)
    colour_stream = "colour-shifted" if style == "shifted" else "colour"
    shape = make_shape(category, _seed(seed, "shape", ci, instance), _seed(seed, colour_stream, ci, instance))
    if STYLES[style].randomize:
        shape = randomize_instance(shape, _seed(seed, "instance-randomization", ci, instance))
    return shape


def _checked_range(flag: str, value, lo: float, hi: float, unit: str, within: str):
    """``value`` as a ``(low, high)`` pair of floats within ``lo``..``hi`` (None stays None)."""
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise GeneratorError(f"{flag} must be two numbers of {unit}, LOW HIGH; got {value!r}") from None
    if not lo <= low <= high <= hi:
        raise GeneratorError(f"{flag} must be LOW <= HIGH within {lo:g}-{hi:g} {within}, got {low:g} {high:g}")
    return (low, high)


def _render_task(args) -> int:
    """Worker: every missing view of one (category, instance, video). Returns views written."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    root, category, instance, video, n_frames, seed, style, distance, elevation = args
    paths = [(_view_paths(root, category, instance, video, f), f) for f in range(1, n_frames + 1)]
    todo = [(p, f) for p, f in paths if not p["pcd"].exists()]
    if not todo:
        return 0
    ci = GENERATED_CATEGORIES.index(category)
    shape = instance_shape(seed, category, instance, style)
    intersector = RayMeshIntersector(shape.mesh)
    for p, frame in todo:
        rgb, depth, mask, (col, row) = render_view(shape, intersector, ci, instance, video, frame, n_frames, seed, style,
                                                   distance, elevation)
        atomic_write_bytes(p["rgb"], _png(rgb))
        atomic_write_bytes(p["depth"], _png(depth.astype(np.uint16)))  # 16-bit greyscale
        atomic_write_bytes(p["mask"], _png(mask))
        atomic_write_text(p["loc"], f"{col},{row}")
        cloud = depth_to_cloud(depth, rgb, mask, offset=(col - 1, row - 1))
        atomic_write_bytes(p["pcd"], washington_pcd_bytes(cloud))  # last: marks the view done
    return len(todo)


# ---------------------------------------------------------------------- orchestration
def _recorded(meta: Path):
    """The parameters a generated folder's ``meta`` JSON records, or None when it cannot be read."""
    try:
        return json.loads(meta.read_text())
    except (OSError, ValueError):
        return None


def _check_args(categories, instances, frames, seed, style, workers):
    unknown = [c for c in categories if c not in GENERATED_CATEGORIES]
    if unknown:
        raise GeneratorError(f"unknown categor{'y' if len(unknown) == 1 else 'ies'} {', '.join(unknown)}; "
                             f"choose from {', '.join(GENERATED_CATEGORIES)}")
    if not categories:
        raise GeneratorError("at least one category is needed")
    twice = sorted({c for c in categories if list(categories).count(c) > 1})
    if twice:
        raise GeneratorError(f"categor{'y' if len(twice) == 1 else 'ies'} {', '.join(twice)} given more than once")
    for name, value in (("instances", instances), ("frames", frames), ("workers", workers)):
        if int(value) < 1:
            raise GeneratorError(f"--{name} must be at least 1, got {value}")
    for name, value, limit in (("instances", instances, MAX_INSTANCES), ("frames", frames, MAX_FRAMES)):
        if int(value) > limit:  # refused before anything is planned or written
            raise GeneratorError(f"--{name} {value} is more than the generator makes (at most {limit}; the "
                                 "Washington dataset has up to 14 instances and about 250 frames a video)")
    if style not in STYLES:
        raise GeneratorError(f"--style must be one of {', '.join(STYLES)}, got {style!r}")
    if int(seed) < 0:
        raise GeneratorError(f"--seed must be >= 0, got {seed}")


def generate(out, *, categories=CATEGORIES, instances: int = 3, frames: int = 24, seed: int = 0,
             style: str = "washington", workers: int | None = None, overwrite: bool = False,
             progress: bool = True, overview: bool = True, distance=None, elevation=None) -> dict:
    """Generate (or complete) a synthetic dataset in ``out``; returns its ``dataset.json`` record.

    ``distance``: None, the turntable at the style's distance from the camera (one an instance);
    ``(low, high)`` metres, a distance drawn from that range for each video of an instance (objects
    as far as the tables of RGB-D Scenes stand, for example). ``elevation``: None, the Washington
    videos' 30, 45 and 60 degrees; ``(low, high)`` degrees above the turntable, each video of an
    instance from its own third of the range, video 1 the lowest (a robot's camera looks at a table's
    farther objects from lower than the turntable's 30 degrees, for example).

    Raises
    ------
    GeneratorError
        For bad arguments, an unwritable folder, or a folder holding another dataset (or other
        files) unless ``overwrite``.
    """
    categories = list(categories)
    workers = workers or min(2, os.cpu_count() or 1)
    _check_args(categories, instances, frames, seed, style, workers)
    distance = _checked_range("--distance", distance, MIN_DISTANCE, MAX_DISTANCE, "metres", "m (a Kinect's range)")
    elevation = _checked_range("--elevation", elevation, MIN_ELEVATION, MAX_ELEVATION, "degrees",
                               "degrees above the turntable")
    root = Path(out)
    record = {"generator": "dbn3d.datasets.synthetic", "generator_version": GENERATOR_VERSION,
              "seed": int(seed), "style": style, "categories": categories, "instances": int(instances),
              "frames": int(frames), "videos": list(VIDEOS), "camera": {"width": WIDTH, "height": HEIGHT,
              "focal": 570.3, "center": [320, 240], "elevation_deg": list(elevation) if elevation else {"1": 30, "2": 45, "4": 60},
              "distance_m": list(distance) if distance else [0.72, 0.82]}, "sensor": STYLES[style].as_dict()}
    record = json.loads(json.dumps(record))  # as it reads back from dataset.json
    meta = root / "dataset.json"
    try:
        if root.exists() and not root.is_dir():
            raise GeneratorError(f"{root}: exists and is not a folder")
        if meta.exists():
            if _recorded(meta) != record:
                if not overwrite:
                    raise GeneratorError(f"{root}: holds another dataset (different parameters in dataset.json);"
                                         " use --overwrite to replace it, or another folder")
                for child in root.iterdir():
                    if child.is_dir() and child.name in GENERATED_CATEGORIES:
                        shutil.rmtree(child)
                    elif child.name in ("dataset.json", "overview.png"):
                        child.unlink()
        elif root.exists() and any(root.iterdir()):
            raise GeneratorError(f"{root}: the folder is not empty and holds no dbn3d dataset; use an empty folder")
        root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(meta, json.dumps(record, indent=1, sort_keys=True) + "\n")
    except PermissionError as exc:
        raise GeneratorError(f"{root}: cannot write there ({exc.strerror})") from None
    tasks = [(root, c, i, v, int(frames), int(seed), style, distance, elevation)
             for c in categories for i in range(1, int(instances) + 1) for v in VIDEOS]
    total = len(tasks) * int(frames)
    done_before = sum(1 for t in tasks for f in range(1, t[4] + 1) if _view_paths(root, t[1], t[2], t[3], f)["pcd"].exists())
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, initial=done_before, unit="view", desc="generating", smoothing=0.1)
    if workers == 1:
        results = map(_render_task, tasks)
    else:
        import multiprocessing as mp

        pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"))
        results = pool.map(_render_task, tasks)
    try:
        for n in results:
            if bar is not None:
                bar.update(n)
    finally:
        if workers != 1:
            pool.shutdown()
        if bar is not None:
            bar.close()
    if overview:
        write_overview(root, record)
    return record


def write_overview(root: Path, record: dict) -> Path:
    """``overview.png``: one view (video 2, frame 1) of every instance, in a grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    cats, n_inst = record["categories"], record["instances"]
    fig, axes = plt.subplots(len(cats), n_inst, figsize=(1.8 * n_inst, 1.6 * len(cats)), squeeze=False)
    for r, cat in enumerate(cats):
        for i in range(n_inst):
            ax = axes[r][i]
            ax.axis("off")
            p = _view_paths(root, cat, i + 1, 2, 1)["rgb"]
            if p.exists():
                ax.imshow(np.asarray(Image.open(p)))
            ax.set_title(f"{cat}_{i + 1}", fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    out = root / "overview.png"
    atomic_write_bytes(out, buf.getvalue())
    return out
