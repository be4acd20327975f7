"""Whole-view descriptors: VFH against PCL 1.13, the colour and shape statistics against
their definitions, and the Recognizer's fusion of local and global experts."""

import json

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d import PointCloud, read_cloud
from dbn3d.features import (
    GLOBAL_DESCRIPTORS,
    colour_shape,
    lab_histogram,
    shape_statistics,
    shape_upright,
    vfh,
)
from dbn3d.normals import estimate_normals

PCLREF = WASHINGTON.parent / "pclref"
PCDS = ["bowl_2_1_1", "calculator_1_4_214", "cell_phone_1_1_1", "food_bag_1_1_1", "notebook_1_1_1"]


@pytest.mark.parametrize("name", PCDS)
def test_vfh_equals_pcl_on_real_washington_views(name):
    """PCL's VFHEstimation through pclref (command in the fixture's meta), our own normals:
    every bin within 1e-4 relative (the issue asks >= 99.5 % of bins)."""
    with np.load(PCLREF / "washington_vfh.npz") as fx:
        ref = fx[name].astype(np.float64)
        meta = json.loads(str(fx["meta"]))
    assert "--vfh" in meta[name]["command"]
    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / f"{name}.pcd")
    ours = vfh(cloud, estimate_normals(cloud, 0.01)[0]).astype(np.float64)
    assert ours.shape == (308,)
    close = np.abs(ours - ref) <= 1e-4 * np.maximum(np.abs(ref), 1e-2)
    assert close.mean() >= 0.995, np.flatnonzero(~close)
    assert close.all()
    np.testing.assert_allclose(ours[:135].sum(), 300.0, rtol=1e-3)  # three angle histograms of 100 each
    assert ours[135:180].sum() == 0.0  # the distance component is off, as PCL's default
    np.testing.assert_allclose(ours[180:].sum(), 100.0, rtol=1e-3)


def test_vfh_counts_a_point_with_a_nan_normal_as_pcl_does():
    """bowl_2_1_1 has one point whose normal PCL cannot estimate: its f1/f2 bins are 0 and
    its viewpoint bin the last (PCL's x86-64 casts of NaN); the fixture test above covers it,
    here the rule itself on a tiny cloud."""
    pts = np.array([[0, 0, 1], [0.01, 0, 1], [0, 0.01, 1], [0.01, 0.01, 1.001]], np.float32)
    nrm = np.array([[0, 0, -1], [0, 0, -1], [0, 0, -1], [np.nan] * 3], np.float32)
    h = vfh(PointCloud(pts), nrm)
    assert h[180 + 127] == pytest.approx(25.0)  # 100 / 4 points
    assert h[0] >= 100.0 / 3 - 1e-4 and h[45] >= 100.0 / 3 - 1e-4


def test_shape_statistics_are_sizes_in_metres():
    rng = np.random.default_rng(0)
    box = rng.uniform([-0.10, -0.05, -0.02], [0.10, 0.05, 0.02], size=(20000, 3)).astype(np.float32)
    s = shape_statistics(PointCloud(box + np.float32(0.8)))
    # uniform box: std = side / sqrt(12); 2-98 % extent = 0.96 side
    np.testing.assert_allclose(s[:3], np.array([0.2, 0.1, 0.04]) / np.sqrt(12), rtol=0.03)
    np.testing.assert_allclose(s[3:6], 0.96 * np.array([0.2, 0.1, 0.04]), rtol=0.03)
    d2 = s[6:] ** 2
    assert d2.sum() == pytest.approx(1.0) and d2[10:].sum() == 0  # the diagonal is 0.23 m: no pair in 0.25+
    twice = shape_statistics(PointCloud(box * 2))
    np.testing.assert_allclose(twice[:6], 2 * s[:6], rtol=0.03)  # sizes scale with the object


def _patch(u, w, centre, n=2000, seed=0):
    """Points on a 20 x 20 cm square spanned by unit ``u`` and ``w`` around ``centre`` (metres)."""
    a, b = np.random.default_rng(seed).uniform(-0.1, 0.1, (2, n))
    return PointCloud((centre + a[:, None] * np.asarray(u) + b[:, None] * np.asarray(w)).astype(np.float32))


