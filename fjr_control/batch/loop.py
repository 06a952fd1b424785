"""The batched closed loop: N (controller, rig) configurations advance together as arrays.

Each member is the offline loop of fjr_control/closed_loop.py: at t_k its rig
is measured, its controller computes u_k, the rig holds u_k over the period.
The controller side is ``FlexibleJointController.step`` for ``control_mode:
asmc`` on a batch axis, and its law is the node's own: ``law_kernel`` of
core/law.py and ``bias_kernel`` of core/bias.py, called on (N,) and (N, n)
arrays; the checks of a step (the plausibility envelope and the estimate
bounds of core/safety.py) are applied per member.

One batch shares what fixes the loop's shape (``group_key``): the basis, the
surface, the reference, the nominal model, the control period, the delay,
the velocity source. ``run_members`` groups any list of members by it (so
different basis counts run as separate batches) and runs members that are
not an ``asmc`` law (``pi``, ``excitation``) one at a time through
``run_closed_loop`` itself. With ``state_estimator: kalman`` the members'
estimates are stepped by the estimator's own ``estimate_kernel`` of
core/estimator.py on (4, N) arrays; its covariance, which depends on the
stamps only, is one ``StateEstimator``'s for the batch (the estimator's
settings are in ``group_key``).

A member that would stop the single loop stops here alone: its rig leaves
the finite numbers or |x| > 1e6 (diverged, core/safety.py), or its controller refuses a
state (outside the envelope) or would leave its estimates past their bounds
(the single loop raises; here the member is marked ``failure`` and counts as
diverged). Its figures over the window are then infinite, as ``fjr sweep``
has them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fjr_control.analysis.metrics import command_chatter, tracking_metrics
from fjr_control.batch.rig import BatchRig, plant_max_step, timing_key
from fjr_control.closed_loop import run_closed_loop
from fjr_control.core.basis import FourierBasis, constant_weights, make_basis
from fjr_control.core.bias import bias_kernel, fourier_derivatives
from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import config_input_gain_bounds, safety_limits
from fjr_control.core.coordinates import coordinates_of, drift_of
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.estimator import StateEstimator, estimate_kernel
from fjr_control.core.law import LawGains, frozen_by_saturation, law_kernel
from fjr_control.core.reference import SineReference, smooth_start_blend
from fjr_control.core.safety import all_within, estimate_measures, inside_envelope, stacked, state_diverged
from fjr_control.core.surface import integral_term
from fjr_control.core.validation import positive
from fjr_plant_sim.rig import RigConfig
from fjr_plant_sim.sequencing import lost_state

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Member:
    """One configuration of a batch: the controller and the rig it runs against."""

    controller: ControllerConfig
    rig: RigConfig


@dataclass(frozen=True)
class MemberResult:
    """The figures of one member over the window (the sweep's, plus the command's chatter)."""

    rms_error: float  # rad, inf if the window holds a non-finite sample
    max_abs_error: float  # rad
    peak_effort: float  # N m, |u| over the whole run
    u_total_variation_rate: float  # N m/s over the window (analysis/metrics.command_chatter)
    clipped_share: float  # share of the window's steps whose command was clipped (law or motor)
    diverged: bool  # the state left the finite numbers or |x| > 1e6, or the controller refused it
    failure: str = ""  # why the controller stopped the member ("" if it did not)
    series: dict[str, Array] | None = field(default=None, compare=False)


def batchable(member: Member) -> bool:
    """Whether the batched controller runs this member (else the single loop does)."""
    return member.controller.control_mode == "asmc"


def group_key(member: Member) -> tuple[Any, ...]:
    """What one batch shares: the loop's shape (everything else may differ per member)."""
    c, r = member.controller, member.rig
    return (
        c.basis_type,
        c.basis_count,
        c.basis_period,
        c.surface,
        c.model_feedforward,
        c.nominal,
        c.friction,
        c.reference_offset,
        c.reference_amplitude,
        c.reference_frequency,
        c.reference_ramp_time,
        c.state_estimator,
        c.estimator,  # one Kalman covariance for the batch: the same model, noise settings and stamps
        r.period,
        r.max_step,
        plant_max_step(r),  # Coulomb friction may shorten a member's sub-step
        timing_key(r),  # the clock and wire: one batch shares one time
        r.delay_periods,
        r.velocity_source,
        r.initial_state,
    )


