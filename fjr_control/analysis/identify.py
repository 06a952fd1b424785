r"""Identification of the nominal model of eq. (5) from one recorded run (numpy only, no ROS).

The model, eq. (5) with viscous friction b1, b3 and smoothed Coulomb friction
c1, c3 (``core.plant.coulomb_friction``, :math:`\tau_c(v) = c \tanh(v / v_s)`)
on the link and the motor, written in torques:

.. math::

    I \ddot x_1 + M g L \sin x_1 + K (x_1 - x_3) + b_1 \dot x_1 + c_1 \tanh(\dot x_1 / v_s) = 0,

    J \ddot x_3 - K (x_1 - x_3) + b_3 \dot x_3 + c_3 \tanh(\dot x_3 / v_s) = u

The data are the sampled angles y1 ~ x1, y3 ~ x3 (quantised, noisy) at their
own stamps t_k (not necessarily one period apart), and the command u_k,
applied over the interval ``delay`` states after the state it answers and
held until the next command. Velocities are never used: they are
differences of the same angles.

Identifiability: the motor equation has the known torque u on its right, so
J, K, b3 and c3 are fixed in absolute units (N m) by it; the link equation is
homogeneous and alone gives only ratios to I, but with K known from the motor
equation it gives I, M g L, b1 and c1. So all follow from torque and angles,
provided u excites both the spring mode (K, J, I) and the slow pendulum mode
(M g L, I + J), and the motion reverses (Coulomb against viscous friction).

Two stages:

1. Least squares on filtered derivatives (a state-variable filter): both
   sides of the two equations go through the same filter
   :math:`F(s) = \omega_f^4/(s + \omega_f)^4`, whose states give the
   filtered angle and its first two derivatives without differencing a
   quantised signal. Angles, sin(y1) and the Coulomb regressors
   tanh(v/v_s) (v a centred difference over a few states) are filtered as
   piecewise linear, u as piecewise constant, each discretised exactly over
   each interval. The regression is linear in the eight parameters; it is
   repeated for delays 0 .. ``MAX_DELAY`` states and the delay with the
   smallest residual is kept.
2. Output-error refinement: the record is cut into segments of
   ``segment_time``; each is simulated from its own (estimated) initial
   state with the held torque, over each true interval between stamps, and
   Gauss-Newton fits the eight parameters and the initial states to the
   measured angles (a lost state is a gap in the residual). Short segments
   keep the cost smooth (no cycle slips of an undamped mode).

The uncertainty of each value is the standard deviation from the
Gauss-Newton covariance :math:`\hat\sigma^2 (J^T J)^{-1}` (the Schur
complement over the initial states), with :math:`\hat\sigma^2` the
residual variance. Quantisation residuals are not white, so it is an
indication, not a guarantee: bench/identify.py compares it with the real
errors.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fjr_control.analysis.bagdata import JointStates, RunData
from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.errors import FjrError
from fjr_control.core.expm import expm
from fjr_control.core.plant import (
    DEFAULT_MAX_STEP,
    PlantParameters,
    coulomb_friction,
    coulomb_max_step,
    lawson_substeps,
    split_intervals,
    step_coefficients,
    substep_count,
    substep_ns,
)
from fjr_plant_sim.rig import RigConfig, SimulatedRig
from fjr_plant_sim.sequencing import lost_state

Array = NDArray[np.float64]

PARAMETERS = (
    "link_inertia",
    "stiffness",
    "rotor_inertia",
    "mgl",
    "link_friction",
    "motor_friction",
    "link_coulomb",
    "motor_coulomb",
)
UNITS = {
    "link_inertia": "kg m^2",
    "stiffness": "N m/rad",
    "rotor_inertia": "kg m^2",
    "mgl": "N m",
    "link_friction": "N m s/rad",
    "motor_friction": "N m s/rad",
    "link_coulomb": "N m",
    "motor_coulomb": "N m",
}
N_PARAMETERS = len(PARAMETERS)
MAX_DELAY = 4  # states tried by the first stage
MIN_DURATION = 3.0  # s of data at least
MIN_SAMPLES = 1000
MAX_MISSING = 0.2  # fraction of the states without a state or a command (lost states are gaps of the fit)
MAX_SATURATED = 0.01  # fraction of the steps the controller reports clipped
MAX_RELATIVE_STD = 0.05  # of I, K, J, M g L: beyond it the run does not identify
SEGMENT_TIMES = (0.1, 0.4)  # s, output-error passes from short (robust) to long (accurate)
PASS_TOLERANCE = 1.05  # a longer pass is kept if its residual is at most this times the shorter one's
MAX_SUBSTEP = DEFAULT_MAX_STEP  # s, largest sub-step of the output-error simulation: the sim's default
LOST_GAP = 1.5  # an interval longer than this many periods has lost states in it
MAX_HELD = 4  # states a command is held over (lost states in a row) within a fitted segment
VELOCITY_HALF_WIDTH = 3  # states each side of the centred difference of the first stage's Coulomb regressor
CHEBYSHEV_NODES = 9  # the transitions of the interval range, interpolated exactly to round-off
# A pass stops once a step moves every parameter by less than STOP_STEP of its standard deviation
# (what is left is far inside the uncertainty it reports). A shorter pass starts the next one, which
# takes it from there: a whole std will do (its result stands only where the longer pass is refused).
STOP_STEP = 0.1
STOP_STEP_SHORTER_PASS = 1.0
MIN_RETRY_DAMPING = 1e-4  # Levenberg's mu after a failed try: a smaller one moves the step by < 0.01 %


class IdentificationError(FjrError):
    """The run cannot identify the model (no excitation, too short, saturated, missing data)."""


@dataclass(frozen=True)
class RunSamples:
    """One run: measured angles at their stamps and the command answering each state.

    ``t`` are the states' own stamps (s since the first state), in order but not necessarily one
    ``period`` apart; a lost state is a row at an interpolated stamp with NaN angles. NaN u marks a
    state without a command (the rig then holds the last one).
    """

    period: float  # s, nominal interval (the median)
    t: Array  # s since the first state
    y1: Array  # rad, link angle
    y3: Array  # rad, motor angle
    u: Array  # N m, command answering the state at t
    saturated_fraction: float = 0.0  # of the controller's steps (0 if unknown)

    @property
    def intervals(self) -> Array:
        """t_k+1 - t_k, s."""
        return np.diff(self.t)


@dataclass
class Estimate:
    value: float
    std: float


@dataclass
class Identification:
    """Identified parameters and what the fit left."""

    estimates: dict[str, Estimate]
    delay_periods: int
    residual_rms: float  # rad, output-error residual of both angles
    fit_ratio: float  # residual RMS / RMS of the measured motion about each segment's mean
    first_stage: dict[str, float]  # the least-squares values before refinement
    samples: int
    duration: float  # s
    series: dict[str, Array] = field(default_factory=dict)  # t, measured and simulated y1, y3

    @property
    def mgl(self) -> float:
        return self.estimates["mgl"].value

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {name: {"value": e.value, "std": e.std} for name, e in self.estimates.items()}


# --- helpers --------------------------------------------------------------------------------
def _svf_matrices(omega: float, intervals: Array) -> tuple[Array, Array, Array]:
    """Phi, Gamma_zoh (= Gamma_a), Gamma_b of F(s) = omega^4/(s + omega)^4 over each interval (n, 4, .)."""
    a = np.zeros((4, 4))
    a[0, 1] = a[1, 2] = a[2, 3] = 1.0
    a[3] = [-(omega**4), -4.0 * omega**3, -6.0 * omega**2, -4.0 * omega]
    b = np.array([0.0, 0.0, 0.0, omega**4])
    # A stamp record of jitter-free intervals needs one exponential: the distinct ones only.
    distinct, inverse = np.unique(intervals, return_inverse=True)
    m = np.zeros((len(distinct), 6, 6))
    m[:, :4, :4] = a[None] * distinct[:, None, None]
    m[:, :4, 4] = b[None] * distinct[:, None]
    m[:, 4, 5] = 1.0  # the ramp state goes 0 -> 1 over the interval, whatever its length
    e = expm(m)[inverse.ravel()]
    # v(t_k + tau) = v_k + (v_k+1 - v_k) tau / dt_k: z_k+1 = Phi z_k + Gamma_a v_k + Gamma_b (v_k+1 - v_k).
    return e[:, :4, :4], e[:, :4, 4], e[:, :4, 5]


def _filter(signals: Array, inputs_zoh: Array, omega: float, intervals: Array) -> tuple[Array, Array]:
    """Filter piecewise-linear ``signals`` (n, p) and piecewise-constant ``inputs_zoh`` (n, q): states (n, 4, .)."""
    phi, g_zoh, g_b = _svf_matrices(omega, intervals)
    n = len(signals)
    zs = np.zeros((n, 4, signals.shape[1]))
    zu = np.zeros((n, 4, inputs_zoh.shape[1]))
    z = np.zeros((4, signals.shape[1]))
    w = np.zeros((4, inputs_zoh.shape[1]))
    # Start from the first sample held since long ago (no filter start transient for the angles).
    z[0] = signals[0]
    for k in range(n - 1):
        zs[k], zu[k] = z, w
        ga, gb = g_zoh[k][:, None], g_b[k][:, None]
        z = phi[k] @ z + ga * signals[k] + gb * (signals[k + 1] - signals[k])
        w = phi[k] @ w + ga * inputs_zoh[k]
    zs[-1], zu[-1] = z, w
    return zs, zu


def held(u: Array, *, limit: int | None = None) -> Array:
    """``u`` with each NaN replaced by the last value before it (at most ``limit`` in a row); NaN before any."""
    index = np.where(np.isfinite(u), np.arange(len(u)), -1)
    last = np.maximum.accumulate(index)
    out = np.where(last >= 0, u[np.maximum(last, 0)], np.nan)
    if limit is not None:
        out[np.arange(len(u)) - last > limit] = np.nan
    return out


def _applied(u: Array, delay: int) -> Array:
    """Torque over each interval [t_k, t_k+1]: the command of the state ``delay`` states before, held; 0 before."""
    shifted = u.copy() if delay == 0 else np.concatenate([np.zeros(delay), u[:-delay]])
    return held(shifted, limit=MAX_HELD)


def _centred_velocity(t: Array, y: Array) -> Array:
    """(y_k+m - y_k-m) / (t_k+m - t_k-m), one-sided at the ends: the Coulomb regressor's velocity."""
    m = VELOCITY_HALF_WIDTH
    n = len(y)
    hi = np.minimum(np.arange(n) + m, n - 1)
    lo = np.maximum(np.arange(n) - m, 0)
    return (y[hi] - y[lo]) / (t[hi] - t[lo])


