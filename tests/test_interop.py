"""Bags, UMI stores, MCAP, rerun and LeRobot: every imported value and stamp against what was written."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest
from bag_builders import (
    NS,
    Msgs,
    recording,
    ros1_types,
    ros2_types,
    write_ros1_bag,
    write_ros2_bag,
    write_umi_store,
)
from helpers import file_digest, make_episode
from scipy.spatial.transform import Rotation

from tacumi_transfer.cli.main import main
from tacumi_transfer.episode import read_episode, write_episode

pytest.importorskip("rosbags", reason="the [ros] extra is not installed")

BASE = {
    "right/ft_wrench": {"topic": "/bota/wrench"},
    "right/tracker_pose": {"topic": "/vive/right/pose"},
}


def _full_bag(path, rec, storage="mcap", header_lag_ns=2_000_000):
    """Every supported type; receive (log) time = header stamp + ``header_lag_ns``."""
    m = Msgs(ros2_types())
    t_ft, ft = rec["ft"]
    t_p, pose = rec["pose"]
    t_pl, pose_l = rec["pose_left"]
    t_i, img = rec["img"]
    t_j, q, dq, tau = rec["joints"]
    lag = header_lag_ns
    topics = {
        "/bota/wrench": (
            "geometry_msgs/msg/WrenchStamped",
            [(int(t) + lag, m.wrench(int(t), w)) for t, w in zip(t_ft, ft, strict=True)],
        ),
        "/vive/right/pose": (
            "geometry_msgs/msg/PoseStamped",
            [(int(t) + lag, m.pose(int(t), p)) for t, p in zip(t_p, pose, strict=True)],
        ),
        # /tf carries both trackers and a distractor; the map selects the left one by child frame
        "/tf": (
            "tf2_msgs/msg/TFMessage",
            [
                (int(t) + lag, m.tf(int(t), [("vive_tracker_left", p), ("other", p * 0 + [0, 0, 0, 0, 0, 0, 1])]))
                for t, p in zip(t_pl, pose_l, strict=True)
            ],
        ),
        "/gelsight/image_raw": (
            "sensor_msgs/msg/Image",
            [(int(t) + lag, m.image(int(t), f, "bgr8")) for t, f in zip(t_i, img, strict=True)],
        ),
        "/camera/mono": (
            "sensor_msgs/msg/Image",
            [(int(t) + lag, m.image(int(t), f, "mono8")) for t, f in zip(t_i, img, strict=True)],
        ),
        "/camera/color/image_raw/compressed": (
            "sensor_msgs/msg/CompressedImage",
            [(int(t) + lag, m.compressed(int(t), f, "png")) for t, f in zip(t_i, img, strict=True)],
        ),
        "/camera/jpeg": (
            "sensor_msgs/msg/CompressedImage",
            [(int(t) + lag, m.compressed(int(t), f, "jpeg")) for t, f in zip(t_i, img, strict=True)],
        ),
        "/franka/joint_states": (
            "sensor_msgs/msg/JointState",
            [(int(t) + lag, m.joints(int(t), a, b, c)) for t, a, b, c in zip(t_j, q, dq, tau, strict=True)],
        ),
        "/tacumi/lock": (
            "std_msgs/msg/Bool",
            [(int(t), m.scalar("std_msgs/msg/Bool", bool(v))) for t, v in zip(*rec["lock"], strict=True)],
        ),
        "/tacumi/trigger": (
            "std_msgs/msg/Int8",
            [(int(t), m.scalar("std_msgs/msg/Int8", int(v))) for t, v in zip(*rec["trigger"], strict=True)],
        ),
        "/tacumi/width": (
            "std_msgs/msg/Float64",
            [(int(t), m.scalar("std_msgs/msg/Float64", float(v))) for t, v in zip(*rec["width"], strict=True)],
        ),
    }
    return write_ros2_bag(path, topics, storage)


FULL_MAP = {"stamp": "header", "streams": {
    "right/ft_wrench": {"topic": "/bota/wrench"},
    "right/tracker_pose": {"topic": "/vive/right/pose"},
    "left/tracker_pose": {"topic": "/tf", "child_frame": "vive_tracker_left"},
    "left/tactile_image": {"topic": "/gelsight/image_raw"},
    "right/tactile_image": {"topic": "/camera/mono"},
    "scene/camera_rgb": {"topic": "/camera/color/image_raw/compressed"},
    "right/joint_position": {"topic": "/franka/joint_states"},
    "right/joint_velocity": {"topic": "/franka/joint_states"},
    "right/joint_torque": {"topic": "/franka/joint_states"},
    "right/lock_state": {"topic": "/tacumi/lock"},
    "right/trigger_state": {"topic": "/tacumi/trigger"},
    "right/gripper_width": {"topic": "/tacumi/width"},
}}


def _write_map(tmp_path, doc, name="map.yaml"):
    import yaml

    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def full_bag(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    rec = recording(0)
    return _full_bag(root / "full_mcap", rec), rec


def _origin(rec) -> int:
    return min(int(rec[k][0][0]) for k in ("ft", "pose", "pose_left", "img", "joints"))


def test_ros2_mcap_bag_imports_every_stream_value_and_header_stamp(full_bag, tmp_path, capsys):
    bag, rec = full_bag
    out = tmp_path / "ep.h5"
    assert main(["import", "rosbag", str(bag), "--topics", str(_write_map(tmp_path, FULL_MAP)), "--out", str(out),
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    ep = read_episode(out)
    t0 = _origin(rec)

    def times(ns):
        return (np.asarray(ns, np.int64) - t0) / NS

    def check(key, ns, values, exact=True):
        s = ep.streams[key]
        np.testing.assert_allclose(s.timestamps, times(ns), atol=1e-9, rtol=0)
        if exact:
            np.testing.assert_array_equal(s.data, values)

    check("right/ft_wrench", *rec["ft"])
    check("right/tracker_pose", *rec["pose"])
    check("left/tracker_pose", *rec["pose_left"])
    check("left/tactile_image", *rec["img"])  # bgr8 -> rgb
    check("right/tactile_image", rec["img"][0], np.repeat(rec["img"][1][..., :1], 3, axis=3))  # mono8
    check("scene/camera_rgb", *rec["img"])  # PNG is lossless
    t_j, q, dq, tau = rec["joints"]
    check("right/joint_position", t_j, q)
    check("right/joint_velocity", t_j, dq)
    check("right/joint_torque", t_j, tau)
    # std_msgs carry no header: the receive time is used and the report says so
    check("right/lock_state", *rec["lock"])
    check("right/trigger_state", *rec["trigger"])
    check("right/gripper_width", *rec["width"])
    assert ep.streams["right/tracker_pose"].rate_hz == pytest.approx(60.0, rel=1e-3)
    by_key = {s["key"]: s for s in report["streams"]}
    assert by_key["right/ft_wrench"]["header_minus_receive_ms"] == pytest.approx(-2.0)
    assert by_key["right/lock_state"]["stamp"] == "log (no header)"
    assert by_key["right/lock_state"]["header_minus_receive_ms"] is None
    assert report["clock_origin_ns"] == t0
    assert ep.metadata.stage.stage == "recorded" and ep.metadata.stage.source == str(bag)


def test_compressed_jpeg_decodes_like_opencv(full_bag, tmp_path):
    import cv2

    from tacumi_transfer.interop.rosbag import import_rosbag

    bag, rec = full_bag
    doc = {"streams": {"scene/camera_rgb": {"topic": "/camera/jpeg"}}}
    ep, _ = import_rosbag(bag, doc)
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=ros2_types()) as r:
        con = [c for c in r.connections if c.topic == "/camera/jpeg"]
        for i, (c, _, raw) in enumerate(r.messages(connections=con)):
            msg = r.deserialize(raw, c.msgtype)
            ref = cv2.cvtColor(cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            diff = np.abs(ep.streams["scene/camera_rgb"].data[i].astype(int) - ref.astype(int))
            assert diff.max() <= 2  # two JPEG decoders (Pillow, OpenCV) agree to rounding


def test_log_stamps_use_the_receive_time(full_bag, tmp_path):
    from tacumi_transfer.interop.rosbag import import_rosbag

    bag, rec = full_bag
    ep, report = import_rosbag(bag, {"stamp": "log", "streams": BASE})
    t_ft = rec["ft"][0] + 2_000_000
    t_p = rec["pose"][0] + 2_000_000
    origin = min(t_ft[0], t_p[0])
    np.testing.assert_allclose(ep.streams["right/ft_wrench"].timestamps, (t_ft - origin) / NS, atol=1e-9)
    np.testing.assert_allclose(ep.streams["right/tracker_pose"].timestamps, (t_p - origin) / NS, atol=1e-9)


def test_ros2_sqlite3_bag_imports_the_same_values(tmp_path):
    from tacumi_transfer.interop.rosbag import import_rosbag

    rec = recording(1, duration=0.5)
    m = Msgs(ros2_types())
    bag = write_ros2_bag(
        tmp_path / "sqlite_bag",
        {
            "/bota/wrench": (
                "geometry_msgs/msg/WrenchStamped",
                [(int(t), m.wrench(int(t), w)) for t, w in zip(*rec["ft"], strict=True)],
            ),
            "/vive/right/pose": (
                "geometry_msgs/msg/PoseStamped",
                [(int(t), m.pose(int(t), p)) for t, p in zip(*rec["pose"], strict=True)],
            ),
        },
        storage="sqlite3",
    )
    assert list(bag.glob("*.db3"))
    ep, _ = import_rosbag(bag, {"streams": BASE})
    np.testing.assert_array_equal(ep.streams["right/ft_wrench"].data, rec["ft"][1])
    np.testing.assert_array_equal(ep.streams["right/tracker_pose"].data, rec["pose"][1])
    np.testing.assert_allclose(ep.streams["right/tracker_pose"].timestamps,
                               (rec["pose"][0] - rec["ft"][0][0]) / NS, atol=1e-9)


def _nine_name_joint_bag(tmp_path, names, q):
    """A bag whose JointState carries ``names`` (a real driver's: fingers first) beside a wrench and a pose."""
    rec = recording(2, duration=0.3)
    m = Msgs(ros2_types())
    t_j = rec["ft"][0][::10]
    JointState = m.T["sensor_msgs/msg/JointState"]
    joints = [(int(t), JointState(m.header(int(t), "base"), list(names), q[k], q[k] * 0.1, q[k] * 2.0))
              for k, t in enumerate(t_j)]
    topics = {"/bota/wrench": ("geometry_msgs/msg/WrenchStamped",
                               [(int(t), m.wrench(int(t), w)) for t, w in zip(*rec["ft"], strict=True)]),
              "/vive/right/pose": ("geometry_msgs/msg/PoseStamped",
                                   [(int(t), m.pose(int(t), p)) for t, p in zip(*rec["pose"], strict=True)]),
              "/joint_states": ("sensor_msgs/msg/JointState", joints)}
    return write_ros2_bag(tmp_path / "joint_bag", topics), len(t_j)


def test_regression_a_joint_state_with_finger_joints_is_selected_by_name_not_taken_nine_wide(tmp_path):
    """A JointState with nine names, fingers first, imported as a nine-wide joint_position with the names
    ignored; the topic map now names the arm's joints and the values are picked by name."""
    from tacumi_transfer.errors import InputError
    from tacumi_transfer.interop.rosbag import import_rosbag

    names = ["panda_finger_joint1", "panda_finger_joint2"] + [f"panda_joint{i}" for i in range(1, 8)]
    rng = np.random.default_rng(0)
    q = rng.normal(size=(40, 9))
    bag, n = _nine_name_joint_bag(tmp_path, names, q)
    streams = dict(BASE)
    with pytest.raises(InputError, match=r"gripper joints \['panda_finger_joint1', 'panda_finger_joint2'\]"):
        import_rosbag(bag, {"streams": streams | {"right/joint_position": {"topic": "/joint_states"}}})
    arm = [f"panda_joint{i}" for i in (7, 6, 5, 4, 3, 2, 1)]  # any order: the stream stores the map's
    ep, _ = import_rosbag(bag, {"streams": streams | {
        "right/joint_position": {"topic": "/joint_states", "joints": arm},
        "right/joint_torque": {"topic": "/joint_states", "joints": arm}}})
    want = [names.index(a) for a in arm]
    np.testing.assert_array_equal(ep.streams["right/joint_position"].data, q[:n, want])
    np.testing.assert_array_equal(ep.streams["right/joint_torque"].data, q[:n, want] * 2.0)
    with pytest.raises(InputError, match=r"lacks joint\(s\) \['fr3_joint1'\]") as exc:
        import_rosbag(bag, {"streams": streams | {"right/joint_position": {"topic": "/joint_states",
                                                                          "joints": ["fr3_joint1"]}}})
    assert exc.value.stream == "right/joint_position" and exc.value.index == 0


def test_rows_packed_in_blocks_import_bit_for_bit_as_one_list_and_a_shorter_joint_state_is_refused_at_its_index(
        tmp_path, monkeypatch):
    """The importer packs every 4096 messages' values into an array (memory per message 230 -> 64 bytes); with
    7-row blocks, every stream of a bag imports exactly as with blocks longer than the bag, and a JointState
    message with fewer values than the first is refused at its own index."""
    from tacumi_transfer.errors import InputError
    from tacumi_transfer.interop import rosbag

    names = [f"panda_joint{i}" for i in range(1, 8)]
    q = np.random.default_rng(1).normal(size=(40, 7))
    bag, n = _nine_name_joint_bag(tmp_path, names, q)
    topic_map = {"streams": dict(BASE) | {"right/joint_position": {"topic": "/joint_states"}}}
    whole, _ = rosbag.import_rosbag(bag, topic_map)
    monkeypatch.setattr(rosbag, "_BLOCK_ROWS", 7)
    packed, _ = rosbag.import_rosbag(bag, topic_map)
    assert sorted(packed.streams) == sorted(whole.streams)
    for key, stream in whole.streams.items():
        assert len(stream.data) > 7
        np.testing.assert_array_equal(packed.streams[key].data, stream.data)
        np.testing.assert_array_equal(packed.streams[key].timestamps, stream.timestamps)

    m = Msgs(ros2_types())
    JointState = m.T["sensor_msgs/msg/JointState"]
    t0 = 1_700_000_000 * NS
    msgs = [(t0 + k * 1_000_000, JointState(m.header(t0 + k * 1_000_000, "base"), names[:7 if k != 9 else 6],
                                            q[k, :7 if k != 9 else 6], q[k, :7 if k != 9 else 6],
                                            q[k, :7 if k != 9 else 6])) for k in range(12)]
    short = write_ros2_bag(tmp_path / "short_bag", {"/joint_states": ("sensor_msgs/msg/JointState", msgs)})
    with pytest.raises(InputError, match="JointState position field has 6 values, the first message 7") as exc:
        rosbag.import_rosbag(short, {"streams": {"right/joint_position": {"topic": "/joint_states"}}})
    assert exc.value.index == 9 and exc.value.stream == "right/joint_position"


def test_ros1_bag_imports_wrench_pose_and_images(tmp_path):
    from tacumi_transfer.interop.rosbag import import_rosbag

    rec = recording(2, duration=0.5)
    m = Msgs(ros1_types(), ros1=True)
    bag = write_ros1_bag(
        tmp_path / "demo.bag",
        {
            "/bota/wrench": (
                "geometry_msgs/msg/WrenchStamped",
                [(int(t), m.wrench(int(t), w)) for t, w in zip(*rec["ft"], strict=True)],
            ),
            "/vive/right/pose": (
                "geometry_msgs/msg/PoseStamped",
                [(int(t), m.pose(int(t), p)) for t, p in zip(*rec["pose"], strict=True)],
            ),
            "/gelsight/image_raw": (
                "sensor_msgs/msg/Image",
                [(int(t), m.image(int(t), f, "rgb8")) for t, f in zip(*rec["img"], strict=True)],
            ),
        },
    )
    ep, _ = import_rosbag(bag, {"streams": {**BASE, "left/tactile_image": {"topic": "/gelsight/image_raw"}}},
                          tmp_path / "ep.h5")
    ep = read_episode(tmp_path / "ep.h5")
    np.testing.assert_array_equal(ep.streams["right/ft_wrench"].data, rec["ft"][1])
    np.testing.assert_array_equal(ep.streams["left/tactile_image"].data, rec["img"][1])
    np.testing.assert_allclose(ep.streams["left/tactile_image"].timestamps,
                               (rec["img"][0] - rec["ft"][0][0]) / NS, atol=1e-9)


def test_inspect_lists_topics_and_proposes_a_map(full_bag, capsys):
    bag, rec = full_bag
    assert main(["inspect", str(bag), "--json"]) == 0
    inv = json.loads(capsys.readouterr().out)
    topics = {t["topic"]: t for t in inv["topics"]}
    assert topics["/bota/wrench"]["count"] == len(rec["ft"][0])
    assert topics["/bota/wrench"]["rate_hz"] == pytest.approx(1000.0, rel=1e-6)
    assert topics["/tf"]["child_frames"] == ["other", "vive_tracker_left"]
    streams = inv["proposed_map"]["streams"]
    assert streams["right/ft_wrench"] == {"topic": "/bota/wrench"}
    assert streams["left/tracker_pose"] == {"topic": "/tf", "child_frame": "vive_tracker_left"}
    assert streams["left/tactile_image"] == {"topic": "/gelsight/image_raw"}
    all_log = [int(t) + (2_000_000 if k in ("ft", "pose", "pose_left", "img", "joints") else 0)
               for k in ("ft", "pose", "pose_left", "img", "joints", "lock") for t in rec[k][0]]
    assert inv["duration_s"] == pytest.approx((max(all_log) - min(all_log)) / NS, abs=1e-9)


def _bad_stamp_bag(tmp_path):
    rec = recording(3, duration=0.2)
    m = Msgs(ros2_types())
    t, w = rec["ft"]
    stamps = t.copy()
    stamps[50], stamps[51] = stamps[51], stamps[50]  # header stamps out of order; log order fine
    return write_ros2_bag(
        tmp_path / "bad_stamps",
        {
            "/bota/wrench": (
                "geometry_msgs/msg/WrenchStamped",
                [(int(lt), m.wrench(int(s), x)) for lt, s, x in zip(t, stamps, w, strict=True)],
            ),
            "/vive/right/pose": (
                "geometry_msgs/msg/PoseStamped",
                [(int(a), m.pose(int(a), p)) for a, p in zip(*rec["pose"], strict=True)],
            ),
            "/chatter": ("std_msgs/msg/String", [(int(t[0]), Msgs(ros2_types()).scalar("std_msgs/msg/String", "hi"))]),
        },
    )


@pytest.mark.parametrize("case", ["missing_topic", "unsupported_type", "wrong_stream_type", "non_monotonic",
                                  "unknown_stream", "tf_without_child", "tf_child_absent", "truncated", "empty",
                                  "not_a_bag"])
def test_bad_bag_or_map_is_one_line_exit_2_and_nothing_written(case, full_bag, tmp_path, capsys):
    bag, _ = full_bag
    doc = {"streams": dict(BASE)}
    if case == "missing_topic":
        doc["streams"]["right/lock_state"] = {"topic": "/not/there"}
        expect = "/not/there is not in the bag"
    elif case == "unsupported_type":
        bag = _bad_stamp_bag(tmp_path)
        doc["streams"]["right/lock_state"] = {"topic": "/chatter"}
        expect = "unsupported message type std_msgs/msg/String"
    elif case == "wrong_stream_type":
        doc["streams"]["right/ft_wrench"] = {"topic": "/vive/right/pose"}
        expect = "cannot feed a ft_wrench stream"
    elif case == "non_monotonic":
        bag = _bad_stamp_bag(tmp_path)
        expect = "index 51: topic /bota/wrench: header stamps are not strictly increasing"
    elif case == "unknown_stream":
        doc["streams"]["right/force"] = {"topic": "/bota/wrench"}
        expect = "unknown stream 'right/force'"
    elif case == "tf_without_child":
        doc["streams"]["left/tracker_pose"] = {"topic": "/tf"}
        expect = "give the transform's child_frame"
    elif case == "tf_child_absent":
        doc["streams"]["left/tracker_pose"] = {"topic": "/tf", "child_frame": "vive_tracker_right"}
        expect = "no transform with child frame vive_tracker_right"
    elif case == "truncated":
        mcap = next(bag.glob("*.mcap"))
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
        bag, expect = cut, "cut.mcap"
    elif case == "empty":
        bag = tmp_path / "empty.bag"
        bag.write_bytes(b"")
        expect = "bag file is empty"
    else:
        bag = tmp_path / "notes.bag"
        bag.write_text("not a bag at all\n" * 10)
        expect = "not a readable ROS bag"
    out = tmp_path / "out" / "ep.h5"
    code = main(["import", "rosbag", str(bag), "--topics", str(_write_map(tmp_path, doc)), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert expect in err
    assert not out.exists() and not list(tmp_path.glob("out/.*part"))


def test_a_missing_extra_names_the_extra_to_install(full_bag, tmp_path, capsys, monkeypatch):
    bag, _ = full_bag
    monkeypatch.setitem(sys.modules, "rosbags", None)  # import now raises ImportError
    code = main(["inspect", str(bag)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "optional extra [ros]" in err and "pip install 'tacumi-transfer[ros]'" in err


def test_extras_in_pyproject_provide_the_modules_the_code_asks_for():
    import tomllib
    from pathlib import Path

    from tacumi_transfer._extras import EXTRAS

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    declared = project["optional-dependencies"]
    import_names = {"rosbags": "rosbags", "zarr": "zarr", "numcodecs": "numcodecs", "imagecodecs": "imagecodecs",
                    "pyarrow": "pyarrow", "pandas": "pandas", "rerun-sdk": "rerun", "franky-sim": "franky_sim"}
    for extra, modules in EXTRAS.items():
        packages = {d.split("[")[0].split("=")[0].split(">")[0].split("<")[0].strip() for d in declared[extra]}
        assert set(modules) <= {import_names.get(p, p) for p in packages}, extra
    assert not any(m in " ".join(project["dependencies"]) for m in ("rosbags", "zarr", "pyarrow", "rerun"))


# --- MCAP export: the round trip -------------------------------------------------------------------

def test_mcap_round_trip_is_exact(tmp_path, capsys):
    ep = make_episode(4)
    src = write_episode(tmp_path / "ep.h5", ep)
    digest = file_digest(src)
    mcap = tmp_path / "ep.mcap"
    assert main(["export", "mcap", str(src), "--out", str(mcap)]) == 0
    capsys.readouterr()
    assert main(["inspect", str(mcap), "--json"]) == 0
    proposed = json.loads(capsys.readouterr().out)["proposed_map"]
    from tacumi_transfer.interop.rosbag import import_rosbag
    back, _ = import_rosbag(mcap, proposed)
    assert set(back.streams) == set(ep.streams)
    origin = min(float(s.timestamps[0]) for s in ep.streams.values())
    for key, s in ep.streams.items():
        b = back.streams[key]
        np.testing.assert_allclose(b.timestamps, np.asarray(s.timestamps) - origin, atol=1e-9, rtol=0)
        np.testing.assert_array_equal(b.data, np.asarray(s.data).astype(b.data.dtype))
    # the same trackers also arrive through /tf, selected by child frame
    via_tf, _ = import_rosbag(
        mcap, {"streams": {"left/tracker_pose": {"topic": "/tf", "child_frame": "left_tracker_pose"}}}
    )
    np.testing.assert_array_equal(via_tf.streams["left/tracker_pose"].data, ep.streams["left/tracker_pose"].data)
    assert file_digest(src) == digest  # the input is never modified


def test_mcap_file_carries_ros2msg_schemas_foxglove_can_decode(tmp_path):
    from tacumi_transfer.interop.mcap import export_mcap

    export_mcap(make_episode(5), tmp_path / "ep.mcap")
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "ep.mcap"]) as r:  # no default typestore: the file's own schemas must suffice
        types = {c.topic: c.msgtype for c in r.connections}
        assert types["/tacumi/right/ft_wrench"] == "geometry_msgs/msg/WrenchStamped"
        assert types["/tf"] == "tf2_msgs/msg/TFMessage"
        con = [c for c in r.connections if c.topic == "/tacumi/right/ft_wrench"]
        _, _, raw = next(iter(r.messages(connections=con)))
        assert r.deserialize(raw, con[0].msgtype).header.frame_id == "ft_sensor"
    head = (tmp_path / "ep.mcap").read_bytes()[:8]
    assert head == b"\x89MCAP0\r\n"


# --- UMI zarr --------------------------------------------------------------------------------------

@pytest.mark.parametrize("zip_store", [False, True])
def test_umi_store_becomes_one_episode_per_demonstration(tmp_path, zip_store, capsys):
    pytest.importorskip("zarr", reason="the [umi] extra is not installed")
    store = tmp_path / ("umi.zarr.zip" if zip_store else "umi.zarr")
    arrays = write_umi_store(store, episode_ends=(12, 30), zip_store=zip_store, with_timestamps=zip_store)
    out = tmp_path / "episodes"
    assert main(["import", "umi-zarr", str(store), "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frames"] == [12, 18]
    for e, (lo, hi) in enumerate(((0, 12), (12, 30))):
        ep = read_episode(result["episodes"][e])
        pose = ep.streams["right/tracker_pose"].data
        np.testing.assert_allclose(pose[:, :3], arrays["robot0_eef_pos"][lo:hi], atol=1e-12)
        R_ref = Rotation.from_rotvec(arrays["robot0_eef_rot_axis_angle"][lo:hi]).as_matrix()
        np.testing.assert_allclose(Rotation.from_quat(pose[:, 3:]).as_matrix(), R_ref, atol=1e-12)
        np.testing.assert_allclose(ep.streams["right/gripper_width"].data, arrays["robot0_gripper_width"][lo:hi, 0])
        np.testing.assert_array_equal(ep.streams["right/camera_rgb"].data, arrays["camera0_rgb"][lo:hi])
        ts = ep.streams["right/tracker_pose"].timestamps
        if zip_store:
            np.testing.assert_allclose(ts, arrays["timestamp"][lo:hi] - arrays["timestamp"][lo], atol=1e-12)
        else:
            np.testing.assert_allclose(ts, np.arange(hi - lo) / 59.94, atol=1e-12)
        assert ep.metadata.extra["tracker_is_tcp"] is True


def test_umi_store_without_episode_ends_is_refused(tmp_path, capsys):
    pytest.importorskip("zarr", reason="the [umi] extra is not installed")
    store = tmp_path / "umi.zarr"
    write_umi_store(store)
    import shutil

    shutil.rmtree(store / "meta" / "episode_ends")
    code = main(["import", "umi-zarr", str(store), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "meta/episode_ends" in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.glob("out/*.h5"))


# --- rerun -----------------------------------------------------------------------------------------

def test_rerun_recording_holds_every_sample(tmp_path):
    pytest.importorskip("rerun", reason="the [rerun] extra is not installed")
    import rerun.chunk as rrc

    ep = make_episode(6)
    src = write_episode(tmp_path / "ep.h5", ep)
    assert main(["export", "rerun", str(src), "--out", str(tmp_path / "ep.rrd")]) == 0
    rows: dict[str, int] = {}
    wrench = []
    for chunk in rrc.RrdReader(str(tmp_path / "ep.rrd")).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        if chunk.entity_path == "/right/ft_wrench":
            batch = chunk.to_record_batch()
            wrench.extend(batch.column("Scalars:scalars").to_pylist())
    for key, s in ep.streams.items():
        assert rows[f"/{key}"] == len(s.timestamps), key
    np.testing.assert_allclose(np.asarray(wrench), ep.streams["right/ft_wrench"].data)
    assert not list(tmp_path.glob(".*part"))


# --- LeRobot v3 ------------------------------------------------------------------------------------

def _robot_episode(seed: int):
    from tacumi_transfer.episode import Stream

    ep = make_episode(seed)
    t = np.arange(3000) / 1000.0
    rng = np.random.default_rng(seed)
    for arm in ("left", "right"):
        ep.add(Stream(arm, "joint_position", t, np.cumsum(rng.normal(0, 1e-3, (len(t), 7)), axis=0)))
    return ep


@pytest.fixture(scope="module")
def lerobot_export(tmp_path_factory):
    pytest.importorskip("pyarrow", reason="the [lerobot] extra is not installed")
    root = tmp_path_factory.mktemp("lerobot")
    eps = [write_episode(root / f"ep{i}.h5", _robot_episode(i)) for i in range(2)]
    out = root / "dataset"
    assert main(["export", "lerobot", str(eps[0]), str(eps[1]), "--out", str(out), "--fps", "30",
                 "--robot-type", "panda"]) == 0
    return out, eps


def test_regression_the_lerobot_export_records_where_in_the_recording_frame_0_lies(lerobot_export):
    """Frame 0 lay 0.033 s after the episode's start and nothing said so: each episode's row now gives it, and
    frame k's value is the recording's at tacumi/source_start_s + k / fps."""
    import pyarrow.parquet as pq

    out, eps = lerobot_export
    rows = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    for row, ep_path in zip(rows, eps, strict=True):
        src = read_episode(ep_path)
        t0 = row["tacumi/source_start_s"]
        assert row["tacumi/source"] == str(ep_path) and 0.0 < t0 < 0.2
        # the common span starts where the last stream starts
        assert t0 >= max(float(s.timestamps[0]) for s in src.streams.values()) - 1e-9
        data = pq.read_table(out / "data" / "chunk-000" / f"file-{row['data/file_index']:03d}.parquet").to_pylist()
        assert data[0]["timestamp"] == 0.0 and data[0]["episode_index"] == row["episode_index"]


def test_lerobot_export_has_the_v3_layout_and_consistent_metadata(lerobot_export):
    import pandas as pd
    import pyarrow.parquet as pq

    out, eps = lerobot_export
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30 and info["total_episodes"] == 2
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in episodes] == [0, 1]
    assert episodes[0]["dataset_from_index"] == 0
    assert episodes[1]["dataset_from_index"] == episodes[0]["dataset_to_index"]
    assert info["total_frames"] == episodes[1]["dataset_to_index"] == sum(e["length"] for e in episodes)
    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")
    assert list(tasks.index) == ["cable_mounting"] and list(tasks["task_index"]) == [0]
    stats = json.loads((out / "meta" / "stats.json").read_text())
    frames = []
    for e in episodes:
        path = out / info["data_path"].format(chunk_index=e["data/chunk_index"], file_index=e["data/file_index"])
        table = pq.read_table(path)
        assert table.num_rows == e["length"]
        assert set(table.column_names) == set(info["features"])
        frames.append(table)
        ts = np.asarray(table.column("timestamp"))
        np.testing.assert_allclose(np.diff(ts), 1 / 30, atol=1e-6)  # LeRobot's timestamp-sync check
        np.testing.assert_array_equal(np.asarray(table.column("index")),
                                      np.arange(e["dataset_from_index"], e["dataset_to_index"]))
    for feat in ("observation.right.ft_wrench", "observation.state", "action"):
        values = np.concatenate([np.asarray(t.column(feat).to_pylist()) for t in frames])
        assert info["features"][feat]["shape"] == [values.shape[1]]
        np.testing.assert_allclose(stats[feat]["mean"], values.mean(axis=0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(stats[feat]["max"], values.max(axis=0), rtol=1e-6)
    assert info["features"]["observation.state"]["shape"] == [14]
    assert stats["observation.images.scene_camera_rgb"]["mean"][0][0][0] == pytest.approx(0.5, abs=0.05)


def test_lerobot_export_values_follow_the_episode_streams(lerobot_export):
    """Poses interpolated and images taken nearest-previous at the frame times, the action the next state."""
    import io

    import pyarrow.parquet as pq
    from PIL import Image

    out, eps = lerobot_export
    src = read_episode(eps[0])
    table = pq.read_table(out / "data/chunk-000/file-000.parquet")
    t_first = max(float(s.timestamps[0]) for s in src.streams.values())
    t_frames = t_first + np.asarray(table.column("frame_index")) / 30
    pose = np.asarray(table.column("observation.right.tracker_pose").to_pylist())
    s = src.streams["right/tracker_pose"]
    for j in range(3):
        np.testing.assert_allclose(pose[:, j], np.interp(t_frames, s.timestamps, s.data[:, j]), atol=1e-6)
    cam = src.streams["scene/camera_rgb"]
    k = 17
    idx = np.searchsorted(cam.timestamps, t_frames[k] + 1e-9) - 1
    png = table.column("observation.images.scene_camera_rgb")[k].as_py()["bytes"]
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png))), cam.data[idx])
    state = np.asarray(table.column("observation.state").to_pylist())
    action = np.asarray(table.column("action").to_pylist())
    np.testing.assert_array_equal(action[:-1], state[1:])
    labels = np.asarray(table.column("event_label"))
    assert set(np.unique(labels)) <= {0, 1, 2, 4} and (labels == 1).any()


def test_lerobot_export_streams_images_in_row_groups_whose_pooled_statistics_equal_numpys_over_every_frame(
        lerobot_export):
    """The export encodes images 64 frames at a time (bounded memory) and accumulates their statistics frame
    by frame: over every decoded frame of both episodes, numpy's own per-channel min/max/mean/std agree."""
    import io

    import pyarrow.parquet as pq
    from PIL import Image

    from tacumi_transfer.interop.lerobot import IMAGE_BATCH

    out, eps = lerobot_export
    feature = "observation.images.scene_camera_rgb"
    frames = []
    for e in range(len(eps)):
        path = out / f"data/chunk-000/file-{e:03d}.parquet"
        n = pq.ParquetFile(path).metadata.num_rows
        assert n > IMAGE_BATCH and pq.ParquetFile(path).num_row_groups == -(-n // IMAGE_BATCH)
        frames += [np.asarray(Image.open(io.BytesIO(cell["bytes"])))
                   for cell in pq.read_table(path, columns=[feature]).column(feature).to_pylist()]
    v = np.stack(frames).reshape(-1, 3) / 255.0
    stats = json.loads((out / "meta" / "stats.json").read_text())[feature]
    for name, expected in (("min", v.min(0)), ("max", v.max(0)), ("mean", v.mean(0)), ("std", v.std(0))):
        np.testing.assert_allclose(np.asarray(stats[name]).reshape(3), expected, rtol=1e-9, atol=1e-12)
    assert stats["count"] == [len(frames)]


def test_lerobot_export_loads_with_hugging_face_datasets_the_way_lerobot_reads_it(lerobot_export, tmp_path,
                                                                                   monkeypatch):
    """LeRobotDataset casts each data parquet to features built from info.json (image -> Image, shape [1] ->
    Value, [n] -> fixed-length Sequence); datasets, an independent reader, must accept and decode them."""
    datasets = pytest.importorskip("datasets", reason="Hugging Face datasets is not installed")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf"))
    out, eps = lerobot_export
    info = json.loads((out / "meta" / "info.json").read_text())
    features = {}
    for key, ft in info["features"].items():
        if ft["dtype"] == "image":
            features[key] = datasets.Image()
        elif ft["shape"] == [1]:
            features[key] = datasets.Value(ft["dtype"])
        else:
            features[key] = datasets.Sequence(length=ft["shape"][0], feature=datasets.Value(ft["dtype"]))
    files = sorted(str(p) for p in (out / "data").rglob("*.parquet"))
    ds = datasets.Dataset.from_parquet(files, features=datasets.Features(features), cache_dir=str(tmp_path / "hf"))
    assert len(ds) == info["total_frames"]
    ds.set_format("torch")
    frame = ds[int(info["total_frames"]) - 1]
    h, w, c = info["features"]["observation.images.scene_camera_rgb"]["shape"]
    assert tuple(frame["observation.images.scene_camera_rgb"].shape) == (c, h, w)
    assert tuple(frame["observation.state"].shape) == (14,) and int(frame["episode_index"]) == 1
    src = read_episode(eps[1])
    assert frame["observation.right.lock_state"].item() in (0, 1)
    assert int(frame["index"]) == info["total_frames"] - 1 and src.metadata.task == "cable_mounting"


def test_lerobot_export_loads_with_lerobots_own_loader(lerobot_export, monkeypatch):
    if not os.environ.get("TACUMI_REQUIRE_LEROBOT"):  # CI's Python 3.12 run sets it: there a skip is a failure
        pytest.importorskip("lerobot", reason="lerobot cannot be installed here: 0.5+ needs Python >= 3.12 and 0.6.1 "
                                              "needs torch < 2.12, beside torch 2.14.1 on Python 3.11 "
                                              "(shared/REFERENCE.md); the v3 layout is checked above instead")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    out, _ = lerobot_export
    ds = LeRobotDataset("local/tacumi", root=out)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert len(ds) == info["total_frames"] and ds.num_episodes == 2
    assert tuple(ds[0]["observation.state"].shape) == (14,)


def test_lerobot_export_refuses_mixed_episodes_and_a_full_folder(lerobot_export, tmp_path, capsys):
    out, eps = lerobot_export
    other = write_episode(tmp_path / "hand.h5", make_episode(9))
    code = main(["export", "lerobot", str(eps[0]), str(other), "--out", str(tmp_path / "mixed")])
    err = capsys.readouterr().err
    assert code == 2 and "streams or image sizes differ" in err and not (tmp_path / "mixed").exists()
    code = main(["export", "lerobot", str(eps[0]), "--out", str(out)])
    assert code == 2 and "not empty" in capsys.readouterr().err
