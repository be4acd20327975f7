"""Parametric, textured object families of the paper's 10 categories (metres, object frame:
base on z = 0, centred on the turntable axis).

Each instance draws its shape parameters and colours from its category's family with its own
random generator, so instances of one category are alike but distinguishable. Colour is a
procedural albedo of the object-frame position (and part), standing in for the printed or
painted texture of the real object (keypads, screens, box prints, apple streaks).
Sizes follow the real Washington views (spans: cell phone ~0.11 m, bowl ~0.19 m, notebook
~0.27 m, calculator ~0.15 m, food bag ~0.24 m). The four further categories of the RGB-D Scenes
tables take their sizes from the products' published dimensions: a baseball cap's crown from adult
head sizes (circumference 0.54-0.61 m: a crown 0.18-0.21 m long, 0.15-0.17 m wide, 0.09-0.12 m
high) and a brim of 0.065-0.08 m; a cereal box from the US cartons (e.g. 0.19 x 0.064 x 0.27 m for
12 oz up to 0.23 x 0.08 x 0.32 m for family sizes), standing; a soda can from the beverage-can
standards (the 12 oz "211 x 413" can: 66 mm across, 122 mm high; 330 ml slim cans 58 x 146 mm; its
neck narrows to a 54 mm lid); a flashlight lying on the table, 0.12-0.24 m long, its body 25-40 mm
across and its head up to 1.8 times as wide (AA to D-cell torches).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from .. import CATEGORIES, SCENE_CATEGORIES


@dataclass
class Shape:
    """A mesh (parts concatenated) and the albedo of its surface."""

    mesh: trimesh.Trimesh
    part: np.ndarray  # (n_faces,) part index of each face
    albedo: callable  # (points (n, 3) object frame, part (n,)) -> (n, 3) in [0, 1]
    params: dict = field(default_factory=dict)


def _combine(parts: list[trimesh.Trimesh]) -> tuple[trimesh.Trimesh, np.ndarray]:
    mesh = trimesh.util.concatenate(parts)
    part = np.concatenate([np.full(len(p.faces), i) for i, p in enumerate(parts)])
    z0 = mesh.bounds[0, 2]
    mesh.apply_translation([0, 0, -z0])
    return mesh, part


def _jitter_color(rng, base, spread=0.08):
    return np.clip(np.asarray(base, float) + rng.normal(0, spread, 3), 0.02, 0.98)


def _pattern(points, freq, phase):
    """A smooth printed-looking pattern in [0, 1] of the object-frame position."""
    return 0.5 + 0.5 * np.sin(points @ freq + phase)


def _fruit(crng, radius, squash, lobes, colours, top_colour=None):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = sphere.vertices.copy()
    phi = np.arctan2(v[:, 1], v[:, 0])
    rho = np.hypot(v[:, 0], v[:, 1])
    r = 1.0 + lobes[0] * np.cos(lobes[1] * phi) * rho
    v *= r[:, None]
    v[:, 2] *= squash
    dimple = 0.22 * np.exp(-(rho**2) / 0.08)
    v[:, 2] -= np.sign(v[:, 2]) * dimple * squash
    sphere.vertices = v * radius
    mesh, part = _combine([sphere])
    main, streak = colours
    freq = crng.normal(0, 60, 3)
    phase = crng.uniform(0, 2 * np.pi)
    height = mesh.bounds[1, 2]

    def albedo(p, _part):
        t = _pattern(p, freq, phase)[:, None] ** 3
        col = main * (1 - 0.5 * t) + streak * 0.5 * t
        if top_colour is not None:
            rho_p = np.hypot(p[:, 0], p[:, 1])
            top = (p[:, 2] > 0.8 * height) & (rho_p < 0.35 * radius)
            col[top] = top_colour
        return col

    return Shape(mesh, part, albedo, {"radius": radius, "squash": squash})


def apple(rng, crng):
    kind = crng.integers(0, 3)
    main = _jitter_color(crng, [(0.75, 0.08, 0.08), (0.45, 0.72, 0.18), (0.88, 0.78, 0.2)][kind])
    streak = _jitter_color(crng, [(0.95, 0.7, 0.2), (0.8, 0.5, 0.15), (0.75, 0.4, 0.1)][kind])
    return _fruit(crng, rng.uniform(0.034, 0.045), rng.uniform(0.82, 0.98), (rng.uniform(0.0, 0.04), 5),
                  (main, streak))


def tomato(rng, crng):
    main = _jitter_color(crng, (0.85, 0.12, 0.06), 0.05)
    return _fruit(crng, rng.uniform(0.028, 0.042), rng.uniform(0.68, 0.82), (rng.uniform(0.03, 0.07), 5),
                  (main, main * 0.8), top_colour=_jitter_color(crng, (0.2, 0.5, 0.12), 0.04))


def _revolve(profile, sections=48):
    return trimesh.creation.revolve(np.asarray(profile), sections=sections)


def bowl(rng, crng):
    radius = rng.uniform(0.075, 0.1)
    depth = rng.uniform(0.045, 0.075)
    thick = 0.004
    t = np.linspace(0, np.pi / 2, 16)
    outer = np.c_[radius * np.sin(t), depth * (1 - np.cos(t))]
    inner = np.c_[(radius - thick) * np.sin(t[::-1]), thick + (depth - thick) * (1 - np.cos(t[::-1]))]
    profile = np.vstack([[0, 0], outer[1:], inner, [0, thick]])
    mesh, part = _combine([_revolve(profile)])
    colour = _jitter_color(crng, crng.choice([(0.9, 0.9, 0.88), (0.2, 0.3, 0.7), (0.8, 0.3, 0.2), (0.3, 0.6, 0.3)]))
    rim = _jitter_color(crng, colour * 0.6)

    def albedo(p, _part):
        rho = np.hypot(p[:, 0], p[:, 1])
        col = np.tile(colour, (len(p), 1))
        col[np.abs(rho - radius) < 0.006] = rim
        return col

    return Shape(mesh, part, albedo, {"radius": radius, "depth": depth})


def coffee_mug(rng, crng):
    radius = rng.uniform(0.035, 0.046)
    height = rng.uniform(0.08, 0.11)
    thick = 0.004
    profile = [[0, 0], [radius, 0], [radius, height], [radius - thick, height], [radius - thick, thick], [0, thick]]
    body = _revolve(profile)
    handle_r = rng.uniform(0.022, 0.03)
    handle = trimesh.creation.torus(major_radius=handle_r, minor_radius=rng.uniform(0.005, 0.008),
                                    major_sections=24, minor_sections=8)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([radius + handle_r * 0.55, 0, height * 0.5])
    mesh, part = _combine([body, handle])
    colour = _jitter_color(crng, crng.choice([(0.95, 0.95, 0.93), (0.1, 0.1, 0.12), (0.7, 0.1, 0.1),
                                            (0.15, 0.3, 0.6), (0.9, 0.75, 0.2)]))
    band = _jitter_color(crng, 1 - colour, 0.1)
    band_z = crng.uniform(0.3, 0.7) * height

    def albedo(p, part_idx):
        col = np.tile(colour, (len(p), 1))
        col[(np.abs(p[:, 2] - band_z) < 0.012) & (part_idx == 0)] = band
        return col

    return Shape(mesh, part, albedo, {"radius": radius, "height": height})


def _box(size):
    box = trimesh.creation.box(extents=size)
    return box.subdivide().subdivide()


def _panel_albedo(size, body, panels):
    """Body colour with coloured rectangles on the top face (x, y ranges as fractions)."""
    half = np.asarray(size) / 2

    def albedo(p, part_idx):
        col = np.tile(body, (len(p), 1))
        top = p[:, 2] > size[2] - 1e-4
        fx = (p[:, 0] + half[0]) / size[0]
        fy = (p[:, 1] + half[1]) / size[1]
        for (x0, x1, y0, y1), colour, grid in panels:
            inside = top & (fx >= x0) & (fx <= x1) & (fy >= y0) & (fy <= y1)
            if grid:  # keys: cells separated by gaps of the body colour (raised keys: parts > 0)
                gx = ((fx - x0) / (x1 - x0) * grid[0]) % 1
                gy = ((fy - y0) / (y1 - y0) * grid[1]) % 1
                inside &= (gx > 0.18) & (gx < 0.82) & (gy > 0.18) & (gy < 0.82)
                inside |= (part_idx > 0) & (fx >= x0) & (fx <= x1) & (fy >= y0) & (fy <= y1)
            col[inside] = colour
        return col

    return albedo


def _keys(size, region, grid, key_height, rng):
    """Raised keys: a grid of small boxes on the top face over ``region`` (fractions x0 x1 y0 y1)."""
    x0, x1, y0, y1 = region
    w, length, h = size
    keys = []
    for i in range(grid[0]):
        for j in range(grid[1]):
            cx = -w / 2 + w * (x0 + (x1 - x0) * (i + 0.5) / grid[0])
            cy = -length / 2 + length * (y0 + (y1 - y0) * (j + 0.5) / grid[1])
            kw = 0.64 * w * (x1 - x0) / grid[0]
            kl = 0.64 * length * (y1 - y0) / grid[1]
            key = trimesh.creation.box(extents=(kw, kl, key_height))
            key.apply_translation([cx, cy, h / 2 + key_height / 2])
            keys.append(key)
    return keys


def calculator(rng, crng):
    size = (rng.uniform(0.075, 0.09), rng.uniform(0.13, 0.16), rng.uniform(0.012, 0.02))
    mesh, part = _combine([_box(size)] + _keys(size, (0.1, 0.9, 0.05, 0.62), (4, 5), rng.uniform(0.002, 0.004), rng))
    body = _jitter_color(crng, crng.choice([(0.12, 0.12, 0.13), (0.25, 0.27, 0.32), (0.6, 0.6, 0.62)]))
    keys = _jitter_color(crng, crng.choice([(0.85, 0.85, 0.85), (0.4, 0.4, 0.45), (0.9, 0.5, 0.2)]))
    screen = _jitter_color(crng, (0.55, 0.6, 0.5), 0.04)
    panels = [((0.1, 0.9, 0.05, 0.62), keys, (4, 5)), ((0.12, 0.88, 0.7, 0.92), screen, None)]
    return Shape(mesh, part, _panel_albedo(size, body, panels), {"size": size})


def cell_phone(rng, crng):
    size = (rng.uniform(0.045, 0.06), rng.uniform(0.095, 0.115), rng.uniform(0.011, 0.018))
    mesh, part = _combine([_box(size)] + _keys(size, (0.15, 0.85, 0.06, 0.45), (3, 4), rng.uniform(0.002, 0.0035), rng))
    body = _jitter_color(crng, crng.choice([(0.1, 0.1, 0.1), (0.7, 0.7, 0.72), (0.2, 0.25, 0.5), (0.6, 0.1, 0.1)]))
    screen = _jitter_color(crng, (0.08, 0.1, 0.12), 0.03)
    keys = _jitter_color(crng, (0.75, 0.75, 0.78), 0.08)
    panels = [((0.1, 0.9, 0.5, 0.92), screen, None), ((0.15, 0.85, 0.06, 0.45), keys, (3, 4))]
    return Shape(mesh, part, _panel_albedo(size, body, panels), {"size": size})


def notebook(rng, crng):
    size = (rng.uniform(0.2, 0.22), rng.uniform(0.255, 0.28), rng.uniform(0.008, 0.02))
    mesh, part = _combine([_box(size)])
    cover = _jitter_color(crng, crng.choice([(0.6, 0.1, 0.15), (0.1, 0.2, 0.5), (0.15, 0.45, 0.2), (0.9, 0.85, 0.2)]))
    label = _jitter_color(crng, (0.92, 0.92, 0.9), 0.03)
    x0, y0 = crng.uniform(0.15, 0.35), crng.uniform(0.5, 0.7)
    panels = [((x0, x0 + 0.4, y0, y0 + 0.15), label, None), ((0.0, 0.06, 0.0, 1.0), cover * 0.5, (1, 24))]
    return Shape(mesh, part, _panel_albedo(size, cover, panels), {"size": size})


def _printed_carton(size, crng, cells=4):
    """A standing carton's print: two colours in blocks over its sides (``cells`` x ``cells``)."""
    base = _jitter_color(crng, crng.uniform(0.1, 0.9, 3), 0.0)
    second = _jitter_color(crng, crng.uniform(0.1, 0.9, 3), 0.0)
    blocks = crng.uniform(0, 1, (cells, cells))

    def albedo(p, _part):
        fz = np.clip(p[:, 2] / size[2], 0, 0.999)
        fx = np.clip((p[:, 0] + p[:, 1]) / (size[0] + size[1]) + 0.5, 0, 0.999)
        c = blocks[(fz * cells).astype(int), (fx * cells).astype(int)]
        return np.where((c > 0.55)[:, None], second, base)

    return albedo


