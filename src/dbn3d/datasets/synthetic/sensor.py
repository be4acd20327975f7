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

The ``randomized`` style is domain randomisation (Tobin et al., "Domain randomization for
transferring deep neural networks from simulation to the real world", IROS 2017): every view draws
its own sensor from :data:`RANDOMIZATION` (ranges wide enough that the real views fall inside them),
and every instance its own size and colour jitter (``shapes.randomize_instance``). Beyond the
depth model's parameters it varies what a photograph of a real Washington view shows and the
clean renderer does not (checked on the real crops of ``shared/data``): the Kinect RGB camera's
blur (the real crops are soft over 1-2 px), a colour-to-depth registration error of up to 2 px (the
background's colour bleeds onto the object's rim), exposure, white balance and saturation (real
colours are paler and warmer than the albedos), specular highlights (glossy mugs, bowls, phones),
the background's brightness (a white turntable and wall behind the real objects, not a dark
room), masks that keep a few turntable pixels around the object, and "flying pixels" (silhouette
pixels whose depth lies between the object's and the background's, a known Kinect artefact: the
real ball views show them as a sparse trail behind the rim).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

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
    # photographic effects (neutral values leave the washington / shifted styles unchanged)
    exposure: float = 1.0  # gain on the shaded colour
    saturation: float = 1.0  # 0 = grey, 1 = the albedo's own
    specular: float = 0.0  # Blinn-Phong highlight strength
    shininess: float = 20.0
    blur_px: float = 0.0  # Gaussian blur of the colour image (sigma, pixels)
    shift_px: tuple = (0, 0)  # colour-to-depth registration error (rows, cols)
    mask_grow_px: int = 0  # how far around the object the mask keeps turntable pixels ...
    mask_keep: float = 0.0  # ... and the fraction of those it keeps (real masks keep a few, not a ring)
    flying_pixels: float = 0.0  # fraction of silhouette pixels whose depth mixes the object's and the background's
    background: float | None = None  # grey level of pixels beyond the table (None: dark, 40/255)
    table_albedo: tuple | None = None  # None: the generator's default
    randomize: bool = False  # draw a sensor per view from RANDOMIZATION

    def as_dict(self) -> dict:
        """The parameters, without the photographic ones left at their neutral values (so that a
        washington or shifted dataset's record reads as it did before they existed)."""
        out = asdict(self)
        for f in fields(self)[list(out).index("exposure"):]:
            if out[f.name] == f.default:
                del out[f.name]
        if self.randomize:
            out["randomization"] = RANDOMIZATION
        return out


STYLES = {
    "washington": SensorModel(),
    "shifted": SensorModel(noise_scale=0.72, random_dropout=0.03, grazing_deg=70.0, silhouette_dropout=0.6,
                           light_tint=(1.08, 1.0, 0.85), colour_noise=7.0 / 255.0, ambient=0.3),
    "randomized": SensorModel(randomize=True),
}

# The per-view ranges of the randomized style (uniform unless noted). Centred on the washington
# style's calibrated values and widened to cover the real views' look.
RANDOMIZATION = {
    "noise_scale": (0.3, 1.0),  # 0.45 calibrated on flat parts; raw Kinect = 1
    "random_dropout": (0.005, 0.04),
    "grazing_deg": (66.0, 80.0),
    "silhouette_dropout": (0.2, 0.8),
    "dark_dropout": (0.2, 0.8),
    "light_tint": (0.85, 1.15),  # each channel, then normalised to a mean of 1 (white balance)
    "colour_noise": (2.0 / 255.0, 8.0 / 255.0),
    "ambient": (0.3, 0.8),
    "exposure": (0.8, 1.4),
    "saturation": (0.45, 1.1),
    "specular": (0.0, 0.35),
    "shininess": (8.0, 60.0),
    "blur_px": (0.3, 1.6),
    "shift_px": (-2, 2),  # integers, each axis
    "mask_grow_px": (0, 2),  # integers
    "mask_keep": (0.02, 0.25),
    "flying_pixels": (0.0, 0.3),
    "background": (0.55, 0.95),
    "table_albedo": (0.45, 0.9),  # grey level, then a tint of +-0.05 per channel
}


def randomize_sensor(rng: np.random.Generator, base: SensorModel = SensorModel()) -> SensorModel:
    """One view's sensor, drawn from :data:`RANDOMIZATION` (the randomized style)."""
    from dataclasses import replace

    r = RANDOMIZATION
    u = {k: float(rng.uniform(*r[k])) for k in ("noise_scale", "random_dropout", "grazing_deg", "silhouette_dropout",
                                              "dark_dropout", "colour_noise", "ambient", "exposure", "saturation",
                                              "specular", "shininess", "blur_px", "background", "mask_keep",
                                              "flying_pixels")}
    tint = rng.uniform(*r["light_tint"], 3)
    table = float(rng.uniform(*r["table_albedo"])) + rng.uniform(-0.05, 0.05, 3)
    shift = tuple(int(x) for x in rng.integers(r["shift_px"][0], r["shift_px"][1] + 1, 2))
    grow = int(rng.integers(r["mask_grow_px"][0], r["mask_grow_px"][1] + 1))
    return replace(base, **u, light_tint=tuple((tint / tint.mean()).tolist()), table_albedo=tuple(table.tolist()),
                   shift_px=shift, mask_grow_px=grow, randomize=False)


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
          rng: np.random.Generator, view: np.ndarray | None = None) -> np.ndarray:
    """8-bit colour of surface points: Lambertian shading, tint, noise; with the photographic
    effects of the randomized style (saturation, a Blinn-Phong highlight seen along the unit
    directions ``view`` (n, 3) from the camera to the points, exposure)."""
    diffuse = np.clip(normals @ light, 0.0, 1.0)[..., None]
    if model.saturation != 1.0:
        grey = albedo @ np.array([0.299, 0.587, 0.114])
        albedo = grey[..., None] + model.saturation * (albedo - grey[..., None])
    colour = albedo * (model.ambient + (1 - model.ambient) * diffuse) * np.asarray(model.light_tint)
    if model.specular > 0 and view is not None:
        half = light - view
        half /= np.maximum(np.linalg.norm(half, axis=-1, keepdims=True), 1e-12)
        colour = colour + model.specular * np.clip(np.sum(normals * half, axis=-1), 0, 1)[..., None] ** model.shininess
    if model.exposure != 1.0:
        colour = colour * model.exposure
    colour = colour + rng.normal(0.0, model.colour_noise, colour.shape)
    return np.clip(np.round(colour * 255.0), 0, 255).astype(np.uint8)
