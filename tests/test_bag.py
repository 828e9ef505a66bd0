"""rosbag2 bags: byte-exact round trips in MCAP and sqlite3, an independent reader, QoS metadata,
`twin bag info`, and corrupt bags (a fuzz run: clear errors, no crash, no hang)."""

from __future__ import annotations

import contextlib
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest
from samples import STAMP, depth_m, every_kind

from real.bag import BagError, BagReader, BagWriter
from real.bag_summary import summarize
from real.config import BridgeConfig
from real.messages import CameraInfo, DepthImage, Odometry, serialize
from scenes.contract import D435_DEPTH

CFG = BridgeConfig()


def topic_for(msg) -> str:
    return {"DepthImage": CFG.depth.name, "CameraInfo": CFG.camera_info.name, "Odometry": CFG.odom.name,
            "TFMessage": CFG.tf.name}.get(type(msg).__name__, CFG.cmd_vel.name)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_every_message_kind_round_trips_through_a_bag_byte_exactly(tmp_path, storage):
    msgs = every_kind()
    written = []
    with BagWriter(tmp_path / "bag", storage) as bag:
        for i, msg in enumerate(msgs):
            topic = f"{topic_for(msg)}_{i}"  # two depth encodings and two twists: one type per topic
            bag.write(topic, msg, log_ns=STAMP + i)
            written.append((topic, msg.ROS_TYPE, STAMP + i, serialize(msg)))
    with BagReader(tmp_path / "bag") as bag:
        read = [(r.topic, r.ros_type, r.time_ns, r.data) for r in bag.records()]
        decoded = [serialize(m) for _, m in bag.messages()]
    assert sorted(read) == sorted(written)
    assert sorted(decoded) == sorted(w[3] for w in written)


