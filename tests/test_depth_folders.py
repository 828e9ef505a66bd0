"""Folders of real depth images read right: scale, sentinels, layouts, intrinsics, and what was assumed.

Fixtures are the bundled real Kinect frames (TUM RGB-D benchmark, CC BY 4.0) rewritten in the layouts other
datasets ship in; each test states what a wrong reading would have given.
"""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from real.tum import DepthReading, TumError, bundled_sample, describe_reading, read_tum

K = {"fx": 520.9, "fy": 521.0, "cx": 325.1, "cy": 249.7}


@pytest.fixture(scope="module")
def real_metres() -> list[np.ndarray]:
    return [f.depth for f in read_tum(bundled_sample())]


def write_mm_folder(folder, frames, names=None, meta: dict | None = None, sentinel: int | None = None):
    folder.mkdir(parents=True, exist_ok=True)
    for i, d in enumerate(frames):
        mm = np.round(d * 1000).astype(np.uint16)
        if sentinel is not None:
            mm[d <= 0] = sentinel  # "no return" as this dataset writes it
        cv2.imwrite(str(folder / (names[i] if names else f"{i}.png")), mm)
    if meta is not None:
        (folder / "meta.json").write_text(json.dumps(meta))
    return folder


def test_a_millimetre_folder_with_its_scale_in_meta_json_reads_in_metres(tmp_path, real_metres):
    folder = write_mm_folder(tmp_path / "mm", real_metres[:2], meta={"depth": {"scale_m_per_unit": 0.001,
                                                                               "intrinsics": K}})
    frames = read_tum(folder)
    truth = float(np.median(real_metres[0][real_metres[0] > 0]))
    got = float(np.median(frames[0].depth[frames[0].depth > 0]))
    assert got == pytest.approx(truth, abs=0.002)  # read as TUM's 1/5000 it would be 5x too short
    assert frames[0].assumed["scale"] == (0.001, "meta.json") and frames[0].intrinsics.fx == 520.9
    assert "scale 0.001 m/unit (meta.json)" in describe_reading(frames[0])


def test_a_folder_whose_scale_cannot_be_told_is_refused_with_the_flag_named_and_the_flag_reads_it(
        tmp_path, real_metres):
    folder = write_mm_folder(tmp_path / "mm", real_metres[:1])
    with pytest.raises(TumError, match=r"cannot tell the depth scale .* pass --depth-scale"):
        read_tum(folder, DepthReading(intrinsics=(520.9, 521.0, 325.1, 249.7)))
    frames = read_tum(folder, DepthReading(scale=0.001, intrinsics=(520.9, 521.0, 325.1, 249.7)))
    assert frames[0].assumed["scale"][1] == "--depth-scale" and frames[0].assumed["intrinsics"][1] == "--intrinsics"
    with pytest.raises(TumError, match=r"not room-scale .* --depth-scale"):  # a scale that makes the room 0.2 m
        read_tum(folder, DepthReading(scale=0.0001, intrinsics=(520.9, 521.0, 325.1, 249.7)))


def test_65535_no_return_pixels_are_invalid_not_65_metres(tmp_path, real_metres):
    folder = write_mm_folder(tmp_path / "sentinel", real_metres[:1], sentinel=65535,
                             meta={"depth": {"scale_m_per_unit": 0.001, "intrinsics": K}})
    depth = read_tum(folder)[0].depth
    assert depth.max() < 10.0  # read as a depth, 65535 would be 65.5 m
    assert np.array_equal(depth > 0, real_metres[0] > 0)
    other = write_mm_folder(tmp_path / "other", real_metres[:1], sentinel=7,
                            meta={"depth": {"scale_m_per_unit": 0.001, "invalid": 7, "intrinsics": K}})
    assert np.array_equal(read_tum(other)[0].depth > 0, real_metres[0] > 0)  # meta.json's own sentinel


def test_a_plain_numbered_folder_reads_in_natural_order_with_per_file_intrinsics(tmp_path, real_metres):
    names = ["frame_2.png", "frame_10.png", "frame_1.png"]
    meta = {"depth": {"scale_m_per_unit": 0.001},
            "files": {"frame_{1..2}.png": {"intrinsics": K}, "frame_10.png": {"intrinsics": {**K, "fx": 600.0}}}}
    frames = read_tum(write_mm_folder(tmp_path / "plain", real_metres, names, meta))
    assert [f.path.name for f in frames] == ["frame_1.png", "frame_2.png", "frame_10.png"]  # not 1, 10, 2
    assert [f.intrinsics.fx for f in frames] == [520.9, 520.9, 600.0]


def test_float_metre_npy_frames_read_with_nan_as_no_return(tmp_path, real_metres):
    folder = tmp_path / "npy"
    folder.mkdir()
    d = np.where(real_metres[0] > 0, real_metres[0], np.nan).astype(np.float32)
    np.save(folder / "0001.npy", d)
    (folder / "meta.json").write_text(json.dumps({"depth": {"intrinsics": K}}))
    frame = read_tum(folder)[0]
    assert np.array_equal(frame.depth, real_metres[0]) and frame.assumed["scale"][1] == "float metres (.npy)"


