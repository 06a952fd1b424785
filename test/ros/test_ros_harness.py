"""The ROS test harness itself: private domains isolate, processes are cleaned up."""

import signal
import sys
import textwrap

import pytest
from harness.launch import private_domain, wait_for

TALKER = textwrap.dedent(
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node("talker")
    pub = node.create_publisher(JointState, "joint_states", 10)
    def tick():
        msg = JointState(name=["link_joint"], position=[1.25])
        pub.publish(msg)
    node.create_timer(0.02, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    """
)


def start_talker(launcher, tmp_path, domain=None):
    script = tmp_path / "talker.py"
    script.write_text(TALKER)
    env = {} if domain is None else {"ROS_DOMAIN_ID": str(domain)}
    return launcher.start_command("talker", [sys.executable, str(script)], **env)


def receive(context, seconds):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    got = []
    node = rclpy.create_node("listener", context=context)
    node.create_subscription(JointState, "joint_states", lambda m: got.append(m.position[0]), 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        wait_for(lambda: executor.spin_once(timeout_sec=0.05) or got, timeout=seconds, what="a JointState")
    finally:
        executor.shutdown()
        node.destroy_node()
    return got


def test_messages_arrive_within_the_private_domain(ros_context, launcher, tmp_path):
    talker = start_talker(launcher, tmp_path)
    assert receive(ros_context, 20.0)[0] == 1.25
    assert talker.stop(signal.SIGINT) == 0  # the Jazzy main() exits cleanly on SIGINT
    assert not talker.running()


def test_another_domain_hears_nothing(ros_context, ros_domain, launcher, tmp_path):
    with private_domain() as other:
        assert other != ros_domain
        talker = start_talker(launcher, tmp_path, domain=other)
        wait_for(lambda: "talker" in talker.output or talker.running(), timeout=5.0, what="the talker to start")
        with pytest.raises(TimeoutError):
            receive(ros_context, 3.0)
        assert talker.running()
