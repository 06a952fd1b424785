r"""State estimators: the measured angles and the applied torque in, the state x the law uses out.

The law of eqs. (7)-(12) differentiates the state: z3 = -a sin x1 - k (x1 - x3)
multiplies the spring deflection by k = K/I (5.5e4 s^-2 for the report's
rig), and z4 uses both velocities. A rig that differences its angles sends
velocities whose noise is sqrt(2) sigma_theta / T (1.5 rad/s for one count of
4096 per turn at 1 kHz); fed to the law they reach s, and the FAT estimates
(17) learn them. An estimator replaces the measured x by x_hat before the
linearising coordinates are computed (``state_estimator`` of the controller;
``none`` passes x through).

The estimator (``kalman``) is a discrete Kalman filter on the nominal linear
part of eq. (5), with the two angles as measurements, y = H x + v,
H = [[1, 0, 0, 0], [0, 0, 1, 0]]:

.. math::

    x' = A x + B u + e_2 (g(x_1) - \hat\delta_3),\qquad
    A = \begin{pmatrix} 0 & 1 & 0 & 0 \\ -K/I & 0 & K/I & 0 \\
    0 & 0 & 0 & 1 \\ K/J & 0 & -K/J & 0 \end{pmatrix},\quad
    B = (0, 0, 0, 1/J)^T,\quad g(x_1) = -\frac{M g L}{I} \sin x_1,

    \hat x^-_k = \Phi \hat x_{k-1} + \Gamma_u u_{k-1} + \Gamma_g (g(\hat x_{1,k-1}) - \hat\delta_3),
    \qquad P^-_k = \Phi P_{k-1} \Phi^T + Q,

    K_k = P^-_k H^T (H P^-_k H^T + R)^{-1},\qquad
    \hat x_k = \hat x^-_k + K_k (y_k - H \hat x^-_k),\qquad
    P_k = (I - K_k H) P^-_k (I - K_k H)^T + K_k R K_k^T.

The gravity torque and the FAT estimate delta3_hat of the link acceleration's
model error (core/bias.py, when it is on) are known inputs, held over the
period like the torque (zero-order hold); Phi, Gamma_u, Gamma_g come from the
exponential of the augmented matrix [[A, B, e2], [0, 0, 0]] T. Once P has
reached the fixed point of the Riccati equation for the period, the filter
uses that steady gain (a step is then one affine map and no covariance update).

A model-free alternative (each angle a double integrator filtered on its own,
a tracking differentiator) was measured against it and dropped: it cannot
separate the spring deflection x1 - x3 from the angles' noise, which z3
multiplies by K/I (doc/estimator.md has the comparison).

Tuning, from quantities a user knows (no free filter gains):

- R = q^2 (1/12 + sigma_c^2) I_2 with q = 2 pi / ``encoder_counts`` (rad):
  the uniform quantisation error plus a Gaussian noise of sigma_c counts
  (``angle_noise``, in counts) added before quantisation;
- Q = (tau/I)^2 G G^T on the link and (tau/J)^2 G G^T on the motor
  acceleration, G = (T^2/2, T) (a white torque held over a period, I and J
  nominal): tau (``torque_noise``, N m) is the torque the nominal model
  misses, independently on each body (a wrong mass or load, friction, the
  spring's error). The same torque moves the link J/I = 16 times more than
  the rotor, so the motor velocity is filtered harder;
- the period T (``period``, s), for which Phi, Q and the steady gain are
  computed when the estimator is built. A stamp interval within +-20 % of T
  (a rig's clock jitter) costs no matrix exponential and, once the filter is
  steady, no covariance cycle: the steady step is a series in dt - T, second
  order in the model, first order in the gain (``StateEstimator.filter_gain``;
  doc/estimator.md gives what it costs against the exact per-interval filter).
  An interval near n T (n >= 2: lost states) takes the series around its own
  n T (one exponential per n, cached) and a covariance cycle, and the
  covariance runs on (time-varying) until it is steady again.

The filter estimates the state at the *measurement* time, which is what the
law is keyed on. With a measurement delay of d periods the torque that moved
the plant between two measurements is the one reported d steps earlier
(``delay_periods``): the estimator keeps those torques.

Transactions (the controller's safety rule that a refused state leaves no
trace): :meth:`StateEstimator.propose` computes the new estimate and returns
it in an :class:`EstimatorProposal` without changing the estimator;
:meth:`StateEstimator.commit` makes a proposal the estimator's state. A
proposal that is never committed changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.expm import expm
from fjr_control.core.friction import NominalFriction
from fjr_control.core.plant import PlantParameters, Vector, coulomb_friction
from fjr_control.core.spec import check_fields, param
from fjr_control.core.validation import finite_scalar, finite_vector, non_negative

Matrix = NDArray[np.float64]

STATE_ESTIMATORS = ("none", "kalman")
_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
_I4 = np.eye(4)  # built once: a covariance cycle takes I - K H each state until the filter is steady
_I4.setflags(write=False)

# A stamp interval within this fraction of n periods takes the series around n T (no exponential).
JITTER_TOLERANCE = 0.2
# Lost states up to this many periods in a row get a cached model of their own n T.
MAX_MULTIPLE = 16


def plant_matrices(params: PlantParameters, friction: NominalFriction | None = None) -> tuple[Matrix, Matrix]:
    """(A, [B, e2]) of the nominal linear part of eq. (5): x' = A x + B u + e2 g(x1).

    The viscous frictions are linear: A[1, 1] = -b1 / I, A[3, 3] = -b3 / J (left at 0 without).
    """
    k, c = params.link_stiffness, params.motor_stiffness
    a = np.array([[0.0, 1.0, 0.0, 0.0], [-k, 0.0, k, 0.0], [0.0, 0.0, 0.0, 1.0], [c, 0.0, -c, 0.0]])
    if friction is not None and friction.link_friction:
        a[1, 1] = -friction.link_friction / params.link_inertia
    if friction is not None and friction.motor_friction:
        a[3, 3] = -friction.motor_friction / params.rotor_inertia
    inputs = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 0.0], [1.0 / params.rotor_inertia, 0.0]])
    return a, inputs


def discretise(a: Matrix, inputs: Matrix, period: float) -> tuple[Matrix, Matrix]:
    r"""Zero-order-hold (Phi, Gamma) over ``period`` (s) from the augmented exponential.

    .. math:: \exp\left(\begin{pmatrix} A & B \\ 0 & 0 \end{pmatrix} T\right)
        = \begin{pmatrix} \Phi & \Gamma \\ 0 & I \end{pmatrix}
    """
    n, m = inputs.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = a
    augmented[:n, n:] = inputs
    e = expm(augmented * period)
    return e[:n, :n], e[:n, n:]


def process_noise(link_accel: float, motor_accel: float, period: float) -> Matrix:
    """Q of independent white accelerations (std in rad/s^2) held over T on x2' and on x4'."""
    g = np.outer([0.5 * period * period, period], [0.5 * period * period, period])
    q = np.zeros((4, 4))
    q[0:2, 0:2] = link_accel**2 * g
    q[2:4, 2:4] = motor_accel**2 * g
    return q


def measurement_variance(encoder_counts: int, angle_noise: float) -> float:
    """R of one angle, rad^2: quantisation q^2/12 plus (sigma_c q)^2, q = 2 pi / counts."""
    q = 2.0 * math.pi / encoder_counts
    return q * q * (1.0 / 12.0 + angle_noise * angle_noise)


def riccati_step(p: Matrix, phi: Matrix, q: Matrix, r: Matrix) -> tuple[Matrix, Matrix, Matrix]:
    """One Kalman covariance cycle: (P_prior, gain, P_posterior) from the last posterior P."""
    prior = phi @ p @ phi.T + q
    h_prior = _H @ prior  # H P^-, once: the innovation's left factor (matmul groups from the left) and the gain's
    innovation = h_prior @ _H.T + r
    gain = np.linalg.solve(innovation, h_prior).T
    keep = _I4 - gain @ _H
    posterior = keep @ prior @ keep.T + gain @ r @ gain.T
    return prior, gain, 0.5 * (posterior + posterior.T)


def steady_state(phi: Matrix, q: Matrix, r: Matrix, *, max_iter: int = 100) -> Matrix:
    r"""The prior covariance P solving the filter's discrete Riccati equation.

    .. math:: P = \Phi P \Phi^T - \Phi P H^T (H P H^T + R)^{-1} H P \Phi^T + Q

    by the structure-preserving doubling algorithm (quadratic convergence;
    the control DARE with A = Phi^T, B = H^T): A_0 = Phi^T, G_0 = H^T R^-1 H,
    S_0 = Q, and with W = (I + G_k S_k)^-1,
    A_{k+1} = A_k W A_k, G_{k+1} = G_k + A_k W G_k A_k^T,
    S_{k+1} = S_k + A_k^T S_k W A_k, S_k -> P.
    """
    n = phi.shape[0]
    a = phi.T.copy()
    g = _H.T @ np.linalg.solve(r, _H)
    s = q.copy()
    for _ in range(max_iter):
        w = np.linalg.inv(np.eye(n) + g @ s)
        a_next = a @ w @ a
        g = g + a @ w @ g @ a.T
        s_next = s + a.T @ s @ w @ a
        s_next = 0.5 * (s_next + s_next.T)
        done = np.max(np.abs(s_next - s)) <= 1e-14 * float(np.max(np.abs(s_next)))
        a, s = a_next, s_next
        if done:
            break
    if not (np.all(np.isfinite(s)) and np.all(np.linalg.eigvalsh(s) > 0.0)):
        raise InvalidArgumentError("the Kalman covariance has no positive steady state for these noise levels")
    return s


class StepCoefficients(NamedTuple):
    r"""One step of the filter as an affine map of v = (x1, x2, x3, x4, torque, held, y1, y3).

    .. math::

        \hat x_k = (C_0 + \delta C_1 + \delta^2 C_2)\, v,\qquad
        C = \big((I - K H) \Phi \;\big|\; (I - K H) \Gamma \;\big|\; K\big)

    ``rows`` C_0 as four lists of eight floats; ``rows_1``, ``rows_2`` (or None) the series in
    delta = dt - n T of ``StateEstimator`` (s) around a cached model, None when C_0 is the step.
    """

    rows: list[list[float]]
    rows_1: list[list[float]] | None
    rows_2: list[list[float]] | None
    delta: float


def fused_rows(phi: Matrix, gamma: Matrix, gain: Matrix) -> Matrix:
    """C = ((I - K H) Phi | (I - K H) Gamma | K), (4, 8): prior and update in one product."""
    keep = _I4 - gain @ _H
    return np.concatenate((keep @ phi, keep @ gamma, gain), 1)  # hstack's copy, without its checks


def estimate_kernel(
    step: StepCoefficients,
    *,
    x_hat: Any,
    torque: Any,
    gravity_term: float,
    correction: Any,
    y1: Any,
    y3: Any,
    link_coulomb: float = 0.0,
    motor_coulomb: float = 0.0,
) -> Any:
    """The estimate's step (module docstring) by the coefficients of ``StateEstimator.filter_gain``.

    x^-_k = Phi x_{k-1} + Gamma (u, g(x1_{k-1}) - delta3), x_k = x^-_k + K (y - H x^-_k), written as
    one affine map (``StepCoefficients``). One estimator: x_hat (4,) and floats; N estimators sharing
    the coefficients: x_hat (4, N) and (N,) arrays (the batched loop). No argument checks:
    ``StateEstimator.propose`` makes them. Four floats in (a list): a list of four floats out;
    arrays in: a (4, N) array out.

    The Coulomb frictions are held inputs like gravity, at the last estimate's velocities:
    ``link_coulomb`` c1 / I (rad/s^2) is taken off the link acceleration, ``motor_coulomb``
    c3 (N m) off the torque (0: nothing is computed).
    """
    # Every sum written out in one order: one estimator and a batch member get the same bits
    # (a matrix product's order depends on the shape: BLAS matvec for one, matmul for N).
    x1, x2, x3, x4 = x_hat[0], x_hat[1], x_hat[2], x_hat[3]
    # The held inputs: the torque, and gravity less the learnt z3 error (math.sin on a float: 10x faster).
    held = -gravity_term * (math.sin(x1) if isinstance(x1, float) else np.sin(x1)) - correction
    if link_coulomb:
        held = held - coulomb_friction(x2, link_coulomb)
    if motor_coulomb:
        torque = torque - coulomb_friction(x4, motor_coulomb)

    v = (x1, x2, x3, x4, torque, held, y1, y3)
    out = affine_rows(step.rows, v)
    if step.rows_1 is not None and step.rows_2 is not None:
        d = step.delta
        a0, a1, a2, a3 = out
        b0, b1, b2, b3 = affine_rows(step.rows_1, v)
        c0, c1, c2, c3 = affine_rows(step.rows_2, v)
        out = [a0 + d * (b0 + d * c0), a1 + d * (b1 + d * c1), a2 + d * (b2 + d * c2), a3 + d * (b3 + d * c3)]
    return out if isinstance(x1, float) else np.array(out)


def affine_rows(rows: list[list[float]], v: tuple[Any, ...]) -> list[Any]:
    r"""C v for the four rows of C and v = (x1, x2, x3, x4, torque, held, y1, y3), each sum left to right.

    .. math:: (C v)_i = \sum_{j=0}^{7} C_{ij} v_j \quad\text{(added in the order of j)}

    Written out row by row: every operand a local (a comprehension would read them through
    closure cells, a third more instructions a step); floats or (N,) arrays alike.
    """
    x1, x2, x3, x4, torque, held, y1, y3 = v
    (a0, a1, a2, a3, a4, a5, a6, a7), (b0, b1, b2, b3, b4, b5, b6, b7) = rows[0], rows[1]
    (c0, c1, c2, c3, c4, c5, c6, c7), (d0, d1, d2, d3, d4, d5, d6, d7) = rows[2], rows[3]
    return [
        a0 * x1 + a1 * x2 + a2 * x3 + a3 * x4 + a4 * torque + a5 * held + a6 * y1 + a7 * y3,
        b0 * x1 + b1 * x2 + b2 * x3 + b3 * x4 + b4 * torque + b5 * held + b6 * y1 + b7 * y3,
        c0 * x1 + c1 * x2 + c2 * x3 + c3 * x4 + c4 * torque + c5 * held + c6 * y1 + c7 * y3,
        d0 * x1 + d1 * x2 + d2 * x3 + d3 * x4 + d4 * torque + d5 * held + d6 * y1 + d7 * y3,
    ]


@dataclass(frozen=True, kw_only=True)
class EstimatorSettings:
    """What a user knows of the sensors and the model (see the module docstring); ROS names state_estimator_*."""

    encoder_counts: int = param(
        4096,
        "resolution of the rig's angle sensors (sets the estimator's measurement noise with the next one)",
        "counts/turn",
        name="state_estimator_encoder_counts",
        low=1,
    )
    angle_noise: float = param(
        0.5,
        "std of the angle noise beyond quantisation the estimator expects",
        "counts",
        name="state_estimator_angle_noise",
        low=0.0,
    )
    torque_noise: float = param(
        0.03,
        "std of the torque the nominal model misses on the link and on the rotor (the estimator's process noise)",
        "N m",
        name="state_estimator_torque_noise",
        positive=True,
    )
    period: float = param(
        1.0e-3,
        "the rig's sampling period, for which the estimator's filter is computed (another stamp interval "
        "recomputes it)",
        "s",
        name="state_estimator_period",
        low=1.0e-6,
        high=1.0,
    )
    delay_periods: int = param(
        1,
        "the rig's measurement delay: the estimator pairs each interval with the torque reported this many steps "
        "earlier",
        "periods",
        name="state_estimator_delay_periods",
        low=0,
    )

    def __post_init__(self) -> None:
        check_fields(self)


class EstimatorProposal(NamedTuple):
    """The estimate one step would produce, and the state the estimator takes if it is committed.

    A NamedTuple (one is built every step): a quarter of a frozen dataclass's construction.
    """

    x_hat: Vector  # [x1, x2, x3, x4] at the measurement time
    covariance: Matrix  # posterior P
    torques: tuple[float, ...]  # the torques over the last delay_periods + 1 rig intervals, oldest first
    steady: bool  # the covariance is the steady state of the Riccati equation at the nominal period
    values: list[float]  # x_hat as four floats (the controller's z of (7) and the next step read them)


@dataclass(frozen=True)
class _Expansion:
    r"""The model over n T and its series in delta = dt - n T (exact to O(delta^3)).

    .. math::

        \Phi(nT + \delta) = e^{A\delta}\Phi_n \approx \Phi_n + \delta A \Phi_n + \tfrac{\delta^2}{2} A^2 \Phi_n,
        \qquad \Gamma(nT + \delta) \approx \Gamma_n + \delta \Phi_n B + \tfrac{\delta^2}{2} \Phi_n A B
    """

    phi: tuple[Matrix, Matrix, Matrix]
    gamma: tuple[Matrix, Matrix, Matrix]

    def at(self, delta: float) -> tuple[Matrix, Matrix]:
        """(Phi, Gamma) at n T + delta."""
        p, g = self.phi, self.gamma
        return p[0] + delta * (p[1] + delta * p[2]), g[0] + delta * (g[1] + delta * g[2])


class StateEstimator:
    """x_hat from the measured angles and the applied torques; transactional (propose, then commit).

    ``discretisations`` and ``riccati_steps`` count the work done (matrix exponentials, covariance
    cycles) since it was built: what a stamp interval costs (the fast tier tests them).
    """

    def __init__(
        self, settings: EstimatorSettings, nominal: PlantParameters, *, friction: NominalFriction | None = None
    ) -> None:
        self.settings = settings
        self.nominal = nominal
        self.friction = NominalFriction() if friction is None else friction
        # The Coulomb terms of ``estimate_kernel``: c1 / I on the link acceleration, c3 on the torque.
        self.link_coulomb = self.friction.link_coulomb / nominal.link_inertia
        self.motor_coulomb = self.friction.motor_coulomb
        self._gravity_term = nominal.gravity_term
        self._a, self._inputs = plant_matrices(nominal, self.friction)
        r = measurement_variance(settings.encoder_counts, settings.angle_noise)
        self.r = r * np.eye(2)
        self.discretisations = 0
        self.riccati_steps = 0
        self._expansions: dict[int, _Expansion] = {}
        self._other: tuple[float, tuple[Matrix, Matrix]] | None = None
        # The model at the nominal period and its steady filter; a setting without
        # one fails here, when the controller is built, never in a control step.
        period = settings.period
        self._q_nominal = self.process_noise(period)
        self.steady_prior = steady_state(self._expansion(1).phi[0], self._q_nominal, self.r)
        innovation = _H @ self.steady_prior @ _H.T + self.r
        self.steady_gain = np.linalg.solve(innovation, _H @ self.steady_prior).T
        keep = _I4 - self.steady_gain @ _H
        posterior = keep @ self.steady_prior @ keep.T + self.steady_gain @ self.r @ self.steady_gain.T
        self.steady_posterior = 0.5 * (posterior + posterior.T)
        # A prior within this of the fixed point is steady: the remaining covariance steps are round-off.
        self._steady_tolerance = 1e-9 * float(np.max(np.abs(self.steady_prior)))
        self._steady_step = self._steady_series()
        self.reset()

    def reset(self) -> None:
        """Forget the estimate: the next measurement starts the filter again."""
        self.x_hat: Vector | None = None
        self._x_values: list[float] = []  # x_hat as floats, for the kernel
        self.covariance = np.zeros((4, 4))
        self.torques: tuple[float, ...] = (0.0,) * (self.settings.delay_periods + 1)
        self._last_command = 0.0
        self.steady = False  # the covariance has reached the steady state of the nominal period

    def process_noise(self, dt: float) -> Matrix:
        """Q over dt (s) of the torque noise setting (module docstring)."""
        tau = self.settings.torque_noise
        return process_noise(tau / self.nominal.link_inertia, tau / self.nominal.rotor_inertia, dt)

    def _expansion(self, n: int) -> _Expansion:
        """The cached series around n T (one matrix exponential the first time)."""
        found = self._expansions.get(n)
        if found is None:
            phi, gamma = discretise(self._a, self._inputs, n * self.settings.period)
            self.discretisations += 1
            a, b = self._a, self._inputs
            found = _Expansion((phi, a @ phi, 0.5 * (a @ a @ phi)), (gamma, phi @ b, 0.5 * (phi @ a @ b)))
            self._expansions[n] = found
        return found

    def _steady_series(self) -> StepCoefficients:
        r"""The steady filter's step as a series in delta = dt - T (``StepCoefficients``).

        With the gain K(delta) = K_0 + delta K_1 (K_1 the derivative of one covariance cycle's gain
        from the steady posterior, by a central difference), C(delta) = (I - K H)(Phi | Gamma) | K
        to second order: C_1 = (I - K_0 H)(Phi_1 | Gamma_1) - K_1 H (Phi_0 | Gamma_0) | K_1,
        C_2 = (I - K_0 H)(Phi_2 | Gamma_2) - K_1 H (Phi_1 | Gamma_1) | 0.
        """
        period = self.settings.period
        series = self._expansion(1)
        h = 1.0e-3 * period
        gains = []
        for delta in (h, -h):
            phi, _ = series.at(delta)
            gains.append(riccati_step(self.steady_posterior, phi, self.process_noise(period + delta), self.r)[1])
        k0, k1 = self.steady_gain, (gains[0] - gains[1]) / (2.0 * h)
        keep = np.eye(4) - k0 @ _H
        model = [np.hstack([p, g]) for p, g in zip(series.phi, series.gamma, strict=True)]
        c0 = np.hstack([keep @ model[0], k0])
        c1 = np.hstack([keep @ model[1] - k1 @ _H @ model[0], k1])
        c2 = np.hstack([keep @ model[2] - k1 @ _H @ model[1], np.zeros((4, 2))])
        return StepCoefficients(c0.tolist(), c1.tolist(), c2.tolist(), 0.0)

    def _multiple(self, dt: float) -> tuple[int, float]:
        """(n, delta): dt = n T + delta with |delta| <= JITTER_TOLERANCE T, or (0, dt) for none."""
        period = self.settings.period
        n = round(dt / period)
        delta = dt - n * period
        if 1 <= n <= MAX_MULTIPLE and abs(delta) <= JITTER_TOLERANCE * period:
            return n, delta
        return 0, dt

    def nominal_period(self, dt: float) -> bool:
        """Whether a stamp interval dt (s) is the nominal period, within the jitter tolerance (+-20 %)."""
        return self._multiple(dt)[0] == 1

    def model(self, dt: float) -> tuple[Matrix, Matrix, Matrix]:
        """(Phi, Gamma, Q) over dt (s): the series around the nearest n T, or exact (the last one cached)."""
        n, delta = self._multiple(dt)
        if n:
            phi, gamma = self._expansion(n).at(delta)
            return phi, gamma, self.process_noise(dt)
        if self._other is None or self._other[0] != dt:
            self._other = (dt, discretise(self._a, self._inputs, dt))
            self.discretisations += 1
        return self._other[1][0], self._other[1][1], self.process_noise(dt)

    def start_covariance(self, dt: float) -> Matrix:
        """P at the start (the angles as measured): the sensor's for them, a differenced sensor's for the velocities."""
        r = self.r[0, 0]
        velocity_variance = 2.0 * r / (dt * dt) if dt > 0.0 else 1.0
        return np.diag([r, velocity_variance, r, velocity_variance])

    def filter_gain(self, dt: float) -> tuple[StepCoefficients, Matrix, bool]:
        """(step coefficients, posterior P_k, steady) of the step dt (s) after the committed one; changes nothing.

        The covariance side of the filter: it depends on the stamps only, never on the
        measurements, so N estimators of one model and one noise setting share it
        (fjr_control/batch/loop.py runs one for a batch). Within +-20 % of the period, a steady
        filter costs no matrix exponential and no covariance cycle: the steady step's series
        in dt - T. Before it is steady, such an interval's covariance cycle runs on the nominal
        period's model (jitter does not delay the steady state); the estimate uses the series.
        Another interval (a lost state: about 2 T, 3 T) takes the series around its n T (one
        exponential per n, cached) or, off every n T, its own exponential, and a covariance cycle.
        """
        n, delta = self._multiple(dt)
        if n == 1 and self.steady:
            step = self._steady_step
            return StepCoefficients(step.rows, step.rows_1, step.rows_2, delta), self.steady_posterior, True
        if n == 1:  # the covariance cycles on the nominal model: no Q of this dt
            series = self._expansion(1)
            phi, gamma = series.at(delta)
            prior, gain, covariance = riccati_step(self.covariance, series.phi[0], self._q_nominal, self.r)
        else:
            phi, gamma, q = self.model(dt)
            prior, gain, covariance = riccati_step(self.covariance, phi, q, self.r)
        self.riccati_steps += 1
        # The methods, not np.max and np.all: the same reductions without the functions' dispatch.
        steady = n == 1 and bool(np.abs(prior - self.steady_prior).max() <= self._steady_tolerance)
        return StepCoefficients(fused_rows(phi, gamma, gain).tolist(), None, None, 0.0), covariance, steady

    def propose(
        self,
        x_measured: Sequence[float] | Vector,
        dt: float,
        *,
        u_applied: float | None,
        link_accel_correction: float = 0.0,
    ) -> EstimatorProposal:
        """The estimate at a new measurement, dt (s) after the last one; changes nothing.

        ``x_measured`` = [x1, x2, x3, x4] as the rig sent them: the angles
        are used, the velocities only to start the filter (a differenced
        velocity carries no information beyond the angles).
        ``u_applied`` is the torque the rig reports over the step that just
        ended (None: the last committed command is taken instead).
        ``link_accel_correction`` (rad/s^2) is a known error of the nominal
        link acceleration, subtracted from x2' (the FAT estimate delta3_hat of
        core/bias.py when it is on).
        """
        x_measured = finite_vector("x", x_measured, 4)
        dt = non_negative("dt", dt)
        if u_applied is not None:
            u_applied = finite_scalar("u_applied", u_applied)
        return self.propose_checked(x_measured, dt, u_applied=u_applied, link_accel_correction=link_accel_correction)

    def propose_checked(
        self, x_measured: Vector, dt: float, *, u_applied: float | None, link_accel_correction: float
    ) -> EstimatorProposal:
        """``propose`` for arguments the caller has checked (the controller's step).

        ``x_measured`` a finite float64 (4,) array, ``dt`` a float >= 0, ``u_applied`` a finite
        float or None; ``link_accel_correction`` is checked here.
        """
        torque = self._last_command if u_applied is None else u_applied
        torques = self.torques[1:] + (torque,)
        if self.x_hat is None or dt == 0.0:
            return EstimatorProposal(x_measured.copy(), self.start_covariance(dt), torques, False, x_measured.tolist())
        correction = finite_scalar("link_accel_correction", link_accel_correction)
        y1, _, y3, _ = x_measured.tolist()  # the measured angles
        step, covariance, steady = self.filter_gain(dt)
        # The torque that moved the plant between the two measurements: delay_periods steps old.
        values = estimate_kernel(
            step,
            x_hat=self._x_values,
            torque=torques[0],
            gravity_term=self._gravity_term,
            correction=correction,
            y1=y1,
            y3=y3,
            link_coulomb=self.link_coulomb,
            motor_coulomb=self.motor_coulomb,
        )
        # math.isfinite on four floats: the ufunc and its reduction cost more than the kernel.
        finite = all(map(math.isfinite, values))
        if not (finite and (steady or np.isfinite(covariance).all())):
            raise InvalidArgumentError(f"state estimate must be finite, got {values}")
        return EstimatorProposal(np.array(values), covariance, torques, steady, values)

    def commit(self, proposal: EstimatorProposal, *, u_command: float) -> None:
        """Make ``proposal`` the estimator's state; ``u_command`` (N m) is the command sent for it."""
        self.x_hat = proposal.x_hat.copy()
        self._x_values = proposal.values  # a list of its own, never changed: x_hat's floats without a tolist
        # The steady posterior is shared, never changed in place: no copy of it.
        self.covariance = proposal.covariance if proposal.steady else proposal.covariance.copy()
        self.torques = proposal.torques
        self._last_command = finite_scalar("u_command", u_command)
        self.steady = proposal.steady