def test_float_tiff_and_openexr_frames_read_as_metres_and_16_bit_tiff_with_its_scale(tmp_path, real_metres):
    """A reader that took float TIFF or EXR for 16-bit units would scale 2 m to 0.002 m (and refuse it)."""
    import OpenEXR

    folder = tmp_path / "float"
    folder.mkdir()
    cv2.imwrite(str(folder / "0001.tiff"), real_metres[0])
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"Z": real_metres[1]}) as exr:
        exr.write(str(folder / "0002.exr"))
    (folder / "meta.json").write_text(json.dumps({"depth": {"intrinsics": K}}))
    frames = read_tum(folder)  # one kind of file per folder: the TIFF
    assert len(frames) == 1 and np.array_equal(frames[0].depth, real_metres[0])
    assert frames[0].assumed["scale"][1] == "float metres (.tiff)"
    (folder / "0001.tiff").unlink()
    frame = read_tum(folder)[0]
    assert np.array_equal(frame.depth, real_metres[1]) and frame.assumed["scale"][1] == "float metres (.exr)"

    units = tmp_path / "units"
    units.mkdir()
    cv2.imwrite(str(units / "0001.tif"), np.round(real_metres[0] * 1000).astype(np.uint16))
    (units / "meta.json").write_text(json.dumps({"depth": {"intrinsics": K, "scale_m_per_unit": 0.001}}))
    assert np.allclose(read_tum(units)[0].depth, real_metres[0], atol=6e-4)


def test_an_openexr_without_a_depth_channel_is_refused_naming_its_channels(tmp_path, real_metres):
    import OpenEXR

    folder = tmp_path / "rgb"
    folder.mkdir()
    rgb = {c: real_metres[0] for c in ("G", "B", "A")}
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, rgb) as exr:
        exr.write(str(folder / "0001.exr"))
    with pytest.raises(TumError, match=r"0001.exr: no depth channel in this OpenEXR \(channels .*A.*B.*G"):
        read_tum(folder)


def test_twin_gap_says_what_it_assumed_refuses_unknown_metrics_and_fails_below_a_floor(tmp_path, real_metres):
    folder = write_mm_folder(tmp_path / "mm", real_metres[:2])
    base = [sys.executable, "-m", "twin.cli", "gap", str(folder), "--out", str(tmp_path / "report")]
    ambiguous = subprocess.run([*base, "--intrinsics", "520.9,521,325.1,249.7"], capture_output=True, text=True)
    assert ambiguous.returncode == 2 and "--depth-scale" in ambiguous.stderr and "Traceback" not in ambiguous.stderr
    read = [*base, "--depth-scale", "0.001", "--intrinsics", "520.9,521,325.1,249.7"]
    ok = subprocess.run(read, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "scale 0.001 m/unit (--depth-scale)" in ok.stdout and "frames 2" in ok.stdout  # the real-only line
    assert json.loads((tmp_path / "report" / "report.json").read_text())["recordings"][0]["summary"]["frames"] == 2
    typo = subprocess.run([*read, "--fail-above", "absrel=0.05"], capture_output=True, text=True)
    assert typo.returncode == 2 and "unknown metric 'absrel'; did you mean abs_rel?" in typo.stderr
    floor = subprocess.run([*read, "--fail-below", "real_hole_rate=0.99"], capture_output=True, text=True)
    assert floor.returncode == 1 and "FAIL mm: real_hole_rate" in floor.stdout


def test_seven_scenes_frames_read_with_their_4x4_poses_and_65535_holes(tmp_path, real_metres):
    """frame-XXXXXX.depth.png (mm, 65535 = no return) beside frame-XXXXXX.pose.txt (camera-to-world 4x4)."""
    folder = tmp_path / "seq-01"
    folder.mkdir()
    poses = []
    for i, d in enumerate(real_metres[:2]):
        mm = np.where(d > 0, np.round(d * 1000), 65535).astype(np.uint16)
        cv2.imwrite(str(folder / f"frame-{i:06d}.depth.png"), mm)
        pose = np.eye(4)
        pose[:3, 3] = (0.1 * i, -1.2, 0.5)
        pose[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.3 * i, 0.0]))[0]
        np.savetxt(folder / f"frame-{i:06d}.pose.txt", pose)
        poses.append(pose)
    (folder / "meta.json").write_text(json.dumps({"depth": {"scale_m_per_unit": 0.001, "intrinsics": K}}))
    frames = read_tum(folder)
    assert [f.path.name for f in frames] == ["frame-000000.depth.png", "frame-000001.depth.png"]
    for f, pose, truth in zip(frames, poses, real_metres[:2], strict=True):
        assert np.allclose(f.pose, pose) and f.assumed["pose"].endswith("(4x4 camera-to-world)")
        assert np.array_equal(f.depth > 0, truth > 0)  # 65535 read as 65.5 m would be "valid"