def test_shape_upright_tells_a_lying_surface_from_a_standing_one_under_a_camera_looking_down():
    """A camera at the origin looking 45 degrees down (x right, z its up): the world's up is
    (0, -sin 45, cos 45) in its axes. A square lying on the table (normal: the world's up) and one
    standing (normal: towards the camera, level) have the same sizes and D2."""
    e = np.deg2rad(45)
    up = np.array([0.0, -np.sin(e), np.cos(e)])
    centre = np.array([0.0, 1.0, 0.0])
    lying = _patch([1, 0, 0], np.cross(up, [1, 0, 0]), centre)
    standing = _patch([1, 0, 0], up, centre)
    a, b = shape_upright(lying), shape_upright(standing)
    assert a.shape == (24,) and np.array_equal(a[:22], shape_statistics(lying))
    np.testing.assert_allclose(a[:22], b[:22], atol=2e-3)  # the same sizes and D2
    assert a[22] == pytest.approx(np.cos(e), abs=0.05) and b[22] == pytest.approx(-np.sin(e), abs=0.05)
    assert abs(a[23]) < 0.1 and abs(b[23]) < 0.1  # a square has no longest axis
    rod = _patch([0, 0, 1], [0.05, 0, 0], centre)  # 20 x 1 cm, upright in the image
    assert shape_upright(rod)[23] > 0.8
    ball = np.random.default_rng(1).normal(size=(3000, 3))
    ball = 0.04 * ball / np.linalg.norm(ball, axis=1, keepdims=True) + centre
    for turn in (0.0, 0.7):  # a round view's axes are its noise's: they weigh nothing
        c, s_ = np.cos(turn), np.sin(turn)
        turned = ball @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]).T
        assert np.abs(shape_upright(PointCloud(turned.astype(np.float32)))[22:]).max() < 0.1


def test_colour_shape_kernels_equal_numpy_on_a_real_view():
    """The numba passes against numpy's own percentile (method "linear"), histogram and pair
    distances on a real view: the same values (float32), and colour_shape is both halves."""
    from dbn3d.features.shot import _lab

    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "cell_phone_1_1_1.pcd")
    xyz = cloud.xyz[np.isfinite(cloud.xyz).all(axis=1)].astype(np.float64)
    centred = xyz - xyz.mean(axis=0)
    evals, evecs = np.linalg.eigh(centred.T @ centred / len(xyz))
    proj = centred @ evecs[:, ::-1]
    lo, hi = np.percentile(proj, [2.0, 98.0], axis=0)
    i, j = np.random.default_rng(len(xyz)).integers(0, len(xyz), (2, 4096))
    d = np.linalg.norm(xyz[i] - xyz[j], axis=1)
    d2 = np.histogram(np.minimum(d, 0.4 - 1e-12), bins=16, range=(0.0, 0.4))[0] / 4096
    s = shape_statistics(cloud)
    np.testing.assert_array_equal(s[:3], np.sqrt(np.maximum(evals[::-1], 0)).astype(np.float32))
    np.testing.assert_allclose(s[3:6], hi - lo, rtol=1e-6)
    np.testing.assert_allclose(s[6:], np.sqrt(d2), rtol=1e-6)

    lab = _lab(cloud.rgb, "clamp").astype(np.float64)
    hist = np.histogramdd(lab, bins=(4, 6, 6), range=((0, 1), (-0.6, 0.6), (-0.6, 0.6)))[0]
    h = lab_histogram(cloud)
    inside = ((lab >= [0, -0.6, -0.6]) & (lab < [1, 0.6, 0.6])).all(axis=1)
    assert inside.all()  # so numpy's histogram and our clipped bins count the same points
    np.testing.assert_allclose(h[:144], np.sqrt(hist.ravel() / len(lab)), rtol=1e-6)
    np.testing.assert_allclose(h[144:], np.r_[lab.mean(axis=0), lab.std(axis=0)], rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(colour_shape(cloud), np.r_[h, s])
    # its registered parts (a Recognizer's global_part) are those two descriptors' columns
    cols = GLOBAL_DESCRIPTORS["colour-shape"].part_columns()
    assert list(cols) == ["colour", "shape"]
    np.testing.assert_array_equal(colour_shape(cloud)[cols["colour"]], GLOBAL_DESCRIPTORS["colour"].function(cloud, None))
    np.testing.assert_array_equal(colour_shape(cloud)[cols["shape"]], GLOBAL_DESCRIPTORS["shape"].function(cloud, None))


def test_lab_histogram_of_one_colour_is_one_bin_and_its_lab_value():
    cloud = PointCloud(np.random.default_rng(1).random((500, 3), dtype=np.float32),
                       rgb=np.tile(np.array([[200, 30, 30]], np.uint8), (500, 1)))
    h = lab_histogram(cloud)
    assert np.count_nonzero(h[:144]) == 1 and h[:144].max() == pytest.approx(1.0)
    L, a, b = h[144:147]
    # sRGB (200, 30, 30) by the textbook formulas (sRGB -> linear -> XYZ D65 -> CIELab) is
    # (43.2, 63.1, 45.2); normalised as PCL does: L/100, a/120, b/120
    np.testing.assert_allclose([L, a, b], [0.432, 63.1 / 120, 45.2 / 120], atol=0.01)
    assert np.all(h[147:150] == 0)
    with pytest.raises(ValueError, match="colour"):
        lab_histogram(PointCloud(cloud.xyz))


def test_registry_lists_every_global_descriptor_with_its_length():
    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "cell_phone_1_1_1.pcd")
    normals = estimate_normals(cloud, 0.01)[0]
    for name, entry in GLOBAL_DESCRIPTORS.items():
        row = entry.function(cloud, normals)
        assert row.shape == (entry.length,) and row.dtype == np.float32 and np.isfinite(row).all(), name
    assert np.array_equal(colour_shape(cloud), colour_shape(cloud))  # deterministic (seeded D2 pairs)