def food_box(rng, crng):
    size = (rng.uniform(0.06, 0.1), rng.uniform(0.035, 0.07), rng.uniform(0.11, 0.2))
    mesh, part = _combine([_box(size)])
    return Shape(mesh, part, _printed_carton(size, crng), {"size": size})


def cereal_box(rng, crng):
    size = (rng.uniform(0.17, 0.23), rng.uniform(0.055, 0.085), rng.uniform(0.24, 0.32))
    mesh, part = _combine([_box(size)])
    return Shape(mesh, part, _printed_carton(size, crng, cells=int(crng.integers(3, 7))), {"size": size})


def soda_can(rng, crng):
    radius = rng.uniform(0.029, 0.034)
    height = rng.uniform(0.115, 0.147)
    neck = rng.uniform(0.01, 0.015)
    lid = 0.027 / 0.033 * radius
    profile = [[0, 0], [radius * 0.85, 0], [radius, 0.006], [radius, height - neck], [lid, height - 0.002],
               [lid, height], [0, height - 0.004]]
    mesh, part = _combine([_revolve(profile)])
    brand = _jitter_color(crng, crng.choice([(0.8, 0.05, 0.08), (0.1, 0.2, 0.6), (0.1, 0.5, 0.2), (0.9, 0.9, 0.9),
                                            (0.95, 0.6, 0.1), (0.1, 0.1, 0.1)]))
    stripe = _jitter_color(crng, crng.choice([(0.95, 0.95, 0.95), (0.85, 0.75, 0.2), (0.6, 0.62, 0.65)]))
    freq, turns, phase = crng.uniform(40, 90), int(crng.integers(1, 4)), crng.uniform(0, 2 * np.pi)
    metal = np.array([0.62, 0.63, 0.66])

    def albedo(p, _part):  # a band winding round the can in the stripe colour, metal neck and foot
        wave = np.sin(freq * p[:, 2] + turns * np.arctan2(p[:, 1], p[:, 0]) + phase)
        col = np.where((wave > 0.5)[:, None], stripe, brand)
        col[(p[:, 2] > height - neck) | (p[:, 2] < 0.006)] = metal
        return col

    return Shape(mesh, part, albedo, {"radius": radius, "height": height})


