"""One lockstep run of a rig scenario over DDS: controller and sim as separate processes, the probe
recording every command, controller record and truth as raw CDR bytes (cheap while it lasts)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fjr_control.wire import CONTROLLER_STATE, GROUND_TRUTH, JOINT_COMMANDS
from harness.launch import Launcher
from harness.probe import Probe, late_joiner_qos


@dataclass
class RigRun:
    commands: list[Any]  # raw joint_commands
    internals: list[Any]  # raw fjr_controller/state records
    truth: list[Any]  # raw ground truth records


def run_rig_lockstep(launcher: Launcher, ros_context: Any, scenario: Path, *, steps: int, timeout: float) -> RigRun:
    """Run ``scenario`` in lockstep to its end; wait for its ``steps`` records (within ``timeout`` s)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    # Late joiners: a probe starved of CPU catches up from the writers' history, and the sim need not
    # wait for it (start_subscribers 1: the controller). It does not read joint_states.
    late_joiner = late_joiner_qos()
    probe = Probe(ros_context)
    try:
        commands = probe.record(JOINT_COMMANDS, JointState, qos=late_joiner, raw=True)
        internals = probe.record(CONTROLLER_STATE, Float64MultiArray, qos=late_joiner, raw=True)
        truth = probe.record(GROUND_TRUTH, Float64MultiArray, qos=late_joiner, raw=True)
        launcher.start("fjr_controller", "--ros-args", "--params-file", str(scenario))
        probe.spin_until(
            lambda: all(sub.get_publisher_count() for sub in probe.subscriptions[0:2]),
            timeout=30.0,
            what="the controller's publishers",
        )
        sim = launcher.start(
            "fjr_plant_sim", "--ros-args", "--params-file", str(scenario), "-p", "start_subscribers:=1"
        )
        probe.drain_until(lambda: not sim.running(), timeout=timeout, what="the rig run")
        assert sim.wait(5.0) == 0, sim.output
        probe.drain_until(
            lambda: len(internals) >= steps and len(truth) >= steps,
            timeout=30.0,
            what=f"the last records (got {len(internals)} controller records, {len(truth)} truths)",
        )
    finally:
        probe.close()
    return RigRun(commands, internals, truth)
