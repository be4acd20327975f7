"""The category model that ships with dbn3d: ``dbn3d.pretrained()``, ``dbn3d predict FILE`` and
``dbn3d scene FRAME`` without a model of your own.

Built from generated data only by ``python -m dbn3d.pretrained_model --build``: the demo's dataset
(``dbn3d generate``, seed 0, the paper's 10 categories and the RGB-D Scenes tables' other four (cap,
cereal box, soda can, flashlight) x 3 instances x 3 videos x 24 frames, every 3rd frame);
CSHOT at SIFT keypoints fused with the *shape* whole-view descriptor (sizes and D2: the generated
colours are procedural and do not transfer to real objects, docs/shipped-model.md); the default
fused Recognizer with a 30,000-descriptor budget, seed 0 (its DBN with 0.01-scaled RBM weights
where the default's are Glorot-scaled, and without input dropout); its temperature and open-set threshold
fitted on generated instances of another seed (2 a category) that it was not trained on.
``BUILD.json`` beside it
records the command, the seed, the dbn3d and generator versions, and the SHA-256 of both files, and
a test checks the shipped files against it. Torch's CPU training is deterministic for a given
machine and thread count, so a rebuild there gives the same bytes; elsewhere the last float digits
of the weights may differ.

What it is worth on real objects is in docs/shipped-model.md: it was never trained on a
real view.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .datasets import CATEGORIES, SCENE_CATEGORIES

__all__ = ["pretrained", "pretrained_path", "build", "BUILD_PARAMS"]

BUILD_PARAMS = {"seed": 0, "style": "washington", "categories": [*CATEGORIES, *SCENE_CATEGORIES], "instances": 3,
                "frames": 24, "every": 3,
                # each video from its third of 20-60 degrees above the turntable (the Washington videos' 30, 45,
                # 60 reach down to 20): the objects of the RGB-D Scenes tables lie 17-56 degrees below the camera
                # (docs/shipped-model.md)
                "elevation": [20.0, 60.0], "descriptor": "cshot",
                "global_descriptor": "shape-upright", "task": "category", "fusion": "fused", "fusion_weight": 0.1,
                "calibration": "temperature", "max_descriptors": 30000,
                # dbn3d scene answers every object by its whole view: this keypoint expert, taught on generated
                # views, names 9-36 % of the real ones alone, and consulting it where the whole view is unsure
                # costs real views more than it gains, for 2-3 times a frame's time (docs/shipped-model.md)
                "cascade": 0.0,
                # the final model's temperature and open-set threshold: fitted on its own posteriors for
                # instances of another seed (Recognizer.calibrate_descriptors), not on the model of its split
                "calibration_set": {"instances": 2, "seed": 1}}


def pretrained_path() -> Path:
    """The folder of the shipped model (inside the installed package)."""
    return Path(__file__).resolve().parent / "models" / "pretrained"


def pretrained():
    """The shipped 14-category :class:`~dbn3d.pipeline.Recognizer` (loaded and validated like any
    saved model; no pickle)."""
    from .errors import PipelineFormatError
    from .pipeline import Recognizer

    folder = pretrained_path()
    if not (folder / "recognizer.json").exists():
        raise PipelineFormatError(f"{folder}: the pretrained model is not installed (build it with "
                                  "python -m dbn3d.pretrained_model --build)")
    return Recognizer.load(folder)


def build(work: Path, out: Path | None = None, *, workers: int = 2, progress: bool = True) -> dict:
    """Generate, extract and train the shipped model into ``out`` (default: the package's folder)."""
    import numpy as np

    from . import __version__
    from .datasets.synthetic import GENERATOR_VERSION, generate
    from .learn import DBNClassifier
    from .learn.persist import file_sha256
    from .pipeline import Recognizer
    from .protocols import task_groups
    from .store import extract

    p = BUILD_PARAMS
    work, out = Path(work), Path(out or pretrained_path())
    t = time.perf_counter()
    views = {k: p[k] for k in ("distance", "elevation") if k in p}
    generate(work / "data", categories=p["categories"], instances=p["instances"], frames=p["frames"],
             seed=p["seed"], style=p["style"], workers=workers, progress=progress, **views)
    features = {k: p[k] for k in ("descriptor", "global_descriptor", "keypoint_params", "voxel_leaf") if k in p}
    store = extract(work / "data", work / "store", every=p["every"], workers=workers, progress=progress, **features)
    everything = np.arange(len(store))
    # the shipped model's DBN is pinned where the default's settings differ from those it was built and measured
    # with: inputs as they are (signed_sqrt), RBMs started from 0.01-scaled weights rather than Glorot-scaled
    # ones (init_scale 0.01: the RBMs' 0.01 and the same 0.01 softmax layer over them), descriptor parts
    # (local_part, global_part), the whole-view smoothing (global_smoothing) and input dropout on CSHOT (input_dropout):
    # pinned, so that a rebuild gives its weights and weight (the file's parameter list gains those names) and
    # docs/shipped-model.md stays its measurement
    # the fusion weight is pinned at 0.1, the one the one-standard-error rule chose for the paper's 10: with the
    # four scene categories it picks 0.4 on the generated validation views, but the keypoint expert names 17 % of
    # the real views alone and 0.4 loses real views the whole view names (docs/shipped-model.md); the open-set
    # threshold is calibrated on the held-out generated instances and applied (unknown_threshold="auto"), on the
    # posteriors temperature-scaled on those instances (calibration: the real views' confidence means more)
    model = Recognizer.from_store(store, fusion=p["fusion"], max_descriptors=p["max_descriptors"],
                                  fusion_weight=p["fusion_weight"], unknown_threshold="auto",
                                  calibration=p["calibration"], cascade=p["cascade"],
                                  random_state=p["seed"], local_part=None, global_part=None, global_smoothing=0.0,
                                  classifier=DBNClassifier.regularized(verbose=0, random_state=p["seed"],
                                                                       signed_sqrt=False, init_scale=0.01,
                                                                       input_dropout=0.0))
    model.fit_descriptors(store.per_view(everything), store.labels(p["task"]),
                          groups=task_groups(p["task"], store.views, everything),
                          global_descriptors=store.globals(everything), progress=progress)
    c = p["calibration_set"]
    generate(work / "calibration", categories=p["categories"], instances=c["instances"], frames=p["frames"],
             seed=c["seed"], style=p["style"], workers=workers, progress=progress, **views)
    held = extract(work / "calibration", work / "calibration-store", every=p["every"], workers=workers,
                   progress=progress, **features)
    rows = np.arange(len(held))
    model.calibrate_descriptors(held.per_view(rows), held.labels(p["task"]), held.globals(rows))
    model.save(out)
    record = {"command": "python -m dbn3d.pretrained_model --build", "params": p, "dbn3d": __version__,
              "generator_version": GENERATOR_VERSION, "n_views": len(store),
              "n_descriptors": int(model.n_descriptors_fit_), "seconds": round(time.perf_counter() - t, 1),
              "sha256": {f.name: file_sha256(f) for f in sorted(out.iterdir()) if f.name != "BUILD.json"}}
    (out / "BUILD.json").write_text(json.dumps(record, indent=1) + "\n")
    return record


def _main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m dbn3d.pretrained_model", description=__doc__.split("\n\n")[0])
    parser.add_argument("--build", action="store_true", help="rebuild the shipped model")
    parser.add_argument("--work", default="pretrained-work", help="folder for the generated data and features")
    parser.add_argument("--out", default=None, help="where to write it (default: the package's folder)")
    args = parser.parse_args(argv)
    if not args.build:
        print(pretrained_path())
        return 0
    record = build(Path(args.work), Path(args.out) if args.out else None)
    print(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(_main())