def flashlight(rng, crng):
    radius = rng.uniform(0.0125, 0.02)
    length = rng.uniform(0.12, 0.24)
    head_r = radius * rng.uniform(1.15, 1.8)
    head_len = rng.uniform(0.03, 0.055)
    body_len = length - head_len
    profile = [[0, 0], [radius * 0.9, 0], [radius, 0.004], [radius, body_len], [head_r, body_len + head_len * 0.6],
               [head_r, length], [0, length]]
    torch_mesh = _revolve(profile, sections=32)
    torch_mesh.apply_translation([0, 0, -length / 2])
    # lying on the table, axis along x
    torch_mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    mesh, part = _combine([torch_mesh])
    body = _jitter_color(crng, crng.choice([(0.08, 0.08, 0.09), (0.6, 0.6, 0.62), (0.7, 0.1, 0.1), (0.15, 0.25, 0.6),
                                           (0.9, 0.75, 0.1)]))
    ring = _jitter_color(crng, crng.choice([(0.08, 0.08, 0.09), (0.75, 0.75, 0.78)]))
    lens = np.array([0.85, 0.87, 0.9])
    x_head = -length / 2 + body_len  # the head's end is at +length / 2 along x

    def albedo(p, _part):
        col = np.tile(body, (len(p), 1))
        col[p[:, 0] > x_head] = ring
        col[p[:, 0] > length / 2 - 1e-3] = lens
        return col

    return Shape(mesh, part, albedo, {"radius": radius, "length": length})