def _complete_range(samples: RunSamples) -> tuple[int, int]:
    """From the first to the last state that has both angles and a command."""
    ok = np.flatnonzero(np.isfinite(samples.y1) & np.isfinite(samples.y3) & np.isfinite(samples.u))
    if len(ok) < 2:
        raise IdentificationError("no state of the run has both angles and a command")
    return int(ok[0]), int(ok[-1]) + 1


# --- stage 1: least squares on filtered derivatives ------------------------------------------
@dataclass(frozen=True)
class _Filtered:
    """The filtered signals of a run: x1, x3, sin x1, tanh(v1/v_s), tanh(v3/v_s); u at each delay tried."""

    signals: Array  # (n, 4, 5): the filter's four states of each signal
    torques: Array  # (n, 4, delays)


def _filtered_run(samples: RunSamples, *, delays: range, omega: float) -> _Filtered:
    """Both sides of eq. (5) through the state-variable filter, from the first to the last complete state."""
    lo, hi = _complete_range(samples)
    t = samples.t[lo:hi]
    present = np.isfinite(samples.y1[lo:hi]) & np.isfinite(samples.y3[lo:hi])
    # A lost state's angles, as the filter sees its signals: linear between its neighbours.
    y1 = np.interp(t, t[present], samples.y1[lo:hi][present])
    y3 = np.interp(t, t[present], samples.y3[lo:hi][present])
    torques = np.stack([held(_applied(samples.u[lo:hi], delay)) for delay in delays], axis=1)
    torques[~np.isfinite(torques)] = 0.0
    v1, v3 = _centred_velocity(t, y1), _centred_velocity(t, y3)
    c1, c3 = coulomb_friction(v1, np.ones_like(v1)), coulomb_friction(v3, np.ones_like(v3))
    signals = np.stack([y1, y3, np.sin(y1), c1, c3], axis=1)
    zs, zu = _filter(signals, torques, omega, np.diff(t))
    skip = min(len(y1) // 4, math.ceil(20.0 / omega / samples.period))  # the filter's start transient
    return _Filtered(zs[skip:], zu[skip:])


def _regression(filtered: _Filtered, column: int) -> tuple[Array, Array]:
    """Rows A theta = b of the filtered eq. (5): the motor equation (= u_f) then the link equation (= 0)."""
    x1f, x3f, sf, c1f, c3f = (filtered.signals[:, :, i] for i in range(5))
    uf = filtered.torques[:, 0, column]
    deflection = x1f[:, 0] - x3f[:, 0]
    zero = np.zeros_like(deflection)
    # Columns I, K, J, MgL, b1, b3, c1, c3.
    motor = np.stack([zero, -deflection, x3f[:, 2], zero, zero, x3f[:, 1], zero, c3f[:, 0]], axis=1)
    link = np.stack([x1f[:, 2], deflection, zero, sf[:, 0], x1f[:, 1], zero, c1f[:, 0], zero], axis=1)
    return np.concatenate([motor, link]), np.concatenate([uf, np.zeros_like(uf)])


def _solve(a: Array, b: Array) -> tuple[Array, float]:
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0.0] = 1.0
    theta, *_ = np.linalg.lstsq(a / scale, b, rcond=None)
    theta = theta / scale
    residual = float(np.linalg.norm(a @ theta - b)) / max(float(np.linalg.norm(b)), 1e-300)
    return theta, residual