# ------------------------------------------------------------------------------- fusion
def _two_experts(seed=0, n_views=40):
    """Views of 3 classes in 4 'videos': local descriptors that tell a from the rest, global
    descriptors that tell c from the rest; only both together separate all three."""
    rng = np.random.default_rng(seed)
    labels = np.array(["a", "b", "c"] * n_views)
    groups = np.array([str(i % 4) for i in range(len(labels))])
    per_view, whole = [], []
    for y in labels:
        per_view.append(rng.normal(1.5 if y == "a" else 0.0, 1.0, (6, 3)).astype(np.float32))
        whole.append(rng.normal(1.5 if y == "c" else 0.0, 0.5, 4).astype(np.float32))
    return per_view, labels, groups, np.stack(whole)


def test_fused_beats_either_expert_and_chooses_its_weight_on_training_views():
    from sklearn.linear_model import LogisticRegression

    per_view, labels, groups, G = _two_experts()
    test_views, test_labels, _, test_G = _two_experts(seed=1)
    from dbn3d.pipeline import Recognizer

    acc = {}
    for fusion in ("local", "global", "fused"):
        rec = Recognizer(classifier=LogisticRegression(), fusion=fusion, random_state=0)
        rec.fit_descriptors(per_view, labels, groups=groups, global_descriptors=G)
        acc[fusion] = np.mean(rec.labels_from_proba(rec.proba_from_descriptors(test_views, test_G)) == test_labels)
        if fusion == "fused":
            assert 0.0 < rec.fusion_weight_ < 1.0  # both experts count
            sel = rec.selection_
            assert sel["n_validation_views"] == len(labels) // 4  # one video of each class held out
            assert len(sel["table"]) == 11  # weights 0, 0.1, ..., 1
            # the one-standard-error rule: the smallest local weight within one SE of the best accuracy
            # and no worse than the better expert alone (weight 0 or 1)
            accuracies = [r["accuracy"] for r in sel["table"]]
            best = max(accuracies)
            se = np.sqrt(best * (1 - best) / sel["n_validation_views"])
            alone = max(r["accuracy"] for r in sel["table"] if r["weight"] in (0.0, 1.0))
            assert len(set(accuracies)) > 1  # the validation views tell the weights apart here
            assert rec.fusion_weight_ == min(r["weight"] for r in sel["table"]
                                             if r["accuracy"] >= max(best - se, alone) - 1e-12)
            for expert, own in (("local", rec._local_proba(test_views)), ("global", rec._global_proba(test_G))):
                np.testing.assert_allclose(rec.proba_from_descriptors(test_views, test_G, expert=expert), own)
            with pytest.raises(ValueError, match="expert"):
                rec.proba_from_descriptors(test_views, test_G, expert="both")
    assert acc["fused"] > max(acc["local"], acc["global"]) + 0.1
    assert acc["local"] < 0.8 and acc["global"] < 0.8


