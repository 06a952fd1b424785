"""fjr_control/bag/writer.py without ROS: one sqlite3 file per run that rosbags reads at every sync,
after a killed process and after an interrupted checkpoint; splitting as an option; MCAP's file per sync."""

from __future__ import annotations

import functools
import subprocess
import sys
import textwrap

import pytest
import yaml
from rosbags.highlevel import AnyReader

from fjr_control.analysis.bagdata import read_run
from fjr_control.bag.writer import BagWriter, recover_sqlite
from fjr_control.core.errors import FjrError
from fjr_control.wire import JOINT_STATE_TYPE, recording_qos

TOPIC = "/joint_states"


@functools.cache
def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def payload(k: int) -> bytes:
    """A serialized JointState whose stamp is k ns (what the tests read back)."""
    import numpy as np

    store = _store()
    T = store.types
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=k), frame_id=""),
        name=["link_joint", "motor_joint"],
        position=np.array([0.001 * k, 0.0]),
        velocity=np.array([0.0, 0.0]),
        effort=np.array([0.0, 0.0]),
    )
    return bytes(store.serialize_cdr(msg, JOINT_STATE_TYPE))


def stamps(bag) -> list[int]:
    """Stamps of every message rosbags reads from the bag as it is on disk."""
    out = []
    with AnyReader([bag], default_typestore=_store()) as reader:
        for connection, _, raw in reader.messages():
            out.append(reader.deserialize(raw, connection.msgtype).header.stamp.nanosec)
    return out


def metadata(bag) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def write(writer, connection, ks) -> None:
    for k in ks:
        writer.write(connection, 1_000 + k, payload(k))


def test_one_file_per_run_readable_at_every_sync_and_plain_after_close(tmp_path):
    bag = tmp_path / "run"
    writer = BagWriter(bag)
    writer.open()
    connection = writer.add_topic(TOPIC, JOINT_STATE_TYPE)
    assert metadata(bag)["topics_with_message_count"][0]["topic_metadata"]["name"] == TOPIC  # before any message
    for part in range(3):
        write(writer, connection, range(100 * part, 100 * part + 100))
        # Written but not synced: not in the bag yet (neither in the file rosbags reads nor in the metadata).
        assert stamps(bag) == list(range(100 * part)) and metadata(bag)["message_count"] == 100 * part
        writer.sync()
        info = metadata(bag)
        assert info["relative_file_paths"] == ["run_0.db3"]
        assert info["message_count"] == info["files"][0]["message_count"] == 100 * part + 100
        assert stamps(bag) == list(range(100 * part + 100))
    write(writer, connection, range(300, 350))
    writer.close()
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_0.db3"]  # no WAL left behind
    assert metadata(bag)["message_count"] == 350 and stamps(bag) == list(range(350))


KILLED = """
import os, sys
sys.path[:0] = {paths!r}
from test_bag_writer import payload
from fjr_control.bag.writer import BagWriter
from fjr_control.wire import JOINT_STATE_TYPE
writer = BagWriter({bag!r})
writer.open()
# A small page cache (64 pages, 256 KiB): the writes below spill past it into the WAL, as ~3 MB
# would past the default cache, without writing 3 MB.
writer._storage.conn.execute("PRAGMA cache_size=64")
c = writer.add_topic("/joint_states", JOINT_STATE_TYPE)
for k in range(500):
    writer.write(c, 1000 + k, payload(k))
writer.sync()
for k in range(500, {count}):
    writer.write(c, 1000 + k, payload(k))
if {mid_checkpoint!r}:  # as if killed between the commit and the end of its checkpoint
    writer._storage.conn.execute("COMMIT")
os._exit(9)
"""


@pytest.mark.parametrize("mid_checkpoint", [False, True])
def test_a_killed_writer_leaves_the_synced_messages_readable(tmp_path, mid_checkpoint):
    bag = tmp_path / "run"
    here = str(__import__("pathlib").Path(__file__).parent)
    count = 6000
    script = KILLED.format(paths=[here, *sys.path], bag=str(bag), mid_checkpoint=mid_checkpoint, count=count)
    run = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True, check=False)
    assert run.returncode == 9, run.stderr
    assert (bag / "run_0.db3-wal").stat().st_size > 64 * 4096  # uncommitted pages spilled past the cache
    # As it is, with no repair step: exactly the synced prefix, consistent with metadata.yaml.
    assert metadata(bag)["message_count"] == 500 and stamps(bag) == list(range(500))
    # fjr's reader first completes an interrupted checkpoint: then every committed message is there.
    data = read_run(bag)
    assert len(data.joint_stamp_ns) == (count if mid_checkpoint else 500)
    assert not (bag / "run_0.db3-wal").exists()
    assert stamps(bag) == list(range(count if mid_checkpoint else 500))
    assert recover_sqlite(bag / "run_0.db3") is False  # nothing left to recover


