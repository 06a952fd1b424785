"""Bags written with rosbags alone (as ros2 bag record would), metrics recomputed from the raw
messages independently of the package, and the fjr command line run as a user runs it."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from fjr_control.wire import Layout
from harness.lockstep_publisher import CONTROLLER_STATE_LAYOUT, GROUND_TRUTH_LAYOUT, T0_NS, run_values

ALL = ("/joint_states", "/joint_commands", "/fjr_controller/state", "/fjr_plant_sim/ground_truth")


STEPS = 1500  # 1.5 s at 1 ms


OLD_STATE_LAYOUT = Layout("fjr_controller_state", tuple(f for f in CONTROLLER_STATE_LAYOUT.fields if f != "u_raw"))


def write_bag(path, *, storage="sqlite3", topics=ALL, steps=STEPS, mixed=False, joints=None):
    """A bag like ``ros2 bag record`` makes of a run: one connection per topic, receive-time stamps.

    ``mixed``: every third state record in an older layout (without u_raw), steps in reverse order.
    ``joints``: (link, motor) names, published after a third joint ``elbow`` in reverse order (a URDF's).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    JS, FA = T["sensor_msgs/msg/JointState"], T["std_msgs/msg/Float64MultiArray"]
    Dim, Lay = T["std_msgs/msg/MultiArrayDimension"], T["std_msgs/msg/MultiArrayLayout"]
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic in topics:
            msgtype = "sensor_msgs/msg/JointState" if "joint" in topic else "std_msgs/msg/Float64MultiArray"
            conns[topic] = writer.add_connection(topic, msgtype, typestore=store)

        def record(layout, values):
            n = len(layout.fields)
            dims = [Dim(label=layout.label, size=n, stride=n)]
            return FA(layout=Lay(dim=dims, data_offset=0), data=np.array(layout.pack(values)))

        for k in reversed(range(steps)) if mixed else range(steps):
            v = run_values(k)
            sec, nsec = divmod(v["stamp_ns"], 10**9)
            header = Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="")
            stamp = {"stamp_sec": sec, "stamp_nanosec": nsec}
            msgs = {
                "/joint_states": JS(
                    header=header,
                    name=["link_joint", "motor_joint"],
                    position=np.array([v["y"], v["x3"]]),
                    velocity=np.array([v["x2"], v["x4"]]),
                    effort=np.array([0.0, v["u"]]),
                )
                if joints is None
                else JS(
                    header=header,
                    name=["elbow", joints[1], joints[0]],
                    position=np.array([9.0, v["x3"], v["y"]]),
                    velocity=np.array([9.0, v["x4"], v["x2"]]),
                    effort=np.array([9.0, v["u"], 0.0]),
                ),
                "/joint_commands": JS(
                    header=header,
                    name=[joints[1] if joints else "motor_joint"],
                    position=np.array([]),
                    velocity=np.array([]),
                    effort=np.array([v["u"]]),
                ),
                "/fjr_controller/state": record(
                    state_layout := OLD_STATE_LAYOUT if mixed and k % 3 == 0 else CONTROLLER_STATE_LAYOUT,
                    {n: v.get(n, 0.0) for n in state_layout.fields} | stamp,
                ),
                "/fjr_plant_sim/ground_truth": record(
                    GROUND_TRUTH_LAYOUT,
                    {n: v.get(n, 0.0) for n in GROUND_TRUTH_LAYOUT.fields} | stamp | {"x1": v["y"]},
                ),
            }
            msgs["/other/joint_chatter"] = msgs["/joint_states"]  # a topic the analysis does not know
            # Receive time 50 us after the stamp; in mixed mode received in reverse stamp order.
            received = T0_NS + (steps - k) * 10**6 if mixed else v["stamp_ns"] + 50_000
            for topic in topics:
                writer.write(conns[topic], received, store.serialize_cdr(msgs[topic], conns[topic].msgtype))
    return path


def independent_metrics(path, window=None, band=1e-2):
    """The metrics recomputed from the raw messages with plain Python, not with fjr_control.analysis."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    state, truth, commands = {}, {}, {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic.endswith("joint_commands"):
                commands[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = float(msg.effort[0])
            elif conn.topic.endswith("state") or conn.topic.endswith("ground_truth"):
                fields = dict(zip(msg.layout.dim[0].label.split(":")[1].split(","), msg.data, strict=True))
                key = int(fields["stamp_sec"]) * 10**9 + int(fields["stamp_nanosec"])
                (state if conn.topic.endswith("state") else truth)[key] = fields
    t0_ns = min(state) - round(state[min(state)]["t"] * 1e9) if state else None

    def inside(t):
        return window is None or window[0] <= t <= window[1]

    out = {}
    if state:
        rows = sorted((s["t"], s["y"] - s["yd"]) for s in state.values() if inside(s["t"]))
        errors = [e for _, e in rows]
        out["rms_error"] = math.sqrt(sum(e * e for e in errors) / len(errors))
        out["max_abs_error"] = max(abs(e) for e in errors)
        last_out = max((i for i, (_, e) in enumerate(rows) if abs(e) > band), default=-1)
        out["settling_time"] = rows[last_out + 1][0] if last_out + 1 < len(rows) else None
    if commands and t0_ns is not None:
        efforts = [u for stamp, u in commands.items() if inside((stamp - t0_ns) * 1e-9)]
        out["peak_effort"] = max(abs(u) for u in efforts)
        out["rms_effort"] = math.sqrt(sum(u * u for u in efforts) / len(efforts))
    if state and truth:
        common = [k for k in state if k in truth and inside((k - t0_ns) * 1e-9)]
        for name, true in (("f", "f"), ("m", "m")):
            d = [state[k][f"{name}_hat"] - truth[k][true] for k in common]
            out[f"{name}_error_rms"] = math.sqrt(sum(x * x for x in d) / len(d))
            out[f"{name}_error_max"] = max(abs(x) for x in d)
    return out


def fjr(*args, check=True):
    command = [sys.executable, "-m", "fjr_control.cli", *map(str, args)]
    # From / so the installed package runs, as the fjr executable would, not this checkout.
    out = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd="/", check=False)
    if check:
        assert out.returncode == 0, out.stderr
    return out


def assert_metrics_match(got, expected):
    for key, value in expected.items():
        if value is None:
            assert got[key] is None, key
        else:
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
