"""Read a run from a rosbag2 (fjr_recorder's or ``ros2 bag record``'s, sqlite3 or MCAP) into numpy arrays.

Only the topics the metrics need are read and decoded: the controller state
and the ground truth records, the commands, and ``joint_states`` only when
there is no controller state to take the time axis from. Topics are matched
by name with or without the leading ``/`` or a namespace. The messages are
decoded by the package's one CDR codec (fjr_control/wire.py), the one the
nodes use; bytes it refuses are a BagReadError naming the topic.
"""

from __future__ import annotations

import sqlite3
from array import array
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader

from fjr_control.bag.writer import jazzy_typestore, recover_sqlite
from fjr_control.core.errors import FjrError
from fjr_control.wire import (
    CONTROLLER_STATE,
    GROUND_TRUTH,
    JOINT_COMMANDS,
    JOINT_STATES,
    LINK_JOINT,
    MOTOR_JOINT,
    RUN_TOPICS,
    TYPES,
    CdrError,
    JointMap,
    JointStateReader,
    Layout,
    RecordReader,
    stamp_ns,
)

Array = NDArray[np.float64]


class BagReadError(FjrError):
    """The bag is missing, empty, corrupt or holds none of the run's topics."""


@dataclass
class Records:
    """A Float64MultiArray record topic as columns (field name -> values), in stamp order."""

    columns: dict[str, Array]

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def get(self, name: str) -> Array | None:
        return self.columns.get(name)

    @property
    def stamp_ns(self) -> NDArray[np.int64]:
        stamps: NDArray[np.int64] = stamp_ns(
            self.columns["stamp_sec"].astype(np.int64), self.columns["stamp_nanosec"].astype(np.int64)
        )
        return stamps


@dataclass
class RunData:
    """What a bag holds of one run; a topic absent from the bag (or without messages) is None."""

    path: Path
    state: Records | None = None
    truth: Records | None = None
    command_stamp_ns: NDArray[np.int64] | None = None
    command_effort: Array | None = None
    joint_stamp_ns: NDArray[np.int64] | None = None
    joint_position: Array | None = None
    message_counts: dict[str, int] = field(default_factory=dict)
    total_messages: int = 0

    @property
    def missing_topics(self) -> list[str]:
        return [t for t in RUN_TOPICS if not self.message_counts.get(t)]


def _match(topic: str) -> str | None:
    name = topic.lstrip("/")
    for known in RUN_TOPICS:
        if name == known or name.endswith("/" + known):
            return known
    return None


class _Rows:
    """Records of one label copied into a growing 2-D array (compact: no per-message objects kept)."""

    def __init__(self, label: str, width: int, capacity: int) -> None:
        try:
            _, self.names = Layout.parse_label(label)
        except ValueError as exc:
            raise BagReadError(f"unreadable record layout: {exc}") from exc
        if len(self.names) != width:
            raise BagReadError(f"records labelled {label!r} have {width} values for {len(self.names)} fields")
        self.data = np.empty((max(capacity, 16), width))
        self.count = 0

    def append(self, values: Sequence[float]) -> None:
        if len(values) != len(self.names):
            raise BagReadError(f"a record has {len(values)} values for {len(self.names)} fields")
        if self.count == len(self.data):
            self.data = np.concatenate([self.data, np.empty_like(self.data)])
        self.data[self.count] = values
        self.count += 1


def _records(rows: dict[str, _Rows], stamps_needed: bool) -> Records:
    """Columns from rows grouped by label; fields missing from some layout version are NaN there."""
    fields: list[str] = []
    blocks: list[tuple[tuple[str, ...], NDArray[np.float64]]] = []
    for group in rows.values():
        names, block = group.names, group.data[: group.count]
        blocks.append((names, block))
        fields.extend(n for n in names if n not in fields)
    total = sum(len(b) for _, b in blocks)
    if len(blocks) == 1:  # the usual case, one layout: columns are views, no copy
        names, block = blocks[0]
        columns = {name: block[:, i] for i, name in enumerate(names)}
    else:
        columns = {name: np.full(total, np.nan) for name in fields}
        start = 0
        for names, block in blocks:
            for i, name in enumerate(names):
                columns[name][start : start + len(block)] = block[:, i]
            start += len(block)
    if stamps_needed and not {"stamp_sec", "stamp_nanosec"} <= set(columns):
        raise BagReadError("records without stamp_sec/stamp_nanosec fields")
    records = Records(columns)
    stamps = records.stamp_ns if total else None
    if stamps is not None and np.any(np.diff(stamps) < 0):  # bag order is receive order: usually sorted
        order = np.argsort(stamps, kind="stable")
        records.columns = {k: v[order] for k, v in columns.items()}
    return records


