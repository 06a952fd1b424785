"""The ROS parameters of the three nodes, derived from the one table (core/spec.py).

Every parameter is declared once, as a field of a config class with its
ROS name, default, unit, range and description: the core's ControllerConfig,
PlantParameters and RigConfig, and here the nodes' own settings
(ControllerNodeSettings, SimNodeSettings). This module only collects those
declarations into the per-node tuples of ParamSpecs that the nodes declare
(fjr_control/ros/params.py) and the tables of doc/parameters.md show
(fjr_control/parameter_docs.py), and builds the config objects from a set of
ROS-named values. Each value is checked once, when its config object is
built. No rclpy here, so the offline runner reads the same parameter files.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fjr_control.core.config import ControllerConfig
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.estimator import EstimatorSettings
from fjr_control.core.excitation import ExcitationSettings
from fjr_control.core.friction import NominalFriction
from fjr_control.core.plant import PlantParameters
from fjr_control.core.spec import ParamSpec, check_fields, from_values, param, specs
from fjr_control.wire import LINK_JOINT, MOTOR_JOINT, JointMap
from fjr_plant_sim.rig import RigConfig

__all__ = [
    "CONTROLLER_SPECS",
    "PLANT_SPECS",
    "RECORDER_SPECS",
    "SIM_SPECS",
    "ControllerNodeSettings",
    "JointNames",
    "ParamSpec",
    "ProcessSettings",
    "SimNodeSettings",
    "controller_config",
    "controller_settings",
    "joint_map",
    "process_settings",
    "rig_config",
    "sim_settings",
]

SIM_MODES = ("lockstep", "realtime")


@dataclass(frozen=True, kw_only=True)
class ControllerNodeSettings:
    """What only the controller node has (not the law's): outputs, arming, stamp rules, queue."""

    ros2_control_topic: str = param(
        "",
        "also publish std_msgs/Float64MultiArray [u] on this topic (e.g. effort_controller/commands); '' = off",
        read_only=True,
    )
    autostart: bool = param(
        True,
        "configure and activate at start (as an unmanaged node); false: wait in unconfigured for the lifecycle "
        "transitions (ros2 lifecycle set /fjr_controller configure, then activate)",
        read_only=True,
    )
    start_enabled: bool = param(
        True,
        "armed at configure; fjr_controller/enable (std_srvs/SetBool) arms and disarms (a shortcut: the law "
        "drives the motor only while active and armed)",
    )
    estimates_file: str = param(
        "",
        "warm start: the learnt state is written to this file (JSON, atomically) on deactivate and shutdown, "
        "and loaded on activate when compatible (same basis, nominal model, feedforward, surface); '' = off",
    )
    implausible_disarm: int = param(
        100,
        "this many states in a row outside the envelope (position_limit, velocity_limit, deflection_limit) "
        "disarm the controller to zero effort, ERROR on diagnostics, until it is activated again; 0 = never",
        "1",
        low=0,
    )
    saturation_disarm: float = param(
        0.5,
        "this share of the commands over the last saturation_window clipped at effort_limit disarms the "
        "controller to zero effort, ERROR on diagnostics, until it is armed or activated again; 0 = never",
        "1",
        low=0.0,
        high=1.0,
    )
    saturation_window: float = param(
        0.5,
        "the window of stamps over which saturation_disarm counts the clipped commands (and diagnostics show "
        "clipped_share); it counts once the window is full",
        "s",
        positive=True,
    )
    expected_state_period: float = param(
        0.0,
        "the rig's sampling period the stamp intervals are measured against on diagnostics (lost states, "
        "WARN when the median interval is 20 % off); 0 = learnt from the first 100 intervals after activation",
        "s",
        low=0.0,
    )
    time_jump_restart: float = param(
        1.0,
        "a state stamp this far before or after the previous one restarts the controller (t = 0, estimates "
        "re-initialised); smaller steps back are skipped (3 in a row restart); 0 = never restart on a jump",
        "s",
        low=0.0,
    )
    state_queue_depth: int = param(
        10,
        "keep-last depth of the joint_states subscription (reliable); 1 answers only the newest state "
        "when the controller falls behind a realtime rig",
        "1",
        low=1,
        read_only=True,
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True, kw_only=True)
class SimNodeSettings:
    """What only the sim node has (not the simulated rig's): pacing, timeouts, duration."""

    mode: str = param("lockstep", "lockstep (wait for each command) or realtime (wall-clock period)", choices=SIM_MODES)
    command_timeout: float = param(
        0.1,  # a dead controller's last command must not be held forever by default
        "steady-clock time without a fresh command before zero effort is applied; 0 = never (unsafe on a rig)",
        "s",
        low=0.0,
    )
    duration: float = param(0.0, "stop cleanly after this much simulated time; 0 = run until stopped", "s", low=0.0)
    lockstep_timeout: float = param(
        10.0, "lockstep: stop with an error after this long without a matching command", "s", positive=True
    )
    resend_interval: float = param(
        0.1,
        "lockstep: republish the pending state when its command has not come within this time",
        "s",
        positive=True,
    )
    start_subscribers: int = param(
        1,
        "lockstep: wait for this many joint_states subscribers (controller, recorder, ...) before the first state",
        "1",
        low=1,
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True, kw_only=True)
class JointNames:
    """The names of the link and motor joints on joint_states and joint_commands (a URDF's, as published)."""

    link_joint_name: str = param(
        LINK_JOINT,
        "the joint whose position and velocity on joint_states are the link's angle x1 and velocity x2; "
        "other joints in the message are ignored",
        read_only=True,
    )
    motor_joint_name: str = param(
        MOTOR_JOINT,
        "the joint whose position and velocity on joint_states are the motor's x3 and x4, and the one "
        "joint_commands names",
        read_only=True,
    )

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def joint_map(self) -> JointMap:
        """The mapping of the plant state and the torque on JointState for these names."""
        return JointMap(link_joint=self.link_joint_name, motor_joint=self.motor_joint_name)


def joint_map(values: Mapping[str, Any]) -> JointMap:
    """The JointMap of a node's ROS-named values (link_joint_name, motor_joint_name; others ignored)."""
    names: JointNames = _built(from_values, JointNames, values)
    return names.joint_map


EXECUTORS = ("events", "single")


def _cpu_list(text: str) -> tuple[int, ...]:
    """``'1'``, ``'0,1'`` or ``'0-3'`` as CPU numbers; InvalidArgumentError if it is none of these."""
    cpus: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in text.split(","))):
            first, dash, last = part.partition("-")
            cpus.extend(range(int(first), int(last if dash else first) + 1))
    except ValueError as exc:
        raise InvalidArgumentError(f"cpu_affinity {text!r} is not a CPU list like '1', '0,1' or '0-3'") from exc
    if any(cpu < 0 for cpu in cpus):
        raise InvalidArgumentError(f"cpu_affinity {text!r} names a negative CPU")
    return tuple(sorted(set(cpus)))


