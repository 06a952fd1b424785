"""A run's bag as named fields with units: one CSV joined on the stamp, or an MCAP file of JSON channels.

Every message is decoded by the package's one CDR codec (fjr_control/wire.py) into flat fields
named ``<group>/<name>``:

- ``sensor_msgs/JointState``: ``position/<joint>`` (rad), ``velocity/<joint>`` (rad/s),
  ``effort/<joint>`` (N m), for every joint a message names; its stamp is ``header.stamp``.
- the records (``std_msgs/Float64MultiArray`` with an fjr_control label): their layout's field
  names, with the units ``wire.RECORD_LAYOUTS`` declares; their stamp is ``stamp_sec``,
  ``stamp_nanosec``.
- ``rosgraph_msgs/Clock``: ``clock`` (s), no stamp of its own.
- ``diagnostic_msgs/DiagnosticArray``: ``<status name>/level`` and ``<status name>/<key>`` for each
  value that is a number.
- anything else (a topic ``fjr_recorder`` was asked to record): its numeric fields as rosbags
  deserializes them, ``<field>/<subfield>`` (``data/0`` for an array), no units.

The CSV joins the JointState and record topics on their stamps; the MCAP file holds every topic.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from fjr_control.analysis.bagdata import BagReadError, open_bag
from fjr_control.wire import (
    RECORD_LAYOUTS,
    RECORD_TYPE,
    CdrError,
    JointStateReader,
    Layout,
    RecordReader,
    decode_clock,
    decode_diagnostic_array,
    ns_seconds,
    stamp_ns,
)

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
JOINT_UNITS = {"position": "rad", "velocity": "rad/s", "effort": "N m"}
FORMATS = ("csv", "mcap")
_LAYOUTS = {layout.name: layout for layout in RECORD_LAYOUTS.values()}


class ExportError(BagReadError):
    """The bag cannot be exported (unreadable, no topic to export, an existing output)."""


@dataclass
class Topic:
    """What is known of one topic's fields: name -> unit, in the order they were first seen."""

    name: str  # as recorded, without the leading /
    msgtype: str
    units: dict[str, str] = field(default_factory=dict)
    meanings: dict[str, str] = field(default_factory=dict)
    stamped: bool = True  # its messages carry a stamp of the run (JointState, the records)

    def add(self, values: dict[str, float], unit: Any) -> None:
        for name in values:
            if name not in self.units:
                self.units[name] = unit(name)


@dataclass
class Message:
    topic: Topic
    stamp_ns: int | None  # the run's stamp, None for a topic without one
    log_time_ns: int  # the bag's receive time
    values: dict[str, float]


def _joint_state(decoder: JointStateReader, raw: bytes) -> tuple[int, dict[str, float]]:
    msg = decoder.read(raw)
    return stamp_ns(msg.sec, msg.nanosec), msg.named_values()


def _record(decoder: RecordReader, raw: bytes, topic: Topic) -> tuple[int | None, dict[str, float], str]:
    """(stamp, fields, layout name) of a record; a Float64MultiArray without our label gives ``data/<i>``."""
    msg = decoder.read(raw)
    label = msg.dim[0][0] if msg.dim else ""
    try:
        name, _ = Layout.parse_label(label)
    except ValueError:  # a plain Float64MultiArray (a ros2_control command): data/0, data/1, ...
        topic.stamped = False
        return None, {f"data/{i}": float(v) for i, v in enumerate(msg.data)}, ""
    try:
        values = Layout.unpack(label, msg.data)
    except ValueError as exc:
        raise CdrError(f"a record labelled {label!r}: {exc}") from exc
    layout = _LAYOUTS.get(name)
    if layout is not None:
        for f in layout.described:
            topic.meanings.setdefault(f.name, f.meaning)
    stamp = None
    if "stamp_sec" in values and "stamp_nanosec" in values:
        stamp = stamp_ns(int(values["stamp_sec"]), int(values["stamp_nanosec"]))
    else:
        topic.stamped = False
    return stamp, values, name


def _record_unit(name: str, layout_name: str | None) -> str:
    layout = _LAYOUTS.get(layout_name or "")
    return layout.unit(name) if layout is not None and name in layout.fields else ""


