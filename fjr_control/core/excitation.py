r"""The excitation run of the bring-up (``control_mode: excitation``): a torque that identifies eq. (5).

The motor torque is a logarithmic chirp (swept sine) from ``band_low`` to
``band_high`` (Hz) over ``duration`` (s), tapered in and out, plus a slow
position hold that keeps the link in range:

.. math::

    u(t) = w(t)\, a(f(t)) \sin\varphi(t) + u_h, \qquad
    f(t) = f_0 r^{t/D}, \quad r = f_1/f_0, \quad
    \varphi(t) = \frac{2\pi f_0 D}{\ln r}\,(r^{t/D} - 1)

with w a raised-cosine taper over ``TAPER_FRACTION`` of the duration at each
end. The amplitude follows the nominal rigid-body impedance so that the slow
part of the sweep moves the link by about ``angle`` (rad) and the fast part
is limited by ``amplitude`` (N m):

.. math::

    a(f) = \min\bigl(a_{max},\; (I + J) (2\pi f)^2 \theta\bigr)

The hold is a PD law on the motor angle towards its angle at the start
(collocated, so it damps the spring mode instead of destabilising it as a
delayed link-angle feedback would; the link follows the motor through the
spring at low frequency),
:math:`u_h = M g L \sin x_{1,0} - k_p (x_3 - x_{3,0}) - k_d x_4` with :math:`k_p = (I + J)
\omega_h^2 + \max(0, -2 M g L \cos x_{1,0})` (gravity adds stiffness
:math:`M g L \cos x_{1,0}` about the start angle: the hold adds what a
destabilising gravity takes away, with a factor 2 of margin for a nominal
M g L that is too low) and :math:`k_d = 2 (I + J) \omega_h`; the static
:math:`M g L \sin x_{1,0}` holds the start angle against gravity. All gains
come from the controller's nominal model. The identification reads the
command actually sent, so the hold does not bias it.

The safety envelope: the run ends, for good, with zero effort as soon as the
link leaves ``angle_limit`` of its start angle, a velocity exceeds
``velocity_limit`` or the spring deflection x1 - x3 exceeds
``deflection_limit``. After ``duration`` the run also ends with zero effort.
The torque is clipped to ``effort_limit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fjr_control.core.plant import PlantParameters, Vector
from fjr_control.core.spec import above, check_fields, param
from fjr_control.core.validation import finite_scalar

TAPER_FRACTION = 0.05  # of the duration, at each end: no step of torque at the start or the end
EXCITATION_STATES = ("running", "done", "stopped")


@dataclass(frozen=True, kw_only=True)
class ExcitationSettings:
    """The knobs of an excitation run; each declared once with its ROS name ``excitation_*``."""

    amplitude: float = param(
        0.5, "excitation: peak torque of the chirp", "N m", name="excitation_amplitude", positive=True
    )
    band_low: float = param(
        0.5, "excitation: start frequency of the sweep", "Hz", name="excitation_band_low", positive=True
    )
    band_high: float = param(
        80.0,
        "excitation: end frequency of the sweep",
        "Hz",
        name="excitation_band_high",
        positive=True,
        rules=(above("band_low"),),
    )
    duration: float = param(
        20.0,
        "excitation: length of the sweep; zero effort after it",
        "s",
        name="excitation_duration",
        positive=True,
    )
    angle: float = param(
        0.3,
        "excitation: target link excursion of the slow part of the sweep (amplitude (I + J) (2 pi f)^2 angle)",
        "rad",
        name="excitation_angle",
        positive=True,
    )
    hold_bandwidth: float = param(
        2.0,
        "excitation: bandwidth of the slow PD hold of the motor angle (nominal model); 0 = no hold",
        "rad/s",
        name="excitation_hold_bandwidth",
        low=0.0,
    )
    angle_limit: float = param(
        1.5,
        "excitation envelope: link angle from its start angle; beyond it zero effort and the run ends",
        "rad",
        name="excitation_angle_limit",
        positive=True,
    )
    velocity_limit: float = param(
        100.0,
        "excitation envelope: link and motor velocity; beyond it zero effort and the run ends",
        "rad/s",
        name="excitation_velocity_limit",
        positive=True,
    )
    deflection_limit: float = param(
        0.35,
        "excitation envelope: spring deflection |x1 - x3|; beyond it zero effort and the run ends",
        "rad",
        name="excitation_deflection_limit",
        positive=True,
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class ExcitationOutput:
    """One step of the excitation run."""

    u: float  # N m, within +-effort_limit
    u_raw: float  # N m, before the limit
    u_chirp: float  # N m, the sweep alone
    frequency: float  # Hz, instantaneous frequency of the sweep (NaN once the run has ended)
    saturated: bool
    state: str  # one of EXCITATION_STATES after this step


def chirp(t: float, settings: ExcitationSettings, inertia: float) -> tuple[float, float]:
    """(torque N m, instantaneous frequency Hz) of the tapered log chirp at t (s); zero outside [0, D].

    ``inertia`` is the nominal I + J (kg m^2) of the amplitude law a(f).
    """
    d = settings.duration
    if not 0.0 <= t <= d:
        return 0.0, math.nan
    f0, f1 = settings.band_low, settings.band_high
    log_r = math.log(f1 / f0)
    growth = math.exp(log_r * t / d)  # r^(t/D)
    frequency = f0 * growth
    phase = 2.0 * math.pi * f0 * d / log_r * (growth - 1.0)
    taper_time = TAPER_FRACTION * d
    edge = min(t, d - t)
    weight = 0.5 - 0.5 * math.cos(math.pi * edge / taper_time) if edge < taper_time else 1.0
    amplitude = min(settings.amplitude, inertia * (2.0 * math.pi * frequency) ** 2 * settings.angle)
    return weight * amplitude * math.sin(phase), frequency


class ExcitationRun:
    """The torque of one excitation run, started at the first state it sees (t = 0 there).

    Built by the controller from its checked ControllerConfig (``config.excitation``,
    ``config.nominal``, ``config.effort_limit``): the values are not checked again here.
    """

    def __init__(self, settings: ExcitationSettings, nominal: PlantParameters, *, effort_limit: float) -> None:
        self.settings = settings
        self.nominal = nominal
        self.effort_limit = effort_limit
        self.restart()

    def restart(self) -> None:
        self.start_angle: float | None = None
        self.start_motor_angle = 0.0
        self.state = "running"
        self.reason = ""  # why the run stopped early (the envelope limit left)
        self._kp = self._kd = self._gravity_hold = 0.0

    def reconfigured(
        self, settings: ExcitationSettings, nominal: PlantParameters, *, effort_limit: float
    ) -> ExcitationRun:
        """A run with new settings that continues this one: same start angles and, once ended, still ended.

        A parameter change must never restart a run the envelope has stopped.
        """
        run = ExcitationRun(settings, nominal, effort_limit=effort_limit)
        run.state, run.reason = self.state, self.reason
        if self.start_angle is not None:
            run._start(self.start_angle, self.start_motor_angle)
        return run

    def _start(self, x1: float, x3: float) -> None:
        p, s = self.nominal, self.settings
        inertia = p.link_inertia + p.rotor_inertia
        mgl = p.mass * p.gravity * p.com_length
        self.start_angle = x1
        self.start_motor_angle = x3
        if s.hold_bandwidth > 0.0:
            self._kp = inertia * s.hold_bandwidth**2 + max(0.0, -2.0 * mgl * math.cos(x1))
            self._kd = 2.0 * inertia * s.hold_bandwidth
            self._gravity_hold = mgl * math.sin(x1)

    def envelope_violation(self, x: Vector) -> str:
        """'' inside the envelope, else which limit x leaves."""
        s = self.settings
        assert self.start_angle is not None
        x1, x2, x3, x4 = (float(v) for v in x)
        if abs(x1 - self.start_angle) > s.angle_limit:
            return f"link angle {x1 - self.start_angle:.3g} rad from the start exceeds {s.angle_limit:g}"
        if max(abs(x2), abs(x4)) > s.velocity_limit:
            return f"velocity {max(abs(x2), abs(x4)):.3g} rad/s exceeds {s.velocity_limit:g}"
        if abs(x1 - x3) > s.deflection_limit:
            return f"spring deflection {x1 - x3:.3g} rad exceeds {s.deflection_limit:g}"
        return ""

    def step(self, x: Vector, t: float) -> ExcitationOutput:
        """The command for the state x measured t s after the start of the run."""
        t = finite_scalar("t", t)
        if self.start_angle is None:
            self._start(float(x[0]), float(x[2]))
        assert self.start_angle is not None
        if self.state == "running":
            why = self.envelope_violation(x)
            if why:
                self.state, self.reason = "stopped", why
            elif t > self.settings.duration:
                self.state = "done"
        if self.state != "running":
            return ExcitationOutput(0.0, 0.0, 0.0, math.nan, False, self.state)
        p = self.nominal
        u_chirp, frequency = chirp(t, self.settings, p.link_inertia + p.rotor_inertia)
        u_hold = self._gravity_hold - self._kp * (float(x[2]) - self.start_motor_angle) - self._kd * float(x[3])
        raw = u_chirp + u_hold
        u = max(-self.effort_limit, min(self.effort_limit, raw))
        return ExcitationOutput(u, raw, u_chirp, frequency, u != raw, self.state)
