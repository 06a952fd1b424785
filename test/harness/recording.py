"""fjr_recorder in the tests: starting it (and a size-limited one), the lockstep publisher, reading
and checking what it wrote."""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from fjr_control.wire import stamp_ns
from harness.launch import executable_path

PUBLISHER = Path(__file__).parent / "lockstep_publisher.py"


TOPICS = ("/joint_states", "/joint_commands", "/fjr_controller/state", "/fjr_plant_sim/ground_truth")


# Fields rosbag2 (Jazzy) reads from metadata.yaml of a version 9 bag.
REQUIRED = (
    "version",
    "storage_identifier",
    "relative_file_paths",
    "duration",
    "starting_time",
    "message_count",
    "topics_with_message_count",
    "compression_format",
    "compression_mode",
    "files",
    "custom_data",
    "ros_distro",
)


def start_recorder(launcher, bag, *extra):
    return launcher.start("fjr_recorder", "--ros-args", "-p", f"output:={bag}", *extra)


def start_publisher(launcher, count, *extra):
    return launcher.start_command("publisher", [sys.executable, str(PUBLISHER), str(count), *extra])


def read_bag(bag):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        stamps = {topic: [] for topic in counts}
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.msgtype == "sensor_msgs/msg/JointState":
                stamps[connection.topic].append(stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec))
            else:
                stamps[connection.topic].append(stamp_ns(int(msg.data[0]), int(msg.data[1])))
    return counts, stamps


def check_metadata(bag, storage):
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert all(key in info for key in REQUIRED), set(REQUIRED) - set(info)
    assert info["version"] == 9 and info["storage_identifier"] == storage
    assert all((bag / name).is_file() for name in info["relative_file_paths"])
    assert info["message_count"] == sum(f["message_count"] for f in info["files"])
    assert info["message_count"] == sum(t["message_count"] for t in info["topics_with_message_count"])
    for topic in info["topics_with_message_count"]:
        meta = topic["topic_metadata"]
        assert meta["serialization_format"] == "cdr" and meta["type_description_hash"].startswith("RIHS01_")
        qos = meta["offered_qos_profiles"]
        assert qos and qos[0]["reliability"] == "reliable" and qos[0]["durability"] == "volatile"
    return info


def start_size_limited_recorder(launcher, bag, *, limit, split_period):
    """The recorder under RLIMIT_FSIZE, which stands in for a full disk: writing past ``limit``
    bytes per file fails with EFBIG (Python ignores SIGXFSZ)."""
    exe = str(executable_path("fjr_recorder"))
    wrapper = (
        "import os, resource, sys; "
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit})); "
        "os.execv(sys.argv[1], sys.argv[1:])"
    )
    args = ["--ros-args", "-p", f"output:={bag}", "-p", f"split_period:={split_period}"]
    return launcher.start_command("fjr_recorder", [sys.executable, "-c", wrapper, exe, *args])


def assert_one_write_error_line(recorder, bag):
    errors = [line for line in recorder.output.splitlines() if line.startswith("fjr_recorder:")]
    assert len(errors) == 1 and errors[0].startswith(f"fjr_recorder: error: cannot write bag {bag}: "), errors
    assert "Traceback" not in recorder.output