def test_an_independent_mcap_reader_decodes_our_bag(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    depth = DepthImage.from_metres(depth_m(), STAMP, "camera_depth_optical_frame")
    with BagWriter(tmp_path / "bag") as bag:
        bag.write(CFG.depth.name, depth)
        bag.write(CFG.odom.name, Odometry.planar(STAMP, 1.0, 2.0, 0.5))
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    seen = {}
    with open(mcap_file, "rb") as f:
        for schema, channel, _, ros in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seen[channel.topic] = (schema.name, ros)
    name, img = seen[CFG.depth.name]
    assert name == "sensor_msgs/msg/Image" and img.encoding == "16UC1" and (img.width, img.height) == (64, 48)
    assert img.header.stamp.sec * 10**9 + img.header.stamp.nanosec == STAMP
    np.testing.assert_array_equal(np.frombuffer(img.data, np.uint16).reshape(48, 64), depth.data)
    name, odom = seen[CFG.odom.name]
    assert name == "nav_msgs/msg/Odometry" and odom.pose.pose.position.y == 2.0


def test_written_bags_carry_the_configs_qos(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        bag.write(CFG.depth.name, DepthImage.from_metres(depth_m(), STAMP, "f"))
        bag.write(CFG.cmd_vel.name, every_kind()[5], log_ns=STAMP)
    qos = {t: s.qos[0] for t, s in BagReader(tmp_path / "bag").topics().items()}
    assert qos[CFG.depth.name].reliability.name == "BEST_EFFORT" and qos[CFG.depth.name].depth == 5
    assert qos[CFG.cmd_vel.name].reliability.name == "RELIABLE"
    assert "reliability: best_effort" in (tmp_path / "bag" / "metadata.yaml").read_text()  # as ros2 bag reads it


def test_a_bag_is_never_overwritten(tmp_path):
    BagWriter(tmp_path / "bag").close()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "bag")


def test_a_writer_left_by_an_exception_still_closes_the_bag(tmp_path):
    with contextlib.suppress(RuntimeError), BagWriter(tmp_path / "bag") as bag:
        bag.write(CFG.odom.name, Odometry.planar(STAMP, 0, 0, 0))
        raise RuntimeError("the recorder crashed")
    assert [r.topic for r in BagReader(tmp_path / "bag").records()] == [CFG.odom.name]


def sample_bag(path, frames: int = 12, storage: str = "mcap"):
    info = CameraInfo.from_intrinsics(D435_DEPTH.scaled(64, 48), STAMP, "camera_depth_optical_frame")
    with BagWriter(path, storage) as bag:
        for i in range(frames):
            t = STAMP + i * 33_333_333
            bag.write(CFG.camera_info.name, CameraInfo.from_intrinsics(info.intrinsics(), t, info.frame_id))
            bag.write(CFG.depth.name, DepthImage.from_metres(depth_m(seed=i), t, info.frame_id))
            bag.write(CFG.odom.name, Odometry.planar(t, 0.01 * i, 0.0, 0.0))
    return path


def test_bag_info_reports_topics_rates_encodings_and_a_clean_bill(tmp_path):
    s = summarize(sample_bag(tmp_path / "bag"), progress=False)
    depth = s.topics[CFG.depth.name]
    assert depth.count == 12 and depth.encodings == {"16UC1"} and depth.sizes == {(64, 48)}
    assert depth.rate_hz() == pytest.approx(30.0, rel=1e-3)
    assert s.warnings == []


def test_bag_info_names_topic_and_stamp_of_every_problem(tmp_path):
    cfg = CFG
    with BagWriter(tmp_path / "bag") as bag:
        bag.write(cfg.camera_info.name, CameraInfo.from_intrinsics(D435_DEPTH, STAMP, "cam"))
        for i, t in enumerate([STAMP, STAMP + 10**8, STAMP + 5 * 10**7, STAMP + 2 * 10**8, STAMP + 3 * 10**8,
                               STAMP + 2 * 10**9]):
            nan = depth_m()
            img = DepthImage.from_metres(nan, t, "cam", "32FC1")  # NaN where invalid, and 64x48 != 848x480
            bag.write(cfg.depth.name, img, log_ns=STAMP + i * 10**8 if i < 5 else STAMP + 2 * 10**9)
    text = "\n".join(summarize(tmp_path / "bag", progress=False).warnings)
    assert f"{cfg.depth.name} at 1700000123.506789012: header stamp is before the previous one" in text
    assert "NaN/inf pixels (read as invalid)" in text
    assert "64x48 image but camera_info for cam says 848x480" in text
    assert "s gap after" in text


def test_depth_without_camera_info_is_reported(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        bag.write(CFG.depth.name, DepthImage.from_metres(depth_m(), STAMP, "cam"))
    assert any("without any camera_info" in w for w in summarize(tmp_path / "bag", progress=False).warnings)


def test_twin_bag_info_cli_prints_the_table_and_fails_cleanly_on_a_non_bag(tmp_path):
    bag = sample_bag(tmp_path / "bag")
    out = subprocess.run([sys.executable, "-m", "twin.cli", "bag", "info", str(bag)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert CFG.depth.name in out.stdout and "16UC1 64x48" in out.stdout and "no problems found" in out.stdout
    (tmp_path / "empty").mkdir()
    out = subprocess.run([sys.executable, "-m", "twin.cli", "bag", "info", str(tmp_path / "empty")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "no metadata.yaml" in out.stderr and "Traceback" not in out.stderr


class HangError(Exception):
    pass


def _alarm(signum, frame):
    raise HangError


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_fuzz_corrupted_bags_give_clear_errors_never_crashes_or_hangs(tmp_path, storage):
    clean = sample_bag(tmp_path / "clean", frames=6, storage=storage)
    (data_file,) = [p for p in clean.iterdir() if p.name != "metadata.yaml"]
    original = data_file.read_bytes()
    meta = (clean / "metadata.yaml").read_text()
    rng = np.random.default_rng(0)
    outcomes = {"read": 0, "clear error": 0}
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for case in range(60):
            bag = tmp_path / f"case{case}"
            shutil.copytree(clean, bag)
            target = bag / data_file.name
            data = bytearray(original)
            kind = case % 4
            if kind == 0:  # truncated
                data = data[: int(rng.integers(0, len(data)))]
            elif kind == 1:  # random bytes flipped
                for i in rng.integers(0, len(data), int(rng.integers(1, 64))):
                    data[i] ^= int(rng.integers(1, 256))
            elif kind == 2:  # a zeroed stretch
                a = int(rng.integers(0, len(data)))
                data[a: a + int(rng.integers(1, 4096))] = bytes(min(len(data) - a, 4096))
            else:  # damaged metadata
                cut = int(rng.integers(0, len(meta)))
                (bag / "metadata.yaml").write_text(meta[:cut] + "\x00: [" + meta[cut:][:20])
            target.write_bytes(bytes(data))
            signal.alarm(20)
            try:
                summarize(bag, progress=False)
                outcomes["read"] += 1  # damage that left the bag readable is reported as warnings
            except BagError as e:
                assert str(bag) in str(e)  # names the bag
                outcomes["clear error"] += 1
            except HangError:
                pytest.fail(f"case {case} (kind {kind}) hung")
            finally:
                signal.alarm(0)
    finally:
        signal.signal(signal.SIGALRM, old)
    # Any other exception, or a hang, fails the test. Damage that leaves messages to salvage is read.
    assert sum(outcomes.values()) == 60, outcomes


WRITER = """
import sys, time
from real.bag import BagWriter
from real.messages import DepthImage
from samples import STAMP, depth_m
with BagWriter(sys.argv[1], sys.argv[2], durable_every_s=0.2) as bag:
    for i in range(100000):
        bag.write("/camera/depth/image_rect_raw", DepthImage.from_metres(depth_m(seed=i % 5), STAMP + i, "cam"))
        print(i, flush=True)
        time.sleep(0.01)
"""


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_recording_killed_halfway_still_opens_and_repairs(tmp_path, storage):
    import os

    env = {**os.environ, "PYTHONPATH": os.path.dirname(__file__)}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path / "bag"), storage], stdout=subprocess.PIPE,
                            text=True, env=env)
    written = 0
    for line in proc.stdout:
        written = int(line) + 1
        if written >= 80:
            break
    proc.kill()  # SIGKILL: no close, no metadata.yaml
    proc.wait()
    assert not (tmp_path / "bag" / "metadata.yaml").exists()
    bag = BagReader(tmp_path / "bag")
    assert bag.salvaged
    got = [m for _, m in bag.messages()]
    assert 40 <= len(got) <= written  # at most the last 0.2 s (plus buffering) is lost
    assert [m.stamp_ns for m in got] == [STAMP + i for i in range(len(got))]
    run = subprocess.run([sys.executable, "-m", "twin.cli", "bag", "repair", str(tmp_path / "bag")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    fixed = BagReader(tmp_path / "bag_repaired")
    assert not fixed.salvaged and fixed.topics()[CFG.depth.name].count == len(got)


def write_ros1_bag(path, frames_m, fx=520.9):
    """A ROS 1 bag written by rosbags' own ROS 1 writer, as a RealSense or Kinect recording ships."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    t = ts.types
    with Writer(path) as w:
        info_c = w.add_connection(CFG.camera_info.name, "sensor_msgs/msg/CameraInfo", typestore=ts)
        depth_c = w.add_connection(CFG.depth.name, "sensor_msgs/msg/Image", typestore=ts)
        for i, d in enumerate(frames_m):
            stamp = STAMP + i * 100_000_000
            header = t["std_msgs/msg/Header"](seq=i, stamp=t["builtin_interfaces/msg/Time"](
                sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="camera_depth_optical_frame")
            mm = np.round(d * 1000).astype(np.uint16)
            h, wd = mm.shape
            info = t["sensor_msgs/msg/CameraInfo"](
                header=header, height=h, width=wd, distortion_model="plumb_bob", D=np.zeros(5),
                K=np.array([fx, 0, wd / 2, 0, fx, h / 2, 0, 0, 1.0]), R=np.eye(3).ravel(), P=np.zeros(12),
                binning_x=0, binning_y=0, roi=t["sensor_msgs/msg/RegionOfInterest"](
                    x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            w.write(info_c, stamp, ts.serialize_ros1(info, "sensor_msgs/msg/CameraInfo"))
            image = t["sensor_msgs/msg/Image"](header=header, height=h, width=wd, encoding="16UC1", is_bigendian=0,
                                               step=2 * wd, data=mm.view(np.uint8).ravel())
            w.write(depth_c, stamp, ts.serialize_ros1(image, "sensor_msgs/msg/Image"))
    return path


def test_a_ros1_bag_reads_as_the_same_depth_stamps_and_intrinsics(tmp_path):
    from real.tum import bundled_sample, read_tum

    real = [f.depth for f in read_tum(bundled_sample())[:2]]
    path = write_ros1_bag(tmp_path / "robot.bag", real)
    with BagReader(path) as bag:
        assert bag.topics()[CFG.depth.name].count == 2
        got = list(bag.messages())
    depth = [m for _, m in got if isinstance(m, DepthImage)]
    info = [m for _, m in got if isinstance(m, CameraInfo)]
    # Read as CDR without conversion, ROS 1 bytes (header seq first) would not decode or would shift the pixels.
    assert [d.stamp_ns for d in depth] == [STAMP, STAMP + 100_000_000]
    for d, truth in zip(depth, real, strict=True):
        assert np.allclose(d.metres(), np.round(truth * 1000) / 1000, atol=1e-6)
    assert info[0].intrinsics().fx == 520.9  # ROS 1's upper-case K became ROS 2's k
    out = subprocess.run([sys.executable, "-m", "twin.cli", "gap", str(path), "--out", str(tmp_path / "gap")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "frames 2" in out.stdout and "from camera_info" in out.stdout


def test_record_stops_at_its_message_count_even_inside_a_batch(tmp_path):
    from real.bag import BagTransport
    from real.relay import bridge_streams, record

    with BagWriter(tmp_path / "src") as bag:
        for i in range(20):
            bag.write(CFG.odom.name, Odometry.planar(STAMP + i * 10**8, 0.1 * i, 0.0, 0.0))
    with BagTransport(read=tmp_path / "src", batch=64) as source:  # all 20 in the first batch
        stats = record(source, tmp_path / "copy", bridge_streams(CFG), max_messages=7, progress=False)
    assert stats.messages == 7 and stats.ended == "7 messages recorded"
    assert BagReader(tmp_path / "copy").topics()[CFG.odom.name].count == 7