class _Window:
    """Running figures of the error and the command over [t0, t1] (both ends in), per member."""

    def __init__(self, n: int, t0: float, t1: float) -> None:
        self.t0, self.t1 = t0, t1
        self.sum_e2 = np.zeros(n)
        self.max_e = np.zeros(n)
        self.count = 0
        self.tv = np.zeros(n)
        self.clipped = np.zeros(n)
        self.first_t = math.nan
        self.last_t = math.nan
        self.last_u: Array | None = None
        self.peak_u = np.zeros(n)

    def add(self, t: float, e: Array, u: Array, clipped: NDArray[np.bool_], live: Array) -> None:
        self.peak_u = np.where(live, np.maximum(self.peak_u, np.abs(u)), self.peak_u)
        if not self.t0 <= t <= self.t1:
            return
        if self.count == 0:
            self.first_t = t
        self.last_t = t
        self.count += 1
        self.sum_e2 += e * e
        self.max_e = np.maximum(self.max_e, np.abs(e))
        self.clipped += clipped
        if self.last_u is not None:
            self.tv += np.abs(u - self.last_u)
        self.last_u = u


class _BatchController:
    """N controllers of one group: ``FlexibleJointController.step`` (asmc) on (N,) / (N, n) arrays."""

    def __init__(self, configs: list[ControllerConfig]) -> None:
        c0 = configs[0]
        self.n = len(configs)
        self.nominal = c0.nominal
        self.friction = c0.friction if c0.friction.any else None
        self.basis = make_basis(c0.basis_type, count=c0.basis_count, period=c0.basis_period)
        self.fourier = isinstance(self.basis, FourierBasis)
        bounds = [config_input_gain_bounds(c) for c in configs]
        m_nominal = np.array([b[0] for b in bounds])
        self.gains = LawGains.stacked(configs, m_floor=[b[1] for b in bounds], m_ceiling=[b[2] for b in bounds])
        self.feedforward = c0.model_feedforward
        self.base = SineReference(
            offset=c0.reference_offset, amplitude=c0.reference_amplitude, frequency=c0.reference_frequency
        )
        self.ramp_time = c0.reference_ramp_time
        count = self.basis.count
        self.w_f = np.zeros((self.n, count))
        self.w_m = constant_weights(self.basis, m_nominal)
        self.w_f0, self.w_m0 = self.w_f.copy(), self.w_m.copy()
        self.integral_e = np.zeros(self.n)
        self.last_u = np.zeros(self.n)
        self.last_saturated = np.zeros(self.n, dtype=bool)
        self.bias_gain = np.array([c.accel_bias_gain for c in configs])
        self.observer_gain = np.array([c.accel_bias_observer_gain for c in configs])
        self.w_3 = np.zeros((self.n, count))
        self.xi = np.zeros(self.n)
        self.rate = np.zeros(self.n)
        # Each member's envelope and estimate bounds, decided by core/safety.py's own functions.
        limits = [safety_limits(c) for c in configs]
        self.envelope = stacked([lim[0] for lim in limits])
        self.bounds = stacked([lim[1] for lim in limits])
        self.lambdas = np.array([c.lambda_ for c in configs])
        self.start_stamp: float | None = None
        self.start: Array | None = None
        self.last_t = 0.0
        # The state estimator: its covariance depends on the stamps only, so one StateEstimator
        # keeps it for the batch; the estimates are (4, N), stepped by its estimate_kernel.
        self.kalman = (
            StateEstimator(c0.estimator, c0.nominal, friction=c0.friction) if c0.state_estimator != "none" else None
        )
        self.x_hat: Array | None = None
        self.torques = np.zeros((c0.estimator.delay_periods + 1, self.n))

    def estimate(self, x: Array, t: float, dt: float, u_applied: Array | None) -> Array:
        """x_hat of every member (``StateEstimator.propose`` then ``commit``, on a batch axis)."""
        assert self.kalman is not None
        torque = self.last_u if u_applied is None else u_applied
        torques = np.vstack([self.torques[1:], torque[None, :]])
        if self.x_hat is None or dt == 0.0:
            x_hat = np.array(x, dtype=np.float64)
            self.kalman.covariance, self.kalman.steady = self.kalman.start_covariance(dt), False
        else:
            # As the controller: the learnt z3 error (committed w_3) is a known input of the link acceleration.
            correction: Any = self.w_3 @ self.basis.evaluate(t) if self.fourier else 0.0
            coefficients, covariance, steady = self.kalman.filter_gain(dt)
            x_hat = estimate_kernel(
                coefficients,
                x_hat=self.x_hat,
                torque=torques[0],
                gravity_term=self.nominal.gravity_term,
                correction=correction,
                y1=x[0],
                y3=x[2],
                link_coulomb=self.kalman.link_coulomb,
                motor_coulomb=self.kalman.motor_coulomb,
            )
            self.kalman.covariance, self.kalman.steady = covariance, steady
        self.x_hat, self.torques = x_hat, torques
        return x_hat

    def reference(self, t: float) -> Any:
        """[yd .. yd''''] at t, (5, N) (the smooth start is per member: each starts where its angle was)."""
        assert self.start is not None
        r = self.base.derivatives(t)
        if self.ramp_time > 0.0:
            return smooth_start_blend(r, self.start, self.ramp_time, t)
        return r[:, None]

    def implausible(self, x: Array) -> Array:
        """Members whose measured state the envelope of core/safety.py refuses (or is not finite)."""
        result: Array = ~inside_envelope(x[0], x[1], x[2], x[3], **self.envelope)
        return result

    def step(self, x: Array, stamp: float, u_applied: Array | None) -> tuple[Any, ...]:
        """One step of every member; returns (u, saturated, yd (5, N), refused, over_bounds)."""
        refused = self.implausible(x)
        if self.start_stamp is None:
            t, dt = 0.0, 0.0
            self.start_stamp = stamp
            self.start = x[0].copy()
        else:
            t = stamp - self.start_stamp
            dt = t - self.last_t
        yd = self.reference(t)
        if self.kalman is not None:
            x = self.estimate(x, t, dt, u_applied)
        z = coordinates_of(x, self.nominal, self.friction)
        e = z - yd[:4]
        f_offset: Any = drift_of(x, self.nominal, self.friction) if self.feedforward else 0.0
        bias = None
        if self.fourier:
            b, d1, d2 = fourier_derivatives(self.basis, t)  # type: ignore[arg-type]
            first = dt == 0.0 and t == 0.0
            bias = bias_kernel(
                gain=self.bias_gain,
                observer_gain=self.observer_gain,
                w=self.w_3,
                xi=x[1].copy() if first else self.xi,
                rate=self.rate,
                x2=x[1],
                z3=z[2],
                b=b,
                d1=d1,
                d2=d2,
                dt=dt,
                adapt=True,
            )
            e = np.array(e)
            e[2] = e[2] - bias.delta3
            e[3] = e[3] - bias.delta4
            f_offset = f_offset - bias.delta5
        else:
            b = self.basis.evaluate(t)
        u_prev = self.last_u if u_applied is None else u_applied
        g = self.gains
        k = law_kernel(
            g,
            w_f=self.w_f,
            w_m=self.w_m,
            w_f0=self.w_f0,
            w_m0=self.w_m0,
            integral_e=self.integral_e,
            frozen=frozen_by_saturation(g, u_prev, self.last_u, self.last_saturated),
            e=e,
            yd4=yd[4],
            b=b,
            bb=None,  # b^T b only when the projection moves w_m (core/law.py)
            dt=dt,
            f_offset=f_offset,
            u_prev=u_prev,
            adapt=True,
        )
        over = self._past_bounds(k, bias)
        if bias is not None:
            self.w_3, self.xi, self.rate = bias.w, bias.xi, bias.rate
        self.w_f, self.w_m, self.integral_e = k.w_f, k.w_m, k.integral_e
        self.last_u, self.last_saturated = k.u, k.saturated
        self.last_t = t
        return k.u, k.saturated, k.u_raw, yd, refused, over

    def _past_bounds(self, k: Any, bias: Any) -> Array:
        """Members whose step would leave the estimates past their bounds (``EstimateBounds.past``, per member).

        ``k``: the law kernel's step, ``bias``: the z3 observer's (None without a Fourier basis).
        """
        measures = estimate_measures(
            self.bounds,
            w_f=k.w_f,
            w_m=k.w_m,
            integral_term=integral_term(self.lambdas, k.integral_e),
            period=self.basis.period,
            w_3=None if bias is None else bias.w,
            xi=None if bias is None else bias.xi,
        )
        if bias is not None:
            # As the controller: the z3 estimator runs, and has measures, for a member with a gain or a
            # learnt w_3 (the committed one: this step's is not yet).
            on = (self.bias_gain > 0.0) | np.any(self.w_3 != 0.0, axis=1)
            for name in ("w_3", "xi"):
                measures[name] = np.where(on, measures[name], 0.0)
        over: Array = ~all_within(measures)
        return over