def test_a_whole_view_that_says_nothing_gets_no_say():
    """A whole-view descriptor of noise (a shape descriptor of near-identical objects): the one-SE
    rule alone leaned to it, at a weight the held-out views put below the keypoints alone (real
    apples: 80.3 against 82.1 on validation, 92.4 against 94.1 on test). The weight is taken only
    where the held-out views show the mixture no worse than the better expert alone."""
    from sklearn.linear_model import LogisticRegression

    from dbn3d.pipeline import Recognizer

    rng = np.random.default_rng(0)
    per_view, labels, groups, _ = _two_experts(n_views=60)
    test_views, test_labels, _, _ = _two_experts(seed=1, n_views=60)
    noise, test_noise = rng.normal(size=(len(labels), 4)), rng.normal(size=(len(test_labels), 4))
    acc = {}
    for fusion in ("local", "fused"):
        rec = Recognizer(classifier=LogisticRegression(), fusion=fusion, random_state=0)
        rec.fit_descriptors(per_view, labels, groups=groups, global_descriptors=noise.astype(np.float32))
        proba = rec.proba_from_descriptors(test_views, test_noise.astype(np.float32))
        acc[fusion] = np.mean(rec.labels_from_proba(proba) == test_labels)
        if fusion == "fused":
            table = rec.selection_["table"]
            chosen = next(r for r in table if r["weight"] == rec.fusion_weight_)
            assert chosen["accuracy"] >= max(r["accuracy"] for r in table if r["weight"] in (0.0, 1.0))
    assert acc["fused"] >= acc["local"] - 1 / len(test_labels), acc


def test_fused_view_with_one_expert_missing_uses_the_other():
    from sklearn.linear_model import LogisticRegression

    from dbn3d.pipeline import UNKNOWN, Recognizer

    per_view, labels, groups, G = _two_experts()
    rec = Recognizer(classifier=LogisticRegression(), fusion="fused", fusion_weight=0.5, random_state=0)
    rec.fit_descriptors(per_view, labels, groups=groups, global_descriptors=G)
    empty = np.empty((0, 3), np.float32)
    nan_g = np.full(4, np.nan, np.float32)
    proba = rec.proba_from_descriptors([empty, per_view[0], empty], np.stack([G[0], nan_g, nan_g]))
    np.testing.assert_allclose(proba[0], rec._global_proba(G[:1])[0])
    np.testing.assert_allclose(proba[1], rec._local_proba(per_view[:1])[0])
    assert np.isnan(proba[2]).all() and rec.labels_from_proba(proba)[2] == UNKNOWN
    with pytest.raises(ValueError, match="global descriptors"):
        Recognizer(fusion="fused").fit_descriptors(per_view, labels)


def test_a_confidently_wrong_whole_view_cannot_veto_the_keypoints():
    """global_smoothing: the fused product reads the whole-view posterior mixed with the uniform
    one, (1 - s) p + s / K. A view whose keypoints plainly say "a" and whose whole-view descriptor
    (far outside the training range) says "c" with certainty is "c" under the plain product
    (s = 0: the whole view's near-zero p(a) vetoes it) and "a" with s = 0.1, where no class gets
    less than s / K from the whole view; the fused posterior is the formula's."""
    from sklearn.linear_model import LogisticRegression

    from dbn3d.pipeline import Recognizer, fuse_log_posteriors

    per_view, labels, groups, G = _two_experts()
    keypoints_say_a = [np.full((6, 3), 4.0, np.float32)]
    whole_says_c = np.full((1, 4), 40.0, np.float32)
    answers, whole_alone = {}, {}
    for s in (0.0, 0.1):
        rec = Recognizer(classifier=LogisticRegression(), fusion="fused", fusion_weight=0.5, global_smoothing=s,
                         random_state=0).fit_descriptors(per_view, labels, groups=groups, global_descriptors=G)
        assert rec.labels_from_proba(rec.proba_from_descriptors(keypoints_say_a, None, expert="local"))[0] == "a"
        p_g = rec.proba_from_descriptors(keypoints_say_a, whole_says_c, expert="global")
        assert rec.classes_[p_g.argmax()] == "c" and p_g[0, 0] < 1e-6
        fused = rec.proba_from_descriptors(keypoints_say_a, whole_says_c)
        p_l = np.clip(rec.proba_from_descriptors(keypoints_say_a, None, expert="local"), 1e-12, 1)  # the logs' guard
        expected = fuse_log_posteriors(np.log(p_l), np.log((1 - s) * p_g + s / 3), 0.5)
        np.testing.assert_allclose(fused, expected, rtol=1e-9, atol=1e-12)
        answers[s] = rec.labels_from_proba(fused)[0]
        whole_alone[s] = p_g
    assert answers == {0.0: "c", 0.1: "a"}
    # the whole-view expert alone answers with its own posterior, smoothing or not
    np.testing.assert_allclose(whole_alone[0.0], whole_alone[0.1])
    with pytest.raises(ValueError, match="global_smoothing"):
        Recognizer(global_smoothing=1.0, fusion_weight=0.5).fit_descriptors(per_view, labels, global_descriptors=G)


