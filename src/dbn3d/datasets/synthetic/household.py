"""Parametric families of further Washington categories whose shapes set them apart from the
paper's 10 and the RGB-D Scenes' four: things that lie on an office or kitchen table (metres,
object frame: base on z = 0, centred on the turntable axis).

Sizes from the products' published dimensions:

* a food can from the US can sizes (Can Manufacturers Institute, diameter x height: "211 x 109"
  68 x 40 mm and "307 x 113" 87 x 46 mm for tuna, "211 x 400" 68 x 102 mm for condensed soup,
  "300 x 407" 76 x 113 mm, "303 x 406" 81 x 111 mm, "401 x 411" 103 x 119 mm), standing, its
  double seams a little wider than the body;
* a keyboard from full-size and compact boards (Dell KB216 442 x 127 x 25 mm, Logitech K120
  450 x 155 x 23.5 mm, tenkeyless boards from about 0.29 m), lying, keys raised on the deck;
* a ring binder from US letter binders (covers 0.29-0.305 x 0.255-0.30 m, 1- to 3-inch rings:
  0.035-0.08 m at the spine), lying closed;
* a dry battery from the IEC cell sizes (AA 14.5 x 50.5 mm, C 26.2 x 50 mm, D 34.2 x 61.5 mm),
  lying, its positive nub at one end;
* a glue stick from the 8-40 g sticks (17-30 mm across, 80-115 mm long with the cap), lying;
* a light bulb from the ANSI A-series (A15 48 x 89 mm, A19 60 x 110 mm, A21 67 x 135 mm) on an
  E26 screw base (26 mm), lying;
* a banana from Cavendish bananas (0.15-0.22 m along the fruit, 30-40 mm across), lying, bent
  along its length, five-sided and tapering to both ends.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .shapes import Shape, _box, _combine, _jitter_color, _keys, _panel_albedo, _revolve

__all__ = ["HOUSEHOLD_FAMILIES"]


def _lying(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A mesh revolved about z, turned to lie along x, centred on x = 0 (the end at z = 0 to -x)."""
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    mesh.apply_translation([-mesh.bounds[:, 0].mean(), 0.0, 0.0])
    return mesh


def food_can(rng, crng):
    radius = rng.uniform(0.034, 0.0515)
    height = rng.uniform(0.04, 0.12)
    seam, rim = 0.005, 0.0015
    profile = [[0, 0], [radius + rim, 0], [radius + rim, seam], [radius, seam + 0.002],
               [radius, height - seam - 0.002], [radius + rim, height - seam], [radius + rim, height],
               [radius - 0.003, height], [radius - 0.003, height - 0.003], [0, height - 0.003]]
    mesh, part = _combine([_revolve(profile)])
    label = _jitter_color(crng, crng.uniform(0.1, 0.9, 3), 0.0)
    picture = _jitter_color(crng, crng.uniform(0.1, 0.9, 3), 0.0)
    metal = np.array([0.64, 0.65, 0.68])
    face = crng.uniform(0, 2 * np.pi)

    def albedo(p, _part):  # a paper label round the body with a picture on one side, metal seams and lid
        col = np.tile(label, (len(p), 1))
        ang = np.angle(np.exp(1j * (np.arctan2(p[:, 1], p[:, 0]) - face)))
        col[(np.abs(ang) < 0.8) & (p[:, 2] > 0.3 * height) & (p[:, 2] < 0.75 * height)] = picture
        col[(p[:, 2] < seam + 0.002) | (p[:, 2] > height - seam - 0.002)] = metal
        return col

    return Shape(mesh, part, albedo, {"radius": radius, "height": height})


def keyboard(rng, crng):
    size = (rng.uniform(0.29, 0.46), rng.uniform(0.12, 0.16), rng.uniform(0.016, 0.028))
    grid = (int(round(size[0] / 0.0195)), 6)
    region = (0.03, 0.97, 0.06, 0.94)
    keys = _keys(size, region, grid, rng.uniform(0.004, 0.008), rng)
    mesh, part = _combine([_box(size)] + keys)
    body = _jitter_color(crng, crng.choice([(0.1, 0.1, 0.11), (0.2, 0.2, 0.22), (0.85, 0.85, 0.83)]))
    key_col = _jitter_color(crng, body * 0.8 if body.mean() < 0.5 else body * 0.95, 0.03)
    return Shape(mesh, part, _panel_albedo(size, body, [(region, key_col, grid)]), {"size": size})