def test_a_pose_list_named_in_meta_json_gives_each_matching_frame_its_line(tmp_path, real_metres):
    """The slambook / NYU-family layout: one 'tx ty tz qx qy qz qw' line per frame, in file order."""
    names = [f"shot_{i}_depth_mm.png" for i in (1, 2, 3)]
    lines = ["0 0 0 0 0 0 1", "1 2 3 0 0 0.7071068 0.7071068", "-1 0 0.5 0 0.3826834 0 0.9238795"]
    meta = {"depth": {"scale_m_per_unit": 0.001},
            "files": {"shot_{1..3}_depth_mm.png": {"intrinsics": K, "poses": "shot_pose.txt: one line per frame"}}}
    folder = write_mm_folder(tmp_path / "nyu", real_metres, names, meta)
    (folder / "shot_pose.txt").write_text("\n".join(lines) + "\n")
    frames = read_tum(folder)
    assert np.allclose(frames[1].pose[:3, 3], (1, 2, 3))
    assert np.allclose(frames[1].pose[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)  # 90 deg about z
    (folder / "shot_pose.txt").write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(TumError, match=r"one 'tx ty tz qx qy qz qw' line per frame .* \(3\), got 2 lines"):
        read_tum(folder)


def test_a_distorted_depth_image_is_undistorted_to_the_pinhole_the_twin_renders(tmp_path):
    """A box in front of a wall seen by a camera with strong barrel distortion (as the Azure Kinect's depth
    image is stored). Undistorted, the box sits where a pinhole camera sees it; read as if it were a
    pinhole image, its outline is off by pixels."""
    h, w = 240, 320
    k = {"fx": 250.0, "fy": 250.0, "cx": 160.0, "cy": 120.0}
    coeffs = [-0.3, 0.08, 0.0, 0.0, 0.0]
    pinhole = np.full((h, w), 3.0, np.float32)
    pinhole[40:120, 200:300] = 1.5  # a box near the corner, where the distortion is strong
    matrix = np.array([[250.0, 0, 160], [0, 250, 120], [0, 0, 1]])
    # The distorted image: each stored pixel shows the pinhole pixel its ray goes through.
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    rays = cv2.undistortPoints(np.stack([u.ravel(), v.ravel()], 1)[:, None], matrix, np.array(coeffs), P=matrix)
    src = rays.reshape(h, w, 2)
    distorted = cv2.remap(pinhole, src[..., 0], src[..., 1], cv2.INTER_NEAREST, borderValue=0)
    folder = tmp_path / "azure"
    folder.mkdir()
    cv2.imwrite(str(folder / "depth.png"), np.round(distorted * 1000).astype(np.uint16))
    (folder / "meta.json").write_text(json.dumps({"depth": {"scale_m_per_unit": 0.001, "intrinsics": {
        **k, "distortion_opencv": coeffs}}}))
    frame = read_tum(folder)[0]
    box, truth, raw = np.isclose(frame.depth, 1.5), pinhole == 1.5, np.isclose(distorted, 1.5)

    def iou(a, b):
        return (a & b).sum() / (a | b).sum()

    assert iou(box, truth) > 0.95 and iou(raw, truth) < 0.85
    assert "undistorted with 5 OpenCV coefficients (meta.json)" in describe_reading(frame)
    flag = read_tum(folder, DepthReading(intrinsics=(250, 250, 160, 120), distortion=tuple(coeffs)))[0]
    assert np.array_equal(flag.depth, frame.depth) and "(--distortion)" in describe_reading(flag)


def test_twin_gap_reads_a_bags_depth_from_the_topic_it_is_on(tmp_path, real_metres):
    """A RealSense bag puts depth on its own topic. Without --depth-topic the error names the topics and the
    flag (exit 2); with it, the frames are read."""
    from real.bag import BagWriter
    from real.messages import CameraInfo, DepthImage
    from scenes.contract import D435_DEPTH

    topic, t0 = "/camera/aligned_depth_to_color/image_raw", 1_700_000_000_000_000_000
    h, w = real_metres[0].shape
    with BagWriter(tmp_path / "bag") as bag:
        bag.write("/camera/depth/camera_info", CameraInfo.from_intrinsics(D435_DEPTH.scaled(w, h), t0, "cam"),
                  log_ns=t0)
        for i, d in enumerate(real_metres):
            bag.write(topic, DepthImage.from_metres(d, t0 + i, "cam"), log_ns=t0 + i)
    base = [sys.executable, "-m", "twin.cli", "gap", str(tmp_path / "bag"), "--out", str(tmp_path / "report")]
    refused = subprocess.run(base, capture_output=True, text=True)
    assert refused.returncode == 2 and topic in refused.stderr and "--depth-topic" in refused.stderr
    assert "Traceback" not in refused.stderr
    read = subprocess.run([*base, "--depth-topic", topic], capture_output=True, text=True)
    assert read.returncode == 0, read.stderr
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert report["recordings"][0]["summary"]["frames"] == len(real_metres)