def least_squares_stage(samples: RunSamples, *, delay: int, omega: float) -> tuple[Array, float]:
    """The eight parameters (``PARAMETERS``) and the relative residual from the filtered eq. (5) at one delay."""
    return _solve(*_regression(_filtered_run(samples, delays=range(delay, delay + 1), omega=omega), 0))


# --- stage 2: segmented output error ------------------------------------------------------------
@dataclass(frozen=True)
class _Coefficients:
    """``core.plant.step_coefficients`` over a range of sub-steps h, as polynomials in h, per column.

    In s = (2 h - h_lo - h_hi) / (h_hi - h_lo), coefficients (degree+1, rows, parts) for each
    distinct linear part, from the interpolant on Chebyshev nodes: each row is an entire function
    of h, nearly a polynomial over the narrow range of a record's sub-steps, so ``CHEBYSHEV_NODES``
    nodes give it to round-off (terms below 1e-16 of the first are dropped). One term when every
    sub-step is the same. ``parts``: the linear part of each column (sorted); ``runs``: (part,
    first column, end) of each run of columns with one part.
    """

    coefficients: Array
    h_lo: float
    h_hi: float
    parts: NDArray[np.intp]
    runs: tuple[tuple[int, int, int], ...]

    def at(self, h: Array) -> Array:
        """The rows at the sub-steps ``h`` (columns,): (rows, columns).

        The powers of s times each part's coefficients: one matrix product for each run of
        columns (a few parts, many columns: a product, not a pass over the rows per degree).
        """
        c = self.coefficients
        if len(c) == 1:
            first: Array = c[0][:, self.parts]
            return first
        s = (2.0 * h - (self.h_lo + self.h_hi)) / (self.h_hi - self.h_lo)
        powers = np.empty((len(c), s.size))
        powers[0] = 1.0
        for j in range(1, len(c)):
            np.multiply(powers[j - 1], s, out=powers[j])
        rows: Array = np.concatenate([c[:, :, part].T @ powers[:, a:b] for part, a, b in self.runs], axis=1)
        return rows


def _coefficients(linear: Array, parts: NDArray[np.intp], h_lo: float, h_hi: float) -> _Coefficients:
    """``_Coefficients`` of columns of the distinct linear parts ``linear`` (5, parts) = [K/I, K/J, J, b1/I, b3/J].

    ``parts``: each column's part, sorted.
    """
    nodes = 1 if h_hi - h_lo <= 1e-9 * h_hi else CHEBYSHEV_NODES
    s = np.cos(math.pi * (np.arange(nodes) + 0.5) / nodes) if nodes > 1 else np.zeros(1)
    h_nodes = 0.5 * (h_lo + h_hi) + 0.5 * (h_hi - h_lo) * s
    values = np.stack([step_coefficients(*linear, h=float(h)) for h in h_nodes])  # (nodes, rows, parts)
    # The interpolating polynomial in powers of s (well conditioned at this degree on [-1, 1]).
    monomial = np.linalg.solve(np.vander(s, nodes, increasing=True), values.reshape(nodes, -1))
    monomial = monomial.reshape(values.shape)
    size = np.max(np.abs(monomial), axis=(1, 2))
    degree = int(np.flatnonzero(size > 1e-16 * size[0])[-1]) if nodes > 1 else 0
    bounds = [0, *(np.flatnonzero(np.diff(parts)) + 1).tolist(), parts.size]
    runs = tuple((int(parts[a]), a, b) for a, b in itertools.pairwise(bounds))
    return _Coefficients(monomial[: degree + 1], h_lo, h_hi, parts, runs)