def binder(rng, crng):
    w, length, spine = rng.uniform(0.255, 0.30), rng.uniform(0.29, 0.305), rng.uniform(0.035, 0.08)
    cover = _box((w - spine / 2, length, spine))  # the covers, then the rounded spine: w across in all
    cover.apply_translation([spine / 4, 0, 0])
    back = trimesh.creation.cylinder(radius=spine / 2, height=length, sections=24)
    back.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    back.apply_translation([-w / 2 + spine / 2, 0, 0])
    mesh, part = _combine([cover, back])
    colour = _jitter_color(crng, crng.choice([(0.1, 0.12, 0.35), (0.08, 0.08, 0.08), (0.75, 0.1, 0.1),
                                              (0.9, 0.9, 0.88), (0.15, 0.45, 0.2)]))
    label = _jitter_color(crng, (0.93, 0.93, 0.9), 0.03)
    # the label pocket of the spine and a window on the front cover
    panels = [((0.3, 0.7, 0.35, 0.65), label, None)]
    front = _panel_albedo((w, length, spine), colour, panels)

    def albedo(p, part_idx):
        col = front(p, part_idx)
        col[(part_idx == 1) & (np.abs(p[:, 1]) < 0.25 * length) & (np.abs(p[:, 2] - spine / 2) < spine / 4)] = label
        return col

    return Shape(mesh, part, albedo, {"size": (w, length, spine)})


def dry_battery(rng, crng):
    diameter, length = [(0.0145, 0.0505), (0.0262, 0.05), (0.0342, 0.0615)][int(rng.integers(0, 3))]
    radius = diameter / 2 * rng.uniform(0.98, 1.02)
    length *= rng.uniform(0.98, 1.02)
    nub_r, nub = radius * 0.38, 0.0015
    profile = [[0, 0], [radius * 0.92, 0], [radius, 0.0008], [radius, length - 0.0008], [radius * 0.92, length],
               [nub_r, length], [nub_r, length + nub], [0, length + nub]]
    mesh, part = _combine([_lying(_revolve(profile, sections=32))])
    body = _jitter_color(crng, crng.choice([(0.08, 0.08, 0.08), (0.85, 0.55, 0.1), (0.1, 0.25, 0.6),
                                            (0.75, 0.1, 0.1), (0.6, 0.6, 0.62)]))
    band = _jitter_color(crng, crng.choice([(0.85, 0.7, 0.2), (0.6, 0.6, 0.62), (0.9, 0.9, 0.9)]))
    metal = np.array([0.7, 0.7, 0.72])
    x_end = mesh.bounds[1, 0]

    def albedo(p, _part):
        col = np.tile(body, (len(p), 1))
        col[p[:, 0] > x_end - 0.3 * length] = band
        col[(p[:, 0] > x_end - nub - 1e-4) | (p[:, 0] < mesh.bounds[0, 0] + 1e-4)] = metal
        return col

    return Shape(mesh, part, albedo, {"radius": radius, "length": length})


def glue_stick(rng, crng):
    radius = rng.uniform(0.0085, 0.015)
    length = rng.uniform(0.08, 0.115)
    cap_len = length * rng.uniform(0.3, 0.4)
    cap_r = radius * 1.06
    base = length - cap_len
    profile = [[0, 0], [radius * 0.9, 0], [radius, 0.002], [radius, base], [cap_r, base], [cap_r, length - 0.002],
               [cap_r * 0.9, length], [0, length]]
    mesh, part = _combine([_lying(_revolve(profile, sections=32))])
    body = _jitter_color(crng, crng.choice([(0.9, 0.9, 0.88), (0.85, 0.15, 0.1), (0.95, 0.8, 0.1), (0.2, 0.5, 0.2)]))
    cap_col = _jitter_color(crng, crng.choice([(0.85, 0.15, 0.1), (0.1, 0.3, 0.7), (0.95, 0.8, 0.1), (0.9, 0.9, 0.9)]))
    x_cap = mesh.bounds[1, 0] - cap_len

    def albedo(p, _part):
        return np.where((p[:, 0] > x_cap)[:, None], cap_col, body)

    return Shape(mesh, part, albedo, {"radius": radius, "length": length})


