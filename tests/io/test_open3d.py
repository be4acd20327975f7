"""Open3D interop: round trips, Open3D's own readers and RGB-D back-projection as peers, and every
public function taking an Open3D point cloud where it takes a PointCloud."""

import numpy as np
import pytest

from conftest import PCL, SCENES, WASHINGTON

# Open3D's wheel links the system's libusb-1.0: where it is installed but cannot load, skip (with
# the loader's message) rather than fail the suite on a machine without that library.
o3d = pytest.importorskip("open3d", exc_type=ImportError)

import dbn3d  # noqa: E402
from dbn3d import PointCloud, read_cloud  # noqa: E402
from dbn3d.features import fpfh, vfh  # noqa: E402
from dbn3d.filters import voxel_grid  # noqa: E402

BOWL = WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd"


def test_round_trip_keeps_points_colours_and_normals():
    cloud = read_cloud(BOWL)
    normals, _ = dbn3d.estimate_normals(cloud, 0.01)
    cloud = cloud.with_fields(normals=normals)
    pcd = cloud.to_open3d()
    assert isinstance(pcd, o3d.geometry.PointCloud) and pcd.has_colors() and pcd.has_normals()
    back = PointCloud.from_open3d(pcd)
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    np.testing.assert_array_equal(back.rgb, cloud.rgb)
    np.testing.assert_array_equal(np.isnan(back.normals), np.isnan(cloud.normals))
    np.testing.assert_array_equal(np.nan_to_num(back.normals), np.nan_to_num(cloud.normals))
    bare = PointCloud.from_open3d(PointCloud(cloud.xyz).to_open3d())
    assert bare.rgb is None and bare.normals is None
    with pytest.raises(ValueError, match="open3d.geometry.PointCloud"):
        PointCloud.from_open3d(cloud)


def test_open3d_reads_our_pcd_files_as_we_do(tmp_path):
    """Open3D's own PCD reader is a peer of ours: same points, same colours, for PCL's file and for
    the Washington view dbn3d writes back (the Washington release has no VERSION line, which
    Open3D does not read)."""
    written = tmp_path / "bowl.pcd"
    dbn3d.write_cloud(written, read_cloud(BOWL), data="binary_compressed")
    for path in (PCL / "milk_color.pcd", written):
        ours = read_cloud(path)
        theirs = PointCloud.from_open3d(o3d.io.read_point_cloud(str(path)))
        np.testing.assert_allclose(theirs.xyz, ours.xyz[ours.finite_mask()], atol=1e-6)
        np.testing.assert_array_equal(theirs.rgb, ours.rgb[ours.finite_mask()])


def test_open3d_normals_can_be_passed_in_and_agree_with_ours():
    cloud = read_cloud(BOWL)
    pcd = cloud.to_open3d()
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(0.01))
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    theirs = PointCloud.from_open3d(pcd)
    ours, _ = dbn3d.estimate_normals(cloud, 0.01)
    ok = np.isfinite(ours).all(axis=1)
    dots = np.abs(np.sum(theirs.normals[ok] * ours[ok], axis=1))
    assert np.median(dots) > 0.999 and np.mean(dots > 0.99) > 0.95  # both PCA normals of the same 1 cm ball
    kps = dbn3d.sift_keypoints(cloud.with_fields(normals=ours), min_scale=0.005, n_octaves=3,
                               n_scales_per_octave=3, min_contrast=0.005)[:20, :3]
    np.testing.assert_array_equal(dbn3d.shot(pcd, kps, 0.05), dbn3d.shot(theirs, kps, 0.05))


def test_every_public_function_takes_an_open3d_cloud():
    cloud = read_cloud(BOWL)
    pcd = cloud.to_open3d()
    normals, curvature = dbn3d.estimate_normals(pcd, 0.01)
    np.testing.assert_array_equal(normals, dbn3d.estimate_normals(cloud, 0.01)[0])
    surface = cloud.with_fields(normals=normals)
    kps = dbn3d.sift_keypoints(pcd, min_scale=0.005, n_octaves=3, n_scales_per_octave=3, min_contrast=0.005)
    np.testing.assert_array_equal(kps, dbn3d.sift_keypoints(cloud, min_scale=0.005, n_octaves=3,
                                                            n_scales_per_octave=3, min_contrast=0.005))
    k = kps[:10, :3]
    np.testing.assert_array_equal(dbn3d.cshot(pcd, k, 0.05, normals=normals), dbn3d.cshot(surface, k, 0.05))
    np.testing.assert_array_equal(dbn3d.shot_lrf(pcd, k, 0.05), dbn3d.shot_lrf(cloud, k, 0.05))
    np.testing.assert_array_equal(fpfh(pcd, k, 0.03, normals=normals), fpfh(surface, k, 0.03))
    np.testing.assert_array_equal(vfh(pcd, normals), vfh(cloud, normals))
    np.testing.assert_array_equal(voxel_grid(pcd, 0.01).xyz, voxel_grid(cloud, 0.01).xyz)
    from dbn3d.features import colour_shape
    from dbn3d.filters import remove_strays

    np.testing.assert_array_equal(colour_shape(pcd), colour_shape(cloud))
    assert len(remove_strays(pcd)[0]) == len(cloud)
    model = dbn3d.pretrained()
    np.testing.assert_allclose(model.predict_proba([pcd]), model.predict_proba([cloud]))
    with pytest.raises(ValueError, match="estimate_normals: expected a dbn3d.PointCloud or an open3d"):
        dbn3d.estimate_normals(np.zeros((5, 3)), 0.01)


def test_rgbd_image_gives_the_points_open3d_back_projects():
    """dbn3d.io.o3d.from_open3d_rgbd against Open3D's create_from_rgbd_image on a real RGB-D
    Scenes frame (Kinect intrinsics)."""
    from dbn3d.io.o3d import from_open3d_rgbd

    stem = SCENES / "table" / "table_1" / "table_1_26"
    colour = o3d.io.read_image(f"{stem}.png")
    depth = o3d.io.read_image(f"{stem}_depth.png")
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(colour, depth, depth_scale=1000.0, depth_trunc=10.0,
                                                              convert_rgb_to_intensity=False)
    intrinsic = o3d.camera.PinholeCameraIntrinsic(640, 480, 570.3, 570.3, 320.0, 240.0)
    ours = from_open3d_rgbd(rgbd, intrinsic)
    theirs = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intrinsic)
    assert len(ours) == len(theirs.points) > 100_000
    np.testing.assert_allclose(ours.xyz, np.asarray(theirs.points), atol=1e-6)
    np.testing.assert_array_equal(ours.rgb, np.round(np.asarray(theirs.colors) * 255).astype(np.uint8))
    row, col = ours.pixels[0, 1], ours.pixels[0, 0]
    assert np.asarray(rgbd.depth)[row, col] == pytest.approx(ours.xyz[0, 2])
    pose = np.eye(4)
    pose[:3, 3] = [0.1, -0.2, 0.3]  # world-to-camera: the points move by its inverse
    moved = from_open3d_rgbd(rgbd, intrinsic, extrinsic=pose)
    np.testing.assert_allclose(moved.xyz, ours.xyz - pose[:3, 3], atol=1e-6)
    ref = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intrinsic, extrinsic=pose)
    np.testing.assert_allclose(moved.xyz, np.asarray(ref.points), atol=1e-5)
