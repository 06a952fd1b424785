"""fjr export: a bag as CSV (read back with the csv module) and as MCAP (read back with the mcap reader),
with every topic's fields by name and unit, and values equal to the bag's as rosbags decodes them."""

import csv
import json

import pytest
from harness.bags import ALL, run_bag

from fjr_control.cli import main
from fjr_control.wire import CONTROLLER_STATE_LAYOUT, GROUND_TRUTH_LAYOUT

STEPS = 40
RECORDS = {"fjr_controller/state": CONTROLLER_STATE_LAYOUT, "fjr_plant_sim/ground_truth": GROUND_TRUTH_LAYOUT}


def bag_messages(bag):
    """topic (no leading /) -> stamp ns -> field name -> value, decoded by rosbags, not by the package."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            topic = connection.topic.lstrip("/")
            if connection.msgtype.endswith("JointState"):
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                values = {}
                for group in ("position", "velocity", "effort"):
                    values |= {f"{group}/{j}": float(v) for j, v in zip(msg.name, getattr(msg, group), strict=False)}
            else:
                names = msg.layout.dim[0].label.split(":")[1].split(",")
                values = dict(zip(names, map(float, msg.data), strict=True))
                stamp = int(values["stamp_sec"]) * 10**9 + int(values["stamp_nanosec"])
            out.setdefault(topic, {})[stamp] = values
    return out


@pytest.fixture(scope="module", params=["sqlite3", "mcap"])
def bag(request, tmp_path_factory):
    topics = (*ALL, "/other/joint_chatter")  # and a topic the package does not know
    return run_bag(tmp_path_factory.mktemp("export") / "run", storage=request.param, steps=STEPS, topics=topics)


def test_csv_is_joined_on_the_stamp_with_named_fields_and_units(bag, tmp_path):
    out = tmp_path / "run.csv"
    assert main(["export", str(bag), "--format", "csv", "--output", str(out)]) == 0
    with out.open(newline="") as stream:
        table = list(csv.DictReader(stream))
    header = list(table[0])
    assert header[:2] == ["stamp [ns]", "time [s]"]
    for name in (
        "joint_states/position/link_joint [rad]",
        "joint_states/velocity/motor_joint [rad/s]",
        "joint_states/effort/motor_joint [N m]",
        "joint_commands/effort/motor_joint [N m]",
        "other/joint_chatter/position/motor_joint [rad]",  # a topic the package does not know: by its type
        "fjr_controller/state/f_hat [rad/s^4]",
        "fjr_controller/state/m_hat [rad/(N m s^4)]",
        "fjr_plant_sim/ground_truth/u_applied [N m]",
    ):
        assert name in header, name
    for topic, layout in RECORDS.items():  # every field of both layouts, with its declared unit
        for field in layout.described:
            assert f"{topic}/{field.name} [{field.unit}]" in header
    expected = bag_messages(bag)
    stamps = [int(row["stamp [ns]"]) for row in table]
    assert stamps == sorted(expected["joint_states"]) and len(stamps) == STEPS  # one row per stamp
    assert float(table[0]["time [s]"]) == 0.0 and float(table[-1]["time [s]"]) > 0.0
    for row, stamp in zip(table, stamps, strict=True):
        for topic in ("joint_states", "joint_commands", *RECORDS):
            for name, value in expected[topic][stamp].items():
                unit = ""
                if topic in RECORDS:
                    unit = RECORDS[topic].unit(name)
                else:
                    unit = {"position": "rad", "velocity": "rad/s", "effort": "N m"}[name.split("/")[0]]
                assert float(row[f"{topic}/{name} [{unit}]"]) == value, (topic, name, stamp)


def flatten(body, prefix=""):
    out = {}
    for key, value in body.items():
        name = f"{prefix}/{key}" if prefix else key
        out |= flatten(value, name) if isinstance(value, dict) else {name: value}
    return out


def test_mcap_has_a_json_channel_per_topic_with_named_fields(bag, tmp_path):
    from mcap.reader import make_reader

    out = tmp_path / "run.mcap"
    assert main(["export", str(bag), "--format", "mcap", "--output", str(out)]) == 0
    expected = bag_messages(bag)
    seen = {}
    with out.open("rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            topic = channel.topic.lstrip("/")
            body = flatten(json.loads(message.data))
            assert message.log_time == body["stamp_ns"]  # logged at its stamp: Foxglove's time axis
            seen.setdefault(topic, {})[body["stamp_ns"]] = body
            properties = json.loads(schema.data)["properties"]
            if topic == "joint_states":
                assert "[rad]" in properties["position"]["properties"]["link_joint"]["description"]
            if topic == "fjr_controller/state":
                assert "[rad/s^4]" in properties["f_hat"]["description"]
                assert "estimate of f" in properties["f_hat"]["description"]
    assert set(seen) == set(expected) == {"joint_states", "joint_commands", "other/joint_chatter", *RECORDS}
    for topic, messages in expected.items():
        assert sorted(seen[topic]) == sorted(messages), topic
        for stamp, values in messages.items():
            got = seen[topic][stamp]
            for name, value in values.items():
                assert got[name] == value, (topic, name, stamp)


def test_an_existing_output_or_a_bad_bag_is_one_error_line(bag, tmp_path, capsys):
    out = tmp_path / "run.csv"
    out.write_text("keep me")
    assert main(["export", str(bag), "--format", "csv", "--output", str(out)]) == 2
    assert "exists already" in capsys.readouterr().err and out.read_text() == "keep me"
    assert main(["export", str(bag), "--format", "csv", "--output", str(out), "--force"]) == 0
    assert out.read_text().startswith("stamp [ns],time [s],")
    assert main(["export", str(tmp_path / "nothing"), "--format", "mcap", "--output", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fjr: error:") and err.count("\n") == 1
    assert not (tmp_path / "x.mcap").exists() and not list(tmp_path.glob(".x.mcap.*"))  # no half file left


def test_a_record_whose_values_do_not_fit_its_label_is_refused_with_both_counts():
    from types import SimpleNamespace

    from fjr_control.analysis.export import Topic, _record
    from fjr_control.wire import CdrError

    label = CONTROLLER_STATE_LAYOUT.label
    n = len(CONTROLLER_STATE_LAYOUT.fields)
    short = SimpleNamespace(read=lambda raw: SimpleNamespace(dim=[(label, n - 1, n - 1)], data=[0.0] * (n - 1)))
    with pytest.raises(CdrError, match=rf"^a record labelled .* has {n - 1} values for {n} fields$"):
        _record(short, b"", Topic("fjr_controller/state", "std_msgs/msg/Float64MultiArray"))