def _open_reader(path: Path) -> Any:
    if not path.exists():
        raise BagReadError(f"bag {path} does not exist")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagReadError(f"{path} is not a rosbag2 folder: it has no metadata.yaml")
    _recover(path)
    try:
        reader = AnyReader([path], default_typestore=jazzy_typestore())
        reader.open()
    except Exception as exc:  # rosbags raises AnyReaderError, ReaderError, YAML and storage errors
        raise BagReadError(f"cannot read bag {path}: {_reason(exc)}") from exc
    return reader


def _recover(path: Path) -> None:
    """Complete the last checkpoint of a killed recorder's sqlite3 files (fjr_control/bag/writer.py).

    rosbags reads a ``.db3`` file as of its last checkpoint; a recorder killed during one leaves the
    rest in the ``-wal`` file beside it. Without write access the bag is read as it is.
    """
    files = [path] if path.is_file() else sorted(path.glob("*.db3"))
    for file in files:
        try:
            recover_sqlite(file)
        except (OSError, sqlite3.Error):
            pass


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


@contextmanager
def open_bag(path: Path) -> Iterator[Any]:
    """An open reader of the bag at ``path``; whatever fails while reading is a one-line BagReadError."""
    reader = _open_reader(path)
    try:
        yield reader
    except BagReadError:
        raise
    except Exception as exc:
        raise BagReadError(f"cannot read bag {path}: {_reason(exc)}") from exc
    finally:
        reader.close()


def _custom_data(path: Path) -> dict[str, str]:
    """The ``custom_data`` map of the bag's metadata.yaml ({} where there is none)."""
    try:
        info = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf8"))["rosbag2_bagfile_information"]
        custom = info.get("custom_data") or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _first_names(reader: Any, topic: str) -> list[str]:
    """The joint names of the first message of each connection of ``topic``, in order of first sight."""
    names: list[str] = []
    for connection in reader.connections:
        if _match(connection.topic) != topic or connection.msgtype != TYPES[topic]:
            continue
        for _, _, raw in reader.messages(connections=[connection]):
            names += [n for n in _decoded(JointStateReader(), raw, connection.topic).name if n not in names]
            break
    return names


def bag_joints(reader: Any, path: Path, *, link_joint: str | None = None, motor_joint: str | None = None) -> JointMap:
    """The link and motor joints of a bag: as given, else its metadata's, else inferred from joint_states.

    The metadata's are the ``link_joint_name`` and ``motor_joint_name`` of ``custom_data`` (fjr_recorder
    writes them where it was given them). Inferred: the default names where joint_states has both;
    else, with exactly two joints on joint_states, the one joint_commands names is the motor's (without
    joint_states, the one it names). A name joint_states lacks, or names that cannot be inferred, are a
    BagReadError naming the joints there.
    """
    custom = _custom_data(path) if path.is_dir() else {}
    link = link_joint or custom.get("link_joint_name")
    motor = motor_joint or custom.get("motor_joint_name")
    seen = _first_names(reader, JOINT_STATES)
    if not seen:  # nothing to check the names against
        return _joint_map(path, *_joints_from_commands(reader, link, motor))
    link, motor = _joints_among(reader, seen, link, motor)
    return _joint_map(path, *_on_joint_states(path, seen, link, motor))


def _joints_from_commands(reader: Any, link: str | None, motor: str | None) -> tuple[str, str]:
    """Without joint_states: the one joint joint_commands names is the motor's, the defaults otherwise."""
    commanded = _first_names(reader, JOINT_COMMANDS)
    if motor is None and len(commanded) == 1 and commanded[0] != (link or LINK_JOINT):
        motor = commanded[0]
    return link or LINK_JOINT, motor or MOTOR_JOINT


def _joints_among(reader: Any, seen: list[str], link: str | None, motor: str | None) -> tuple[str | None, str | None]:
    """The names not given, inferred from joint_states' ``seen``: the defaults, or the commanded one of two."""
    if link is None and motor is None and LINK_JOINT in seen and MOTOR_JOINT in seen:
        return LINK_JOINT, MOTOR_JOINT
    if len(seen) != 2 or (link is not None and motor is not None):
        return link, motor
    commanded = [n for n in _first_names(reader, JOINT_COMMANDS) if n in seen]
    if motor is None and link in (None, *seen) and len(commanded) == 1 and commanded[0] != link:
        motor = commanded[0]
    if motor in seen and link is None:
        link = next(n for n in seen if n != motor)
    elif link in seen and motor is None:
        motor = next(n for n in seen if n != link)
    return link, motor


