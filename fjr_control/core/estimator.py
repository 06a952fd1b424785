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
uses that steady gain (a step is then a 4x4 product and no covariance update).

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
  computed when the estimator is built; a stamp interval dt that differs by
  more than 1e-6 relative gets Phi and Q of its own dt, and the covariance
  runs on (time-varying) until it is steady again at the nominal period.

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
from typing import Any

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
    innovation = _H @ prior @ _H.T + r
    gain = np.linalg.solve(innovation, _H @ prior).T
    keep = np.eye(4) - gain @ _H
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


def estimate_kernel(
    phi: Matrix,
    gamma: Matrix,
    gain: Matrix,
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
    """The estimate's step (module docstring): the prior by Phi and Gamma, then the update by the gain.

    x^-_k = Phi x_{k-1} + Gamma (u, g(x1_{k-1}) - delta3), x_k = x^-_k + K (y - H x^-_k). One estimator:
    x_hat (4,) and floats; N estimators sharing Phi, Gamma and K: x_hat (4, N) and (N,) arrays (the
    batched loop). No argument checks: ``StateEstimator.propose`` makes them.

    The Coulomb frictions are held inputs like gravity, at the last estimate's velocities:
    ``link_coulomb`` c1 / I (rad/s^2) is taken off the link acceleration, ``motor_coulomb``
    c3 (N m) off the torque (0: nothing is computed).
    """
    # Every sum written out in one order: one estimator and a batch member get the same bits
    # (a matrix product's order depends on the shape: BLAS matvec for one, matmul for N).
    p, g, k = phi.tolist(), gamma.tolist(), gain.tolist()
    x1, x2, x3, x4 = x_hat[0], x_hat[1], x_hat[2], x_hat[3]
    # The held inputs: the torque, and gravity less the learnt z3 error.
    held = -gravity_term * np.sin(x1) - correction
    if link_coulomb:
        held = held - coulomb_friction(x2, link_coulomb)
    if motor_coulomb:
        torque = torque - coulomb_friction(x4, motor_coulomb)
    prior = [
        p[i][0] * x1 + p[i][1] * x2 + p[i][2] * x3 + p[i][3] * x4 + g[i][0] * torque + g[i][1] * held for i in range(4)
    ]
    r1, r3 = y1 - prior[0], y3 - prior[2]
    return np.array([prior[i] + k[i][0] * r1 + k[i][1] * r3 for i in range(4)])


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


@dataclass(frozen=True)
class EstimatorProposal:
    """The estimate one step would produce, and the state the estimator takes if it is committed."""

    x_hat: Vector  # [x1, x2, x3, x4] at the measurement time
    covariance: Matrix  # posterior P
    torques: tuple[float, ...]  # the torques over the last delay_periods + 1 rig intervals, oldest first
    steady: bool  # the covariance is the steady state of the Riccati equation at the nominal period


class StateEstimator:
    """x_hat from the measured angles and the applied torques; transactional (propose, then commit)."""

    def __init__(
        self, settings: EstimatorSettings, nominal: PlantParameters, *, friction: NominalFriction | None = None
    ) -> None:
        self.settings = settings
        self.nominal = nominal
        self.friction = NominalFriction() if friction is None else friction
        # The Coulomb terms of ``estimate_kernel``: c1 / I on the link acceleration, c3 on the torque.
        self.link_coulomb = self.friction.link_coulomb / nominal.link_inertia
        self.motor_coulomb = self.friction.motor_coulomb
        self._a, self._inputs = plant_matrices(nominal, self.friction)
        r = measurement_variance(settings.encoder_counts, settings.angle_noise)
        self.r = r * np.eye(2)
        # The model at the nominal period and its steady filter; a setting without
        # one fails here, when the controller is built, never in a control step.
        self._nominal = self._discrete(settings.period)
        phi, _, q = self._nominal
        self.steady_prior = steady_state(phi, q, self.r)
        innovation = _H @ self.steady_prior @ _H.T + self.r
        self.steady_gain = np.linalg.solve(innovation, _H @ self.steady_prior).T
        keep = np.eye(4) - self.steady_gain @ _H
        posterior = keep @ self.steady_prior @ keep.T + self.steady_gain @ self.r @ self.steady_gain.T
        self.steady_posterior = 0.5 * (posterior + posterior.T)
        self._other: tuple[float, tuple[Matrix, Matrix, Matrix]] | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the estimate: the next measurement starts the filter again."""
        self.x_hat: Vector | None = None
        self.covariance = np.zeros((4, 4))
        self.torques: tuple[float, ...] = (0.0,) * (self.settings.delay_periods + 1)
        self._last_command = 0.0
        self.steady = False  # the covariance has reached the steady state of the nominal period

    def _discrete(self, period: float) -> tuple[Matrix, Matrix, Matrix]:
        phi, gamma = discretise(self._a, self._inputs, period)
        tau = self.settings.torque_noise
        return phi, gamma, process_noise(tau / self.nominal.link_inertia, tau / self.nominal.rotor_inertia, period)

    def nominal_period(self, dt: float) -> bool:
        """Whether a stamp interval dt (s) is the nominal period (to 1e-6 relative: stamp jitter)."""
        return abs(dt - self.settings.period) <= 1e-6 * self.settings.period

    def model(self, dt: float) -> tuple[Matrix, Matrix, Matrix]:
        """(Phi, Gamma, Q) over dt (s): the nominal period's, or those of the last other dt (cached)."""
        if self.nominal_period(dt):
            return self._nominal
        if self._other is None or self._other[0] != dt:
            self._other = (dt, self._discrete(dt))
        return self._other[1]

    def start_covariance(self, dt: float) -> Matrix:
        """P at the start (the angles as measured): the sensor's for them, a differenced sensor's for the velocities."""
        r = self.r[0, 0]
        velocity_variance = 2.0 * r / (dt * dt) if dt > 0.0 else 1.0
        return np.diag([r, velocity_variance, r, velocity_variance])

    def filter_gain(self, dt: float) -> tuple[Matrix, Matrix, Matrix, Matrix, bool]:
        """(Phi, Gamma, gain K_k, posterior P_k, steady) of the step dt (s) after the committed one; changes nothing.

        The covariance side of the filter: it depends on the stamps only, never on the
        measurements, so N estimators of one model and one noise setting share it
        (fjr_control/batch/loop.py runs one for a batch).
        """
        phi, gamma, q = self.model(dt)
        nominal = self.nominal_period(dt)
        if self.steady and nominal:
            return phi, gamma, self.steady_gain, self.steady_posterior, True
        prior, gain, covariance = riccati_step(self.covariance, phi, q, self.r)
        # Within 1e-9 of the fixed point the remaining covariance steps are round-off.
        steady = nominal and bool(
            np.max(np.abs(prior - self.steady_prior)) <= 1e-9 * float(np.max(np.abs(self.steady_prior)))
        )
        return phi, gamma, gain, covariance, steady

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
        torque = self._last_command if u_applied is None else finite_scalar("u_applied", u_applied)
        torques = self.torques[1:] + (torque,)
        if self.x_hat is None or dt == 0.0:
            return EstimatorProposal(x_measured.copy(), self.start_covariance(dt), torques, False)
        correction = finite_scalar("link_accel_correction", link_accel_correction)
        phi, gamma, gain, covariance, steady = self.filter_gain(dt)
        # The torque that moved the plant between the two measurements: delay_periods steps old.
        x_hat = estimate_kernel(
            phi,
            gamma,
            gain,
            x_hat=self.x_hat,
            torque=torques[0],
            gravity_term=self.nominal.gravity_term,
            correction=correction,
            y1=x_measured[0],
            y3=x_measured[2],
            link_coulomb=self.link_coulomb,
            motor_coulomb=self.motor_coulomb,
        )
        if not (np.all(np.isfinite(x_hat)) and np.all(np.isfinite(covariance))):
            raise InvalidArgumentError(f"state estimate must be finite, got {x_hat.tolist()}")
        return EstimatorProposal(x_hat, covariance, torques, steady)

    def commit(self, proposal: EstimatorProposal, *, u_command: float) -> None:
        """Make ``proposal`` the estimator's state; ``u_command`` (N m) is the command sent for it."""
        self.x_hat = proposal.x_hat.copy()
        self.covariance = proposal.covariance.copy()
        self.torques = proposal.torques
        self._last_command = finite_scalar("u_command", u_command)
        self.steady = proposal.steady
