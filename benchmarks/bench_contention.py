"""Beside another job: DBN training and the scene step while other processes keep cores busy.

    python benchmarks/bench_contention.py [--rounds 3]

A robot's computer runs other processes beside dbn3d. Each row runs the work in a fresh process
with ``dbn3d.set_threads(N)`` (``--threads N``: numba's kernels and torch on N threads) alone, beside
one busy single-threaded process, and beside as many busy threads as the machine has cores (a
numpy matrix product in a loop, its BLAS on that many threads). The work:

* **DBN training**: ``DBNClassifier()`` (two layers of 600) on 8,192 samples of 1,344 inputs
  (CSHOT's width), 2 pre-training epochs a layer and 2 fine-tuning epochs; seconds.
* **scene step**: ``recognize_scene`` with the shipped model on the 5 real frames of
  ``tests/data/rgbd-scenes`` (read included); ms a frame, the mean over the frames of each frame's
  median of ``--rounds``.

The median over ``--rounds`` runs of each cell (DBN), one run's medians (scene).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
FRAMES = HERE.parent / "tests" / "data" / "rgbd-scenes"


def _busy(threads: int, seconds: float):
    """A process that keeps ``threads`` cores busy for ``seconds`` (a numpy matrix product loop)."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS=str(threads),
               MKL_NUM_THREADS=str(threads))
    code = ("import numpy as np, time\na = np.random.rand(600, 600)\nt = time.time()\n"
            f"while time.time() - t < {seconds}: a @ a\n")
    return subprocess.Popen([sys.executable, "-c", code], env=env)


def _child(work: str, threads: int, rounds: int) -> float:
    from dbn3d import set_threads

    set_threads(threads)
    if work == "dbn":
        import numpy as np

        from dbn3d.learn import DBNClassifier

        rng = np.random.default_rng(0)
        y = rng.integers(0, 10, 8192)
        X = rng.random((8192, 1344), dtype=np.float32) + 0.1 * y[:, None].astype(np.float32)
        times = []
        for _ in range(rounds):
            t = time.perf_counter()
            DBNClassifier(epochs=2, pretrain_epochs=2, random_state=0, device="cpu", verbose=0).fit(X, y)
            times.append(time.perf_counter() - t)
        return float(np.median(times))
    import numpy as np

    import dbn3d
    from dbn3d.datasets.scenes import scan_scenes
    from dbn3d.scene import read_frame, recognize_scene

    model = dbn3d.pretrained()
    records = list(scan_scenes(FRAMES))
    recognize_scene(read_frame(records[0].rgb), model)  # compiled and warm
    per_frame = []
    for record in records:
        times = []
        for _ in range(rounds):
            t = time.perf_counter()
            recognize_scene(read_frame(record.rgb), model)
            times.append(time.perf_counter() - t)
        per_frame.append(np.median(times))
    return 1000.0 * float(np.mean(per_frame))


def _run(work: str, threads: int, rounds: int, beside: int) -> float:
    busy = _busy(beside, 600) if beside else None
    try:
        time.sleep(0.5 if busy else 0)
        out = subprocess.run([sys.executable, __file__, "--child", work, "--threads", str(threads),
                              "--rounds", str(rounds)], check=True, capture_output=True, text=True).stdout
    finally:
        if busy:
            busy.kill()
            busy.wait()
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--child", choices=("dbn", "scene"), help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child, args.threads, args.rounds)))
        return 0
    cores = os.cpu_count() or 1
    besides = [(0, "alone"), (1, "beside 1 busy thread"), (cores, f"beside {cores} busy threads")]
    print(f"{cores} cores; each cell a fresh process with --threads N\n")
    print("| work | --threads | " + " | ".join(name for _, name in besides) + " |")
    print("|---|---|" + "---|" * len(besides))
    for work, unit in (("dbn", "s"), ("scene", "ms a frame")):
        for threads in sorted({1, cores}, reverse=True):
            cells = [_run(work, threads, args.rounds, beside) for beside, _ in besides]
            fmt = (lambda v: f"{v:.1f}") if work == "dbn" else (lambda v: f"{v:.0f}")
            print(f"| {'DBN training' if work == 'dbn' else 'scene step'} ({unit}) | {threads} | "
                  + " | ".join(fmt(v) for v in cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
