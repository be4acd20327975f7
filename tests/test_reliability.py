"""Faults a real user meets, through the command line: read-only and unusable outputs on every
write path, an unreachable scheduler, locks, memory, caches and malformed inputs.

Each asserts one line ``dbn3d: error: <path>: <problem>``, exit code 2, no traceback and no
temporary file left behind."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import (
    WASHINGTON,
    classifier_file,
    lock_held_by_another_process,
    main_as_unprivileged_user,
)
from dbn3d import DBNClassifier
from dbn3d.cli import main
from dbn3d.datasets.synthetic import generate
from dbn3d.datasets.washington import load_view, scan
from dbn3d.errors import Dbn3dWarning
from dbn3d.pipeline import Recognizer
from dbn3d.store import StoreError, extract

PCD = WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd"
CROPS = WASHINGTON / "rgbd-dataset"


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("rel")
    generate(root / "d", categories=["bowl", "marker"], instances=1, frames=2, seed=4, workers=1, progress=False)
    store = extract(root / "d", root / "store", progress=False)
    views = [v for v in scan(root / "d") if v.kind == "pcd"]
    rec = Recognizer(classifier=DBNClassifier((16,), epochs=2, pretrain_epochs=1, random_state=0, verbose=0),
                     random_state=0)
    rec.fit([load_view(v) for v in views], [v.category for v in views], groups=[v.video for v in views])
    rec.save(root / "model")
    return {"data": root / "d", "store": store.folder, "model": root / "model"}


def _one_error_line(capsys, *must):
    err = capsys.readouterr().err.strip().splitlines()
    err = [e for e in err if e.startswith("dbn3d: error:") or "Traceback" in e]
    assert len(err) == 1 and "Traceback" not in err[0], err
    for text in must:
        assert text in err[0], (text, err[0])
    return err[0]


def _commands(small, out):
    return {
        "convert": ["convert", str(PCD), str(out / "x.ply")],
        "generate": ["generate", str(out / "g"), "--categories", "apple", "--instances", "1", "--frames", "1",
                     "--quiet"],
        "extract": ["extract", str(small["data"]), "-o", str(out / "s"), "--quiet"],
        "train": ["train", str(small["store"]), "-o", str(out / "m"), "--quiet", "--epochs", "1"],
        "evaluate": ["evaluate", str(small["store"]), "--protocol", "paper-category", "--models", "knn", "-o",
                     str(out / "r"), "--quiet"],
        "scene": ["scene", str(small["model"]), str(PCD), "-o", str(out / "sc")],
    }


@pytest.mark.parametrize("command", ["convert", "generate", "extract", "train", "evaluate", "scene"])
def test_output_under_a_regular_file(small, tmp_path, capsys, command):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    assert main(_commands(small, blocker)[command]) == 2
    _one_error_line(capsys, "afile")


def _tmpfs(folder, options, what):
    folder.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
                      capture_output=True).returncode != 0:
        pytest.skip(f"cannot mount {what} here (not root)")
    yield folder
    subprocess.run(["umount", str(folder)], capture_output=True)


@pytest.fixture
def read_only(tmp_path):
    yield from _tmpfs(tmp_path / "ro", "size=4m,ro", "a read-only tmpfs")


@pytest.mark.parametrize("command", ["convert", "generate", "extract", "train", "evaluate", "scene"])
def test_read_only_output(small, read_only, capsys, command):
    assert main(_commands(small, read_only)[command]) == 2
    _one_error_line(capsys, "Read-only file system")


def _errors(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("dbn3d: error:") or "Traceback" in line]


@pytest.mark.skipif(sys.platform != "linux", reason="file modes and capabilities")
@pytest.mark.parametrize("command", ["convert", "show", "generate", "extract", "train", "evaluate", "scene"])
def test_an_output_folder_this_user_cannot_write(small, tmp_path, command):
    """A folder of mode 0500 (another user's, or made read-only): the error names the output asked
    for, never the temporary file beside it, and nothing is left in the folder."""
    locked = tmp_path / "locked"
    locked.mkdir()
    commands = {**_commands(small, locked), "show": ["show", str(PCD), "-o", str(locked / "k.png")]}
    locked.chmod(0o500)
    try:
        code, output = main_as_unprivileged_user(commands[command])
    finally:
        locked.chmod(0o700)
    (line,) = _errors(output)
    assert code == 2 and f"{locked}/" in line and "Permission denied" in line and ".tmp" not in line, output
    assert not any(locked.iterdir())


@pytest.mark.skipif(sys.platform != "linux", reason="file modes and capabilities")
@pytest.mark.parametrize("command", ["info", "predict", "extract", "scene"])
def test_a_folder_this_user_cannot_read_is_named_as_such(small, tmp_path, command):
    """A dataset folder of mode 0 was "a folder without PCD, PLY or Washington views", "no
    Washington views found" or "recognizer.json: Permission denied"; a subfolder of a dataset that
    cannot be read stops the extraction, where skipping it would describe less than the dataset holds."""
    data = tmp_path / "data"
    shutil.copytree(small["data"], data)
    argv = {"info": ["info", str(data)], "predict": ["predict", str(data)], "scene": ["scene", str(data)],
            "extract": ["extract", str(data), "-o", str(tmp_path / "s"), "--quiet"]}[command]
    inner = next(p for p in data.rglob("*") if p.is_dir())
    for folder, mode in ((data, 0), (inner, 0o300)):
        folder.chmod(mode)
        try:
            code, output = main_as_unprivileged_user(argv)
        finally:
            folder.chmod(0o700)
        (line,) = _errors(output)
        assert code == 2 and line == f"dbn3d: error: {folder}: Permission denied: " + (
            "a folder this user cannot read" if folder == data else "a folder of the dataset this user cannot read"), output
    assert not (tmp_path / "s" / "descriptors.npy").exists()


@pytest.fixture
def full_disk(tmp_path):
    yield from _tmpfs(tmp_path / "full", "size=4k", "a small tmpfs")


@pytest.mark.parametrize("command", ["convert", "generate", "extract", "train", "evaluate", "scene"])
def test_full_disk(small, full_disk, capsys, command):
    """A disk that fills mid-write (a 4 KiB tmpfs: one page): the error names the output under it,
    and no temporary file is left behind."""
    assert main(_commands(small, full_disk)[command]) == 2
    line = _one_error_line(capsys, "No space left on device", str(full_disk))
    assert ".tmp" not in line, line
    assert not [p for p in full_disk.rglob("*") if p.name.endswith(".tmp")]


def test_train_checks_its_output_before_training(small, tmp_path, capsys, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("trained before checking the output")

    monkeypatch.setattr(Recognizer, "fit_descriptors", never)
    (tmp_path / "afile").write_text("x")
    assert main(["train", str(small["store"]), "-o", str(tmp_path / "afile" / "m"), "--quiet"]) == 2
    _one_error_line(capsys, "afile")


def test_train_refuses_layers_too_wide_for_the_memory_before_training(small, tmp_path, capsys):
    assert main(["train", str(small["store"]), "-o", str(tmp_path / "m"), "--quiet", "--hidden", "100000",
                 "100000"]) == 2
    _one_error_line(capsys, "hidden layers (100000, 100000)", "GiB to train", "use narrower layers")
    assert not (tmp_path / "m").exists()


def test_unreachable_scheduler_is_one_clear_error(small, tmp_path, capsys, monkeypatch):
    from dbn3d import _parallel

    monkeypatch.setattr(_parallel, "SCHEDULER_TIMEOUT", 1)  # the wait is not what is tested
    with pytest.raises(StoreError, match="cannot reach the Dask scheduler tcp://127.0.0.1:1"):
        extract(small["data"], tmp_path / "s", scheduler="tcp://127.0.0.1:1", progress=False)
    assert main(["evaluate", str(small["store"]), "--protocol", "lai-instance", "--models", "knn", "-o",
                 str(tmp_path / "r"), "--scheduler", "tcp://127.0.0.1:1", "--quiet"]) == 2
    _one_error_line(capsys, "cannot reach the Dask scheduler tcp://127.0.0.1:1")


def test_convert_onto_a_folder_names_the_folder_not_a_temporary_file(tmp_path, capsys):
    (tmp_path / "y.pcd").mkdir()
    assert main(["convert", str(PCD), str(tmp_path / "y.pcd")]) == 2
    line = _one_error_line(capsys, "y.pcd: is a folder")
    assert ".tmp" not in line
    assert [p.name for p in tmp_path.iterdir()] == ["y.pcd"]


def test_info_on_missing_paths_stores_and_models(small, capsys):
    assert main(["info", "/nonexistent/"]) == 2
    _one_error_line(capsys, "/nonexistent: no such file or folder")
    assert main(["info", str(small["store"]), str(small["model"])]) == 0
    out = capsys.readouterr().out
    assert "dbn3d feature store of 12 views (2 categories)" in out
    assert "dbn3d model, 2 classes: bowl, marker" in out


def test_written_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert main(["convert", str(PCD), str(tmp_path / "a.pcd")]) == 0
        assert (tmp_path / "a.pcd").stat().st_mode & 0o777 == 0o644
        os.umask(0o077)
        assert main(["convert", str(PCD), str(tmp_path / "b.pcd")]) == 0
        assert (tmp_path / "b.pcd").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def test_a_dataset_reached_through_a_symlink_is_scanned_and_cycles_end(small, tmp_path):
    (tmp_path / "root").mkdir()
    (tmp_path / "root" / "linked").symlink_to(small["data"], target_is_directory=True)
    (tmp_path / "root" / "loop").symlink_to(tmp_path / "root", target_is_directory=True)
    views = scan(tmp_path / "root")
    assert len({v.name for v in views}) == len({v.name for v in scan(small["data"])}) == 12


def test_a_corrupt_loc_number_is_not_echoed_whole(tmp_path, capsys):
    src = CROPS / "bowl" / "bowl_1"
    for f in src.glob("bowl_1_1_1_*"):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    (tmp_path / "bowl_1_1_1_loc.txt").write_text("7" + "9" * 300 + ",5")
    assert main(["info", str(tmp_path / "bowl_1_1_1_crop.png")]) == 2
    line = _one_error_line(capsys, "bowl_1_1_1_loc.txt")
    assert len(line) < 200
    (tmp_path / "bowl_1_1_1_loc.txt").write_text("inf,5")
    assert main(["info", str(tmp_path / "bowl_1_1_1_crop.png")]) == 2
    _one_error_line(capsys, "expected 'col,row'")


def test_a_crop_without_its_mask_is_read_with_a_warning(tmp_path):
    src = CROPS / "bowl" / "bowl_1"
    for f in src.glob("bowl_1_1_1_*"):
        if "mask" not in f.name:
            (tmp_path / f.name).write_bytes(f.read_bytes())
    (view,) = scan(tmp_path)
    with pytest.warns(Dbn3dWarning, match="no object mask"):
        cloud = load_view(view)
    assert len(cloud) > 0


def test_train_refuses_a_model_that_cannot_learn_or_cannot_be_tested(small, tmp_path, capsys):
    """Each was a model or an error that hid the cause: ``--epochs 0`` saved a network whose output
    layer was its random initial weights ("trained on 4 views"); an instance model on a split that
    tests on left-out instances has no right answer to give; a split leaving one class failed deep
    in the whole-view classifier ("fewer than two classes have views with a global descriptor")."""
    store, out = str(small["store"]), tmp_path / "m"
    with pytest.raises(SystemExit) as stop:  # argparse's own usage error
        main(["train", store, "-o", str(out), "--quiet", "--epochs", "0"])
    assert stop.value.code == 2 and "--epochs: must be >= 1" in capsys.readouterr().err and not out.exists()
    for split in ("lai-category", "paper-category"):
        assert main(["train", store, "-o", str(out), "--quiet", "--task", "instance", "--split", split]) == 2
        _one_error_line(capsys, f"--split {split} tests on instances left out", "use --task category")
        assert not out.exists()
    # two categories of one instance each: lai-category's training part has one category
    assert main(["train", store, "-o", str(tmp_path / "m"), "--task", "category", "--split", "lai-category",
                 "--quiet"]) == 2
    line = _one_error_line(capsys, f"{store} (lai-category trial 1): 2 test categories without any training view",
                           "the only one of its category")
    assert not (tmp_path / "m").exists(), line
    assert main(["evaluate", store, "--protocol", "lai-category", "--models", "knn", "-o", str(tmp_path / "r"),
                 "--quiet"]) == 2
    _one_error_line(capsys, f"{store} (lai-category trial 1): 2 test categories without any training view",
                    "the only one of its category", "two or more instances of every category")
    with pytest.raises(ValueError, match="epochs must be >= 1"):
        DBNClassifier((4,), epochs=0).fit(np.eye(4), [0, 1, 0, 1])
    with pytest.raises(ValueError, match=r"3 training views of 1 class \(bowl\); a recognizer needs views of two"):
        Recognizer(fusion="local").fit_descriptors([np.ones((2, 352), np.float32)] * 3, ["bowl"] * 3)


def test_a_dataset_root_that_is_missing_or_a_file_says_which(tmp_path, capsys):
    (tmp_path / "a.pcd").write_text("x\n")
    for root, problem in ((tmp_path / "typo", "no such folder"), (tmp_path / "a.pcd", "dataset root is not a folder")):
        assert main(["extract", str(root), "-o", str(tmp_path / "s"), "--quiet"]) == 2
        assert _one_error_line(capsys) == f"dbn3d: error: {root}: {problem}"
        assert not (tmp_path / "s").exists()


def test_strict_extraction_names_the_file(small, tmp_path, capsys):
    data = tmp_path / "d"
    data.mkdir()
    (data / "apple_1_1_1.pcd").write_text("not a pcd\n")
    assert main(["extract", str(data), "-o", str(tmp_path / "s"), "--strict", "--quiet"]) == 2
    line = _one_error_line(capsys, "apple_1_1_1.pcd")
    assert "PosixPath" not in line and "{" not in line


def test_no_numpy_warning_reaches_the_terminal(tmp_path):
    from dbn3d import PointCloud, write_cloud

    write_cloud(tmp_path / "same.pcd", PointCloud(np.full((500, 3), 0.5), rgb=np.full((500, 3), 90)))
    code = ("import sys; from dbn3d.cli import main; "
            f"sys.exit(main(['info', {str(tmp_path / 'same.pcd')!r}]))")
    run = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True, text=True)
    assert run.returncode == 0 and "RuntimeWarning" not in run.stderr


def test_a_cloud_of_identical_points_is_unknown(small, tmp_path, capsys):
    from dbn3d import PointCloud, write_cloud

    write_cloud(tmp_path / "same.pcd", PointCloud(np.full((500, 3), 0.5), rgb=np.full((500, 3), 90)))
    assert main(["predict", str(small["model"]), str(tmp_path / "same.pcd"), "--json"]) == 0
    (result,) = __import__("json").loads(capsys.readouterr().out)
    assert result["label"] == "unknown" and result["descriptors"] == 0


@pytest.mark.parametrize("command", ["evaluate", "extract"])
def test_a_second_run_into_a_folder_another_run_writes_is_one_line(small, tmp_path, capsys, command):
    """Two `dbn3d evaluate` into one report folder at once pruned each other's kept runs and
    overwrote each other's report; two extractions of one store mixed their parts. The second is
    refused, naming the folder and the other process, and leaves its lock alone; once that
    process is gone, its stale lock is taken over."""
    argv = _commands(small, tmp_path)[command]
    out = Path(argv[argv.index("-o") + 1])
    out.mkdir()
    with lock_held_by_another_process(out) as pid:
        assert main(argv) == 2
        _one_error_line(capsys, str(out), f"(pid {pid})", "another dbn3d evaluate is writing this report"
                        if command == "evaluate" else "another extraction is writing this store")
        assert (out / ".lock").read_text() == str(pid)
    assert (out / ".lock").exists()  # the owner is gone and its file left: the lock died with it
    assert main(argv) == 0
    assert not (out / ".lock").exists()


@pytest.mark.parametrize("content", ["", "1"])
def test_a_lock_file_no_process_holds_is_taken_over(small, tmp_path, capsys, content):
    """An empty .lock (a full disk before the pid was written) refused every later run "(pid 0)",
    and one naming a live but unrelated process (pid 1, init) was never taken over: the lock is
    the flock of a live run, which dies with it, not the file."""
    argv = _commands(small, tmp_path)["evaluate"]
    out = Path(argv[argv.index("-o") + 1])
    out.mkdir()
    (out / ".lock").write_text(content)
    assert main(argv) == 0 and not (out / ".lock").exists()


def test_numba_caches_kernels_in_a_private_temp_folder_when_neither_the_sources_nor_home_can_be_written(tmp_path):
    """A container's ``--user`` or ``nobody``: the installation is another user's and HOME cannot
    be written, and numba refused every kernel ("cannot cache function ...: no locator
    available"), so every command died on import. Without a writable place numba's own way,
    dbn3d points it at a private folder under the temporary directory."""
    import os
    import subprocess
    import sys

    from dbn3d._numba_cache import fallback_cache_dir

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__pycache__").write_text("a file where numba wants its folder")
    (pkg / "kern.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    home = tmp_path / "home"
    home.write_text("not a folder: nothing under it can be created")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update(HOME=str(home), TMPDIR=str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    run = [sys.executable, "-c", "import kern; print(kern.twice(21))"]
    bare = subprocess.run(run, cwd=pkg, env=env, capture_output=True, text=True)
    assert bare.returncode != 0 and "no locator available" in bare.stderr  # numba alone
    configured = "from pathlib import Path; from dbn3d._numba_cache import configure; configure(Path('.').resolve()); "
    fixed = subprocess.run([sys.executable, "-c", configured + "import kern; print(kern.twice(21))"], cwd=pkg, env=env,
                           capture_output=True, text=True)
    assert fixed.returncode == 0 and fixed.stdout.strip() == "42", fixed.stderr
    cache = tmp_path / "tmp" / f"dbn3d-numba-cache-{os.getuid()}"
    assert any(cache.rglob("*.nbi")) and oct(cache.stat().st_mode & 0o777) == "0o700"
    assert fallback_cache_dir(pkg, environ={"NUMBA_CACHE_DIR": "/chosen"}) is None  # the user's choice stands


def test_extract_where_no_view_gives_a_descriptor_says_why_and_leaves_a_readable_store(small, tmp_path, capsys):
    data = tmp_path / "d"  # a dataset of something else: every PCD of it unreadable
    shutil.copytree(small["data"], data)
    for pcd in data.rglob("*.pcd"):
        pcd.write_text("not a point cloud\n")
    assert main(["extract", str(data), "-o", str(tmp_path / "s"), "--workers", "1", "--quiet"]) == 2
    _one_error_line(capsys, "none of the 12 views could be described", "unknown header key 'not'")
    assert main(["info", str(tmp_path / "s")]) == 0  # a store of no view, as info says
    assert "0 views" in capsys.readouterr().out
    # a length no object view can have is refused before any view is read, and nothing is written
    for flag, said in (("--support-radius", "support_radius is 1e-09 m; radii are metres, between 0.0001 and 1"),
                       ("--sift-min-scale", "min_scale must be a length in [0.0001, 1] m, got 1e-09")):
        assert main(["extract", str(small["data"]), "-o", str(tmp_path / "r"), flag, "1e-9", "--workers", "1",
                     "--quiet"]) == 2
        _one_error_line(capsys, said)
        assert not (tmp_path / "r").exists()


def test_a_part_of_another_descriptor_is_refused_naming_it_and_never_written_into_the_store(small, tmp_path, capsys):
    shutil.copytree(small["store"], tmp_path / "s")
    part = sorted((tmp_path / "s" / "parts").glob("*.npz"))[0]
    with np.load(part) as p:
        fields = {k: p[k] for k in p.files}
    fields["descriptors"] = fields["descriptors"][:, :352]  # a SHOT part in a CSHOT store
    with open(part, "wb") as fh:
        np.savez(fh, **fields)
    before = (tmp_path / "s" / "descriptors.npy").read_bytes()
    assert main(["extract", str(small["data"]), "-o", str(tmp_path / "s"), "--workers", "1", "--quiet"]) == 2
    _one_error_line(capsys, part.name, "352 values, not the 1344 of cshot", "remove it and extract again")
    assert (tmp_path / "s" / "descriptors.npy").read_bytes() == before


@pytest.fixture
def no_hang():
    """Fail a test that blocks (a FIFO read) instead of hanging the suite."""
    import signal

    def stop(*_):
        raise AssertionError("blocked: a reader waited on a FIFO or read a device without end")

    old = signal.signal(signal.SIGALRM, stop)
    signal.alarm(30)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_a_fifo_or_a_device_as_input_or_as_a_model_file_is_one_line_not_a_hang(small, tmp_path, capsys, no_hang):
    os.mkfifo(tmp_path / "pipe.pcd")
    os.symlink("/dev/zero", tmp_path / "zero.pcd")
    os.symlink("/dev/zero", tmp_path / "zero.ply")
    for name, what in (("pipe.pcd", "a FIFO (named pipe)"), ("zero.pcd", "a character device"),
                       ("zero.ply", "a character device")):
        assert main(["info", str(tmp_path / name)]) == 2
        _one_error_line(capsys, f"{name}: is {what}, not a file")
    (tmp_path / "zeros.pcd").write_bytes(bytes(200_000))  # a regular file of zero bytes: the key is cut short
    assert main(["info", str(tmp_path / "zeros.pcd")]) == 2
    assert len(_one_error_line(capsys, "unknown header key")) < 300
    assert main(["predict", str(small["model"]), str(tmp_path / "zero.pcd"), "--json"]) == 2
    assert "zero.pcd: is a character device, not a file" in capsys.readouterr().out
    model = tmp_path / "m"
    shutil.copytree(small["model"], model)
    weights = classifier_file(model)
    weights.unlink()
    os.mkfifo(weights)
    assert main(["predict", str(model), str(PCD)]) == 2
    _one_error_line(capsys, f"{weights.name}: is a FIFO (named pipe), not a file")


def _ascii_pcd(path, fields, rows, types=None):
    types = types or ["F"] * len(fields)
    sizes = ["8" if t == "F8" else "4" for t in types]
    path.write_text("VERSION 0.7\nFIELDS " + " ".join(fields) + "\nSIZE " + " ".join(sizes) + "\nTYPE "
                    + " ".join(t[0] for t in types) + "\nCOUNT " + " ".join("1" for _ in fields)
                    + f"\nWIDTH {len(rows)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(rows)}\nDATA ascii\n"
                    + "".join(" ".join(str(v) for v in r) + "\n" for r in rows))


def test_coordinates_a_cloud_cannot_hold_are_the_file_s_error(tmp_path, capsys):
    _ascii_pcd(tmp_path / "big.pcd", ["x", "y", "z"], [[1e300, 0, 0], [0, 0, 1]], ["F8"] * 3)
    (tmp_path / "list.ply").write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty list uchar float x\n"
                                       "property float y\nproperty float z\nend_header\n1 0.5 0 0\n1 0.1 0 1\n")
    rng = np.random.default_rng(0)
    rows = [[*rng.uniform(0, 1, 3).round(4), int(u), int(v)] for u, v in rng.integers(0, 15000, (300, 2))]
    _ascii_pcd(tmp_path / "sparse.pcd", ["x", "y", "z", "imX", "imY"], rows)
    assert main(["info", str(tmp_path / "big.pcd")]) == 2
    _one_error_line(capsys, "big.pcd: x of 1 point(s) (e.g. 1e+300) lies beyond float32's range")
    assert main(["info", str(tmp_path / "list.ply")]) == 2
    _one_error_line(capsys, "list.ply: PLY vertex property x is a list")
    _ascii_pcd(tmp_path / "huge.pcd", ["x", "y", "z", "imX", "imY"], [[0, 0, 1, 1e20, 3], [0, 0, 1, 2, 3]])
    assert main(["info", str(tmp_path / "huge.pcd")]) == 2
    _one_error_line(capsys, "huge.pcd: imX/imY reach", "not pixels of an image")
    assert main(["scene", str(tmp_path / "sparse.pcd")]) == 2  # 300 points asking for a 15000 x 15000 image
    _one_error_line(capsys, "sparse.pcd: its 300 points' pixels span a", "not the pixels of an image")


def test_an_image_pair_larger_than_any_camera_s_is_refused_before_it_is_decoded(tmp_path, capsys):
    from PIL import Image

    Image.new("RGB", (5000, 5000)).save(tmp_path / "big.png")  # 25 million pixels in a small file
    Image.new("I;16", (5000, 5000)).save(tmp_path / "big_depth.png")
    assert (tmp_path / "big.png").stat().st_size < 1_000_000
    assert main(["scene", str(tmp_path / "big.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "image of 5000 x 5000 pixels, larger than any RGB-D camera's frame" in err[0], err


def test_fit_on_nothing_predict_before_fit_and_an_unfinished_store_say_what_they_are(small, tmp_path, capsys):
    from sklearn.exceptions import NotFittedError

    from dbn3d import read_cloud

    with pytest.raises(ValueError, match="no training views"):
        Recognizer().fit([], [])
    with pytest.raises(NotFittedError):
        Recognizer().predict([read_cloud(PCD)])
    shutil.copytree(small["store"], tmp_path / "s")
    for name in ("views.csv", "descriptors.npy", "global.npy", "failures.csv"):
        (tmp_path / "s" / name).unlink(missing_ok=True)  # as a first extraction stopped part-way leaves it
    assert main(["info", str(tmp_path / "s")]) == 0
    assert "an unfinished dbn3d feature store" in capsys.readouterr().out
