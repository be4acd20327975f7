"""A Kinect v1 sensor model: ray-cast depth made noisy, quantised and incomplete; shaded colour.

Depth (all in metres unless noted):

* axial noise: ``noise_scale`` x sigma(z), sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2 (Nguyen, Izadi
  and Lovell, "Modeling Kinect sensor noise for improved 3D reconstruction and tracking",
  3DIMPVT 2012: about 1.5 mm at 0.8 m for a raw Kinect). The Washington views are smoother than
  raw Kinect depth: ``noise_scale = 0.45`` was calibrated so that the noise on flat parts
  (25th percentile of the surface variation at r = 1 cm) of synthetic notebook, food box, bowl
  and calculator views lies within 0.5-1.5x of the real sample's (0.0048, 0.0067, 0.0076, 0.0167);
* disparity quantisation: the Kinect measures disparity in 1/8 pixel with a 7.5 cm baseline and
  a 580 px IR focal length, so depth is quantised in steps of z^2 / (580 * 0.075 * 8) (about 1.8 mm
  at 0.8 m; Khoshelham and Elberink, "Accuracy and resolution of Kinect depth data", Sensors 2012);
  then stored as whole millimetres, as the dataset's 16-bit PNGs;
* missing depth at grazing angles: dropped with probability rising from 0 at 75 degrees of
  incidence to 1 at 90 (structured light is lost on surfaces seen edge-on), and along the
  silhouette: object pixels next to the background are dropped with probability 0.5 (the
  shadow of the IR projector and the matching window straddling a depth edge);
* dark surfaces absorb the projected IR pattern: a point whose albedo luminance is below 0.25
  is dropped with probability up to 0.6 (linear in the darkness), as black phones and
  calculators lose much of their depth in the real views;
* a uniform 1% of random dropout.

Colour: Lambertian shading of the albedo, ambient 0.35 + diffuse 0.65 max(0, n.l), with a light
direction that varies slightly per video, then Gaussian noise of 4/255 (the Kinect RGB camera's
noise at room light) and 8-bit quantisation.

The ``shifted`` style (a stand-in for the paper's own captures) raises the noise by 60%, dropout to
3%, the grazing threshold to 70 degrees, and warms the light (R x1.08, B x0.85).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    noise_scale: float = 0.45
    random_dropout: float = 0.01
    grazing_deg: float = 75.0
    silhouette_dropout: float = 0.5
    dark_dropout: float = 0.6
    light_tint: tuple = (1.0, 1.0, 1.0)
    colour_noise: float = 4.0 / 255.0
    ambient: float = 0.35
    disparity_constant: float = 580.0 * 0.075 * 8.0  # f_ir [px] * baseline [m] * 8 subpixels

    def as_dict(self) -> dict:
        return asdict(self)


STYLES = {
    "washington": SensorModel(),
    "shifted": SensorModel(noise_scale=0.72, random_dropout=0.03, grazing_deg=70.0, silhouette_dropout=0.6,
                           light_tint=(1.08, 1.0, 0.85), colour_noise=7.0 / 255.0, ambient=0.3),
}


def axial_sigma(z: np.ndarray) -> np.ndarray:
    """Kinect v1 axial noise (Nguyen et al. 2012), metres."""
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def measure_depth(z: np.ndarray, cos_incidence: np.ndarray, silhouette: np.ndarray, model: SensorModel,
                  rng: np.random.Generator, luminance: np.ndarray | None = None) -> np.ndarray:
    """Noisy, quantised depth in millimetres (uint16, 0 = no reading) from true depth ``z``."""
    noisy = z + rng.normal(0.0, 1.0, z.shape) * axial_sigma(z) * model.noise_scale
    disparity = np.round(model.disparity_constant / np.maximum(noisy, 0.3))
    quantised = model.disparity_constant / disparity
    mm = np.round(quantised * 1000.0)
    cos_min = np.cos(np.deg2rad(model.grazing_deg))
    p_graze = np.clip((cos_min - cos_incidence) / cos_min, 0.0, 1.0)
    p_drop = np.maximum(p_graze, model.random_dropout)
    if luminance is not None:
        p_drop = np.maximum(p_drop, model.dark_dropout * np.clip((0.25 - luminance) / 0.25, 0.0, 1.0))
    drop = rng.random(z.shape) < p_drop
    drop |= silhouette & (rng.random(z.shape) < model.silhouette_dropout)
    mm[drop] = 0
    return np.clip(mm, 0, 65535).astype(np.uint16)


def shade(albedo: np.ndarray, normals: np.ndarray, light: np.ndarray, model: SensorModel,
          rng: np.random.Generator) -> np.ndarray:
    """8-bit colour of surface points: Lambertian shading, tint, noise."""
    diffuse = np.clip(normals @ light, 0.0, 1.0)[..., None]
    colour = albedo * (model.ambient + (1 - model.ambient) * diffuse) * np.asarray(model.light_tint)
    colour = colour + rng.normal(0.0, model.colour_noise, colour.shape)
    return np.clip(np.round(colour * 255.0), 0, 255).astype(np.uint8)
