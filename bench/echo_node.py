"""The realtime benchmark's baseline: a bare raw echo in place of fjr_controller.

Takes ``joint_states`` as raw CDR and answers each with a ``joint_commands`` of zero effort and the
state's stamp, on the controller's topics and QoS, under rclpy's EventsExecutor, with our own codec:
everything the controller does to a state but the control law and its checks. Applies the
``sched_priority`` and ``cpu_affinity`` ROS parameters as the nodes do (fjr_control/ros/process.py),
so a run with ``--node-args "-p sched_priority:=50"`` compares like with like, and freezes its
start-up objects out of the garbage collector's reach before it serves, as the nodes' runtime does
(``process.freeze_heap``).

    .venv/bin/python bench/echo_node.py --ros-args --params-file config/realtime_1khz.yaml
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fjr_control import wire
from fjr_control.parameters import ProcessSettings
from fjr_control.ros import process
from fjr_control.ros.wire import qos_profile


def main() -> None:
    rclpy.init(args=sys.argv)
    # Named as the controller, so the scenario file's fjr_controller section (state_queue_depth,
    # sched_priority) applies to it.
    node = Node("fjr_controller", automatically_declare_parameters_from_overrides=True)

    def value(name: str, default: object) -> object:
        return node.get_parameter(name).value if node.has_parameter(name) else default

    settings = ProcessSettings(
        cpu_affinity=str(value("cpu_affinity", "")), sched_priority=int(str(value("sched_priority", 0)))
    )
    refused = process.apply(settings)
    node.get_logger().info(f"echo: {process.describe(settings, refused)}")
    reader = wire.JointStateReader()
    writer = wire.JointStateWriter([wire.MOTOR_JOINT], position=0, velocity=0, effort=1)
    publisher = node.create_publisher(JointState, wire.JOINT_COMMANDS, qos_profile(wire.PUBLISH_QOS))

    def answer(raw: bytes) -> None:
        state = reader.read(raw)
        publisher.publish(writer.pack(state.sec, state.nanosec, (0.0,)))

    depth = int(str(value("state_queue_depth", 1)))
    node.create_subscription(JointState, wire.JOINT_STATES, answer, qos_profile(wire.state_qos(depth)), raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    process.freeze_heap()
    try:
        while rclpy.ok():  # EventsExecutor.spin() does not return on SIGTERM
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