def lightbulb(rng, crng):
    diameter, length = [(0.048, 0.089), (0.06, 0.11), (0.067, 0.135)][int(rng.integers(0, 3))]
    r_bulb = diameter / 2 * rng.uniform(0.98, 1.02)
    length *= rng.uniform(0.98, 1.02)
    r_base, base_len = 0.013, 0.024
    centre = length - r_bulb
    # the glass: a cone from the base's collar to the sphere 45 degrees below its equator, then the sphere
    t = np.linspace(-np.pi / 4, np.pi / 2, 16)
    glass = np.c_[r_bulb * np.cos(t), centre + r_bulb * np.sin(t)]
    profile = np.vstack([[0, 0], [r_base * 0.7, 0], [r_base, 0.004], [r_base, base_len],
                         [r_base * 1.15, base_len + 0.004], glass[:-1], [0, length]])
    mesh, part = _combine([_lying(_revolve(profile, sections=32))])
    glass_col = _jitter_color(crng, crng.choice([(0.95, 0.95, 0.93), (0.92, 0.9, 0.8)]), 0.02)
    metal = np.array([0.72, 0.72, 0.7])
    x_glass = mesh.bounds[0, 0] + base_len

    def albedo(p, _part):
        return np.where((p[:, 0] < x_glass)[:, None], metal, glass_col)

    return Shape(mesh, part, albedo, {"radius": r_bulb, "length": length})


def banana(rng, crng):
    arc = rng.uniform(0.15, 0.22)
    radius = rng.uniform(0.015, 0.02)
    bend = rng.uniform(0.6, 1.0)  # radians along the fruit
    n_along, n_round = 40, 20
    s = np.linspace(0.0, 1.0, n_along)
    phi = np.linspace(0.0, 2 * np.pi, n_round, endpoint=False)
    R = arc / bend
    theta = (s - 0.5) * bend
    centre = np.c_[R * np.sin(theta), R * (1 - np.cos(theta)), np.zeros(n_along)]  # in the table plane
    normal = np.c_[-np.sin(theta), np.cos(theta), np.zeros(n_along)]  # towards the bend's centre
    up = np.array([0.0, 0.0, 1.0])
    taper = np.clip(np.sin(np.pi * s), 0.0, 1.0) ** 0.45 * radius + 0.002
    section = 1.0 + 0.07 * np.cos(5 * phi)  # five ridges
    v = (centre[:, None, :]
         + (taper[:, None] * section[None, :] * np.cos(phi)[None, :])[..., None] * normal[:, None, :]
         + (taper[:, None] * section[None, :] * np.sin(phi)[None, :])[..., None] * up[None, None, :])
    vertices = np.vstack([v.reshape(-1, 3), centre[[0, -1]]])
    faces = []
    for i in range(n_along - 1):
        for j in range(n_round):
            a, b = i * n_round + j, i * n_round + (j + 1) % n_round
            faces += [[a, b, b + n_round], [a, b + n_round, a + n_round]]
    tip0, tip1 = len(vertices) - 2, len(vertices) - 1
    last = (n_along - 1) * n_round
    faces += [[tip0, (j + 1) % n_round, j] for j in range(n_round)]
    faces += [[tip1, last + j, last + (j + 1) % n_round] for j in range(n_round)]
    fruit = trimesh.Trimesh(vertices, np.array(faces), process=True)
    fruit.fix_normals()
    fruit.apply_translation(-fruit.bounds.mean(axis=0) * np.array([1.0, 1.0, 0.0]))
    mesh, part = _combine([fruit])
    ripe = _jitter_color(crng, (0.92, 0.8, 0.18), 0.05)
    green = _jitter_color(crng, (0.55, 0.65, 0.2), 0.05)
    brown = np.array([0.3, 0.22, 0.1])
    spots = crng.uniform(0, 2 * np.pi, 3)
    ends = np.abs(mesh.vertices[:, 0]).max()

    def albedo(p, _part):
        end = np.abs(p[:, 0]) / ends
        col = ripe * (1 - 0.6 * end[:, None] ** 4) + green * 0.6 * end[:, None] ** 4
        speck = np.sin(90 * p[:, 0] + spots[0]) * np.sin(70 * p[:, 1] + spots[1]) * np.sin(80 * p[:, 2] + spots[2])
        col[speck > 0.85] = brown
        col[end > 0.96] = brown
        return col

    return Shape(mesh, part, albedo, {"length": arc, "radius": radius, "bend": bend})


HOUSEHOLD_FAMILIES = {"food_can": food_can, "keyboard": keyboard, "binder": binder, "dry_battery": dry_battery,
                      "glue_stick": glue_stick, "lightbulb": lightbulb, "banana": banana}
