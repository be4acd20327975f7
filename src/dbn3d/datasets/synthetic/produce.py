"""Parametric families of the Washington dataset's fruit and vegetables besides the apple, the
tomato and the banana: alike in shape, told apart by their size, their outline and their colour
(metres, object frame: base on z = 0, centred on the turntable axis).

Sizes from the USDA grade standards and the trade's size classes:

* an orange from the citrus sizes (Florida and California oranges 2-7/16 to 3-3/4 inches, 62-95
  mm across), a little flattened at the poles;
* a lemon from the lemon packs (sizes 235 to 75: about 50-65 mm across, 1.25-1.45 times as long),
  lying, a nipple at each end;
* a Persian lime from its standard (at least 1-7/8 inches, 48 mm; the trade's limes 48-62 mm), a
  little longer than wide;
* a peach from its standard (at least 2-1/8 inches, 54 mm; the trade's peaches to 80 mm), its
  suture a groove from the stem down one side;
* a pear from the Bartlett and Anjou sizes (60-85 mm across, 1.3-1.6 times as tall), standing;
* an onion from the dry-onion sizes (medium 2 to 3-1/4 inches, 51-83 mm; large to 95 mm), its
  neck drawn to a point;
* a potato from the round and russet sizes (at least 1-7/8 inches, 48 mm, across its length;
  70-130 mm long), lying, lumpy;
* a bell pepper from its standard (2-1/2 to 3-1/2 inches, 64-89 mm, across; as tall), standing,
  three or four lobes round a stem;
* a garlic bulb from the garlic sizes (1-1/2 to 2-1/2 inches, 38-64 mm, across), its cloves
  ridging the skin, its neck to a point.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .shapes import Shape, _combine, _jitter_color, _pattern

__all__ = ["PRODUCE_FAMILIES"]


def _unit_sphere() -> tuple[np.ndarray, np.ndarray]:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    return sphere.vertices.copy(), sphere.faces


def _solid(vertices: np.ndarray, faces: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The deformed sphere as a mesh on the table (base on z = 0, centred on the axis)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.apply_translation(-mesh.bounds.mean(axis=0) * np.array([1.0, 1.0, 0.0]))
    return _combine([mesh])


def _skin(crng, main, spread, mottle, freq_scale=60.0):
    """A fruit's skin: ``main`` with a smooth blotchy variation of amplitude ``mottle``."""
    colour = _jitter_color(crng, main, spread)
    freq = crng.normal(0, freq_scale, 3)
    phase = crng.uniform(0, 2 * np.pi)

    def albedo(p, _part):
        t = _pattern(p, freq, phase)[:, None]
        return np.clip(colour * (1 - mottle * t), 0.02, 0.98)

    return albedo


def orange(rng, crng):
    radius = rng.uniform(0.031, 0.0475)
    v, f = _unit_sphere()
    v[:, 2] *= rng.uniform(0.88, 0.97)
    pits = 1 + 0.006 * np.sin(90 * v[:, 0]) * np.sin(90 * v[:, 1]) * np.sin(90 * v[:, 2])  # the peel's pores
    mesh, part = _solid(v * pits[:, None] * radius, f)
    albedo = _skin(crng, (0.95, 0.52, 0.08), 0.04, 0.12, 120.0)
    return Shape(mesh, part, albedo, {"radius": radius})


def lemon(rng, crng):
    radius = rng.uniform(0.025, 0.0325)
    stretch = rng.uniform(1.2, 1.38)  # the body's; the nipples add the rest of its length
    v, f = _unit_sphere()
    rho = np.hypot(v[:, 1], v[:, 2])
    v[:, 0] = v[:, 0] * stretch + np.sign(v[:, 0]) * 0.12 * np.exp(-(rho**2) / 0.04)
    mesh, part = _solid(v * radius, f)
    albedo = _skin(crng, (0.95, 0.85, 0.15), 0.04, 0.1, 120.0)
    return Shape(mesh, part, albedo, {"radius": radius, "stretch": stretch})


def lime(rng, crng):
    radius = rng.uniform(0.024, 0.031)
    v, f = _unit_sphere()
    v[:, 0] *= rng.uniform(1.03, 1.15)
    mesh, part = _solid(v * radius, f)
    albedo = _skin(crng, (0.35, 0.62, 0.14), 0.04, 0.15, 120.0)
    return Shape(mesh, part, albedo, {"radius": radius})


def peach(rng, crng):
    radius = rng.uniform(0.027, 0.04)
    v, f = _unit_sphere()
    v[:, 2] *= rng.uniform(0.9, 1.0)
    groove = 1 - 0.07 * np.exp(-(v[:, 1] ** 2) / 0.01) * (v[:, 0] > 0)  # the suture down one side
    mesh, part = _solid(v * groove[:, None] * radius, f)
    base = _jitter_color(crng, (0.93, 0.7, 0.3), 0.04)
    blush = _jitter_color(crng, (0.75, 0.2, 0.15), 0.05)
    side = crng.normal(0, 1, 3)
    side /= np.linalg.norm(side)

    def albedo(p, _part):
        t = np.clip((p / radius - [0, 0, 1]) @ side, 0, 1)[:, None]  # the sunned side red
        return base * (1 - t) + blush * t

    return Shape(mesh, part, albedo, {"radius": radius})