def _diagnostics(raw: bytes) -> tuple[int, dict[str, float]]:
    stamp, _, statuses = decode_diagnostic_array(raw)
    values: dict[str, float] = {}
    for status in statuses:
        values[f"{status.name}/level"] = float(status.level)
        for key, text in status.values:
            try:
                values[f"{status.name}/{key}"] = float(text)
            except ValueError:
                continue  # text, not a number to plot
    return stamp_ns(stamp.sec, stamp.nanosec), values


def _flatten(value: Any, prefix: str, out: dict[str, float]) -> None:
    """The numeric leaves of a rosbags message, ``a/b/0`` for field a, its field b, element 0."""
    if isinstance(value, bool):
        out[prefix] = float(value)
    elif isinstance(value, (int, float)):
        out[prefix] = float(value)
    elif hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            _flatten(getattr(value, name), f"{prefix}/{name}" if prefix else name, out)
    elif hasattr(value, "__len__") and not isinstance(value, (str, bytes)):
        for i, item in enumerate(value):
            _flatten(item, f"{prefix}/{i}" if prefix else str(i), out)


def read_messages(path: Path) -> Iterator[Message]:
    """Every message of the bag at ``path`` as named fields, in the bag's order; BagReadError for a bad bag."""
    with open_bag(path) as reader:
        topics = {c.id: Topic(c.topic.lstrip("/"), c.msgtype) for c in reader.connections}
        decoders: dict[int, Any] = {}
        for connection, log_time, raw in reader.messages():
            topic = topics[connection.id]
            try:
                stamp, values, unit = _decode(reader, connection, raw, topic, decoders)
            except CdrError as exc:
                raise BagReadError(f"a message on {connection.topic} is not the CDR of its type: {exc}") from exc
            topic.add(values, unit)
            yield Message(topic, stamp, int(log_time), values)


def _decode(reader: Any, connection: Any, raw: bytes, topic: Topic, decoders: dict[int, Any]) -> Any:
    """(stamp or None, fields, unit of a field name) of one message; CdrError for bytes not of its type."""
    msgtype = connection.msgtype
    decoder = decoders.get(connection.id)
    if msgtype == JOINT_STATE_TYPE:
        decoder = decoder or decoders.setdefault(connection.id, JointStateReader())
        ns, joints = _joint_state(decoder, raw)
        return ns, joints, lambda name: JOINT_UNITS.get(name.partition("/")[0], "")
    if msgtype == RECORD_TYPE:
        decoder = decoder or decoders.setdefault(connection.id, RecordReader())
        stamp, values, layout_name = _record(decoder, raw, topic)
        return stamp, values, lambda name: _record_unit(name, layout_name)
    topic.stamped = False
    if msgtype == "rosgraph_msgs/msg/Clock":
        sec, nanosec = decode_clock(raw)
        return None, {"clock": ns_seconds(stamp_ns(sec, nanosec))}, lambda name: "s"
    if msgtype == "diagnostic_msgs/msg/DiagnosticArray":
        ns, values = _diagnostics(raw)
        return ns, values, lambda name: "1" if name.endswith("/level") else ""
    values = {}
    _flatten(reader.deserialize(raw, msgtype), "", values)
    return None, values, lambda name: ""


def _finite(value: float) -> float | None:
    """NaN and infinities are not JSON: null."""
    return value if math.isfinite(value) else None


def csv_header(topic: Topic, name: str) -> str:
    """``<topic>/<field> [<unit>]`` (no brackets for a field without a declared unit)."""
    unit = topic.units.get(name, "")
    return f"{topic.name}/{name} [{unit}]" if unit else f"{topic.name}/{name}"


