"""Topic names and the layouts of the package's own messages (no rclpy here).

``fjr_controller/state`` and ``fjr_plant_sim/ground_truth`` are
``std_msgs/Float64MultiArray`` messages with one dimension whose ``label``
is ``<layout name>:<field>,<field>,...``: self-describing, so a bag stays
readable when fields are added (readers look fields up by name, never by
index). ``stamp_sec`` and ``stamp_nanosec`` are the stamp of the
``joint_states`` message the record belongs to, as exact integers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

JOINT_STATES = "joint_states"
JOINT_COMMANDS = "joint_commands"
CONTROLLER_STATE = "fjr_controller/state"
GROUND_TRUTH = "fjr_plant_sim/ground_truth"
CLOCK = "clock"
LINK_JOINT = "link_joint"
MOTOR_JOINT = "motor_joint"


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
        "e",  # rad, y - yd, and its derivatives from the nominal z (e1 .. e3)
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