@dataclass(frozen=True, kw_only=True)
class ProcessSettings:
    """How a node's process runs (fjr_control/ros/process.py): its executor, CPUs and scheduling."""

    executor: str = param(
        "events",
        "the process's executor: events (rclpy's EventsExecutor: about 20x less dispatch per message) or single "
        "(rclpy's SingleThreadedExecutor); doc/benchmarks.md, 'Executor'",
        choices=EXECUTORS,
        read_only=True,
    )
    cpu_affinity: str = param(
        "",
        "pin the process to these CPUs ('1', '0,1', '0-3'); '' = any CPU; where the OS refuses, one log line "
        "and the health status say so and the node runs unpinned",
        read_only=True,
    )
    sched_priority: int = param(
        0,
        "SCHED_FIFO realtime priority of the process (1-99, needs CAP_SYS_NICE or an rtprio limit); 0 = the "
        "normal scheduler; where the OS refuses, one log line and the health status say so",
        "1",
        low=0,
        high=99,
        read_only=True,
    )

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def cpus(self) -> tuple[int, ...]:
        return _cpu_list(self.cpu_affinity)


# The sim's rig is built once: every parameter but these is read-only.
SIM_RECONFIGURABLE = ("command_timeout",)

PLANT_SPECS = specs(PlantParameters)
CONTROLLER_SPECS: tuple[ParamSpec, ...] = (
    specs(ControllerConfig)
    + specs(EstimatorSettings)
    + specs(ExcitationSettings)
    + PLANT_SPECS
    + specs(NominalFriction)
    + specs(ControllerNodeSettings)
    + specs(JointNames)
    + specs(ProcessSettings)
)
_SIM_ALL = (
    specs(SimNodeSettings)[:1]
    + specs(RigConfig)
    + PLANT_SPECS
    + specs(SimNodeSettings)[1:]
    + specs(JointNames)
    + specs(ProcessSettings)
)
SIM_SPECS: tuple[ParamSpec, ...] = tuple(
    ParamSpec(**{**vars(spec), "read_only": spec.name not in SIM_RECONFIGURABLE}) for spec in _SIM_ALL
)


