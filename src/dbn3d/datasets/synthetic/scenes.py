"""Generated tabletop scenes in the RGB-D Scenes v1 layout (``dbn3d generate --scenes N``).

Each scene puts 2-6 generated objects of the 10 categories (the same instances as the object
dataset of the same seed) at random places and headings near the centre of a 1.6 x 1.0 m table,
with a floor below and a wall behind; a
camera walks an arc around it as the RGB-D Scenes videos do (table centre 0.8-1.5 m away, 25-50
degrees of elevation), so nearer objects partly hide farther ones. Every frame is ray cast over
the whole 640x480 image and passed through the same Kinect sensor model as the object views
(:mod:`.sensor`), and written as ``<scene>_<f>.png`` (RGB8) and ``<scene>_<f>_depth.png``
(uint16 mm); the ground-truth boxes (the visible pixels of each object of at least
``MIN_VISIBLE`` pixels, 1-based inclusive) go to ``<scene>.mat`` as the dataset stores them, so
:func:`dbn3d.datasets.scenes.scan_scenes` and ``dbn3d evaluate-scenes`` read both alike::

    <out>/table/table_<k>.mat
    <out>/table/table_<k>/table_<k>_<f>.png, table_<k>_<f>_depth.png

Files are written atomically, a scene's ``.mat`` last (a killed run redoes that scene); the same
seed and parameters give byte-identical files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..._atomic import atomic_write_bytes, atomic_write_text
from ..scenes import SceneBox, write_scene_labels
from .camera import HEIGHT, WIDTH, Camera
from .generate import (
    TABLE_ALBEDO,
    GeneratorError,
    _check_args,
    _png,
    _recorded,
    _seed,
    instance_shape,
)
from .sensor import STYLES, measure_depth, randomize_sensor, shade
from .shapes import CATEGORIES

__all__ = ["generate_scenes", "check_scene_args", "render_scene_frame", "MIN_VISIBLE", "SCENES_VERSION"]

SCENES_VERSION = 1
MIN_VISIBLE = 150  # pixels: smaller glimpses are not labelled
TABLE_SIZE = (1.6, 1.0)  # metres, x by y, top at z = 0 (an office or kitchen table)
FLOOR_Z = -0.75
FLOOR_ALBEDO = np.array([0.35, 0.33, 0.3])
WALL_ALBEDO = np.array([0.8, 0.78, 0.7])
WALL_GAP = 0.3  # metres between the table's back edge and the wall
MAX_RANGE = 4.0  # the Kinect v1 reads nothing farther


def _place(shapes, rng, tries=200):
    """Non-overlapping (x, y, heading) for each shape on the table (footprint circles)."""
    placed = []
    half = np.array([0.35, 0.25])  # a cluster around the table's centre: near objects hide far ones
    for shape in shapes:
        r = float(np.max(np.abs(shape.mesh.bounds[:, :2])))
        for _ in range(tries):
            xy = rng.uniform(-half, half)
            if all(np.hypot(*(xy - q[:2])) > r + q[3] + 0.01 for q in placed):
                placed.append((xy[0], xy[1], rng.uniform(0, 2 * np.pi), r))
                break
        else:
            placed.append(None)
    return placed


def _scene_camera(rng, base_azimuth, frame, n_frames):
    """The camera of frame ``frame``: an arc around the table, looking at its centre."""
    azimuth = base_azimuth + np.deg2rad(60.0) * ((frame - 1) / max(n_frames - 1, 1) - 0.5)
    elevation = np.deg2rad(rng.uniform(25.0, 50.0))
    distance = rng.uniform(0.8, 1.5)
    target = np.array([rng.normal(0, 0.05), rng.normal(0, 0.05), 0.0])
    direction = np.array([np.sin(azimuth) * np.cos(elevation), -np.cos(azimuth) * np.cos(elevation),
                          np.sin(elevation)])
    return Camera.looking_at(target + distance * direction, target)


def render_scene_frame(objects, camera, style, rng, light):
    """Ray cast one frame.

    Parameters
    ----------
    objects : list of (Shape, intersector, rotation (3, 3), offset (3,), category, instance)
        Each shape's pose: world = rotation @ object + offset.

    Returns
    -------
    rgb (H, W, 3) uint8, depth (H, W) uint16 mm, ids (H, W) int: the object index of each pixel
    (-1 table, -2 floor, -3 nothing, -4 the wall).
    """
    model = STYLES[style]
    if model.randomize:  # one sensor a frame (the depth and shading parameters)
        model = randomize_sensor(rng, model)
    vv, uu = np.mgrid[0:HEIGHT, 0:WIDTH]
    u, v = uu.ravel().astype(float), vv.ravel().astype(float)
    dirs = camera.rays(u, v)
    n = len(dirs)
    best = np.full(n, np.inf)
    ids = np.full(n, -3, np.int64)
    normal = np.zeros((n, 3))
    albedo = np.zeros((n, 3))
    for k, (shape, intersector, rot, offset, _, _) in enumerate(objects):
        corners = np.array(np.meshgrid(*shape.mesh.bounds.T)).reshape(3, -1).T @ rot.T + offset
        px = camera.project(corners)
        u0, v0 = np.floor(px.min(axis=0)) - 2
        u1, v1 = np.ceil(px.max(axis=0)) + 2
        rays = np.flatnonzero((u >= u0) & (u <= u1) & (v >= v0) & (v <= v1))
        if len(rays) == 0:
            continue
        origin_obj = (camera.centre - offset) @ rot
        dirs_obj = dirs[rays] @ rot
        loc, index_ray, index_tri = intersector.intersects_location(
            np.tile(origin_obj, (len(rays), 1)), dirs_obj, multiple_hits=False)
        if len(loc) == 0:
            continue
        t = np.einsum("ij,ij->i", loc - origin_obj, dirs_obj[index_ray])
        hit = rays[index_ray]
        closer = t < best[hit]
        hit, t, loc, tri = hit[closer], t[closer], loc[closer], index_tri[closer]
        best[hit] = t
        ids[hit] = k
        normal[hit] = shape.mesh.face_normals[tri] @ rot.T
        albedo[hit] = shape.albedo(loc, shape.part[tri])
    down = dirs[:, 2] < 0
    for z, kind in ((0.0, -1), (FLOOR_Z, -2)):
        t = np.where(down, (z - camera.centre[2]) / np.where(down, dirs[:, 2], -1.0), np.inf)
        p = camera.centre + dirs * np.where(np.isfinite(t), t, 0)[:, None]
        ok = down & (t < best)
        if kind == -1:
            ok &= (np.abs(p[:, 0]) <= TABLE_SIZE[0] / 2) & (np.abs(p[:, 1]) <= TABLE_SIZE[1] / 2)
            texture = 1 + 0.05 * np.sin(p[ok, 0] * 150) * np.sin(p[ok, 1] * 130)
            albedo[ok] = TABLE_ALBEDO * texture[:, None]
        else:
            ok &= ids != -1
            albedo[ok] = FLOOR_ALBEDO
        best[ok] = t[ok]
        ids[ok] = kind
        normal[ok] = (0.0, 0.0, 1.0)
    # the wall behind the table (the camera looks at it from the front half-space y < wall)
    wall_y = TABLE_SIZE[1] / 2 + WALL_GAP
    ahead = dirs[:, 1] > 0
    t = np.where(ahead, (wall_y - camera.centre[1]) / np.where(ahead, dirs[:, 1], 1.0), np.inf)
    z_wall = camera.centre[2] + dirs[:, 2] * np.where(np.isfinite(t), t, 0)
    ok = ahead & (t < best) & (z_wall > FLOOR_Z)
    best[ok], ids[ok], normal[ok], albedo[ok] = t[ok], -4, (0.0, -1.0, 0.0), WALL_ALBEDO
    hit = ids != -3
    facing = np.einsum("ij,ij->i", normal, dirs)
    normal[facing > 0] *= -1
    cos_inc = np.abs(facing)
    depth_true = best * (dirs @ camera.rotation[2])
    in_range = hit & (depth_true < MAX_RANGE)
    img_ids = ids.reshape(HEIGHT, WIDTH)
    edge = np.zeros((HEIGHT, WIDTH), bool)  # object pixels beside another surface: the sensor's shadow
    for a, b in ((np.s_[1:, :], np.s_[:-1, :]), (np.s_[:-1, :], np.s_[1:, :]),
                 (np.s_[:, 1:], np.s_[:, :-1]), (np.s_[:, :-1], np.s_[:, 1:])):
        edge[a] |= (img_ids[a] >= 0) & (img_ids[a] != img_ids[b])
    luminance = albedo @ np.array([0.299, 0.587, 0.114])
    depth_mm = np.zeros(n, np.uint16)
    depth_mm[in_range] = measure_depth(depth_true[in_range], cos_inc[in_range], edge.ravel()[in_range], model, rng,
                                       luminance[in_range])
    rgb = np.full((n, 3), 40, np.uint8)
    rgb[hit] = shade(albedo[hit], normal[hit], light, model, rng)
    return rgb.reshape(HEIGHT, WIDTH, 3), depth_mm.reshape(HEIGHT, WIDTH), img_ids


def _scene_objects(seed, instances, categories, rng, style):
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    count = int(rng.integers(2, 7))
    picks = [(str(rng.choice(categories)), int(rng.integers(1, instances + 1))) for _ in range(count)]
    shapes = []
    for category, instance in picks:
        shapes.append(instance_shape(seed, category, instance, style))  # as the object views of the same seed
    objects = []
    for (category, instance), shape, pose in zip(picks, shapes, _place(shapes, rng), strict=False):
        if pose is None:
            continue  # no room left on the table
        x, y, heading, _ = pose
        c, s = np.cos(heading), np.sin(heading)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        objects.append((shape, RayMeshIntersector(shape.mesh), rot, np.array([x, y, 0.0]), category, instance))
    return objects


def check_scene_args(scenes, frames) -> None:
    """Raise :class:`GeneratorError` unless ``scenes`` scenes of ``frames`` frames can be made
    (checked before any work: ``dbn3d generate --scenes`` asks before the object views)."""
    for name, value in (("scenes", scenes), ("scene-frames", frames)):
        if int(value) < 1:
            raise GeneratorError(f"--{name} must be at least 1, got {value}")
    if int(scenes) > 10000 or int(frames) > 1000:
        raise GeneratorError(f"--scenes {scenes} x --scene-frames {frames}: too many (at most 10000 scenes of 1000 "
                             "frames)")


def generate_scenes(out, *, scenes: int = 3, frames: int = 5, instances: int = 3, categories=CATEGORIES,
                    seed: int = 0, style: str = "washington", progress: bool = True) -> dict:
    """Render (or complete) ``scenes`` tabletop scenes of ``frames`` frames each into ``out``.

    Returns the ``scenes.json`` record. Raises :class:`GeneratorError` for bad arguments or a
    folder holding other scenes.
    """
    categories = list(categories)
    _check_args(categories, instances, 1, seed, style, 1)  # what the object generator checks too
    check_scene_args(scenes, frames)
    root = Path(out)
    record = {"generator": "dbn3d.datasets.synthetic.scenes", "version": SCENES_VERSION, "seed": int(seed),
              "style": style, "scenes": int(scenes), "frames": int(frames), "instances": int(instances),
              "categories": categories, "table_m": list(TABLE_SIZE), "distance_m": [0.8, 1.5],
              "elevation_deg": [25, 50], "objects_per_scene": [2, 6], "min_visible_px": MIN_VISIBLE}
    meta = root / "scenes.json"
    if meta.exists():
        if _recorded(meta) != record:
            raise GeneratorError(f"{root}: holds other generated scenes (different parameters in scenes.json); "
                                 "use another folder")
    group = root / "table"
    group.mkdir(parents=True, exist_ok=True)
    atomic_write_text(meta, json.dumps(record, indent=1, sort_keys=True) + "\n")
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=int(scenes) * int(frames), unit="frame", desc="scenes", smoothing=0.1)
    for k in range(1, int(scenes) + 1):
        name = f"table_{k}"
        if (group / f"{name}.mat").exists():
            if bar is not None:
                bar.update(int(frames))
            continue
        rng = _seed(seed, "scene", k, style)
        objects = _scene_objects(seed, int(instances), categories, rng, style)
        base_azimuth = rng.uniform(-np.pi / 3, np.pi / 3)
        light = np.array([0.3, -0.6, 0.75]) + rng.normal(0, 0.08, 3)
        light /= np.linalg.norm(light)
        labels = {}
        for f in range(1, int(frames) + 1):
            camera = _scene_camera(rng, base_azimuth, f, int(frames))
            rgb, depth, ids = render_scene_frame(objects, camera, style, rng, light)
            boxes = []
            for i, (*_, category, instance) in enumerate(objects):
                rows, cols = np.nonzero(ids == i)
                if len(rows) >= MIN_VISIBLE:
                    boxes.append(SceneBox(category, instance, int(rows.min()) + 1, int(rows.max()) + 1,
                                          int(cols.min()) + 1, int(cols.max()) + 1))
            labels[f] = boxes
            atomic_write_bytes(group / name / f"{name}_{f}.png", _png(rgb))
            atomic_write_bytes(group / name / f"{name}_{f}_depth.png", _png(depth))
            if bar is not None:
                bar.update(1)
        write_scene_labels(group / f"{name}.mat", labels, int(frames))  # last: marks the scene done
    if bar is not None:
        bar.close()
    return record