def simulate_segments(
    theta: Array,
    x0: Array,
    u: Array,
    intervals: Array | float,
    max_step: float = MAX_SUBSTEP,
    *,
    period: float | None = None,
) -> tuple[Array, Array]:
    """Angles x1, x3 (batch, steps+1) of eq. (5) with friction, for a batch of parameter sets and starts.

    ``theta`` (8, batch) = ``PARAMETERS``, ``x0`` (4, batch), ``u`` (steps, batch) held over each
    interval, ``intervals`` (steps, batch) or one period (s). Each interval is split as the rig
    splits it (``core.plant.PlantIntegrator.advance``): whole sub-steps of the period's own
    h0 = period / ceil(period / max_step), then one sub-step of the rest, of the sim's
    integrating-factor RK4 with gravity and Coulomb friction (``core.plant.lawson_substeps``), so
    the fitted model is the simulated rig's arithmetic, not another approximation of (5).
    ``period`` (s): the rig's; by default the one interval given, or the median of the intervals.
    """
    theta = np.asarray(theta, dtype=np.float64)
    steps, batch = u.shape
    dt = np.broadcast_to(np.asarray(intervals, dtype=np.float64), (steps, batch))
    if period is None:
        period = float(np.median(dt)) if steps else 1.0  # one interval given: that interval
    h0_ns = substep_ns(period, substep_count(period, max_step))
    whole, rest_ns = split_intervals(dt, h0_ns)
    h0, rest = h0_ns * 1e-9, rest_ns * 1e-9
    rests = rest[rest_ns > 0]
    h_lo = float(rests.min()) if rests.size else h0
    inertia, k, j, mgl, b1, b3, c1, c3 = theta
    # The coefficients once for each distinct pair of a linear part and a column of intervals: the
    # Jacobian's columns share their segment's intervals and most share the linear part, so a
    # sub-step's rows are evaluated for those pairs (sorted by part) and gathered to the columns.
    linear, columns = np.unique(np.stack([k / inertia, k / j, j, b1 / inertia, b3 / j]), axis=1, return_inverse=True)
    _, interval_columns = np.unique(dt, axis=1, return_inverse=True)
    pairs, first, pair_of = np.unique(
        np.stack([columns.ravel(), interval_columns.ravel()]), axis=1, return_index=True, return_inverse=True
    )
    pair_of = pair_of.ravel()
    table = _coefficients(linear, pairs[0], h_lo, h0)
    full_rows = table.at(np.full(pairs.shape[1], h0))[:, pair_of]
    minus_a, c1_per_i, c3_per_j = -mgl / inertia, c1 / inertia, c3 / j
    x = (x0[0].copy(), x0[1].copy(), x0[2].copy(), x0[3].copy())
    out1 = np.empty((steps + 1, batch))
    out3 = np.empty_like(out1)
    out1[0], out3[0] = x[0], x[2]

    def substep(
        x: tuple[Array, Array, Array, Array], rows: Array, torque: Array, active: Array | None
    ) -> tuple[Array, Array, Array, Array]:
        new = lawson_substeps(
            *x,
            torque=torque,
            minus_a=minus_a,
            coefficients=rows,  # type: ignore[arg-type]
            substeps=1,
            sin=np.sin,
            link_coulomb=c1_per_i,
            motor_coulomb=c3_per_j,
        )
        # A column whose interval has no such sub-step keeps its state.
        if active is None:
            return new
        a1, a2, a3, a4 = (np.where(active, a, b) for a, b in zip(new, x, strict=True))
        return a1, a2, a3, a4

    for n in range(steps):
        most, least = int(whole[n].max()), int(whole[n].min())
        for i in range(most):
            x = substep(x, full_rows, u[n], None if i < least else i < whole[n])
        has_rest = rest_ns[n] > 0
        if has_rest.any():
            rows = table.at(np.where(has_rest[first], rest[n, first], h0))[:, pair_of]
            x = substep(x, rows, u[n], None if has_rest.all() else has_rest)
        out1[n + 1], out3[n + 1] = x[0], x[2]
    return out1, out3


@dataclass
class _Segments:
    starts: NDArray[np.int64]  # sample index of each segment's first state
    length: int  # intervals per segment
    y1: Array  # (length+1, nseg), 0 where a state was lost
    y3: Array
    weight: Array  # (length+1, nseg): 1 for a measured state, 0 for a lost one
    u: Array  # (length, nseg) applied torque
    dt: Array  # (length, nseg) interval lengths, s
    t: Array  # (length+1, nseg) stamps, s


def _segments(samples: RunSamples, delay: int, segment_time: float) -> _Segments:
    length = max(10, round(segment_time / samples.period))
    u = _applied(samples.u, delay)
    ok_state = np.isfinite(samples.y1) & np.isfinite(samples.y3)
    ok_u = np.isfinite(u)
    starts = [
        s
        for s in range(0, len(samples.t) - length, length)
        # The first states give the initial velocities; a lost state elsewhere is a gap in the fit.
        if ok_state[s : s + 5].all() and ok_u[s : s + length].all() and ok_state[s : s + length + 1].mean() > 0.5
    ]
    idx = np.array(starts, dtype=np.int64)
    if not len(idx):
        raise IdentificationError("no stretch of the run is complete (states and commands) for a segment")
    rows = idx[None, :] + np.arange(length + 1)[:, None]
    weight = ok_state[rows].astype(np.float64)
    t = samples.t[rows]
    return _Segments(
        idx,
        length,
        np.where(weight > 0, samples.y1[rows], 0.0),
        np.where(weight > 0, samples.y3[rows], 0.0),
        weight,
        u[rows[:-1]],
        np.diff(t, axis=0),
        t,
    )