def _on_joint_states(path: Path, seen: list[str], link: str | None, motor: str | None) -> tuple[str, str]:
    """Both names, each one joint_states has; else a BagReadError naming the joints there."""
    there = ", ".join(seen)
    if link is None or motor is None:
        raise BagReadError(
            f"bag {path}: cannot tell the link and motor joints among joint_states' {there}; "
            "give --link-joint and --motor-joint"
        )
    for what, name in (("link", link), ("motor", motor)):
        if name not in seen:
            raise BagReadError(f"bag {path}: no {what} joint {name!r} on joint_states, which has {there}")
    return link, motor


def _joint_map(path: Path, link: str, motor: str) -> JointMap:
    try:
        return JointMap(link_joint=link, motor_joint=motor)
    except FjrError as exc:
        raise BagReadError(f"bag {path}: {exc}") from exc


def read_run(
    path: Path | str,
    *,
    topics: Iterable[str] = RUN_TOPICS,
    link_joint: str | None = None,
    motor_joint: str | None = None,
) -> RunData:
    """Load the run's topics from the bag at ``path``; raise BagReadError for a bad bag.

    The joints are :func:`bag_joints`'s: ``link_joint`` and ``motor_joint`` where given, else the bag's.
    """
    path = Path(path)
    with open_bag(path) as reader:
        joints = bag_joints(reader, path, link_joint=link_joint, motor_joint=motor_joint)
        return _read(reader, path, set(topics), joints)


def _decoded(decoder: Any, raw: bytes, topic: str) -> Any:
    """A message decoded by ``decoder.read``; BagReadError if its bytes are not the CDR of its type."""
    try:
        return decoder.read(raw)
    except CdrError as exc:
        raise BagReadError(f"a message on {topic} is not the CDR of its type: {exc}") from exc


def _read(reader: Any, path: Path, wanted: set[str], joints: JointMap) -> RunData:
    run = RunData(path=path, total_messages=int(reader.message_count))
    by_topic = _run_connections(reader, path, wanted, run)
    connections = [c for topic in _topics_to_read(run) for c in by_topic[topic]]
    sinks = _Sinks(run, joints)
    # One handler per connection, chosen once: the loop over the messages only calls it.
    handlers = {c.id: sinks.handler(c) for c in connections}
    for connection, _, raw in reader.messages(connections=connections):
        handlers[connection.id](raw)
    sinks.finish(run)
    return run


def _run_connections(reader: Any, path: Path, wanted: set[str], run: RunData) -> dict[str, list[Any]]:
    """The connections of each wanted run topic, their types checked; counts them into ``run``."""
    by_topic: dict[str, list[Any]] = defaultdict(list)
    for connection in reader.connections:
        known = _match(connection.topic)
        if known is None or known not in wanted:
            continue
        if connection.msgtype != TYPES[known]:
            raise BagReadError(f"topic {connection.topic} has type {connection.msgtype}, expected {TYPES[known]}")
        by_topic[known].append(connection)
        run.message_counts[known] = run.message_counts.get(known, 0) + int(connection.msgcount)
    if not any(run.message_counts.values()):
        raise BagReadError(f"bag {path} has no messages on any of {', '.join(RUN_TOPICS)}")
    return by_topic


def _topics_to_read(run: RunData) -> list[str]:
    """The topics with messages; joint_states only matters for the time axis when there is no controller state."""
    read = [t for t in (JOINT_COMMANDS, CONTROLLER_STATE, GROUND_TRUTH) if run.message_counts.get(t)]
    if not run.message_counts.get(CONTROLLER_STATE) and run.message_counts.get(JOINT_STATES):
        read.append(JOINT_STATES)
    return read


class _RecordSink:
    """One connection of a record topic: its records into the topic's rows, by layout label."""

    def __init__(self, topic: str, rows: dict[str, _Rows], capacity: int) -> None:
        self.topic, self.rows, self.capacity = topic, rows, capacity
        self.decoder = RecordReader()  # one per connection: a topic's messages share their shape

    def add(self, raw: bytes) -> None:
        record = _decoded(self.decoder, raw, self.topic)
        if not record.dim:  # a record without a layout says nothing: skipped
            return
        label = record.dim[0][0]
        group = self.rows.get(label)
        if group is None:
            group = self.rows[label] = _Rows(label, len(record.data), self.capacity)
        group.append(record.data)