def test_default_recognizer_chooses_input_dropout_on_held_out_views():
    from dbn3d.pipeline import DEFAULT_CLASSIFIER_GRID, Recognizer

    per_view, labels, groups, G = _two_experts(n_views=12)
    from dbn3d import DBNClassifier

    small = DBNClassifier.regularized(hidden_layer_sizes=(16,), pretrain_epochs=1, epochs=3, random_state=0)
    rec = Recognizer(classifier=small, classifier_grid=DEFAULT_CLASSIFIER_GRID, random_state=0)
    rec.fit_descriptors(per_view, labels, groups=groups, global_descriptors=G)
    assert rec.classifier_params_ in ({"input_dropout": 0.0}, {"input_dropout": 0.2})
    assert rec.classifier_.input_dropout == rec.classifier_params_["input_dropout"]
    assert len(rec.selection_["table"]) == 2 * 11
    again = Recognizer(classifier=small, classifier_grid=DEFAULT_CLASSIFIER_GRID, random_state=0)
    again.fit_descriptors(per_view, labels, groups=groups, global_descriptors=G)
    np.testing.assert_array_equal(again.proba_from_descriptors(per_view, G), rec.proba_from_descriptors(per_view, G))


def test_fused_recognizer_saves_and_loads_without_pickle(tmp_path):
    import dbn3d
    from dbn3d.pipeline import PipelineFormatError, Recognizer

    per_view, labels, groups, G = _two_experts(n_views=12)
    clf = dbn3d.DBNClassifier.regularized(hidden_layer_sizes=(16,), pretrain_epochs=1, epochs=3, random_state=0)
    rec = Recognizer(classifier=clf, random_state=0).fit_descriptors(per_view, labels, groups=groups,
                                                                     global_descriptors=G)
    rec.save(tmp_path / "m")
    back = Recognizer.load(tmp_path / "m")
    assert back.fusion == "fused" and back.fusion_weight_ == rec.fusion_weight_
    np.testing.assert_allclose(back.proba_from_descriptors(per_view, G), rec.proba_from_descriptors(per_view, G),
                               rtol=1e-6)
    cfg = json.loads((tmp_path / "m" / "recognizer.json").read_text())
    cfg["global_classifier"]["scale"][0] = -1.0
    (tmp_path / "m" / "recognizer.json").write_text(json.dumps(cfg))
    with pytest.raises(PipelineFormatError, match="checksum"):  # any edit is seen
        Recognizer.load(tmp_path / "m")
    from dbn3d.model_file import _config_checksum

    cfg["sha256"] = _config_checksum(cfg)  # an adversary who recomputes it: the values are checked
    (tmp_path / "m" / "recognizer.json").write_text(json.dumps(cfg))
    with pytest.raises(PipelineFormatError, match="global_classifier"):
        Recognizer.load(tmp_path / "m")


def _coloured_instances(seed=0, n_instances=3, n_views=16):
    """colour-shape descriptors (172 numbers) of 2 categories x ``n_instances`` objects, 2 videos
    each: the colour part is each object's own (a random colour, the same in both videos), the
    shape part is the category's. Colour tells the training objects apart; only shape carries
    over to an object never seen."""
    from dbn3d.features import GLOBAL_DESCRIPTORS

    cols = GLOBAL_DESCRIPTORS["colour-shape"].part_columns()
    rng = np.random.default_rng(seed)
    rows, cats, objects, videos = [], [], [], []
    for c, cat in enumerate(("cup", "box")):
        for k in range(n_instances):
            colour = rng.normal(0.0, 1.0, cols["colour"].stop)
            for v in range(n_views):
                g = np.empty(172)
                g[cols["colour"]] = colour + rng.normal(0.0, 0.3, cols["colour"].stop)
                g[cols["shape"]] = (1.0 if c else -1.0) * 0.4 + rng.normal(0.0, 1.0, 22)
                rows.append(g)
                cats.append(cat)
                objects.append(f"{cat}_{seed}_{k}")
                videos.append(str(v % 2))
    return np.asarray(rows, np.float32), np.array(cats), np.array(objects), np.array(videos)


