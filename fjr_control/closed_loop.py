"""Offline closed loop (no ROS): the controller against the simulated rig.

The same sampled-data loop the two nodes run in lockstep: at t_k the rig is
measured, the controller computes u_k, the rig holds u_k over [t_k, t_k+1].
The measurement carries the stamp of its sampling (``measurement_time``,
earlier than t_k by the rig's delay); the series ``t``, ``yd`` and ``e`` are
at rig time, so ``e`` is the true tracking error. A state the rig loses on
the wire (``state_loss``, fjr_plant_sim/sequencing.lost_state) is not given
to the controller: the rig holds the last command over the next interval,
and the row repeats the controller's last output.

``messages``: what the two nodes would publish at each step, handed to a
:class:`StepMessages` (fjr_control/demo/offline.py writes them into a bag as
fjr_recorder would); the series are the same with it or without.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import ControlOutput, FlexibleJointController
from fjr_control.core.errors import DivergenceError
from fjr_control.core.handler import SaturationWatch
from fjr_control.core.stamps import StampPolicy
from fjr_control.core.validation import positive
from fjr_plant_sim.rig import RigConfig, SimulatedRig
from fjr_plant_sim.sequencing import lost_state

SERIES = ("t", "yd", "y", "e", "s", "f_hat", "m_hat", "f", "m", "u", "u_raw", "x1", "x2", "x3", "x4")


class StepMessages(Protocol):
    """Where the offline loop hands what the sim and the controller publish at one step."""

    def step(
        self, rig: SimulatedRig, x_meas: NDArray[np.float64], out: ControlOutput | None, *, f: float, m: float
    ) -> None:
        """The rig's state at one step, as measured (``x_meas``) and true (``rig``; ``f``, ``m``: its true f and m).

        ``out``: the controller's answer to it, or None when the state was lost on the wire (the
        sim then publishes only its ground truth).
        """


@dataclass(frozen=True)
class RunResult:
    """Time series of one run, each an array of the same length."""

    series: dict[str, NDArray[np.float64]]
    diverged: bool

    def window(self, name: str, t0: float, t1: float) -> NDArray[np.float64]:
        t = self.series["t"]
        return self.series[name][(t >= t0) & (t <= t1)]

    def rms(self, name: str, t0: float, t1: float) -> float:
        values = self.window(name, t0, t1)
        return float(np.sqrt(np.mean(values**2))) if values.size else math.nan


def _command(
    controller: FlexibleJointController,
    rig: SimulatedRig,
    x_meas: NDArray[np.float64],
    *,
    first: bool,
    saturation: SaturationWatch | None,
    stamps: StampPolicy | None,
) -> ControlOutput:
    """The controller's answer to the measured state; zero effort once the saturation watchdog trips."""
    # Stamped with its sampling time, as a rig would: with a delay the
    # controller's t lags the rig's, and the true error is taken at rig time.
    t = rig.measurement_time
    if stamps is not None:  # the node's t: whole ns since the first stamp (core/stamps.py)
        decision = stamps.decide(rig.measurement_time_ns, jump=0.0)
        stamps.commit(decision)
        t = decision.t
    out = controller.step(x_meas, t, u_applied=None if first else rig.applied_effort)
    tripped = saturation is not None and (saturation.tripped or saturation.stepped(t, out.saturated))
    return out._replace(u=0.0) if tripped else out  # disarmed: zero effort from the step that trips on


def _row(
    controller: FlexibleJointController, rig: SimulatedRig, out: ControlOutput, *, fresh: bool
) -> dict[str, float]:
    """One sample of the series at rig time; ``fresh``: ``out`` answers this step's state."""
    f_true, m_true = rig.true_f_m()
    yd_now = out.yd[0] if fresh and rig.measurement_time == rig.time else controller.reference_at(rig.time)
    x1, x2, x3, x4 = rig.x
    return {
        "t": rig.time,
        "yd": yd_now,
        "y": x1,
        "e": x1 - yd_now,
        "s": out.s,
        "f_hat": out.f_hat,
        "m_hat": out.m_hat,
        "f": f_true,
        "m": m_true,
        "u": out.u,
        "u_raw": out.u_raw,
        "x1": x1,
        "x2": x2,
        "x3": x3,
        "x4": x4,
    }


def _advance_diverged(rig: SimulatedRig, u: float, *, raise_on_divergence: bool) -> bool:
    """Advance the rig one period under ``u``; True (or DivergenceError) once its state diverges."""
    why = rig.advance_checked(u)
    if why is not None and raise_on_divergence:
        raise DivergenceError(f"diverged at t = {rig.time:.6g} s: {why}")
    return why is not None


def run_closed_loop(
    controller_config: ControllerConfig,
    rig_config: RigConfig,
    *,
    duration: float,
    on_step: Callable[[int, int], None] | None = None,
    raise_on_divergence: bool = False,
    controller: FlexibleJointController | None = None,
    rig: SimulatedRig | None = None,
    saturation: SaturationWatch | None = None,
    messages: StepMessages | None = None,
    stamp_time: bool = False,
) -> RunResult:
    """Run ``duration`` s; stop early (``diverged``) if the state leaves the finite numbers.

    ``controller``: run this one (e.g. warm-started, core/warmstart.py) instead of a fresh one built
    from ``controller_config``; it is restarted by its first step only if it was never started.
    ``rig``: run on this one instead of a fresh one built from ``rig_config`` (e.g. started as the
    lockstep sim starts it, after fjr_plant_sim/sequencing.preroll).
    ``saturation``: the node's saturation watchdog (core/handler.py, ``saturation_disarm``): once it
    trips the rig gets zero effort, as from the node, and ``u`` is recorded as zero.
    ``messages``: given each step's measured state and answer (:class:`StepMessages`).
    ``stamp_time``: the controller's t from the states' stamps as fjr_controller takes it (whole ns
    since the first stamp, core/stamps.py) instead of the rig's time in s. The two differ by float
    round-off only (0.2577 against 0.25770000000000004 s), which over the paper's first 0.3 s the
    adaptation carries to a few 1e-8 relative in f_hat and s (more in fields near zero). The demo's
    runs use it: its bags then equal the nodes' bit for bit on this machine.
    """
    duration = positive("duration", duration)
    steps = round(duration / rig_config.period)
    if rig is None:
        rig = SimulatedRig(rig_config)
    if controller is None:
        controller = FlexibleJointController(controller_config)
    data = {name: np.full(steps + 1, np.nan) for name in SERIES}
    diverged = False
    stamps = StampPolicy() if stamp_time else None
    last_step = rig.step_index + steps
    for k in range(steps + 1):
        x_meas = rig.measure()
        lost = k > 0 and lost_state(rig, last_step=last_step)
        if not lost:  # a lost state gets no new command: the rig holds the last one
            out = _command(controller, rig, x_meas, first=k == 0, saturation=saturation, stamps=stamps)
        row = _row(controller, rig, out, fresh=not lost)
        for name, value in row.items():
            data[name][k] = value
        if messages is not None:
            messages.step(rig, x_meas, None if lost else out, f=row["f"], m=row["m"])
        if on_step is not None:
            on_step(k, steps)
        if k == steps:
            break
        diverged = _advance_diverged(rig, out.u, raise_on_divergence=raise_on_divergence)
        if diverged:
            break
    return RunResult(series=data, diverged=diverged)
