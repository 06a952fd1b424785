"""Everything on the wire, as plain data (no rclpy here): topics, types, QoS, record layouts, stamps.

The ROS side (fjr_control/ros/wire.py) turns these into rclpy objects; the
analysis (rosbags) reads the same names and types. Nothing else in the
package spells a topic name, a message type, a queue depth or a field order.

``fjr_controller/state`` and ``fjr_plant_sim/ground_truth`` are
``std_msgs/Float64MultiArray`` messages with one dimension whose ``label``
is ``<layout name>:<field>,<field>,...``: self-describing, so a bag stays
readable when fields are added (readers look fields up by name, never by
index). ``stamp_sec`` and ``stamp_nanosec`` are the stamp of the
``joint_states`` message the record belongs to, as exact integers.
"""

from __future__ import annotations

import math
import operator
import struct
import sys
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, NamedTuple, overload

from fjr_control.core.errors import FjrError, InvalidArgumentError

# --- topics and their message types ---------------------------------------------
JOINT_STATES = "joint_states"
JOINT_COMMANDS = "joint_commands"
CONTROLLER_STATE = "fjr_controller/state"
GROUND_TRUTH = "fjr_plant_sim/ground_truth"
CLOCK = "clock"
DIAGNOSTICS = "diagnostics"
ENABLE_SERVICE = "fjr_controller/enable"  # std_srvs/srv/SetBool
LINK_JOINT = "link_joint"
MOTOR_JOINT = "motor_joint"

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
RECORD_TYPE = "std_msgs/msg/Float64MultiArray"
TYPES: Mapping[str, str] = {
    JOINT_STATES: JOINT_STATE_TYPE,
    JOINT_COMMANDS: JOINT_STATE_TYPE,
    CONTROLLER_STATE: RECORD_TYPE,
    GROUND_TRUTH: RECORD_TYPE,
    CLOCK: "rosgraph_msgs/msg/Clock",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}
"""Message type (``pkg/msg/Type``, as rosbags names it) of each topic of the package."""

RUN_TOPICS = (JOINT_STATES, JOINT_COMMANDS, CONTROLLER_STATE, GROUND_TRUTH)
"""What a run's bag holds: what fjr_recorder records by default and what the analysis reads."""


# --- QoS --------------------------------------------------------------------------
Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]


@dataclass(frozen=True)
class Qos:
    """A QoS profile as plain data."""

    depth: int
    reliability: Reliability = "reliable"
    history: Literal["keep_last", "keep_all"] = "keep_last"
    durability: Durability = "volatile"


COMMAND_QOS = Qos(depth=10)
"""Readers of commands and the ros2_control output: reliable, keep last, lockstep must not lose a message."""
PUBLISH_QOS = Qos(depth=10_000, durability="transient_local")
"""Writers of the run's recorded topics (RUN_TOPICS). Keep last 10000: a reliable reader that falls
behind under load (a recorder) gets retransmissions only of what is still in the writer's history (~1 MB
a topic at most). Transient local: a recorder that matches a writer late (discovery takes a few hundred
ms; a lockstep sim may already have run) is sent that history first, so it still holds the run from its
first message as long as it matches within the first 10000 messages (10 s at 1 kHz, 5-20 s of a lockstep
run). Volatile readers (the controller, the sim) match it unchanged and get no history."""
CLOCK_QOS = Qos(depth=10)
DIAGNOSTICS_QOS = Qos(depth=10)
RECORD_QOS = Qos(depth=1000, history="keep_all")
"""What fjr_recorder asks for: the publisher's reliable writer waits rather than drop a sample for it."""
RECORD_BEST_EFFORT_QOS = Qos(depth=1000, reliability="best_effort")
"""What fjr_recorder asks for where a publisher offers no more than best effort."""


def recording_qos(offered: Sequence[tuple[Reliability, Durability]]) -> Qos:
    """What fjr_recorder asks of a topic whose publishers offer ``offered`` (reliability, durability).

    rosbag2's rule: best effort if any publisher offers only best effort, else reliable keep-all;
    transient local only if every publisher offers it (a transient-local reader matches no volatile
    writer), so the writers' history of what was published before the recorder matched is recorded.
    """
    base = RECORD_BEST_EFFORT_QOS if any(r == "best_effort" for r, _ in offered) else RECORD_QOS
    if offered and all(d == "transient_local" for _, d in offered):
        return replace(base, durability="transient_local")
    return base