def test_global_part_auto_drops_colour_for_new_objects_and_keeps_it_for_new_views(tmp_path):
    """global_part="auto" chooses the whole colour-shape descriptor or one part on the held-out
    group: a held-out *object* (category task) shows that colour does not carry over, and the
    shape part alone is chosen, which is then the more accurate on objects never seen; a held-out
    *video* of the same objects (instance task) keeps colour. The choice is saved with the model."""
    from dbn3d.model_file import _config_checksum
    from dbn3d.pipeline import PipelineFormatError, Recognizer

    G, cats, objects, videos = _coloured_instances()
    test_G, test_cats, _, _ = _coloured_instances(seed=1)
    no_local = [np.empty((0, 3), np.float32)] * len(G)
    acc = {}
    for part in ("auto", None):
        rec = Recognizer(fusion="global", global_part=part, random_state=0)
        rec.fit_descriptors(no_local, cats, groups=objects, global_descriptors=G)
        acc[part] = np.mean(rec.labels_from_proba(rec.proba_from_descriptors(no_local, test_G)) == test_cats)
        if part == "auto":
            assert rec.global_part_ == "shape"
            chosen = rec.selection_["chosen"]
            assert {r["global_part"] for r in rec.selection_["table"]} == {None, "colour", "shape"}
            assert chosen["accuracy"] == max(r["accuracy"] for r in rec.selection_["table"])
            rec.save(tmp_path / "m")
            chosen_proba = rec.proba_from_descriptors(no_local, test_G)
    assert acc["auto"] > acc[None] + 0.1 and acc["auto"] > 0.8

    back = Recognizer.load(tmp_path / "m")
    assert back.global_part_ == "shape"
    np.testing.assert_allclose(back.proba_from_descriptors(no_local, test_G), chosen_proba, atol=1e-6)
    cfg = json.loads((tmp_path / "m" / "recognizer.json").read_text())
    for edit, message in (("size", "not a part"), ("colour", "reads 22 numbers")):
        cfg["global_part"] = edit  # a saved model that would read other columns than it was fitted on
        cfg["sha256"] = _config_checksum(cfg)
        (tmp_path / "m" / "recognizer.json").write_text(json.dumps(cfg))
        with pytest.raises(PipelineFormatError, match=message):
            Recognizer.load(tmp_path / "m")

    rec = Recognizer(fusion="global", random_state=0)  # instance task: a held-out video of every object
    rec.fit_descriptors(no_local, objects, groups=videos, global_descriptors=G)
    assert rec.global_part_ in (None, "colour")
    with pytest.raises(ValueError, match="global_part"):
        Recognizer(fusion="global", global_part="size").fit_descriptors(no_local, cats, global_descriptors=G)


def test_local_part_auto_reads_cshot_shape_alone_when_colour_does_not_carry_over():
    """local_part="auto" on CSHOT-long keypoint descriptors: when the colour columns are each
    object's own and only the 352 shape columns carry the category, the held-out object chooses
    the "shot" part, which is the more accurate on objects never seen; a held-out video of the same
    objects keeps the whole descriptor or lets colour decide."""
    from sklearn.linear_model import LogisticRegression

    from dbn3d.pipeline import Recognizer

    def views(seed):
        rng = np.random.default_rng(seed)
        per_view, cats, objects, videos = [], [], [], []
        for c, cat in enumerate(("cup", "box")):
            for k in range(3):
                colour = rng.normal(0.0, 1.0, 992)
                for v in range(10):
                    d = np.empty((5, 1344), np.float32)
                    d[:, :352] = (1.0 if c else -1.0) * 0.15 + rng.normal(0.0, 1.0, (5, 352))
                    d[:, 352:] = colour + rng.normal(0.0, 0.3, (5, 992))
                    per_view.append(d)
                    cats.append(cat)
                    objects.append(f"{cat}_{seed}_{k}")
                    videos.append(str(v % 2))
        return per_view, np.array(cats), np.array(objects), np.array(videos)

    per_view, cats, objects, videos = views(0)
    test_views, test_cats, _, _ = views(1)
    acc = {}
    for part in ("auto", None):
        rec = Recognizer(classifier=LogisticRegression(C=0.01), fusion="local", local_part=part, random_state=0)
        rec.fit_descriptors(per_view, cats, groups=objects)
        acc[part] = np.mean(rec.labels_from_proba(rec.proba_from_descriptors(test_views)) == test_cats)
        if part == "auto":
            assert rec.local_part_ == "shot" and rec.classifier_.n_features_in_ == 352
            assert {r["local_part"] for r in rec.selection_["table"]} == {None, "shot"}
    assert acc["auto"] > acc[None] + 0.1 and acc["auto"] > 0.8
    rec = Recognizer(classifier=LogisticRegression(C=0.01), fusion="local", random_state=0)
    rec.fit_descriptors(per_view, objects, groups=videos)
    assert rec.local_part_ is None
    with pytest.raises(ValueError, match="local_part"):
        Recognizer(fusion="local", local_part="colour").fit_descriptors(per_view, cats)