def cap(rng, crng):
    crown_l, crown_w = rng.uniform(0.18, 0.21), rng.uniform(0.15, 0.17)
    crown_h = rng.uniform(0.09, 0.12)
    brim_l, brim_w = rng.uniform(0.065, 0.08), rng.uniform(0.16, 0.19)
    dome = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = dome.vertices.copy()
    v[:, 2] = np.maximum(v[:, 2], 0.0) ** rng.uniform(0.8, 1.0)  # a flat opening on the table, a rounded crown
    dome.vertices = v * np.array([crown_w / 2, crown_l / 2, crown_h])
    button = trimesh.creation.icosphere(subdivisions=1, radius=0.007)
    button.apply_translation([0, 0, crown_h])
    brim = trimesh.creation.cylinder(radius=1.0, height=0.004, sections=32)
    brim.vertices = brim.vertices * np.array([brim_w / 2, brim_l, 1.0])
    # the brim's back half lies under the crown; its front droops a little towards the table
    droop = rng.uniform(0.0, 0.25)
    brim.apply_transform(trimesh.transformations.rotation_matrix(droop, [1, 0, 0]))
    brim.apply_translation([0, crown_l / 2 * 0.8, 0.004 + np.sin(droop) * brim_l])
    mesh, part = _combine([dome, button, brim])
    colour = _jitter_color(crng, crng.choice([(0.1, 0.12, 0.3), (0.75, 0.1, 0.1), (0.08, 0.08, 0.08), (0.9, 0.9, 0.88),
                                             (0.75, 0.68, 0.5), (0.15, 0.4, 0.2)]))
    brim_col = colour if crng.uniform() < 0.6 else _jitter_color(crng, 1 - colour, 0.1)
    logo = _jitter_color(crng, crng.uniform(0.1, 0.95, 3), 0.0)
    logo_w = crng.uniform(0.03, 0.06)

    def albedo(p, part_idx):
        col = np.tile(colour, (len(p), 1))
        col[part_idx == 2] = brim_col
        front = (part_idx == 0) & (p[:, 1] > 0.3 * crown_l / 2) & (np.abs(p[:, 0]) < logo_w) \
            & (p[:, 2] > 0.3 * crown_h) & (p[:, 2] < 0.75 * crown_h)
        col[front] = logo
        return col

    return Shape(mesh, part, albedo, {"crown": (crown_w, crown_l, crown_h), "brim": (brim_w, brim_l)})


