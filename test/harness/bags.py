"""Bags written with rosbags alone (as ros2 bag record would), metrics recomputed from the raw
messages independently of the package, and the fjr command line run as a user runs it."""

from __future__ import annotations

import contextlib
import functools
import io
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


@functools.cache
def _store():
    """The Jazzy typestore (rosbags imported on first use only)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def bag_joint_state(stamp, *, names, position=(), velocity=(), effort=()):
    """A rosbags JointState stamped ``stamp`` (ns)."""
    T = _store().types
    sec, nsec = divmod(stamp, 10**9)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="")
    return T["sensor_msgs/msg/JointState"](
        header=header,
        name=list(names),
        position=np.array(position, dtype=float),
        velocity=np.array(velocity, dtype=float),
        effort=np.array(effort, dtype=float),
    )


def bag_record(layout, values):
    """A rosbags Float64MultiArray record of ``layout`` (fields not in ``values`` are 0)."""
    T = _store().types
    n = len(layout.fields)
    dims = [T["std_msgs/msg/MultiArrayDimension"](label=layout.label, size=n, stride=n)]
    data = np.array(layout.pack({name: values.get(name, 0.0) for name in layout.fields}))
    return T["std_msgs/msg/Float64MultiArray"](
        layout=T["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0), data=data
    )


def write_bag(path, messages, *, storage="sqlite3"):
    """A bag like ``ros2 bag record`` makes: ``messages`` (topic, receive time ns, rosbags message)
    written in their order, one connection per topic, of the message's type."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store()
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, received, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=store)
            writer.write(conns[topic], received, store.serialize_cdr(msg, msg.__msgtype__))
    return path


def run_bag(path, *, storage="sqlite3", topics=ALL, steps=STEPS, mixed=False, state_overrides=None, joints=None):
    """The run of ``run_values`` as a recorded bag; receive times 50 us after the stamps.

    ``mixed``: every third state record in an older layout (without u_raw), steps in reverse order
    (received in reverse stamp order). ``state_overrides(k)``: fields of step k's controller state
    to set instead of run_values(k)'s. ``joints``: (link, motor) names, published after a third
    joint ``elbow`` in reverse order (a URDF's).
    """

    def messages():
        for k in reversed(range(steps)) if mixed else range(steps):
            v = run_values(k)
            sec, nsec = divmod(v["stamp_ns"], 10**9)
            stamp = {"stamp_sec": sec, "stamp_nanosec": nsec}
            state_layout = OLD_STATE_LAYOUT if mixed and k % 3 == 0 else CONTROLLER_STATE_LAYOUT
            msgs = {
                "/joint_states": bag_joint_state(
                    v["stamp_ns"],
                    names=["link_joint", "motor_joint"],
                    position=[v["y"], v["x3"]],
                    velocity=[v["x2"], v["x4"]],
                    effort=[0.0, v["u"]],
                )
                if joints is None
                else bag_joint_state(
                    v["stamp_ns"],
                    names=["elbow", joints[1], joints[0]],
                    position=[9.0, v["x3"], v["y"]],
                    velocity=[9.0, v["x4"], v["x2"]],
                    effort=[9.0, v["u"], 0.0],
                ),
                "/joint_commands": bag_joint_state(
                    v["stamp_ns"], names=[joints[1] if joints else "motor_joint"], effort=[v["u"]]
                ),
                "/fjr_controller/state": bag_record(
                    state_layout, v | stamp | (state_overrides(k) if state_overrides else {})
                ),
                "/fjr_plant_sim/ground_truth": bag_record(GROUND_TRUTH_LAYOUT, v | stamp | {"x1": v["y"]}),
            }
            msgs["/other/joint_chatter"] = msgs["/joint_states"]  # a topic the analysis does not know
            received = T0_NS + (steps - k) * 10**6 if mixed else v["stamp_ns"] + 50_000
            for topic in topics:
                yield topic, received, msgs[topic]

    return write_bag(path, messages(), storage=storage)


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


def fjr(*args, check=True, process=False):
    """``fjr *args``: in this process (the CLI's ``main``, output captured), or as a user runs it
    (``process``: a new interpreter on the installed package). Both give returncode, stdout, stderr.

    In-process saves an interpreter start and the imports per call; one test per command keeps
    the separate process.
    """
    argv = [str(a) for a in args]
    if process:
        command = [sys.executable, "-m", "fjr_control.cli", *argv]
        # From / so the installed package runs, as the fjr executable would, not this checkout.
        out = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd="/", check=False)
    else:
        from fjr_control.cli import main

        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = main(argv)
        out = subprocess.CompletedProcess(argv, code, stdout.getvalue(), stderr.getvalue())
    if check:
        assert out.returncode == 0, out.stderr
    return out


def assert_metrics_match(got, expected):
    for key, value in expected.items():
        if value is None:
            assert got[key] is None, key
        else:
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