def _initial_states(seg: _Segments, fitted: tuple[NDArray[np.int64], Array] | None = None) -> Array:
    """x0 (4, nseg) of the segments: a shorter pass's, else from the measured angles.

    Where a segment starts at one of a shorter pass's segment starts (``fitted`` = (starts, x0)),
    that pass's fitted state; elsewhere the measured angles, and velocities from a line through
    the first 5 states.
    """
    tau = seg.t[:5] - seg.t[:5].mean(axis=0)
    v1 = np.sum(tau * (seg.y1[:5] - seg.y1[:5].mean(axis=0)), axis=0) / np.sum(tau * tau, axis=0)
    v3 = np.sum(tau * (seg.y3[:5] - seg.y3[:5].mean(axis=0)), axis=0) / np.sum(tau * tau, axis=0)
    x0 = np.stack([seg.y1[0], v1, seg.y3[0], v3])
    if fitted is not None:
        starts, states = fitted
        at = np.searchsorted(starts, seg.starts)
        found = (at < starts.size) & (starts[np.minimum(at, starts.size - 1)] == seg.starts)
        x0[:, found] = states[:, at[found]]
    return x0


@dataclass
class _Fit:
    """The output-error problem of one pass: segments, scaling and the sub-step count."""

    seg: _Segments
    scale: Array  # theta = scale * p
    max_step: float  # s, largest sub-step of the simulation (fixed over a pass: the cost stays smooth)
    x_scale: Array = field(default_factory=lambda: np.array([1e-3, 1e-1, 1e-3, 1e-1]))  # rad, rad/s

    def simulate(self, thetas: list[Array], starts: list[Array]) -> tuple[Array, Array]:
        """Residuals (batch, 2(L+1), nseg) of each (theta, x0) pair, weighted (0 at a lost state)."""
        seg, nseg, batch = self.seg, self.seg.starts.size, len(thetas)
        theta_b = np.concatenate([np.repeat(th[:, None], nseg, axis=1) for th in thetas], axis=1)
        s1, s3 = simulate_segments(
            theta_b,
            np.concatenate(starts, axis=1),
            np.tile(seg.u, (1, batch)),
            np.tile(seg.dt, (1, batch)),
            self.max_step,
        )
        s1 = s1.reshape(seg.length + 1, batch, nseg).transpose(1, 0, 2)
        s3 = s3.reshape(seg.length + 1, batch, nseg).transpose(1, 0, 2)
        r = np.concatenate([(s1 - seg.y1) * seg.weight, (s3 - seg.y3) * seg.weight], axis=1)
        return r, np.concatenate([s1, s3], axis=1)

    def cost(self, p: Array, x0: Array) -> float:
        r, _ = self.simulate([p * self.scale], [x0])
        return float(np.sum(r**2))

    def linearise(self, p: Array, x0: Array, eps: float = 1e-6) -> tuple[Array, Array, Array]:
        """Residual (rows, nseg) and forward-difference Jacobians (rows, ., nseg) over p and x0 / x_scale."""
        thetas, starts = [p * self.scale], [x0]
        for i in range(N_PARAMETERS):
            q = p.copy()
            q[i] += eps
            thetas.append(q * self.scale)
            starts.append(x0)
        for i in range(4):
            x = x0.copy()
            x[i] += eps * self.x_scale[i]
            thetas.append(p * self.scale)
            starts.append(x)
        r, _ = self.simulate(thetas, starts)
        jac = (r[1:] - r[0][None]) / eps  # (batch - 1, rows, nseg)
        jac = jac.transpose(1, 0, 2)
        return r[0], jac[:, :N_PARAMETERS], jac[:, N_PARAMETERS:]


def fit_max_step(theta: Array) -> float:
    """The sim's largest sub-step for these parameters: ``MAX_SUBSTEP``, less with stiff Coulomb friction."""
    plant = PlantParameters(
        link_inertia=float(theta[0]),
        stiffness=float(theta[1]),
        rotor_inertia=float(theta[2]),
        mass=float(theta[3]) / (PlantParameters().gravity * PlantParameters().com_length),
    )
    coulomb = coulomb_max_step(plant, link_coulomb=max(0.0, float(theta[6])), motor_coulomb=max(0.0, float(theta[7])))
    return min(MAX_SUBSTEP, coulomb)


def _fit_scale(theta0: Array, u: Array) -> Array:
    """Units of the scaled unknowns p = theta / scale: each Jacobian column of a similar size."""
    torque = max(float(np.sqrt(np.nanmean(u**2))), 1e-6)
    scale = np.abs(theta0[:4]).tolist()
    scale += [max(abs(theta0[0]), 1e-12), max(abs(theta0[2]), 1e-12)]  # b ~ inertia * 1/s
    scale += [max(abs(theta0[6]), 0.01 * torque), max(abs(theta0[7]), 0.01 * torque)]  # c ~ a share of u
    return np.array(scale)


class _NormalBlocks(NamedTuple):
    """The Gauss-Newton blocks of one linearisation: J^T J and J^T r, parameters (g) and initial states (l)."""

    hll: Array  # (segments, 4, 4)
    hlg: Array  # (segments, 4, parameters)
    hgg: Array  # (parameters, parameters)
    gl: Array  # (segments, 4)
    gg: Array  # (parameters,)


def _normal_blocks(r: Array, jg: Array, jl: Array) -> _NormalBlocks:
    """The blocks of the normal equations at one linearisation (every try and the covariance share them)."""
    return _NormalBlocks(
        np.einsum("rin,rjn->nij", jl, jl),
        np.einsum("rin,rjn->nij", jl, jg),
        np.einsum("rin,rjn->ij", jg, jg),
        np.einsum("rin,rn->ni", jl, r),
        np.einsum("rin,rn->i", jg, r),
    )