def test_open_set_threshold_is_chosen_on_held_out_views_and_rejects_what_is_between_the_classes(tmp_path):
    """unknown_threshold="auto": 5 % of the held-out known views fall below it (by definition), so
    about 95 % of new known views are kept; a view half-way between the two classes (posteriors
    near 0.5) is 'unknown'. The threshold is saved with the model."""
    from sklearn.linear_model import LogisticRegression

    from dbn3d.pipeline import UNKNOWN, UNKNOWN_QUANTILE, Recognizer

    def views(seed, n, means):
        rng = np.random.default_rng(seed)
        labels = np.array([k for k in means] * n)
        per_view = [rng.normal(means[y], 1.0, (6, 3)).astype(np.float32) for y in labels]
        groups = np.array([str(i % 4) for i in range(len(labels))])
        return per_view, labels, groups

    per_view, labels, groups = views(0, 60, {"a": 1.2, "b": -1.2})
    rec = Recognizer(classifier=LogisticRegression(), fusion="local", unknown_threshold="auto", random_state=0)
    rec.fit_descriptors(per_view, labels, groups=groups)
    t = rec.unknown_threshold_
    assert 0.5 < t < 1.0 and rec.selection_["chosen"]["unknown_threshold"] == t
    test_views, test_labels, _ = views(1, 100, {"a": 1.2, "b": -1.2})
    pred = rec.labels_from_proba(rec.proba_from_descriptors(test_views))
    assert 1 - 3 * UNKNOWN_QUANTILE < np.mean(pred != UNKNOWN) < 1.0
    novel, _, _ = views(2, 50, {"n": 0.0})
    assert np.mean(rec.labels_from_proba(rec.proba_from_descriptors(novel)) == UNKNOWN) > 0.5
    rec.save(tmp_path / "m")
    back = Recognizer.load(tmp_path / "m")
    assert back.unknown_threshold_ == t
    np.testing.assert_array_equal(back.labels_from_proba(back.proba_from_descriptors(novel)),
                                  rec.labels_from_proba(rec.proba_from_descriptors(novel)))
    closed = Recognizer(classifier=LogisticRegression(), fusion="local", random_state=0)
    assert UNKNOWN not in closed.fit_descriptors(per_view, labels, groups=groups).labels_from_proba(
        closed.proba_from_descriptors(novel))  # the default is the protocols' closed set
    assert closed.unknown_threshold_ is None
    with pytest.raises(ValueError, match="unknown_threshold"):
        Recognizer(unknown_threshold=1.5).fit_descriptors(per_view, labels)