def food_bag(rng, crng):
    w, length, h = rng.uniform(0.16, 0.24), rng.uniform(0.1, 0.15), rng.uniform(0.05, 0.09)
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = sphere.vertices
    e = rng.uniform(0.35, 0.55)  # superellipsoid exponent: pillow-like, flat sides, crimped edges
    v = np.sign(v) * np.abs(v) ** e
    crinkle = 1 + 0.03 * np.sin(25 * v[:, 0] + rng.uniform(0, 6)) * np.sin(19 * v[:, 1])
    sphere.vertices = v * np.array([w / 2, length / 2, h / 2]) * crinkle[:, None]
    mesh, part = _combine([sphere])
    base = _jitter_color(crng, crng.uniform(0.1, 0.9, 3), 0.0)
    print_colour = _jitter_color(crng, crng.uniform(0.1, 0.9, 3), 0.0)
    freq = np.array([crng.uniform(30, 70), crng.uniform(10, 40), 0.0])
    phase = crng.uniform(0, 6)

    def albedo(p, _part):
        t = (_pattern(p, freq, phase) > 0.6)[:, None]
        return np.where(t, print_colour, base)

    return Shape(mesh, part, albedo, {"size": (w, length, h)})


def marker(rng, crng):
    radius = rng.uniform(0.0075, 0.0105)
    length = rng.uniform(0.11, 0.14)
    body = trimesh.creation.cylinder(radius=radius, height=length, sections=24)
    cap_len = rng.uniform(0.035, 0.05)
    cap = trimesh.creation.cylinder(radius=radius * 1.12, height=cap_len, sections=24)
    cap.apply_translation([0, 0, length / 2 - cap_len / 2 + 0.004])
    parts = [body, cap]
    for part_mesh in parts:  # lying on the table, axis along x
        part_mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    mesh, part = _combine(parts)
    body_col = _jitter_color(crng, crng.choice([(0.95, 0.95, 0.95), (0.15, 0.15, 0.15), (0.9, 0.85, 0.1)]))
    cap_col = _jitter_color(crng, crng.choice([(0.8, 0.1, 0.1), (0.1, 0.2, 0.8), (0.1, 0.6, 0.2), (0.05, 0.05, 0.05)]))

    def albedo(p, part_idx):
        return np.where((part_idx == 1)[:, None], cap_col, body_col)

    return Shape(mesh, part, albedo, {"radius": radius, "length": length})