def test_splitting_is_an_option_and_every_file_is_listed(tmp_path):
    bag = tmp_path / "run"
    writer = BagWriter(bag)
    writer.open()
    connection = writer.add_topic(TOPIC, JOINT_STATE_TYPE)
    write(writer, connection, range(100))
    writer.sync()
    writer.split()
    assert metadata(bag)["relative_file_paths"] == ["run_0.db3", "run_1.db3"]
    write(writer, connection, range(100, 150))
    writer.sync()
    assert stamps(bag) == list(range(150))
    writer.split()
    writer.close()  # the empty third file is dropped
    info = metadata(bag)
    assert info["relative_file_paths"] == ["run_0.db3", "run_1.db3"]
    assert [f["message_count"] for f in info["files"]] == [100, 50] and info["message_count"] == 150
    assert stamps(bag) == list(range(150))


def test_mcap_closes_a_file_per_sync(tmp_path):
    # MCAP's summary and footer exist only once a file is closed: a sync has to close one.
    bag = tmp_path / "run"
    writer = BagWriter(bag, storage="mcap")
    writer.open()
    connection = writer.add_topic(TOPIC, JOINT_STATE_TYPE)
    write(writer, connection, range(100))
    writer.sync()
    writer.sync()  # nothing new: no empty file
    write(writer, connection, range(100, 130))
    writer.sync()
    assert metadata(bag)["relative_file_paths"] == ["run_0.mcap", "run_1.mcap"]
    assert stamps(bag) == list(range(130))
    writer.close()
    assert stamps(bag) == list(range(130))


@pytest.mark.parametrize(
    ("offered", "reliability", "durability"),
    [
        ([], "reliable", "volatile"),  # nothing known: never ask for more than a writer may give
        ([("reliable", "transient_local")], "reliable", "transient_local"),
        ([("reliable", "transient_local"), ("reliable", "volatile")], "reliable", "volatile"),
        ([("best_effort", "transient_local")], "best_effort", "transient_local"),
        ([("reliable", "volatile"), ("best_effort", "volatile")], "best_effort", "volatile"),
    ],
)
def test_the_recorder_asks_for_what_every_publisher_offers(offered, reliability, durability):
    qos = recording_qos(offered)
    assert (qos.reliability, qos.durability) == (reliability, durability)
    assert qos.history == ("keep_all" if reliability == "reliable" else "keep_last")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_as_a_context_manager_the_bag_is_complete_after_the_block_even_when_it_raises(tmp_path, storage):
    from fjr_control.bag.writer import BagWriteError

    bag = tmp_path / "run"
    with pytest.raises(RuntimeError, match="the block failed"), BagWriter(bag, storage=storage) as writer:
        connection = writer.add_topic(TOPIC, JOINT_STATE_TYPE)
        write(writer, connection, range(5))
        raise RuntimeError("the block failed")  # not swallowed, and the bag is closed all the same
    assert stamps(bag) == list(range(5))
    assert metadata(bag)["message_count"] == 5
    assert not list(bag.glob("*-wal"))  # closed: a plain file
    with pytest.raises(BagWriteError, match="exists already"), BagWriter(bag, storage=storage):
        pass  # entering opens, and an existing bag is refused there
    closed = BagWriter(tmp_path / "never_opened", storage=storage)
    with pytest.raises(BagWriteError, match="not open"):
        closed.add_topic(TOPIC, JOINT_STATE_TYPE)
    with pytest.raises(BagWriteError, match="closed"):
        writer.write(connection, 0, payload(0))
    assert isinstance(BagWriteError("x"), FjrError)


def test_an_error_of_the_file_system_is_a_bag_write_error_chained_from_it(tmp_path):
    from fjr_control.bag.writer import BagWriteError

    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(BagWriteError, match="cannot create bag folder") as caught, BagWriter(tmp_path / "file" / "run"):
        pass
    assert isinstance(caught.value.__cause__, OSError)
