r"""Identification of the nominal model of eq. (5) from one recorded run (numpy only, no ROS).

The model, eq. (5) with viscous friction b1 on the link and b3 on the motor,
written in torques:

.. math::

    I \ddot x_1 + M g L \sin x_1 + K (x_1 - x_3) + b_1 \dot x_1 = 0, \qquad
    J \ddot x_3 - K (x_1 - x_3) + b_3 \dot x_3 = u

The data are the sampled angles y1 ~ x1, y3 ~ x3 (quantised, noisy) and the
command u_k, held over one period and applied ``delay`` periods after the
stamp of the state it answers. Velocities are never used: they are
differences of the same angles.

Identifiability: the motor equation has the known torque u on its right, so
J, K and b3 are fixed in absolute units (N m) by it; the link equation is
homogeneous and alone gives only the ratios K/I, M g L/I, b1/I, but with K
known from the motor equation it gives I, M g L and b1. So all four physical
parameters follow from torque and angles, provided u excites both the
spring mode (K, J, I) and the slow pendulum mode (M g L, I + J).

Two stages:

1. Least squares on filtered derivatives (a state-variable filter): both
   sides of the two equations go through the same filter
   :math:`F(s) = \omega_f^4/(s + \omega_f)^4`, whose states give the
   filtered angle and its first two derivatives without differencing a
   quantised signal. Angles and sin(y1) are filtered as piecewise linear,
   u as piecewise constant (as it is applied), each discretised exactly. The
   regression is linear in [I, K, J, M g L, b1, b3]; it is repeated for
   delays 0 .. ``MAX_DELAY`` periods and the delay with the smallest residual
   is kept.
2. Output-error refinement: the record is cut into segments of
   ``segment_time``; each is simulated from its own (estimated) initial
   state with the same ZOH torque, and Gauss-Newton fits the six parameters
   and the initial states to the measured angles. Short segments keep the
   cost smooth (no cycle slips of an undamped mode), and the simulation has
   none of the first stage's filter discretisation error.

The uncertainty of each value is the standard deviation from the
Gauss-Newton covariance :math:`\hat\sigma^2 (J^T J)^{-1}` (the Schur
complement over the initial states), with :math:`\hat\sigma^2` the
residual variance. Quantisation residuals are not white, so it is an
indication, not a guarantee: bench/identify.py compares it with the real
errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fjr_control.analysis.bagdata import JointStates, RunData
from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.errors import FjrError
from fjr_control.core.expm import expm
from fjr_control.core.plant import DEFAULT_MAX_STEP, lawson_substeps, step_coefficients, substep_count
from fjr_plant_sim.rig import RigConfig, SimulatedRig

Array = NDArray[np.float64]

PARAMETERS = ("link_inertia", "stiffness", "rotor_inertia", "mgl", "link_friction", "motor_friction")
UNITS = {
    "link_inertia": "kg m^2",
    "stiffness": "N m/rad",
    "rotor_inertia": "kg m^2",
    "mgl": "N m",
    "link_friction": "N m s/rad",
    "motor_friction": "N m s/rad",
}
MAX_DELAY = 4  # periods tried by the first stage
MIN_DURATION = 3.0  # s of data at least
MIN_SAMPLES = 1000
MAX_MISSING = 0.01  # fraction of the grid without a state or a command
MAX_SATURATED = 0.01  # fraction of the steps the controller reports clipped
MAX_RELATIVE_STD = 0.05  # of I, K, J, M g L: beyond it the run does not identify
SEGMENT_TIMES = (0.1, 0.4)  # s, output-error passes from short (robust) to long (accurate)
MAX_SUBSTEP = DEFAULT_MAX_STEP  # s, sub-step of the output-error simulation: the sim's default


class IdentificationError(FjrError):
    """The run cannot identify the model (no excitation, too short, saturated, missing data)."""


@dataclass(frozen=True)
class RunSamples:
    """One run on a uniform grid of stamps: measured angles and the command stamped with each state.

    NaN marks a stamp without a state (angles) or without a command (u).
    """

    period: float  # s
    t: Array  # s since the first state
    y1: Array  # rad, link angle
    y3: Array  # rad, motor angle
    u: Array  # N m, command answering the state at t
    saturated_fraction: float = 0.0  # of the controller's steps (0 if unknown)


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
def _svf_matrices(omega: float, period: float) -> tuple[Array, Array, Array, Array]:
    """Phi, Gamma_zoh, Gamma_a, Gamma_b of F(s) = omega^4/(s + omega)^4 as states [w, w', w'', w''']."""
    a = np.zeros((4, 4))
    a[0, 1] = a[1, 2] = a[2, 3] = 1.0
    a[3] = [-(omega**4), -4.0 * omega**3, -6.0 * omega**2, -4.0 * omega]
    b = np.array([0.0, 0.0, 0.0, omega**4])
    m = np.zeros((6, 6))
    m[:4, :4] = a * period
    m[:4, 4] = b * period
    m[4, 5] = 1.0
    e = expm(m)
    # v(t_k + tau) = v_k + (v_k+1 - v_k) tau / T: z_k+1 = Phi z_k + Gamma_a v_k + Gamma_b (v_k+1 - v_k).
    return e[:4, :4], e[:4, 4], e[:4, 4], e[:4, 5]


def _filter(signals: Array, inputs_zoh: Array, omega: float, period: float) -> tuple[Array, Array]:
    """Filter piecewise-linear ``signals`` (n, p) and piecewise-constant ``inputs_zoh`` (n, q): states (n, 4, .)."""
    phi, g_zoh, g_a, g_b = _svf_matrices(omega, period)
    n = len(signals)
    zs = np.zeros((n, 4, signals.shape[1]))
    zu = np.zeros((n, 4, inputs_zoh.shape[1]))
    z = np.zeros((4, signals.shape[1]))
    w = np.zeros((4, inputs_zoh.shape[1]))
    # Start from the first sample held since long ago (no filter start transient for the angles).
    z[0] = signals[0]
    ga_col, gb_col, gz_col = g_a[:, None], g_b[:, None], g_zoh[:, None]
    for k in range(n - 1):
        zs[k], zu[k] = z, w
        z = phi @ z + ga_col * signals[k] + gb_col * (signals[k + 1] - signals[k])
        w = phi @ w + gz_col * inputs_zoh[k]
    zs[-1], zu[-1] = z, w
    return zs, zu


def _applied(u: Array, delay: int) -> Array:
    """Torque over each interval [t_k, t_k+1]: the command of the state ``delay`` periods before; 0 before."""
    if delay == 0:
        return u.copy()
    return np.concatenate([np.zeros(delay), u[:-delay]])


def _longest_complete(mask: NDArray[np.bool_]) -> tuple[int, int]:
    best, start, best_range = 0, None, (0, 0)
    for i, ok in enumerate(np.append(mask, False)):
        if ok and start is None:
            start = i
        elif not ok and start is not None:
            if i - start > best:
                best, best_range = i - start, (start, i)
            start = None
    return best_range


# --- stage 1: least squares on filtered derivatives ------------------------------------------
def least_squares_stage(samples: RunSamples, *, delay: int, omega: float) -> tuple[Array, float]:
    """[I, K, J, M g L, b1, b3] and the relative residual from the filtered eq. (5) at one delay."""
    ok = np.isfinite(samples.y1) & np.isfinite(samples.y3) & np.isfinite(samples.u)
    lo, hi = _longest_complete(ok)
    y1, y3 = samples.y1[lo:hi], samples.y3[lo:hi]
    u = _applied(samples.u[lo:hi], delay)
    signals = np.stack([y1, y3, np.sin(y1)], axis=1)
    zs, zu = _filter(signals, u[:, None], omega, samples.period)
    skip = min(len(y1) // 4, math.ceil(20.0 / omega / samples.period))  # the filter's start transient
    x1f, x3f, sf = zs[skip:, :, 0], zs[skip:, :, 1], zs[skip:, :, 2]
    uf = zu[skip:, 0, 0]
    deflection = x1f[:, 0] - x3f[:, 0]
    zero = np.zeros_like(deflection)
    # Columns I, K, J, MgL, b1, b3; rows: motor equation (= u_f) then link equation (= 0).
    motor = np.stack([zero, -deflection, x3f[:, 2], zero, zero, x3f[:, 1]], axis=1)
    link = np.stack([x1f[:, 2], deflection, zero, sf[:, 0], x1f[:, 1], zero], axis=1)
    a = np.concatenate([motor, link])
    b = np.concatenate([uf, np.zeros_like(uf)])
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0.0] = 1.0
    theta, *_ = np.linalg.lstsq(a / scale, b, rcond=None)
    theta = theta / scale
    residual = float(np.linalg.norm(a @ theta - b)) / max(float(np.linalg.norm(b)), 1e-300)
    return theta, residual


# --- stage 2: segmented output error ------------------------------------------------------------
def simulate_segments(theta: Array, x0: Array, u: Array, period: float, substeps: int) -> tuple[Array, Array]:
    """Angles x1, x3 (batch, steps+1) of eq. (5) with friction, for a batch of parameter sets and starts.

    ``theta`` (6, batch) = [I, K, J, M g L, b1, b3], ``x0`` (4, batch), ``u`` (steps, batch) held over
    each period; the sim's own integrator (``core.plant.lawson_substeps``, ``substeps`` sub-steps a
    period), so the fitted model is the simulated rig's arithmetic, not another approximation of (5).
    """
    inertia, k, j, mgl, b1, b3 = theta
    inv_i, inv_j = 1.0 / inertia, 1.0 / j
    coefficients = list(step_coefficients(k * inv_i, k * inv_j, j, b1 * inv_i, b3 * inv_j, h=period / substeps))
    minus_a = -(mgl * inv_i)
    x1, x2, x3, x4 = (x0[i].copy() for i in range(4))
    steps = u.shape[0]
    out1 = np.empty((steps + 1, x0.shape[1]))
    out3 = np.empty_like(out1)
    out1[0], out3[0] = x1, x3
    for n in range(steps):
        x1, x2, x3, x4 = lawson_substeps(
            x1, x2, x3, x4, torque=u[n], minus_a=minus_a, coefficients=coefficients, substeps=substeps, sin=np.sin
        )
        out1[n + 1], out3[n + 1] = x1, x3
    return out1, out3


@dataclass
class _Segments:
    starts: NDArray[np.int64]  # sample index of each segment's first state
    length: int  # intervals per segment
    y1: Array  # (length+1, nseg)
    y3: Array
    u: Array  # (length, nseg) applied torque


def _segments(samples: RunSamples, delay: int, segment_time: float) -> _Segments:
    length = max(10, round(segment_time / samples.period))
    u = _applied(samples.u, delay)
    ok_state = np.isfinite(samples.y1) & np.isfinite(samples.y3)
    ok_u = np.isfinite(u)
    starts = []
    n = len(samples.t)
    for s in range(0, n - length, length):
        if ok_state[s : s + length + 1].all() and ok_u[s : s + length].all():
            starts.append(s)
    idx = np.array(starts, dtype=np.int64)
    if not len(idx):
        raise IdentificationError("no stretch of the run is complete (states and commands) for a segment")
    rows = idx[None, :] + np.arange(length + 1)[:, None]
    return _Segments(idx, length, samples.y1[rows], samples.y3[rows], u[rows[:-1]])


def _initial_states(seg: _Segments, period: float) -> Array:
    """x0 (4, nseg) from the measured angles: velocities from a line through the first 5 samples."""
    tau = np.arange(5) * period
    tau_c = tau - tau.mean()
    v1 = (tau_c @ (seg.y1[:5] - seg.y1[:5].mean(axis=0))) / (tau_c @ tau_c)
    v3 = (tau_c @ (seg.y3[:5] - seg.y3[:5].mean(axis=0))) / (tau_c @ tau_c)
    return np.stack([seg.y1[0], v1, seg.y3[0], v3])


def output_error_stage(
    samples: RunSamples, theta0: Array, *, delay: int, segment_time: float, iterations: int = 12
) -> tuple[Array, Array, float, _Segments, Array]:
    """Gauss-Newton on the segmented output error from ``theta0``: (theta, covariance, sigma, segments, x0)."""
    seg = _segments(samples, delay, segment_time)
    period = samples.period
    substeps = substep_count(period, MAX_SUBSTEP)
    nseg = len(seg.starts)
    x0 = _initial_states(seg, period)
    # Scaled unknowns: theta = scale * p, so every column of the Jacobian has a similar size.
    scale = np.abs(theta0[:4]).tolist()
    scale += [max(abs(theta0[0]), 1e-12) * 1.0, max(abs(theta0[2]), 1e-12) * 1.0]  # b ~ inertia * 1/s
    scale_arr = np.array(scale)
    p = theta0 / scale_arr
    x_scale = np.array([1e-3, 1e-1, 1e-3, 1e-1])  # rad, rad/s: steps of the initial-state differences
    n_global = 6
    mu = 1e-6
    sigma = math.nan

    def residuals(p_vec: Array, x0_mat: Array) -> tuple[Array, Array]:
        theta = (p_vec * scale_arr)[:, None] * np.ones(nseg)
        s1, s3 = simulate_segments(theta, x0_mat, seg.u, period, substeps)
        return s1 - seg.y1, s3 - seg.y3

    r1, r3 = residuals(p, x0)
    cost = float(np.sum(r1**2) + np.sum(r3**2))
    covariance = np.full((6, 6), math.nan)
    for _ in range(iterations):
        # Forward differences in one batch: base, 6 parameters, 4 initial states, for every segment.
        eps_p, eps_x = 1e-6, 1e-6
        thetas = [p * scale_arr]
        starts = [x0]
        for i in range(n_global):
            q = p.copy()
            q[i] += eps_p
            thetas.append(q * scale_arr)
            starts.append(x0)
        for i in range(4):
            x = x0.copy()
            x[i] += eps_x * x_scale[i]
            thetas.append(p * scale_arr)
            starts.append(x)
        batch = len(thetas)
        theta_b = np.concatenate([np.repeat(th[:, None], nseg, axis=1) for th in thetas], axis=1)
        x0_b = np.concatenate(starts, axis=1)
        u_b = np.tile(seg.u, (1, batch))
        s1, s3 = simulate_segments(theta_b, x0_b, u_b, period, substeps)
        s1 = s1.reshape(seg.length + 1, batch, nseg)
        s3 = s3.reshape(seg.length + 1, batch, nseg)
        base = np.concatenate([s1[:, 0], s3[:, 0]])  # (2(L+1), nseg)
        r = base - np.concatenate([seg.y1, seg.y3])
        jac = (np.concatenate([s1[:, 1:], s3[:, 1:]]) - base[:, None, :]) / np.concatenate(
            [np.full(n_global, eps_p), eps_x * np.ones(4)]
        )[None, :, None]
        jg = jac[:, :n_global, :]  # (rows, 6, nseg)
        jl = jac[:, n_global:, :]  # (rows, 4, nseg), per unit of x_scale
        hll = np.einsum("rin,rjn->nij", jl, jl)
        hlg = np.einsum("rin,rjn->nij", jl, jg)
        hgg = np.einsum("rin,rjn->ij", jg, jg)
        gl = np.einsum("rin,rn->ni", jl, r)
        gg = np.einsum("rin,rn->i", jg, r)
        hll_inv = np.linalg.inv(hll + 1e-12 * np.eye(4) * np.trace(hll, axis1=1, axis2=2)[:, None, None])
        schur = hgg - np.einsum("nki,nkl,nlj->ij", hlg, hll_inv, hlg)
        rhs = gg - np.einsum("nki,nkl,nl->i", hlg, hll_inv, gl)
        rows = r.size
        dof = max(1, rows - n_global - 4 * nseg)
        improved = False
        for _ in range(8):
            dp = -np.linalg.solve(schur + mu * np.diag(np.diag(schur)), rhs)
            dx = -np.einsum("nij,nj->ni", hll_inv, gl + np.einsum("nij,j->ni", hlg, dp))
            p_new = p + dp
            x0_new = x0 + (dx * x_scale).T
            if np.all(p_new[:4] > 0):
                n1, n3 = residuals(p_new, x0_new)
                new_cost = float(np.sum(n1**2) + np.sum(n3**2))
                if np.isfinite(new_cost) and new_cost <= cost:
                    p, x0, cost = p_new, x0_new, new_cost
                    mu = max(mu / 10.0, 1e-9)
                    improved = True
                    break
            mu *= 10.0
        sigma = math.sqrt(cost / dof)
        covariance = sigma**2 * np.linalg.inv(schur) * np.outer(scale_arr, scale_arr)
        if not improved or np.max(np.abs(dp)) < 1e-7:
            break
    return p * scale_arr, covariance, sigma, seg, x0


# --- the whole identification ---------------------------------------------------------------------
def check_samples(samples: RunSamples) -> None:
    """Refuse (IdentificationError, one line) a run that cannot identify eq. (5)."""
    n = len(samples.t)
    duration = n * samples.period
    if n < MIN_SAMPLES or duration < MIN_DURATION:
        raise IdentificationError(
            f"too short: {n} states over {duration:.3g} s (at least {MIN_SAMPLES} states and {MIN_DURATION:g} s)"
        )
    missing = float(np.mean(~(np.isfinite(samples.y1) & np.isfinite(samples.y3) & np.isfinite(samples.u))))
    if missing > MAX_MISSING:
        raise IdentificationError(f"{100 * missing:.3g} % of the periods lack a state or a command")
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


def identify(samples: RunSamples, *, filter_bandwidth: float | None = None) -> Identification:
    """Both stages on one run; raises IdentificationError when the run cannot identify."""
    check_samples(samples)
    omega = filter_bandwidth if filter_bandwidth is not None else min(2.0 * math.pi * 100.0, 0.5 / samples.period)
    trials = []
    for delay in range(MAX_DELAY + 1):
        theta, residual = least_squares_stage(samples, delay=delay, omega=omega)
        trials.append((residual, delay, theta))
    residual, delay, theta = min(trials, key=lambda item: item[0])
    first = dict(zip(PARAMETERS, (float(v) for v in theta), strict=True))
    if not np.all(theta[:4] > 0.0):
        bad = [name for name, v in zip(PARAMETERS[:4], theta[:4], strict=True) if not v > 0]
        raise IdentificationError(f"no usable excitation: the least-squares fit gives non-positive {', '.join(bad)}")
    covariance = np.full((6, 6), math.nan)
    seg: _Segments | None = None
    x0 = np.zeros((4, 0))
    for segment_time in SEGMENT_TIMES:
        theta, covariance, _, seg, x0 = output_error_stage(samples, theta, delay=delay, segment_time=segment_time)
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
    s1, s3 = simulate_segments(
        np.repeat(theta[:, None], nseg, axis=1),
        x0,
        seg.u,
        samples.period,
        substep_count(samples.period, MAX_SUBSTEP),
    )
    motion = np.concatenate([seg.y1 - seg.y1.mean(axis=0), seg.y3 - seg.y3.mean(axis=0)])
    residuals = np.concatenate([s1 - seg.y1, s3 - seg.y3])
    rms = float(np.sqrt(np.mean(residuals**2)))
    index = seg.starts[None, :] + np.arange(seg.length + 1)[:, None]
    series = {
        "t": samples.t[index].T.ravel(),
        "y1": seg.y1.T.ravel(),
        "y3": seg.y3.T.ravel(),
        "y1_sim": s1.T.ravel(),
        "y3_sim": s3.T.ravel(),
    }
    return Identification(
        estimates=estimates,
        delay_periods=delay,
        residual_rms=rms,
        fit_ratio=rms / float(np.sqrt(np.mean(motion**2))),
        first_stage=first,
        samples=len(samples.t),
        duration=len(samples.t) * samples.period,
        series=series,
    )


# --- from a bag -------------------------------------------------------------------------------------
def samples_from_bag(
    states: JointStates | None, run: RunData | None, *, window: tuple[float, float] | None = None
) -> RunSamples:
    """The run on its grid of state stamps: angles from ``joint_states``, u from ``joint_commands``.

    Times are seconds since the first state. A repeated stamp (a lockstep resend, the controller's
    final zero command) keeps its first message. ``window`` (s) keeps [T0, T1].
    """
    if states is None or not len(states.stamp_ns):
        raise IdentificationError("the bag has no joint_states: cannot identify")
    if run is None or run.command_stamp_ns is None or run.command_effort is None or not len(run.command_stamp_ns):
        raise IdentificationError("the bag has no joint_commands: cannot identify")
    stamp, first = np.unique(states.stamp_ns, return_index=True)
    if len(stamp) < 3:
        raise IdentificationError(f"too short: {len(stamp)} states")
    steps = np.diff(stamp)
    period_ns = int(np.median(steps))
    offsets = stamp - stamp[0]
    index = np.rint(offsets / period_ns).astype(np.int64)
    if period_ns <= 0 or np.max(np.abs(offsets - index * period_ns)) > 0.01 * period_ns:
        raise IdentificationError("the joint_states stamps are not on a uniform period (identification needs one)")
    n = int(index[-1]) + 1
    y1 = np.full(n, np.nan)
    y3 = np.full(n, np.nan)
    y1[index] = states.link_position[first]
    y3[index] = states.motor_position[first]
    u = np.full(n, np.nan)
    c_stamp, c_first = np.unique(run.command_stamp_ns, return_index=True)
    c_offsets = c_stamp - stamp[0]
    c_index = np.rint(c_offsets / period_ns).astype(np.int64)
    on_grid = (np.abs(c_offsets - c_index * period_ns) <= 0.01 * period_ns) & (c_index >= 0) & (c_index < n)
    u[c_index[on_grid]] = run.command_effort[c_first][on_grid]
    period = period_ns * 1e-9
    t = np.arange(n) * period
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
    first state is the one measured at t = 0; each state is stamped with its measurement time and
    answered by a command with that stamp. ``duration`` defaults to the excitation's plus 1 s.
    """
    if duration is None:
        duration = controller.excitation.duration + 1.0
    sim = SimulatedRig(rig)
    for _ in range(rig.delay_periods):
        sim.measure()
        sim.advance(0.0)
    law = FlexibleJointController(controller)
    steps = round(duration / rig.period) + 1
    y1, y3, u, clipped = np.empty(steps), np.empty(steps), np.empty(steps), 0
    for k in range(steps):
        x = sim.measure()
        out = law.step(x, k * rig.period, u_applied=sim.applied_effort if k else None)
        y1[k], y3[k], u[k] = x[0], x[2], out.u
        clipped += bool(out.saturated)
        sim.advance(out.u)
    return RunSamples(
        period=rig.period,
        t=np.arange(steps, dtype=np.float64) * rig.period,
        y1=y1,
        y3=y3,
        u=u,
        saturated_fraction=clipped / steps,
    )
