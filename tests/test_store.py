"""The feature store: indexing, resume after SIGKILL, locking, Dask, unreadable and changed
views, a full disk, the stored dtype and the settings it records, on a small generated dataset
(the ``dataset`` and ``store`` fixtures of conftest.py)."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import CATS, lock_held_by_another_process
from dbn3d.cli import main
from dbn3d.datasets.synthetic import generate
from dbn3d.datasets.washington import scan
from dbn3d.pipeline import PipelineFormatError, Recognizer
from dbn3d.store import FeatureStore, StoreLockedError, extract


def test_store_indexes_every_view_with_its_counts(store, dataset):
    assert len(store) == len(CATS) * 2 * 3 * 4
    assert store.descriptors.dtype == np.float32 and store.descriptors.shape[1] == 1344
    first = store.views[0]
    assert (first.category, first.video, first.frame, first.kind) == ("bowl", 1, 1, "pcd")
    assert sum(v.count for v in store.views) == store.descriptors.shape[0]
    assert all(v.count == v.keypoints - v.nan_rows for v in store.views)
    assert store.meta["features"]["descriptor"] == "cshot" and store.meta["state"] == "complete"


def test_killed_extraction_resumes_to_an_identical_store(dataset, store, tmp_path):
    target = tmp_path / "killed"
    code = ("from dbn3d.store import extract; "
            f"extract({str(dataset)!r}, {str(target)!r}, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", code])
    parts = target / "parts"
    deadline = time.time() + 120
    while time.time() < deadline and (not parts.exists() or len(list(parts.glob("*.npz"))) < 10):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list(parts.glob("*.npz")))
    assert 0 < done < len(store)
    with pytest.raises(PipelineFormatError, match="did not finish"):
        FeatureStore(target)
    resumed = extract(dataset, target, progress=False)  # the dead run's lock is stale: taken over
    assert resumed.n_extracted == len(store) - done
    for name in ("descriptors.npy", "views.csv"):
        assert (target / name).read_bytes() == (store.folder / name).read_bytes()


def test_a_second_run_on_a_locked_store_refuses(dataset, tmp_path):
    target = tmp_path / "locked"
    target.mkdir()
    with lock_held_by_another_process(target) as pid:  # another live extraction owns it
        with pytest.raises(StoreLockedError, match=rf"another extraction is writing this store \(pid {pid}\)"):
            extract(dataset, target, progress=False)
        assert (target / ".lock").read_text() == str(pid)  # not ours to remove


def test_store_with_other_parameters_is_refused(dataset, store):
    with pytest.raises(PipelineFormatError, match="other parameters"):
        extract(dataset, store.folder, descriptor="shot", progress=False)


def test_dask_local_cluster_gives_the_same_store(dataset, store, tmp_path):
    parallel = extract(dataset, tmp_path / "dask", workers=2, progress=False)
    assert (parallel.folder / "descriptors.npy").read_bytes() == (store.folder / "descriptors.npy").read_bytes()


def test_unreadable_views_are_listed_and_do_not_stop_the_run(dataset, tmp_path, capsys):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(dataset / "marker", broken / "marker")
    victim = sorted((broken / "marker").rglob("*.pcd"))[0]
    victim.write_text("VERSION 0.7\nFIELDS x y z\n")
    from dbn3d import PointCloud, write_cloud

    blank = sorted((broken / "marker").rglob("*.pcd"))[1]  # reads, but holds no point: named with its counts
    write_cloud(blank, PointCloud(np.zeros((0, 3), np.float32)))
    assert main(["extract", str(broken), "-o", str(tmp_path / "s"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "1 view(s) that could not be read or described" in out and victim.stem in out
    assert "1 view without descriptor" in out and f"without descriptor: {blank.stem} (0 points, 0 keypoints)" in out
    assert main(["extract", str(broken), "-o", str(tmp_path / "s2"), "--quiet", "--strict"]) == 2



def test_store_refuses_another_dataset_and_redescribes_changed_views(tmp_path, capsys):
    """A store knows which files it describes."""
    a, b, s = tmp_path / "A", tmp_path / "B", tmp_path / "S"
    generate(a, categories=["bowl", "marker"], instances=1, frames=2, seed=0, workers=1, progress=False)
    generate(b, categories=["bowl", "marker"], instances=1, frames=2, seed=1, workers=1, progress=False)
    first = extract(a, s, progress=False)
    rows = first.descriptors.copy()
    with pytest.raises(PipelineFormatError, match="holds the features of"):
        extract(b, s, progress=False)
    assert np.array_equal(FeatureStore(s).descriptors, rows)  # untouched
    again = extract(a, s, progress=False)
    assert again.n_extracted == 0
    # replace one view's cloud by the other dataset's (new content, new mtime): only it is described again
    view = scan(a, kinds=("pcd",))[0]
    source = next(b.rglob(view.paths["pcd"].name))
    os.replace(source, view.paths["pcd"])
    changed = extract(a, s, progress=False)
    assert changed.n_extracted == 1
    i = [v.name for v in changed.views].index(view.name)
    fresh = extract(b, tmp_path / "S2", progress=False)
    j = [v.name for v in fresh.views].index(view.name)
    np.testing.assert_array_equal(changed.view_descriptors(i), fresh.view_descriptors(j))


def test_full_disk_during_extraction_is_one_line_no_sigbus_and_resumable(dataset, store, tmp_path):
    """On a real full filesystem: a tmpfs with room for the parts but not for
    descriptors.npy. Skipped where tmpfs cannot be mounted (not root)."""
    parts = sum(f.stat().st_size for f in (store.folder / "parts").iterdir())
    mnt = tmp_path / "small"
    mnt.mkdir()
    size_kb = int(parts * 1.35 / 1024) + 64
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        target = mnt / "s"
        code = f"import sys; from dbn3d.cli import main; sys.exit(main(['extract', {str(dataset)!r}, '-o', {str(target)!r}, '--quiet']))"
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert run.returncode == 2, (run.returncode, run.stderr[-2000:])  # not -7 (SIGBUS)
        err = run.stderr.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("dbn3d: error: ") and "No space left" in err[0]
        assert str(target) in err[0]
        assert not [p.name for p in target.iterdir() if p.name.endswith(".tmp")]  # no temporary file left
        subprocess.run(["mount", "-o", f"remount,size={size_kb * 4}k", str(mnt)], check=True)
        resumed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert np.array_equal(FeatureStore(target).descriptors, store.descriptors)
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


def test_python_and_cli_stores_record_the_same_feature_params(dataset, store, tmp_path, capsys):
    """One owner (FeatureParams): a store made by extract() with the defaults and one made by
    ``dbn3d extract`` record the same settings, so either may resume the other."""
    from dbn3d.pipeline import FeatureParams

    assert main(["extract", str(dataset), "-o", str(tmp_path / "cli"), "--quiet"]) == 0
    cli = json.loads((tmp_path / "cli" / "meta.json").read_text())["features"]
    assert cli == store.meta["features"] == FeatureParams().as_dict()
    assert main(["extract", str(dataset), "-o", str(store.folder), "--quiet"]) == 0
    assert "nothing new" in capsys.readouterr().out
    rec = Recognizer.from_store(store)
    assert rec.feature_params() == FeatureParams.from_dict(store.features)
    with pytest.raises(ValueError, match="not sift parameters"):
        FeatureParams(keypoint_params={"leaf": 0.01, "radius": 2})


def test_a_float16_store_holds_the_same_descriptors_to_float16_precision(dataset, store, tmp_path, capsys):
    small = extract(dataset, tmp_path / "f16", dtype="float16", limit=6, progress=False)
    assert small.meta["dtype"] == "float16" and small.descriptors.dtype == np.float16
    for i in range(len(small)):
        full = store.view_descriptors(i)
        np.testing.assert_allclose(small.view_descriptors(i), full, rtol=2 ** -10, atol=2 ** -14)
    assert main(["extract", str(dataset), "-o", str(tmp_path / "cli"), "--half", "--limit", "6", "--quiet"]) == 0
    assert (tmp_path / "cli" / "descriptors.npy").read_bytes() == (small.folder / "descriptors.npy").read_bytes()
    with pytest.raises(ValueError, match="dtype must be one of float32, float16"):
        extract(dataset, tmp_path / "bad", dtype="int8", progress=False)
    with pytest.raises(SystemExit) as exc:  # argparse: usage and exit status 2
        main(["extract", str(dataset), "-o", str(tmp_path / "bad"), "--dtype", "int8"])
    assert exc.value.code == 2 and "invalid choice: 'int8'" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_voxel_leaf_is_recorded_by_the_store_and_read_by_the_recognizer(dataset, store, tmp_path):
    assert main(["extract", str(dataset), "-o", str(tmp_path / "v"), "--voxel-leaf", "0.005", "--limit", "4",
                 "--quiet"]) == 0
    voxel = FeatureStore(tmp_path / "v")
    assert voxel.features["voxel_leaf"] == 0.005
    assert all(a.points < b.points for a, b in zip(voxel.views, store.views[:4], strict=True))
    assert Recognizer.from_store(voxel).voxel_leaf == 0.005


def test_a_store_written_with_a_setting_s_old_name_opens_and_resumes(dataset, store, tmp_path):
    """meta.json's ``preprocess`` (the old name of ``voxel_leaf``) reads as ``voxel_leaf``, and
    the store resumes without describing anything again."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(store.folder, old)
    meta = json.loads((old / "meta.json").read_text())
    features = {k: v for k, v in meta["features"].items() if k != "voxel_leaf"}
    meta["features"] = {**features, "preprocess": None}
    (old / "meta.json").write_text(json.dumps(meta))
    opened = FeatureStore(old)
    assert "preprocess" not in opened.features and opened.features["voxel_leaf"] is None
    assert Recognizer.from_store(opened).feature_params() == Recognizer.from_store(store).feature_params()
    assert extract(dataset, old, progress=False).n_extracted == 0