class _JointSink:
    """One connection of a JointState topic: each message's stamp and one joint's value of one field."""

    def __init__(
        self, topic: str, columns: tuple[array[int], array[float]], *, attribute: str, joint: str, joints: JointMap
    ) -> None:
        self.topic, (self.stamps, self.values) = topic, columns
        self.attribute, self.joint, self.value = attrgetter(attribute), joint, joints.joint_value
        self.decoder = JointStateReader()

    def add(self, raw: bytes) -> None:
        js = _decoded(self.decoder, raw, self.topic)
        self.stamps.append(stamp_ns(js.sec, js.nanosec))
        self.values.append(self.value(js.name, self.attribute(js), self.joint))


class _Sinks:
    """Where a run's messages go while the bag is read: growing buffers, then ``finish`` fills the RunData.

    Growing buffers, not arrays sized from the metadata counts: a bag's counts may be wrong.
    """

    def __init__(self, run: RunData, joints: JointMap) -> None:
        self.counts, self.joints = run.message_counts, joints
        self.rows: dict[str, dict[str, _Rows]] = {CONTROLLER_STATE: {}, GROUND_TRUTH: {}}
        self.commands = (array("q"), array("d"))  # stamps, the motor joint's effort
        self.positions = (array("q"), array("d"))  # stamps, the link joint's position

    def handler(self, connection: Any) -> Callable[[bytes], None]:
        topic = _match(connection.topic)
        assert topic is not None
        if topic in self.rows:
            return _RecordSink(connection.topic, self.rows[topic], self.counts[topic]).add
        if topic == JOINT_COMMANDS:
            sink = _JointSink(
                connection.topic, self.commands, attribute="effort", joint=self.joints.motor_joint, joints=self.joints
            )
        else:
            sink = _JointSink(
                connection.topic, self.positions, attribute="position", joint=self.joints.link_joint, joints=self.joints
            )
        return sink.add

    def finish(self, run: RunData) -> None:
        if self.rows[CONTROLLER_STATE]:
            run.state = _records(self.rows[CONTROLLER_STATE], True)
        if self.rows[GROUND_TRUTH]:
            run.truth = _records(self.rows[GROUND_TRUTH], True)
        if self.commands[0]:
            run.command_stamp_ns, run.command_effort = _in_stamp_order(*self.commands)
        if self.positions[0]:
            run.joint_stamp_ns, run.joint_position = _in_stamp_order(*self.positions)


def _in_stamp_order(stamps: array[int], values: array[float]) -> tuple[NDArray[np.int64], Array]:
    """The buffers as arrays, sorted by stamp (stable: bag order among equal stamps)."""
    stamp = np.frombuffer(stamps, dtype=np.int64)
    order = np.argsort(stamp, kind="stable")
    return stamp[order], np.frombuffer(values, dtype=np.float64)[order]


@dataclass
class JointStates:
    """The ``joint_states`` topic of a bag: stamps and the positions of both joints (NaN where absent)."""

    stamp_ns: NDArray[np.int64]
    link_position: Array
    motor_position: Array


def read_joint_states(
    path: Path | str, *, link_joint: str | None = None, motor_joint: str | None = None
) -> JointStates | None:
    """The link and motor angles of every ``joint_states`` message, in stamp order; None without the topic.

    For the identification (analysis/identify.py), which needs the motor angle that ``read_run`` skips.
    The joints are :func:`bag_joints`'s, as in :func:`read_run`.
    """
    path = Path(path)
    with open_bag(path) as reader:
        joints = bag_joints(reader, path, link_joint=link_joint, motor_joint=motor_joint)
        connections = [c for c in reader.connections if _match(c.topic) == JOINT_STATES]
        for connection in connections:
            if connection.msgtype != TYPES[JOINT_STATES]:
                raise BagReadError(
                    f"topic {connection.topic} has type {connection.msgtype}, expected {TYPES[JOINT_STATES]}"
                )
        if not connections:
            return None
        stamps, link, motor = array("q"), array("d"), array("d")
        decoders = {c.id: JointStateReader() for c in connections}
        for connection, _, raw in reader.messages(connections=connections):
            msg = _decoded(decoders[connection.id], raw, connection.topic)
            stamps.append(stamp_ns(msg.sec, msg.nanosec))
            link.append(joints.joint_value(msg.name, msg.position, joints.link_joint))
            motor.append(joints.joint_value(msg.name, msg.position, joints.motor_joint))
    if not stamps:
        return None
    stamp = np.frombuffer(stamps, dtype=np.int64)
    order = np.argsort(stamp, kind="stable")
    return JointStates(
        stamp[order], np.frombuffer(link, dtype=np.float64)[order], np.frombuffer(motor, dtype=np.float64)[order]
    )
