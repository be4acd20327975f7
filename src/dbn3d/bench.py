"""Benchmarks side by side with PCL (through shared/tools/pclref), reported as ratios.

Used by ``benchmarks/*.py``, ``make bench`` and ``dbn3d bench``. PCL's numbers come from
pclref's ``timings.json`` in the same run; where pclref is not built, only dbn3d's times are
printed. Times are medians of several runs; ratios below 1 mean dbn3d is faster.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .report import md_table

SOURCE_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = SOURCE_ROOT / "tests" / "data"
# the five real Washington PCDs of tests/data, smallest first
SAMPLE_PCDS = ("cell_phone_1_1_1", "calculator_1_4_214", "bowl_2_1_1", "notebook_1_1_1", "food_bag_1_1_1")


def pclref_binary() -> str | None:
    """The pclref executable: $DBN3D_PCLREF, ~/.cache/pclref/pclref, or pclref on PATH."""
    for candidate in (os.environ.get("DBN3D_PCLREF"), str(Path.home() / ".cache/pclref/pclref"),
                      shutil.which("pclref")):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def run_pclref(cloud: Path, *args: str) -> dict:
    """Run pclref once on ``cloud`` and return its timings.json."""
    binary = pclref_binary()
    if binary is None:
        raise RuntimeError("pclref is not built (see shared/tools/pclref/README.md)")
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([binary, str(cloud), "-o", out, "--no-descriptor-csv", *args], check=True,
                       capture_output=True)
        return json.loads((Path(out) / "timings.json").read_text())


def median_ms(fn, repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


# ----------------------------------------------------------------------------- SHOT
def bench_shot(data: Path = DEFAULT_DATA, repeats: int = 3, threads=(1, 2)) -> str:
    """SHOT and CSHOT on milk_color: all points at r = 0.02 and 0.05, SIFT keypoints at 0.05.

    Both sides are timed from given normals (radius 0.01) to descriptors, frames included
    (PCL's SHOTEstimation computes its frames inside ``compute()``; so does dbn3d here).
    """
    import numba

    from . import cshot, estimate_normals, read_cloud, shot, shot_lrf
    from .search import RadiusSearch

    path = Path(data) / "pcl" / "milk_color.pcd"
    cloud = read_cloud(path)
    normals = estimate_normals(cloud, 0.01)[0]
    sift_ref = np.load(Path(data) / "pclref" / "milk_color_r0.05_sift.npz")
    sift_kps = sift_ref["keypoints"][:, :3].astype(np.float32)
    sift_rgb = cloud.rgb[sift_ref["keypoints"][:, 4].astype(int)]
    have_pcl = pclref_binary() is not None
    configs = [("all 13,704 points", 0.02, cloud.xyz, cloud.rgb, ["--all-points"]),
               ("all 13,704 points", 0.05, cloud.xyz, cloud.rgb, ["--all-points"]),
               ("72 SIFT keypoints", 0.05, sift_kps, sift_rgb, [])]
    rows = []
    for n_threads in threads:
        numba.set_num_threads(n_threads)
        for label, radius, kps, kp_rgb, pcl_args in configs:

            def run_shot(radius=radius, kps=kps):
                search = RadiusSearch(cloud.xyz, radius)
                shot(cloud, kps, radius, normals=normals, lrf=shot_lrf(cloud, kps, radius, search=search), search=search)

            def run_cshot(radius=radius, kps=kps, kp_rgb=kp_rgb):
                search = RadiusSearch(cloud.xyz, radius)
                cshot(cloud, kps, radius, normals=normals, lrf=shot_lrf(cloud, kps, radius, search=search),
                      keypoint_rgb=kp_rgb, search=search)

            ours = {"SHOT": median_ms(run_shot, repeats), "CSHOT": median_ms(run_cshot, repeats)}
            pcl = {}
            if have_pcl:
                runs = [run_pclref(path, "--normal-radius", "0.01", "--support-radius", str(radius),
                                   "--threads", str(n_threads), *pcl_args) for _ in range(repeats)]
                pcl = {"SHOT": statistics.median(r["shot_ms"] for r in runs),
                       "CSHOT": statistics.median(r["cshot_ms"] for r in runs)}
            for desc in ("SHOT", "CSHOT"):
                row = {"descriptor": desc, "keypoints": label, "radius": radius, "threads": n_threads,
                       "dbn3d ms": f"{ours[desc]:.0f}"}
                if pcl:
                    row.update({"PCL ms": f"{pcl[desc]:.0f}", "dbn3d / PCL": f"{ours[desc] / pcl[desc]:.2f}"})
                rows.append(row)
    cols = ["descriptor", "keypoints", "radius", "threads", "dbn3d ms"] + (["PCL ms", "dbn3d / PCL"] if have_pcl else [])
    text = f"### SHOT / CSHOT vs PCL 1.13 (milk_color.pcd, median of {repeats})\n\n" + md_table(rows, cols)
    text += "\n\n" + compile_times()
    return text


def compile_times() -> str:
    """First-call cost in a fresh process: with an empty numba cache (compile) and with the cache."""
    code = ("import time, numpy as np; t=time.perf_counter(); import dbn3d; "
            "c=dbn3d.PointCloud(np.random.default_rng(0).random((500,3)), rgb=np.zeros((500,3),np.uint8)); "
            "n=dbn3d.estimate_normals(c,0.2)[0]; dbn3d.shot(c,c.xyz[:5],0.3,normals=n); "
            "dbn3d.cshot(c,c.xyz[:5],0.3,normals=n); print(time.perf_counter()-t)")
    out = []
    with tempfile.TemporaryDirectory() as cache:
        for label in ("empty cache (compile)", "warm cache"):
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
            out.append(f"{label}: {float(res.stdout.strip()):.1f} s")
    return "First call of normals + SHOT + CSHOT in a new process (import included): " + "; ".join(out)


# ------------------------------------------------------------------------------- IO
def bench_io(data: Path = DEFAULT_DATA, repeats: int = 7) -> str:
    """read_cloud against PCL's loadPCDFile + fromPCLPointCloud2 (pclref's load_ms)."""
    from . import read_cloud

    files = [
        ("milk_cartoon_all_small_clorox.pcd (640x480, binary_compressed)", Path(data) / "pcl" / "milk_cartoon_all_small_clorox.pcd"),
        ("food_bag_1_1_1.pcd (16,953 pts, ascii, Washington)", Path(data) / "washington" / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd"),
        ("notebook_1_1_1.pcd (13,941 pts, ascii, Washington)", Path(data) / "washington" / "rgbd-dataset_pcd_ascii" / "notebook_1_1_1.pcd"),
        ("cturtle.pcd (167,198 pts, binary_compressed)", Path(data) / "pcl" / "cturtle.pcd"),
    ]
    have_pcl = pclref_binary() is not None
    rows = []
    for label, path in files:
        ours = median_ms(lambda p=path: read_cloud(p), repeats)
        row = {"file": label, "dbn3d ms": f"{ours:.1f}"}
        if have_pcl:
            pcl = statistics.median(run_pclref(path, "--keypoints-only", "--sift-min-scale", "1")["load_ms"]
                                    for _ in range(repeats))
            row.update({"PCL ms": f"{pcl:.1f}", "dbn3d / PCL": f"{ours / pcl:.2f}"})
        rows.append(row)
    cols = ["file", "dbn3d ms"] + (["PCL ms", "dbn3d / PCL"] if have_pcl else [])
    return f"### read_cloud vs PCL loadPCDFile (median of {repeats})\n\n" + md_table(rows, cols)


# ----------------------------------------------------------------------------- SIFT
def bench_sift(data: Path = DEFAULT_DATA, repeats: int = 5, threads=(1, 2)) -> str:
    """sift_keypoints against PCL's SIFTKeypoint (single-threaded in PCL) on the same clouds."""
    import numba

    from . import read_cloud, sift_keypoints

    cases = [
        ("milk_color.pcd (13,704 pts, rgb)", Path(data) / "pcl" / "milk_color.pcd", (0.005, 6, 4, 0.005)),
        ("cturtle.pcd (167,198 pts, intensity)", Path(data) / "pcl" / "cturtle.pcd", (0.02, 5, 3, 0.03)),
        ("food_bag_1_1_1.pcd (16,953 pts, Washington)",
         Path(data) / "washington" / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd", (0.003, 4, 3, 0.005)),
    ]
    have_pcl = pclref_binary() is not None
    rows = []
    for label, path, (scale, octaves, scales, contrast) in cases:
        cloud = read_cloud(path)
        pcl = None
        if have_pcl:
            pcl = statistics.median(
                run_pclref(path, "--keypoints-only", "--sift-min-scale", str(scale), "--sift-octaves", str(octaves),
                           "--sift-scales", str(scales), "--sift-min-contrast", str(contrast))["keypoints_ms"]
                for _ in range(repeats))
        for n_threads in threads:
            numba.set_num_threads(n_threads)
            ours = median_ms(lambda c=cloud, p=(scale, octaves, scales, contrast): sift_keypoints(
                c, min_scale=p[0], n_octaves=p[1], n_scales_per_octave=p[2], min_contrast=p[3]), repeats)
            row = {"cloud": label, "threads": n_threads, "dbn3d ms": f"{ours:.0f}"}
            if pcl:
                row.update({"PCL ms (1 thread)": f"{pcl:.0f}", "dbn3d / PCL": f"{ours / pcl:.2f}"})
            rows.append(row)
    cols = ["cloud", "threads", "dbn3d ms"] + (["PCL ms (1 thread)", "dbn3d / PCL"] if have_pcl else [])
    return f"### SIFT keypoints vs PCL 1.13 SIFTKeypoint (median of {repeats})\n\n" + md_table(rows, cols)


# ------------------------------------------------------------------------------ DBN
def _product_sequence(plan, steps: int):
    """A function running ``steps`` times the matrix products ``out = a @ b`` of one training
    step, ``plan`` a list of (a, b, out) tensors laid out as training lays them out (views of
    the same buffers, shared weights, outputs feeding the next product): the machine's own
    matmul time for one epoch's products and nothing else (no activations, sampling or
    updates)."""
    import torch

    def run():
        for _ in range(steps):
            for a, b, out in plan:
                torch.mm(a, b, out=out)
    return run


def _rbm_products(batch: int, d: int, h: int):
    """CD-1's products: E[h|v0] = v0 W, E[v|h0] = h0 W^T, E[h|v1] = v1 W, G = [v0; v1]^T [h0; h1]."""
    import torch

    gen = torch.Generator().manual_seed(0)
    V, H = torch.rand(2 * batch, d, generator=gen), torch.rand(2 * batch, h, generator=gen)
    S, W, G = torch.rand(batch, h, generator=gen), torch.randn(d, h, generator=gen), torch.empty(d, h)
    return [(V[:batch], W, H[:batch]), (S, W.T, V[batch:]), (V[batch:], W, H[batch:]), (V.T, H, G)]


def _mlp_products(batch: int, d: int, sizes=(600, 600), n_out: int = 10):
    """Forward x W1, a1 W2, a2 W3; backward dW3 = a2^T g3, g2 = g3 W3^T, dW2 = a1^T g2,
    g1 = g2 W2^T, dW1 = x^T g1 (no gradient of the input)."""
    import torch

    gen = torch.Generator().manual_seed(0)
    dims = [d, *sizes, n_out]
    weights = [torch.randn(a, b, generator=gen) * 0.01 for a, b in zip(dims[:-1], dims[1:], strict=True)]
    acts = [torch.rand(batch, k, generator=gen) for k in dims]  # x, a1, a2, logits
    grads = [torch.rand(batch, k, generator=gen) for k in dims]  # g0 unused, g1, g2, g3
    dws = [torch.empty_like(w) for w in weights]
    plan = [(acts[i], weights[i], acts[i + 1]) for i in range(len(weights))]
    for i in range(len(weights) - 1, -1, -1):
        plan.append((acts[i].T, grads[i + 1], dws[i]))
        if i:
            plan.append((grads[i + 1], weights[i].T, grads[i]))
    return plan


def _interleaved_medians(fns: dict, repeats: int) -> dict:
    """Median ms of each function, measured in rounds (one call of each per round) so that the
    machine's drifts hit all of them alike; one warm-up round first."""
    times = {k: [] for k in fns}
    for round_ in range(repeats + 1):
        for key, fn in fns.items():
            start = time.perf_counter()
            fn()
            if round_:
                times[key].append((time.perf_counter() - start) * 1e3)
    return {k: statistics.median(v) for k, v in times.items()}


def bench_dbn(data: Path = DEFAULT_DATA, repeats: int = 5) -> str:
    """(a) RBM CD-1 throughput 1344 -> 600 vs scikit-learn's BernoulliRBM, (b) GFLOP/s vs the
    machine's matmul rate for the same products, (c) fine-tuning throughput vs MLPClassifier
    (600, 600). All three timings of a row are interleaved, round by round, in one run."""
    import warnings

    import torch
    from sklearn.neural_network import BernoulliRBM, MLPClassifier

    from .learn import RBM, DBNClassifier

    rng = np.random.default_rng(0)
    n, d, h = 8192, 1344, 600
    X = rng.random((n, d), dtype=np.float32)
    y = rng.integers(0, 10, n)
    rows = []

    def row(stage, t_ours, t_theirs, t_mm, flops):
        ours_gf = flops / (t_ours * 1e-3) / 1e9
        mm_gf = flops / (t_mm * 1e-3) / 1e9
        return {"stage": stage, "dbn3d samples/s": f"{n / t_ours * 1e3:,.0f}",
                "scikit-learn samples/s": f"{n / t_theirs * 1e3:,.0f}", "speed-up": f"{t_theirs / t_ours:.2f}",
                "dbn3d GFLOP/s": f"{ours_gf:.0f}", "matmul GFLOP/s": f"{mm_gf:.0f}",
                "of matmul rate": f"{ours_gf / mm_gf:.0%}"}

    for batch in (64, 256):
        ours = RBM(h, batch_size=batch, epochs=1, learning_rate=0.01, random_state=0, device="cpu")
        theirs = BernoulliRBM(n_components=h, batch_size=batch, n_iter=1, learning_rate=0.01, random_state=0)
        # one CD-1 step: v0 W, h0 W^T, v1 W and the gradient [v0; v1]^T [h0; -h1]
        products = _product_sequence(_rbm_products(batch, d, h), n // batch)
        t = _interleaved_medians({"ours": lambda o=ours: o.fit(X), "theirs": lambda t=theirs: t.fit(X),
                                  "mm": products}, repeats)
        flops = n * (3 * 2 * d * h) + n * 2 * 2 * d * h
        rows.append(row(f"RBM pre-training, CD-1, batch {batch} (vs BernoulliRBM)", t["ours"], t["theirs"], t["mm"],
                        flops))
    for batch in (64, 256):
        ours = DBNClassifier((600, 600), epochs=1, pretrain_epochs=0, batch_size=batch, random_state=0,
                             device="cpu", standardize=False, input_dropout=0.0)
        mlp = MLPClassifier((600, 600), solver="sgd", batch_size=batch, max_iter=1, learning_rate_init=0.01,
                            momentum=0.9, nesterovs_momentum=True, random_state=0)

        def fit_mlp(m=mlp):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # one epoch: sklearn warns that it did not converge
                m.fit(X, y)
        # forward x W1, a1 W2, a2 W3; backward dW3, g2, dW2, g1, dW1 (no input gradient)
        products = _product_sequence(_mlp_products(batch, d), n // batch)
        t = _interleaved_medians({"ours": lambda o=ours: o.fit(X, y), "theirs": fit_mlp, "mm": products}, repeats)
        fwd = 2 * (d * 600 + 600 * 600 + 600 * 10)
        flops = n * (fwd * 3 - 2 * d * 600)
        rows.append(row(f"fine-tuning (600, 600), batch {batch} (vs MLPClassifier)", t["ours"], t["theirs"],
                        t["mm"], flops))
    cols = ["stage", "dbn3d samples/s", "scikit-learn samples/s", "speed-up", "dbn3d GFLOP/s", "matmul GFLOP/s",
            "of matmul rate"]
    return (f"### DBN training vs scikit-learn (1344 inputs, 8,192 samples, float32, {torch.get_num_threads()} threads,"
            f" median of {repeats}, interleaved; matmul = the same products alone, back to back)\n\n"
            + md_table(rows, cols))


# -------------------------------------------------------------------------- predict
def bench_predict(data: Path = DEFAULT_DATA, repeats: int = 5) -> str:
    """End-to-end prediction latency per view (normals, SIFT, CSHOT, DBN 600-600 + aggregation) on
    real Washington views, beside PCL's time for the same normals + SIFT + CSHOT (pclref, 1 thread)."""
    import torch

    from . import read_cloud
    from .description import DEFAULT_SIFT, DEFAULT_SUPPORT_RADIUS
    from .learn import DBNClassifier
    from .pipeline import Recognizer

    rng = np.random.default_rng(0)
    clf = DBNClassifier.paper(verbose=0, epochs=1, pretrain_epochs=0, random_state=0)
    clf.fit(rng.random((640, 1344), dtype=np.float32), np.arange(640) % 10)  # timing only: the size matters
    model = Recognizer(classifier=clf, fusion="local")
    model.classifier_, model.classes_ = clf, clf.classes_
    folder = Path(data) / "washington" / "rgbd-dataset_pcd_ascii"
    have_pcl = pclref_binary() is not None
    rows = []
    for name in SAMPLE_PCDS:
        path = folder / f"{name}.pcd"
        cloud = read_cloud(path)
        stages = {k: [] for k in ("normals", "keypoints", "descriptors", "classifier", "total")}
        for i in range(repeats + 1):
            t0 = time.perf_counter()
            desc = model.describe(cloud)
            t = time.perf_counter()
            model.proba_from_descriptors([desc.descriptors])
            t_cls = time.perf_counter() - t
            if i == 0:
                continue  # warm-up (first call: cache load, torch start-up)
            for k in ("normals", "keypoints", "descriptors"):
                stages[k].append(desc.seconds[k] * 1e3)
            stages["classifier"].append(t_cls * 1e3)
            stages["total"].append((time.perf_counter() - t0) * 1e3)
        med = {k: statistics.median(v) for k, v in stages.items()}
        row = {"view": f"{name} ({len(cloud):,} pts, {desc.n_keypoints} kp)",
               **{f"{k} ms": f"{v:.1f}" for k, v in med.items()}}
        if have_pcl:
            runs = [run_pclref(path, "--normal-radius", "0.01", "--support-radius", str(DEFAULT_SUPPORT_RADIUS),
                               "--sift-min-scale", str(DEFAULT_SIFT["min_scale"]),
                               "--sift-octaves", str(DEFAULT_SIFT["n_octaves"]),
                               "--sift-scales", str(DEFAULT_SIFT["n_scales_per_octave"]),
                               "--sift-min-contrast", str(DEFAULT_SIFT["min_contrast"])) for _ in range(repeats)]
            pcl = statistics.median(r["normals_ms"] + r["keypoints_ms"] + r["cshot_ms"] for r in runs)
            row.update({"PCL features ms": f"{pcl:.1f}", "dbn3d total / PCL": f"{med['total'] / pcl:.2f}"})
        rows.append(row)
    cols = ["view", "normals ms", "keypoints ms", "descriptors ms", "classifier ms", "total ms"]
    cols += ["PCL features ms", "dbn3d total / PCL"] if have_pcl else []
    return (f"### End-to-end prediction per view (CSHOT r={DEFAULT_SUPPORT_RADIUS}, DBN 600-600, {torch.get_num_threads()} threads; "
            f"median of {repeats}) vs PCL normals + SIFT + CSHOT (1 thread)\n\n" + md_table(rows, cols))


# --------------------------------------------------------------------------- global
def bench_global(data: Path = DEFAULT_DATA, repeats: int = 7) -> str:
    """Whole-view descriptors on the five real Washington PCDs: the cost of each beside the
    local pipeline's (normals + SIFT + CSHOT, the Recognizer's defaults), and VFH against PCL's
    ``VFHEstimation`` (pclref ``--vfh``, 1 thread, from given normals on both sides)."""
    from .description import describe
    from .features import GLOBAL_DESCRIPTORS
    from .io import read_cloud
    from .normals import estimate_normals

    folder = Path(data) / "washington" / "rgbd-dataset_pcd_ascii"
    have_pcl = pclref_binary() is not None
    rows = []
    for name in SAMPLE_PCDS:
        path = folder / f"{name}.pcd"
        cloud = read_cloud(path)
        normals = estimate_normals(cloud, 0.01)[0]
        local = median_ms(lambda c=cloud: describe(c), repeats)
        row = {"view": f"{name} ({len(cloud):,} pts)", "local ms": f"{local:.1f}"}
        for key, entry in GLOBAL_DESCRIPTORS.items():
            t = median_ms(lambda c=cloud, e=entry, n=normals: e.function(c, n), repeats)
            row[f"{key} ms"] = f"{t:.2f}"
            row[f"{key} / local"] = f"{t / local:.3f}"
            if key == "vfh" and have_pcl:
                pcl = statistics.median(run_pclref(path, "--normal-radius", "0.01", "--vfh", "--keypoints-only",
                                                   "--threads", "1")["vfh_ms"] for _ in range(repeats))
                row.update({"PCL vfh ms": f"{pcl:.2f}", "vfh / PCL": f"{t / pcl:.2f}"})
        rows.append(row)
    cols = ["view", "local ms"] + [c for k in GLOBAL_DESCRIPTORS for c in (f"{k} ms", f"{k} / local")]
    cols += ["PCL vfh ms", "vfh / PCL"] if have_pcl else []
    return (f"### Whole-view descriptors beside the local pipeline (median of {repeats}; numba threads "
            f"{_numba_threads()})\n\n" + md_table(rows, cols))


def _numba_threads() -> int:
    import numba

    return numba.get_num_threads()


def bench_fpfh(data: Path = DEFAULT_DATA, repeats: int = 3, threads=(1, 2)) -> str:
    """FPFH against PCL's FPFHEstimationOMP at equal threads, from the same given normals
    (PCL's own, radius 0.01) and keypoints (PCL's SIFT keypoints, or every point): milk_color at
    r = 0.03 (72 keypoints) and r = 0.02 (every point), the real food_bag view at r = 0.03."""
    import numba

    from . import PointCloud, read_cloud
    from .features import fpfh

    cases = [("milk_color.pcd", Path(data) / "pcl" / "milk_color.pcd", "fpfh_milk_color_r0.03_sift", []),
             ("milk_color.pcd", Path(data) / "pcl" / "milk_color.pcd", "fpfh_milk_color_r0.02_all", ["--all-points"]),
             ("food_bag_1_1_1.pcd", Path(data) / "washington" / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd",
              "fpfh_food_bag_r0.03_sift", [])]
    have_pcl = pclref_binary() is not None
    o3d = _open3d()
    rows = []
    for n_threads in threads:
        numba.set_num_threads(n_threads)
        for label, path, fixture, pcl_args in cases:
            ref = np.load(Path(data) / "pclref" / f"{fixture}.npz")
            radius = json.loads(str(ref["meta"]))["radius"]
            cloud = read_cloud(path)
            normals = ref["normals"].astype(np.float32)
            kps = cloud.xyz if pcl_args else ref["keypoints"].astype(np.float32)
            surface = PointCloud(cloud.xyz)
            ours = median_ms(lambda s=surface, k=kps, r=radius, n=normals: fpfh(s, k, r, normals=n), repeats)
            row = {"cloud": label, "keypoints": f"{len(kps):,}" + (" (all)" if pcl_args else " SIFT"),
                   "radius": radius, "threads": n_threads, "dbn3d ms": f"{ours:.0f}"}
            if have_pcl:
                pcl = statistics.median(run_pclref(path, "--normal-radius", "0.01", "--fpfh", str(radius),
                                                   "--threads", str(n_threads), "--no-descriptor-csv",
                                                   *pcl_args)["fpfh_ms"] for _ in range(repeats))
                row.update({"PCL ms": f"{pcl:.0f}", "dbn3d / PCL": f"{ours / pcl:.2f}"})
            if o3d is not None and pcl_args and n_threads == _cores():  # Open3D describes every point, on all cores
                pcd = _open3d_cloud(o3d, cloud.xyz, normals)
                param = o3d.geometry.KDTreeSearchParamRadius(radius)
                theirs = median_ms(lambda p=pcd, q=param: o3d.pipelines.registration.compute_fpfh_feature(p, q),
                                   repeats)
                row.update({"Open3D ms": f"{theirs:.0f}", "dbn3d / Open3D": f"{ours / theirs:.2f}"})
            rows.append(row)
    cols = ["cloud", "keypoints", "radius", "threads", "dbn3d ms"] + (["PCL ms", "dbn3d / PCL"] if have_pcl else [])
    cols += ["Open3D ms", "dbn3d / Open3D"] if o3d is not None else []
    return (f"### FPFH vs PCL 1.13 FPFHEstimationOMP and Open3D {getattr(o3d, '__version__', '(not installed)')} "
            f"compute_fpfh_feature (median of {repeats})\n\nOpen3D computes every point's FPFH (no keypoint "
            "subset) on all cores, so it is timed on the every-point rows at that thread count. Its numbers "
            "are not PCL's (each histogram sums to 200, not 100).\n\n" + md_table(rows, cols))


def _open3d():
    try:
        import open3d
    except ImportError:
        return None
    return open3d


def _cores() -> int:
    import os

    return os.cpu_count() or 1


def _open3d_cloud(o3d, xyz, normals=None):
    """An Open3D cloud of the finite points (with their normals)."""
    ok = np.isfinite(xyz).all(axis=1)
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(xyz[ok].astype(np.float64))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.nan_to_num(normals[ok]).astype(np.float64))
    return pcd


def bench_normals(data: Path = DEFAULT_DATA, repeats: int = 5, radius: float = 0.01) -> str:
    """Normals (radius 0.01) against PCL's NormalEstimationOMP (pclref, same threads) and Open3D's
    ``estimate_normals`` (KDTreeSearchParamRadius, all cores), on PCL's milk_color and the real
    Washington views, in one run."""
    import numba

    from . import read_cloud
    from .normals import estimate_normals

    o3d = _open3d()
    have_pcl = pclref_binary() is not None
    paths = [Path(data) / "pcl" / "milk_color.pcd"] + [Path(data) / "washington" / "rgbd-dataset_pcd_ascii" / f"{n}.pcd"
                                                      for n in ("food_bag_1_1_1", "notebook_1_1_1", "bowl_2_1_1")]
    rows = []
    for n_threads in sorted({1, _cores()}):
        numba.set_num_threads(n_threads)
        for path in paths:
            cloud = read_cloud(path)
            ours = median_ms(lambda c=cloud: estimate_normals(c, radius), repeats)
            row = {"cloud": f"{path.name} ({len(cloud):,} pts)", "threads": n_threads, "dbn3d ms": f"{ours:.1f}"}
            if have_pcl:
                pcl = statistics.median(run_pclref(path, "--normal-radius", str(radius), "--keypoints-only",
                                                   "--threads", str(n_threads))["normals_ms"] for _ in range(repeats))
                row.update({"PCL ms": f"{pcl:.1f}", "dbn3d / PCL": f"{ours / pcl:.2f}"})
            if o3d is not None and n_threads == _cores():
                pcd = _open3d_cloud(o3d, cloud.xyz)
                param = o3d.geometry.KDTreeSearchParamRadius(radius)
                theirs = median_ms(lambda p=pcd, q=param: p.estimate_normals(q), repeats)
                row.update({"Open3D ms": f"{theirs:.1f}", "dbn3d / Open3D": f"{ours / theirs:.2f}"})
            rows.append(row)
    numba.set_num_threads(_cores())
    cols = ["cloud", "threads", "dbn3d ms"] + (["PCL ms", "dbn3d / PCL"] if have_pcl else [])
    cols += ["Open3D ms", "dbn3d / Open3D"] if o3d is not None else []
    return (f"### Normals (r = {radius} m) vs PCL 1.13 NormalEstimationOMP and Open3D "
            f"{getattr(o3d, '__version__', '(not installed)')} estimate_normals (median of {repeats})\n\n"
            "Open3D runs on all cores (its OpenMP pool is fixed at import), so it is timed on the all-core rows.\n\n"
            + md_table(rows, cols))


def bench_scene(data: Path = DEFAULT_DATA, repeats: int = 3, model=None) -> str:
    """The scene step on the real RGB-D Scenes frames (640x480, tests/data/rgbd-scenes): where the
    time of a frame goes, per stage, with the shipped model (or ``model``, a fitted Recognizer or a
    saved model's folder), as ``dbn3d scene`` runs it; then the same frames with the cascade off
    (every object's keypoints consulted), and the objects whose label differs. Median over
    ``repeats`` runs of each frame."""
    from .datasets.scenes import scan_scenes
    from .pipeline import Recognizer
    from .scene import SceneParams, read_frame, recognize_scene

    if model is None or str(model) == "pretrained":  # the shipped model, as the CLI names it
        from .pretrained_model import pretrained

        model = pretrained()
    elif not hasattr(model, "classes_"):
        model = Recognizer.load(model)
    records = scan_scenes(Path(data) / "rgbd-scenes")
    frames = [(r, read_frame(r.rgb)) for r in records]
    recognize_scene(frames[0][1], model)  # compile and warm up
    o3d, params, exhaustive = _open3d(), SceneParams(), SceneParams(cascade=None)
    stages = ["read", "plane", "table", "clusters", "describe", "classify", "total"]
    cascade = params.cascade_of(model)
    rows, off_ms, differ, n_objects = [], [], 0, 0
    for rec, frame in frames:
        runs = []
        for _ in range(repeats):
            t = time.perf_counter()
            read_frame(rec.rgb)
            read = time.perf_counter() - t
            result = recognize_scene(frame, model, params=params)
            runs.append({"read": read, **result.seconds, "total": read + result.seconds["total"]})
        med = {k: statistics.median(r[k] for r in runs) * 1000 for k in stages}
        row = {"frame": f"{rec.name} ({len(frame.cloud):,} pts, {len(result.objects)} objects)",
               **{f"{k} ms": f"{med[k]:.0f}" for k in stages}, "frames/s": f"{1000 / med['total']:.1f}",
               "keypoints": f"{sum(o.keypoints for o in result.objects)} of {len(result.objects)}"}
        if o3d is not None:  # the segmentation stages, Open3D's way, on the same points
            row.update(_open3d_segmentation(o3d, frame, result, params, repeats))
        rows.append(row)
        full = [recognize_scene(frame, model, params=exhaustive) for _ in range(repeats)]
        off_ms.append(statistics.median(med["read"] + r.seconds["total"] * 1000 for r in full))
        differ += sum(a.label != b.label for a, b in zip(result.objects, full[0].objects, strict=True))
        n_objects += len(result.objects)
    mean = {k: np.mean([float(r[f"{k} ms"]) for r in rows]) for k in stages}
    rows.append({"frame": "**mean**", **{f"{k} ms": f"{mean[k]:.0f}" for k in stages},
                 "frames/s": f"{1000 / mean['total']:.1f}",
                 "keypoints": f"{sum(int(r['keypoints'].split()[0]) for r in rows)} of {n_objects}",
                 **({k: f"{np.mean([float(r[k]) for r in rows]):.0f}" for k in O3D_SCENE_COLUMNS} if o3d else {})})
    return (f"### Scene step per 640x480 frame (median of {repeats}; numba threads {_numba_threads()})\n\n"
            "read: both PNGs to a cloud; plane: RANSAC; table: hull and the points above it; clusters: "
            "Euclidean clusters split at depth edges; describe: each object's whole view, then normals + SIFT + "
            f"the local descriptors of the objects the whole view is unsure of (cascade {'off' if cascade is None else f'{cascade:g}'}; "
            "keypoints: of how many objects); classify: the two experts, fused."
            + (f" Open3D {o3d.__version__}, same run: `segment_plane` (the same inlier distance and "
               "iterations) on the whole frame, and `cluster_dbscan` (eps = the cluster tolerance, one "
               "point a core: Euclidean clustering) on the points of the objects dbn3d found."
               if o3d is not None else " (Open3D not installed: no peer columns.)") + "\n\n"
            + md_table(rows, ["frame"] + [f"{k} ms" for k in stages] + ["frames/s", "keypoints"]
                       + (O3D_SCENE_COLUMNS if o3d is not None else []))
            + f"\n\nThe cascade off (every object's keypoints): {np.mean(off_ms):.0f} ms a frame, "
              f"{1000 / np.mean(off_ms):.1f} frames/s; objects labelled otherwise: {differ} of {n_objects}.\n")


O3D_SCENE_COLUMNS = ["Open3D plane ms", "Open3D clusters ms"]


def _open3d_segmentation(o3d, frame, result, params, repeats) -> dict:
    """Open3D's plane and clustering times (ms, median of ``repeats``) on the frame of ``result``."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(frame.cloud.xyz.astype(np.float64)))
    members = np.concatenate([o.indices for o in result.objects]) if result.objects else np.zeros(0, int)
    above = pcd.select_by_index(members.tolist())
    plane = median_ms(lambda: pcd.segment_plane(distance_threshold=params.plane_threshold, ransac_n=3,
                                                num_iterations=params.plane_iterations), repeats)
    clusters = median_ms(lambda: above.cluster_dbscan(eps=params.cluster_tolerance, min_points=1), repeats)
    return {"Open3D plane ms": f"{plane:.0f}", "Open3D clusters ms": f"{clusters:.0f}"}


BENCHMARKS = {"io": bench_io, "sift": bench_sift, "shot": bench_shot, "dbn": bench_dbn, "predict": bench_predict,
              "global": bench_global, "fpfh": bench_fpfh, "scene": bench_scene, "normals": bench_normals}
