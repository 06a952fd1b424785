"""The demo's runs without DDS: the offline closed loop, written into a bag as fjr_recorder writes one.

The lockstep run over DDS and the offline loop (fjr_control/closed_loop.py) are the same sampled-data
loop (their states agree to float round-off). :class:`BagMessages` takes what the sim and the
controller would publish at each step and writes it, with their own packers and CDR writers
(fjr_control/wire.py), into a rosbag2 through the recorder's :class:`~fjr_control.bag.writer.BagWriter`:
the same topics, types, layouts, stamps, offered QoS and joint names, so ``fjr analyze`` and the figures
read it as a recorded run. Each message's bag time is the rig's time at its step, the simulated clock
a recorder with ``use_sim_time`` stamps it with. No rclpy here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from fjr_control import wire
from fjr_control.bag.writer import BagWriter
from fjr_control.closed_loop import run_closed_loop
from fjr_control.core.controller import ControlOutput
from fjr_control.core.errors import DivergenceError
from fjr_control.core.handler import SaturationWatch
from fjr_control.demo.errors import DemoError
from fjr_control.parameters import controller_settings, joint_map
from fjr_control.scenario import Scenario
from fjr_plant_sim.rig import SimulatedRig
from fjr_plant_sim.sequencing import measurement_stamp_ns, preroll

_INFINITE = QosTime(9_223_372_036, 854_775_807)  # rmw's infinite duration, as the graph reports it


def offered_qos(profile: wire.Qos = wire.PUBLISH_QOS) -> Qos:
    """The QoS a recorder stores for one of the nodes' writers: what the ROS graph reports of it.

    The graph gives reliability and durability; history, depth and the durations it does not
    carry (unknown, 0, infinite), so the recorder's metadata holds those.
    """
    return Qos(
        history=QosHistory.UNKNOWN,
        depth=0,
        reliability=QosReliability.RELIABLE if profile.reliability == "reliable" else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if profile.durability == "transient_local" else QosDurability.VOLATILE,
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


class BagMessages:
    """The sim's and the controller's messages of each step of the offline loop, into an open bag.

    At a step: ``joint_states`` (the measured state, stamped with its sampling time), the ground
    truth (stamped with the rig's time), and unless the state was lost on the wire the command and
    the ``fjr_controller/state`` record, both stamped with the state's stamp, as the nodes publish
    them (fjr_plant_sim/node.py, fjr_control/ros/controller_node.py). ``saturation``: the node's
    saturation watchdog, as the loop runs it: from its trip on, zero effort and no record.
    """

    def __init__(
        self, bag: BagWriter, scenario: Scenario, *, control_mode: str, saturation: SaturationWatch | None = None
    ) -> None:
        qos = [offered_qos()]
        topics = {topic: bag.add_topic("/" + topic, wire.TYPES[topic], qos=qos) for topic in wire.RUN_TOPICS}
        self._write = bag.write
        self._states, self._commands = topics[wire.JOINT_STATES], topics[wire.JOINT_COMMANDS]
        self._records, self._truths = topics[wire.CONTROLLER_STATE], topics[wire.GROUND_TRUTH]
        self._sim_joints = joint_map(scenario.sim_params)
        self._state_writer = self._sim_joints.state_writer()
        self._command_writer = joint_map(scenario.controller_params).command_writer()
        self._record_writer = wire.RecordWriter(wire.CONTROLLER_STATE_LAYOUT)
        self._truth_writer = wire.RecordWriter(wire.GROUND_TRUTH_LAYOUT)
        self._mode = wire.CONTROL_MODE_CODES[control_mode]
        self._period_ns = wire.seconds_ns(scenario.rig.period)
        self._saturation = saturation
        self.states = 0  # joint_states messages written

    def step(
        self, rig: SimulatedRig, x_meas: NDArray[np.float64], out: ControlOutput | None, *, f: float, m: float
    ) -> None:
        rig_ns = rig.time_ns
        stamp = wire.Stamp(*wire.ns_stamp(measurement_stamp_ns(rig_ns, rig, self._period_ns)))
        write = self._write
        if out is not None:
            values = self._sim_joints.state_values(x_meas, rig.applied_effort)
            write(self._states, rig_ns, self._state_writer.pack(stamp.sec, stamp.nanosec, values))
            self.states += 1
        truth = wire.pack_ground_truth(wire.Stamp(*wire.ns_stamp(rig_ns)), rig.time, f, m, rig.x, rig.applied_effort)
        write(self._truths, rig_ns, self._truth_writer.pack(truth))
        if out is not None:
            write(self._commands, rig_ns, self._command_writer.pack(stamp.sec, stamp.nanosec, (out.u,)))
            if self._saturation is not None and self._saturation.tripped:
                return  # disarmed by the saturation watchdog: zero effort and, as from the node, no record
            record = wire.pack_controller_state(stamp, out, float(x_meas[0]), self._mode)
            write(self._records, rig_ns, self._record_writer.pack(record))


def not_modelled(scenario: Scenario) -> list[str]:
    """The scenario's fjr_controller settings that make the node answer otherwise than the offline loop.

    The loop steps the law at every state: it has no lifecycle, arming or warm start. A scenario
    that sets any of them away from its default needs the runs over DDS. The saturation watchdog
    it runs as the node does (:func:`write_offline_bag`).
    """
    _, settings = controller_settings(scenario.controller_params)
    found = []
    if not settings.autostart:
        found.append("autostart false")
    if not settings.start_enabled:
        found.append("start_enabled false")
    if settings.estimates_file:
        found.append("estimates_file (a warm start)")
    return found


@dataclass(frozen=True)
class OfflineRun:
    """One offline run written into ``bag``."""

    mode: str
    bag: Path
    states: int  # joint_states messages in the bag (a state lost on the wire has none)
    wall_time: float  # s
    cpu_time: float  # s of this process's CPU


def write_offline_bag(
    scenario: Scenario, *, control_mode: str, duration: float, bag: Path, storage: str = "sqlite3"
) -> OfflineRun:
    """The scenario's lockstep run of ``control_mode`` over ``duration`` s, by the offline loop, into ``bag``.

    The rig starts as the lockstep sim starts it (``delay_periods`` of rest at zero effort first), the
    controller as ``fjr_controller -p control_mode:=...`` builds it, with the node's saturation
    watchdog (``saturation_disarm``, ``saturation_window``).
    """
    started, cpu = time.monotonic(), time.process_time()
    rig = SimulatedRig(scenario.rig)
    preroll(rig)
    controller = replace(scenario.controller, control_mode=control_mode)
    _, settings = controller_settings(scenario.controller_params)
    saturation = SaturationWatch(limit=settings.saturation_disarm, window=settings.saturation_window)
    joints = joint_map(scenario.sim_params)
    names = {"link_joint_name": joints.link_joint, "motor_joint_name": joints.motor_joint}
    with BagWriter(bag, storage=storage, custom_data=names) as writer:
        messages = BagMessages(writer, scenario, control_mode=control_mode, saturation=saturation)
        try:
            run_closed_loop(
                controller,
                scenario.rig,
                duration=duration,
                rig=rig,
                messages=messages,
                stamp_time=True,
                saturation=saturation,
                raise_on_divergence=True,
            )
        except DivergenceError as exc:  # the sim node stops with status 1 there too
            raise DemoError(f"the {control_mode} run {exc} in the offline loop") from exc
    return OfflineRun(control_mode, bag, messages.states, time.monotonic() - started, time.process_time() - cpu)