def clipped(u: Array, saturated: NDArray[np.bool_], effort_limit: Any) -> NDArray[np.bool_]:
    """The commands clipped by the law (``saturated``) or by the motor (|u| past its ``effort_limit``, N m)."""
    result: NDArray[np.bool_] = saturated | (np.abs(u) > effort_limit)
    return result


def run_batch(
    members: Sequence[Member],
    *,
    duration: float,
    window: float,
    diverge_error: float = 1.0,
    record: bool = False,
) -> list[MemberResult]:
    """Run one group of members (``group_key`` equal) for ``duration`` s; figures over the last ``window`` s.

    ``record``: keep each member's series t, e, u, u_raw (memory: 4 x N x steps floats).
    """
    duration = positive("duration", duration)
    if not 0.0 < window <= duration:
        raise InvalidArgumentError(f"window must be in (0, duration], got {window}")
    keys = {group_key(m) for m in members}
    if len(keys) != 1 or not all(batchable(m) for m in members):
        raise InvalidArgumentError("run_batch takes one group of asmc members; run_members groups them")
    rig = BatchRig([m.rig for m in members])
    controller = _BatchController([m.controller for m in members])
    n = len(members)
    steps = round(duration / rig.period)
    stats = _Window(n, duration - window, duration)
    live = np.ones(n, dtype=bool)
    diverged = np.zeros(n, dtype=bool)
    failure = [""] * n
    series = {name: np.full((steps + 1, n), np.nan) for name in ("t", "e", "u", "u_raw")} if record else {}
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            x_meas = rig.measure()
            stamp = rig.measurement_time
            # A lost state (the batch's shared clock and wire) is not given to the controllers:
            # the rig holds their last commands, as run_closed_loop has it.
            lost = k > 0 and lost_state(rig, last_step=steps)
            if not lost:
                u, saturated, u_raw, yd, refused, over = controller.step(x_meas, stamp, rig.applied if k else None)
                for reason, flags in (("implausible state", refused), ("estimates past their bounds", over)):
                    stopped = live & flags
                    for j in np.flatnonzero(stopped):
                        failure[int(j)] = reason
                    live &= ~stopped
            if not lost and rig.time == stamp:
                yd_now = yd[0]
            else:
                yd_now = controller.reference(rig.time - (controller.start_stamp or 0.0))[0]
            e = rig.x[0] - yd_now
            stats.add(rig.time, np.where(live, e, np.inf), u, clipped(u, saturated, rig.effort_limit) & live, live)
            if record:
                series["t"][k] = rig.time
                series["e"][k] = np.where(live, e, np.nan)
                series["u"][k] = np.where(live, u, np.nan)
                series["u_raw"][k] = np.where(live, u_raw, np.nan)
            if k == steps:
                break
            # A stopped member holds zero torque (its figures are already infinite).
            rig.advance(np.where(live, u, 0.0))
            gone = live & state_diverged(rig.x)
            diverged |= gone
            live &= ~gone
            if not live.any():
                break
    return _results(stats, live, diverged, failure, series, diverge_error=diverge_error)