def _damped_equations(blocks: _NormalBlocks, damping: float = 0.0) -> tuple[Array, Array, Array, Array, Array]:
    r"""The Schur complement over each segment's initial state: (schur, rhs, hll_inv, hlg, gl).

    ``damping`` mu is Levenberg's on both blocks, the parameters' and every segment's initial state:

    .. math:: H_{gg} + \mu\,\mathrm{diag}(H_{gg}),\qquad H_{ll,n} + \mu\,\mathrm{diag}(H_{ll,n})

    so a large mu shortens the initial states' step as well as the parameters' (0: the covariance's).
    """
    hll, hlg, hgg, gl, gg = blocks
    eye = np.eye(4)
    hll_damped = hll + damping * np.einsum("nii->ni", hll)[:, :, None] * eye
    hll_inv = np.linalg.inv(hll_damped + 1e-12 * eye * np.trace(hll, axis1=1, axis2=2)[:, None, None])
    schur = hgg + damping * np.diag(np.diag(hgg)) - np.einsum("nki,nkl,nlj->ij", hlg, hll_inv, hlg)
    rhs = gg - np.einsum("nki,nkl,nl->i", hlg, hll_inv, gl)
    return schur, rhs, hll_inv, hlg, gl


def _normal_equations(r: Array, jg: Array, jl: Array, damping: float = 0.0) -> tuple[Array, Array, Array, Array, Array]:
    """``_damped_equations`` of the blocks of (r, jg, jl)."""
    return _damped_equations(_normal_blocks(r, jg, jl), damping)


def output_error_stage(
    samples: RunSamples,
    theta0: Array,
    *,
    delay: int,
    segment_time: float,
    iterations: int = 12,
    stop_step: float = STOP_STEP,
    fitted: tuple[NDArray[np.int64], Array] | None = None,
) -> tuple[Array, Array, float, _Segments, Array]:
    r"""Levenberg-damped Gauss-Newton on the segmented output error from ``theta0``.

    It stops when a try fails 8 times, after ``iterations``, or once an accepted step moves every
    parameter by less than ``stop_step`` of its standard deviation (``covariance``'s, at the step's
    linearisation),

    .. math:: \max_i |\Delta\theta_i| / \sigma_{\theta_i} < d_{stop}

    ``fitted``: a shorter pass's (segment starts, x0), the initial states of the segments that
    start where one of its did (``_initial_states``).

    Returns (theta, covariance, sigma, segments, x0).
    """
    seg = _segments(samples, delay, segment_time)
    fit = _Fit(seg, _fit_scale(theta0, seg.u), fit_max_step(theta0))
    x0 = _initial_states(seg, fitted)
    p = theta0 / fit.scale
    cost = fit.cost(p, x0)
    mu, sigma = 1e-6, math.nan
    covariance = np.full((N_PARAMETERS, N_PARAMETERS), math.nan)
    dof = max(1, 2 * int(seg.weight.sum()) - N_PARAMETERS - 4 * seg.starts.size)
    for _ in range(iterations):
        r, jg, jl = fit.linearise(p, x0)
        blocks = _normal_blocks(r, jg, jl)
        improved = False
        for _ in range(8):
            # Damped on the initial states too: their undamped step can overshoot on every try (a
            # poor start velocity, a motor sticking on its Coulomb friction) and leave the pass stuck.
            schur, rhs, hll_inv, hlg, gl = _damped_equations(blocks, mu)
            dp = -np.linalg.solve(schur, rhs)
            dx = -np.einsum("nij,nj->ni", hll_inv, gl + np.einsum("nij,j->ni", hlg, dp))
            p_new, x0_new = p + dp, x0 + (dx * fit.x_scale).T
            if np.all(p_new[:4] > 0):
                new_cost = fit.cost(p_new, x0_new)
                if np.isfinite(new_cost) and new_cost <= cost:
                    p, x0, cost = p_new, x0_new, new_cost
                    mu = max(mu / 10.0, 1e-9)
                    improved = True
                    break
            mu = max(10.0 * mu, MIN_RETRY_DAMPING)
        sigma = math.sqrt(cost / dof)
        covariance = sigma**2 * np.linalg.inv(_damped_equations(blocks)[0]) * np.outer(fit.scale, fit.scale)
        std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))  # a degenerate fit: 0, never stopping here
        if not improved or np.all(np.abs(dp) * fit.scale < stop_step * std):
            break
    return p * fit.scale, covariance, sigma, seg, x0


# --- the whole identification ---------------------------------------------------------------------
def check_samples(samples: RunSamples) -> None:
    """Refuse (IdentificationError, one line) a run that cannot identify eq. (5)."""
    n = len(samples.t)
    duration = float(samples.t[-1] - samples.t[0]) + samples.period if n else 0.0
    if n < MIN_SAMPLES or duration < MIN_DURATION:
        raise IdentificationError(
            f"too short: {n} states over {duration:.3g} s (at least {MIN_SAMPLES} states and {MIN_DURATION:g} s)"
        )
    if not np.all(samples.intervals > 0.0):
        raise IdentificationError("the joint_states stamps do not increase: the intervals of the model are unknown")
    missing = float(np.mean(~(np.isfinite(samples.y1) & np.isfinite(samples.y3) & np.isfinite(samples.u))))
    if missing > MAX_MISSING:
        raise IdentificationError(
            f"{100 * missing:.3g} % of the states are lost or lack a command "
            f"(at most {100 * MAX_MISSING:g} %: the torque held over them is an assumption)"
        )
    if samples.saturated_fraction > MAX_SATURATED:
        raise IdentificationError(
            f"saturated: the command was clipped in {100 * samples.saturated_fraction:.3g} % of the steps "
            f"(at most {100 * MAX_SATURATED:g} %): the torque applied is unknown there"
        )
    u = samples.u[np.isfinite(samples.u)]
    if u.size == 0 or float(np.std(u)) < 1e-4:
        raise IdentificationError(
            "no excitation: the command is constant (run the controller with control_mode excitation)"
        )
    for name, angle in (("link", samples.y1), ("motor", samples.y3)):
        moved = float(np.ptp(angle[np.isfinite(angle)]))
        if moved < 1e-2:
            raise IdentificationError(f"no excitation: the {name} angle moved {moved:.3g} rad in all")