def write_csv(path: Path, output: IO[str]) -> list[str]:
    """The JointState and record topics of the bag, joined on the stamp, as CSV; the topics left out."""
    rows: dict[int, dict[tuple[str, str], float]] = {}
    topics: dict[str, Topic] = {}
    left_out: set[str] = set()
    for message in read_messages(path):
        topic = message.topic
        if message.stamp_ns is None or not topic.stamped or topic.msgtype not in (JOINT_STATE_TYPE, RECORD_TYPE):
            left_out.add(topic.name)
            continue
        topics.setdefault(topic.name, topic)
        row = rows.setdefault(message.stamp_ns, {})
        for name, value in message.values.items():
            row[(topic.name, name)] = value  # a later message of the same stamp (a resend) wins
    if not rows:
        raise ExportError(f"bag {path} has no JointState or record topic with stamps to put in a CSV")
    for name in topics:  # a topic that lost its stamps part way is not joined
        left_out.discard(name)
    columns = [(t.name, f) for t in topics.values() for f in t.units]
    writer = csv.writer(output, lineterminator="\n")
    writer.writerow(["stamp [ns]", "time [s]"] + [csv_header(topics[t], f) for t, f in columns])
    stamps = sorted(rows)
    first = stamps[0]
    for stamp in stamps:
        row = rows[stamp]
        cells = [repr(row[c]) if c in row else "" for c in columns]
        writer.writerow([str(stamp), repr(ns_seconds(stamp - first))] + cells)
    return sorted(left_out - set(topics))


def _nested(values: dict[str, float]) -> dict[str, Any]:
    """``{"position/link_joint": 1.0}`` as ``{"position": {"link_joint": 1.0}}``: Foxglove's tree of fields."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        *groups, leaf = name.split("/")
        node = out
        for group in groups:
            child = node.setdefault(group, {})
            if not isinstance(child, dict):  # a field and a group of the same name: keep the flat name
                node = out
                leaf = name
                break
            node = child
        node[leaf] = _finite(value)
    return out


def json_schema(topic: Topic) -> dict[str, Any]:
    """A JSON schema naming every field seen of ``topic``, each field's unit and meaning in its description."""
    properties: dict[str, Any] = {
        "stamp_ns": {"type": ["integer", "null"], "description": "the message's stamp [ns]"},
        "time": {"type": ["number", "null"], "description": "seconds since the run's first stamp [s]"},
    }
    for name, unit in topic.units.items():
        *groups, leaf = name.split("/")
        node = properties
        for group in groups:
            entry = node.setdefault(group, {"type": "object", "properties": {}})
            node = entry.setdefault("properties", {})
        meaning = topic.meanings.get(name, "")
        text = " ".join(part for part in (meaning, f"[{unit}]" if unit else "") if part)
        node[leaf] = {"type": ["number", "null"], "description": text or name}
    return {"title": f"{topic.name} ({topic.msgtype})", "type": "object", "properties": properties}


def write_mcap(path: Path, output: IO[bytes]) -> list[str]:
    """Every topic of the bag as a JSON channel with a JSON schema; returns the topics written."""
    from mcap.writer import Writer  # noqa: PLC0415 - only this command needs it

    # A first pass for the schemas (every field a topic has, before its first message) and the first stamp.
    topics: dict[str, Topic] = {}
    first: int | None = None
    for message in read_messages(path):
        topics.setdefault(message.topic.name, message.topic)
        if message.stamp_ns is not None and message.topic.stamped:
            first = message.stamp_ns if first is None else min(first, message.stamp_ns)
    if not topics:
        raise ExportError(f"bag {path} has no messages")
    writer = Writer(output)
    writer.start(profile="", library="fjr_control")
    channels: dict[str, int] = {}
    sequence = 0
    for message in read_messages(path):
        topic = topics[message.topic.name]
        channel = channels.get(topic.name)
        if channel is None:
            schema = writer.register_schema(
                name=topic.msgtype, encoding="jsonschema", data=json.dumps(json_schema(topic)).encode()
            )
            channel = channels[topic.name] = writer.register_channel(
                topic="/" + topic.name, message_encoding="json", schema_id=schema
            )
        stamp = message.stamp_ns if topic.stamped else None
        body = _nested(message.values)
        body["stamp_ns"] = stamp
        body["time"] = ns_seconds(stamp - first) if stamp is not None and first is not None else None
        at = stamp if stamp is not None and stamp >= 0 else message.log_time_ns
        sequence += 1
        writer.add_message(
            channel_id=channel,
            log_time=at,
            publish_time=at,
            sequence=sequence,
            data=json.dumps(body, allow_nan=False).encode(),
        )
    writer.finish()  # type: ignore[no-untyped-call]
    return sorted(channels)