def _results(
    stats: _Window,
    live: NDArray[np.bool_],
    diverged: NDArray[np.bool_],
    failure: list[str],
    series: dict[str, Array],
    *,
    diverge_error: float,
) -> list[MemberResult]:
    """Each member's figures over the window: infinite for a member stopped before the end."""
    results = []
    for i in range(len(live)):
        stopped = not live[i]
        rms = math.sqrt(stats.sum_e2[i] / stats.count) if stats.count and not stopped else math.inf
        worst = float(stats.max_e[i]) if stats.count and not stopped else math.inf
        span = stats.last_t - stats.first_t
        tv = float(stats.tv[i]) / span if span > 0 else math.nan
        results.append(
            MemberResult(
                rms_error=rms,
                max_abs_error=worst,
                peak_effort=float(stats.peak_u[i]),
                u_total_variation_rate=tv,
                clipped_share=float(stats.clipped[i]) / stats.count if stats.count else math.nan,
                diverged=bool(diverged[i] or stopped or not math.isfinite(worst) or worst > diverge_error),
                failure=failure[i],
                series={name: values[:, i] for name, values in series.items()} if series else None,
            )
        )
    return results


def run_single(member: Member, *, duration: float, window: float, diverge_error: float = 1.0) -> MemberResult:
    """One member through ``run_closed_loop`` itself: the same figures as ``run_batch``."""
    result = run_closed_loop(member.controller, member.rig, duration=duration)
    s = result.series
    m = tracking_metrics(
        s["t"], s["e"], s["t"], s["u"], window=(duration - window, duration), effort_window=False, non_finite="inf"
    )
    keep = (s["t"] >= duration - window) & (s["t"] <= duration)
    limited = clipped(s["u"], s["u"] != s["u_raw"], member.rig.effort_limit)
    chatter = command_chatter(s["t"][keep], s["u"][keep], limited[keep].astype(np.float64))
    worst = m["max_abs_error"]
    return MemberResult(
        rms_error=m["rms_error"],
        max_abs_error=worst,
        peak_effort=m["peak_effort"],
        u_total_variation_rate=chatter["u_total_variation_rate"] or math.nan,
        clipped_share=chatter["clipped_share"] if chatter["clipped_share"] is not None else math.nan,
        diverged=result.diverged or not math.isfinite(worst) or worst > diverge_error,
    )


def run_members(
    members: Sequence[Member], *, duration: float, window: float, diverge_error: float = 1.0
) -> list[MemberResult]:
    """Every member, results in the order given: batched by ``group_key``, the rest one at a time."""
    results: list[MemberResult | None] = [None] * len(members)
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, member in enumerate(members):
        if batchable(member):
            groups.setdefault(group_key(member), []).append(i)
        else:
            results[i] = run_single(member, duration=duration, window=window, diverge_error=diverge_error)
    for indices in groups.values():
        batch = run_batch([members[i] for i in indices], duration=duration, window=window, diverge_error=diverge_error)
        for i, result in zip(indices, batch, strict=True):
            results[i] = result
    return [r for r in results if r is not None]