def _first_stage(samples: RunSamples, omega: float) -> tuple[Array, int]:
    """The least-squares values at the delay of the smallest residual; refuses non-positive I, K, J, M g L."""
    delays = range(MAX_DELAY + 1)
    filtered = _filtered_run(samples, delays=delays, omega=omega)
    trials = []
    for column, delay in enumerate(delays):
        theta, residual = _solve(*_regression(filtered, column))
        trials.append((residual, delay, theta))
    _, delay, theta = min(trials, key=lambda item: item[0])
    if not np.all(theta[:4] > 0.0):
        bad = [name for name, v in zip(PARAMETERS[:4], theta[:4], strict=True) if not v > 0]
        raise IdentificationError(f"no usable excitation: the least-squares fit gives non-positive {', '.join(bad)}")
    return theta, delay


def identify(samples: RunSamples, *, filter_bandwidth: float | None = None) -> Identification:
    """Both stages on one run; raises IdentificationError when the run cannot identify."""
    check_samples(samples)
    omega = filter_bandwidth if filter_bandwidth is not None else min(2.0 * math.pi * 100.0, 0.5 / samples.period)
    theta, delay = _first_stage(samples, omega)
    first = dict(zip(PARAMETERS, (float(v) for v in theta), strict=True))
    covariance = np.full((N_PARAMETERS, N_PARAMETERS), math.nan)
    seg: _Segments | None = None
    x0 = np.zeros((4, 0))
    sigma = math.inf
    for segment_time in SEGMENT_TIMES:
        stop = STOP_STEP if segment_time == SEGMENT_TIMES[-1] else STOP_STEP_SHORTER_PASS
        fitted = None if seg is None else (seg.starts, x0)
        trial = output_error_stage(
            samples, theta, delay=delay, segment_time=segment_time, stop_step=stop, fitted=fitted
        )
        # A longer pass can slip a cycle in a segment (one that starts where none of the shorter
        # pass's did starts from 5 measured states): it then ends in a worse minimum (residual
        # above the shorter pass's), and the shorter pass stands.
        if seg is not None and not trial[2] <= PASS_TOLERANCE * sigma:
            break
        theta, covariance, sigma, seg, x0 = trial
    assert seg is not None
    std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    estimates = {name: Estimate(float(v), float(s)) for name, v, s in zip(PARAMETERS, theta, std, strict=True)}
    relative = {name: estimates[name].std / abs(estimates[name].value) for name in PARAMETERS[:4]}
    worst = max(relative, key=lambda n: relative[n])
    if not math.isfinite(relative[worst]) or relative[worst] > MAX_RELATIVE_STD:
        raise IdentificationError(
            f"the run does not identify {worst}: relative std {100 * relative[worst]:.3g} % "
            f"(at most {100 * MAX_RELATIVE_STD:g} %); excite longer or harder"
        )
    nseg = len(seg.starts)
    s1, s3 = simulate_segments(np.repeat(theta[:, None], nseg, axis=1), x0, seg.u, seg.dt, fit_max_step(theta))
    measured = seg.weight.T.ravel() > 0
    motion = np.concatenate([(seg.y1 - seg.y1.mean(axis=0)).T.ravel(), (seg.y3 - seg.y3.mean(axis=0)).T.ravel()])
    residuals = np.concatenate([(s1 - seg.y1).T.ravel(), (s3 - seg.y3).T.ravel()])
    both = np.concatenate([measured, measured])
    rms = float(np.sqrt(np.mean(residuals[both] ** 2)))
    series = {
        "t": seg.t.T.ravel()[measured],
        "y1": seg.y1.T.ravel()[measured],
        "y3": seg.y3.T.ravel()[measured],
        "y1_sim": s1.T.ravel()[measured],
        "y3_sim": s3.T.ravel()[measured],
    }
    return Identification(
        estimates=estimates,
        delay_periods=delay,
        residual_rms=rms,
        fit_ratio=rms / float(np.sqrt(np.mean(motion[both] ** 2))),
        first_stage=first,
        samples=int(np.sum(np.isfinite(samples.y1))),
        duration=float(samples.t[-1] - samples.t[0]) + samples.period,
        series=series,
    )


# --- from a bag -------------------------------------------------------------------------------------
def stamp_sequence(stamp_ns: NDArray[np.int64]) -> tuple[float, Array, NDArray[np.int64]]:
    """The states' stamps with a row for each lost state: (period s, t s since the first, row of each state).

    The period is the median interval; an interval of more than ``LOST_GAP`` periods has
    round(interval / period) - 1 lost states in it, placed evenly (their stamps are unknown).
    """
    steps = np.diff(stamp_ns)
    period_ns = float(np.median(steps))
    if not period_ns > 0:
        raise IdentificationError("the joint_states stamps do not advance: no period")
    lost = np.where(steps > LOST_GAP * period_ns, np.rint(steps / period_ns) - 1, 0).astype(np.int64)
    rows = np.concatenate([[0], np.cumsum(lost + 1)])
    n = int(rows[-1]) + 1
    offsets = (stamp_ns - stamp_ns[0]).astype(np.float64)
    t_ns = np.interp(np.arange(n), rows, offsets)  # lost rows: evenly between their neighbours
    return period_ns * 1e-9, t_ns * 1e-9, rows