def test_a_store_whose_rows_were_edited_is_refused_before_any_work(dataset, store, tmp_path, capsys):
    """meta.json records the SHA-256 of the rows as extracted, and evaluate keyed its kept runs by
    that record without reading the rows: a descriptors.npy edited in place (or swapped for another
    of the same shape) trained and evaluated as if it were the extracted store, and an evaluation
    run before the edit was reused for it. train, evaluate and the fingerprint now check the rows
    (and the whole-view descriptors); extracting again rebuilds them from the kept per-view parts."""
    import shutil

    copy = tmp_path / "edited"
    shutil.copytree(store.folder, copy)
    FeatureStore(copy).verify()  # an untouched copy passes
    rows = np.load(copy / "descriptors.npy", mmap_mode="r+")
    rows[5, 3] += np.float32(0.25)  # one number of one keypoint
    rows.flush()
    del rows
    edited = FeatureStore(copy)  # opening stays cheap: nothing is read yet
    with pytest.raises(PipelineFormatError, match=r"descriptors\.npy: its descriptor rows are not the ones"):
        edited.fingerprint()
    for argv in (["train", str(copy), "-o", str(tmp_path / "model"), "--task", "category", "--quiet"],
                 ["evaluate", str(copy), "--protocol", "lai-instance", "--models", "knn", "-o",
                  str(tmp_path / "report"), "--quiet"],
                 ["evaluate", str(store.folder), "--test-store", str(copy), "--protocol", "cross-style",
                  "--models", "knn", "-o", str(tmp_path / "report"), "--quiet"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert f"{copy / 'descriptors.npy'}: its descriptor rows are not the ones the extraction recorded" in err
        assert err.count("\n") == 1  # one line, no traceback
    assert not (tmp_path / "model").exists() and not (tmp_path / "report").exists()
    extract(dataset, copy, progress=False)  # the parts are intact: the rows are written again
    FeatureStore(copy).verify()
    assert (copy / "descriptors.npy").read_bytes() == (store.folder / "descriptors.npy").read_bytes()
    whole = np.load(copy / "global.npy")
    whole[0, 0] += np.float32(0.25)
    np.save(copy / "global.npy", whole)
    assert main(["train", str(copy), "-o", str(tmp_path / "model"), "--task", "category", "--quiet"]) == 2
    assert f"{copy / 'global.npy'}: its whole-view descriptors are not the ones" in capsys.readouterr().err


@pytest.mark.parametrize("edit", ["label", "offset", "support_radius"])
def test_a_store_whose_views_or_settings_were_edited_is_refused(store, tmp_path, capsys, edit):
    """The rows' digest did not cover views.csv or meta.json: an edited label, row offset or
    support radius trained silently. Both are checked against what the extraction recorded."""
    import shutil

    copy = tmp_path / "edited"
    shutil.copytree(store.folder, copy)
    if edit == "support_radius":
        meta = json.loads((copy / "meta.json").read_text())
        meta["features"]["support_radius"] = 0.07
        (copy / "meta.json").write_text(json.dumps(meta, indent=1))
        named = f"{copy / 'meta.json'}: its settings and counts are not the ones"
    else:
        lines = (copy / "views.csv").read_text().splitlines()
        head, first = lines[0].split(","), lines[1].split(",")
        column = head.index("category" if edit == "label" else "offset")
        first[column] = "marker" if edit == "label" and first[column] != "marker" else (
            "bowl" if edit == "label" else str(int(first[column]) + 1))
        (copy / "views.csv").write_text("\n".join([lines[0], ",".join(first), *lines[2:]]) + "\n")
        named = f"{copy / 'views.csv'}: its views (labels, offsets, counts) are not the ones"
    assert main(["train", str(copy), "-o", str(tmp_path / "model"), "--task", "category", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert named in err and err.count("\n") == 1 and not (tmp_path / "model").exists()