def test_temperature_calibration_is_fitted_on_held_out_views_and_lowers_the_calibration_error(tmp_path):
    """calibration="temperature": the mean log-posterior over a view's keypoints (a geometric
    mean of their posteriors) is under-confident when every keypoint says a little; the
    temperature fitted on the validation split sharpens it (T < 1), the argmax of every view
    stays, the ECE of new views drops, and it is saved."""
    import json

    from sklearn.linear_model import LogisticRegression

    from dbn3d.calibration import expected_calibration_error
    from dbn3d.errors import PipelineFormatError
    from dbn3d.pipeline import Recognizer

    def views(seed, n):
        rng = np.random.default_rng(seed)
        labels = np.array(["a", "b", "c"] * n)
        means = {"a": 0.35, "b": 0.0, "c": -0.35}
        per_view = [rng.normal(means[y], 1.0, (8, 3)).astype(np.float32) for y in labels]
        return per_view, labels, np.array([str(i % 4) for i in range(len(labels))])

    per_view, labels, groups = views(0, 80)
    fits = {c: Recognizer(classifier=LogisticRegression(), fusion="local", calibration=c, random_state=0)
            .fit_descriptors(per_view, labels, groups=groups) for c in (None, "temperature")}
    plain, scaled = fits[None], fits["temperature"]
    assert plain.temperature_ == 1.0 and 0.05 < scaled.temperature_ < 0.8
    assert scaled.selection_["chosen"]["temperature"] == scaled.temperature_
    test, truth, _ = views(1, 200)
    P, Q = plain.proba_from_descriptors(test), scaled.proba_from_descriptors(test)
    np.testing.assert_array_equal(P.argmax(1), Q.argmax(1))
    ece = {k: expected_calibration_error(R.max(1), plain.classes_[R.argmax(1)] == truth) for k, R in (("p", P), ("q", Q))}
    assert ece["q"] < ece["p"] / 2, ece
    np.testing.assert_array_equal(scaled.proba_from_descriptors(test, expert="local"), P)  # an expert's own: unscaled
    scaled.save(tmp_path / "m")
    np.testing.assert_array_equal(Recognizer.load(tmp_path / "m").proba_from_descriptors(test), Q)
    cfg = json.loads((tmp_path / "m" / "recognizer.json").read_text())
    assert cfg["temperature"] == scaled.temperature_ and cfg["params"]["calibration"] == "temperature"
    cfg["temperature"] = -1.0
    (tmp_path / "m" / "recognizer.json").write_text(json.dumps(cfg))
    with pytest.raises(PipelineFormatError, match="temperature"):
        Recognizer.load(tmp_path / "m", trust_unverified=True)
    with pytest.raises(ValueError, match="calibration must be None or 'temperature'"):
        Recognizer(calibration="isotonic").fit_descriptors(per_view, labels, groups=groups)


def test_calibrating_a_fitted_model_on_other_views_refits_its_temperature_and_threshold():
    """Recognizer.calibrate_descriptors: the final model's own posteriors on views it was not
    trained on give the temperature of highest likelihood there (a smaller or larger one is less
    likely), and the open-set threshold that rejects 5 % of them; the argmax never changes."""
    from sklearn.linear_model import LogisticRegression

    from dbn3d.pipeline import Recognizer

    def views(seed, n):
        rng = np.random.default_rng(seed)
        labels = np.array(["a", "b", "c"] * n)
        per_view = [rng.normal({"a": 0.35, "b": 0.0, "c": -0.35}[y], 1.0, (8, 3)).astype(np.float32) for y in labels]
        return per_view, labels

    per_view, labels = views(0, 80)
    rec = Recognizer(classifier=LogisticRegression(), fusion="local", calibration="temperature",
                     unknown_threshold="auto", random_state=0)
    rec.fit_descriptors(per_view, labels, groups=[str(i % 4) for i in range(len(labels))])
    held, truth = views(2, 100)
    raw = rec.proba_from_descriptors(held, expert="local")  # unscaled
    before = rec.proba_from_descriptors(held)
    said = rec.calibrate_descriptors(held, truth)
    assert said == {"temperature": rec.temperature_, "unknown_threshold": rec.calibrated_threshold_}
    assert rec.unknown_threshold_ == rec.calibrated_threshold_
    after = rec.proba_from_descriptors(held)
    np.testing.assert_array_equal(before.argmax(1), after.argmax(1))
    rows, cols = np.arange(len(truth)), np.searchsorted(rec.classes_, truth)

    def nll(t):
        logp = np.log(raw) / t
        logp -= logp.max(1, keepdims=True)
        return -np.mean(logp[rows, cols] - np.log(np.exp(logp).sum(1)))

    assert nll(rec.temperature_) < min(nll(rec.temperature_ * 1.2), nll(rec.temperature_ / 1.2))
    assert np.mean(after.max(1) < rec.calibrated_threshold_) == pytest.approx(0.05, abs=0.005)
    kept = rec.temperature_
    with pytest.raises(ValueError, match="does not know"):
        rec.calibrate_descriptors(held, np.array(["z"] * len(held)))
    assert rec.temperature_ == kept
