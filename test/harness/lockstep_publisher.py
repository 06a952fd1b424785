"""A stand-in for the controller and the sim in tests: publishes a known lockstep-like run.

    python lockstep_publisher.py N [--forever] [--subscribers S]

Waits until every topic has a subscriber (S of them, default 1), then publishes N steps, each one
joint_states, joint_commands, fjr_controller/state and fjr_plant_sim/ground_truth
(reliable, keep-all), waits until every message is acknowledged and prints
``published N``. With --forever it goes on publishing at about 1 kHz until
stopped, printing ``published K`` every 500 steps (for the SIGKILL test).
The values are the functions of run_values(k), so tests can recompute them.
"""

import math
import sys
from pathlib import Path

if not __package__:  # run as a script: the harness package's parent on the path, as pytest has it
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from fjr_control.ros.wire import topic_class
from fjr_control.wire import (
    CONTROLLER_STATE_LAYOUT,
    GROUND_TRUTH_LAYOUT,
    LINK_JOINT,
    MOTOR_JOINT,
    NS_PER_S,
    RUN_TOPICS,
    ns_stamp,
    seconds_ns,
)
from harness.messages import record_msg

DT = 1e-3
T0_NS = 1_700_000_000 * NS_PER_S  # stamp of step 0


def run_values(k):
    """The run at step k: stamp (ns), state, command and estimates."""
    t = k * DT
    yd = 0.5 * math.sin(2.0 * t)
    e = 0.2 * math.exp(-8.0 * t) * math.cos(15.0 * t) + 1e-3 * math.sin(40.0 * t)
    y = yd + e
    u = 3.0 * math.sin(3.0 * t) + 5.0 * math.exp(-20.0 * t)
    f = -40.0 * math.sin(y)
    m = 2500.0
    return {
        "stamp_ns": T0_NS + seconds_ns(t),
        "t": t,
        "yd": yd,
        "y": y,
        "e": e,
        "x2": math.cos(t),
        "x3": y + 0.01,
        "x4": 0.3 * math.cos(t),
        "u": u,
        "f": f,
        "m": m,
        "f_hat": f + 10.0 * math.exp(-5.0 * t),
        "m_hat": m * (1.0 + 0.2 * math.exp(-3.0 * t)),
    }


def publish_step(pubs, k):
    v = run_values(k)
    sec, nsec = ns_stamp(v["stamp_ns"])
    js = JointState(
        name=[LINK_JOINT, MOTOR_JOINT],
        position=[v["y"], v["x3"]],
        velocity=[v["x2"], v["x4"]],
        effort=[0.0, v["u"]],
    )
    js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
    cmd = JointState(name=[MOTOR_JOINT], effort=[v["u"]])
    cmd.header.stamp = js.header.stamp
    stamp = {"stamp_sec": float(sec), "stamp_nanosec": float(nsec)}
    state = dict(v, **stamp, dt=DT)
    truth = dict(stamp, t=v["t"], f=v["f"], m=v["m"], x1=v["y"], x2=v["x2"], x3=v["x3"], x4=v["x4"], u_applied=v["u"])
    # In the order of RUN_TOPICS: joint_states, joint_commands, controller state, ground truth.
    pubs[0].publish(js)
    pubs[1].publish(cmd)
    pubs[2].publish(record_msg(CONTROLLER_STATE_LAYOUT, state))
    pubs[3].publish(record_msg(GROUND_TRUTH_LAYOUT, truth))


def main():
    count = int(sys.argv[1])
    forever = "--forever" in sys.argv
    subscribers = int(sys.argv[sys.argv.index("--subscribers") + 1]) if "--subscribers" in sys.argv else 1
    rclpy.init()
    node = rclpy.create_node("lockstep_publisher")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(topic_class(name), name, qos) for name in RUN_TOPICS]
    try:
        while not all(p.get_subscription_count() >= subscribers for p in pubs):
            rclpy.spin_once(node, timeout_sec=0.05)
        k = 0
        while k < count or forever:
            publish_step(pubs, k)
            k += 1
            if forever:
                rclpy.spin_once(node, timeout_sec=1e-3)  # about 1 kHz
                if k % 500 == 0:
                    print(f"published {k}", flush=True)
        for p in pubs:
            if not p.wait_for_all_acked(rclpy.duration.Duration(seconds=30)):
                print("not acknowledged", flush=True)
                return
        print(f"published {count}", flush=True)
        while True:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
