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

from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, overload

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
@dataclass(frozen=True)
class Layout:
    """Named fields of a Float64MultiArray record."""

    name: str
    fields: tuple[str, ...]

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


CONTROLLER_STATE_LAYOUT = Layout(
    "fjr_controller_state",
    (
        "stamp_sec",  # of the joint_states message answered
        "stamp_nanosec",
        "t",  # s since the reference start
        "dt",  # s, step length used by the update laws
        "yd",  # rad, and its derivatives yd1 .. yd4 (rad/s^k)
        "yd1",
        "yd2",
        "yd3",
        "yd4",
        "y",  # rad, measured link angle
        "e",  # rad, z1 - yd of the state the law used (the measured x, or x_hat with state_estimator), e1 .. e3 from z
        "e1",
        "e2",
        "e3",
        "s",  # sliding variable of eq. (9) (or the integral surface)
        "ebar",
        "f_hat",  # estimate of f, rad/s^4 (NaN in pi mode)
        "m_hat",  # estimate of m, rad/(N m s^4) (NaN in pi mode)
        "u",  # N m, the command published (after the limit)
        "u_raw",  # N m, before the limit
        "u_robust",  # robust term of eq. (23)
        "saturated",  # 1 if the limit was active
        "mode",  # 0 asmc, 1 pi, 2 excitation
    ),
)
CONTROL_MODE_CODES: Mapping[str, float] = {"asmc": 0.0, "pi": 1.0, "excitation": 2.0}
"""The ``mode`` field of the controller state."""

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

GROUND_TRUTH_LAYOUT = Layout(
    "fjr_plant_sim_ground_truth",
    (
        "stamp_sec",  # rig time of the true state: the stamp of the joint_states published with it,
        "stamp_nanosec",  # or delay_periods later than that stamp when the measurement is delayed
        "t",  # s of simulated time
        "f",  # true f(x) of eq. (8), rad/s^4
        "m",  # true m = K/(I J)
        "x1",  # true state (before noise, quantisation and delay)
        "x2",
        "x3",
        "x4",
        "u_applied",  # N m, torque applied over the step that ended at the stamp
    ),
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