def state_qos(depth: int) -> Qos:
    """The controller's ``joint_states`` reader, ``state_queue_depth`` deep."""
    return Qos(depth=depth)


# --- stamps -----------------------------------------------------------------------
NS_PER_S = 1_000_000_000


@overload
def stamp_ns(sec: int, nanosec: int) -> int: ...
@overload
def stamp_ns(sec: Any, nanosec: Any) -> Any: ...
def stamp_ns(sec: Any, nanosec: Any) -> Any:
    """A (sec, nanosec) stamp as integer ns; works on numpy integer arrays too (column-wise)."""
    return sec * NS_PER_S + nanosec


def ns_stamp(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of integer ns, nanosec in [0, 1e9) (floor division, also for ns < 0)."""
    sec, nanosec = divmod(ns, NS_PER_S)
    return sec, nanosec


def ns_seconds(ns: Any) -> Any:
    """Integer ns (or an array of them, or a difference of stamps) as seconds."""
    return ns * 1e-9


def seconds_ns(seconds: float) -> int:
    """Seconds as integer ns, rounded to the nearest ns."""
    return round(seconds * 1e9)


# --- record layouts ---------------------------------------------------------------
class Field(NamedTuple):
    """One field of a record layout: its name, its unit (``1`` for a pure number) and what it means."""

    name: str
    unit: str
    meaning: str


@dataclass(frozen=True)
class Layout:
    """Named fields of a Float64MultiArray record, with their units and meanings where declared.

    ``units`` and ``meanings`` are empty for a layout read back from a label (an older bag's), else
    one per field.
    """

    name: str
    fields: tuple[str, ...]
    units: tuple[str, ...] = ()
    meanings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for what, items in (("units", self.units), ("meanings", self.meanings)):
            if items and len(items) != len(self.fields):
                raise ValueError(f"{self.name}: {len(items)} {what} for {len(self.fields)} fields")

    @classmethod
    def of(cls, name: str, *fields: Field) -> Layout:
        """A layout declared field by field (name, unit, meaning), in record order."""
        return cls(name, tuple(f.name for f in fields), tuple(f.unit for f in fields), tuple(f.meaning for f in fields))

    @property
    def described(self) -> tuple[Field, ...]:
        """Every field with its unit and meaning ("" where this layout declares none)."""
        units = self.units or ("",) * len(self.fields)
        meanings = self.meanings or ("",) * len(self.fields)
        return tuple(Field(*item) for item in zip(self.fields, units, meanings, strict=True))

    def unit(self, field: str) -> str:
        """The unit of ``field`` ("" if this layout declares none); KeyError for a field it lacks."""
        if field not in self.fields:
            raise KeyError(field)
        return self.units[self.fields.index(field)] if self.units else ""

    @property
    def label(self) -> str:
        return f"{self.name}:{','.join(self.fields)}"

    def pack(self, values: Mapping[str, float]) -> list[float]:
        """Values in field order; a missing field is an error (KeyError names it)."""
        return [float(values[name]) for name in self.fields]

    def packer(self, arguments: str, *, bind: str = "", **sources: str) -> Callable[..., array[float]]:
        """A fast packer built once: ``packer("a, b", field="expression over a and b", ...)``.

        Each field's value is given by name (its place comes from ``fields`` only), as a Python
        expression over the packer's positional ``arguments`` and the names ``bind`` assigns
        first (``"yd = out.yd"``: one attribute lookup for five fields). The result is one
        compiled function that builds the record's ``array('d')`` from a tuple of those
        expressions, as a hand-written tuple would, with the field order written nowhere but
        in ``fields``. ValueError if a field has no source or a source names no field.
        """
        missing = [f for f in self.fields if f not in sources]
        unknown = [s for s in sources if s not in self.fields]
        if missing or unknown:
            raise ValueError(f"{self.name} packer: fields without a source {missing}, sources of no field {unknown}")
        body = ", ".join(f"({sources[f]})" for f in self.fields)
        prelude = f"    {bind}\n" if bind else ""
        code = f"def pack({arguments}):\n{prelude}    return _array('d', ({body},))\n"
        namespace: dict[str, Any] = {"_array": array}
        exec(compile(code, f"<{self.name} packer>", "exec"), namespace)  # our own constant sources
        pack: Callable[..., array[float]] = namespace["pack"]
        return pack

    @staticmethod
    def parse_label(label: str) -> tuple[str, tuple[str, ...]]:
        """(layout name, fields) from a label; ValueError if it is not one of ours."""
        name, sep, rest = label.partition(":")
        if not sep or not rest:
            raise ValueError(f"not an fjr_control record label: {label!r}")
        return name, tuple(rest.split(","))

    @staticmethod
    def unpack(label: str, data: Sequence[float]) -> dict[str, float]:
        """Field name -> value for a record written with any version of the layout."""
        _, fields = Layout.parse_label(label)
        if len(fields) != len(data):
            raise ValueError(f"record has {len(data)} values for {len(fields)} fields")
        return dict(zip(fields, (float(v) for v in data), strict=True))


CONTROL_MODE_CODES: Mapping[str, float] = {"asmc": 0.0, "pi": 1.0, "excitation": 2.0}
"""The ``mode`` field of the controller state."""

CONTROLLER_STATE_LAYOUT = Layout.of(
    "fjr_controller_state",
    Field("stamp_sec", "s", "stamp of the `joint_states` message answered: whole seconds (an exact integer)"),
    Field("stamp_nanosec", "ns", "that stamp's nanoseconds, 0 to 999999999 (an exact integer)"),
    Field("t", "s", "time since the reference start"),
    Field("dt", "s", "step length used by the update laws"),
    Field("yd", "rad", "reference link angle"),
    Field("yd1", "rad/s", "first derivative of the reference"),
    Field("yd2", "rad/s^2", "second derivative of the reference"),
    Field("yd3", "rad/s^3", "third derivative of the reference"),
    Field("yd4", "rad/s^4", "fourth derivative of the reference"),
    Field("y", "rad", "measured link angle x1"),
    Field(
        "e",
        "rad",
        "tracking error z1 - yd of the state the law used: the measured x, or x_hat with `state_estimator`",
    ),
    Field("e1", "rad/s", "first derivative of the error, from the nominal z"),
    Field("e2", "rad/s^2", "second derivative of the error (corrected by the z3 estimate when it is on)"),
    Field("e3", "rad/s^3", "third derivative of the error (corrected by the z3 estimate when it is on)"),
    Field("s", "rad/s^3", "sliding variable of eq. (9), or the integral surface"),
    Field("ebar", "rad/s^4", "the ebar of the sliding variable"),
    Field("f_hat", "rad/s^4", "estimate of f used by the step (NaN in `pi` mode)"),
    Field("m_hat", "rad/(N m s^4)", "estimate of m used by the step (NaN in `pi` mode)"),
    Field("u", "N m", "the command published, after the limit"),
    Field("u_raw", "N m", "the command before the limit"),
    Field("u_robust", "rad/s^4", "robust term u_r of eq. (23)"),
    Field("saturated", "1", "1 if the limit was active, else 0"),
    Field("mode", "1", ", ".join(f"{code:g} `{mode}`" for mode, code in CONTROL_MODE_CODES.items())),
)

pack_controller_state = CONTROLLER_STATE_LAYOUT.packer(
    "stamp, out, y, mode",  # the joint_states stamp, the core's StepOutput, the measured y, a CONTROL_MODE_CODES
    bind="yd_, e_ = out.yd, out.e",
    stamp_sec="stamp.sec",
    stamp_nanosec="stamp.nanosec",
    t="out.t",
    dt="out.dt",
    yd="yd_[0]",
    yd1="yd_[1]",
    yd2="yd_[2]",
    yd3="yd_[3]",
    yd4="yd_[4]",
    y="y",
    e="e_[0]",
    e1="e_[1]",
    e2="e_[2]",
    e3="e_[3]",
    s="out.s",
    ebar="out.ebar",
    f_hat="out.f_hat",
    m_hat="out.m_hat",
    u="out.u",
    u_raw="out.u_raw",
    u_robust="out.u_robust",
    saturated="1.0 if out.saturated else 0.0",
    mode="mode",
)
"""``pack_controller_state(stamp, out, y, mode) -> array('d')``: one fjr_controller/state record."""

GROUND_TRUTH_LAYOUT = Layout.of(
    "fjr_plant_sim_ground_truth",
    Field(
        "stamp_sec",
        "s",
        "rig time of the true state: the stamp of the `joint_states` published with it, or `delay_periods` "
        "later than that stamp; whole seconds (an exact integer)",
    ),
    Field("stamp_nanosec", "ns", "that stamp's nanoseconds, 0 to 999999999 (an exact integer)"),
    Field("t", "s", "simulated time"),
    Field("f", "rad/s^4", "true f(x) of eq. (8), at the current load"),
    Field("m", "rad/(N m s^4)", "true m = K/(I J), at the current load"),
    Field("x1", "rad", "true link angle, before noise, quantisation and delay"),
    Field("x2", "rad/s", "true link velocity"),
    Field("x3", "rad", "true motor angle, on the link side of the gear"),
    Field("x4", "rad/s", "true motor velocity"),
    Field("u_applied", "N m", "torque applied over the period that ended at the stamp"),
)
pack_ground_truth = GROUND_TRUTH_LAYOUT.packer(
    "stamp, t, f, m, x, u_applied",  # the rig's stamp and time (s), true f and m, true state x (4), N m
    stamp_sec="stamp.sec",
    stamp_nanosec="stamp.nanosec",
    t="t",
    f="f",
    m="m",
    x1="x[0]",
    x2="x[1]",
    x3="x[2]",
    x4="x[3]",
    u_applied="u_applied",
)
"""``pack_ground_truth(stamp, t, f, m, x, u_applied) -> array('d')``: one fjr_plant_sim/ground_truth record."""

RECORD_LAYOUTS: Mapping[str, Layout] = {CONTROLLER_STATE: CONTROLLER_STATE_LAYOUT, GROUND_TRUTH: GROUND_TRUTH_LAYOUT}
"""The layout of each record topic (doc/interfaces.md's tables are rendered from these)."""


# --- raw CDR of the hot topics ------------------------------------------------------
# Plain CDR (XCDR1) as rmw writes it: a 4-byte encapsulation header (0, 1 little endian / 0, 0 big
# endian, 2 option bytes), then the fields, each aligned to its size counted from the end of the
# header; a string is a uint32 length (NUL included), the bytes and a NUL; a sequence a uint32 count
# and its elements. The nodes publish and take these bytes directly (rclpy raw=True and
# publish(bytes)): no message object is built on the hot path.
class CdrError(FjrError, ValueError):
    """Bytes that are not the plain CDR of the expected message type."""


_CDR_HEADER = 4
_NATIVE_LITTLE = sys.byteorder == "little"


class Stamp(NamedTuple):
    """A builtin_interfaces/Time as plain integers (what the packers' ``stamp.sec``, ``stamp.nanosec`` read)."""

    sec: int
    nanosec: int


class JointStateData(NamedTuple):
    """The fields of a decoded sensor_msgs/JointState, as the controller and the sim use them."""

    sec: int
    nanosec: int
    frame_id: str
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]

    def named_values(self) -> dict[str, float]:
        """``position/<joint>``, ``velocity/<joint>``, ``effort/<joint>`` -> value, in that order.

        A sequence shorter than ``name`` names fewer joints (a command carries efforts only).
        """
        values: dict[str, float] = {}
        for group, sequence in (("position", self.position), ("velocity", self.velocity), ("effort", self.effort)):
            for joint, value in zip(self.name, sequence, strict=False):
                values[f"{group}/{joint}"] = float(value)
        return values


class Float64MultiArrayData(NamedTuple):
    """A decoded std_msgs/Float64MultiArray: dims as (label, size, stride), data_offset, data."""

    dim: tuple[tuple[str, int, int], ...]
    data_offset: int
    data: tuple[float, ...]


class _Writer:
    """Appends aligned CDR fields to a bytearray (header included)."""

    def __init__(self, little: bool) -> None:
        self.order = "<" if little else ">"
        self.buf = bytearray((0, 1 if little else 0, 0, 0))

    def align(self, size: int) -> None:
        self.buf.extend(bytes(-(len(self.buf) - _CDR_HEADER) % size))

    def put(self, fmt: str, *values: Any) -> int:
        """Align to the first item's size, append; return the offset the values start at."""
        self.align(struct.calcsize(fmt[0]))
        at = len(self.buf)
        self.buf.extend(struct.pack(self.order + fmt, *values))
        return at

    def string(self, text: str) -> None:
        data = text.encode()
        self.put("I", len(data) + 1)
        self.buf.extend(data + b"\x00")

    def doubles(self, values: Sequence[float]) -> int:
        """A float64 sequence; the offset of its first double (where it would be if empty)."""
        self.put("I", len(values))
        if values:  # an empty sequence is not aligned (rmw and rosbags agree)
            self.align(8)
        at = len(self.buf)
        self.buf.extend(struct.pack(f"{self.order}{len(values)}d", *values))
        return at


# A compiled struct and the alignment of its first item, per byte order and format (the analysis reads
# 10^6 messages: compiling them per field doubled its decode time).
_FORMATS: dict[str, tuple[struct.Struct, int]] = {}


class _Reader:
    """Reads aligned CDR fields from bytes; CdrError past the end or on a bad string."""

    def __init__(self, raw: bytes) -> None:
        if len(raw) < _CDR_HEADER or raw[0] != 0 or raw[1] not in (0, 1):
            raise CdrError("not plain CDR (encapsulation header)")
        self.raw, self.pos = raw, _CDR_HEADER
        self.order = "<" if raw[1] == 1 else ">"

    def get(self, fmt: str) -> tuple[Any, ...]:
        key = self.order + fmt
        compiled = _FORMATS.get(key)
        if compiled is None:
            compiled = (struct.Struct(key), struct.calcsize(fmt.lstrip("0123456789")[0]))
            if len(_FORMATS) < 256:  # the formats of our types, and sequence lengths seen
                _FORMATS[key] = compiled
        layout, alignment = compiled
        self.pos += -(self.pos - _CDR_HEADER) % alignment
        try:
            values = layout.unpack_from(self.raw, self.pos)
        except struct.error as exc:
            raise CdrError(f"CDR message too short at byte {self.pos}") from exc
        self.pos += layout.size
        return values

    def string(self) -> str:
        (length,) = self.get("I")
        end = self.pos + length
        if length == 0 or end > len(self.raw) or self.raw[end - 1] != 0:
            raise CdrError(f"bad CDR string at byte {self.pos}")
        try:
            text = self.raw[self.pos : end - 1].decode()
        except UnicodeDecodeError as exc:
            raise CdrError(f"CDR string at byte {self.pos} is not UTF-8") from exc
        self.pos = end
        return text

    def count(self, what: str) -> int:
        """A sequence's length; CdrError for one the bytes cannot hold (refused before any allocation)."""
        (count,) = self.get("I")
        if count > len(self.raw):
            raise CdrError(f"CDR sequence of {count} {what} in {len(self.raw)} bytes")
        return int(count)

    def doubles(self) -> tuple[float, ...]:
        count = self.count("doubles")
        if count == 0:
            return ()
        values: tuple[float, ...] = self.get(f"{count}d")
        return values


def encode_joint_state(
    stamp: Stamp,
    *,
    name: Sequence[str],
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
    frame_id: str = "",
    little: bool = _NATIVE_LITTLE,
) -> bytes:
    """The plain CDR of a sensor_msgs/JointState (header.stamp, header.frame_id, name, position, velocity, effort)."""
    w = _Writer(little)
    w.put("iI", stamp.sec, stamp.nanosec)
    w.string(frame_id)
    w.put("I", len(name))
    for text in name:
        w.string(text)
    for values in (position, velocity, effort):
        w.doubles(values)
    return bytes(w.buf)


def decode_joint_state(raw: bytes) -> JointStateData:
    """Every field of a sensor_msgs/JointState from its plain CDR (either byte order); CdrError if it is not one."""
    r = _Reader(raw)
    sec, nanosec = r.get("iI")
    frame_id = r.string()
    name = tuple(r.string() for _ in range(r.count("names")))
    return JointStateData(sec, nanosec, frame_id, name, r.doubles(), r.doubles(), r.doubles())


def encode_float64_multiarray(
    dim: Sequence[tuple[str, int, int]],
    data: Sequence[float],
    *,
    data_offset: int = 0,
    little: bool = _NATIVE_LITTLE,
) -> bytes:
    """The plain CDR of a std_msgs/Float64MultiArray; ``dim`` as (label, size, stride)."""
    w = _Writer(little)
    w.put("I", len(dim))
    for label, size, stride in dim:
        w.string(label)
        w.put("II", size, stride)
    w.put("I", data_offset)
    w.doubles(data)
    return bytes(w.buf)


def decode_float64_multiarray(raw: bytes) -> Float64MultiArrayData:
    """Every field of a std_msgs/Float64MultiArray from its plain CDR; CdrError if it is not one."""
    r = _Reader(raw)
    dims = []
    for _ in range(r.count("dimensions")):
        label = r.string()
        size, stride = r.get("II")
        dims.append((label, size, stride))
    (data_offset,) = r.get("I")
    return Float64MultiArrayData(tuple(dims), data_offset, r.doubles())


class DiagnosticStatusData(NamedTuple):
    """A diagnostic_msgs/DiagnosticStatus as plain values: level 0 OK, 1 WARN, 2 ERROR, 3 STALE."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]  # (key, value) pairs


def encode_diagnostic_array(
    stamp: Stamp, status: Sequence[DiagnosticStatusData], *, frame_id: str = "", little: bool = _NATIVE_LITTLE
) -> bytes:
    """The plain CDR of a diagnostic_msgs/DiagnosticArray (header, status[]).

    The controller's once-a-second report: built from message objects it cost 0.5-1.5 ms of a 1 ms
    period (and 15-40 ms the first time, loading the type support), long enough to miss periods.
    """
    w = _Writer(little)
    w.put("iI", stamp.sec, stamp.nanosec)
    w.string(frame_id)
    w.put("I", len(status))
    for item in status:
        w.put("B", item.level)
        w.string(item.name)
        w.string(item.message)
        w.string(item.hardware_id)
        w.put("I", len(item.values))
        for key, value in item.values:
            w.string(key)
            w.string(value)
    return bytes(w.buf)


def decode_diagnostic_array(raw: bytes) -> tuple[Stamp, str, tuple[DiagnosticStatusData, ...]]:
    """(stamp, frame_id, status) of a diagnostic_msgs/DiagnosticArray from its plain CDR; CdrError if not one."""
    r = _Reader(raw)
    sec, nanosec = r.get("iI")
    frame_id = r.string()
    status = []
    for _ in range(r.count("statuses")):
        (level,) = r.get("B")
        name, message, hardware_id = r.string(), r.string(), r.string()
        values = tuple((r.string(), r.string()) for _ in range(r.count("key-values")))
        status.append(DiagnosticStatusData(level, name, message, hardware_id, values))
    return Stamp(sec, nanosec), frame_id, tuple(status)


def encode_clock(sec: int, nanosec: int, *, little: bool = _NATIVE_LITTLE) -> bytes:
    """The plain CDR of a rosgraph_msgs/Clock."""
    w = _Writer(little)
    w.put("iI", sec, nanosec)
    return bytes(w.buf)


def decode_clock(raw: bytes) -> tuple[int, int]:
    """(sec, nanosec) of a rosgraph_msgs/Clock from its plain CDR."""
    sec, nanosec = _Reader(raw).get("iI")
    return int(sec), int(nanosec)


class JointStateWriter:
    """Builds the CDR of JointStates with fixed names and sequence lengths by patching a template.

    ``pack(sec, nanosec, values)``: ``values`` holds the positions, then the velocities, then the
    efforts (``len(position) + len(velocity) + len(effort)`` floats, the counts given here). About
    four struct calls a message: what the hot topics cost on our side.
    """

    def __init__(
        self, name: Sequence[str], *, position: int, velocity: int, effort: int, little: bool = _NATIVE_LITTLE
    ) -> None:
        w = _Writer(little)
        w.put("iI", 0, 0)
        w.string("")
        w.put("I", len(name))
        for text in name:
            w.string(text)
        self._slices: list[tuple[struct.Struct, int, int, int]] = []  # (struct, offset, first value, end value)
        first = 0
        for count in (position, velocity, effort):
            at = w.doubles([0.0] * count)
            if count:
                self._slices.append((struct.Struct(f"{w.order}{count}d"), at, first, first + count))
            first += count
        self.size = first
        self._stamp = struct.Struct(w.order + "iI")
        self._template = w.buf

    def pack(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        buf = self._template
        self._stamp.pack_into(buf, _CDR_HEADER, sec, nanosec)
        for packer, at, first, end in self._slices:
            packer.pack_into(buf, at, *values[first:end])
        return bytes(buf)


class JointStateReader:
    """decode_joint_state with a fast path for a run of messages of one shape (the sim's, the controller's).

    After a full decode, the layout of the message is kept: one struct reads its stamp, its doubles
    and, as byte strings, everything between them (header, frame_id, names, the three counts). A
    message of the same length whose byte strings are the learnt ones is then read with that one
    struct call (bytes past the last field, as rmw's size estimate leaves, are ignored, as
    decode_joint_state ignores them). Anything else takes the full decode, so the result is always
    that of decode_joint_state.
    """

    def __init__(self) -> None:
        self._length = -1
        self._struct: struct.Struct | None = None
        self._constant: tuple[bytes, ...] = ()  # the non-double bytes, in the message's order
        self._constant_at: Callable[[tuple[Any, ...]], tuple[Any, ...]] = operator.itemgetter(0, 0)
        self._cached: JointStateData | None = None
        self._ranges = (0, 0, 0, 0)  # where position, velocity and effort start in the struct's values, and its end
        self.fast_reads = 0  # messages read by the fast path

    def read(self, raw: bytes) -> JointStateData:
        fast = self._struct
        if fast is not None and len(raw) == self._length:
            values = fast.unpack_from(raw, 0)
            if self._constant_at(values) == self._constant:
                self.fast_reads += 1
                cached = self._cached
                assert cached is not None
                p, v, e, end = self._ranges
                return JointStateData(
                    values[1],
                    values[2],
                    cached.frame_id,
                    cached.name,
                    values[p : v - 1],
                    values[v : e - 1],
                    values[e:end],
                )
        msg = decode_joint_state(raw)
        self._learn(raw, msg)
        return msg

    def _learn(self, raw: bytes, msg: JointStateData) -> None:
        order = "<" if raw[1] == 1 else ">"
        w = _Writer(order == "<")
        w.put("iI", 0, 0)
        w.string(msg.frame_id)
        w.put("I", len(msg.name))
        for text in msg.name:
            w.string(text)
        # The struct's values: the CDR header, sec, nanosec, then for each of the three sequences its
        # leading bytes (count, padding) as one string and its doubles.
        fmt, constant, where, pos = f"{_CDR_HEADER}siI", [bytes(raw[:_CDR_HEADER])], [0], _CDR_HEADER + 8
        index, starts = 3, []  # the next value's index; where each sequence's doubles start
        for values in (msg.position, msg.velocity, msg.effort):
            at = w.doubles(values)
            constant.append(bytes(w.buf[pos:at]))
            where.append(index)
            starts.append(index + 1)
            index += 1 + len(values)
            fmt += f"{at - pos}s{len(values)}d"
            pos = at + 8 * len(values)
        if len(w.buf) > len(raw):  # cannot be: decode_joint_state read it
            self._struct = None
            return
        self._length, self._constant, self._cached = len(raw), tuple(constant), msg
        self._constant_at = operator.itemgetter(*where)
        self._ranges = (starts[0], starts[1], starts[2], index)
        self._struct = struct.Struct(order + fmt)


class RecordWriter:
    """The CDR of one layout's Float64MultiArray records, by patching a template (``pack(values)``)."""

    def __init__(self, layout: Layout, *, little: bool = _NATIVE_LITTLE) -> None:
        size = len(layout.fields)
        w = _Writer(little)
        w.put("I", 1)
        w.string(layout.label)
        w.put("II", size, size)
        w.put("I", 0)
        self._at = w.doubles([0.0] * size)
        self._data = struct.Struct(f"{w.order}{size}d")
        self._template = w.buf

    def pack(self, values: Sequence[float]) -> bytes:
        buf = self._template
        self._data.pack_into(buf, self._at, *values)
        return bytes(buf)


class RecordReader:
    """decode_float64_multiarray with a fast path for a run of records of one layout (a record topic).

    After a full decode, a message of the same length whose bytes before the data (header, dims,
    label, data_offset, count) are the same is read with one struct call; anything else takes the
    full decode, so the result is always that of decode_float64_multiarray.
    """

    def __init__(self) -> None:
        self._length = -1
        self._prefix = b""
        self._struct: struct.Struct | None = None
        self._cached: Float64MultiArrayData | None = None
        self.fast_reads = 0  # messages read by the fast path

    def read(self, raw: bytes) -> Float64MultiArrayData:
        fast, cached = self._struct, self._cached
        if fast is not None and cached is not None and len(raw) == self._length and raw.startswith(self._prefix):
            self.fast_reads += 1
            return Float64MultiArrayData(cached.dim, cached.data_offset, fast.unpack_from(raw, len(self._prefix)))
        msg = decode_float64_multiarray(raw)
        if msg.data:  # the doubles end the message: what is before them fixes the layout
            w = _Writer(raw[1] == 1)
            w.put("I", len(msg.dim))
            for label, size, stride in msg.dim:
                w.string(label)
                w.put("II", size, stride)
            w.put("I", msg.data_offset)
            at = w.doubles(msg.data)
            self._length, self._prefix, self._cached = len(raw), bytes(raw[:at]), msg
            self._struct = struct.Struct(f"{w.order}{len(msg.data)}d")
        return msg


# --- the plant state on sensor_msgs/JointState -----------------------------------------
class JointMap:
    """The plant state x = (x1, x2, x3, x4) and the torque u on ``sensor_msgs/JointState``, by joint name.

    ``joint_states``: ``link_joint`` carries x1 (rad) and x2 (rad/s) as its position and velocity,
    ``motor_joint`` x3 (rad, on the link side of the gear) and x4 (rad/s); the motor's effort, where
    present, is the torque applied over the period that ended at the stamp (N m). ``joint_commands``:
    ``name: [motor_joint]``, ``effort: [u]`` (N m). Joints are found by name, never by index, so
    their order is free and other joints may be present. Every part of the package that turns a
    state or a command into a message or back goes through this class.
    """

    def __init__(self, *, link_joint: str = LINK_JOINT, motor_joint: str = MOTOR_JOINT) -> None:
        if not link_joint or not motor_joint or link_joint == motor_joint:
            raise InvalidArgumentError(
                f"the link and motor joints need two distinct names, got {link_joint!r} and {motor_joint!r}"
            )
        self.link_joint, self.motor_joint = link_joint, motor_joint
        self._names: tuple[str, ...] | None = None  # the names the indices below are of
        self._link = self._motor = -1

    def _find(self, names: Sequence[str]) -> bool:
        if names == self._names:  # the readers hand the same tuple back: a cheap check
            return True
        try:
            self._link, self._motor = names.index(self.link_joint), names.index(self.motor_joint)
        except ValueError:
            return False
        self._names = tuple(names)
        return True

    def state(self, msg: JointStateData) -> tuple[float, float, float, float] | None:
        """(x1, x2, x3, x4) of a ``joint_states`` message, or None.

        None without either joint, or with ``position`` or ``velocity`` not as long as ``name``. The
        values are not checked for finiteness (the caller's rule).
        """
        n = len(msg.name)
        if not self._find(msg.name) or len(msg.position) != n or len(msg.velocity) != n:
            return None
        i, j = self._link, self._motor
        return (msg.position[i], msg.velocity[i], msg.position[j], msg.velocity[j])

    def reported_effort(self, msg: JointStateData) -> float | None:
        """The motor's effort of a ``joint_states`` message (the applied torque, N m), or None.

        None where ``effort`` is not as long as ``name``, the motor joint is missing, or the value
        is not finite.
        """
        effort = msg.effort
        if not self._find(msg.name) or len(effort) != len(msg.name):
            return None
        u = float(effort[self._motor])
        return u if math.isfinite(u) else None

    def state_writer(self, *, little: bool = _NATIVE_LITTLE) -> JointStateWriter:
        """The writer of ``joint_states`` (names link, motor); its values are :meth:`state_values`."""
        return JointStateWriter([self.link_joint, self.motor_joint], position=2, velocity=2, effort=2, little=little)

    @staticmethod
    def state_values(x: Sequence[float] | Any, applied_effort: float) -> tuple[float, ...]:
        """The values of :meth:`state_writer` for state ``x`` and the motor torque applied (N m)."""
        return (float(x[0]), float(x[2]), float(x[1]), float(x[3]), 0.0, float(applied_effort))

    def command_writer(self, *, little: bool = _NATIVE_LITTLE) -> JointStateWriter:
        """The writer of ``joint_commands``: ``pack(sec, nanosec, (u,))``."""
        return JointStateWriter([self.motor_joint], position=0, velocity=0, effort=1, little=little)

    def command_effort(self, names: Sequence[str], efforts: Sequence[float]) -> float | None:
        """The motor's effort in a command (N m), or None if the command cannot be used.

        None without the motor joint, without an effort for it, or for a value that is not finite.
        """
        try:
            u = efforts[list(names).index(self.motor_joint)]
        except (ValueError, IndexError):
            return None
        return float(u) if math.isfinite(u) else None

    @staticmethod
    def joint_value(names: Sequence[str], values: Sequence[float], joint: str) -> float:
        """The value of ``joint`` in one of a message's sequences; NaN where the message lacks it."""
        if joint not in names:
            return math.nan
        i = names.index(joint)
        return float(values[i]) if i < len(values) else math.nan