def samples_from_bag(
    states: JointStates | None, run: RunData | None, *, window: tuple[float, float] | None = None
) -> RunSamples:
    """The run at its state stamps: angles from ``joint_states``, u from ``joint_commands`` of the same stamp.

    Times are seconds since the first state; the stamps are used as they are (a rig's jitter
    included), a gap of about two periods or more is lost states. A repeated stamp (a lockstep
    resend, the controller's final zero command) keeps its first message. ``window`` (s) keeps [T0, T1].
    """
    if states is None or not len(states.stamp_ns):
        raise IdentificationError("the bag has no joint_states: cannot identify")
    if run is None or run.command_stamp_ns is None or run.command_effort is None or not len(run.command_stamp_ns):
        raise IdentificationError("the bag has no joint_commands: cannot identify")
    stamp, first = np.unique(states.stamp_ns, return_index=True)
    if len(stamp) < 3:
        raise IdentificationError(f"too short: {len(stamp)} states")
    period, t, rows = stamp_sequence(stamp)
    n = len(t)
    y1 = np.full(n, np.nan)
    y3 = np.full(n, np.nan)
    y1[rows] = states.link_position[first]
    y3[rows] = states.motor_position[first]
    u = np.full(n, np.nan)
    c_stamp, c_first = np.unique(run.command_stamp_ns, return_index=True)
    # Each command carries the stamp of the state it answers: the nearest state's, within 1 % of a period.
    nearest = np.clip(np.searchsorted(stamp, c_stamp), 1, len(stamp) - 1)
    nearest = np.where(np.abs(stamp[nearest - 1] - c_stamp) < np.abs(stamp[nearest] - c_stamp), nearest - 1, nearest)
    matched = np.abs(stamp[nearest] - c_stamp) <= 0.01 * period * 1e9
    if not matched.any():
        raise IdentificationError("no joint_commands stamp is a joint_states stamp: no command can be matched")
    u[rows[nearest[matched]]] = run.command_effort[c_first][matched]
    keep = np.ones(n, dtype=bool) if window is None else (t >= window[0]) & (t <= window[1])
    saturated = 0.0
    if run.state is not None and len(run.state) and run.state.get("saturated") is not None:
        s_t = (run.state.stamp_ns - stamp[0]) * 1e-9
        flags = run.state.columns["saturated"]
        in_window = np.ones(len(flags), dtype=bool) if window is None else (s_t >= window[0]) & (s_t <= window[1])
        if in_window.any():
            saturated = float(np.mean(flags[in_window] > 0.5))
    return RunSamples(
        period=period,
        t=np.asarray(t[keep], dtype=np.float64),
        y1=y1[keep],
        y3=y3[keep],
        u=u[keep],
        saturated_fraction=saturated,
    )


def offline_excitation_run(
    controller: ControllerConfig, rig: RigConfig, *, duration: float | None = None
) -> RunSamples:
    """The samples a recorded lockstep run of ``controller`` against the simulated ``rig`` would give.

    As fjr_plant_sim does in lockstep: the rig first rests ``delay_periods`` at zero effort, so the
    first state is the one measured at t = 0; each state is stamped with its measurement time (the
    rig's clock: jittered with ``stamp_jitter``) and answered by a command with that stamp. A state
    lost on the wire (``state_loss``) is a row of NaN: no answer, the rig holds its last command.
    ``duration`` defaults to the excitation's plus 1 s.
    """
    if duration is None:
        duration = controller.excitation.duration + 1.0
    sim = SimulatedRig(rig)
    for _ in range(rig.delay_periods):
        sim.measure()
        sim.advance(0.0)
    law = FlexibleJointController(controller)
    steps = round(duration / rig.period) + 1
    t, y1, y3, u = (np.full(steps, np.nan) for _ in range(4))
    clipped, command = 0, 0.0
    last_step = sim.step_index + steps - 1
    for k in range(steps):
        x = sim.measure()
        t[k] = sim.measurement_time
        if k == 0 or not lost_state(sim, last_step=last_step):
            out = law.step(x, t[k], u_applied=sim.applied_effort if k else None)
            y1[k], y3[k], u[k], command = x[0], x[2], out.u, out.u
            clipped += bool(out.saturated)
        sim.advance(command)
    return RunSamples(period=rig.period, t=t - t[0], y1=y1, y3=y3, u=u, saturated_fraction=clipped / steps)


@dataclass(frozen=True)
class RigMeasurements:
    """What a run's record says about the rig beside its model: its clock, wire and sensors."""

    period: float  # s, median interval
    stamp_jitter: float  # s, std of the intervals between consecutive received states
    state_loss: float  # share of the states lost
    encoder_counts: int  # a turn, 0 = the angles are not quantised (or not on one quantum)
    noise_std: float  # rad, measurement noise of the angles beside quantisation
    angle_noise_counts: float  # the same in counts (0 without an encoder)


def encoder_quantum(angles: Array) -> float:
    """The quantum q (rad) the angles are whole multiples of, 2 pi / counts; 0 if there is none."""
    values = angles[np.isfinite(angles)]
    levels = np.unique(values)
    steps = np.diff(levels)
    steps = steps[steps > 1e-12]
    if not len(steps):
        return 0.0
    counts = round(2.0 * math.pi / float(np.min(steps)))
    if counts <= 0:
        return 0.0
    q = 2.0 * math.pi / counts
    multiples = values / q
    return q if float(np.max(np.abs(multiples - np.rint(multiples)))) < 1e-6 else 0.0


def rig_measurements(samples: RunSamples, result: Identification) -> RigMeasurements:
    """The period, jitter and loss of the stamps, the encoder's counts and the noise the fit leaves."""
    measured = np.isfinite(samples.y1) & np.isfinite(samples.y3)
    between = measured[:-1] & measured[1:]
    intervals = samples.intervals[between]
    jitter = float(np.std(intervals)) if len(intervals) > 1 else 0.0
    q = min(encoder_quantum(samples.y1), encoder_quantum(samples.y3))
    counts = round(2.0 * math.pi / q) if q > 0.0 else 0
    # residual^2 = q^2/12 + sigma^2: the noise is what the fit leaves beside the quantisation.
    sigma = math.sqrt(max(0.0, result.residual_rms**2 - q**2 / 12.0))
    return RigMeasurements(
        period=samples.period,
        stamp_jitter=jitter,
        state_loss=float(1.0 - np.mean(measured)),
        encoder_counts=counts,
        noise_std=sigma,
        angle_noise_counts=sigma / q if q > 0.0 else 0.0,
    )