FAMILIES = {"apple": apple, "bowl": bowl, "calculator": calculator, "cell_phone": cell_phone,
            "coffee_mug": coffee_mug, "tomato": tomato, "food_bag": food_bag, "food_box": food_box,
            "marker": marker, "notebook": notebook,
            "cap": cap, "cereal_box": cereal_box, "soda_can": soda_can, "flashlight": flashlight}
assert tuple(FAMILIES) == CATEGORIES + SCENE_CATEGORIES


# Per-instance ranges of the randomized style (uniform): a size scale on top of the family's own
# draw (the real phones, food bags and boxes of the sample lie 10-40 % off the family's centre),
# each axis a little apart, and the albedo moved in hue, saturation and value with a fine
# printed-looking texture (the real boxes, bags and notebooks are covered in prints).
INSTANCE_RANDOMIZATION = {"scale": (0.85, 1.2), "axis": (0.92, 1.08), "hue": (-0.06, 0.06),
                          "saturation": (0.5, 1.15), "value": (0.7, 1.2), "texture": (0.0, 0.12)}


def randomize_instance(shape: Shape, rng: np.random.Generator) -> Shape:
    """The randomized style's instance: ``shape`` scaled and recoloured by draws from
    :data:`INSTANCE_RANDOMIZATION` (the family's albedo is evaluated in its own, unscaled frame)."""
    r = INSTANCE_RANDOMIZATION
    scale = rng.uniform(*r["scale"]) * rng.uniform(*r["axis"], 3)
    mesh = shape.mesh.copy()
    mesh.apply_transform(np.diag([*scale, 1.0]))
    dh, ks, kv = rng.uniform(*r["hue"]), rng.uniform(*r["saturation"]), rng.uniform(*r["value"])
    amp = rng.uniform(*r["texture"])
    freq = rng.normal(0, 150, (3, 3))  # three fine sinusoids: print-like detail at 1-2 cm
    phase = rng.uniform(0, 2 * np.pi, 3)
    base = shape.albedo
    from matplotlib.colors import hsv_to_rgb, rgb_to_hsv

    def albedo(p, part_idx):
        q = p / scale
        hsv = rgb_to_hsv(np.clip(base(q, part_idx), 0, 1))
        hsv[:, 0] = (hsv[:, 0] + dh) % 1.0
        hsv[:, 1] = np.clip(hsv[:, 1] * ks, 0, 1)
        hsv[:, 2] = np.clip(hsv[:, 2] * kv, 0, 1)
        col = hsv_to_rgb(hsv)
        if amp > 0:
            col = col * (1 + amp * np.sin(q @ freq + phase).mean(axis=1, keepdims=True))
        return np.clip(col, 0.02, 0.98)

    return Shape(mesh, shape.part, albedo, {**shape.params, "scale": scale.tolist()})