def pear(rng, crng):
    radius = rng.uniform(0.03, 0.0425)
    tall = rng.uniform(1.3, 1.6)  # height over width
    t = np.linspace(0, np.pi, 24)
    # the profile: the body's circle below, narrowing to the neck above (a teardrop)
    z = radius * tall * (1 - np.cos(t))
    neck = 0.55 + 0.45 * np.cos(np.clip(t - 0.45 * np.pi, 0, None) * 0.9) ** 2
    r = radius * np.sin(t) * np.where(t > 0.45 * np.pi, neck, 1.0)
    profile = np.c_[r, z]
    profile[0, 0] = profile[-1, 0] = 0.0
    mesh = trimesh.creation.revolve(profile, sections=40)
    mesh, part = _combine([mesh])
    albedo = _skin(crng, [(0.65, 0.75, 0.25), (0.85, 0.75, 0.25), (0.7, 0.35, 0.15)][int(crng.integers(0, 3))],
                      0.05, 0.15)
    return Shape(mesh, part, albedo, {"radius": radius, "tall": tall})


def onion(rng, crng):
    radius = rng.uniform(0.0255, 0.0475)
    v, f = _unit_sphere()
    v[:, 2] *= rng.uniform(0.8, 0.95)
    top = np.clip(v[:, 2], 0, None)
    rho = np.hypot(v[:, 0], v[:, 1])
    v[:, 2] += 0.25 * top**4  # the neck
    v[:, :2] *= (1 - 0.25 * top**3 * (rho < 0.6))[:, None]
    mesh, part = _solid(v * radius, f)
    albedo = _skin(crng, [(0.75, 0.5, 0.22), (0.55, 0.2, 0.3), (0.92, 0.9, 0.82)][int(crng.integers(0, 3))],
                      0.04, 0.2, 40.0)
    return Shape(mesh, part, albedo, {"radius": radius})


def potato(rng, crng):
    width = rng.uniform(0.05, 0.075)
    length = rng.uniform(0.07, 0.13)
    v, f = _unit_sphere()
    lumps = 1 + sum(rng.uniform(0.02, 0.05) * np.sin(v @ rng.normal(0, 3, 3) + rng.uniform(0, 6)) for _ in range(3))
    v *= lumps[:, None]
    v *= np.array([length, width, width * rng.uniform(0.7, 0.85)]) / 2 / np.abs(v).max(axis=0)
    mesh, part = _solid(v, f)
    albedo = _skin(crng, [(0.6, 0.45, 0.3), (0.75, 0.62, 0.4), (0.6, 0.25, 0.22)][int(crng.integers(0, 3))],
                      0.04, 0.1, 150.0)
    return Shape(mesh, part, albedo, {"size": (length, width)})


def bell_pepper(rng, crng):
    radius = rng.uniform(0.029, 0.04)
    lobes = int(rng.integers(3, 5))
    v, f = _unit_sphere()
    phi = np.arctan2(v[:, 1], v[:, 0])
    rho = np.hypot(v[:, 0], v[:, 1])
    v[:, :2] *= (1 + 0.12 * np.cos(lobes * phi) * rho)[:, None]  # the lobes
    v[:, :2] *= (1 + 0.2 * np.clip(v[:, 2], 0, None))[:, None]  # broader at the shoulders: boxy
    v[:, 2] *= rng.uniform(0.8, 1.0)
    body = trimesh.Trimesh(v * radius, f, process=False)
    stem = trimesh.creation.cylinder(radius=0.005, height=0.02, sections=12)
    stem.apply_translation([0, 0, body.bounds[1, 2] + 0.006])
    mesh, part = _combine([body, stem])
    colour = _jitter_color(crng, [(0.8, 0.1, 0.08), (0.2, 0.5, 0.12), (0.95, 0.8, 0.1), (0.95, 0.5, 0.05)]
                           [int(crng.integers(0, 4))], 0.04)
    stem_col = np.array([0.3, 0.45, 0.15])

    def albedo(p, part_idx):
        return np.where((part_idx == 1)[:, None], stem_col, colour)

    return Shape(mesh, part, albedo, {"radius": radius, "lobes": lobes})


def garlic(rng, crng):
    radius = rng.uniform(0.019, 0.0305)
    cloves = int(rng.integers(8, 13))
    v, f = _unit_sphere()
    phi = np.arctan2(v[:, 1], v[:, 0])
    rho = np.hypot(v[:, 0], v[:, 1])
    v[:, :2] *= (1 + 0.05 * np.abs(np.cos(cloves / 2 * phi)) * rho)[:, None]
    top = np.clip(v[:, 2], 0, None)
    v[:, 2] *= 0.85
    v[:, 2] += 0.3 * top**6  # the neck
    v[:, :2] *= (1 - 0.35 * top**4)[:, None]
    mesh, part = _solid(v * radius, f)
    albedo = _skin(crng, (0.9, 0.86, 0.8), 0.03, 0.1, 40.0)
    return Shape(mesh, part, albedo, {"radius": radius, "cloves": cloves})


PRODUCE_FAMILIES = {"orange": orange, "lemon": lemon, "lime": lime, "peach": peach, "pear": pear, "onion": onion,
                    "potato": potato, "bell_pepper": bell_pepper, "garlic": garlic}