def _known(node_specs: tuple[ParamSpec, ...], values: Mapping[str, Any]) -> Mapping[str, Any]:
    unknown = sorted(set(values) - {spec.name for spec in node_specs})
    if unknown:
        raise InvalidArgumentError(f"unknown parameters: {', '.join(unknown)}")
    return values


def _built(make: Any, *args: Any, **kwargs: Any) -> Any:
    try:
        return make(*args, **kwargs)
    except TypeError as exc:  # a value of a type no check expected (e.g. a dict)
        raise InvalidArgumentError(str(exc)) from exc


def controller_settings(values: Mapping[str, Any]) -> tuple[ControllerConfig, ControllerNodeSettings]:
    """The controller's config and node settings from ROS-named values (missing ones: defaults)."""
    _known(CONTROLLER_SPECS, values)
    nominal = _built(from_values, PlantParameters, values)
    excitation = _built(from_values, ExcitationSettings, values)
    estimator = _built(from_values, EstimatorSettings, values)
    friction = _built(from_values, NominalFriction, values)
    config = _built(
        from_values,
        ControllerConfig,
        values,
        nominal=nominal,
        excitation=excitation,
        estimator=estimator,
        friction=friction,
    )
    return config, _built(from_values, ControllerNodeSettings, values)


def controller_config(values: Mapping[str, Any]) -> ControllerConfig:
    """ControllerConfig from ROS-style controller parameters (missing ones take defaults)."""
    return controller_settings(values)[0]


def sim_settings(values: Mapping[str, Any]) -> tuple[RigConfig, SimNodeSettings]:
    """The simulated rig's config and the sim node's settings from ROS-named values."""
    _known(SIM_SPECS, values)
    plant = _built(from_values, PlantParameters, values)
    return _built(from_values, RigConfig, values, plant=plant), _built(from_values, SimNodeSettings, values)


def process_settings(values: Mapping[str, Any]) -> ProcessSettings:
    """A node's process settings from its ROS-named values (the others are ignored); checked here."""
    settings: ProcessSettings = _built(from_values, ProcessSettings, values)
    settings.cpus  # noqa: B018 - the CPU list's check, at start-up
    return settings


def rig_config(values: Mapping[str, Any]) -> RigConfig:
    """RigConfig from ROS-style sim parameters (node-only ones such as mode are ignored here)."""
    return sim_settings(values)[0]


# fjr_recorder: read-only (a bag's folder, storage and topics are fixed when it is created).
from fjr_control.wire import RUN_TOPICS as RECORDER_TOPICS  # noqa: E402 - the run's topics, defined on the wire

RECORDER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "output",
        "",
        "bag folder to create (an existing path is refused); empty = fjr_run_<date>-<time> in the working directory",
        read_only=True,
    ),
    ParamSpec("storage", "sqlite3", "rosbag2 storage plugin", choices=("sqlite3", "mcap"), read_only=True),
    ParamSpec("topics", list(RECORDER_TOPICS), "topics to record (names as the node resolves them)", read_only=True),
    ParamSpec(
        "split_period",
        2.0,
        "steady-clock time between syncs of the bag (sqlite3: a commit into its file and metadata.yaml rewritten; "
        "mcap: the open file closed into the bag); bounds the loss on SIGKILL",
        "s",
        low=0.0,
        low_open=True,
        read_only=True,
    ),
    ParamSpec(
        "max_bag_duration",
        0.0,
        "steady-clock time after which a new bag file is started, as ros2 bag record --max-bag-duration; "
        "0 = one file per run (sqlite3; mcap has a file per split_period)",
        "s",
        low=0.0,
        read_only=True,
    ),
    # The recorder cannot know the controller's names: '' (the default) stores none and the readers infer them.
    *(
        ParamSpec(
            f"{joint}_joint_name",
            "",
            f"the {joint} joint's name, stored in the bag's metadata (custom_data) where fjr analyze and fjr "
            "identify look first; '' = not stored (they infer it from joint_states)",
            read_only=True,
        )
        for joint in ("link", "motor")
    ),
    # Its process as the other nodes': with the SingleThreadedExecutor, taking a message cost the recorder
    # ~145 us, most of a core at 1 kHz with four topics (doc/benchmarks.md, "The recorder's executor").
    *specs(ProcessSettings),
)
