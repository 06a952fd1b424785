r"""The state the law used against the measured one: for a run with the controller's state estimator.

The controller state record carries the measured link angle ``y`` and the
tracking errors of the state the law used, ``e = z1 - yd`` and ``e1 = z2 - yd1``
(eq. (7): z1 = x1, z2 = x2), so the link angle and velocity the law used are

.. math:: \hat x_1 = e + y_d, \qquad \hat x_2 = e_1 + \dot y_d

The measured velocity is the link's entry of ``joint_states`` (the record does
not carry it), the true state that of the ground truth. The motor's estimated
angle and velocity are not recorded, so only the link is shown.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fjr_control.analysis.bagdata import RunData, _match, open_bag
from fjr_control.analysis.metrics import Array
from fjr_control.wire import JOINT_STATES, LINK_JOINT, JointStateReader, stamp_ns

# The law's link angle differs from the measured one by more than rounding: it used an estimate.
_ESTIMATED_ANGLE_TOLERANCE = 1e-9  # rad


@dataclass(frozen=True)
class EstimateSeries:
    """Link angle (rad) and velocity (rad/s) at each control step: measured, used by the law, true (or None)."""

    t: Array
    measured_angle: Array
    estimated_angle: Array
    estimated_velocity: Array
    measured_velocity: Array | None
    true_angle: Array | None
    true_velocity: Array | None


def uses_estimate(run: RunData) -> bool:
    """True when the law's link angle (e + yd) is not the measured one: the state estimator was on."""
    state = run.state
    if state is None or not len(state):
        return False
    e, yd, y = state.get("e"), state.get("yd"), state.get("y")
    if e is None or yd is None or y is None:
        return False
    gap = np.abs(e + yd - y)
    return bool(np.any(gap[np.isfinite(gap)] > _ESTIMATED_ANGLE_TOLERANCE))


def _link_velocity(path: Path) -> tuple[np.ndarray, Array] | None:
    """Stamps (ns) and link velocities of ``joint_states``; None without the topic or velocities."""
    stamps, velocity = array("q"), array("d")
    reader_of = JointStateReader()
    with open_bag(path) as reader:
        connections = [c for c in reader.connections if _match(c.topic) == JOINT_STATES]
        if not connections:
            return None
        for _, _, raw in reader.messages(connections=connections):
            msg = reader_of.read(raw)
            if LINK_JOINT not in msg.name:
                continue
            i = msg.name.index(LINK_JOINT)
            stamps.append(stamp_ns(msg.sec, msg.nanosec))
            velocity.append(msg.velocity[i] if i < len(msg.velocity) else np.nan)
    if not stamps:
        return None
    return np.frombuffer(stamps, dtype=np.int64), np.frombuffer(velocity, dtype=np.float64)


def _at(stamps: np.ndarray, source_stamps: np.ndarray, values: Array) -> Array:
    """``values`` at ``stamps`` (NaN where the source has no sample stamped so)."""
    out = np.full(stamps.shape, np.nan)
    _, i, j = np.intersect1d(stamps, source_stamps, return_indices=True)
    out[i] = values[j]
    return out


def estimate_series(run: RunData) -> EstimateSeries | None:
    """The measured, estimated and true link state of ``run``; None when its law used the measured state."""
    if not uses_estimate(run):
        return None
    state = run.state
    assert state is not None
    columns = state.columns
    stamps = state.stamp_ns
    measured_velocity = true_angle = true_velocity = None
    velocities = _link_velocity(run.path)
    if velocities is not None:
        measured_velocity = _at(stamps, *velocities)
    if run.truth is not None and len(run.truth):
        truth = run.truth
        true_angle = _at(stamps, truth.stamp_ns, truth.columns["x1"]) if "x1" in truth.columns else None
        true_velocity = _at(stamps, truth.stamp_ns, truth.columns["x2"]) if "x2" in truth.columns else None
    return EstimateSeries(
        t=columns["t"],
        measured_angle=columns["y"],
        estimated_angle=columns["e"] + columns["yd"],
        estimated_velocity=columns["e1"] + columns["yd1"],
        measured_velocity=measured_velocity,
        true_angle=true_angle,
        true_velocity=true_velocity,
    )
